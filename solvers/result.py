"""Solver outcome: the :class:`Status` enum, per-iteration records and the :class:`Result`.

Modelled on MuJoCo's ``python/mujoco/minimize.py`` (a status enum with one message per
status, a frozen per-iteration log record) and scipy's ``OptimizeResult`` field names
(``x, fun, status, message, success, nit, nfev, ...``).
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from lienewton.solvers.check import DerivativeCheck


class Status(enum.Enum):
    """Why a run ended. ``status.message`` is a short human-readable explanation."""

    CONVERGED = "projected gradient norm below tolerance"
    MAX_ITER = "maximum number of iterations reached"
    BUDGET_EXHAUSTED = "wall-clock budget (max_time) exhausted"
    LINE_SEARCH_FAILED = "line search found no decrease"
    NON_FINITE = "non-finite value (NaN or inf) in f, gradient or Hessian"
    INDEFINITE = "could not make the Hessian positive definite"
    CALLBACK_STOP = "stopped by the callback"
    INFEASIBLE = "constraints could not be satisfied"

    @property
    def message(self) -> str:
        """Human-readable explanation of the status."""
        return self.value


@dataclasses.dataclass(frozen=True)
class IterationRecord:
    """Log of one iterate, written after it has been accepted.

    Attributes:
        iteration: Iteration count k; 0 is the (projected) starting point x0.
        fun: Objective value f(x_k).
        grad_norm: 2-norm of the projected gradient, ‖x_k − P(x_k − g_k)‖₂ (equals ‖g_k‖₂
            when no bound is near).
        step: 2-norm of the step ‖x_k − x_{k−1}‖₂ that reached x_k (0.0 for k = 0).
        elapsed: Wall-clock seconds since the run started.
        nfev, ngev, nhev: Evaluations of f, ∇f and ∇²f made up to this iterate (data
            profiles count evaluations per iterate).
        outer: For a constrained run (:mod:`lienewton.solvers.augmented_lagrangian`), the
            outer iteration k (1, 2, ...) whose subproblem produced this iterate; None for an
            unconstrained run.
        violation: For a constrained run, max_i max(lower_i − c_i, c_i − upper_i, 0) at
            x_k, in the rows' own units; None for an unconstrained run.
        merit: For a constrained run, the augmented Lagrangian L_A(x_k) the subproblem
            minimised (``fun`` is then J(x_k) and ``grad_norm`` the projected gradient of
            L_A, which is that of the Lagrangian at the updated multipliers); None for an
            unconstrained run.
    """

    iteration: int
    fun: float
    grad_norm: float
    step: float
    elapsed: float
    nfev: int = 0
    ngev: int = 0
    nhev: int = 0
    outer: int | None = None
    violation: float | None = None
    merit: float | None = None


@dataclasses.dataclass(frozen=True)
class Result:
    """Outcome of a solver run.

    Attributes:
        x: Final iterate, shape (N,).
        fun: f(x).
        grad: Gradient at x, shape (N,).
        grad_norm: Projected-gradient 2-norm at x (the quantity the stopping test uses).
        status: Why the run ended.
        nit: Number of accepted steps (iterations).
        nfev: Calls of the objective's ``fun``. For the finite-difference methods this counts
            every call, including those made to approximate derivatives.
        ngev: Gradient evaluations (calls of ``grad``, or finite-difference gradients formed).
        nhev: Hessian evaluations (calls of ``hess``, or finite-difference Hessians formed).
        wall_time: Seconds from the start of the run to its end.
        history: One record per iterate, starting with iteration 0 (x0).
        active_lower: Shape (N,) bool, x_i is on its lower bound at the end.
        active_upper: Shape (N,) bool, x_i is on its upper bound at the end.
        best_x: Iterate with the lowest finite f seen, shape (N,). Equals ``x`` for a run
            that converged; for one that did not, it is the point to report.
        best_fun: f(best_x) (``inf`` if no finite value was ever seen).
        time_to_best: Seconds from the start until best_x was reached.
        method: Name of the method that produced the result.
        derivative_check: Relative derivative errors at x0 when ``check_derivatives`` was
            requested, else None.
        detail: why, when the objective can say: for ``NON_FINITE`` (or f = +∞), the
            last loop-closure failure the objective met.
        nfact: Cholesky factorisations attempted by the modified-Newton methods (N&W
            Alg. 3.3 may try several shifts per iteration); 0 for the other methods.
        nskip: Quasi-Newton updates skipped because sᵀy ≤ ε‖s‖‖y‖ (BFGS methods).
        constraint_violation: max_i max(lower_i − c_i, c_i − upper_i, 0) at x, each row in
            its own units (0.0 without constraints).
        multipliers: Shape (m,), the Lagrange multipliers λ at x in the convention
            L = J + λᵀc (λ_i ≥ 0 on an upper bound, ≤ 0 on a lower bound, 0 inside); empty
            without constraints.
        multiplier_norm: ‖λ‖∞ (0.0 without constraints).
        complementarity: max over the inequality sides of |min(λ_side, slack)| (the slack
            is the distance of c_i from that bound), 0.0 without constraints.
        outer_iterations: Outer (augmented-Lagrangian) iterations; 0 without constraints.
        worst_constraint: ``constraints.label(i)`` of the most violated row, "" if no row is
            violated at all.
        stopped_by: for a ``CONVERGED`` run that a method's own stopping test ended (a
            plugin's: IPOPT's, a scipy method's), that test and its tolerances, which
            replace ``status.message`` in ``message``; "" when our test ended it.
        notes: One line each about the run that is neither its status nor its detail, kept
            instead of printed: a distinct warning an external method (scipy) raised,
            with its count; options given that had no effect (the augmented Lagrangian's
            on a problem without constraints). Empty for most runs.
        message: ``status.message`` (or ``stopped_by``), then ``detail``, then the
            ``notes`` (set automatically).
        success: True only for ``Status.CONVERGED`` (set automatically). A constrained run
            reports CONVERGED only when stationarity, feasibility (≤ ctol) and
            complementarity (≤ ctol) all hold, so ``success`` implies all three; INFEASIBLE
            never has it.
    """

    x: np.ndarray
    fun: float
    grad: np.ndarray = dataclasses.field(repr=False)
    grad_norm: float
    status: Status
    nit: int
    nfev: int
    ngev: int
    nhev: int
    wall_time: float
    history: tuple[IterationRecord, ...] = dataclasses.field(repr=False)
    active_lower: np.ndarray = dataclasses.field(repr=False)
    active_upper: np.ndarray = dataclasses.field(repr=False)
    best_x: np.ndarray = dataclasses.field(repr=False)
    best_fun: float
    time_to_best: float
    method: str = ""
    derivative_check: DerivativeCheck | None = None
    detail: str = ""
    nfact: int = 0
    nskip: int = 0
    constraint_violation: float = 0.0
    multipliers: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0), repr=False)
    multiplier_norm: float = 0.0
    complementarity: float = 0.0
    outer_iterations: int = 0
    worst_constraint: str = ""
    stopped_by: str = ""
    notes: tuple[str, ...] = ()
    message: str = dataclasses.field(init=False)
    success: bool = dataclasses.field(init=False)

    def __post_init__(self) -> None:
        # Derived, so that they can never disagree with ``status``.
        object.__setattr__(self, "notes", tuple(self.notes))
        text = self.ended_by + (f": {self.detail}" if self.detail else "")
        text += f" (notes: {'; '.join(self.notes)})" if self.notes else ""
        object.__setattr__(self, "message", text)
        object.__setattr__(self, "success", self.status is Status.CONVERGED)

    @property
    def ended_by(self) -> str:
        """The test that really ended the run: ``stopped_by``, else ``status.message``
        (``message`` without the ``detail``)."""
        return self.stopped_by or self.status.message


def with_notes(result: Result, *notes: str) -> Result:
    """``result`` with ``notes`` added (its ``message`` rebuilt); itself without any."""
    return dataclasses.replace(result, notes=result.notes + notes) if notes else result


def unused_note(names: Iterable[str]) -> str:
    """The note of options given that a run without constraints does not use."""
    names = sorted(names)
    what = "option" if len(names) == 1 else "options"
    return f"{what} {', '.join(names)} unused: the problem has no constraints"
