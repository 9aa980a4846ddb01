"""A primal-dual interior-point method for the quadratic program of one SQP step.

Problem (shapes: d, g (N,); A (m, N) CSR, each row within b + 1 consecutive columns as
:mod:`lienewton.solvers.constraints` guarantees; lo, hi (m,); d_lo, d_hi (N,)):

    min ½ dᵀ H d + gᵀ d   s.t.   lo ≤ A d ≤ hi,   d_lo ≤ d ≤ d_hi,

where lo_i = hi_i marks an equality and ±inf a missing side. H is symmetric, banded (a
:class:`~lienewton.solvers.banded.BandedHessian`) or dense, and need not be positive
definite: only its restriction to the directions the constraints leave free matters.

Method: Mehrotra's predictor–corrector (Nocedal & Wright, *Numerical Optimization*, 2nd
ed., Algorithm 16.4, for inequality-constrained QPs), from an infeasible start. Every finite
inequality side k is σ_k a_kᵀd − β_k = t_k ≥ 0 with its multiplier z_k ≥ 0 (a lower side of a
row: σ = +1, β = lo_i; an upper side: σ = −1, β = −hi_i; the box's sides the same with
a_k = e_j). With the slacks and their multipliers eliminated, each Newton system is

    [ M    A_Eᵀ ] [Δd]   [ r ]          M = H + Σ_k (z_k/t_k) a_k a_kᵀ + ρ A_EᵀA_E,
    [ A_E  0    ] [Δy] = [ −r_E ],

M is banded (each a_k a_kᵀ within one window) and factorised by Cholesky; with
equalities the whole system by a sparse LU (dense M: the Schur complement A_E M⁻¹ A_Eᵀ).
The term ρ A_EᵀA_E does not change the solution (A_E Δd = −r_E is added ρ A_Eᵀ times to
the first row), but makes M positive definite wherever H is on the null space of the
equalities and the active sides (Debreu's lemma): the swing-ups' Lagrangian Hessian is
indefinite, positive only there.
ρ = :data:`EQ_WEIGHT` relative to ‖H‖ / ‖A_E‖², grown by 100 while M is not positive
definite (at most :data:`EQ_GROWTHS` times in a run), then a shift δI (IPOPT's inertia
correction restricted to M; a shifted solve is no longer exact Newton, so
:class:`QPResult` says how large δ was).

Stopping: the KKT residuals of the QP (∞-norms, the dual one relative to 1 + ‖g‖∞, the
primal ones to 1 + the largest bound) ≤ ``tol``, and every side's min(t_k, z_k) ≤ ``ctol``,
the measure of the outer KKT test (the mean t·z can hide one side still undecided).
The condensed system loses digits as z/t grows on the active sides (measured on random
banded QPs: the dual residual rises from 1e-9 to 1e-6 once t reaches 1e-12), so where the
residuals stop falling for :data:`STALL` iterations, or M can no longer be factorised, the
best iterate is returned, as converged if its residuals are within :data:`ACCEPTABLE` with
the complementarity met (IPOPT's acceptable level). A QP whose constraints cannot all hold
(the linearisation of an infeasible point's rows) or that is unbounded ends
``converged=False``; callers treat that as a failed step, never as a solution.

Active set: once the residuals are met (every :data:`POLISH_EVERY` iterations) and at
the end, the sides with t_k < z_k are held as equalities and solved exactly
(:func:`lienewton.solvers.equality_qp.hold_active`, a primal active-set method from that
guess); where that settles, its vertex is the result. A weakly active side's min(t, z)
falls only as √μ, so the interior point alone would stop short of it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg

from lienewton.solvers.banded import BandedHessian
from lienewton.solvers.constraints import (
    add_hessians,
    banded_gram,
    dense_gram,
    rmatvec,
)
from lienewton.solvers.equality_qp import hold_active, sparse_hessian

MAX_ITER = 80
TOL = 1e-9
CTOL = 1e-7  # a weakly active side's min(t, z) falls as √μ: 1e-9 would need μ = 1e-18
# Fraction to the boundary (N&W 16.66's τ: a step keeps this much of each slack's distance).
TAU = 0.995
# The best iterate's residuals that count as converged where they stop falling (module
# docstring), after STALL iterations without improvement.
ACCEPTABLE = 1e-5
STALL = 2
POLISH_EVERY = 2  # iterations between tries of the active set once the residuals are met
# The equalities' weight ρ relative to ‖H‖∞ / max_i ‖a_i‖² (module docstring), and the most
# it grows (×100 a time) before M is shifted instead.
EQ_WEIGHT = 1.0
EQ_GROWTHS = 4
SHIFTS = 8  # δ = 1e-8 ‖M‖, ×100 a time
# A QP whose M needs a shift this many iterations in a row ends (not converged): its H is
# not positive on the free directions, so its step has no minimiser (measured on the Panda
# after outer 1: 80 iterations, 0.4 s, for that answer).
SHIFTED_STOP = 5
# Equalities up to which the banded system is solved by the Schur complement
# A_E M⁻¹ A_Eᵀ (M's banded Cholesky, me solves in one call), above by a sparse LU of the
# whole matrix (:class:`_Factor`): the measured crossover of the cart-pole's step QPs lies
# between 128 equalities (the complement 0.90 of the LU's time) and 256 (1.7–2.4×).
SCHUR_MAX_EQ = 128
# The barrier's weights z/t in M, at most this times ‖H‖: a row held that hard is an
# equality to M's precision, and weights past it (z/t grows as 1/μ on the active rows)
# leave H below M's rounding, whose Cholesky then fails with the QP not yet solved.
# Measured on random feasible convex banded QPs (tests/test_qp.py's family, up to 150
# unknowns, 120 rows, 60 equalities, dependent rows and boxes), those unsolved by the
# complement or the LU: of 1500, 20 without the cap, 19 / 2 / 7 with 1e10 / 1e12 / 1e14;
# of 1500 more, 8 against 3 with 1e12. The solver runs measured in docs/solvers.md (the
# two-link, the rung, both Pandas, the cart-pole at 3 sizes, the double pendulum) keep
# their counts and J to 12 digits.
WEIGHT_CAP = 1e12
# Steps of iterative refinement of the banded complement's solves: M carries ρ A_EᵀA_E
# and the barrier's weights, so A_E M⁻¹ A_Eᵀ loses digits the whole system's LU keeps
# (found by Hypothesis: a banded QP with H positive definite, 8 equalities, where the
# unrefined steps wandered and M lost positivity after 35 iterations against the LU's 19;
# with one step, 400 random QPs of that test's family give the LU's answer to 1e-7).
SCHUR_REFINE = 1


@dataclasses.dataclass(frozen=True)
class QPResult:
    """The outcome of :func:`solve_qp`.

    Attributes:
        d: The solution, shape (N,).
        multipliers: One per row, shape (m,): ∇(½dᵀHd + gᵀd) + Aᵀ multipliers + box terms = 0,
            positive on an active upper side (the augmented Lagrangian's convention), negative
            on a lower side, any sign on an equality.
        box: The box's multipliers, shape (N,), the same convention.
        converged: True if the KKT residuals are within ``tol`` (or, where they stopped
            falling, :data:`ACCEPTABLE`) and every side's min(t, z) within ``ctol``, with M
            factorised unshifted at that active set; or the active set held exactly.
        iterations: Interior-point iterations made.
        shift: The largest multiple of I added to M (0: every step was exact Newton).
        note: Why it stopped.
        row_active: Shape (m,): +1 where a row's upper side is active at the end (its slack
            below its multiplier, t_k < z_k), −1 its lower side, 0 neither (equalities 0).
        box_active: Shape (N,), the same for the box.
    """

    d: np.ndarray
    multipliers: np.ndarray
    box: np.ndarray
    converged: bool
    iterations: int
    shift: float
    note: str
    row_active: np.ndarray
    box_active: np.ndarray


@dataclasses.dataclass(frozen=True)
class _Sides:
    """The finite inequality sides: rows (lower, upper) and box (lower, upper)."""

    rl: np.ndarray  # row indices with a lower side
    ru: np.ndarray
    bl: np.ndarray  # variable indices with a lower bound
    bu: np.ndarray
    beta: np.ndarray  # (K,) β_k in the order rl, ru, bl, bu

    @property
    def sizes(self) -> tuple[int, int, int, int]:
        return self.rl.size, self.ru.size, self.bl.size, self.bu.size

    def values(self, Ad: np.ndarray, d: np.ndarray) -> np.ndarray:
        """σ_k a_kᵀd − β_k, shape (K,)."""
        return np.concatenate([Ad[self.rl], -Ad[self.ru], d[self.bl], -d[self.bu]]) - self.beta

    def split(self, v: np.ndarray) -> tuple[np.ndarray, ...]:
        a, b, c, _ = self.sizes
        return v[:a], v[a : a + b], v[a + b : a + b + c], v[a + b + c :]

    def _scatter(self, v: np.ndarray, size: int, rows: bool, sign: float) -> np.ndarray:
        """Σ over each row's (``rows``) or variable's sides of v_k, the upper side's times
        ``sign``, shape (size,)."""
        vl, vu, wl, wu = self.split(v)
        lo_idx, hi_idx, a, b = (self.rl, self.ru, vl, vu) if rows else (self.bl, self.bu, wl, wu)
        out = np.zeros(size)
        np.add.at(out, lo_idx, a)
        np.add.at(out, hi_idx, sign * b)
        return out

    def row_sum(self, v: np.ndarray, m: int) -> np.ndarray:
        """Σ_k σ_k v_k over each row's two sides, shape (m,) (lower +, upper −)."""
        return self._scatter(v, m, True, -1.0)

    def box_sum(self, v: np.ndarray, n: int) -> np.ndarray:
        """The same over each variable's box sides, shape (n,)."""
        return self._scatter(v, n, False, -1.0)

    def active(self, t: np.ndarray, z: np.ndarray, m: int, n: int):
        """(row_active (m,), box_active (n,)) of :class:`QPResult`."""
        on = (t < z).astype(float)
        return self.row_sum(-on, m), self.box_sum(-on, n)

    def row_weight(self, v: np.ndarray, m: int) -> np.ndarray:
        """Σ_k v_k over each row's sides (σ² = 1), shape (m,)."""
        return self._scatter(v, m, True, 1.0)

    def box_weight(self, v: np.ndarray, n: int) -> np.ndarray:
        """The same over each variable's box sides, shape (n,)."""
        return self._scatter(v, n, False, 1.0)


def _sides(lo, hi, d_lo, d_hi) -> tuple[_Sides, np.ndarray]:
    eq = lo == hi
    rl = np.flatnonzero(np.isfinite(lo) & ~eq)
    ru = np.flatnonzero(np.isfinite(hi) & ~eq)
    bl = np.flatnonzero(np.isfinite(d_lo))
    bu = np.flatnonzero(np.isfinite(d_hi))
    beta = np.concatenate([lo[rl], -hi[ru], d_lo[bl], -d_hi[bu]])
    return _Sides(rl, ru, bl, bu, beta), np.flatnonzero(eq)


class _Factor:
    """M's Cholesky factor (which also proves M positive definite) and, with equalities,
    the whole system's: the Schur complement A_E M⁻¹ A_Eᵀ + δI by Cholesky for a dense M
    and for a banded one with at most :data:`SCHUR_MAX_EQ` equalities, else (or where
    that complement is not positive to rounding) a sparse LU of [M A_Eᵀ; A_E −δI]
    (SuperLU, COLAMD). Measured per step QP, interleaved, as time with the complement /
    time with the LU: the Panda reach's (47 unknowns, 606 rows, 6 equalities) 0.64, the
    shipped cart-pole's (124, 384, 64) 0.55–0.59, at 64 spans (252, 768, 128) 0.90, at
    128 spans (508, 1536, 256) 1.7–2.4; on the double pendulum, 762 unknowns and 512
    equalities, the LU 1.4 ms against 16 ms (docs/solvers.md, "The step's QP").
    δ = 1e-12 of M's scale: dependent equality rows (harmless in a consistent QP). The
    banded complement's solves get one step of iterative refinement on the whole system
    (:data:`SCHUR_REFINE`)."""

    def __init__(self, M, AE: scipy.sparse.csr_array, banded: bool):
        self.banded = banded
        self.M = M
        self.delta = 0.0
        if banded:
            self.ch = M.cholesky()  # LinAlgError if not positive definite
        else:
            self.ch = scipy.linalg.cho_factor(M, lower=True, check_finite=False)
            if not np.isfinite(self.ch[0]).all():
                raise np.linalg.LinAlgError("non-finite factor")
        self.AE = AE
        self.S = self.lu = None
        me = AE.shape[0]
        if not me:
            return
        diag = M.ab[0] if banded else np.diag(M)
        delta = self.delta = 1e-12 * max(float(np.abs(diag).max()), 1e-300)
        if banded and me <= SCHUR_MAX_EQ:
            try:
                self.S = self._schur(AE, delta)
                return
            except np.linalg.LinAlgError:
                pass  # S not positive to rounding (dependent rows): the LU, which copes
        if banded:
            K = scipy.sparse.bmat([[sparse_hessian(M), AE.T],
                                   [AE, -delta * scipy.sparse.identity(me)]], format="csc")
            try:
                self.lu = scipy.sparse.linalg.splu(K)
            except RuntimeError as e:  # exactly singular
                raise np.linalg.LinAlgError(str(e)) from None
            return
        self.S = self._schur(AE, delta)

    def _schur(self, AE: scipy.sparse.csr_array, delta: float):
        """The Cholesky factor of A_E M⁻¹ A_Eᵀ + δI (LinAlgError if not positive)."""
        X = self._m_solve(AE.T.toarray())  # (N, me): me solves in one call
        S = AE @ X
        S = 0.5 * (S + S.T)
        return scipy.linalg.cho_factor(S + delta * np.eye(S.shape[0]), lower=True,
                                       check_finite=False)  # fmt: skip

    def _m_solve(self, r):
        if self.banded:
            return self.ch.solve(r)
        return scipy.linalg.cho_solve(self.ch, r, check_finite=False)

    def solve(self, r: np.ndarray, rE: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Δd, Δy) of the module docstring's system with right-hand side (r, −rE)."""
        if self.lu is not None:
            sol = self.lu.solve(np.concatenate([r, -rE]))
            return sol[: r.size], sol[r.size :]
        dd, dy = self._schur_solve(r, rE)
        if self.banded and self.S is not None:
            for _ in range(SCHUR_REFINE):  # the residual of [M A_Eᵀ; A_E −δI] (dd; dy)
                r1 = r - self.M @ dd - rmatvec(self.AE, dy)
                r2 = -rE - (self.AE @ dd - self.delta * dy)
                c1, c2 = self._schur_solve(r1, -r2)
                dd, dy = dd + c1, dy + c2
        return dd, dy

    def _schur_solve(self, r: np.ndarray, rE: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = self._m_solve(r)
        if self.S is None:
            return u, np.zeros(0)
        dy = scipy.linalg.cho_solve(self.S, self.AE @ u + rE, check_finite=False)
        return u - self._m_solve(rmatvec(self.AE, dy)), dy


def _max_step(v: np.ndarray, dv: np.ndarray, tau: float) -> float:
    neg = dv < 0
    if not neg.any():
        return 1.0
    return float(min(1.0, tau * np.min(-v[neg] / dv[neg])))


# a diverging iterate (an infeasible or unbounded QP) overflows before the test that ends
# the run: its floating-point warnings are that test's business
@np.errstate(over="ignore", divide="ignore", invalid="ignore")
def solve_qp(
    H,
    g: np.ndarray,
    A: scipy.sparse.csr_array,
    lo: np.ndarray,
    hi: np.ndarray,
    d_lo: np.ndarray | None = None,
    d_hi: np.ndarray | None = None,
    *,
    bandwidth: int | None = None,
    tol: float = TOL,
    ctol: float = CTOL,
    max_iter: int = MAX_ITER,
) -> QPResult:
    """The QP of the module docstring by Mehrotra's predictor–corrector.

    Args:
        H: (N, N) symmetric, a BandedHessian (then ``bandwidth`` is its band for A's rows'
            products) or dense.
        g: (N,).
        A: (m, N) CSR.
        lo, hi: (m,) row bounds; lo_i = hi_i an equality.
        d_lo, d_hi: (N,) box, or None for none; may be ±inf.
        bandwidth: Half-bandwidth of M (None: dense linear algebra).
        tol: Relative tolerance of the KKT residuals.
        ctol: Complementarity: every side's min(slack, multiplier) at most this.
        max_iter: Most iterations.
    """
    g = np.asarray(g, dtype=float)
    n, m = g.size, A.shape[0]
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    d_lo = np.full(n, -np.inf) if d_lo is None else np.asarray(d_lo, dtype=float)
    d_hi = np.full(n, np.inf) if d_hi is None else np.asarray(d_hi, dtype=float)
    sides, eq = _sides(lo, hi, d_lo, d_hi)
    banded = bandwidth is not None
    Hd = H if banded else (H.to_dense() if isinstance(H, BandedHessian) else np.asarray(H))
    AE = A[eq] if eq.size else scipy.sparse.csr_array((0, n))
    bE = lo[eq]
    K = sides.beta.size
    # scales of the tests and of ρ
    h_norm = float(np.abs(Hd.ab if banded else Hd).max(initial=0.0))
    row_sq = np.asarray(A.multiply(A).sum(axis=1)).ravel() if m else np.zeros(0)
    scale_d = 1.0 + float(np.abs(g).max(initial=0.0))
    scale_p = 1.0 + float(np.abs(np.concatenate([sides.beta, bE])).max(initial=0.0))
    rho = EQ_WEIGHT * max(h_norm, 1.0) / max(float(row_sq[eq].max(initial=0.0)), 1e-300)
    rho_max = rho * 100.0**EQ_GROWTHS  # over the whole run: ρ only ever grows
    weight_cap = WEIGHT_CAP * max(h_norm, 1.0)
    gram_eq = None
    if eq.size:
        ones = np.zeros(m)
        ones[eq] = 1.0
        gram_eq = banded_gram(A, ones, bandwidth).ab if banded else dense_gram(A, ones)
        if banded and gram_eq.shape[0] < bandwidth + 1:
            gram_eq = np.vstack([gram_eq, np.zeros((bandwidth + 1 - gram_eq.shape[0], n))])
    d = np.zeros(n)
    y = np.zeros(eq.size)
    Ad = A @ d
    t = np.maximum(sides.values(Ad, d), 1.0)
    z = np.ones(K)
    shift_max = 0.0
    unshifted = None  # the active sides (t < z) where M was last factorised unshifted
    shifted = 0  # iterations in a row that needed a shift

    def trusted(t, z) -> bool:
        """H positive on the active set's null space: M was factorised without a shift
        with the same sides active (a shift at the very end, where z/t ~ 1e16 rounds M,
        is numerical, not a sign of H's curvature)."""
        return unshifted is not None and bool(np.array_equal(unshifted, t < z))

    note = f"no solution within {max_iter} iterations"

    def residuals(d, y, z, Ad):
        lam = np.zeros(m)
        lam[eq] = y
        lam -= sides.row_sum(z, m)  # −Σ σ_k z_k a_k, by row
        rd = Hd @ d + g + rmatvec(A, lam) - sides.box_sum(z, n)
        rE = (AE @ d - bE) if eq.size else np.zeros(0)
        return rd, rE, lam

    def polished(d, t, z, it) -> QPResult | None:
        """The QP solved exactly on the interior point's active set (t_k < z_k), or None;
        only where M was last factorised unshifted (H positive on the active set's null
        space: the vertex is a minimiser, not a saddle)."""
        if not trusted(t, z):
            return None
        ra, ba = sides.active(t, z, m, n)
        held = hold_active(Hd, g, A, lo, hi, d_lo, d_hi, d, ra, ba, tol * scale_p)
        if held is None:
            return None
        d, lam, w, ra, ba = held
        return QPResult(d, lam, w, True, it, shift_max,
                        f"KKT of the QP after {it} iterations, its active set held", ra, ba)

    best = None  # (merit, d, lam, t, z, comp) of the iterate nearest a KKT point
    grew = 0
    for it in range(max_iter + 1):
        rd, rE, lam = residuals(d, y, z, Ad)
        rk = sides.values(Ad, d) - t
        mu = float(t @ z) / K if K else 0.0
        res_d = float(np.abs(rd).max(initial=0.0)) / scale_d
        res_p = max(float(np.abs(rE).max(initial=0.0)),
                    float(np.abs(rk).max(initial=0.0))) / scale_p  # fmt: skip
        # each side's min(t, z), as the outer KKT test measures it (μ's mean hides one)
        comp = float(np.minimum(t, z).max(initial=0.0))
        merit = max(res_d, res_p) if comp <= ctol else math.inf
        if merit <= tol and trusted(t, z):
            return polished(d, t, z, it) or QPResult(
                d, lam, -sides.box_sum(z, n), True, it, shift_max,
                f"KKT of the QP after {it} iterations", *sides.active(t, z, m, n))
        if max(res_d, res_p) <= tol and it % POLISH_EVERY == 0:
            # a weakly active side's min(t, z) falls only as √μ: the active set may
            # already be known, and held it gives the vertex at once
            done = polished(d, t, z, it)
            if done is not None:
                return done
        if best is None or merit < best[0] or (best[0] == math.inf and comp < best[-1]):
            best, grew = (merit, d.copy(), lam.copy(), t.copy(), z.copy(), comp), 0
        else:
            grew += 1
        if it == max_iter:
            break
        if best[0] <= ACCEPTABLE and grew >= STALL:
            note = f"stalled at {best[0]:.1e} (the condensed system's rounding)"
            break
        if not (np.isfinite(d).all() and np.isfinite(z).all()) or np.abs(d).max() > 1e20:
            note = "diverging iterates (an unbounded or infeasible QP)"
            break
        w = z / t
        D = sides.row_weight(w, m)
        Dbox = sides.box_weight(w, n)
        D[eq] = 0.0
        np.minimum(D, weight_cap, out=D)  # (WEIGHT_CAP)
        np.minimum(Dbox, weight_cap, out=Dbox)
        factor = None
        # H + Aᵀ D A once per iteration; the equalities' ρ A_EᵀA_E and the shift per attempt
        if banded:
            base = add_hessians([Hd, banded_gram(A, D, bandwidth)], n, bandwidth).ab
        else:
            base = Hd + dense_gram(A, D)
        for attempt in range(EQ_GROWTHS + SHIFTS + 1):
            shift = 0.0
            if attempt > EQ_GROWTHS:
                shift = 1e-8 * 100.0 ** (attempt - EQ_GROWTHS - 1) * max(h_norm, 1.0)
            if banded:
                ab = base + rho * gram_eq if eq.size else base.copy()
                ab[0] += Dbox + shift
                M = BandedHessian(ab)
            else:
                M = base + (rho * gram_eq if eq.size else 0.0) + np.diag(Dbox + shift)
            try:
                factor = _Factor(M, AE, banded)
                break
            except np.linalg.LinAlgError:
                if attempt < EQ_GROWTHS and eq.size and rho < rho_max:
                    rho *= 100.0
        if factor is None:
            note = "M could not be made positive definite"
            break
        shift_max = max(shift_max, shift)
        if shift == 0.0:
            unshifted, shifted = t < z, 0
        else:
            shifted += 1
            if shifted >= SHIFTED_STOP:  # H is not positive where the QP is free to move
                note = f"M needed a shift {shifted} iterations in a row"
                break

        def solve(rc, rd, rE, rk, z=z, t=t, rho=rho, factor=factor):
            q = -(rc + z * rk) / t  # per side
            r = -rd + rmatvec(A, sides.row_sum(q, m)) + sides.box_sum(q, n)
            if eq.size:
                r = r - rho * rmatvec(AE, rE)
            dd, dy = factor.solve(r, rE)
            Add = A @ dd
            dt = sides.values(Add, dd) + sides.beta + rk  # σ a_kᵀΔd + r_k
            dz = (-rc - z * dt) / t
            return dd, dy, dt, dz, Add

        # predictor (affine scaling), then Mehrotra's corrector with σ = (μ_aff/μ)³
        dd, dy, dt, dz, Add = solve(t * z, rd, rE, rk)
        if K:
            a_aff = min(_max_step(t, dt, 1.0), _max_step(z, dz, 1.0))
            mu_aff = float((t + a_aff * dt) @ (z + a_aff * dz)) / K
            sigma = (mu_aff / mu) ** 3 if mu > 0 else 0.0
            dd, dy, dt, dz, Add = solve(t * z + dt * dz - sigma * mu, rd, rE, rk)
            alpha = min(_max_step(t, dt, TAU), _max_step(z, dz, TAU))
        else:
            alpha = 1.0
        d, y, t, z = d + alpha * dd, y + alpha * dy, t + alpha * dt, z + alpha * dz
        Ad = Ad + alpha * Add
    merit, d, lam, t, z, _ = best
    done = polished(d, t, z, it)
    if done is not None:
        return done
    ok = merit <= ACCEPTABLE and trusted(t, z)
    if not trusted(t, z):  # (never factorised unshifted with this active set)
        note += "; H is not positive on the free directions (M shifted)"
    return QPResult(d, lam, -sides.box_sum(z, n), ok, it, shift_max,
                    f"{note}; {'acceptable' if ok else 'best'}: KKT residual {merit:.1e}",
                    *sides.active(t, z, m, n))  # fmt: skip
