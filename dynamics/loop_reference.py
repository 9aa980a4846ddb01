"""Oracle of the loops' Taylor coefficients: the plain numpy transcription (eqs. 79–86).

Not a production path: nothing in the library calls it.  The compiled one-sweep kernel
(:mod:`lienewton.dynamics.loop_kernel`, run by
:meth:`lienewton.dynamics.loop_taylor.LoopDerivatives.taylor`) is tested against it in
tests/test_closed_chain_derivatives.py, as :mod:`lienewton.dynamics.fast` is against
:mod:`lienewton.dynamics.reference`.

Along the joint curve q(ε) = Σ_m c_m ε^m the Taylor coefficients of every loop residual
follow from the Lie-group kinematics, recomputed from scratch for every order: a joint's
space screw obeys dS_k/dε = [V_p, S_k] (eq. 81, ∂S_l/∂q_k = [S_k, S_l]), the parent
frame's twist V_p = Σ_{j ≤ p} S_j ċ_j, points ȧ = ω × a + v and rotations Ṙ = [ω] R
(the bracket recursions of eqs. 82–86, to any order).  Order by order,
h_m = J c_m + (terms of lower coefficients) = 0 gives the dependent part of c_m by one
solve with J_w (:mod:`lienewton.dynamics.loop_taylor` explains the method).

Shapes: q (T, n); directions (T, D, d); Taylor coefficients (order + 1, T, D, n).
"""

from __future__ import annotations

import numpy as np

from lienewton.dynamics.lie import skew
from lienewton.dynamics.loops import LoopClosure, _vee_skew_part, kinematics


def _cross(a, b):
    """a × b for (..., 3) arrays (numpy's cross is slow on small last axes)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _bracket(V1, V2):
    """[V1, V2] of twists (ω, v), (..., 6)."""
    w1, v1, w2, v2 = V1[..., :3], V1[..., 3:], V2[..., :3], V2[..., 3:]
    return np.concatenate([_cross(w1, w2), _cross(w1, v2) + _cross(v1, w2)], axis=-1)


def residual_taylor(loop: LoopClosure, kin, c) -> np.ndarray:
    """Taylor coefficients of the selected loop residuals along a joint curve.

    Args:
        loop: the loop closures.
        kin: ``(Tw, S)`` of :func:`lienewton.dynamics.loops.kinematics` at c[0], (T, n, …).
        c: (M + 1, T, D, n) coefficients of q(ε) = Σ_m c_m ε^m; c[0] is not read
            (the poses come from ``kin``).
    Returns:
        (M + 1, T, D, r): coefficient m of h(q(ε)) for m ≥ 1; entry 0 is h(q).
    """
    model = loop.model
    M = c.shape[0] - 1
    Tw, S = kin
    T, D = c.shape[1], c.shape[2]
    zero6 = np.zeros((T, D, 6))
    # twist coefficients of every joint frame, orders 0 … M−1
    V = [None] * model.n
    for k in range(model.n):
        p = model.parent[k]
        Vp = [zero6] * M if p < 0 else V[p]
        s = [np.broadcast_to(S[:, None, k], (T, D, 6))]
        for m in range(M - 1):  # (m+1) s_{m+1} = Σ_i [Vp_i, s_{m−i}]
            s.append(sum(_bracket(Vp[i], s[m - i]) for i in range(m + 1)) / (m + 1))
        # ċ_k coefficients: (j+1) c_{j+1}
        qd = [(j + 1) * c[j + 1, :, :, k, None] for j in range(M)]
        V[k] = [Vp[m] + sum(s[i] * qd[m - i] for i in range(m + 1)) for m in range(M)]
    bodies = loop._bodies(Tw)

    def point(frame, a0):
        """Coefficients of a point fixed on the frame's body, (M+1) × (T, D, 3)."""
        a = [np.broadcast_to(a0[:, None], (T, D, 3))]
        for m in range(M):
            if frame < 0:
                a.append(np.zeros((T, D, 3)))
                continue
            w = [V[frame][i][..., :3] for i in range(m + 1)]
            a.append((sum(_cross(w[i], a[m - i]) for i in range(m + 1))
                      + V[frame][m][..., 3:]) / (m + 1))  # fmt: skip
        return a

    def rotation(frame, R0):
        """Coefficients of a body rotation, (M+1) × (T, D, 3, 3)."""
        R = [np.broadcast_to(R0[:, None], (T, D, 3, 3))]
        for m in range(M):
            if frame < 0:
                R.append(np.zeros((T, D, 3, 3)))
                continue
            R.append(sum(skew(V[frame][i][..., :3]) @ R[m - i] for i in range(m + 1)) / (m + 1))
        return R

    def cauchy_t(A, B, m):
        """Coefficient m of Aᵀ B for matrix series (A) and vector or matrix series (B)."""
        if B[0].ndim == 3:  # vectors
            return sum(np.einsum("tdji,tdj->tdi", A[i], B[m - i]) for i in range(m + 1))
        return sum(np.swapaxes(A[i], -1, -2) @ B[m - i] for i in range(m + 1))

    rows = [[] for _ in range(M + 1)]
    for e in loop.eqs:
        b1, b2 = model.bodies[e.body1], model.bodies[e.body2]
        T1, T2 = bodies[e.body1], bodies[e.body2]
        R1_0, a1_0, a2_0 = loop._anchors(e, T1, T2)
        a1, a2 = point(b1.frame, a1_0), point(b2.frame, a2_0)
        R1 = rotation(b1.frame, R1_0)
        delta = [a2[m] - a1[m] for m in range(M + 1)]
        R2 = rotation(b2.frame, T2[:, :3, :3]) if e.type == "weld" else None
        for m in range(M + 1):
            rows[m].append(cauchy_t(R1, delta, m))
            if e.type == "weld":
                E = cauchy_t(R1, R2, m) @ e.relpose[:3, :3].T
                rows[m].append(_vee_skew_part(E))
    return np.stack([np.concatenate(r, axis=-1)[..., loop.rows] for r in rows])


def implicit_taylor(loop: LoopClosure, q, G, Jw_inv, dirs, order: int, kin=None) -> np.ndarray:
    """Taylor coefficients of q(y + εa) for every direction a.

    Args:
        q: (T, n) closed poses; G: (T, n, d) velocity map; Jw_inv: (T, r, r) J_w⁻¹.
        dirs: (T, D, d) directions a in the independent joints.
        order: highest coefficient, ≥ 1.
        kin: optional ``kinematics(model, q)``.
    Returns:
        (order + 1, T, D, n); coefficient m equals D^m q[a, …, a] / m!.
    """
    T, D, _ = dirs.shape
    kin = kinematics(loop.model, q) if kin is None else kin
    c = np.zeros((order + 1, T, D, loop.model.n))
    c[0] = q[:, None]
    c[1] = np.einsum("tnd,tkd->tkn", G, dirs)
    for m in range(2, order + 1):
        # with c_m = 0 the m-th coefficient of h is everything but J c_m
        h = residual_taylor(loop, kin, c[: m + 1])[m]
        c[m][..., loop.dependent] = -np.einsum("trs,tks->tkr", Jw_inv, h)
    return c
