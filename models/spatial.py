"""The plain-numpy SE(3) helpers the model loader needs (section III-A), batched.

Conventions (as in :mod:`lienewton.dynamics.lie`, which re-exports these):
    * A twist is ``(ω, v)``, shape (..., 6); a rigid transform is a homogeneous
      matrix, shape (..., 4, 4).
    * ``Ad(G)`` is the 6×6 matrix of eq. 15, so ``Ad(G) @ V`` moves a twist
      from the frame of G to its reference frame; ``Ad(inv(G))`` goes back.
    * A spatial inertia (eq. 20) acts on twists (ω, v).

They live in ``models`` because the loader turns MuJoCo's body frames and inertias into
the model's joint frames with them, and ``models`` imports nothing else of ours.
All functions accept arbitrary leading batch axes and broadcast them.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Ad", "exp_se3", "inv_se3", "quat_to_mat", "skew", "spatial_inertia", "transform"]


def skew(w: np.ndarray) -> np.ndarray:
    """[w], the 3×3 cross-product matrix of eq. 11.

    Args:
        w: (..., 3).
    Returns:
        (..., 3, 3) with ``skew(w) @ x == cross(w, x)``.
    """
    w = np.asarray(w, dtype=float)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def exp_se3(S: np.ndarray, theta: np.ndarray | float) -> np.ndarray:
    """exp([S] θ) in closed form, eqs. 12–14.

    A pure translation (ω = 0) is its own branch, rather than a threshold on a
    small angle: joint screws here are exactly unit-ω (hinge) or ω = 0 (slide).

    Args:
        S: (..., 6) screw (ω, v) with ‖ω‖ = 1 or ω = 0.
        theta: (...) joint displacement, radians or metres.
    Returns:
        (..., 4, 4) homogeneous transform.
    """
    S = np.asarray(S, dtype=float)
    theta = np.asarray(theta, dtype=float)
    shape = np.broadcast_shapes(S.shape[:-1], theta.shape)
    S = np.broadcast_to(S, shape + (6,))
    theta = np.broadcast_to(theta, shape)
    w, v = S[..., :3], S[..., 3:]
    W = skew(w)
    W2 = W @ W
    s = np.sin(theta)[..., None, None]
    c = np.cos(theta)[..., None, None]
    th = theta[..., None, None]
    rot = np.linalg.norm(w, axis=-1)[..., None, None] > 0
    eye = np.eye(3)
    R = np.where(rot, eye + s * W + (1 - c) * W2, eye)  # eq. 14
    G = np.where(rot, eye * th + (1 - c) * W + (th - s) * W2, eye * th)  # eq. 13
    out = np.zeros(shape + (4, 4))
    out[..., :3, :3] = R
    out[..., :3, 3] = np.einsum("...ij,...j->...i", G, v)
    out[..., 3, 3] = 1.0
    return out


def inv_se3(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform, (..., 4, 4) -> (..., 4, 4)."""
    T = np.asarray(T, dtype=float)
    R, p = T[..., :3, :3], T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, p)
    out[..., 3, 3] = 1.0
    return out


def Ad(T: np.ndarray) -> np.ndarray:
    """Ad_G of eq. 15 as a 6×6 matrix, (..., 4, 4) -> (..., 6, 6)."""
    T = np.asarray(T, dtype=float)
    R, p = T[..., :3, :3], T[..., :3, 3]
    out = np.zeros(T.shape[:-2] + (6, 6))
    out[..., :3, :3] = R
    out[..., 3:, :3] = skew(p) @ R
    out[..., 3:, 3:] = R
    return out


def spatial_inertia(mass: np.ndarray, com: np.ndarray, I_com: np.ndarray) -> np.ndarray:
    """J of eq. 20 from mass, centre of mass r and rotational inertia about it.

    Args:
        mass: (...) kg.
        com: (..., 3) centre of mass in the frame, m.
        I_com: (..., 3, 3) inertia about the centre of mass, in frame axes.
    Returns:
        (..., 6, 6) spatial inertia, acting on twists (ω, v).
    """
    mass = np.asarray(mass, dtype=float)
    r = skew(com)
    m = mass[..., None, None]
    out = np.zeros(mass.shape + (6, 6))
    out[..., :3, :3] = I_com - m * (r @ r)
    out[..., :3, 3:] = m * r
    out[..., 3:, :3] = -m * r
    out[..., 3:, 3:] = m * np.eye(3)
    return out


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z), MuJoCo's order."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def transform(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Homogeneous transform from rotation (..., 3, 3) and translation (..., 3)."""
    R = np.asarray(R, dtype=float)
    p = np.asarray(p, dtype=float)
    out = np.zeros(np.broadcast_shapes(R.shape[:-2], p.shape[:-1]) + (4, 4))
    out[..., :3, :3] = R
    out[..., :3, 3] = p
    out[..., 3, 3] = 1.0
    return out
