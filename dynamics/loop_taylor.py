"""Exact higher derivatives of the passive joints q(y) of a closed chain (eqs. 79–86).

The loop equations h(q(y)) = 0 define the dependent joints implicitly.  Their derivatives
up to fourth order are what the exact Hessian of the torques needs: q̈ = Dq[ÿ] + D²q[ẏ, ẏ],
so ∂²q̈/∂y² carries D⁴q[·, ·, ẏ, ẏ], and ∂²G/∂y² carries D³q.

Instead of writing out the fourth-order tensors of h, the derivatives are taken along
straight lines y + εa (univariate Taylor mode) and recovered exactly by polarisation:

1. Along the joint curve q(ε) = Σ_m c_m ε^m, the Taylor coefficients of every loop
   residual follow from the Lie-group kinematics: a joint's space screw obeys
   dS_k/dε = [V_p, S_k] (eq. 81, ∂S_l/∂q_k = [S_k, S_l]), the parent frame's twist
   V_p = Σ_{j ≤ p} S_j ċ_j, points ȧ = ω × a + v and rotations Ṙ = [ω] R
   (the bracket recursions of eqs. 82–86, to any order).
2. Order by order, h_m = J c_m + (terms of lower coefficients) = 0 gives the dependent
   part of c_m by one solve with J_w; c_1 = G a and the independent parts of c_{m≥2}
   vanish, because the spline over y is the curve.  Then D^m q[a, …, a] = m! c_m.
3. The symmetric multilinear forms follow from these diagonal values by the
   polarisation identities (exact algebra, no step size):
   D²q[a, b] = ½(Q₂(a + b) − Q₂(a) − Q₂(b)),
   D³q[a, b, c] = ⅙(Q₃(a+b+c) − Q₃(a+b) − Q₃(a+c) − Q₃(b+c) + Q₃(a) + Q₃(b) + Q₃(c)),
   D⁴q[a, b, v, v] = (1/24) Σ_{α,β∈{0,1}, γ∈{0,1,2}} (γ choose 1 or 2)·(−1)^{α+β+γ}
   Q₄(αa + βb + γv).

Shapes: q (T, n); directions (T, D, d); Taylor coefficients (order + 1, T, D, n).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from dynamics.lie import skew
from dynamics.loops import LoopClosure, _vee_skew_part, kinematics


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
        kin: ``(Tw, S)`` of :func:`dynamics.loops.kinematics` at c[0], (T, n, …).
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


def _multisets(d: int, size: int):
    return list(itertools.combinations_with_replacement(range(d), size))


class LoopDerivatives:
    """D²q, D³q and D⁴q[·, ·, v, v] of the implicit map q(y) at every sample.

    Args:
        loop: the loop closures and the split into independent y and dependent w.
        fast: use the compiled one-sweep Taylor kernel (:mod:`dynamics.loop_kernel`);
            False runs the plain numpy reference :func:`implicit_taylor`.
    """

    def __init__(self, loop: LoopClosure, fast: bool = True):
        self.loop = loop
        self.fast = fast
        d = loop.independent.size
        self.d = d
        self._pairs = _multisets(d, 2)
        self._triples = _multisets(d, 3)

    def first(self, q, J=None):
        """G (T, n, d) and J_w⁻¹ (T, r, r) at closed poses q (J (T, r, n) if known)."""
        return self.loop.velocity_map(q, J)

    def derivatives(self, q, yd, G, Jw_inv, level: int):
        """Derivatives of q(y) for the Jacobian (level 1) or the Hessian (level 2).

        Args:
            q: (T, n) closed poses; yd: (T, d) the velocity v = ẏ of the slots below.
            G, Jw_inv: from :meth:`first`.
        Returns:
            level 1: D2 (T, n, d, d), D3vv (T, n, d) = D³q[·, v, v];
            level 2: D2, D3 (T, n, d, d, d), D4vv (T, n, d, d) = D⁴q[·, ·, v, v].
        """
        d = self.d
        T = q.shape[0]
        eye = np.eye(d)
        # polarise along the unit direction of v, then scale by |v|^k (better conditioned)
        speed = np.linalg.norm(yd, axis=1)
        vhat = np.divide(yd, speed[:, None], out=np.zeros_like(yd), where=speed[:, None] > 0)
        dirs, index = [], {}

        def add(key, vec):
            if key not in index:
                index[key] = len(dirs)
                dirs.append(vec)
            return index[key]

        # constant directions: sums of unit vectors, keyed by the multiset of indices
        const_sizes = (1, 2, 3) if level == 2 else (1, 2)
        for size in const_sizes:
            for ms in _multisets(d, size):
                add((ms, 0), np.broadcast_to(eye[list(ms)].sum(0), (T, d)))
        vsets = [((), 1), ((), 2)] + [((a,), g) for a in range(d) for g in (1, 2)]
        if level == 2:
            vsets += [(ab, g) for ab in self._pairs for g in (1, 2)]
        for ms, g in vsets:
            base = eye[list(ms)].sum(0) if ms else np.zeros(d)
            add((ms, g), base[None] + g * vhat)
        order = 4 if level == 2 else 3
        taylor = implicit_taylor
        if self.fast:
            from dynamics.loop_kernel import implicit_taylor_fast as taylor
        c = taylor(self.loop, q, G, Jw_inv, np.stack(dirs, axis=1), order)

        def Q(m, ms, g=0):
            """D^m q[x, …, x] at x = Σ e_ms + g v̂, (T, n); zero at x = 0."""
            if not ms and g == 0:
                return 0.0
            return math.factorial(m) * c[m, :, index[(tuple(sorted(ms)), g)]]

        n = q.shape[1]
        D2 = np.empty((T, n, d, d))
        for a, b in self._pairs:
            D2[:, :, a, b] = D2[:, :, b, a] = 0.5 * (Q(2, (a, b)) - Q(2, (a,)) - Q(2, (b,)))
        if level == 1:
            # D³q[a, v, v] = ⅙(Q(a+2v) − 2Q(a+v) − Q(2v) + Q(a) + 2Q(v))
            D3vv = np.stack(
                [
                    (Q(3, (a,), 2) - 2 * Q(3, (a,), 1) - Q(3, (), 2) + Q(3, (a,)) + 2 * Q(3, (), 1))
                    / 6
                    for a in range(d)
                ],
                axis=-1,
            )
            return D2, D3vv * speed[:, None, None] ** 2
        D3 = np.empty((T, n, d, d, d))
        for a, b, cc in self._triples:
            val = (
                Q(3, (a, b, cc)) - Q(3, (a, b)) - Q(3, (a, cc)) - Q(3, (b, cc))
                + Q(3, (a,)) + Q(3, (b,)) + Q(3, (cc,))
            ) / 6  # fmt: skip
            for i, j, k in set(itertools.permutations((a, b, cc))):
                D3[:, :, i, j, k] = val
        D4vv = np.empty((T, n, d, d))
        mult = {0: 1, 1: 2, 2: 1}
        for a, b in self._pairs:
            acc = 0.0
            for al, be in itertools.product((0, 1), repeat=2):
                ms = (a,) * al + (b,) * be
                for g in (0, 1, 2):
                    if not ms and g == 0:
                        continue
                    acc = acc + mult[g] * (-1) ** (al + be + g) * Q(4, ms, g)
            D4vv[:, :, a, b] = D4vv[:, :, b, a] = acc / 24 * speed[:, None] ** 2
        return D2, D3, D4vv
