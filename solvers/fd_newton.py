"""The finite-difference foils for Newton: :func:`lienewton.solvers.newton.newton`'s algorithm with
the Hessian approximated (:mod:`lienewton.solvers.finite_difference`).

* ``fd_newton``: the problem's analytic gradient, the Hessian from central differences of it
  (2N gradient calls per Hessian, 2(2b + 1) with ``hessian="grouped"``). This is the foil a
  practitioner with a gradient would use.
* ``fd_newton_f``: function values only: central-difference gradient (2N calls of f) and the
  Hessian of Nocedal & Wright eq. 8.9 (N(N + 1)/2 + N calls, N of them shared with the
  gradient).
"""

from __future__ import annotations

from typing import TextIO

import numpy as np

from lienewton.solvers.finite_difference import FiniteDifferenceObjective
from lienewton.solvers.newton import run_newton
from lienewton.solvers.objective import Objective
from lienewton.solvers.result import Result
from lienewton.solvers.tracker import Callback, Tracker


def run_fd(
    fd: FiniteDifferenceObjective,
    x0: np.ndarray | None,
    loop,
    *,
    method: str,
    **tracker_options,
) -> Result:
    """Run ``loop(tracker, **options)`` of an analytic method on the FD wrapper ``fd``, with
    every call of the problem counted and budget-checked (shared with ``fd_bfgs``)."""
    tracker = Tracker(
        fd,
        x0,
        method=method,
        fun_calls=lambda: fd.fun_calls,
        grad_calls=(lambda: fd.grad_calls) if fd.derivatives == "grad" else None,
        **tracker_options,
    )
    fd.before_call = tracker.check_time
    return tracker.run(lambda: loop(tracker))


def fd_newton(
    problem: Objective,
    x0: np.ndarray | None = None,
    *,
    tol: float = 1e-2,
    max_iter: int = 200,
    criterion: str = "absolute",
    max_time: float | None = None,
    callback: Callback | None = None,
    output: TextIO | None = None,
    hessian: str = "dense",
    **newton_options,
) -> Result:
    """Modified Newton with the Hessian from central differences of the analytic gradient.

    Per iteration: 1 + 2N calls of ``grad`` (``hessian="dense"``, solved densely) or
    1 + 2(2b + 1) (``"grouped"``, Curtis–Powell–Reid, solved with the banded Cholesky; the
    same as dense when 2b + 1 ≥ N), all in ``ngev``; ``fun`` calls only in the line search
    (``nfev``); ``nhev`` counts the approximations formed.

    Args:
        problem: The objective; ``fun``, ``grad`` (and bounds, ``bandwidth``) are used.
        x0, tol, max_iter, criterion, max_time, callback, output: As for
            :func:`lienewton.solvers.newton.newton`.
        hessian: "dense" or "grouped".
        **newton_options: ``eps_active``, ``c1``, ``shrink``, ``max_backtracks``,
            ``beta``, ``mu_growth``, ``mu_decay`` of :func:`lienewton.solvers.newton.newton`.
    """
    return run_fd(
        FiniteDifferenceObjective(problem, hessian, derivatives="grad"),
        x0,
        lambda tracker: run_newton(tracker, **newton_options),
        method="fd_newton",
        tol=tol,
        max_iter=max_iter,
        criterion=criterion,
        max_time=max_time,
        callback=callback,
        output=output,
    )


def fd_newton_f(
    problem: Objective,
    x0: np.ndarray | None = None,
    *,
    tol: float = 1e-2,
    max_iter: int = 200,
    criterion: str = "absolute",
    max_time: float | None = None,
    callback: Callback | None = None,
    output: TextIO | None = None,
    **newton_options,
) -> Result:
    """Modified Newton from function values only (Nocedal & Wright eq. 8.9 Hessian).

    Per iteration: 1 + 2N + N(N + 1)/2 calls of ``fun`` for f, the central-difference
    gradient and the Hessian (which needs N(N + 1)/2 + N calls given f, N of them the
    gradient's), plus the line-search calls; all in ``nfev``. Solved densely.

    Args:
        problem: The objective; only ``fun`` (and bounds) are used.
        x0, tol, max_iter, criterion, max_time, callback, output: As for
            :func:`lienewton.solvers.newton.newton`.
        **newton_options: As for :func:`fd_newton`.
    """
    return run_fd(
        FiniteDifferenceObjective(problem, "dense", derivatives="fun"),
        x0,
        lambda tracker: run_newton(tracker, **newton_options),
        method="fd_newton_f",
        tol=tol,
        max_iter=max_iter,
        criterion=criterion,
        max_time=max_time,
        callback=callback,
        output=output,
    )
