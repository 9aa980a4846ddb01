"""Book-keeping shared by every method: counting, history, stopping tests, output, result.

A method creates a :class:`Tracker`, evaluates the objective only through
``tracker.fun/grad/hess`` (so nfev/ngev/nhev are counted), and calls
:meth:`Tracker.record` once per accepted iterate. ``record`` returns a :class:`Status` when
the run must end, and :meth:`Tracker.finish` builds the :class:`Result`. User-written methods
(see :func:`lienewton.solvers.minimize`) may use it the same way.

Order of the end-of-iteration tests: non-finite values, convergence, callback, max_iter,
max_time. So a point that is both converged and over budget reports CONVERGED.

The budget is also checked before every evaluation of the objective (and, through
``FiniteDifferenceObjective.before_call``, before every call a finite-difference
derivative makes) when the method runs under :meth:`Tracker.run`: a finite-difference
Hessian is thousands of calls, and checking only between iterations let a 10 s budget end
after 21.6 s. So a run ends at most one evaluation after its budget; it then reports the
last accepted iterate with ``Status.BUDGET_EXHAUSTED``. The evaluations of f and g at x0
always complete: before them there is no point with a gradient to report. A
finite-difference Hessian at x0 (fd_newton, fd_newton_f) does not: once f and g there are
known (:meth:`Tracker.provisional`), a budget spent inside it records x0 and ends the run
(fd_newton_f's central-difference gradient at x0, 2N calls of f, still completes).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TextIO

import numpy as np

from lienewton.solvers.banded import BandedHessian
from lienewton.solvers.bounds import Box
from lienewton.solvers.errors import SolverError
from lienewton.solvers.line_search import ROUNDOFF
from lienewton.solvers.objective import Hessian, Objective
from lienewton.solvers.options_check import Count, Real, shown
from lienewton.solvers.result import IterationRecord, Result, Status

Callback = Callable[[IterationRecord, np.ndarray], "bool | None"]
CRITERIA = ("absolute", "relative")


def safe_norm(v: np.ndarray) -> float:
    """‖v‖₂ without overflow in the squares (LAPACK's nrm2 scaling): max|v|·‖v/max|v|‖₂."""
    a = float(np.max(np.abs(v), initial=0.0))
    if a == 0.0 or not math.isfinite(a):
        return a
    return a * float(np.linalg.norm(v / a))


def all_finite(f: float, g: np.ndarray, H: Hessian | None = None) -> bool:
    """True if f, g and (optionally) H contain no NaN or inf."""
    if not (math.isfinite(f) and np.isfinite(g).all()):
        return False
    if H is None:
        return True
    return H.is_finite() if isinstance(H, BandedHessian) else bool(np.isfinite(H).all())


def check_max_time(max_time: float | None, *, zero: bool = False) -> None:
    """max_time is None or a positive finite real number (not a bool, a string or NaN);
    ``zero`` also admits 0 (the augmented Lagrangian's spent remainder of a budget).

    Raises:
        SolverError: any other value, naming max_time.
    """
    if not Real(0, closed_low=zero, optional=True).check(max_time):
        raise SolverError(f"max_time must be a positive real number or None, got {shown(max_time)}")


def check_callback(callback: Callback | None, output: TextIO | None) -> None:
    """callback is callable or None; output is a text stream (has ``write``) or None.

    Raises:
        SolverError: either of another kind, before anything is evaluated.
    """
    if callback is not None and not callable(callback):
        raise SolverError(f"callback must be callable or None, got {shown(callback)}")
    if output is not None and not callable(getattr(output, "write", None)):
        raise SolverError(
            f"output must be a text stream (with write()) or None, got {shown(output)}"
        )


def check_settings(
    tol: float,
    max_iter: int,
    criterion: str,
    *,
    max_time: float | None = None,
    callback: Callback | None = None,
    output: TextIO | None = None,
) -> None:
    """Validate the common settings of a run.

    Raises:
        SolverError: unknown criterion, tol not a positive finite real number, max_iter
            not an integer ≥ 0, max_time neither None nor a real number ≥ 0 (the driver
            refuses 0 too), a callback not callable, an output without ``write``.
    """
    if criterion not in CRITERIA:
        raise SolverError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
    # the type first (options_check's rules): "abc" > 0 raises TypeError, True > 0 holds;
    # tol = inf would make the stopping test empty: a "convergence" at the untouched x0
    if not Real(0).check(tol):
        raise SolverError(f"tol must be a positive finite real number, got {shown(tol)}")
    if not Count(0).check(max_iter):
        raise SolverError(f"max_iter must be a non-negative integer, got {shown(max_iter)}")
    check_max_time(max_time, zero=True)
    check_callback(callback, output)


def objective_n(problem: Objective) -> int:
    """The objective's n, an integer ≥ 1 (not a bool; 2.5 is not truncated to 2).

    Raises:
        SolverError: any other n.
    """
    n = getattr(problem, "n", None)
    if not Count(1).check(n):
        raise SolverError(f"objective n: got {shown(n)}, expected an integer ≥ 1")
    return int(n)


def start_array(x0: object, n: int) -> np.ndarray:
    """x0 as a float array of shape (n,): an array (or sequence) of real numbers, integers
    converted; strings, bools, complex numbers, objects and other shapes are refused (not
    flattened or coerced).

    Raises:
        SolverError: naming x0.
    """
    if isinstance(x0, str | bytes):
        raise SolverError(f"x0 must be an array of real numbers, got {shown(x0)}")
    try:
        a = np.asarray(x0)
    except (TypeError, ValueError):  # ragged nesting
        raise SolverError(f"x0 must be an array of real numbers, got {shown(x0)}") from None
    if a.dtype.kind not in "iuf":
        raise SolverError(f"x0 must be an array of real numbers, got dtype {a.dtype}")
    if a.shape != (n,):
        raise SolverError(f"x0 must have shape ({n},), got {a.shape}")
    return np.array(a, dtype=float)


def start_point(problem: Objective, x0: np.ndarray | None) -> tuple[Box, np.ndarray]:
    """The validated box and the start projected into it.

    Args:
        problem: The objective (its n, x0, lower, upper).
        x0: Start, shape (N,), or None for ``problem.x0``.

    Raises:
        SolverError: n not an integer ≥ 1, x0 not real numbers of shape (N,) or not
            finite, or invalid bounds.
    """
    n = objective_n(problem)
    x0 = start_array(problem.x0 if x0 is None else x0, n)
    if not np.isfinite(x0).all():
        raise SolverError("x0 must be finite")
    box = Box.from_bounds(n, problem.lower, problem.upper)
    return box, box.project(x0)


class _OutOfTime(Exception):
    """Raised inside an evaluation when the budget is spent (caught by Tracker.run)."""


class Tracker:
    """Evaluation counters, history and stopping tests of one run.

    Args:
        problem: The objective.
        x0: Starting point, shape (N,), or None for ``problem.x0``; projected into the box.
        method: Name stored in the result and printed in the output.
        tol: Stopping tolerance on the projected-gradient 2-norm.
        max_iter: Maximum number of accepted steps.
        criterion: "absolute" (‖pg‖₂ ≤ tol) or "relative" (‖pg‖₂ ≤ tol·max(1, |f|)).
        max_time: Wall-clock budget in seconds, or None.
        callback: Called as ``callback(record, x)`` after each record, x a copy of the
            iterate; a truthy return value (True, or anything ``bool()`` takes as true)
            stops the run with ``Status.CALLBACK_STOP``.
        output: Text stream for one line per iterate and a final summary; None is silent.
        fun_calls: Where nfev is read from when the problem calls ``fun`` internally (the
            finite-difference wrapper counts every call it makes); None counts
            ``tracker.fun`` calls.
        grad_calls: Likewise for ngev (the gradient-difference Hessian of ``fd_newton``
            calls the problem's ``grad`` 2N times); None counts ``tracker.grad`` calls.

    Attributes:
        box: The validated bounds.
        x0: The projected starting point.
        nfev, ngev, nhev: Evaluation counts so far.
        nfact: Cholesky factorisations so far (modified Newton).
        nskip: Skipped quasi-Newton updates so far (BFGS).
    """

    def __init__(
        self,
        problem: Objective,
        x0: np.ndarray | None,
        *,
        method: str,
        tol: float,
        max_iter: int,
        criterion: str = "absolute",
        max_time: float | None = None,
        callback: Callback | None = None,
        output: TextIO | None = None,
        fun_calls: Callable[[], int] | None = None,
        grad_calls: Callable[[], int] | None = None,
    ) -> None:
        self.start = time.perf_counter()
        check_settings(
            tol, max_iter, criterion, max_time=max_time, callback=callback, output=output
        )
        self.problem = problem
        self.box, self.x0 = start_point(problem, x0)
        self.n = int(problem.n)  # checked by start_point
        self.method = method
        self.tol = float(tol)
        self.relative = criterion == "relative"
        self.max_iter = int(max_iter)
        self.max_time = max_time
        self.callback = callback
        self.output = output
        self._nfev = self._ngev = self.nhev = 0
        self.nfact = self.nskip = 0
        self._guarded = False  # True inside run(): evaluations then check the budget
        self._last: tuple[np.ndarray, float, np.ndarray] | None = None
        # (x0, f, g) known before x0's record (a finite-difference Hessian still to form)
        self._provisional: tuple[np.ndarray, float, np.ndarray] | None = None
        self._fun_calls = fun_calls
        self._grad_calls = grad_calls
        self.history: list[IterationRecord] = []
        self.best_x = self.x0
        self.best_fun = math.inf
        self.time_to_best = 0.0

    # Evaluations, counted.

    @property
    def nfev(self) -> int:
        """Calls of the objective's ``fun`` so far."""
        return self._nfev if self._fun_calls is None else self._fun_calls()

    @property
    def ngev(self) -> int:
        """Gradient evaluations so far."""
        return self._ngev if self._grad_calls is None else self._grad_calls()

    def check_time(self) -> None:
        """Before an evaluation: end the run if the budget is spent (inside :meth:`run` and
        after the first recorded iterate only, so that there is a point to report)."""
        if (
            self._guarded
            and self.max_time is not None
            and (self._last is not None or self._provisional is not None)
            and self.elapsed() >= self.max_time
        ):
            raise _OutOfTime

    def provisional(self, x: np.ndarray, f: float, g: np.ndarray) -> None:
        """f and g at x0, known before a finite-difference Hessian is formed there (fd_newton,
        fd_newton_f): a budget spent inside that Hessian ends the run at x0, recorded then,
        instead of after it (:meth:`run`). Ignored once an iterate is recorded, or for
        another point."""
        if self._last is None and np.array_equal(x, self.x0):
            self._provisional = (np.array(x, dtype=float), float(f), self._gradient(g))

    def run(self, loop: Callable[[], Result]) -> Result:
        """Run a method's loop so that the budget is also checked inside its evaluations;
        a spent budget ends it at the last recorded iterate with ``BUDGET_EXHAUSTED``."""
        self._guarded = True
        try:
            return loop()
        except _OutOfTime:
            if self._last is None:  # inside x0's finite-difference Hessian: record x0 now
                assert self._provisional is not None
                x, f, g = self._provisional
                status = self.record(x, f, g, 0.0)  # converged etc. still come first
                return self.finish(x, f, g, status or Status.BUDGET_EXHAUSTED)
            return self.finish(*self._last, Status.BUDGET_EXHAUSTED)
        finally:
            self._guarded = False

    def fun(self, x: np.ndarray) -> float:
        """f(x)."""
        self.check_time()
        self._nfev += 1
        return float(self.problem.fun(x))

    def grad(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """(f, g) at x."""
        self.check_time()
        self._ngev += 1
        f, g = self.problem.grad(x)
        return float(f), self._gradient(g)

    def fun_and_values(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """(f, c) at x in the objective's one pass (``fun_and_values``): one call of fun."""
        self.check_time()
        self._nfev += 1
        f, c = self.problem.fun_and_values(x)
        return float(f), np.asarray(c, dtype=float)

    def grad_and_jacobian(self, x: np.ndarray):
        """(f, g, c, Jc) at x in the objective's one pass (``grad_and_jacobian``): one
        gradient evaluation."""
        self.check_time()
        self._ngev += 1
        f, g, c, Jc = self.problem.grad_and_jacobian(x)
        return float(f), self._gradient(g), np.asarray(c, dtype=float), Jc

    def hess(self, x: np.ndarray, gauss_newton: bool = False) -> tuple[float, np.ndarray, Hessian]:
        """(f, g, H) at x; ``gauss_newton`` is passed on only when True."""
        self.check_time()
        self.nhev += 1
        if gauss_newton:
            f, g, H = self.problem.hess(x, gauss_newton=True)
        else:
            f, g, H = self.problem.hess(x)
        return float(f), self._gradient(g), self._hessian(H)

    def _gradient(self, g: object) -> np.ndarray:
        """The objective's gradient as a float array, refused unless its shape is (N,)
        (a (3,) gradient of a 4-parameter problem made scipy_lbfgsb claim success)."""
        g = np.asarray(g, dtype=float)
        if g.shape != (self.n,):
            raise SolverError(f"grad returned shape {g.shape}, expected ({self.n},)")
        return g

    def _hessian(self, H: Hessian) -> Hessian:
        """The objective's Hessian, unchanged, refused unless it is N × N: a dense (N, N)
        array (or matrix) or a ``BandedHessian`` of size N."""
        if isinstance(H, BandedHessian):
            if H.n != self.n:
                raise SolverError(f"hess returned a BandedHessian of size {H.n}, expected {self.n}")
            return H
        shape = tuple(np.shape(H))
        if shape != (self.n, self.n):
            raise SolverError(f"hess returned shape {shape}, expected ({self.n}, {self.n})")
        return H

    # Per-iterate book-keeping.

    def elapsed(self) -> float:
        """Seconds since the run started."""
        return time.perf_counter() - self.start

    def roundoff_step(self, evaluate: Callable, x_trial: np.ndarray, f: float):
        """Accept a trial step whose change in f is rounding noise, if it helps first order.

        Near a minimiser a line search can no longer *measure* a decrease in f (the
        change is below ``ROUNDOFF``·max(1, |f|)), although the step still improves the
        point. Then the step is taken if f did not rise above that noise and the projected
        gradient shrank; otherwise the line-search failure stands.

        Args:
            evaluate: ``grad`` or ``hess`` of this tracker, returning (f, g, ...).
            x_trial: the (projected) trial point, shape (N,).
            f: f at the current point.
        Returns:
            The tuple ``evaluate(x_trial)`` returned, or None to keep the failure.
        """
        out = evaluate(x_trial)
        ft, gt = out[0], out[1]
        if not (math.isfinite(ft) and np.all(np.isfinite(gt))):
            return None
        if ft > f + ROUNDOFF * max(1.0, abs(f)):
            return None
        if self.projected_gradient_norm(x_trial, gt) >= self.history[-1].grad_norm:
            return None
        return out

    def projected_gradient_norm(self, x: np.ndarray, g: np.ndarray) -> float:
        """‖x − P(x − g)‖₂, scaled by its largest entry so that a finite gradient of a
        badly scaled cost (weights of 1e300: entries of 3e301) has a finite norm instead of
        an overflowing sum of squares."""
        return safe_norm(self.box.projected_gradient(x, g))

    @property
    def nit(self) -> int:
        """Accepted steps so far."""
        return max(len(self.history) - 1, 0)

    def record(
        self, x: np.ndarray, f: float, g: np.ndarray, step: float, finite: bool = True
    ) -> Status | None:
        """Log an accepted iterate and run the stopping tests.

        Args:
            x: The iterate, shape (N,).
            f: f(x).
            g: Gradient at x, shape (N,).
            step: ‖x − x_previous‖₂ (0.0 for x0).
            finite: False if the method found a non-finite Hessian at x.

        Returns:
            The status that ends the run, or None to continue.
        """
        elapsed = self.elapsed()
        finite = finite and all_finite(f, g)
        gnorm = self.projected_gradient_norm(x, g) if finite else math.nan
        rec = IterationRecord(len(self.history), float(f), gnorm, float(step), elapsed,
                              self.nfev, self.ngev, self.nhev)  # fmt: skip
        self.history.append(rec)
        self._last = (x, float(f), g)
        if finite and f < self.best_fun:
            self.best_x, self.best_fun, self.time_to_best = x.copy(), float(f), elapsed
        if self.output is not None:
            print(
                f"{self.method} iter {rec.iteration:4d}  f {rec.fun: .9e}  |pg| {gnorm:.3e}"
                f"  step {rec.step:.3e}  t {elapsed:.3f}s",
                file=self.output,
            )
        if not finite:
            return Status.NON_FINITE
        if gnorm <= self.tol * (max(1.0, abs(f)) if self.relative else 1.0):
            return Status.CONVERGED
        # a copy: a callback changing x in place must not change the run or its result
        if self.callback is not None and self.callback(rec, x.copy()):
            return Status.CALLBACK_STOP
        if rec.iteration >= self.max_iter:
            return Status.MAX_ITER
        if self.max_time is not None and elapsed >= self.max_time:
            return Status.BUDGET_EXHAUSTED
        return None

    def _detail(self, status: Status, f: float) -> str:
        """The objective's own reason for a non-finite end, if it gives one."""
        if status is Status.NON_FINITE or not math.isfinite(f):
            return str(getattr(self.problem, "infeasible", "") or "")
        return ""

    def finish(self, x: np.ndarray, f: float, g: np.ndarray, status: Status) -> Result:
        """Build the result (and print the summary line)."""
        at_lower, at_upper = self.box.at_bounds(x)
        wall = self.elapsed()
        gnorm = self.projected_gradient_norm(x, g) if all_finite(f, g) else math.nan
        result = Result(
            x=x.copy(),
            fun=float(f),
            grad=np.array(g, dtype=float),
            grad_norm=gnorm,
            status=status,
            nit=self.nit,
            nfev=self.nfev,
            ngev=self.ngev,
            nhev=self.nhev,
            wall_time=wall,
            history=tuple(self.history),
            active_lower=at_lower,
            active_upper=at_upper,
            best_x=self.best_x.copy(),
            best_fun=self.best_fun,
            time_to_best=self.time_to_best,
            method=self.method,
            detail=self._detail(status, f),
            nfact=self.nfact,
            nskip=self.nskip,
        )
        if self.output is not None:
            print(
                f"{self.method}: {status.name} ({status.message}) after {result.nit} iterations,"
                f" f {result.fun:.9e}, |pg| {gnorm:.3e}, nfev {self.nfev}, ngev {self.ngev},"
                f" nhev {self.nhev}, nfact {self.nfact}, nskip {self.nskip}, {wall:.3f}s",
                file=self.output,
            )
        return result
