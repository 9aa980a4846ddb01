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

Steps 1–2 run compiled (:mod:`lienewton.dynamics.loop_kernel`, one sweep over the orders);
:mod:`lienewton.dynamics.loop_reference` is their plain numpy transcription, the oracle
the kernel is tested against.  Step 3 is :class:`LoopDerivatives` here.

Shapes: q (T, n); directions (T, D, d); Taylor coefficients (order + 1, T, D, n).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from lienewton.dynamics.loops import LoopClosure


def _multisets(d: int, size: int):
    return list(itertools.combinations_with_replacement(range(d), size))


class LoopDerivatives:
    """D²q, D³q and D⁴q[·, ·, v, v] of the implicit map q(y) at every sample.

    Args:
        loop: the loop closures and the split into independent y and dependent w.
    """

    def __init__(self, loop: LoopClosure):
        self.loop = loop
        d = loop.independent.size
        self.d = d
        self._pairs = _multisets(d, 2)
        self._triples = _multisets(d, 3)

    def first(self, q, J=None):
        """G (T, n, d) and J_w⁻¹ (T, r, r) at closed poses q (J (T, r, n) if known)."""
        return self.loop.velocity_map(q, J)

    def taylor(self, q, G, Jw_inv, dirs, order: int) -> np.ndarray:
        """Taylor coefficients (order + 1, T, D, n) of q(y + εa) along dirs (T, D, d), by
        the compiled kernel (the oracle is
        :func:`lienewton.dynamics.loop_reference.implicit_taylor`)."""
        return self.loop.compiled().taylor(q, G, Jw_inv, dirs, order)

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
        c = self.taylor(q, G, Jw_inv, np.stack(dirs, axis=1), order)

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
