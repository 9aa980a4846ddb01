"""Steepest descent with Armijo backtracking, and projected-gradient bounds.

The direction is d = −g (the identity scaling of Bertsekas' two-metric method, so with
bounds this is the projected-gradient method; ε-active variables are treated as in
:func:`lienewton.solvers.line_search.armijo_arc`). The first trial step of each backtracking search
follows Nocedal & Wright eq. 3.60, α₀ = α_{k−1} g_{k−1}ᵀd_{k−1} / g_kᵀd_k (the first-order
change is assumed equal to the previous iteration's); the very first one is min(1, 1/‖g‖₂),
a step of length at most 1.
"""

from __future__ import annotations

import numpy as np

from lienewton.solvers.bounds import EPS_ACTIVE_RULES
from lienewton.solvers.line_search import ARMIJO_RULES, armijo_step
from lienewton.solvers.method import make_method
from lienewton.solvers.result import Result
from lienewton.solvers.tracker import Tracker


def run_steepest_descent(
    tracker: Tracker,
    *,
    eps_active: float = 1e-3,
    c1: float = 1e-4,
    shrink: float = 0.5,
    max_backtracks: int = 60,
) -> Result:
    """The steepest-descent iteration on a prepared :class:`Tracker`.

    Its keyword arguments are the method's options (:data:`SPEC`), checked against
    :data:`RULES` by the method's function before the run.
    """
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
        taken = armijo_step(
            tracker,
            tracker.grad,
            x,
            f,
            g,
            d,
            active,
            alpha0=alpha0,
            c1=c1,
            shrink=shrink,
            max_backtracks=max_backtracks,
        )
        if taken.status is not None:
            return tracker.finish(x, f, g, taken.status)
        if not taken.roundoff and slope < 0:
            previous = (taken.alpha, slope)
        step = float(np.linalg.norm(taken.x - x))
        x = taken.x
        f, g = taken.values


# The options' valid values (lienewton.solvers.options_check).
RULES = {**EPS_ACTIVE_RULES, **ARMIJO_RULES}

SPEC = make_method(
    "steepest_descent",
    run_steepest_descent,
    rules=RULES,
    max_iter=500,
    supports={"bounds", "constraints", "gradient"},
    needs={"fun", "grad"},
    module=__name__,
    doc="""Minimise by (projected) steepest descent (module docstring). Uses ``grad`` only.

Default ``max_iter`` 500 (the method is slow).

Options:
    eps_active: ε0 of Bertsekas' ε-active set (1e-3).
    c1: Armijo sufficient-decrease constant (1e-4).
    shrink: Backtracking factor (0.5).
    max_backtracks: Step reductions before the line search fails (60).
""",
)
steepest_descent = SPEC.fn
