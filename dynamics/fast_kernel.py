"""Compiled kernels of the fast path: inverse dynamics, first derivatives, λ-contraction.

Same quantities as :mod:`lienewton.dynamics.reference` (which is its test oracle), but
computed per sample in compiled code, in the *space frame* of the paper's
appendix rather than in body frames, because there every derivative with
respect to q_j is a Lie bracket with the space-frame screw S_j (eqs. 81, 84):
moving q_j turns the whole subtree of j rigidly about S_j.  A twist x in that
subtree changes by ad_{S_j} x plus a *deviation* that is the same for the
whole subtree, and dot products of twists with wrenches are invariant under
the rigid part.  Derivatives then reduce to O(1) work per ancestor–descendant
pair on composite (subtree-summed) quantities, instead of pushing 3n tangents
through the recursion.

Space-frame recursion (everything expressed at the world origin):
    S_k = Ad_{T_k} S_k^body,  v_k = v_λ + S_k q̇_k,
    a_k = a_λ + S_k q̈_k + ad_{v_k} S_k q̇_k,  a_{-1} = (0, −g)       (eqs. 22–23)
    f_i = I_i a_i − ad*_{v_i} I_i v_i,  F_k = Σ_{i ⪰ k} f_i,  τ_k = S_kᵀ F_k  (24–25)

First derivatives (composites I^C_k, h^C_k = Σ I_i v_i, K^C_k = Σ (I_i ad_{v_i}
+ ad*_{v_i} I_i), and B^C = −K^C − H(h^C) with ad*_u h = H(h) u):
    Δv_j = ad_{v_j} S_j,   α_j = −ad_{S_j} a_λ(j) − ad_{Δv_j} v_λ(j)
    ∂τ_k/∂q_j  = S_kᵀ (I^C_m α_j + B^C_m Δv_j) [− S_kᵀ ad*_{S_j} F_j if k ≺ j]
    ∂τ_k/∂q̇_j  = S_kᵀ (I^C_m 2Δv_j + B^C_m S_j)
    ∂τ_k/∂q̈_j  = S_kᵀ I^C_m S_j
with m = k when k is in the subtree of j and m = j when k is a strict ancestor.

K = I ad_x + (I ad_x)ᵀ of one spatial inertia I = [[I_o, [c]], [[c]ᵀ, m]] (c the first
moment m·p_com) is [[K₁₁, [κ]], [[κ]ᵀ, 0]] with the symmetric K₁₁ = I_o[ω] − [ω]I_o +
c uᵀ + u cᵀ − 2(c·u)·1 and κ = c × ω − m u, x = (ω, u): 9 numbers, summed over a
subtree like the inertias, and K y costs 24 products instead of a 6×6 product.

Second-order contraction: s = Σ_k λ_k τ_k = Σ_i ψ_iᵀ f_i with ψ_k = ψ_λ + S_k λ_k
(a "velocity" driven by λ).  Its gradient is O(n):
    ∂s/∂q_k  = −(ad_{S_k} ψ_k)ᵀ F_k + α_kᵀ P_k + Δv_kᵀ Q_k
    ∂s/∂q̇_k  = 2 Δv_kᵀ P_k + S_kᵀ Q_k,     ∂s/∂q̈_k = S_kᵀ P_k
with P = Σ I_i ψ_i and Q = Σ (ad*_{ψ_i} h_i − ad*_{v_i} I_i ψ_i − I_i ad_{v_i} ψ_i),
and the Hessian Σ_k λ_k ∂²τ_k/∂x² is the forward-mode derivative of that
gradient along q_m and q̇_m.  Joint passive terms are linear, so they add to the
first derivatives only.

What the contraction computes, and what it takes from symmetry (the Hessian of the scalar
s is symmetric): along q_m and q̇_m only the tangents of m's own composites F_m, P_m,
Q_m are formed (O(1) each, the full tangent of F_m along q_m being the first-order column
vector already at hand), and only the rows of m and of its ancestors a are dotted with
them (ancestor rows see m's subtree move rigidly, so the tangent of a's composites is
that of m's).  The rows of m's strict descendants k come from symmetry,
H[(k, ·), (m, ·)] = H[(m, ·), (k, ·)], except the q̈ rows, which are one dot product,
H[(k, q̈), (m, q)] = −(I^C_k S_k)ᵀ ad_{S_m} ψ_m; the q̈ columns are the q̈ rows
transposed, and the q̇–q̈ and q̈–q̈ blocks vanish.  Every pair loop walks the ancestor
chain through ``parent`` (so frames in any parent-before-child order work, and a tree
never visits the pairs of unrelated branches), and the result is exactly symmetric.

The kernels are split by derivative level, so that a caller compiles only what it calls:
:func:`tau_serial` (forward pass), :func:`first_serial` (forward and first derivatives)
and :func:`second_serial` (forward, first derivatives and the contraction), each with a
multithreaded twin ``*_parallel``; the three per-sample passes :func:`_forward`,
:func:`_first` and :func:`_second` are shared, so numba compiles each once.  The small
6-vector helpers are compiled once and inlined by LLVM at every call (``forceinline``,
:func:`lienewton.solvers.jit.kernel`): left to itself LLVM called them, and the
kernels ran 1.2–2.2× slower; numba's ``inline="always"`` would type and lower them again
at every call site, which doubled the compile (measured both ways, see there).

Measured on this 2-core machine while other jobs ran (load 3–5), before/after alternating:
compiling the three serial kernels in a fresh cache took 5.2–6.0 s of CPU against 6.3–6.6 s
for the former single kernel (τ alone 2.3–2.6 s, which includes numba's one-off
allocation code; then first derivatives 1.4–1.5 s, the contraction 1.6–1.8 s).  On serial
chains with T = 256, timed in alternation with Pinocchio's ``computeRNEADerivatives``
looped from Python (first derivatives only): τ, ∂τ/∂x and the contraction took 0.82–0.85×
its time at 7 DOF and 1.28–1.41× at 30 (without the helpers inlined 1.30–1.35× and
1.90–1.98×; the former kernel 2.7–8.0× and 6.3–25×, and 2.55× and 7.24× at load 1.5),
first derivatives 0.48–0.49× and 0.67–0.79× (before: 0.79–0.84× and 0.98–1.84×).  The
former kernel slowed down far more than this one under load.  Zeroing ∂τ/∂x and H only
where a tree leaves entries unset was tried and measured no faster (the zeroing also
brings the output into the cache before the scattered writes).

The wrappers that pack the model, pick the threads and shape the outputs are in
:mod:`lienewton.dynamics.fast`.  Shapes: inputs (T, n); outputs as documented on each
wrapper.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from lienewton.solvers.jit import helper, kernel

# --- small 6-vector kernels (space-frame twists (ω, v), wrenches (m, f)) ------------
# Every scale argument is a float (1.0, not 1), so that each helper has one specialisation.


@helper(inline=True)
def _cross3(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@helper(inline=True)
def _dot6(x, y):
    return x[0] * y[0] + x[1] * y[1] + x[2] * y[2] + x[3] * y[3] + x[4] * y[4] + x[5] * y[5]


@helper(inline=True)
def _ad_acc(x, y, s, out):
    """out += s · ad_x y = s · [x, y]."""
    w0, w1, w2 = _cross3(x[0], x[1], x[2], y[0], y[1], y[2])
    u0, u1, u2 = _cross3(x[0], x[1], x[2], y[3], y[4], y[5])
    r0, r1, r2 = _cross3(x[3], x[4], x[5], y[0], y[1], y[2])
    out[0] += s * w0
    out[1] += s * w1
    out[2] += s * w2
    out[3] += s * (u0 + r0)
    out[4] += s * (u1 + r1)
    out[5] += s * (u2 + r2)


@helper(inline=True)
def _coad_acc(x, F, s, out):
    """out += s · ad*_x F = s · ad_xᵀ F = s · (m × ω + f × v, f × ω)."""
    a0, a1, a2 = _cross3(F[0], F[1], F[2], x[0], x[1], x[2])
    b0, b1, b2 = _cross3(F[3], F[4], F[5], x[3], x[4], x[5])
    c0, c1, c2 = _cross3(F[3], F[4], F[5], x[0], x[1], x[2])
    out[0] += s * (a0 + b0)
    out[1] += s * (a1 + b1)
    out[2] += s * (a2 + b2)
    out[3] += s * c0
    out[4] += s * c1
    out[5] += s * c2


@helper(inline=True)
def _inertia_acc(m, mc, Io, y, s, out):
    """out += s · I y for the spatial inertia (m, first moment m·c, I about the origin)."""
    lx, ly, lz = _cross3(mc[0], mc[1], mc[2], y[0], y[1], y[2])
    ax, ay, az = _cross3(mc[0], mc[1], mc[2], y[3], y[4], y[5])
    out[0] += s * (Io[0, 0] * y[0] + Io[0, 1] * y[1] + Io[0, 2] * y[2] + ax)
    out[1] += s * (Io[1, 0] * y[0] + Io[1, 1] * y[1] + Io[1, 2] * y[2] + ay)
    out[2] += s * (Io[2, 0] * y[0] + Io[2, 1] * y[1] + Io[2, 2] * y[2] + az)
    out[3] += s * (m * y[3] - lx)
    out[4] += s * (m * y[4] - ly)
    out[5] += s * (m * y[5] - lz)


@helper(inline=True)
def _k_acc(m, mc, Io, x, K11, kap):
    """(K₁₁, κ) += those of K = I ad_x + (I ad_x)ᵀ (module docstring) for one inertia."""
    w0, w1, w2 = x[0], x[1], x[2]
    u0, u1, u2 = x[3], x[4], x[5]
    cu = mc[0] * u0 + mc[1] * u1 + mc[2] * u2
    for i in range(3):
        # row i of I_o[ω]: (I_o[ω])_ij = (ω × I_o,i·)_j with I_o symmetric
        x0, x1, x2 = _cross3(w0, w1, w2, Io[i, 0], Io[i, 1], Io[i, 2])
        K11[i, 0] -= x0
        K11[0, i] -= x0
        K11[i, 1] -= x1
        K11[1, i] -= x1
        K11[i, 2] -= x2
        K11[2, i] -= x2
        ci, ui = mc[i], x[3 + i]
        K11[i, 0] += ci * u0 + ui * mc[0]
        K11[i, 1] += ci * u1 + ui * mc[1]
        K11[i, 2] += ci * u2 + ui * mc[2]
        K11[i, i] -= 2 * cu
    k0, k1, k2 = _cross3(mc[0], mc[1], mc[2], w0, w1, w2)
    kap[0] += k0 - m * u0
    kap[1] += k1 - m * u1
    kap[2] += k2 - m * u2


@helper(inline=True)
def _kh_acc(K11, kap, h, y, sk, sh, out):
    """out += sk · K y + sh · ad*_y h, with K = (K₁₁, κ): B y = −K y − ad*_y h is (−1, −1),
    Bᵀ y = −K y + ad*_y h is (−1, 1)."""
    a0, a1, a2 = _cross3(kap[0], kap[1], kap[2], y[3], y[4], y[5])  # κ × y_v
    b0, b1, b2 = _cross3(y[0], y[1], y[2], kap[0], kap[1], kap[2])  # y_ω × κ
    c0, c1, c2 = _cross3(h[0], h[1], h[2], y[0], y[1], y[2])
    d0, d1, d2 = _cross3(h[3], h[4], h[5], y[3], y[4], y[5])
    e0, e1, e2 = _cross3(h[3], h[4], h[5], y[0], y[1], y[2])
    out[0] += sk * (K11[0, 0] * y[0] + K11[0, 1] * y[1] + K11[0, 2] * y[2] + a0) + sh * (c0 + d0)
    out[1] += sk * (K11[1, 0] * y[0] + K11[1, 1] * y[1] + K11[1, 2] * y[2] + a1) + sh * (c1 + d1)
    out[2] += sk * (K11[2, 0] * y[0] + K11[2, 1] * y[1] + K11[2, 2] * y[2] + a2) + sh * (c2 + d2)
    out[3] += sk * b0 + sh * e0
    out[4] += sk * b1 + sh * e1
    out[5] += sk * b2 + sh * e2


# --- per-sample passes ---------------------------------------------------------------


@helper
def _forward(q, qd, qdd, text, mdl, fw, tau):
    """Poses, screws, twists, accelerations, body inertias about the origin, momenta,
    forces and their subtree composites (eqs. 21–25); τ (n,) with the joint passive
    terms minus the external torques ``text``.  ``fw``: see :func:`forward_workspace`."""
    parent, Sb, RM, pM, mass, mcb, Iob, grav, passive = mdl
    f6, f3, f33, Mc, tmp, R3 = fw
    S, V, A, Vp, Ap, DV, Hb, Hc, Fc = f6[0], f6[1], f6[2], f6[3], f6[4], f6[5], f6[6], f6[7], f6[8]
    pw, MCb, MCc = f3[0], f3[1], f3[2]
    Rw, IOb, IOc = f33[0], f33[1], f33[2]
    t3, t4 = tmp[0], tmp[1]
    n = parent.shape[0]
    for k in range(n):
        p = parent[k]
        # B = T_λ M_k  (stored in Rw[k], t4)
        for i in range(3):
            for j in range(3):
                if p >= 0:
                    Rw[k, i, j] = (
                        Rw[p, i, 0] * RM[k, 0, j]
                        + Rw[p, i, 1] * RM[k, 1, j]
                        + Rw[p, i, 2] * RM[k, 2, j]
                    )
                else:
                    Rw[k, i, j] = RM[k, i, j]
            if p >= 0:
                t4[i] = (
                    pw[p, i]
                    + Rw[p, i, 0] * pM[k, 0]
                    + Rw[p, i, 1] * pM[k, 1]
                    + Rw[p, i, 2] * pM[k, 2]
                )
            else:
                t4[i] = pM[k, i]
        # S_k = Ad_B S_k^body: exp(S q) leaves its own screw unchanged
        w0, w1, w2 = Sb[k, 0], Sb[k, 1], Sb[k, 2]
        b0, b1, b2 = Sb[k, 3], Sb[k, 4], Sb[k, 5]
        for i in range(3):
            S[k, i] = Rw[k, i, 0] * w0 + Rw[k, i, 1] * w1 + Rw[k, i, 2] * w2
            t3[i] = Rw[k, i, 0] * b0 + Rw[k, i, 1] * b1 + Rw[k, i, 2] * b2
        c0, c1, c2 = _cross3(t4[0], t4[1], t4[2], S[k, 0], S[k, 1], S[k, 2])
        S[k, 3], S[k, 4], S[k, 5] = t3[0] + c0, t3[1] + c1, t3[2] + c2
        # exp([S] θ) by eqs. 12–14; a slide (ω = 0) is a pure translation
        th = q[k]
        if w0 == 0.0 and w1 == 0.0 and w2 == 0.0:
            for i in range(3):
                for j in range(3):
                    R3[i, j] = 1.0 if i == j else 0.0
            e0, e1, e2 = b0 * th, b1 * th, b2 * th
        else:
            s, c = np.sin(th), np.cos(th)
            for j in range(3):
                # column j of R = 1 + s[w] + (1 − c)[w]², from w × e_j and w × (w × e_j)
                x0, x1, x2 = _cross3(w0, w1, w2, 1.0 if j == 0 else 0.0,
                                     1.0 if j == 1 else 0.0, 1.0 if j == 2 else 0.0)  # fmt: skip
                y0, y1, y2 = _cross3(w0, w1, w2, x0, x1, x2)
                R3[0, j] = (1.0 if j == 0 else 0.0) + s * x0 + (1 - c) * y0
                R3[1, j] = (1.0 if j == 1 else 0.0) + s * x1 + (1 - c) * y1
                R3[2, j] = (1.0 if j == 2 else 0.0) + s * x2 + (1 - c) * y2
            x0, x1, x2 = _cross3(w0, w1, w2, b0, b1, b2)
            y0, y1, y2 = _cross3(w0, w1, w2, x0, x1, x2)
            e0 = th * b0 + (1 - c) * x0 + (th - s) * y0
            e1 = th * b1 + (1 - c) * x1 + (th - s) * y1
            e2 = th * b2 + (1 - c) * x2 + (th - s) * y2
        for i in range(3):
            pw[k, i] = t4[i] + Rw[k, i, 0] * e0 + Rw[k, i, 1] * e1 + Rw[k, i, 2] * e2
        for i in range(3):
            r0 = Rw[k, i, 0] * R3[0, 0] + Rw[k, i, 1] * R3[1, 0] + Rw[k, i, 2] * R3[2, 0]
            r1 = Rw[k, i, 0] * R3[0, 1] + Rw[k, i, 1] * R3[1, 1] + Rw[k, i, 2] * R3[2, 1]
            r2 = Rw[k, i, 0] * R3[0, 2] + Rw[k, i, 1] * R3[1, 2] + Rw[k, i, 2] * R3[2, 2]
            Rw[k, i, 0], Rw[k, i, 1], Rw[k, i, 2] = r0, r1, r2
        # eqs. 22–23 in the space frame; gravity as an upward base acceleration
        for i in range(6):
            if p >= 0:
                Vp[k, i], Ap[k, i] = V[p, i], A[p, i]
            else:
                Vp[k, i] = 0.0
                Ap[k, i] = 0.0 if i < 3 else -grav[i - 3]
            V[k, i] = Vp[k, i] + S[k, i] * qd[k]
            DV[k, i] = 0.0
        _ad_acc(V[k], S[k], 1.0, DV[k])  # Δv_k = ad_{v_k} S_k
        for i in range(6):
            A[k, i] = Ap[k, i] + S[k, i] * qdd[k] + DV[k, i] * qd[k]
        # inertia about the world origin: rotate, then shift by p_k (parallel axes)
        m = mass[k]
        for i in range(3):
            t3[i] = Rw[k, i, 0] * mcb[k, 0] + Rw[k, i, 1] * mcb[k, 1] + Rw[k, i, 2] * mcb[k, 2]
        for i in range(3):
            for j in range(3):
                R3[i, j] = (
                    Rw[k, i, 0] * Iob[k, 0, j]
                    + Rw[k, i, 1] * Iob[k, 1, j]
                    + Rw[k, i, 2] * Iob[k, 2, j]
                )
        px, py, pz = pw[k, 0], pw[k, 1], pw[k, 2]
        cp = t3[0] * px + t3[1] * py + t3[2] * pz
        pp = px * px + py * py + pz * pz
        for i in range(3):
            pi = pw[k, i]
            for j in range(3):
                pj = pw[k, j]
                d = 1.0 if i == j else 0.0
                IOb[k, i, j] = IOc[k, i, j] = (
                    R3[i, 0] * Rw[k, j, 0]
                    + R3[i, 1] * Rw[k, j, 1]
                    + R3[i, 2] * Rw[k, j, 2]
                    + 2 * cp * d
                    - t3[i] * pj
                    - pi * t3[j]
                    + m * (pp * d - pi * pj)
                )
        Mc[k] = m
        for i in range(3):
            MCb[k, i] = MCc[k, i] = t3[i] + m * pw[k, i]
        # body terms h = I v, f = I a − ad*_v h; composites are summed in place below
        for i in range(6):
            Hb[k, i] = 0.0
            Fc[k, i] = 0.0
        _inertia_acc(m, MCb[k], IOb[k], V[k], 1.0, Hb[k])
        _inertia_acc(m, MCb[k], IOb[k], A[k], 1.0, Fc[k])
        _coad_acc(V[k], Hb[k], -1.0, Fc[k])
        for i in range(6):
            Hc[k, i] = Hb[k, i]
    # composites over subtrees, children first; τ_k = S_kᵀ F_k (eq. 25)
    arm, damp, stiff, sref = passive[0], passive[1], passive[2], passive[3]
    for k in range(n - 1, -1, -1):
        tau[k] = (
            _dot6(S[k], Fc[k]) + arm[k] * qdd[k] + damp[k] * qd[k] + stiff[k] * (q[k] - sref[k])
        ) - text[k]
        p = parent[k]
        if p >= 0:
            Mc[p] += Mc[k]
            for i in range(3):
                MCc[p, i] += MCc[k, i]
                for j in range(3):
                    IOc[p, i, j] += IOc[k, i, j]
            for i in range(6):
                Hc[p, i] += Hc[k, i]
                Fc[p, i] += Fc[k, i]


@helper
def _first(mdl, fw, d1, dtau):
    """∂τ/∂x (n, 3n) = [∂τ/∂q, ∂τ/∂q̇, ∂τ/∂q̈] after :func:`_forward`; ``d1`` (see
    :func:`first_workspace`) keeps α, I^C S, B^Cᵀ S, the column vectors w_q, w_q̇ and K^C for
    :func:`_second`.  Every pair (ancestor a, descendant j) is visited once, from j up."""
    parent, passive = mdl[0], mdl[8]
    f6, f3, f33, Mc = fw[0], fw[1], fw[2], fw[3]
    S, V, Ap, Vp, DV, Hc, Fc = f6[0], f6[1], f6[4], f6[3], f6[5], f6[7], f6[8]
    MCb, MCc, IOb, IOc = f3[1], f3[2], f33[1], f33[2]
    g6, K11, kap = d1
    AL, Y1, Y2, Wq, Wqd = g6[0], g6[1], g6[2], g6[3], g6[4]
    mass = mdl[4]
    n = parent.shape[0]
    n2 = 2 * n
    # K^C: body terms, then summed over subtrees (children first)
    for k in range(n):
        K11[k] = 0.0
        kap[k] = 0.0
        _k_acc(mass[k], MCb[k], IOb[k], V[k], K11[k], kap[k])
    for k in range(n - 1, 0, -1):
        p = parent[k]
        if p >= 0:
            for i in range(3):
                kap[p, i] += kap[k, i]
                for j in range(3):
                    K11[p, i, j] += K11[k, i, j]
    dtau[:, :] = 0.0  # pairs in different branches
    arm, damp, stiff = passive[0], passive[1], passive[2]
    for j in range(n):
        # α_j; Y1 = I^C_j S_j and Y2 = B^C_jᵀ S_j (rows of j's own composites);
        # w_q = −ad*_{S_j}F_j + I^C α_j + B^C Δv_j, w_q̇ = I^C 2Δv_j + B^C S_j
        Sj, a_j, y1, y2, wq, wqd = S[j], AL[j], Y1[j], Y2[j], Wq[j], Wqd[j]
        m, c, Io = Mc[j], MCc[j], IOc[j]
        for i in range(6):
            a_j[i] = y1[i] = y2[i] = wq[i] = wqd[i] = 0.0
        _ad_acc(Sj, Ap[j], -1.0, a_j)
        _ad_acc(DV[j], Vp[j], -1.0, a_j)
        _inertia_acc(m, c, Io, Sj, 1.0, y1)
        _kh_acc(K11[j], kap[j], Hc[j], Sj, -1.0, 1.0, y2)
        _coad_acc(Sj, Fc[j], -1.0, wq)
        _inertia_acc(m, c, Io, a_j, 1.0, wq)
        _kh_acc(K11[j], kap[j], Hc[j], DV[j], -1.0, -1.0, wq)
        _inertia_acc(m, c, Io, DV[j], 2.0, wqd)
        _kh_acc(K11[j], kap[j], Hc[j], Sj, -1.0, -1.0, wqd)
        dtau[j, j] = _dot6(Sj, wq) + stiff[j]
        dtau[j, n + j] = _dot6(Sj, wqd) + damp[j]
        dtau[j, n2 + j] = _dot6(Sj, y1) + arm[j]
        a = parent[j]
        while a >= 0:
            # column j on ancestor a's row, and row j on a's column (j in a's subtree)
            dtau[a, j] = _dot6(S[a], wq)
            dtau[a, n + j] = _dot6(S[a], wqd)
            dtau[a, n2 + j] = dtau[j, n2 + a] = _dot6(S[a], y1)  # M is symmetric
            dtau[j, a] = _dot6(y1, AL[a]) + _dot6(y2, DV[a])
            dtau[j, n + a] = 2 * _dot6(y1, DV[a]) + _dot6(y2, S[a])
            a = parent[a]


@helper
def _second(lam, lam_mode, tau, mdl, fw, d1, d2, H):
    """H = Σ_k λ_k ∂²τ_k/∂x² (3n, 3n) after :func:`_first` (module docstring).  With
    ``lam_mode`` 0 the weights λ are ``lam``; with 1, λ_k = 2 lam_k τ_k, the weights of
    Σ_k lam_k τ_k², so one pass gives the Newton terms of a weighted torque cost."""
    parent, mass = mdl[0], mdl[4]
    f6, f3, f33, Mc = fw[0], fw[1], fw[2], fw[3]
    S, V, Ap, Vp, DV, Hb, Hc, Fc = f6[0], f6[1], f6[4], f6[3], f6[5], f6[6], f6[7], f6[8]
    MCb, MCc, IOb, IOc = f3[1], f3[2], f33[1], f33[2]
    g6, K11, kap = d1
    AL, Y1, Wq, Wqd = g6[0], g6[1], g6[3], g6[4]
    h6, K11p, kapp, tmp = d2
    PSI, Pc, Qc, WW = h6[0], h6[1], h6[2], h6[3]
    t0, t1, t2, t3, t4, t5, t6, t7 = tmp[0], tmp[1], tmp[2], tmp[3], tmp[4], tmp[5], tmp[6], tmp[7]
    n = parent.shape[0]
    n2 = 2 * n
    # ψ_k = ψ_λ + S_k λ_k and the λ-composites P = Σ I ψ, Q = Σ Bᵀψ, K_ψ
    for k in range(n):
        p = parent[k]
        lk = 2 * lam[k] * tau[k] if lam_mode == 1 else lam[k]
        for i in range(6):
            PSI[k, i] = (PSI[p, i] if p >= 0 else 0.0) + S[k, i] * lk
            Pc[k, i] = Qc[k, i] = t0[i] = WW[k, i] = 0.0
        m = mass[k]
        _inertia_acc(m, MCb[k], IOb[k], PSI[k], 1.0, Pc[k])  # p = I ψ
        _coad_acc(PSI[k], Hb[k], 1.0, Qc[k])  # Bᵀψ = ad*_ψ h − ad*_v p − I ad_v ψ
        _coad_acc(V[k], Pc[k], -1.0, Qc[k])
        _ad_acc(V[k], PSI[k], 1.0, t0)
        _inertia_acc(m, MCb[k], IOb[k], t0, -1.0, Qc[k])
        K11p[k] = 0.0
        kapp[k] = 0.0
        _k_acc(m, MCb[k], IOb[k], PSI[k], K11p[k], kapp[k])
        _ad_acc(S[k], PSI[k], 1.0, WW[k])  # W_k = ad_{S_k} ψ_k
    for k in range(n - 1, 0, -1):
        p = parent[k]
        if p >= 0:
            for i in range(6):
                Pc[p, i] += Pc[k, i]
                Qc[p, i] += Qc[k, i]
            for i in range(3):
                kapp[p, i] += kapp[k, i]
                for j in range(3):
                    K11p[p, i, j] += K11p[k, i, j]
    H[:, :] = 0.0  # the q̇–q̈ and q̈–q̈ blocks, and pairs in different branches
    for mm in range(n):
        Sm, Wm, DVm = S[mm], WW[mm], DV[mm]
        m, c, Io = Mc[mm], MCc[mm], IOc[mm]
        # deviations (tangent minus the rigid turn about S_m) of m's composites along q_m:
        # dF = I^C α_m + B^C Δv_m = w_q + ad*_{S_m} F_m;  dP = −I^C W_m;
        # dQ = (K_v − H(h)) W_m + (K_ψ − H(P)) Δv_m
        for i in range(6):
            t0[i] = Wq[mm, i]
            t1[i] = t2[i] = t3[i] = t4[i] = t5[i] = t6[i] = t7[i] = 0.0
        _coad_acc(Sm, Fc[mm], 1.0, t0)
        _inertia_acc(m, c, Io, Wm, -1.0, t1)
        _kh_acc(K11[mm], kap[mm], Hc[mm], Wm, 1.0, -1.0, t2)
        _kh_acc(K11p[mm], kapp[mm], Pc[mm], DVm, 1.0, -1.0, t2)
        # deviations of m's own joint quantities along q_m: v_λ none, a_λ −ad_{S_m} a_λ,
        # Δv_m ad_{Δv_m} S_m (t5), W_m −ad_{S_m} W_m (t6), and α_m (t7) from those
        _ad_acc(Sm, Ap[mm], -1.0, t4)
        _ad_acc(DVm, Sm, 1.0, t5)
        _ad_acc(Sm, Wm, -1.0, t6)
        _ad_acc(Sm, t4, -1.0, t7)
        _ad_acc(t5, Vp[mm], -1.0, t7)
        hqq = (
            -_dot6(t6, Fc[mm])
            - _dot6(Wm, t0)
            + _dot6(t7, Pc[mm])
            + _dot6(AL[mm], t1)
            + _dot6(t5, Qc[mm])
            + _dot6(DVm, t2)
        )
        haq = _dot6(Sm, t1)
        # full tangents along q_m (the rigid turn −ad*_{S_m} added), for the ancestors
        for i in range(6):
            t0[i] = Wq[mm, i]
        _coad_acc(Sm, Pc[mm], -1.0, t1)
        _coad_acc(Sm, Qc[mm], -1.0, t2)
        # tangents along q̇_m (no deviation of joint quantities, no rigid turn):
        # dF = w_q̇ (t3), dP = 0, dQ = (K_ψ − H(P)) S_m (t4)
        for i in range(6):
            t3[i] = Wqd[mm, i]
            t4[i] = 0.0
        _kh_acc(K11p[mm], kapp[mm], Pc[mm], Sm, 1.0, -1.0, t4)
        hqv = -_dot6(Wm, t3) + _dot6(DVm, t4)
        H[mm, mm] = hqq
        H[mm, n + mm] = H[n + mm, mm] = hqv
        H[n + mm, n + mm] = _dot6(Sm, t4)
        H[n2 + mm, mm] = haq
        a = parent[mm]
        while a >= 0:
            Sa, Wa, DVa = S[a], WW[a], DV[a]
            # ∂g_a/∂q_m and ∂g_a/∂q̇_m, g = (∂s/∂q, ∂s/∂q̇, ∂s/∂q̈), and their mirrors
            H[a, mm] = H[mm, a] = -_dot6(Wa, t0) + _dot6(AL[a], t1) + _dot6(DVa, t2)
            H[n + a, mm] = H[mm, n + a] = 2 * _dot6(DVa, t1) + _dot6(Sa, t2)
            H[n2 + a, mm] = _dot6(Sa, t1)
            H[a, n + mm] = H[n + mm, a] = -_dot6(Wa, t3) + _dot6(DVa, t4)
            H[n + a, n + mm] = H[n + mm, n + a] = _dot6(Sa, t4)
            # the q̈ row of m on a's column: S_mᵀ dev P_m along q_a
            H[n2 + mm, a] = -_dot6(Y1[mm], Wa)
            a = parent[a]
    # q̈ columns by symmetry
    for j in range(n):
        for i in range(n2):
            H[i, n2 + j] = H[n2 + j, i]


# --- workspaces and batches ------------------------------------------------------------


@helper
def forward_workspace(n):
    """(6-vectors (9, n, 6): S, V, A, v_λ, a_λ, Δv, body h, composite h, composite F;
    3-vectors (3, n, 3): p, body m·c, composite m·c; 3×3 (3, n, 3, 3): R, body I_o,
    composite I_o; composite mass (n,); scratch (2, 3); scratch (3, 3))."""
    return (np.zeros((9, n, 6)), np.zeros((3, n, 3)), np.zeros((3, n, 3, 3)), np.zeros(n),
            np.zeros((2, 3)), np.zeros((3, 3)))  # fmt: skip


@helper
def first_workspace(n):
    """(6-vectors (5, n, 6): α, I^C S, B^Cᵀ S, w_q, w_q̇; K^C as K₁₁ (n, 3, 3), κ (n, 3))."""
    return np.zeros((5, n, 6)), np.zeros((n, 3, 3)), np.zeros((n, 3))


@helper
def second_workspace(n):
    """(6-vectors (4, n, 6): ψ, P, Q, W; K_ψ as K₁₁ (n, 3, 3), κ (n, 3); scratch (8, 6))."""
    return np.zeros((4, n, 6)), np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros((8, 6))


@kernel
def tau_serial(q, qd, qdd, text, mdl, tau):
    """τ (T, n) of every sample."""
    fw = forward_workspace(q.shape[1])
    for t in range(q.shape[0]):
        _forward(q[t], qd[t], qdd[t], text[t], mdl, fw, tau[t])


@kernel
def first_serial(q, qd, qdd, text, mdl, tau, dtau):
    """τ (T, n) and ∂τ/∂x (T, n, 3n) of every sample."""
    n = q.shape[1]
    fw, d1 = forward_workspace(n), first_workspace(n)
    for t in range(q.shape[0]):
        _forward(q[t], qd[t], qdd[t], text[t], mdl, fw, tau[t])
        _first(mdl, fw, d1, dtau[t])


@kernel
def second_serial(q, qd, qdd, text, lam, lam_mode, mdl, tau, dtau, H):
    """τ (T, n), ∂τ/∂x (T, n, 3n) and Σ λ ∂²τ/∂x² (T, 3n, 3n) of every sample."""
    n = q.shape[1]
    fw, d1, d2 = forward_workspace(n), first_workspace(n), second_workspace(n)
    for t in range(q.shape[0]):
        _forward(q[t], qd[t], qdd[t], text[t], mdl, fw, tau[t])
        _first(mdl, fw, d1, dtau[t])
        _second(lam[t], lam_mode, tau[t], mdl, fw, d1, d2, H[t])


# The multithreaded twins: samples in ``nchunks`` contiguous chunks, one workspace per chunk.


@kernel(parallel=True)
def tau_parallel(q, qd, qdd, text, mdl, tau, nchunks):
    T, n = q.shape
    size = (T + nchunks - 1) // nchunks
    for c in nb.prange(nchunks):
        fw = forward_workspace(n)
        for t in range(c * size, min(T, (c + 1) * size)):
            _forward(q[t], qd[t], qdd[t], text[t], mdl, fw, tau[t])


@kernel(parallel=True)
def first_parallel(q, qd, qdd, text, mdl, tau, dtau, nchunks):
    T, n = q.shape
    size = (T + nchunks - 1) // nchunks
    for c in nb.prange(nchunks):
        fw, d1 = forward_workspace(n), first_workspace(n)
        for t in range(c * size, min(T, (c + 1) * size)):
            _forward(q[t], qd[t], qdd[t], text[t], mdl, fw, tau[t])
            _first(mdl, fw, d1, dtau[t])


@kernel(parallel=True)
def second_parallel(q, qd, qdd, text, lam, lam_mode, mdl, tau, dtau, H, nchunks):
    T, n = q.shape
    size = (T + nchunks - 1) // nchunks
    for c in nb.prange(nchunks):
        fw, d1, d2 = forward_workspace(n), first_workspace(n), second_workspace(n)
        for t in range(c * size, min(T, (c + 1) * size)):
            _forward(q[t], qd[t], qdd[t], text[t], mdl, fw, tau[t])
            _first(mdl, fw, d1, dtau[t])
            _second(lam[t], lam_mode, tau[t], mdl, fw, d1, d2, H[t])
