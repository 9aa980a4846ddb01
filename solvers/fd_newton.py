"""The finite-difference foils for Newton: :func:`lienewton.solvers.newton.newton`'s algorithm with
the Hessian approximated (:mod:`lienewton.solvers.finite_difference`).

* ``fd_newton``: the problem's analytic gradient, the Hessian from central differences of it
  (2N gradient calls per Hessian, 2(2b + 1) with ``hessian="grouped"``). This is the foil a
  practitioner with a gradient would use.
* ``fd_newton_f``: function values only: central-difference gradient (2N calls of f) and the
  Hessian of Nocedal & Wright eq. 8.9 (N(N + 1)/2 + N calls, N of them shared with the
  gradient).

Both are built by :func:`lienewton.solvers.method.make_method` from Newton's loop
(:func:`lienewton.solvers.newton.run_newton`, whose options they take) on the wrapped
problem; every call of the problem is counted and budget-checked through the wrapper.
Neither takes general constraints (their subproblems would difference the augmented
Lagrangian, which is not the foil the paper argues about).
"""

from __future__ import annotations

from lienewton.solvers.finite_difference import HESSIAN_MODES, FiniteDifferenceObjective
from lienewton.solvers.method import Prepared, make_method
from lienewton.solvers.newton import RULES as NEWTON_RULES
from lienewton.solvers.newton import run_newton
from lienewton.solvers.objective import Objective
from lienewton.solvers.options_check import Choice


def counted(fd: FiniteDifferenceObjective) -> Prepared:
    """The tracker's view of a finite-difference wrapper: its call counters and its budget
    hook (shared with ``fd_bfgs``)."""
    return Prepared(
        fd,
        fun_calls=lambda: fd.fun_calls,
        grad_calls=(lambda: fd.grad_calls) if fd.derivatives == "grad" else None,
        bind_budget=fd.bind_budget,
        bind_start=fd.bind_start,
    )


def gradient_differences(problem: Objective, *, hessian: str = "dense") -> Prepared:
    """``fd_newton``'s wrapper: the analytic gradient, its differences as the Hessian."""
    return counted(FiniteDifferenceObjective(problem, hessian, derivatives="grad"))


def function_differences(problem: Objective) -> Prepared:
    """``fd_newton_f``'s and ``fd_bfgs``'s wrapper: derivatives from values of f only."""
    return counted(FiniteDifferenceObjective(problem, "dense", derivatives="fun"))


SPEC = make_method(
    "fd_newton",
    run_newton,
    rules={**NEWTON_RULES, "hessian": Choice(HESSIAN_MODES)},
    max_iter=200,
    supports={"bounds", "banded_hessian", "gradient"},
    needs={"fun", "grad"},
    module=__name__,
    prepare=gradient_differences,
    doc="""Modified Newton with the Hessian from central differences of the analytic gradient.

Per iteration: 1 + 2N calls of ``grad`` (``hessian="dense"``, solved densely) or
1 + 2(2b + 1) (``"grouped"``, Curtis–Powell–Reid, solved with the banded Cholesky; the
same as dense when 2b + 1 ≥ N), all in ``ngev``; ``fun`` calls only in the line search
(``nfev``); ``nhev`` counts the approximations formed. Default ``max_iter`` 200.

Options:
    hessian: "dense" or "grouped".
    eps_active, c1, shrink, max_backtracks, beta, mu_growth, mu_decay: As for
        :func:`lienewton.solvers.newton.newton`.
""",
)
fd_newton = SPEC.fn

SPEC_F = make_method(
    "fd_newton_f",
    run_newton,
    rules=NEWTON_RULES,
    max_iter=200,
    supports={"bounds", "fun_only"},
    needs={"fun"},
    module=__name__,
    prepare=function_differences,
    doc="""Modified Newton from function values only (Nocedal & Wright eq. 8.9 Hessian).

Per iteration: 1 + 2N + N(N + 1)/2 calls of ``fun`` for f, the central-difference
gradient and the Hessian (which needs N(N + 1)/2 + N calls given f, N of them the
gradient's), plus the line-search calls; all in ``nfev``. Solved densely. Default
``max_iter`` 200.

Options:
    eps_active, c1, shrink, max_backtracks, beta, mu_growth, mu_decay: As for
        :func:`lienewton.solvers.newton.newton`.
""",
)
fd_newton_f = SPEC_F.fn
