"""Newton's method on the KKT system, by SQP steps: the augmented Lagrangian's
acceleration (Birgin & Martínez, *Improving ultimate convergence of an augmented
Lagrangian method*, Optim. Methods Softw. 23 (2008) 177–195; ALGENCAN's "acceleration
process").

Near a solution the PHR outer loop (:mod:`lienewton.solvers.augmented_lagrangian`)
converges only linearly in the multipliers: each outer iteration costs at least one new
Hessian for a decade of violation (measured on the two-link with |u| ≤ 9.7 N·m: 9 outer
iterations, 34 Hessians for 25 inner steps). Once the active set is nearly known, the KKT
conditions of the problem with that set held as equalities are a square nonlinear system,

    ∇J(x) + J_A(x)ᵀ λ_A = 0,    c_A(x) = b_A                                    (KKT)

and Newton's method on it converges quadratically from close enough, with the exact
Hessian of the Lagrangian H = ∇²J + Σ λ_i ∇²c_i the objective gives in one pass
(``lagrangian_hess``).

Each step is the SQP step of that system with the active set left to the step's quadratic
program (:func:`sqp_step`):

    min ½ dᵀ H d + ∇Jᵀ d   s.t.   lower ≤ c + Jc d ≤ upper,   box(x + d),

first by the active-set method :func:`lienewton.solvers.equality_qp.hold_active` from
the last step's set (at the start the sides the PHR estimate ψ makes active, μ̄ + ρ g > 0):
wrong-signed sides leave, broken ones enter, each set an equality solve

    [ H_FF   J_AFᵀ ] [ dx_F ]     [ ∇J_F      ]
    [ J_AF   0     ] [ λ_A⁺ ]  = −[ c_A − b_A ]

on a maximal independent subset of the active rows (limits held at consecutive nodes are
degenerate on a spline) and on the free variables F. Where that does not settle (a
singular system of nearly dependent rows, or a cycle), the QP is solved by the interior
point of :mod:`lienewton.solvers.qp`, which picks the set itself and ends on its vertex.
Measured: the two-link with |u| ≤ 9.7 N·m at 51 control points (the Crocoddyl ladder's
rung, 4 nodes per span), whose first attempt after outer 3 had 36 active rows, 29 of them
independent at the rank test and a KKT matrix of condition 2.9e21: the old active-set
step failed there and the run took 10 outer iterations and 47 Hessians; the interior
point's vertex converges in 2 steps, 3 outer iterations and 24 Hessians.

The guess and its safeguards (choices the paper and B&M leave open, ours):

* Success is the AL's own KKT test (projected gradient of the Lagrangian ≤ tol, violation
  and complementarity ≤ ctol, with the signs right) *and* the second-order check below; a
  run of at most :data:`MAX_ITER` steps that does not pass, or whose KKT residual grows
  :data:`GROWTH_LIMIT` steps in a row, or whose step's QP has no solution (infeasible,
  or H not positive on its free directions: at a saddle or maximum of (KKT) there is no
  minimising step), is a failure and changes nothing: the outer loop goes on from x^k
  with its own multipliers. So the acceleration can cost evaluations but never changes
  what CONVERGED means.
* Second order: a KKT point of (KKT) can be a saddle or a maximum. Accepted only where
  Zᵀ H Z is positive definite on the null space Z of the equalities' and the strongly
  active sides' gradients on the free variables, the second-order sufficient condition
  of a strict local minimum (:func:`second_order_ok`: H + J_Aᵀ diag(ρ w)_A J_A positive
  definite at the AL's row penalties suffices; otherwise the inertia of the KKT matrix
  decides, up to :data:`INERTIA_SIZE`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg

from lienewton.solvers.banded import BandedHessian
from lienewton.solvers.bounds import Box
from lienewton.solvers.constraints import (
    Constraints,
    RowSides,
    add_hessians,
    as_csr,
    banded_gram,
    dense_gram,
    rmatvec,
    violation,
)
from lienewton.solvers.equality_qp import dense_kkt, hold_active, independent_rows
from lienewton.solvers.objective import Hessian, Objective
from lienewton.solvers.qp import solve_qp

MAX_ITER = 8
# From a warm start more: the active set of a plan refined by knot insertion can take a
# while to settle (measured: gymnasium's double pendulum at 256 spans from its 128-span
# optimum, the KKT residual up and down for 10 steps, then quadratic, KKT after 15).
START_MAX_ITER = 30
GROWTH_LIMIT = 2
# The second-order check's exact test (inertia of the KKT matrix, dense LDLᵀ) up to this
# size, and the relative size of a pivot counted as zero there.
INERTIA_SIZE = 4000
INERTIA_RTOL = 1e-12


@dataclasses.dataclass(frozen=True)
class Step:
    """One evaluated iterate of the acceleration.

    Attributes:
        x: The point, shape (N,).
        f: J(x).
        lagrangian: J + Σ_A λ_i (c_i − b_i).
        stationarity: ‖x − P(x − (∇J + Jcᵀλ))‖₂.
        violation: Max violation.
        step: ‖x − previous x‖₂ (0 for the start).
        multipliers: λ there, shape (m,).
    """

    x: np.ndarray
    f: float
    lagrangian: float
    stationarity: float
    violation: float
    step: float
    multipliers: np.ndarray


@dataclasses.dataclass(frozen=True)
class Accelerated:
    """Outcome of :func:`accelerate`.

    Attributes:
        success: True if the last point passed the KKT and second-order tests.
        x: The last point, shape (N,).
        f: J there.
        g: ∇J there, shape (N,).
        c: The rows there, shape (m,).
        Jc: Their Jacobian, CSR (m, N).
        multipliers: λ in the AL's sign convention, shape (m,) (0 off the active set).
        stationarity, violation, complementarity: The KKT measures there.
        start: The start evaluated (its Lagrangian, with the given multipliers), or None
            if nothing was evaluated.
        steps: The evaluated iterates after the start, in order (one Lagrangian
            evaluation and one factorisation each).
        evaluations: Lagrangian evaluations (with Hessian) made.
        factorizations: Matrices factorised (KKT systems, solved again after dropping
            sides, and the second-order check's).
        note: Why it stopped.
    """

    success: bool
    x: np.ndarray
    f: float
    g: np.ndarray
    c: np.ndarray
    Jc: scipy.sparse.csr_array
    multipliers: np.ndarray
    stationarity: float
    violation: float
    complementarity: float
    start: Step | None
    steps: tuple[Step, ...]
    evaluations: int
    factorizations: int
    note: str


Evaluation = tuple[float, np.ndarray, np.ndarray, scipy.sparse.csr_array, Hessian]


def lagrangian(problem: Objective, cons: Constraints, x: np.ndarray, mult: np.ndarray
               ) -> Evaluation:  # fmt: skip
    """(J, ∇J, c, Jc, ∇²J + Σ mult_i ∇²c_i) at x, in one pass where the objective offers
    ``lagrangian_hess``."""
    fused = getattr(problem, "lagrangian_hess", None)
    if fused is not None:
        f, g, c, Jc, H = fused(x, mult, 1.0)
        return float(f), np.asarray(g, dtype=float), np.asarray(c, dtype=float), as_csr(Jc), H
    f, g, H_j = problem.hess(x)
    c, Jc = cons.jacobian(x)
    H = add_hessians([H_j, cons.hessian(x, mult)], int(problem.n), problem.bandwidth)
    return float(f), np.asarray(g, dtype=float), np.asarray(c, dtype=float), as_csr(Jc), H


def _finite(ev: Evaluation) -> bool:
    f, g, c, _, H = ev
    Hd = H.ab if isinstance(H, BandedHessian) else np.asarray(H)
    return bool(math.isfinite(f) and np.isfinite(g).all() and np.isfinite(c).all()
                and np.isfinite(Hd).all())  # fmt: skip


def kkt_measures(box: Box, sides: RowSides, x, g, c, Jc, lam) -> tuple[float, float, float, bool]:
    """(stationarity, violation, complementarity, signs right) at x with λ."""
    stat = float(np.linalg.norm(box.projected_gradient(x, g + rmatvec(Jc, lam))))
    viol = float(violation(c, sides.lower, sides.upper).max(initial=0.0))
    slack_up = np.where(sides.up, sides.upper0 - c, 0.0)
    slack_lo = np.where(sides.lo, c - sides.lower0, 0.0)
    comp = float(max(
        np.max(np.abs(np.minimum(np.maximum(lam, 0.0), slack_up)), initial=0.0, where=sides.up),
        np.max(np.abs(np.minimum(np.maximum(-lam, 0.0), slack_lo)), initial=0.0, where=sides.lo),
    ))  # fmt: skip
    return stat, viol, comp, not bool(wrong_signs(lam, c, sides).any())


def wrong_signs(lam: np.ndarray, c: np.ndarray, sides: RowSides) -> np.ndarray:
    """(m,) bool: the rows whose λ has the wrong sign. λ on a row that is only an upper side
    must be ≥ 0, only a lower side ≤ 0; a two-sided row takes the sign of the side it is
    nearer; an equality any."""
    near_up = np.abs(c - sides.upper0) <= np.abs(c - sides.lower0)
    return ~sides.eq & (((lam < 0) & sides.up & (near_up | ~sides.lo))
                        | ((lam > 0) & sides.lo & (~near_up | ~sides.up)))  # fmt: skip


def _inertia(K: np.ndarray) -> tuple[int, int, int]:
    """(positive, negative, zero) eigenvalue counts of a symmetric matrix, from its
    Bunch–Kaufman factorisation P L D Lᵀ Pᵀ (Sylvester's law of inertia: D's 1×1 and 2×2
    blocks carry the signs), zero below :data:`INERTIA_RTOL` of the largest |D|."""
    _, D, _ = scipy.linalg.ldl(K, lower=True, check_finite=False)
    n = D.shape[0]
    scale = float(np.abs(D).max(initial=0.0)) or 1.0
    pos = neg = zero = 0
    k = 0
    while k < n:
        if k + 1 < n and D[k + 1, k] != 0.0:  # a 2×2 block
            vals = np.linalg.eigvalsh(D[k : k + 2, k : k + 2])
            k += 2
        else:
            vals = np.array([D[k, k]])
            k += 1
        for v in vals:
            if abs(v) <= INERTIA_RTOL * scale:
                zero += 1
            elif v > 0:
                pos += 1
            else:
                neg += 1
    return pos, neg, zero


def second_order_ok(
    problem: Objective,
    H: Hessian,
    Jc: scipy.sparse.csr_array,
    rows: np.ndarray,
    rho_rows: np.ndarray,
    free: np.ndarray,
) -> bool:
    """True if Zᵀ H Z is positive definite on the null space Z of the rows ``rows`` (an
    independent set) restricted to the free variables: the second-order sufficient
    condition of a strict local minimum.

    First the cheap sufficient test, H + J_Aᵀ diag(ρ w) J_A positive definite on the free
    variables (a banded Cholesky at the AL's row penalties; on Z it is Zᵀ H Z); failing
    that, the exact one, the inertia of the KKT matrix [H_FF J_AFᵀ; J_AF 0], which is
    (n_F, |A|, 0) exactly when Zᵀ H Z is positive definite (Gould 1985), for systems up to
    :data:`INERTIA_SIZE`; larger ones fail the check (the step is then not accepted).
    """
    n, b = int(problem.n), problem.bandwidth
    d = np.zeros(Jc.shape[0])
    d[rows] = rho_rows[rows]
    gram = dense_gram(Jc, d) if b is None else banded_gram(Jc, d, b)
    M = add_hessians([H, gram], n, b)
    idx = np.flatnonzero(free)
    try:
        if isinstance(M, BandedHessian):
            M.free_block(free).cholesky()
        else:
            np.linalg.cholesky(np.asarray(M)[np.ix_(idx, idx)])
        return True
    except np.linalg.LinAlgError:
        pass
    nf, a = idx.size, rows.size
    if nf + a > INERTIA_SIZE:
        return False
    return _inertia(dense_kkt(H, Jc[rows][:, idx], idx)) == (nf, a, 0)


def sqp_step(H: Hessian, g: np.ndarray, Jc: scipy.sparse.csr_array, c: np.ndarray,
             sides: RowSides, box: Box, x: np.ndarray, bandwidth: int | None, ctol: float,
             up: np.ndarray, lo: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:  # fmt: skip
    """One SQP step: (dx (N,), λ (m,), active upper sides, active lower sides (m,) bool
    each), or None if the step's QP has no solution.

    The QP min ½dᵀHd + ∇Jᵀd s.t. lower ≤ c + Jc d ≤ upper, box(x + d), first by the
    active-set method :func:`~lienewton.solvers.equality_qp.hold_active` from the guess
    ``up``/``lo`` (the last step's, or the augmented Lagrangian's): near a solution the set
    rarely changes, and that is one or two equality solves. Where it does not settle (a
    singular system of nearly dependent rows, or too many changes) by
    :func:`lienewton.solvers.qp.solve_qp`, the interior point, which ends on its own active
    set held (the vertex, not its approach to it, whose J would sit above by about ctol
    times the multipliers) wherever that set settles; its complementarity to 0.1 ctol."""
    lower, upper = sides.lower - c, sides.upper - c
    guess = np.where(up, 1.0, np.where(lo, -1.0, 0.0))
    held = hold_active(H, g, Jc, lower, upper, box.lower - x, box.upper - x, np.zeros(x.size),
                       guess, np.zeros(x.size), ctol)  # fmt: skip
    if held is not None:
        d, lam, _, ra, _ = held
        return d, lam, sides.up & (ra > 0), sides.lo & (ra < 0)
    q = solve_qp(H, g, Jc, lower, upper, box.lower - x, box.upper - x, bandwidth=bandwidth,
                 ctol=0.1 * ctol)  # fmt: skip
    if not q.converged:
        return None
    return q.d, _signed(q.multipliers, c + Jc @ q.d, sides), sides.up & (q.row_active > 0), \
        sides.lo & (q.row_active < 0)  # fmt: skip


def _signed(lam: np.ndarray, c: np.ndarray, sides: RowSides) -> np.ndarray:
    """The QP's multipliers with any of the wrong sign for the side its row is nearer
    (:func:`wrong_signs`, kkt_measures' test) set to 0: an interior point's off its
    active set are its barrier's, ~μ/slack, of either sign on a row far from both sides."""
    return np.where(wrong_signs(lam, c, sides), 0.0, lam)


def accelerate(
    problem: Objective,
    cons: Constraints,
    sides: RowSides,
    box: Box,
    x: np.ndarray,
    multipliers: np.ndarray,
    active_up: np.ndarray,
    active_lo: np.ndarray,
    rho_rows: np.ndarray,
    *,
    tol: float,
    ctol: float,
    relative: bool = False,
    max_iter: int = MAX_ITER,
    check_time: Callable[[], bool] | None = None,
) -> Accelerated:
    """Newton's method on the KKT system from x^k (module docstring).

    Args:
        problem, cons, sides, box: The constrained problem.
        x: Start x^k, shape (N,).
        multipliers: The AL's estimate ψ at x^k, shape (m,).
        active_up, active_lo: The sides ψ makes active, shape (m,) bool each.
        rho_rows: The AL's row penalties ρ w, shape (m,) (for the second-order check).
        tol: Stationarity tolerance (the AL's).
        ctol: Feasibility and complementarity tolerance.
        relative: Scale ``tol`` by max(1, |J|) at each point (criterion "relative").
        max_iter: Most steps (:data:`MAX_ITER`; the warm start's :data:`START_MAX_ITER`).
        check_time: Called before each evaluation; True if the time budget is spent.
    """
    lam = np.where(sides.eq | active_up | active_lo, multipliers, 0.0)
    up, lo = active_up & ~sides.eq, active_lo & ~sides.eq & ~active_up
    x = np.asarray(x, dtype=float).copy()
    steps: list[Step] = []
    evaluations = factorizations = 0
    residual_prev, growth = math.inf, 0
    note = f"no KKT point within {max_iter} steps"
    ev: Evaluation | None = None
    measures = (math.inf, math.inf, math.inf, False)
    dx = np.zeros_like(x)
    start: Step | None = None
    for it in range(max_iter + 1):
        if check_time is not None and check_time():
            note = "time budget spent"
            break
        ev = lagrangian(problem, cons, x, lam)
        evaluations += 1
        if not _finite(ev):
            note = "a non-finite value"
            break
        f, g, c, Jc, H = ev
        measures = kkt_measures(box, sides, x, g, c, Jc, lam)
        stat, viol, comp, signs = measures
        b_all = np.where(lo, sides.lower0, sides.upper0)
        A = sides.eq | up | lo
        lag = f + float(lam[A] @ (c[A] - b_all[A]))
        step = Step(x.copy(), f, lag, stat, viol, float(np.linalg.norm(dx)), lam.copy())
        if it > 0:
            steps.append(step)
        else:
            start = step
        grad = g + rmatvec(Jc, lam)
        free = ~box.active(x, grad, 0.0)
        scale = max(1.0, abs(f)) if relative else 1.0
        if stat <= tol * scale and viol <= ctol and comp <= ctol and signs:
            strong = independent_rows(Jc, np.flatnonzero(sides.eq | ((up | lo) & (lam != 0))),
                                      free)  # fmt: skip
            factorizations += 1
            if second_order_ok(problem, H, Jc, strong, rho_rows, free):
                return Accelerated(True, x, f, g, c, Jc, lam, stat, viol, comp, start,
                                   tuple(steps), evaluations, factorizations,
                                   f"KKT after {it} steps")  # fmt: skip
            note = "a KKT point that fails the second-order check"
            break
        residual = stat + viol
        growth = growth + 1 if residual > residual_prev else 0
        residual_prev = residual
        if growth >= GROWTH_LIMIT:
            note = f"the KKT residual grew {growth} steps in a row"
            break
        if it == max_iter:
            break
        # The step's QP picks the active set (sqp_step), from the last one
        taken = sqp_step(H, g, Jc, c, sides, box, x, problem.bandwidth, ctol, up, lo)
        factorizations += 1
        if taken is None:
            note = "the step's quadratic program has no solution"
            break
        dx, lam, up, lo = taken
        x_new = box.project(x + dx)
        dx = x_new - x
        x = x_new
    if ev is None:  # the budget was spent before the first evaluation: nothing changes
        nan = np.full(x.shape, math.nan)
        return Accelerated(False, x, math.nan, nan, np.full(sides.m, math.nan),
                           scipy.sparse.csr_array((sides.m, x.size)), lam, math.inf, math.inf,
                           math.inf, None, (), 0, 0, note)  # fmt: skip
    f, g, c, Jc, _ = ev
    stat, viol, comp, _ = measures
    return Accelerated(False, x, f, g, c, Jc, lam, stat, viol, comp, start, tuple(steps),
                       evaluations, factorizations, note)  # fmt: skip
