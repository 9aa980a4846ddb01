"""The driver: the entry point :func:`minimize` and the registry :data:`METHODS` (as scipy).

(The module is not called ``minimize``: the package exports the function under that name,
which would hide the module.)

Method names and their defaults (N is the number of free parameters):

=================  ==========================================  ========  ==================
name               algorithm                                   max_iter  derivatives used
=================  ==========================================  ========  ==================
steepest_descent   projected gradient, Armijo backtracking     500       grad
newton             projected modified Newton (N&W Alg. 3.3)    200       hess
bfgs               BFGS, strong Wolfe / Armijo arc             200·N     grad
fd_newton          ``newton``, Hessian from differences of ∇f  200       grad
fd_newton_f        ``newton`` on f only (N&W eq. 8.7 and 8.9)  200       fun only
fd_bfgs            ``bfgs`` on central differences of f        200·N     fun only
=================  ==========================================  ========  ==================

A user-supplied method is any callable with the built-in methods' signature::

    method(problem, x0, *, tol, criterion, max_time, callback, output, **options) -> Result

plus ``max_iter`` when the caller gives one (else the callable's own default) and
``gauss_newton=True`` when requested. x0 may be None (meaning ``problem.x0``). It must
return a :class:`~lienewton.solvers.result.Result`;
:class:`~lienewton.solvers.tracker.Tracker` does the book-keeping (counting, history,
stopping tests, output) for it, as for the built-ins.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable
from typing import TextIO

import numpy as np

from lienewton.solvers.bfgs import bfgs, run_bfgs
from lienewton.solvers.bounds import Box
from lienewton.solvers.check import DEFAULT_RTOL
from lienewton.solvers.check import check_derivatives as _check_derivatives
from lienewton.solvers.errors import SolverError
from lienewton.solvers.fd_bfgs import fd_bfgs
from lienewton.solvers.fd_newton import fd_newton, fd_newton_f
from lienewton.solvers.newton import newton, run_newton
from lienewton.solvers.objective import Objective
from lienewton.solvers.result import Result
from lienewton.solvers.steepest_descent import steepest_descent
from lienewton.solvers.tracker import Callback

Method = Callable[..., Result]

METHODS: dict[str, Method] = {
    "steepest_descent": steepest_descent,
    "newton": newton,
    "bfgs": bfgs,
    "fd_newton": fd_newton,
    "fd_newton_f": fd_newton_f,
    "fd_bfgs": fd_bfgs,
}

_BASE = ("n", "x0", "lower", "upper", "bandwidth", "fun")
# Arguments minimize() fills in itself; the rest of a method's keywords are its options.
_COMMON = {"tol", "max_iter", "criterion", "max_time", "callback", "output", "gauss_newton"}
# The FD methods forward **options to the loop they share with the analytic method.
_OPTION_SOURCES = {
    "fd_newton": (fd_newton, run_newton),
    "fd_newton_f": (fd_newton_f, run_newton),
    "fd_bfgs": (fd_bfgs, run_bfgs),
}
# Methods that work from ``fun`` alone (and the bounds); the others need ``grad`` too.
FUN_ONLY = ("fd_newton_f", "fd_bfgs")
# The quasi-Newton methods default to 200·N iterations (None in their signatures).
_PER_PARAMETER = 200


def default_max_iter(method: str, n: int | None = None) -> int | None:
    """The max_iter a registered method uses when none is given.

    Args:
        method: A name from :data:`METHODS`.
        n: The problem's number of free parameters N; the quasi-Newton methods' default is
            200·N, so without n they report None.
    """
    default = inspect.signature(METHODS[method]).parameters["max_iter"].default
    if default is None:
        return None if n is None else _PER_PARAMETER * int(n)
    return default


def method_options(method: str) -> set[str]:
    """Names of the method-specific options accepted by a registered method."""
    names: set[str] = set()
    for fn in _OPTION_SOURCES.get(method, (METHODS[method],)):
        names |= {
            p.name
            for p in inspect.signature(fn).parameters.values()
            if p.kind is inspect.Parameter.KEYWORD_ONLY
        }
    return names - _COMMON - ({"gauss_newton"} if method != "newton" else set())


def _resolve(method: str | Method) -> tuple[Method, str | None]:
    if callable(method):
        return method, None
    if method not in METHODS:
        raise SolverError(
            f"unknown method {method!r}; valid methods: {', '.join(METHODS)}, "
            "or a callable with the same signature"
        )
    return METHODS[method], method


def _start(problem: Objective, x0: np.ndarray | None) -> np.ndarray:
    x = np.array(problem.x0 if x0 is None else x0, dtype=float).reshape(-1)
    if x.shape != (problem.n,):
        raise SolverError(f"x0 must have shape ({problem.n},), got {x.shape}")
    return Box.from_bounds(problem.n, problem.lower, problem.upper).project(x)


def minimize(
    problem: Objective,
    method: str | Method = "newton",
    x0: np.ndarray | None = None,
    tol: float = 1e-2,
    max_iter: int | None = None,
    callback: Callback | None = None,
    *,
    criterion: str = "absolute",
    max_time: float | None = None,
    check_derivatives: bool | float = False,
    gauss_newton: bool = False,
    output: TextIO | None = None,
    **options,
) -> Result:
    """Minimise ``problem`` subject to its box bounds.

    Every method stops when the projected gradient is small: ‖x − P(x − g)‖₂ ≤ tol
    ("absolute", the paper's ‖g‖ < 1e-2 when no bound is active; tol then has the units
    of J per unit of x, so it depends on how J is scaled) or ≤ tol·max(1, |f|)
    ("relative": scale-free for |f| ≥ 1; scaling J by c leaves the stopping point
    unchanged, and tol is the gradient's size relative to J, e.g. 1e-6).

    Args:
        problem: An :class:`~lienewton.solvers.objective.Objective`.
        method: A name from :data:`METHODS` or a callable (module docstring).
        x0: Start, shape (N,); None for ``problem.x0``. Projected into the box.
        tol: Stopping tolerance on the projected-gradient 2-norm.
        max_iter: Iteration limit; None for the method's default (500 for
            steepest_descent, 200·N for bfgs and fd_bfgs, 200 for the Newton methods).
        callback: ``callback(record, x)`` after every iterate, including x0; returning
            True stops the run with ``Status.CALLBACK_STOP``.
        criterion: "absolute" or "relative".
        max_time: Wall-clock budget in seconds; when exhausted the run ends with
            ``Status.BUDGET_EXHAUSTED`` at the last accepted iterate. Checked before every
            evaluation of the objective (every call, inside finite-difference
            derivatives too), so a run ends at most one evaluation after its budget.
        check_derivatives: True (rtol 1e-4) or an rtol: first compare ``grad`` and
            ``hess`` with central finite differences at the projected x0 (see
            :mod:`lienewton.solvers.check`); the errors go into ``result.derivative_check``. Its
            evaluations are not counted in nfev/ngev/nhev.
        gauss_newton: Ask ``problem.hess`` for the Gauss–Newton approximation ("newton"
            or a callable only).
        output: Text stream for one line per iteration and a summary; None is silent.
        **options: Method-specific options (see each method's docstring).

    Returns:
        The :class:`~lienewton.solvers.result.Result`.

    Raises:
        SolverError: Unknown method or option, invalid shapes, bounds or settings.
        DerivativeCheckError: ``check_derivatives`` found an error above rtol.
    """
    fn, name = _resolve(method)
    # User methods and the function-value foils may work from fun alone; fd_newton
    # differences the analytic gradient.
    if name is None or name in FUN_ONLY:
        needs = _BASE
    elif name == "fd_newton":
        needs = _BASE + ("grad",)
    else:
        needs = _BASE + ("grad", "hess")
    missing = [attr for attr in needs if not hasattr(problem, attr)]
    if missing:
        raise SolverError(f"problem does not implement Objective; missing: {', '.join(missing)}")
    if name is not None:
        unknown = set(options) - method_options(name)
        if unknown:
            raise SolverError(
                f"unknown option(s) {', '.join(sorted(unknown))} for method {name!r}; "
                f"valid: {', '.join(sorted(method_options(name)))}"
            )
        if gauss_newton and name != "newton":
            raise SolverError(f"gauss_newton applies to method 'newton' only, not {name!r}")
    check = None
    if check_derivatives is not False and check_derivatives is not None:
        rtol = DEFAULT_RTOL if check_derivatives is True else float(check_derivatives)
        check = _check_derivatives(problem, _start(problem, x0), rtol, output=output)
    kwargs = dict(tol=tol, criterion=criterion, max_time=max_time, callback=callback, output=output)
    if max_iter is not None:
        kwargs["max_iter"] = max_iter
    if gauss_newton:
        kwargs["gauss_newton"] = True
    result = fn(problem, x0, **kwargs, **options)
    if not isinstance(result, Result):
        raise SolverError(f"method {method!r} returned {type(result).__name__}, not Result")
    if check is not None:
        result = dataclasses.replace(result, derivative_check=check)
    return result
