"""Steepest descent with Armijo backtracking, and projected-gradient bounds.

The direction is d = −g (the identity scaling of Bertsekas' two-metric method, so with
bounds this is the projected-gradient method; ε-active variables are treated as in
:func:`lienewton.solvers.line_search.armijo_arc`). The first trial step of each backtracking search
follows Nocedal & Wright eq. 3.60, α₀ = α_{k−1} g_{k−1}ᵀd_{k−1} / g_kᵀd_k (the first-order
change is assumed equal to the previous iteration's); the very first one is min(1, 1/‖g‖₂),
a step of length at most 1.
"""

from __future__ import annotations

from typing import TextIO

import numpy as np

from lienewton.solvers.line_search import armijo_arc
from lienewton.solvers.objective import Objective
from lienewton.solvers.result import Result, Status
from lienewton.solvers.tracker import Callback, Tracker


def run_steepest_descent(
    tracker: Tracker,
    *,
    eps_active: float = 1e-3,
    c1: float = 1e-4,
    shrink: float = 0.5,
    max_backtracks: int = 60,
) -> Result:
    """The steepest-descent iteration on a prepared :class:`Tracker`."""
    box = tracker.box
    x = tracker.x0
    f, g = tracker.grad(x)
    step = 0.0
    previous = None  # (α, gᵀd) of the last accepted step
    while True:
        status = tracker.record(x, f, g, step)
        if status is not None:
            return tracker.finish(x, f, g, status)
        active = box.active(x, g, min(eps_active, tracker.history[-1].grad_norm))
        d = -g
        free = ~active
        slope = float(g[free] @ d[free])
        if previous is None:
            alpha0 = min(1.0, 1.0 / max(float(np.linalg.norm(g)), 1e-300))
        elif slope < 0:
            alpha0 = previous[0] * previous[1] / slope  # N&W eq. 3.60
        else:
            alpha0 = previous[0]
        ls = armijo_arc(
            tracker.fun,
            x,
            f,
            g,
            d,
            box,
            active,
            alpha0=alpha0,
            c1=c1,
            shrink=shrink,
            max_backtracks=max_backtracks,
        )
        if ls.status is Status.LINE_SEARCH_FAILED and ls.roundoff:
            xt = box.project(x + alpha0 * d)
            out = tracker.roundoff_step(tracker.grad, xt, f)
            if out is not None:
                step, x, (f, g) = float(np.linalg.norm(xt - x)), xt, out
                continue
        if ls.status is not None:
            return tracker.finish(x, f, g, ls.status)
        previous = (ls.alpha, slope) if slope < 0 else previous
        step = float(np.linalg.norm(ls.x - x))
        x = ls.x
        f, g = tracker.grad(x)


def steepest_descent(
    problem: Objective,
    x0: np.ndarray | None = None,
    *,
    tol: float = 1e-2,
    max_iter: int = 500,
    criterion: str = "absolute",
    max_time: float | None = None,
    callback: Callback | None = None,
    output: TextIO | None = None,
    eps_active: float = 1e-3,
    c1: float = 1e-4,
    shrink: float = 0.5,
    max_backtracks: int = 60,
) -> Result:
    """Minimise by (projected) steepest descent. Uses ``grad`` only.

    Args:
        problem: The objective.
        x0: Start, shape (N,); None for ``problem.x0``. Projected into the box.
        tol: Stop when ‖x − P(x − g)‖₂ ≤ tol (times max(1, |f|) if relative).
        max_iter: Maximum number of iterations (default 500: the method is slow).
        criterion: "absolute" or "relative".
        max_time: Wall-clock budget in seconds.
        callback: ``callback(record, x)``; returning True stops the run.
        output: Text stream for per-iteration lines.
        eps_active: ε0 of Bertsekas' ε-active set.
        c1: Armijo sufficient-decrease constant.
        shrink: Backtracking factor.
        max_backtracks: Step reductions before the line search fails.

    Returns:
        The :class:`~lienewton.solvers.result.Result`.
    """
    tracker = Tracker(
        problem,
        x0,
        method="steepest_descent",
        tol=tol,
        max_iter=max_iter,
        criterion=criterion,
        max_time=max_time,
        callback=callback,
        output=output,
    )
    return tracker.run(
        lambda: run_steepest_descent(
            tracker, eps_active=eps_active, c1=c1, shrink=shrink, max_backtracks=max_backtracks
        )
    )
