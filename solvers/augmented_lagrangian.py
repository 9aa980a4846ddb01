"""Safeguarded augmented Lagrangian (PHR) around the unconstrained methods.

Problem: min J(x) subject to lower ≤ c(x) ≤ upper (:mod:`lienewton.solvers.constraints`)
and the box l ≤ x ≤ u. The box stays with the inner method (projected, Bertsekas 1982);
the general rows go into the Powell–Hestenes–Rockafellar augmented Lagrangian. Each
equality row (lower = upper) is an equality h_i = c_i − upper_i = 0; each *finite side* of
an inequality row is its own inequality (g_i = c_i − upper_i ≤ 0 with multiplier μ⁺_i ≥ 0,
g_i = lower_i − c_i ≤ 0 with μ⁻_i ≥ 0; only one side can be active). With ρ > 0 and a
weight w_i > 0 per row (the scaling below; ρ_i = ρ w_i):

    L_A(x) = J(x) + Σ_eq P(λ̄_i, h_i; ρ_i) + Σ_sides P(μ̄_i, g_i; ρ_i),
    P(λ, y; ρ) = y (λ + ½ ρ y)       for an equality, or an inequality with λ + ρ y > 0,
    P(λ, y; ρ) = −λ² / (2ρ)          otherwise                      (ALGENCAN's form).

Its gradient is ∇J + Jcᵀψ with ψ_i = λ̄_i + ρ_i h_i (equalities), max(0, μ̄⁺ + ρ_i g⁺) −
max(0, μ̄⁻ + ρ_i g⁻) (inequality rows): ψ is the first-order multiplier estimate. For
``newton`` the Hessian is exact and banded: ∇²J + Σ ψ_i ∇²c_i + Jcᵀ D Jc, D_i = ρ_i on the
equalities and on the active sides (μ̄ + ρ_i g > 0), 0 elsewhere (the PHR function is C¹, and
this is its generalised Hessian). An objective offering ``lagrangian_hess(x, mult)`` gives
∇²J + Σ ψ_i ∇²c_i in one pass (ψ from c at x, which the line search has evaluated there),
and one offering ``fun_and_values(x)`` gives J and c at a trial point in one pass.

Outer loop: Birgin & Martínez, *Practical Augmented Lagrangian Methods for Constrained
Optimization*, SIAM 2014, Algorithm 4.1 (ALGENCAN 3.1.1's ``auglag`` for the parameters).
At outer iteration k, with penalty ρ_k and safeguarded multipliers λ̄^k, μ̄^k:

1. x^k ≈ argmin L_A over the box, by the inner method from x^{k−1}, to tolerance ε_k.
2. λ^{k+1} = λ̄^k + ρ_k w h(x^k),  μ^{k+1} = max(0, μ̄^k + ρ_k w g(x^k))  (= ψ at x^k).
3. V^k = max(‖sc·h(x^k)‖∞, ‖sc·max(g(x^k), −μ̄^k/(ρ_k w))‖∞) (of the scaled rows). If
   k > 1, the point is not yet feasible and complementary to ``ctol`` (ALGENCAN's guard)
   and V^k > τ V^{k−1}, then ρ_{k+1} = max(γ ρ_k, ρ_c), else ρ_{k+1} = ρ_k (ρ_c the
   restart floor below, 1e-8 until a restart). τ = ``rho_ratio`` = 0.5, γ =
   ``rho_growth`` = 10.
4. λ̄^{k+1} = clip(λ^{k+1}, −B, B), μ̄^{k+1} = clip(μ^{k+1}, 0, B), B = ``multiplier_bound``
   = 1e20 (ALGENCAN's lammin/lammax: the safeguards exist for the convergence theory and
   in practice never bind).

Choices (defaults as ALGENCAN 3.1.1 unless said; its source, auglag.f90, problvls.f90
and modalgconst.f90, for the rules marked ALGENCAN):

* Scaling (ALGENCAN's default, ``scaling=True``; :class:`Scaling`): the outer loop works on
  sf·J and sc_i·c_i with sf = 1/max(1, ‖∇J(x⁰)‖∞), sc_i = max(√ε, 1/max(1, ‖∇c_i(x⁰)‖∞)).
  That is the PHR function above with w_i = sc_i²/sf and multipliers in our units, so the
  inner methods still minimise L_A in the user's units. Why: rows in their own units with
  one ρ are not invariant to the units; on the two-link at m = 48 the torque rows'
  gradients differ by 10⁴ between the ends and the middle, and with one ρ the first Newton
  step from the guess went 13 rad away, to a stationary point of the violation (8.73 N·m
  over, the elbow swinging an extra revolution), which ended INFEASIBLE although the
  problem is feasible; with the weights the same step is 6 rad and the run converges at
  m = 12, 24 and 48 (tests/test_solvers_al_two_link.py). ``scaling=False`` gives w = 1.
* ρ_1 = 10 max(1, |sf J(x⁰)|) / max(1, ½ Σ sc_i² (h_i² + max(0, g_i)²)) at x⁰, clipped to
  [1e-8, 1e8] (B&M's formula, ALGENCAN ``comprhoini``: it balances J against the squared
  infeasibility of the scaled problem), and again at x¹ for the second subproblem, as
  ALGENCAN computes it from scratch in its first two outer iterations (``rho0`` given:
  that value both times). The first subproblem is cut at :data:`FIRST_MAX_ITER` = 10
  iterations (ALGENCAN's maxit = min(10, maxit) at outer iteration 1): a probe before ρ is
  set at its end.
* Penalty restart (ALGENCAN's ``rhorestart``, on by default there): when two subproblems in
  a row end without CONVERGED at points feasible and complementary to ``ctol``, the
  penalty, not the multipliers, is keeping the subproblem from being solved (measured:
  BFGS's line search at ρ = 1e5 fails at ‖∇L_A‖ ≈ 0.2, its rounding floor ‖pg‖²/(2λ_max) ≈
  32ε|L_A| with λ_max ≈ ρ w ‖∇c‖² ≈ 3e9); ρ is computed from scratch at x^k, clipped to
  [ρ_a, ρ_b] and kept if larger, with ρ_a ← min(γρ_a, 1), ρ_b ← max(ρ_b/γ, 1) and the
  floor of later increases ρ_c ← γρ_c at each restart (from 1e-8, 1e8, 1e-8).
* Inner tolerance: ε_1 = max(tol, √tol); afterwards, once max(violation, complementarity)
  ≤ √ctol and the Lagrangian's projected gradient ≤ √tol, ε_{k+1} = max(tol, min(τ·‖pg‖,
  0.1 ε_k)), else ε_{k+1} = ε_k (ALGENCAN ``epsopk``): loose subproblems while far from
  feasible, tightening to tol near the solution. The inner methods always get an
  absolute test, ‖x − P(x − ∇L_A)‖₂ ≤ ε_k·max(1, |J(x^{k−1})|) for criterion
  "relative" (B&M's inner test is absolute, and the outer test scales by |J|): the
  inner Tracker's own relative test would scale by |L_A|, which grows with
  ρ·violation², and let a subproblem "converge" after 0 iterations with ‖∇L_A‖ = 1e20
  once ρ was large (the two-link at m = 48).
* ``max_outer`` = 50 (ALGENCAN maxoutit); ``max_iter`` applies to each inner solve; the
  ``max_time`` budget is shared by all of them.
* Stopping (KKT, at x^k with λ^{k+1}): ‖x − P(x − (∇J + Jcᵀλ))‖₂ ≤ tol (× max(1, |J|) for
  criterion "relative"), max violation ≤ ``ctol`` (1e-6, per row in its own units), and
  complementarity max_sides |min(μ_side, slack_side)| ≤ ctol. CONVERGED needs all three,
  and nothing else gives it: converged is a property of the point. ψ is one multiplier
  estimate, and a poor one after a subproblem that was not solved, so a point feasible to
  ctol that fails the test with ψ is tested again with sign-constrained least-squares
  multipliers (:func:`kkt_by_least_squares`; the rows within ctol of a side active,
  bounded-variable least squares by scipy); if they pass, the run is CONVERGED with those
  multipliers and ``detail`` says so (measured on the two-link at m = 48 from the
  unconstrained optimum with BFGS: |pgL| 1.9e-3 with ψ, 8.5e-6 with least squares, tol
  6.1e-5).
* Infeasibility (``Status.INFEASIBLE``, never success). B&M show that the limit points of
  Algorithm 4.1 are stationary points of the infeasibility, so an infeasible problem
  shows itself as a violation that stalls (> ctol) while ρ grows. Rule: when the violation
  has failed to fall below τ times the smallest seen over :data:`STALL_OUTER` = 3
  consecutive penalty increases, each subproblem solved (inner CONVERGED or
  LINE_SEARCH_FAILED), the inner method is run once from x^k on the violation alone,
  φ(x) = ½‖sc·(c − P(c))‖² (P the projection onto [lower, upper], the box kept;
  :class:`Restoration`), to the absolute tolerance
  :data:`RESTORATION_TOL`·‖diag(sc) Jc‖_F‖sc·v‖₂, v = c − P(c), whatever the user's
  criterion (a relative test would scale it by φ itself: it passed after 0 iterations at
  ‖∇φ‖ = 117 on the two-link), stopping early once the max violation falls below
  τ·violation(x^k) or φ below (1 − :data:`RESTORATION_FALL`)·φ(x^k), either of which shows
  that x^k is not a stationary point of φ (φ falls monotonically along the run, the max
  violation need not: on the 128-span cart-pole the φ test ends it after 17 iterations, the
  max-violation test alone after 229). If it cannot (it ends
  CONVERGED or LINE_SEARCH_FAILED, i.e. at a stationary point of φ), the problem is
  declared infeasible; otherwise the stall was slow progress (an ill-conditioned but
  feasible problem: a stall test alone, or a scaled stationarity test of φ at x^k, took a
  random feasible QP with a nearly singular equality block for infeasible) and the loop
  goes on with the stall count reset. ALGENCAN's absolute test "violation > √ctol and
  ‖∇φ‖ ≤ tol^1.5" has units that do not fit rows in their own units. Also INFEASIBLE: ρ
  would exceed ``rho_max`` (1e20, ALGENCAN's rhomax) while infeasible, after a solved
  subproblem; after one cut at ``max_iter`` it is MAX_ITER instead (a subproblem of one
  Newton step each let ρ climb to 1e20 on the feasible 8-span cart-pole, which is no sign
  of infeasibility). The reported x is
  the iterate of smallest violation; ``detail`` names its worst row. The restoration's
  evaluations count in ``nfev``, ``ngev``, ``nhev`` and ``nfact`` as the subproblems' do
  (φ's values, gradients and Hessians are the rows' and cost as much as the objective's),
  and each check of its early stop (the rows' values) in ``nfev``; its iterations are not
  in ``nit`` nor its iterates in the history, since the loop goes on from x^k, not from
  its point (the output line and an infeasible run's ``detail`` give their number).
* Acceleration (option ``accelerate``; None: on exactly for ``newton``, whose inner solves
  use the exact Hessian): Newton's method on the KKT system by SQP steps, each step's QP
  by an active set from the last one or an interior point
  (:mod:`lienewton.solvers.kkt_newton`; Birgin & Martínez 2008, ALGENCAN's acceleration),
  tried after an outer iteration k ≥ 2 whose V fell by τ, and, with ``warm_start=True``
  (x0 a solution of a nearby problem: :func:`lienewton.harness.refine.refine` sets it for
  its knot-inserted levels), once at x⁰ before any subproblem, with sign-constrained
  least-squares multipliers (or ``multipliers0``). Opt-in, as IPOPT's
  ``warm_start_init_point``: far from a KKT point it only costs evaluations (measured: a
  bumped start of the acrobot's multi-start, 2 steps with the KKT residual growing). It ends the run
  CONVERGED only at a point that passes the KKT test below and a second-order check; a
  failed attempt changes nothing (its evaluations are counted in ``nhev``/``nfact``, its
  iterates are not in the history), except at x⁰, where the subproblems go on from the
  attempt's last point, with its multipliers, if that is closer to a KKT point (smaller
  stationarity and violation) than x⁰ (its steps then are in the history as outer 0).
  After :data:`ACCEL_ATTEMPTS` failures a run tries no more; after a failure, the next try
  waits until the violation is below :data:`ACCEL_RETRY` times the failed one. A run that
  converges by the acceleration at x⁰ reports ``outer_iterations`` = 0. The callback
  sees its steps as iterations; a stop asked for at one ends the run CALLBACK_STOP there.
* An inner solve that ends NON_FINITE, INDEFINITE, BUDGET_EXHAUSTED or CALLBACK_STOP ends
  the run with that status (unless its point already satisfies the KKT test: convergence
  is tested first, as in the Tracker). MAX_ITER and LINE_SEARCH_FAILED inner ends are
  approximate subproblem solutions: the outer loop goes on, except that MAX_ITER after no
  step at all (max_iter = 0) ends it, and LINE_SEARCH_FAILED ends it twice in a row
  without a step, or at a point feasible and complementary to ctol with ε_k = tol after
  two such failures in a row when the penalty restart cannot lower ρ (the line search
  cannot measure a decrease of L_A at that ρ any more). Such an end's ``detail`` gives the
  KKT residual with both multiplier estimates.
* Degenerate problems (more active rows than free directions): the multipliers are not
  unique and ψ converges slowly; the least-squares test above decides convergence there
  (tests/test_solvers_al_two_link.py draws such vertices). The torque-limited two-link is
  not one: at m = 9, 12, 24, 48 its 3, 3, 5, 10 active rows have full rank (σ_min/σ_max ≥
  0.06) and positive multipliers; what slows BFGS there is the nodes next to the active
  ones, nearly active, whose kinks in L_A meet its line search's rounding floor at large ρ.

Book-keeping: ``nit``/``nfev``/``ngev``/``nhev``/``nfact``/``nskip`` are totals over the inner
solves (plus the ∇J(x⁰) of the scaling, or the J(x⁰) of the ρ formula without it, and any
evaluation the outer loop makes itself);
``history`` concatenates the inner records with the duplicated start of each later
subproblem left out, so it has nit + 1 records, numbered 0..nit; each record's ``fun`` is
J, ``merit`` L_A, ``violation`` the max violation, ``outer`` k. The callback sees every
record of that history once, as it is made (the terminal record of a subproblem when the
next begins; the very last one not, as for the unconstrained methods, if the run ends
there). BFGS restarts from M = I in every subproblem (L_A changes with ρ and the
multipliers).
"""

from __future__ import annotations

import collections
import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from typing import TextIO

import numpy as np
import scipy.sparse

from lienewton.solvers.bounds import Box
from lienewton.solvers.constraints import (
    Constraints,
    RowSides,
    add_hessians,
    as_csr,
    banded_gram,
    check_jacobian,
    constraints_of,
    dense_gram,
    least_squares_multipliers,
    rmatvec,
    row_label,
    signed_violation,
    violation,
)
from lienewton.solvers.errors import SolverError
from lienewton.solvers.kkt_newton import START_MAX_ITER, Accelerated, Step, kkt_measures
from lienewton.solvers.kkt_newton import accelerate as kkt_newton
from lienewton.solvers.objective import Hessian, Objective
from lienewton.solvers.options_check import Count, Flag, Real, RealArray, check_options
from lienewton.solvers.result import IterationRecord, Result, Status
from lienewton.solvers.tracker import Callback, check_settings, start_point

# Infeasibility rule (module docstring).
STALL_OUTER = 3
RESTORATION_TOL = 1e-6
# The check ends, x^k not stationary for φ, once φ has fallen by this fraction of φ(x^k):
# any fall well above rounding shows it; a small one ends the check on a feasible
# problem soon (the 128-span cart-pole: 17 iterations at 0.1, 127 at 0.5).
RESTORATION_FALL = 0.1
# ρ_1 is clipped to this range (ALGENCAN rhoinimin, rhoinimax).
RHO_INIT_RANGE = (1e-8, 1e8)
# Inner statuses that end the outer loop.
_ENDING = (Status.NON_FINITE, Status.INDEFINITE, Status.BUDGET_EXHAUSTED, Status.CALLBACK_STOP)
# Evaluations remembered per subproblem (line-search trials), to read J and c at recorded
# iterates without evaluating again.
_CACHE_SIZE = 64

# The first outer iteration after which the acceleration is tried (module docstring).
ACCEL_AFTER = 2
# After a failed acceleration the next is tried once the violation has fallen below this
# fraction of the violation where it failed (solvers/kkt_newton.py).
ACCEL_RETRY = 0.1
# Failed accelerations after which a run tries no more (each costs up to
# kkt_newton.MAX_ITER Hessians; measured on the cart-pole at 128 spans, where the
# active set of its force limits is degenerate and ψ's guess of it poor: 4 attempts, 1
# success at the end).
ACCEL_ATTEMPTS = 3

# Iterations of the first subproblem (ALGENCAN 3.1.1 auglag: maxit = min(10, maxit) at
# outer iteration 1): a short probe, after which ρ is computed again at its end.
FIRST_MAX_ITER = 10

# ``solve(subproblem, x0, tol, max_time, callback, *, criterion_k, max_iter_k) -> Result``
# (module docstring; built by lienewton.solvers.method).
InnerSolve = Callable[..., Result]


# ρ|g| past this is not formed (:func:`_reach`): a quarter of the largest double, so that
# μ + ρg cannot overflow while μ is at most half of it.
_REACH = 0.25 * float(np.finfo(float).max)


def _reach(mu: np.ndarray, rho: float | np.ndarray, g: np.ndarray) -> np.ndarray:
    """μ + ρg, a side's multiplier before its max(0, ·), without overflow.

    A side whose slack −g is so large that ρ|g| would pass :data:`_REACH` (a bound near the
    float limit, e.g. a limit of 1e300 given for "no limit") gets −inf: it is inactive,
    as μ + ρg would be (μ ≤ _REACH/2 there), and the product that could overflow to −inf
    is not formed. Every other side's value is μ + ρg as computed before, bit for bit.
    """
    far = (g < 0) & (mu <= 0.5 * _REACH) & (-g > _REACH / np.maximum(rho, 1.0))
    return np.where(far, -np.inf, mu + rho * np.where(far, 0.0, g))


@dataclasses.dataclass(frozen=True)
class Penalty:
    """The PHR terms at c for given ρ and multipliers.

    Attributes:
        value: Σ P (module docstring).
        psi: ∂/∂c, shape (m,): the first-order multiplier estimate (our sign convention).
        d: ∂²/∂c², shape (m,): ρ on equalities and active sides, 0 elsewhere.
        mu_up, mu_lo: max(0, μ̄ + ρ g) on the upper and lower sides, shape (m,).
    """

    value: float
    psi: np.ndarray
    d: np.ndarray
    mu_up: np.ndarray
    mu_lo: np.ndarray


def penalty(
    c: np.ndarray,
    sides: RowSides,
    rho: float | np.ndarray,
    lam: np.ndarray,
    mu_up: np.ndarray,
    mu_lo: np.ndarray,
) -> Penalty:
    """The PHR penalty of the module docstring at constraint values c.

    Args:
        c: Constraint values, shape (m,), finite.
        sides: The row classification.
        rho: Penalty parameter ρ > 0, a number or one per row, shape (m,) (the scaled
            problem's ρ times each row's weight, :class:`Scaling`).
        lam: Equality multipliers λ̄, shape (m,) (used on equality rows).
        mu_up, mu_lo: Side multipliers μ̄⁺, μ̄⁻ ≥ 0, shape (m,) (used on their sides).
    """
    h = np.where(sides.eq, c - sides.upper0, 0.0)
    g_up = np.where(sides.up, c - sides.upper0, 0.0)
    g_lo = np.where(sides.lo, sides.lower0 - c, 0.0)
    t_up = np.where(sides.up, _reach(mu_up, rho, g_up), 0.0)
    t_lo = np.where(sides.lo, _reach(mu_lo, rho, g_lo), 0.0)
    on_up, on_lo = t_up > 0, t_lo > 0
    # y (λ + ½ρy) where the side is active, −λ²/(2ρ) where not: no cancellation for large ρ.
    # y is zeroed on the inactive sides first: np.where forms both branches, and ρy² of a
    # slack near the float limit (a bound of 1e300) overflowed in the branch not taken.
    y_up, y_lo = np.where(on_up, g_up, 0.0), np.where(on_lo, g_lo, 0.0)
    value = float(
        np.sum(h * (lam + 0.5 * rho * h))
        + np.sum(np.where(on_up, y_up * (mu_up + 0.5 * rho * y_up), -(mu_up**2) / (2 * rho)))
        + np.sum(np.where(on_lo, y_lo * (mu_lo + 0.5 * rho * y_lo), -(mu_lo**2) / (2 * rho)))
    )
    new_up, new_lo = np.maximum(t_up, 0.0), np.maximum(t_lo, 0.0)
    psi = np.where(sides.eq, lam + rho * h, 0.0) + new_up - new_lo
    d = rho * (sides.eq.astype(float) + on_up + on_lo)
    return Penalty(value, psi, d, new_up, new_lo)


@dataclasses.dataclass(frozen=True)
class Scaling:
    """ALGENCAN 3.1.1's scaling of the objective and the rows (``problvls`` ``sinip``,
    on by default there): the outer loop works on sf·J and sc_i·c_i.

    sf = 1 / max(1, ‖∇J(x⁰)‖∞) and sc_i = max(√ε, 1 / max(1, ‖∇c_i(x⁰)‖∞)). The PHR
    function of the scaled problem divided by sf is the PHR function of ours with a
    penalty ρ·w_i on row i, w_i = sc_i² / sf, and multipliers in our units (λ_i =
    λ̃_i sc_i / sf), so the inner methods minimise L_A in the user's units and only the
    penalty's weights change. Why: the rows are in their own units (N·m, rad, m), and one ρ
    for all of them is not invariant to a change of units; the weights make each row's
    penalty curvature ρ w_i ‖∇c_i‖² comparable to sf's scale of J.

    Attributes:
        sf: The objective's factor.
        sc: The rows' factors, shape (m,).
    """

    sf: float
    sc: np.ndarray

    @property
    def weights(self) -> np.ndarray:
        """w_i = sc_i² / sf, shape (m,): row i's penalty is ρ w_i."""
        return self.sc**2 / self.sf

    @classmethod
    def none(cls, m: int) -> Scaling:
        """No scaling (option ``scaling=False``): sf = 1, sc = 1."""
        return cls(1.0, np.ones(m))

    @classmethod
    def at(cls, g0: np.ndarray, Jc0: scipy.sparse.csr_array) -> Scaling:
        """The factors from ∇J(x⁰), shape (N,), and Jc(x⁰), CSR (m, N); non-finite
        entries are ignored (a factor of 1 where nothing finite is left)."""
        g0 = np.asarray(g0, dtype=float)
        finite_g = np.abs(g0[np.isfinite(g0)])
        sf = 1.0 / max(1.0, float(finite_g.max(initial=0.0)))
        data = np.abs(Jc0.data)
        data = np.where(np.isfinite(data), data, 0.0)
        m = Jc0.shape[0]
        row_max = np.zeros(m)
        nonempty = np.diff(Jc0.indptr) > 0
        if nonempty.any():
            row_max[nonempty] = np.maximum.reduceat(data, Jc0.indptr[:-1][nonempty])
        sc = np.maximum(1.0 / np.maximum(1.0, row_max), math.sqrt(np.finfo(float).eps))
        return cls(max(sf, math.sqrt(np.finfo(float).eps)), sc)


def initial_penalty(
    f: float, c: np.ndarray, sides: RowSides, scaling: Scaling | None = None
) -> float:
    """ρ_1 = 10 max(1, |f|) / max(1, ½ Σ (h² + g₊²)), clipped to :data:`RHO_INIT_RANGE`
    (Birgin & Martínez; ALGENCAN ``comprhoini``), on the scaled problem (sf·f, sc·h,
    sc·g₊) when ``scaling`` is given. Non-finite f or c_i count as 0."""
    sc = 1.0 if scaling is None else scaling.sc
    sf = 1.0 if scaling is None else scaling.sf
    c = np.where(np.isfinite(c), c, np.where(sides.eq, sides.upper0, sides.lower0))
    h = sc * np.where(sides.eq, c - sides.upper0, 0.0)
    g_up = sc * np.where(sides.up, np.maximum(c - sides.upper0, 0.0), 0.0)
    g_lo = sc * np.where(sides.lo, np.maximum(sides.lower0 - c, 0.0), 0.0)
    squared = 0.5 * float(np.sum(h * h) + np.sum(g_up * g_up) + np.sum(g_lo * g_lo))
    scale = sf * abs(f) if math.isfinite(f) else 0.0
    rho = 10.0 * max(1.0, scale) / max(1.0, squared)
    return float(min(max(rho, RHO_INIT_RANGE[0]), RHO_INIT_RANGE[1]))


@dataclasses.dataclass(frozen=True)
class Point:
    """What is known at one x: J, c and, after a gradient evaluation, ∇J and Jc."""

    f: float
    c: np.ndarray | None = None
    g: np.ndarray | None = None
    Jc: scipy.sparse.csr_array | None = None


class Subproblem:
    """The objective L_A(x) of one outer iteration (implements ``Objective``).

    Args:
        problem: The constrained objective.
        cons: Its constraints.
        sides: Their row classification.
        rho: Penalty ρ (of the scaled problem).
        lam, mu_up, mu_lo: Safeguarded multipliers λ̄, μ̄⁺, μ̄⁻, shape (m,) each.
        x0: Start of the subproblem, shape (N,).
        scaling: The rows' and the objective's factors (:class:`Scaling`); None for none.

    Attributes:
        rho_rows: Each row's penalty ρ w_i, shape (m,).
        extra_nfev, extra_ngev: Evaluations of the objective made outside the inner
            method (by :meth:`value_at` or :meth:`first_order` on a cache miss).
    """

    def __init__(
        self,
        problem: Objective,
        cons: Constraints,
        sides: RowSides,
        rho: float,
        lam: np.ndarray,
        mu_up: np.ndarray,
        mu_lo: np.ndarray,
        x0: np.ndarray,
        scaling: Scaling | None = None,
    ) -> None:
        self.problem = problem
        # the penalty terms at the last c asked for: a Newton step asks at the same c for
        # ψ before the fused pass and for L_A and its gradient after it
        self._last: tuple[np.ndarray, Penalty] | None = None
        self.cons = cons
        self.sides = sides
        self.rho = float(rho)
        self.scaling = Scaling.none(sides.m) if scaling is None else scaling
        self.rho_rows = self.rho * self.scaling.weights
        self.lam, self.mu_up, self.mu_lo = lam, mu_up, mu_lo
        self.n = problem.n
        self.x0 = x0
        self.lower = problem.lower
        self.upper = problem.upper
        self.bandwidth = problem.bandwidth
        self.extra_nfev = 0
        self.extra_ngev = 0
        self._cache: collections.OrderedDict[bytes, Point] = collections.OrderedDict()

    @property
    def infeasible(self) -> str:
        """The objective's reason for its last +∞, if it gives one."""
        return str(getattr(self.problem, "infeasible", "") or "")

    def _remember(self, x: np.ndarray, point: Point) -> None:
        key = np.asarray(x, dtype=float).tobytes()
        old = self._cache.pop(key, None)
        if old is not None and point.g is None and old.g is not None:
            point = old  # keep the richer record of the same point
        self._cache[key] = point
        while len(self._cache) > _CACHE_SIZE:
            self._cache.popitem(last=False)

    def _known(self, x: np.ndarray) -> Point | None:
        return self._cache.get(np.asarray(x, dtype=float).tobytes())

    def penalty(self, c: np.ndarray) -> Penalty:
        """The PHR terms at c with this subproblem's ρ and multipliers."""
        last = self._last
        if last is not None and (c is last[0] or np.array_equal(c, last[0])):
            return last[1]
        p = penalty(c, self.sides, self.rho_rows, self.lam, self.mu_up, self.mu_lo)
        self._last = (c, p)
        return p

    def _gram(self, Jc: scipy.sparse.csr_array, d: np.ndarray) -> Hessian:
        if self.bandwidth is None:
            return dense_gram(Jc, d)
        return banded_gram(Jc, d, self.bandwidth)

    def _value(self, x: np.ndarray) -> Point:
        """J and c at x (c None where J is not finite), in one pass where the objective
        offers ``fun_and_values``."""
        fused = getattr(self.problem, "fun_and_values", None)
        if fused is not None:
            f, c = fused(x)
            f = float(f)
            return Point(f, np.asarray(c, dtype=float) if math.isfinite(f) else None)
        f = float(self.problem.fun(x))
        if not math.isfinite(f):
            return Point(f)
        return Point(f, np.asarray(self.cons.values(x), dtype=float))

    def fun(self, x: np.ndarray) -> float:
        """L_A(x): +inf where c is not finite (as an infeasible f), NaN where J is NaN."""
        point = self._value(x)
        self._remember(x, point)
        f, c = point.f, point.c
        if c is None:
            return f
        if not np.isfinite(c).all():
            return math.inf
        return f + self.penalty(c).value

    def _point(self, x: np.ndarray, f, g, rows=None) -> Point:
        """Remember J, ∇J and, where J is finite, c and Jc at x (``rows`` = (c, Jc) if the
        objective gave them, else from ``constraints.jacobian``)."""
        f, g = float(f), np.asarray(g, dtype=float)
        if not math.isfinite(f):
            point = Point(f, None, g)
        else:
            c, Jc = self.cons.jacobian(x) if rows is None else rows
            point = Point(f, np.asarray(c, dtype=float), g, as_csr(Jc))
        self._remember(x, point)
        return point

    def _first(self, point: Point) -> tuple[float, np.ndarray, Penalty | None]:
        """(L_A, ∇L_A, the penalty terms) at a point: J and ∇J as they are where J is not
        finite, +inf (and a NaN gradient) where c is not."""
        if point.c is None or point.Jc is None or not math.isfinite(point.f):
            return point.f, point.g, None
        if not np.isfinite(point.c).all():
            return math.inf, np.full(point.g.shape, np.nan), None
        p = self.penalty(point.c)
        return point.f + p.value, point.g + rmatvec(point.Jc, p.psi), p

    def grad(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """(L_A, ∇J + Jcᵀψ)."""
        value, grad, _ = self._first(self._point(x, *self.problem.grad(x)))
        return value, grad

    def hess(self, x: np.ndarray, gauss_newton: bool = False) -> tuple[float, np.ndarray, Hessian]:
        """(L_A, ∇L_A, ∇²J + Σ ψ_i ∇²c_i + Jcᵀ D Jc), banded when the objective is."""
        n = int(self.n)
        lagrangian = getattr(self.problem, "lagrangian_hess", None)
        if lagrangian is not None and not gauss_newton:
            # ψ needs c(x) before the fused pass: the line search has usually evaluated it.
            known = self._known(x)
            c0 = known.c if known is not None and known.c is not None else None
            if c0 is None:
                c0 = np.asarray(self.cons.values(x), dtype=float)
            if np.isfinite(c0).all():
                f, g, c, Jc, H_l = lagrangian(x, self.penalty(c0).psi, 1.0)
                point = self._point(x, f, g, (c, Jc))
                value, grad, p = self._first(point)
                if p is None:
                    return value, grad, H_l
                return value, grad, add_hessians([H_l, self._gram(point.Jc, p.d)], n,
                                                 self.bandwidth)  # fmt: skip
        if gauss_newton:
            f, g, H_j = self.problem.hess(x, gauss_newton=True)
        else:
            f, g, H_j = self.problem.hess(x)
        point = self._point(x, f, g)
        value, grad, p = self._first(point)
        if p is None:
            return value, grad, H_j
        H_c = self.cons.hessian(x, p.psi)
        return value, grad, add_hessians([H_j, H_c, self._gram(point.Jc, p.d)], n,
                                         self.bandwidth)  # fmt: skip

    def value_at(self, x: np.ndarray) -> Point:
        """J and c at x, from the evaluations made there (evaluated again on a miss)."""
        known = self._known(x)
        if known is not None and (known.c is not None or not math.isfinite(known.f)):
            return known
        self.extra_nfev += 1
        point = self._value(x)
        self._remember(x, point)
        return point

    def first_order(self, x: np.ndarray) -> Point:
        """J, ∇J, c and Jc at x (evaluated again only if the inner method did not)."""
        known = self._known(x)
        if (
            known is not None
            and known.g is not None
            and (known.Jc is not None or not math.isfinite(known.f))
        ):
            return known
        self.extra_ngev += 1
        return self._point(x, *self.problem.grad(x))


class Restoration:
    """The violation alone, φ(x) = ½‖sc·(c − P(c))‖² with P the projection onto [lower,
    upper] and sc the rows' scale factors (:class:`Scaling`; ALGENCAN measures the
    infeasibility of the scaled rows too) (implements ``Objective``; the box of the problem
    is kept). With v = c − P(c) and W = diag(sc²): its gradient is JcᵀWv, its Hessian
    Jcᵀ W D Jc + Σ sc_i² v_i ∇²c_i with D_i = 1 on the equalities and the violated sides.
    Used once per infeasibility check (:func:`restore`).

    Args:
        problem: The constrained objective (its box and bandwidth).
        cons: Its constraints.
        sides: Their row classification.
        x0: Start, shape (N,).
        sc: The rows' scale factors, shape (m,); None for 1.
    """

    def __init__(
        self,
        problem: Objective,
        cons: Constraints,
        sides: RowSides,
        x0: np.ndarray,
        sc: np.ndarray | None = None,
    ) -> None:
        self.problem, self.cons, self.sides = problem, cons, sides
        self.w = np.ones(sides.m) if sc is None else np.asarray(sc, dtype=float) ** 2
        self.n = problem.n
        self.x0 = x0
        self.lower = problem.lower
        self.upper = problem.upper
        self.bandwidth = problem.bandwidth

    def _v(self, c: np.ndarray) -> np.ndarray:
        return signed_violation(c, self.sides.lower, self.sides.upper)

    def fun(self, x: np.ndarray) -> float:
        """φ(x) (+inf where c is not finite)."""
        c = np.asarray(self.cons.values(x), dtype=float)
        if not np.isfinite(c).all():
            return math.inf
        v = self._v(c)
        return 0.5 * float(v @ (self.w * v))

    def grad(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """(φ, Jcᵀv)."""
        c, Jc = self.cons.jacobian(x)
        c, Jc = np.asarray(c, dtype=float), as_csr(Jc)
        if not np.isfinite(c).all():
            return math.inf, np.full(int(self.n), np.nan)
        v = self._v(c)
        return 0.5 * float(v @ (self.w * v)), Jc.T @ (self.w * v)

    def hess(self, x: np.ndarray, gauss_newton: bool = False) -> tuple[float, np.ndarray, Hessian]:
        """(φ, ∇φ, ∇²φ), banded when the objective is."""
        c, Jc = self.cons.jacobian(x)
        c, Jc = np.asarray(c, dtype=float), as_csr(Jc)
        n = int(self.n)
        if not np.isfinite(c).all():
            return math.inf, np.full(n, np.nan), np.full((n, n), np.nan)
        v = self._v(c)
        d = self.w * (self.sides.eq | (v != 0))
        gram = dense_gram(Jc, d) if self.bandwidth is None else banded_gram(Jc, d, self.bandwidth)
        H = add_hessians([gram, self.cons.hessian(x, self.w * v)], n, self.bandwidth)
        return 0.5 * float(v @ (self.w * v)), Jc.T @ (self.w * v), H


@dataclasses.dataclass(frozen=True)
class Restored:
    """Outcome of :func:`restore`.

    Attributes:
        stationary: True if the violation could not be reduced below τ times its value:
            the run ended CONVERGED or LINE_SEARCH_FAILED on φ (a stationary point of the
            violation, to working accuracy).
        violation: Max violation at the end.
        nit: Iterations it took.
        status: How the run on φ ended.
        nfev, ngev, nhev, nfact: Its evaluations of φ, ∇φ and ∇²φ and its factorisations,
            with the rows' evaluations of its early-stop checks and of its final one in
            ``nfev``.
        phi_fraction: φ at the end over φ at its start (NaN if that was 0).
    """

    stationary: bool
    violation: float
    nit: int
    status: Status
    nfev: int = 0
    ngev: int = 0
    nhev: int = 0
    nfact: int = 0
    phi_fraction: float = math.nan


def restore(
    problem: Objective,
    cons: Constraints,
    sides: RowSides,
    x: np.ndarray,
    snap: Snapshot,
    solve: InnerSolve,
    rho_ratio: float,
    max_time: float | None,
    sc: np.ndarray | None = None,
    *,
    phi_stop: bool = True,
) -> Restored:
    """Minimise the violation alone from x (module docstring, infeasibility), stopping once
    the max violation is below ``rho_ratio`` times its value at x or, with ``phi_stop``,
    φ below (1 − :data:`RESTORATION_FALL`) φ(x): either shows that x is not a stationary
    point of φ.

    φ falls monotonically along the method's iterates, the max violation need not: on the
    128-span cart-pole at tol 1e-8 the run from outer iteration 4 has φ at 0.93 φ(x) after
    10 iterations and 0.52 after 120, while the max violation swings between 0.29 and 0.74
    N and reaches 0.5 of its start only at iteration 229."""
    target = rho_ratio * snap.violation
    objective = Restoration(problem, cons, sides, x, sc)
    phi0 = objective.fun(x)
    phi_target = (1.0 - RESTORATION_FALL) * phi0 if phi_stop else -math.inf
    checks = 1  # φ(x), and then the rows at each iterate

    def reduced(rec: IterationRecord, z: np.ndarray) -> bool:
        nonlocal checks
        if rec.fun <= phi_target:
            return True
        checks += 1
        c = np.asarray(cons.values(z), dtype=float)
        return bool(violation(c, sides.lower, sides.upper).max(initial=0.0) <= target)

    tol = max(RESTORATION_TOL * snap.violation_scale, np.finfo(float).tiny)
    # Absolute: the user's "relative" would scale the test by φ itself (by ½‖v‖², which
    # made the test pass at once on a two-link run; module docstring).
    run = solve(objective, x, tol, max_time, reduced, criterion_k="absolute")
    c = np.asarray(cons.values(run.x), dtype=float)
    reached = float(violation(c, sides.lower, sides.upper).max(initial=0.0))
    # from the run's end, as ``reached``: its tracker tests convergence before the callback,
    # so a last iterate that converged is not handed to ``reduced``
    stationary = (run.status in (Status.CONVERGED, Status.LINE_SEARCH_FAILED)
                  and reached > target and not float(run.fun) <= phi_target)  # fmt: skip
    fraction = float(run.fun) / phi0 if phi0 > 0 else math.nan
    return Restored(stationary, reached, run.nit, run.status, run.nfev + checks + 1, run.ngev,
                    run.nhev, run.nfact, fraction)  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Snapshot:
    """The KKT measures at the end of one outer iteration (x^k with λ^{k+1}).

    Attributes:
        outer: k.
        x: x^k, shape (N,).
        f: J(x^k).
        grad: ∇J + Jcᵀλ, shape (N,) (NaN if not finite).
        stationarity: ‖x − P(x − grad)‖₂.
        rows: Per-row violation, shape (m,).
        violation: max of ``rows``.
        complementarity: max over the sides of |min(μ_side, slack)|.
        multipliers: λ^{k+1} in our sign convention, shape (m,).
        lam, mu_up, mu_lo: The updated multipliers before the safeguards, shape (m,) each.
        measure: B&M's V^k (module docstring, step 3).
        violation_scale: ‖diag(sc) Jc‖_F ‖sc·v‖₂, v = c − P(c): the size of ∇φ away
            from a stationary point of the (scaled) violation.
        elapsed: Seconds since the start of the run.
    """

    outer: int
    x: np.ndarray
    f: float
    grad: np.ndarray
    stationarity: float
    rows: np.ndarray
    violation: float
    complementarity: float
    multipliers: np.ndarray
    lam: np.ndarray
    mu_up: np.ndarray
    mu_lo: np.ndarray
    measure: float
    violation_scale: float
    elapsed: float

    @property
    def finite(self) -> bool:
        """True if J, the gradient and c were finite."""
        return (
            math.isfinite(self.f)
            and math.isfinite(self.stationarity)
            and math.isfinite(self.violation)
        )


def measure(sub: Subproblem, point: Point, x: np.ndarray, box: Box, outer: int,
            elapsed: float) -> Snapshot:  # fmt: skip
    """Multiplier update (B&M Alg. 4.1 step 2) and the KKT measures at x^k."""
    sides, m = sub.sides, sub.sides.m
    c = point.c
    if (
        point.g is None
        or c is None
        or point.Jc is None
        or not (math.isfinite(point.f) and np.isfinite(c).all() and np.isfinite(point.g).all())
    ):
        nan = np.full(int(sub.n), np.nan)
        rows = np.full(m, np.nan)
        lam = np.where(sides.eq, sub.lam, 0.0) + sub.mu_up - sub.mu_lo
        return Snapshot(outer, x.copy(), point.f, nan, math.nan, rows, math.nan, math.nan, lam,
                        sub.lam, sub.mu_up, sub.mu_lo, math.nan, math.nan, elapsed)  # fmt: skip
    p = sub.penalty(c)
    rho, sc = sub.rho_rows, sub.scaling.sc
    # the equalities' h only: ρ times an inequality's slack (a bound of 1e300) can overflow
    h_eq = np.where(sides.eq, c - sides.upper0, 0.0)
    lam_new = np.where(sides.eq, sub.lam + rho * h_eq, 0.0)
    grad = point.g + rmatvec(point.Jc, p.psi)
    stationarity = float(np.linalg.norm(box.projected_gradient(x, grad)))
    rows = violation(c, sides.lower, sides.upper)
    slack_up = np.where(sides.up, sides.upper0 - c, 0.0)
    slack_lo = np.where(sides.lo, c - sides.lower0, 0.0)
    comp = float(
        max(
            np.max(np.abs(np.minimum(p.mu_up, slack_up)), initial=0.0, where=sides.up),
            np.max(np.abs(np.minimum(p.mu_lo, slack_lo)), initial=0.0, where=sides.lo),
        )
    )
    # B&M's V: max(g, −μ̄/ρ) on the sides (with the multipliers this subproblem used), of
    # the scaled rows: sc_i max(g_i, −μ̄_i/(ρ w_i)) (μ̃/ρ̃ = sc μ/(ρ w) in our units).
    v_up = sc * np.where(sides.up, np.maximum(c - sides.upper0, -sub.mu_up / rho), 0.0)
    v_lo = sc * np.where(sides.lo, np.maximum(sides.lower0 - c, -sub.mu_lo / rho), 0.0)
    h = sc * h_eq
    V = float(max(np.abs(h).max(initial=0.0), np.abs(v_up).max(initial=0.0),
                  np.abs(v_lo).max(initial=0.0)))  # fmt: skip
    v = signed_violation(c, sides.lower, sides.upper)
    entry_row = np.repeat(np.arange(m), np.diff(point.Jc.indptr))
    Jc_norm = math.sqrt(float(np.sum((point.Jc.data * sc[entry_row]) ** 2)))
    scale = Jc_norm * float(np.linalg.norm(sc * v))
    return Snapshot(outer, x.copy(), point.f, grad, stationarity, rows,
                    float(rows.max(initial=0.0)), comp, p.psi, lam_new, p.mu_up, p.mu_lo, V,
                    scale, elapsed)  # fmt: skip


def _kkt_snapshot(outer: int, x: np.ndarray, f: float, g: np.ndarray, c: np.ndarray,
                  Jc: scipy.sparse.csr_array, lam: np.ndarray, sides: RowSides, box: Box,
                  elapsed: float) -> Snapshot:  # fmt: skip
    """The KKT measures at a point reached by the acceleration, with its multipliers λ
    (our sign convention; the side multipliers split from them, B&M's V unknown)."""
    stat, viol, comp, _ = kkt_measures(box, sides, x, g, c, Jc, lam)
    return Snapshot(outer, x.copy(), f, g + rmatvec(Jc, lam), stat,
                    violation(c, sides.lower, sides.upper), viol, comp, lam,
                    np.where(sides.eq, lam, 0.0), np.maximum(lam, 0.0) * sides.up,
                    np.maximum(-lam, 0.0) * sides.lo, math.nan, math.nan, elapsed)  # fmt: skip


def _accelerated_snapshot(acc: Accelerated, outer: int, sides: RowSides, box: Box,
                          elapsed: float) -> Snapshot:  # fmt: skip
    """The KKT measures at a successful acceleration's last point."""
    return _kkt_snapshot(outer, acc.x, acc.f, acc.g, acc.c, acc.Jc, acc.multipliers, sides,
                         box, elapsed)  # fmt: skip


def _stopped_snapshot(problem: Objective, cons: Constraints, sides: RowSides, box: Box,
                      step: Step, outer: int, elapsed: float) -> Snapshot:  # fmt: skip
    """The KKT measures at an acceleration step where the callback stopped the run (J, ∇J,
    c and Jc evaluated there again: the step kept only its summary)."""
    f, g = problem.grad(step.x)
    c, Jc = cons.jacobian(step.x)
    return _kkt_snapshot(outer, step.x, float(f), np.asarray(g, dtype=float),
                         np.asarray(c, dtype=float), as_csr(Jc), step.multipliers, sides, box,
                         elapsed)  # fmt: skip


def kkt_by_least_squares(
    snap: Snapshot, point: Point, box: Box, sides: RowSides, ctol: float
) -> Snapshot:
    """The KKT measures at ``snap.x`` with sign-constrained least-squares multipliers
    (:func:`lienewton.solvers.constraints.least_squares_multipliers`) instead of the
    augmented Lagrangian's ψ; ``snap`` unchanged where J, ∇J, c or Jc are unknown.

    Args:
        snap: The outer iteration's measures.
        point: J, ∇J, c and Jc at ``snap.x``.
        box: The variables' bounds.
        sides: The row classification.
        ctol: Feasibility tolerance (a side within ctol of its bound counts as active).
    """
    if point.g is None or point.c is None or point.Jc is None:
        return snap
    at_lower, at_upper = box.at_bounds(snap.x)
    lam = least_squares_multipliers(point.g, point.Jc, point.c, sides, ~(at_lower | at_upper),
                                    ctol)  # fmt: skip
    stationarity, _, comp, _ = kkt_measures(box, sides, snap.x, point.g, point.c, point.Jc, lam)
    grad = point.g + rmatvec(point.Jc, lam)
    return dataclasses.replace(snap, grad=grad, stationarity=stationarity, complementarity=comp,
                               multipliers=lam)  # fmt: skip


def _better(best: Snapshot | None, new: Snapshot, ctol: float) -> Snapshot:
    """ALGENCAN's best point: lower violation while infeasible, lower J once feasible."""
    if not new.finite:
        return best if best is not None else new
    if best is None or not best.finite:
        return new
    if best.violation > ctol:
        return new if new.violation <= best.violation else best
    return new if new.violation <= ctol and new.f < best.f else best


class _Log:
    """The concatenated history and the user's callback, across subproblems."""

    def __init__(self, start: float, callback: Callback | None) -> None:
        self.start = start
        self.callback = callback
        self.records: list[IterationRecord] = []
        self.stop = False
        self.outer = 0
        self.sub: Subproblem | None = None
        self.offsets = (0.0, 0, 0, 0, 0)  # elapsed, nit, nfev, ngev, nhev before this one
        self.seen = -1  # highest inner iteration handed to the log
        # the warm start's acceleration logged the first subproblem's start (outer 0)
        self.logged_start = False

    def begin(self, outer: int, sub: Subproblem, offsets: tuple) -> None:
        self.outer, self.sub, self.offsets, self.seen = outer, sub, offsets, -1

    def _add(self, rec: IterationRecord, x: np.ndarray) -> IterationRecord | None:
        self.seen = rec.iteration
        if (self.outer > 1 or self.logged_start) and rec.iteration == 0:
            return None  # the previous subproblem's (or acceleration's) last iterate
        assert self.sub is not None
        point = self.sub.value_at(x)
        viol = (
            float(violation(point.c, self.sub.sides.lower, self.sub.sides.upper).max(initial=0.0))
            if point.c is not None
            else math.nan
        )
        t0, nit0, nfev0, ngev0, nhev0 = self.offsets
        out = IterationRecord(
            iteration=nit0 + rec.iteration,
            fun=point.f,
            grad_norm=rec.grad_norm,
            step=rec.step,
            elapsed=t0 + rec.elapsed,
            nfev=nfev0 + rec.nfev,
            ngev=ngev0 + rec.ngev,
            nhev=nhev0 + rec.nhev,
            outer=self.outer,
            violation=viol,
            merit=rec.fun,
        )
        self.records.append(out)
        return out

    def hook(self, rec: IterationRecord, x: np.ndarray) -> bool:
        """The inner tracker's callback: log the iterate and pass it to the user's."""
        out = self._add(rec, x)
        if out is not None and self.callback is not None and self.callback(out, x):
            self.stop = True
        return self.stop

    def tail(self, inner: Result) -> IterationRecord | None:
        """Log the inner run's last record if its tracker did not call back with it."""
        if inner.history and inner.history[-1].iteration > self.seen:
            return self._add(inner.history[-1], inner.x)
        return None

    def steps(self, steps: Sequence[Step], counts: tuple[int, int, int, int],
              elapsed: float, final: bool = True) -> int | None:  # fmt: skip
        """Log an acceleration's steps as iterations nit + 1, … (``merit`` is the
        Lagrangian, ``nhev`` counts from the start's evaluation nhev0) and hand them to the
        user's callback, except the last if ``final`` (the run ends there, and a method's
        final iterate reaches the log only). Returns k if the callback asked to stop at
        step k (the log then ends there), else None."""
        nit, nfev, ngev, nhev0 = counts
        for k, st in enumerate(steps, 1):
            rec = IterationRecord(iteration=nit + k, fun=st.f, grad_norm=st.stationarity,
                                  step=st.step, elapsed=elapsed, nfev=nfev, ngev=ngev,
                                  nhev=nhev0 + k, outer=self.outer, violation=st.violation,
                                  merit=st.lagrangian)  # fmt: skip
            self.records.append(rec)
            if (k < len(steps) or not final) and self.notify(rec, st.x):
                return k
        return None

    def notify(self, rec: IterationRecord | None, x: np.ndarray) -> bool:
        """Hand a record logged by :meth:`tail` to the user's callback; True to stop."""
        if rec is not None and self.callback is not None and self.callback(rec, x):
            self.stop = True
        return self.stop


# The options' valid values (lienewton.solvers.options_check; the method factory checks
# them for every method that takes constraints). Tolerances, penalties and the multiplier
# bound are positive and finite (an infinite rho_max would let ρ overflow to inf); ρ
# must grow by a factor > 1 and the violation must fall by a factor in (0, 1); a ρ0
# above rho_max would be past the cap before the first subproblem. multipliers0's shape
# (m,) is checked once the rows are known (:func:`_initial_multipliers`).
AL_RULES = {
    "ctol": Real(0),
    "max_outer": Count(1),
    "rho0": Real(0, "rho_max", closed_high=True, optional=True),
    "rho_growth": Real(1),
    "rho_ratio": Real(0, 1),
    "rho_max": Real(0),
    "multiplier_bound": Real(0),
    "multipliers0": RealArray("an array of finite real numbers, one per constraint row, "
                              "or None"),
    "scaling": Flag(),
    "accelerate": Flag(optional=True),
    "warm_start": Flag(),
}


def _initial_multipliers(
    sides: RowSides, multipliers0: np.ndarray | None, bound: float, method: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m = sides.m
    if multipliers0 is None:
        z = np.zeros(m)
        return z, z.copy(), z.copy()
    lam0 = np.asarray(multipliers0, dtype=float).reshape(-1)
    if lam0.shape != (m,) or not np.isfinite(lam0).all():
        raise SolverError(f"method {method!r}: multipliers0 must be finite with shape ({m},) "
                          f"(one per constraint row), got shape {lam0.shape}")  # fmt: skip
    lam = np.clip(np.where(sides.eq, lam0, 0.0), -bound, bound)
    mu_up = np.clip(np.where(sides.up, np.maximum(lam0, 0.0), 0.0), 0.0, bound)
    mu_lo = np.clip(np.where(sides.lo, np.maximum(-lam0, 0.0), 0.0), 0.0, bound)
    return lam, mu_up, mu_lo


def augmented_lagrangian(
    problem: Objective,
    x0: np.ndarray | None,
    solve: InnerSolve,
    *,
    method: str,
    tol: float,
    criterion: str = "absolute",
    max_time: float | None = None,
    callback: Callback | None = None,
    output: TextIO | None = None,
    ctol: float = 1e-6,
    max_outer: int = 50,
    rho0: float | None = None,
    rho_growth: float = 10.0,
    rho_ratio: float = 0.5,
    rho_max: float = 1e20,
    multiplier_bound: float = 1e20,
    multipliers0: np.ndarray | None = None,
    scaling: bool = True,
    accelerate: bool | None = None,
    warm_start: bool = False,
    exact_hessian: bool = False,
) -> Result:
    """Minimise a constrained objective by the safeguarded PHR method (module docstring).

    Args:
        problem: An objective with ``constraints`` (m > 0).
        x0: Start, shape (N,); None for ``problem.x0``. Projected into the box.
        solve: ``solve(subproblem, x0, tol, max_time, callback, *, criterion_k,
            max_iter_k) -> Result``: one inner run of the method on L_A (built by
            :mod:`lienewton.solvers.method`), with the test ``criterion_k`` ("absolute"
            here) and at most ``max_iter_k`` iterations (None: the method's own limit).
        method: Name stored in the result and printed.
        tol: Stationarity tolerance (the Lagrangian's projected-gradient 2-norm).
        criterion: "absolute" or "relative" (as for the unconstrained methods).
        max_time: Wall-clock budget in seconds for the whole run (all subproblems).
        callback: ``callback(record, x)`` for every logged iterate; True stops the run.
        output: Text stream for the inner lines, one line per outer iteration and a summary.
        ctol: Feasibility and complementarity tolerance, per row in its own units.
        max_outer: Maximum number of outer iterations.
        rho0: Initial penalty; None for B&M's scaled formula (:func:`initial_penalty`).
        rho_growth: γ, the factor of a penalty increase.
        rho_ratio: τ, the decrease of V^k that keeps the penalty.
        rho_max: Largest penalty; reaching it while infeasible ends INFEASIBLE.
        multiplier_bound: B of the safeguards λ̄ ∈ [−B, B], μ̄ ∈ [0, B].
        multipliers0: Initial multipliers, shape (m,), in our sign convention (e.g. from a
            previous run); None for zeros.
        scaling: ALGENCAN's scaling of J and the rows at x⁰ (:class:`Scaling`); False
            for one ρ on the rows as given.
        accelerate: Newton's method on the KKT system after each outer iteration from the
            second (:mod:`lienewton.solvers.kkt_newton`); None for on exactly when the
            inner method uses the exact Hessian (``exact_hessian``), True refused
            otherwise (it would hand a first-order method second derivatives).
        warm_start: x0 (and ``multipliers0``, if given) is a solution of a nearby problem,
            e.g. a plan refined by knot insertion: the acceleration is tried there first
            (module docstring). Needs the acceleration.
        exact_hessian: Set by the method factory: the inner method uses ``hess``.

    Returns:
        The :class:`~lienewton.solvers.result.Result` with the constraint fields filled in.
    """
    start = time.perf_counter()
    check_settings(tol, 0, criterion)
    check_options(method, AL_RULES, dict(
        ctol=ctol, max_outer=max_outer, rho0=rho0, rho_growth=rho_growth, rho_ratio=rho_ratio,
        rho_max=rho_max, multiplier_bound=multiplier_bound, multipliers0=multipliers0,
        scaling=scaling, accelerate=accelerate, warm_start=warm_start))  # fmt: skip
    cons = constraints_of(problem)
    if cons is None:
        raise SolverError("augmented_lagrangian needs an objective with constraints (m > 0)")
    if accelerate and not exact_hessian:
        raise SolverError(f"accelerate=True: method {method!r} does not use the exact Hessian, "
                          "and the acceleration is Newton's method on the KKT system "
                          "(newton's option)")  # fmt: skip
    accelerate = exact_hessian if accelerate is None else bool(accelerate)
    if warm_start and not accelerate:
        raise SolverError(f"warm_start=True: method {method!r} runs without the acceleration "
                          "(Newton's method on the KKT system from the warm start; newton's, "
                          "with accelerate on)")  # fmt: skip
    sides = RowSides.of(cons)
    box, x = start_point(problem, x0)
    n, bandwidth = int(problem.n), problem.bandwidth
    relative = criterion == "relative"

    def label(i: int) -> str:
        return row_label(cons, i)

    # At x⁰: J and c for ρ_1 (and ∇J, Jc for the scaling), and Jc checked once for its
    # banded row structure.
    if scaling:
        f0, g0 = problem.grad(x)
        f0 = float(f0)
    else:
        f0 = float(problem.fun(x))
    c_start, Jc_start = cons.jacobian(x)
    Jc_start = check_jacobian(c_start, Jc_start, sides.m, n, bandwidth, label)
    c_start = np.asarray(c_start, dtype=float)
    scale_rows = Scaling.at(g0, Jc_start) if scaling else Scaling.none(sides.m)
    rho = initial_penalty(f0, c_start, sides, scale_rows) if rho0 is None else float(rho0)
    lam, mu_up, mu_lo = _initial_multipliers(sides, multipliers0, multiplier_bound, method)
    eps = max(tol, math.sqrt(tol))

    log = _Log(start, callback)
    nit = nhev = nfact = nskip = 0
    nfev, ngev = (0, 1) if scaling else (1, 0)  # J(x⁰) (and ∇J(x⁰)) for ρ_1 and the scaling
    snap: Snapshot | None = None
    best: Snapshot | None = None
    status: Status | None = None
    detail = ""
    V_prev = math.inf
    smallest = math.inf  # smallest violation of the earlier outer iterations
    stall = 0
    no_step = False  # the last inner run failed its line search without a step
    f_start = f0  # J at the start of the current subproblem
    ls_note = ""  # the least-squares multipliers' KKT residual, for the messages
    # ALGENCAN's penalty restart (module docstring): consecutive inner failures at
    # feasible points, and the bounds rhoa, rhob of a restarted ρ and the floor rhoc of
    # later increases.
    failures = 0
    rho_a, rho_b, rho_c = RHO_INIT_RANGE[0], RHO_INIT_RANGE[1], RHO_INIT_RANGE[0]
    failed_at = math.inf  # the violation where the last acceleration failed
    accel_failures = 0

    def out_of_time() -> bool:
        return max_time is not None and time.perf_counter() - start >= max_time

    if warm_start:
        # Newton's method on the KKT system from the warm start, before any subproblem,
        # whose zero multipliers and first penalty would leave it (module docstring).
        if not scaling:
            f0, g0 = problem.grad(x)
            f0 = float(f0)
            ngev += 1
        at_lower, at_upper = box.at_bounds(x)
        lam_start = (
            np.where(sides.eq, lam, 0.0) + mu_up - mu_lo
            if multipliers0 is not None
            else least_squares_multipliers(g0, Jc_start, c_start, sides,
                                           ~(at_lower | at_upper), ctol)
        )  # fmt: skip
        acc = kkt_newton(
            problem, cons, sides, box, x, lam_start,
            sides.up & ((c_start >= sides.upper0 - ctol) | (lam_start > 0)),
            sides.lo & ((c_start <= sides.lower0 + ctol) | (lam_start < 0)),
            rho * scale_rows.weights, tol=tol, ctol=ctol, relative=relative,
            max_iter=START_MAX_ITER, check_time=out_of_time,
        )  # fmt: skip
        nhev += acc.evaluations
        nfact += acc.factorizations
        if output is not None:
            print(f"{method} acceleration from the start: {acc.note} ({len(acc.steps)} steps, "
                  f"|pgL| {acc.stationarity:.3e}, viol {acc.violation:.3e})",
                  file=output)  # fmt: skip
        closer = (
            acc.start is not None and math.isfinite(acc.f)
            and acc.stationarity < acc.start.stationarity
            and acc.violation < acc.start.violation
        )  # fmt: skip
        if acc.start is not None and (acc.success or closer):
            elapsed = time.perf_counter() - start
            first = acc.start
            rec0 = IterationRecord(iteration=0, fun=first.f, grad_norm=first.stationarity,
                                   step=0.0, elapsed=elapsed, nfev=nfev, ngev=ngev,
                                   nhev=nhev - acc.evaluations + 1, outer=0,
                                   violation=first.violation, merit=first.lagrangian)  # fmt: skip
            log.records.append(rec0)
            if acc.steps:
                log.notify(rec0, x)
            stop_at = log.steps(acc.steps, (0, nfev, ngev, nhev - acc.evaluations + 1),
                                elapsed, final=acc.success)  # fmt: skip
            if stop_at is not None:
                snap = _stopped_snapshot(problem, cons, sides, box, acc.steps[stop_at - 1], 0,
                                         time.perf_counter() - start)  # fmt: skip
                return _result(
                    snap, snap, Status.CALLBACK_STOP, "the callback asked to stop", box,
                    cons_label=label, method=method, start=start,
                    counts=(stop_at, nfev, ngev + 1, nhev, nfact, nskip), outer=0,
                    history=log.records, output=output,
                )  # fmt: skip
            nit = len(acc.steps)
        if acc.success and acc.start is not None:
            snap = _accelerated_snapshot(acc, 0, sides, box, elapsed)
            detail = (f"KKT by Newton's method on the active set's KKT system from the start "
                      f"({len(acc.steps)} steps, no subproblem)")  # fmt: skip
            return _result(
                snap, snap, Status.CONVERGED, detail, box, cons_label=label, method=method,
                start=start, counts=(nit, nfev, ngev, nhev, nfact, nskip), outer=0,
                history=log.records, output=output,
            )  # fmt: skip
        failed_at = float(violation(c_start, sides.lower, sides.upper).max(initial=0.0))
        accel_failures = 1
        if closer:
            # Closer to a KKT point than the start (e.g. stalled at the rounding floor just
            # above tol): the subproblems go on from there, with its multipliers; its
            # steps are in the history (as outer iteration 0).
            log.logged_start = True
            x, f0, f_start = acc.x.copy(), acc.f, acc.f
            lam, mu_up, mu_lo = _initial_multipliers(sides, acc.multipliers, multiplier_bound,
                                                       method)  # fmt: skip
    outer = 0
    for outer in range(1, int(max_outer) + 1):
        elapsed = time.perf_counter() - start
        remaining = None if max_time is None else max(max_time - elapsed, 0.0)
        if outer > 1 and remaining == 0.0:
            outer -= 1
            status = Status.BUDGET_EXHAUSTED
            break
        sub = Subproblem(problem, cons, sides, rho, lam, mu_up, mu_lo, x, scale_rows)
        log.begin(outer, sub, (elapsed, nit, nfev, ngev, nhev))
        # The inner test is absolute, ε_k times the outer scale max(1, |J|) at the
        # subproblem's start for criterion "relative": the Tracker's relative test would
        # scale by |L_A|, which grows with ρ·violation² and let an infeasible point pass
        # with ‖∇L_A‖ = 1e20 once ρ was large (module docstring).
        inner_scale = max(1.0, abs(f_start)) if relative and math.isfinite(f_start) else 1.0
        inner = solve(sub, x, eps * inner_scale, remaining, log.hook, criterion_k="absolute",
                      max_iter_k=FIRST_MAX_ITER if outer == 1 else None)  # fmt: skip
        last = log.tail(inner)
        nit += inner.nit
        nhev += inner.nhev
        nfact += inner.nfact
        nskip += inner.nskip
        x = inner.x
        point = sub.first_order(x)
        nfev += inner.nfev + sub.extra_nfev
        ngev += inner.ngev + sub.extra_ngev
        snap = measure(sub, point, x, box, outer, time.perf_counter() - start)
        best = _better(best, snap, ctol)
        scale = max(1.0, abs(snap.f)) if relative and snap.finite else 1.0
        converged = (
            snap.finite
            and snap.stationarity <= tol * scale
            and snap.violation <= ctol
            and snap.complementarity <= ctol
        )
        by_least_squares = None
        if not converged and snap.finite and snap.violation <= ctol:
            # Converged is a property of the point, decided by the KKT test alone: ψ is one
            # multiplier estimate, and a poor one when the subproblem was not solved (its
            # line search failed on an ill-conditioned L_A; measured on the two-link at
            # m = 48: |pgL| 1.9e-3 with ψ, 8.5e-6 with least-squares multipliers at the
            # same feasible point), so a feasible point is tested again with the
            # sign-constrained least-squares multipliers.
            by_least_squares = kkt_by_least_squares(snap, point, box, sides, ctol)
            if (by_least_squares.stationarity <= tol * scale
                    and by_least_squares.complementarity <= ctol):  # fmt: skip
                detail = (
                    f"KKT to tol with least-squares multipliers (|pgL| "
                    f"{by_least_squares.stationarity:.3e}; {snap.stationarity:.3e} with the "
                    f"augmented Lagrangian's estimate, the subproblem ended "
                    f"{inner.status.name})"
                )
                snap, converged = by_least_squares, True
        if (not converged and accelerate and outer >= ACCEL_AFTER and snap.finite
                and inner.status not in _ENDING
                and snap.measure <= rho_ratio * V_prev
                and snap.violation <= ACCEL_RETRY * failed_at
                and accel_failures < ACCEL_ATTEMPTS):  # fmt: skip
            # the subproblem's last iterate reaches the callback before the steps
            if log.notify(last, x):
                status = Status.CALLBACK_STOP
                break
            last = None
            acc = kkt_newton(problem, cons, sides, box, x, snap.multipliers,
                             sides.up & (snap.mu_up > 0), sides.lo & (snap.mu_lo > 0),
                             sub.rho_rows, tol=tol, ctol=ctol, relative=relative,
                             check_time=out_of_time)  # fmt: skip
            nhev += acc.evaluations
            nfact += acc.factorizations
            if output is not None:
                print(f"{method} acceleration after outer {outer}: {acc.note} "
                      f"({len(acc.steps)} steps, |pgL| {acc.stationarity:.3e}, "
                      f"viol {acc.violation:.3e})", file=output)  # fmt: skip
            if acc.success:
                stop_at = log.steps(acc.steps, (nit, nfev, ngev, nhev - acc.evaluations + 1),
                                    time.perf_counter() - start)  # fmt: skip
                if stop_at is not None:
                    snap = _stopped_snapshot(problem, cons, sides, box, acc.steps[stop_at - 1],
                                             outer, time.perf_counter() - start)  # fmt: skip
                    nit, ngev, x = nit + stop_at, ngev + 1, snap.x
                    status, detail = Status.CALLBACK_STOP, "the callback asked to stop"
                    break
                nit += len(acc.steps)
                snap = _accelerated_snapshot(acc, outer, sides, box, time.perf_counter() - start)
                best = _better(best, snap, ctol)
                x = acc.x
                converged = True
                detail = (
                    f"KKT by Newton's method on the active set's KKT system after outer "
                    f"iteration {outer} ({len(acc.steps)} steps)"
                )
            else:
                failed_at = snap.violation
                accel_failures += 1
        ls_note = (
            "" if by_least_squares is None
            else f", {by_least_squares.stationarity:.3e} with least-squares multipliers"
        )  # fmt: skip
        if output is not None:
            print(
                f"{method} outer {outer:3d}  f {snap.f: .9e}  viol {snap.violation:.3e}"
                f"  compl {snap.complementarity:.3e}  |pgL| {snap.stationarity:.3e}"
                f"  rho {rho:.2e}  inner {inner.nit} {inner.status.name} (tol {eps:.1e})",
                file=output,
            )
        if converged:
            status = Status.CONVERGED
            break
        if inner.status in _ENDING:
            status, detail = inner.status, inner.detail
            break
        if inner.status is Status.MAX_ITER and inner.nit == 0:
            status, detail = Status.MAX_ITER, "the subproblem could take no step (max_iter = 0)"
            break
        feasible = max(snap.violation, snap.complementarity) <= ctol
        failures = failures + 1 if feasible and inner.status is not Status.CONVERGED else 0
        if inner.status is Status.LINE_SEARCH_FAILED and inner.nit == 0 and no_step:
            status = Status.LINE_SEARCH_FAILED
            detail = (
                f"two subproblems in a row found no decrease from the same point (|pgL| "
                f"{snap.stationarity:.3e}{ls_note}, violation {snap.violation:.3e})"
            )
            break
        no_step = inner.status is Status.LINE_SEARCH_FAILED and inner.nit == 0
        if feasible and failures >= 2:
            # ALGENCAN's rhorestart: two inner failures in a row at feasible points mean
            # that ρ, not the multipliers, keeps the subproblem from being solved (L_A's
            # curvature ρ w_i ‖∇c_i‖² on hundreds of near-active rows): ρ is computed from
            # scratch, between bounds that close in on 1 with every restart.
            rho_a, rho_b = min(rho_a * rho_growth, 1.0), max(rho_b / rho_growth, 1.0)
            rho_c *= rho_growth
            fresh = min(max(initial_penalty(snap.f, point.c, sides, scale_rows), rho_a), rho_b)
            if fresh < rho:
                if output is not None:
                    print(f"{method} penalty restart after outer {outer}: rho {rho:.2e} -> "
                          f"{fresh:.2e} ({failures} inner failures at feasible points)",
                          file=output)  # fmt: skip
                rho, failures = fresh, 0
            elif inner.status is Status.LINE_SEARCH_FAILED and eps <= tol:
                status = Status.LINE_SEARCH_FAILED
                detail = (
                    f"feasible to ctol, but {failures} subproblems in a row at tol {tol:.1e} "
                    f"found no decrease (|pgL| {snap.stationarity:.3e}{ls_note}) and the "
                    f"penalty restart cannot lower rho = {rho:.1e}"
                )
                break
        # Step 3: the penalty (B&M Alg. 4.1 with ALGENCAN's feasibility guard).
        increase = outer > 1 and not feasible and snap.measure > rho_ratio * V_prev
        V_prev = snap.measure
        solved = inner.status in (Status.CONVERGED, Status.LINE_SEARCH_FAILED)
        stalled = snap.violation > ctol and snap.violation > rho_ratio * smallest
        stall = stall + 1 if (increase and solved and stalled) else 0
        smallest = min(smallest, snap.violation)
        if stall >= STALL_OUTER:
            remaining = (
                None if max_time is None else max(max_time - (time.perf_counter() - start), 0.0)
            )
            restored = restore(problem, cons, sides, x, snap, solve, rho_ratio, remaining,
                               scale_rows.sc)  # fmt: skip
            nfev += restored.nfev
            ngev += restored.ngev
            nhev += restored.nhev
            nfact += restored.nfact
            if output is not None:
                print(
                    f"{method} restoration from outer {outer}: violation {snap.violation:.3e}"
                    f" -> {restored.violation:.3e}, the squared violation φ to "
                    f"{restored.phi_fraction:.3g} of its start, in {restored.nit} iterations"
                    f" ({restored.status.name})",
                    file=output,
                )
            if restored.stationary:
                status = Status.INFEASIBLE
                detail = (
                    f"the violation stalled over {stall} penalty increases (rho = {rho:.1e}) "
                    f"and minimising the violation alone from there reached only "
                    f"{restored.violation:.6g} ({restored.status.name.lower()} after "
                    f"{restored.nit} iterations)"
                )
                break
            stall = 0
        if outer == 1 and rho0 is None and point.c is not None and snap.finite:
            # ALGENCAN 3.1.1 computes ρ from scratch in its first two outer iterations: at
            # x¹ as at x⁰ (comprhoini), after a first subproblem of at most 10 steps.
            rho = initial_penalty(snap.f, point.c, sides, scale_rows)
        if increase:
            rho = max(rho * rho_growth, rho_c)
            if rho > rho_max:
                if snap.violation > ctol and solved:
                    status = Status.INFEASIBLE
                    detail = f"the penalty would exceed rho_max = {rho_max:.1e}"
                    break
                if snap.violation > ctol:  # subproblems cut short show no infeasibility
                    status = Status.MAX_ITER
                    detail = (f"the penalty would exceed rho_max = {rho_max:.1e} with the "
                              f"subproblem ended at its iteration limit ({inner.nit} "
                              "iterations): not shown infeasible; raise max_iter")
                    break
                rho = rho_max
        # Step 4: safeguarded multipliers for the next subproblem.
        lam = np.clip(snap.lam, -multiplier_bound, multiplier_bound)
        mu_up = np.clip(snap.mu_up, 0.0, multiplier_bound)
        mu_lo = np.clip(snap.mu_lo, 0.0, multiplier_bound)
        # The inner tolerance (ALGENCAN epsopk).
        near = max(snap.violation, snap.complementarity) <= max(ctol, math.sqrt(ctol))
        if near and snap.stationarity <= max(tol, math.sqrt(tol)) * scale:
            eps = max(tol, min(rho_ratio * snap.stationarity / scale, 0.1 * eps))
        f_start = snap.f
        if log.notify(last, x):
            status = Status.CALLBACK_STOP
            break
    else:
        status = Status.MAX_ITER
        assert snap is not None
        detail = (
            f"max_outer = {max_outer} outer iterations: violation {snap.violation:.3e} "
            f"(ctol {ctol:.1e}), complementarity {snap.complementarity:.3e}, "
            f"|pgL| {snap.stationarity:.3e}{ls_note}"
        )
    assert snap is not None and status is not None
    report = snap
    if status is Status.INFEASIBLE:
        assert best is not None
        report = best
        worst = int(np.nanargmax(report.rows))
        detail = (
            f"smallest violation {report.violation:.6g} (ctol {ctol:.1e}) at outer iteration "
            f"{report.outer}, worst row {worst}: {label(worst)}; {detail}"
        )
    return _result(
        report, best, status, detail, box, cons_label=label, method=method, start=start,
        counts=(nit, nfev, ngev, nhev, nfact, nskip), outer=outer, history=log.records,
        output=output,
    )  # fmt: skip


def _result(
    report: Snapshot,
    best: Snapshot | None,
    status: Status,
    detail: str,
    box: Box,
    *,
    cons_label: Callable[[int], str],
    method: str,
    start: float,
    counts: tuple[int, int, int, int, int, int],
    outer: int,
    history: list[IterationRecord],
    output: TextIO | None,
) -> Result:
    nit, nfev, ngev, nhev, nfact, nskip = counts
    at_lower, at_upper = box.at_bounds(report.x)
    rows = report.rows
    worst = ""
    if rows.size and np.isfinite(rows).any() and np.nanmax(rows) > 0:
        worst = cons_label(int(np.nanargmax(rows)))
    if best is None or not best.finite:
        best_x, best_fun, time_to_best = report.x, math.inf, 0.0
    else:
        best_x, best_fun, time_to_best = best.x, best.f, best.elapsed
    wall = time.perf_counter() - start
    result = Result(
        x=report.x.copy(),
        fun=float(report.f),
        grad=np.array(report.grad, dtype=float),
        grad_norm=report.stationarity,
        status=status,
        nit=nit,
        nfev=nfev,
        ngev=ngev,
        nhev=nhev,
        wall_time=wall,
        history=tuple(history),
        active_lower=at_lower,
        active_upper=at_upper,
        best_x=best_x.copy(),
        best_fun=float(best_fun),
        time_to_best=time_to_best,
        method=method,
        detail=detail,
        nfact=nfact,
        nskip=nskip,
        constraint_violation=report.violation,
        multipliers=np.array(report.multipliers, dtype=float),
        multiplier_norm=float(np.abs(report.multipliers).max(initial=0.0)),
        complementarity=report.complementarity,
        outer_iterations=outer,
        worst_constraint=worst,
    )
    if output is not None:
        print(
            f"{method}: {status.name} ({status.message}) after {outer} outer and {nit} inner "
            f"iterations, f {result.fun:.9e}, violation {result.constraint_violation:.3e}, "
            f"|pgL| {result.grad_norm:.3e}, nfev {nfev}, ngev {ngev}, nhev {nhev}, "
            f"nfact {nfact}, {wall:.3f}s",
            file=output,
        )
    return result
