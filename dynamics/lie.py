"""SE(3) and se(3) operations of section III-A, batched over leading axes.

Conventions:
    * A twist is ``(ω, v)``, shape (..., 6); a wrench is ``(m, f)``, shape (..., 6).
    * A rigid transform is a homogeneous matrix, shape (..., 4, 4).
    * ``Ad(G)`` is the 6×6 matrix of eq. 15, so ``Ad(G) @ V`` moves a twist
      from the frame of G to its reference frame; ``Ad(inv(G))`` goes back.
    * ``ad(V)`` is the 6×6 matrix of eq. 16: ``ad(V1) @ V2 = [V1, V2]``.
    * Dual maps (eqs. 17, 18) are transposes: Ad*_G = Ad(G)ᵀ, ad*_V = ad(V)ᵀ.

All functions accept arbitrary leading batch axes and broadcast them.
"""

from __future__ import annotations

import numpy as np

# The loader's helpers live in models (the layer below); re-exported as dynamics.lie.<name>.
from lienewton.models.spatial import Ad as Ad
from lienewton.models.spatial import exp_se3 as exp_se3
from lienewton.models.spatial import inv_se3 as inv_se3
from lienewton.models.spatial import quat_to_mat as quat_to_mat
from lienewton.models.spatial import skew as skew
from lienewton.models.spatial import spatial_inertia as spatial_inertia
from lienewton.models.spatial import transform as transform


def ad(V: np.ndarray) -> np.ndarray:
    """ad_V of eq. 16 as a 6×6 matrix, (..., 6) -> (..., 6, 6)."""
    V = np.asarray(V, dtype=float)
    out = np.zeros(V.shape[:-1] + (6, 6))
    W = skew(V[..., :3])
    out[..., :3, :3] = W
    out[..., 3:, :3] = skew(V[..., 3:])
    out[..., 3:, 3:] = W
    return out


def Ad_dual(T: np.ndarray) -> np.ndarray:
    """Ad*_G of eq. 17: Ad(G)ᵀ, acting on wrenches (m, f)."""
    return np.swapaxes(Ad(T), -1, -2)


def ad_dual(V: np.ndarray) -> np.ndarray:
    """ad*_V of eq. 18: ad(V)ᵀ, acting on wrenches (m, f)."""
    return np.swapaxes(ad(V), -1, -2)


def bracket(V1: np.ndarray, V2: np.ndarray) -> np.ndarray:
    """Lie bracket [V1, V2] = ad_{V1} V2 without forming the matrix, (..., 6)."""
    w1, v1 = V1[..., :3], V1[..., 3:]
    w2, v2 = V2[..., :3], V2[..., 3:]
    return np.concatenate([np.cross(w1, w2), np.cross(w1, v2) + np.cross(v1, w2)], axis=-1)


def coadjoint(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """ad*_V F = ad(V)ᵀ F without forming the matrix, (..., 6).

    For V = (ω, v), F = (m, f): ad*_V F = (m × ω + f × v, f × ω).
    """
    w, v = V[..., :3], V[..., 3:]
    m, f = F[..., :3], F[..., 3:]
    return np.concatenate([np.cross(m, w) + np.cross(f, v), np.cross(f, w)], axis=-1)
