"""Compiled loop kernels: the implicit Taylor coefficients and the loop-closing Newton solve.

Every function here works on plain arrays;
:class:`lienewton.dynamics.loop_compiled.CompiledLoops` packs a
:class:`lienewton.dynamics.loops.LoopClosure` into them and picks the threads.

Taylor coefficients (the one production path of
:meth:`lienewton.dynamics.loop_taylor.LoopDerivatives.derivatives`), one compiled pass per
direction.  The oracle :func:`lienewton.dynamics.loop_reference.implicit_taylor`
recomputes the residual's Taylor series from scratch for every order.  Here the orders
are filled in one sweep: the m-th coefficient of h depends on c_m only through J c_m,
which enters the twists' (m−1)-th coefficient as Σ_{j ⪯ k} S_j · m c_{m,j} (eq. 80's
Jacobian columns).  So coefficient m is computed with c_m = 0, the dependent part solved
as c_m = −J_w⁻¹ h_m, and the twist, anchor and rotation coefficients of order m are
corrected by that increment; nothing is recomputed.  Tested against the oracle in
tests/test_closed_chain_derivatives.py.

Loop solve (the one production path of :meth:`lienewton.dynamics.loops.LoopClosure.solve`):
the residuals and Jacobians of :class:`~lienewton.dynamics.loops.LoopClosure` (same
formulas) and Newton's method with continuation, per sample; the scratch arrays are made
once per call, so a Newton iteration allocates nothing.

Written for numba's compile time as well as for speed (measured per dispatcher with
numba's event timers): arrays are copied element by element, never by an array-valued
assignment such as ``Tb[:, :] = offsets[e, side]``, for which numba compiles its
broadcasting code with string-formatted errors (2.4 s, most of what ``_anchor`` and so
``_newton_samples`` took); helpers are called with variables, not literal integers, since
numba compiles a helper once per literal value (``_anchor`` three times, for side 0, 1 and
a variable).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from lienewton.solvers.jit import as_f64, as_i64, helper, kernel

# Plain ``@kernel`` helpers, not ``inline="always"``: numba's IR inlining only slowed
# compilation (see dynamics/fast_kernel.py).


@helper
def _bracket_acc(x, y, scale, out):
    """out += scale · [x, y] for twists (ω, v)."""
    out[0] += scale * (x[1] * y[2] - x[2] * y[1])
    out[1] += scale * (x[2] * y[0] - x[0] * y[2])
    out[2] += scale * (x[0] * y[1] - x[1] * y[0])
    out[3] += scale * (x[1] * y[5] - x[2] * y[4] + x[4] * y[2] - x[5] * y[1])
    out[4] += scale * (x[2] * y[3] - x[0] * y[5] + x[5] * y[0] - x[3] * y[2])
    out[5] += scale * (x[0] * y[4] - x[1] * y[3] + x[3] * y[1] - x[4] * y[0])


@helper
def _point_step(Vf, p, m, out):
    """out = (Σ_{i<m} ω_i × p_{m−1−i} + v_{m−1}) / m, coefficient m of a body point."""
    for a in range(3):
        out[a] = Vf[m - 1, 3 + a]
    for i in range(m):
        w = Vf[i]
        x = p[m - 1 - i]
        out[0] += w[1] * x[2] - w[2] * x[1]
        out[1] += w[2] * x[0] - w[0] * x[2]
        out[2] += w[0] * x[1] - w[1] * x[0]
    for a in range(3):
        out[a] /= m


@helper
def _rot_step(Vf, R, m, out):
    """out = Σ_{i<m} [ω_i] R_{m−1−i} / m, coefficient m of a body rotation."""
    for a in range(3):
        for b in range(3):
            out[a, b] = 0.0
    for i in range(m):
        w = Vf[i]
        X = R[m - 1 - i]
        for b in range(3):
            out[0, b] += w[1] * X[2, b] - w[2] * X[1, b]
            out[1, b] += w[2] * X[0, b] - w[0] * X[2, b]
            out[2, b] += w[0] * X[1, b] - w[1] * X[0, b]
    for a in range(3):
        for b in range(3):
            out[a, b] /= m


@kernel
def _taylor(parent, S, c1, Jw_inv, dep, eq_kind, eq_frames, P0, R0, relrot, row_sel, order, out):
    """Coefficients 2…order of q along every direction.

    Args:
        parent (n,); S (T, n, 6) space screws; c1 (T, D, n) first coefficients;
        Jw_inv (T, r, r); dep (nw,) dependent joints; eq_kind (ne,) 0 connect, 1 weld;
        eq_frames (ne, 2) joint frames moving body1 and body2 (−1: world);
        P0 (T, ne, 2, 3) the anchors a₁, a₂; R0 (T, ne, 2, 3, 3) rotations R₁, R₂;
        relrot (ne, 3, 3); row_sel (r,) selected rows of the stacked residual.
        out (order + 1, T, D, n) receives the coefficients (entries 0, 1 untouched).
    """
    T, n = S.shape[0], S.shape[1]
    D = c1.shape[1]
    ne = eq_kind.shape[0]
    M = order
    nrow = 0
    for e in range(ne):
        nrow += 3 if eq_kind[e] == 0 else 6
    r = row_sel.shape[0]
    s = np.zeros((n, M, 6))
    V = np.zeros((n, M, 6))
    Pinc = np.zeros((n, 6))
    c = np.zeros((M + 1, n))
    pts = np.zeros((ne, 2, M + 1, 3))
    rots = np.zeros((ne, 2, M + 1, 3, 3))
    hall = np.zeros(nrow)
    hsel = np.zeros(r)
    zero = np.zeros((M, 6))
    tmp3 = np.zeros(3)
    tmp33 = np.zeros((3, 3))
    E = np.zeros((3, 3))
    for t in range(T):
        for k in range(n):
            for a in range(6):
                s[k, 0, a] = S[t, k, a]
        for e in range(ne):
            for side in range(2):
                for a in range(3):
                    pts[e, side, 0, a] = P0[t, e, side, a]
                    for b in range(3):
                        rots[e, side, 0, a, b] = R0[t, e, side, a, b]
        for dd in range(D):
            c[:] = 0.0
            for k in range(n):
                c[1, k] = c1[t, dd, k]
            for m in range(1, M + 1):
                # twists' coefficient m−1 (with c_m's dependent part still zero)
                for k in range(n):
                    p = parent[k]
                    Vp = zero if p < 0 else V[p]
                    if m >= 2:
                        s[k, m - 1] = 0.0
                        for i in range(m - 1):
                            _bracket_acc(Vp[i], s[k, m - 2 - i], 1.0 / (m - 1), s[k, m - 1])
                    for a in range(6):
                        V[k, m - 1, a] = Vp[m - 1, a]
                    for i in range(m):
                        f = (m - i) * c[m - i, k]
                        if f != 0.0:
                            for a in range(6):
                                V[k, m - 1, a] += s[k, i, a] * f
                # anchors and rotations, coefficient m
                for e in range(ne):
                    for side in range(2):
                        fr = eq_frames[e, side]
                        if fr < 0:
                            pts[e, side, m] = 0.0
                            rots[e, side, m] = 0.0
                        else:
                            _point_step(V[fr], pts[e, side], m, pts[e, side, m])
                            _rot_step(V[fr], rots[e, side], m, rots[e, side, m])
                if m == 1:
                    continue
                # residual coefficient m: Σ_i R₁,iᵀ (a₂ − a₁)_{m−i}; weld: vee of R₁ᵀR₂R_relᵀ
                row = 0
                for e in range(ne):
                    for a in range(3):
                        acc = 0.0
                        for i in range(m + 1):
                            for b in range(3):
                                acc += rots[e, 0, i, b, a] * (
                                    pts[e, 1, m - i, b] - pts[e, 0, m - i, b]
                                )
                        hall[row + a] = acc
                    row += 3
                    if eq_kind[e] == 1:
                        tmp33[:] = 0.0
                        for i in range(m + 1):
                            for a in range(3):
                                for b in range(3):
                                    acc = 0.0
                                    for l in range(3):
                                        acc += rots[e, 0, i, l, a] * rots[e, 1, m - i, l, b]
                                    tmp33[a, b] += acc
                        for a in range(3):  # E = (R₁ᵀR₂)_m R_relᵀ
                            for b in range(3):
                                acc = 0.0
                                for l in range(3):
                                    acc += tmp33[a, l] * relrot[e, b, l]
                                E[a, b] = acc
                        hall[row] = 0.5 * (E[2, 1] - E[1, 2])
                        hall[row + 1] = 0.5 * (E[0, 2] - E[2, 0])
                        hall[row + 2] = 0.5 * (E[1, 0] - E[0, 1])
                        row += 3
                for i in range(r):
                    hsel[i] = hall[row_sel[i]]
                for i in range(r):
                    acc = 0.0
                    for j in range(r):
                        acc += Jw_inv[t, i, j] * hsel[j]
                    c[m, dep[i]] = -acc
                # correct the order-m coefficients by the increment of c_m
                for k in range(n):
                    p = parent[k]
                    f = m * c[m, k]
                    for a in range(6):
                        Pinc[k, a] = (0.0 if p < 0 else Pinc[p, a]) + s[k, 0, a] * f
                        V[k, m - 1, a] += Pinc[k, a]
                for e in range(ne):
                    for side in range(2):
                        fr = eq_frames[e, side]
                        if fr < 0:
                            continue
                        w = Pinc[fr]
                        x = pts[e, side, 0]
                        tmp3[0] = w[1] * x[2] - w[2] * x[1] + w[3]
                        tmp3[1] = w[2] * x[0] - w[0] * x[2] + w[4]
                        tmp3[2] = w[0] * x[1] - w[1] * x[0] + w[5]
                        for a in range(3):
                            pts[e, side, m, a] += tmp3[a] / m
                        X = rots[e, side, 0]
                        for b in range(3):
                            rots[e, side, m, 0, b] += (w[1] * X[2, b] - w[2] * X[1, b]) / m
                            rots[e, side, m, 1, b] += (w[2] * X[0, b] - w[0] * X[2, b]) / m
                            rots[e, side, m, 2, b] += (w[0] * X[1, b] - w[1] * X[0, b]) / m
            for m in range(2, M + 1):
                for k in range(n):
                    out[m, t, dd, k] = c[m, k]


@kernel(parallel=True)
def _taylor_chunks(parent, S, c1, Jw_inv, dep, eq_kind, eq_frames, P0, R0, relrot, row_sel,
                   order, out, nchunks):  # fmt: skip
    """:func:`_taylor` on ``nchunks`` contiguous blocks of samples, one thread each."""
    T = S.shape[0]
    size = (T + nchunks - 1) // nchunks
    for c in nb.prange(nchunks):
        lo, hi = c * size, min(T, (c + 1) * size)
        if lo < hi:
            _taylor(parent, S[lo:hi], c1[lo:hi], Jw_inv[lo:hi], dep, eq_kind, eq_frames,
                    P0[lo:hi], R0[lo:hi], relrot, row_sel, order, out[:, lo:hi])  # fmt: skip


# Below this many (sample, direction) pairs per thread, threads cost more than they save
# (read at call time by CompiledLoops.taylor, so a test may lower it).
MIN_PAIRS_PER_THREAD = 1024


def implicit_taylor_fast(loop, q, G, Jw_inv, dirs, order: int) -> np.ndarray:
    """Taylor coefficients of q(y + εa) of a :class:`~lienewton.dynamics.loops.LoopClosure`
    ``loop``, compiled: as the oracle :func:`lienewton.dynamics.loop_reference.implicit_taylor`,
    (order + 1, T, D, n)."""
    return loop.compiled().taylor(q, G, Jw_inv, dirs, order)


# --- compiled residual, Jacobian and Newton solve (LoopClosure.solve) -----------------


@helper
def _mul44(A, B, out):
    """out = A B for rigid transforms (last row 0 0 0 1)."""
    for i in range(3):
        for j in range(4):
            acc = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
            out[i, j] = acc + (A[i, 3] if j == 3 else 0.0)
    out[3, 0] = out[3, 1] = out[3, 2] = 0.0
    out[3, 3] = 1.0


@helper
def _pose_chain(parent, screw, home, q, Tw, S, E, f):
    """Frame poses Tw (n, 4, 4) and space screws S (n, 6) at q (eqs. 12–14, 80).

    E, f: (4, 4) scratch.
    """
    n = q.shape[0]
    for k in range(n):
        w0, w1, w2 = screw[k, 0], screw[k, 1], screw[k, 2]
        v0, v1, v2 = screw[k, 3], screw[k, 4], screw[k, 5]
        th = q[k]
        for a in range(4):
            for b in range(4):
                E[a, b] = 1.0 if a == b else 0.0
        if w0 * w0 + w1 * w1 + w2 * w2 > 0.0:
            s, c = np.sin(th), np.cos(th)
            # W = [w] (in the scratch f, free until the product below), W² = w wᵀ − I for
            # a unit w; an array, not a tuple of tuples, which numba indexes at run time
            # only through a copy of the whole tuple
            f[0, 0], f[0, 1], f[0, 2] = 0.0, -w2, w1
            f[1, 0], f[1, 1], f[1, 2] = w2, 0.0, -w0
            f[2, 0], f[2, 1], f[2, 2] = -w1, w0, 0.0
            for a in range(3):
                pa = 0.0
                for b in range(3):
                    W2 = screw[k, a] * screw[k, b] - (1.0 if a == b else 0.0)
                    E[a, b] = (1.0 if a == b else 0.0) + s * f[a, b] + (1 - c) * W2
                    P = (th if a == b else 0.0) + (1 - c) * f[a, b] + (th - s) * W2
                    pa += P * screw[k, 3 + b]
                E[a, 3] = pa
        else:
            E[0, 3], E[1, 3], E[2, 3] = v0 * th, v1 * th, v2 * th
        p = parent[k]
        if p < 0:
            _mul44(home[k], E, Tw[k])
        else:
            _mul44(home[k], E, f)
            _mul44(Tw[p], f, Tw[k])
        R = Tw[k]
        ws0 = R[0, 0] * w0 + R[0, 1] * w1 + R[0, 2] * w2
        ws1 = R[1, 0] * w0 + R[1, 1] * w1 + R[1, 2] * w2
        ws2 = R[2, 0] * w0 + R[2, 1] * w1 + R[2, 2] * w2
        vs0 = R[0, 0] * v0 + R[0, 1] * v1 + R[0, 2] * v2
        vs1 = R[1, 0] * v0 + R[1, 1] * v1 + R[1, 2] * v2
        vs2 = R[2, 0] * v0 + R[2, 1] * v1 + R[2, 2] * v2
        px, py, pz = R[0, 3], R[1, 3], R[2, 3]
        S[k, 0], S[k, 1], S[k, 2] = ws0, ws1, ws2
        S[k, 3] = vs0 + py * ws2 - pz * ws1
        S[k, 4] = vs1 + pz * ws0 - px * ws2
        S[k, 5] = vs2 + px * ws1 - py * ws0


@helper
def _anchor(Tw, eq_frames, offsets, locals_, e, side, Tb, p):
    """Loop e's body ``side`` (0: body1, 1: body2): its pose Tb (4, 4) and the world
    position p (3,) of its anchor (body1: the anchor or the weld target; body2: anchor2)."""
    fr = eq_frames[e, side]
    if fr < 0:
        for a in range(4):
            for b in range(4):
                Tb[a, b] = offsets[e, side, a, b]
    else:
        _mul44(Tw[fr], offsets[e, side], Tb)
    for a in range(3):
        acc = Tb[a, 3]
        for b in range(3):
            acc += Tb[a, b] * locals_[e, side, b]
        p[a] = acc


@helper
def _residual_jacobian(Tw, S, eq_kind, eq_frames, offsets, locals_, relrot, masks, hall, Jall,
                       Tb, v3, m33):  # fmt: skip
    """All loop rows h (nrow,) and ∂h/∂q (nrow, n), as LoopClosure._residual_all and
    _jacobian_all (same formulas).  Scratch, so that a Newton iteration allocates
    nothing: Tb (2, 4, 4), v3 (5, 3), m33 (2, 3, 3)."""
    n = S.shape[0]
    a1, a2, dl, dp, u = v3[0], v3[1], v3[2], v3[3], v3[4]
    Em, M12 = m33[0], m33[1]
    row = 0
    for e in range(eq_kind.shape[0]):
        # both sides by one loop: a literal side (0, 1) would compile _anchor once per value
        for side in range(2):
            _anchor(Tw, eq_frames, offsets, locals_, e, side, Tb[side], v3[side])
        for a in range(3):
            dl[a] = a2[a] - a1[a]
        for a in range(3):  # R₁ᵀ Δ
            hall[row + a] = Tb[0, 0, a] * dl[0] + Tb[0, 1, a] * dl[1] + Tb[0, 2, a] * dl[2]
        for k in range(n):
            m1, m2 = masks[e, 0, k], masks[e, 1, k]
            w0, w1, w2 = S[k, 0], S[k, 1], S[k, 2]
            v0, v1, v2 = S[k, 3], S[k, 4], S[k, 5]
            # m2 (ω × a₂ + v) − m1 (ω × a₁ + v) − m1 ω × Δ
            x0 = m2 * a2[0] - m1 * a1[0] - m1 * dl[0]
            x1 = m2 * a2[1] - m1 * a1[1] - m1 * dl[1]
            x2 = m2 * a2[2] - m1 * a1[2] - m1 * dl[2]
            dm = m2 - m1
            dp[0] = w1 * x2 - w2 * x1 + dm * v0
            dp[1] = w2 * x0 - w0 * x2 + dm * v1
            dp[2] = w0 * x1 - w1 * x0 + dm * v2
            for a in range(3):
                Jall[row + a, k] = Tb[0, 0, a] * dp[0] + Tb[0, 1, a] * dp[1] + Tb[0, 2, a] * dp[2]
        row += 3
        if eq_kind[e] == 1:
            for a in range(3):  # R₁ᵀR₂
                for b in range(3):
                    M12[a, b] = Tb[0, 0, a] * Tb[1, 0, b] + Tb[0, 1, a] * Tb[1, 1, b] + (
                        Tb[0, 2, a] * Tb[1, 2, b]
                    )
            for a in range(3):  # E = R₁ᵀR₂R_relᵀ
                for b in range(3):
                    Em[a, b] = M12[a, 0] * relrot[e, b, 0] + M12[a, 1] * relrot[e, b, 1] + (
                        M12[a, 2] * relrot[e, b, 2]
                    )
            hall[row] = 0.5 * (Em[2, 1] - Em[1, 2])
            hall[row + 1] = 0.5 * (Em[0, 2] - Em[2, 0])
            hall[row + 2] = 0.5 * (Em[1, 0] - Em[0, 1])
            for k in range(n):
                dm = masks[e, 1, k] - masks[e, 0, k]
                if dm == 0.0:
                    Jall[row, k] = Jall[row + 1, k] = Jall[row + 2, k] = 0.0
                    continue
                for a in range(3):  # u = R₁ᵀω_k (c₂ − c₁)
                    u[a] = dm * (
                        Tb[0, 0, a] * S[k, 0] + Tb[0, 1, a] * S[k, 1] + Tb[0, 2, a] * S[k, 2]
                    )
                # vee-skew part of [u] E
                for a in range(3):
                    b, c = (a + 1) % 3, (a + 2) % 3
                    # ([u]E)[c, b] − ([u]E)[b, c]
                    ucb = u[(c + 1) % 3] * Em[(c + 2) % 3, b] - u[(c + 2) % 3] * Em[(c + 1) % 3, b]
                    ubc = u[(b + 1) % 3] * Em[(b + 2) % 3, c] - u[(b + 2) % 3] * Em[(b + 1) % 3, c]
                    Jall[row + a, k] = 0.5 * (ucb - ubc)
            row += 3


@helper
def _evaluate(parent, screw, home, eq_kind, eq_frames, offsets, locals_, relrot, masks, rows,
              dep, q, w, Tw, S, E, f, Tb, v3, m33, hall, Jall, h, Jw):  # fmt: skip
    """At q with q[dep] = w: all rows (hall, Jall), and the selected h and J_w (the rest
    scratch, see :func:`_residual_jacobian`)."""
    r = rows.shape[0]
    for i in range(r):
        q[dep[i]] = w[i]
    _pose_chain(parent, screw, home, q, Tw, S, E, f)
    _residual_jacobian(Tw, S, eq_kind, eq_frames, offsets, locals_, relrot, masks, hall, Jall,
                       Tb, v3, m33)  # fmt: skip
    for i in range(r):
        h[i] = hall[rows[i]]
        for j in range(r):
            Jw[i, j] = Jall[rows[i], dep[j]]


@kernel
def _lu_solve(A, b, LU, x):
    """x = A⁻¹ b for a small square A by LU with partial pivoting; returns |det A| (0 when
    a pivot vanishes, and x is then meaningless).

    The operations and their order are those of LAPACK's unblocked dgetf2/dgetrs (the
    solve and det that np.linalg called here before may round differently, tested equal
    to 1e-12 relative in tests/test_cold_start.py); written out because numba's np.linalg
    wrappers made up much of this file's compile time.  LU (r, r) is scratch.
    """
    r = A.shape[0]
    for i in range(r):
        x[i] = b[i]
        for j in range(r):
            LU[i, j] = A[i, j]
    det = 1.0
    for k in range(r):
        p = k
        big = abs(LU[k, k])
        for i in range(k + 1, r):
            if abs(LU[i, k]) > big:
                big = abs(LU[i, k])
                p = i
        if p != k:
            for j in range(r):
                LU[k, j], LU[p, j] = LU[p, j], LU[k, j]
            x[k], x[p] = x[p], x[k]
        piv = LU[k, k]
        det *= piv
        if piv == 0.0:
            return 0.0
        inv = 1.0 / piv
        for i in range(k + 1, r):
            LU[i, k] *= inv
        for j in range(k + 1, r):
            c = LU[k, j]
            if c != 0.0:
                for i in range(k + 1, r):
                    LU[i, j] -= LU[i, k] * c
    for j in range(r):  # L y = P b, unit lower triangle, by columns
        if x[j] != 0.0:
            for i in range(j + 1, r):
                x[i] -= x[j] * LU[i, j]
    for j in range(r - 1, -1, -1):  # U x = y, by columns
        if x[j] != 0.0:
            x[j] /= LU[j, j]
            for i in range(j):
                x[i] -= x[j] * LU[i, j]
    return abs(det)


@kernel
def _newton_samples(parent, screw, home, eq_kind, eq_frames, offsets, locals_, relrot,
                    masks, nrow, rows, indep, dep, y, w0, sequential, y_start, max_step, tol,
                    max_iter, q_out, err_out, J_out):  # fmt: skip
    """Newton on h(y_t, w) = 0 per sample; one more step after ‖h‖ < tol.

    ``sequential``: continuation in time.  The path from the last solved point (the first:
    (y_start, w0[0])) to y_t is cut into straight sub-steps of at most ``max_step`` in every
    independent joint; each starts from the first-order prediction w + G_w Δy and is
    solved by Newton, so coarse samples cannot jump to another assembly mode.  Otherwise
    every sample starts from w0[t].  err_out[t] = ‖h‖ on success, −1 − ‖h‖ (< 0) where
    Newton did not converge or J_w is singular; later samples are then skipped.  J_out[t]
    (r, n) receives the selected rows of ∂h/∂q at the solution.
    Returns the first failing sample, or −1.
    """
    T = y.shape[0]
    n = parent.shape[0]
    r = rows.shape[0]
    d = indep.shape[0]
    Tw = np.zeros((n, 4, 4))
    S = np.zeros((n, 6))
    E = np.zeros((4, 4))
    f = np.zeros((4, 4))
    Tb = np.zeros((2, 4, 4))
    v3 = np.zeros((5, 3))
    m33 = np.zeros((2, 3, 3))
    h = np.zeros(r)
    Jw = np.zeros((r, r))
    Jy_dy = np.zeros(r)
    LU = np.zeros((r, r))
    dw = np.zeros(r)
    hall = np.zeros(nrow)
    Jall = np.zeros((nrow, n))
    q = np.zeros(n)
    w = np.zeros(r)
    y_prev = np.zeros(d)
    for i in range(r):
        w[i] = w0[0, i]
    for i in range(d):
        y_prev[i] = y_start[i]
    ys = np.zeros(d)
    for t in range(T):
        nsub = 1
        if sequential:
            big = 0.0
            for i in range(d):
                big = max(big, abs(y[t, i] - y_prev[i]))
            nsub = max(1, int(np.ceil(big / max_step)))
        else:
            for i in range(r):
                w[i] = w0[t, i]
        ok = False
        nrm = np.inf
        for sub in range(1, nsub + 1):
            for i in range(d):
                ys[i] = y_prev[i] + (y[t, i] - y_prev[i]) * sub / nsub if sequential else y[t, i]
                q[indep[i]] = ys[i]
            if sequential and nsub > 1:  # predictor: J_w δw = −J_y δy at the last point
                for i in range(d):
                    q[indep[i]] = ys[i] - (y[t, i] - y_prev[i]) / nsub
                _evaluate(parent, screw, home, eq_kind, eq_frames, offsets, locals_, relrot,
                          masks, rows, dep, q, w, Tw, S, E, f, Tb, v3, m33, hall, Jall, h,
                          Jw)  # fmt: skip
                for i in range(r):
                    acc = 0.0
                    for j in range(d):
                        acc += Jall[rows[i], indep[j]] * (y[t, j] - y_prev[j]) / nsub
                    Jy_dy[i] = -acc
                if _lu_solve(Jw, Jy_dy, LU, dw) > 1e-300:
                    for i in range(r):
                        w[i] += dw[i]
                for i in range(d):
                    q[indep[i]] = ys[i]
            extra = 1
            ok = False
            for _ in range(max_iter):
                _evaluate(parent, screw, home, eq_kind, eq_frames, offsets, locals_, relrot,
                          masks, rows, dep, q, w, Tw, S, E, f, Tb, v3, m33, hall, Jall, h,
                          Jw)  # fmt: skip
                nrm = 0.0
                for i in range(r):
                    nrm += h[i] * h[i]
                nrm = np.sqrt(nrm)
                if not np.isfinite(nrm):
                    break
                if nrm < tol:
                    if extra == 0:
                        ok = True
                        break
                    extra -= 1
                # a singular J_w ends the solve (the caller names the sample)
                if _lu_solve(Jw, h, LU, dw) < 1e-300:
                    break
                for i in range(r):
                    w[i] -= dw[i]
            if not ok:
                break
        for i in range(r):
            q[dep[i]] = w[i]
            for j in range(n):
                J_out[t, i, j] = Jall[rows[i], j]
        for j in range(n):
            q_out[t, j] = q[j]
        if not ok:
            err_out[t] = -1.0 - (nrm if np.isfinite(nrm) else 1e300)
            return t
        err_out[t] = nrm
        for i in range(d):
            y_prev[i] = y[t, i]
    return -1


@kernel
def _zero_order(parent, screw, home, eq_frames, offsets, locals_, q, S, P0, R0):
    """Space screws S (T, n, 6), anchors P0 (T, ne, 2, 3) and rotations R0 (T, ne, 2, 3, 3)
    of both bodies of every loop at the poses q (T, n)."""
    T, n = q.shape
    Tw = np.zeros((n, 4, 4))
    E = np.zeros((4, 4))
    f = np.zeros((4, 4))
    Tb = np.zeros((4, 4))
    for t in range(T):
        _pose_chain(parent, screw, home, q[t], Tw, S[t], E, f)
        for e in range(eq_frames.shape[0]):
            for side in range(2):
                _anchor(Tw, eq_frames, offsets, locals_, e, side, Tb, P0[t, e, side])
                for a in range(3):
                    for b in range(3):
                        R0[t, e, side, a, b] = Tb[a, b]


def warm_signatures(parallel: bool) -> list[tuple]:
    """(kernel, argument types) of every call
    :class:`lienewton.dynamics.loop_compiled.CompiledLoops` makes; with
    ``parallel`` the multithreaded Taylor kernel too.  Types of tiny stand-ins built
    by the same normalisers."""
    z = np.zeros
    f, i = (lambda *shape: as_f64(z(shape))), (lambda *shape: as_i64(z(shape, np.int64)))
    model = (i(1), f(1, 6), f(1, 4, 4))
    loops = (i(1), i(1, 2), f(1, 2, 4, 4), f(1, 2, 3), f(1, 3, 3), f(1, 2, 1))
    kinds, frames, offsets, locals_, relrot, masks = loops
    newton = (*model, *loops, 3, i(1), i(1), i(1), f(1, 1), f(1, 1), True, f(1), 1.0, 1e-13,
              30, f(1, 1), f(1), f(1, 1, 1))  # fmt: skip
    zero = (*model, frames, offsets, locals_, f(1, 1), f(1, 1, 6), f(1, 1, 2, 3),
            f(1, 1, 2, 3, 3))  # fmt: skip
    taylor = (model[0], f(1, 1, 6), f(1, 1, 1), f(1, 1, 1), i(1), kinds, frames,
              f(1, 1, 2, 3), f(1, 1, 2, 3, 3), relrot, i(1), 2, f(3, 1, 1, 1))  # fmt: skip
    types = lambda args: tuple(nb.typeof(a) for a in args)  # noqa: E731
    out = [(_newton_samples, types(newton)), (_zero_order, types(zero)),
           (_taylor, types(taylor))]  # fmt: skip
    if parallel:
        out.append((_taylor_chunks, types((*taylor, 1))))
    return out
