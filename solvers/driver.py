"""The driver: the entry point :func:`minimize` over the method registry (as scipy).

(The module is not called ``minimize``: the package exports the function under that name,
which would hide the module.)

Methods come from the registry (:mod:`lienewton.solvers.registry`, entry-point group
``lienewton.solvers``); the built-ins, N the number of free parameters:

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

``steepest_descent``, ``newton`` and ``bfgs`` also take constrained objectives (the
augmented Lagrangian of :mod:`lienewton.solvers.augmented_lagrangian`).

The method signature (built-ins, plugins and a callable passed as ``method`` alike)::

    method(problem, x0, *, tol, criterion, max_time, callback, output, **options) -> Result

plus ``max_iter`` when the caller gives one (else the callable's own default) and
``gauss_newton=True`` when requested. x0 may be None (meaning ``problem.x0``). It must
return a :class:`~lienewton.solvers.result.Result`;
:class:`~lienewton.solvers.tracker.Tracker` does the book-keeping (counting, history,
stopping tests, output) for it, as for the built-ins.

Module attributes kept for the harness: :data:`METHODS` (name → function of the working
methods, a read-only mapping loaded on first use), :func:`default_max_iter`,
:func:`method_options` and ``FUN_ONLY`` (the working methods that need only ``fun``,
computed from the registry when first read).
"""

from __future__ import annotations

import dataclasses
import inspect
import sys
from collections.abc import Callable, Mapping
from typing import Any, TextIO

import numpy as np

from lienewton.solvers.check import DEFAULT_RTOL
from lienewton.solvers.check import check_derivatives as _check_derivatives
from lienewton.solvers.errors import SolverError
from lienewton.solvers.method import PER_PARAMETER
from lienewton.solvers.objective import Objective
from lienewton.solvers.options_check import Flag, Real, shown
from lienewton.solvers.registry import (
    METHODS,
    MethodSpec,
    check_supports,
    fun_only_methods,
    get,
    is_ours,
)
from lienewton.solvers.result import Result, Status
from lienewton.solvers.tracker import Callback, check_callback, check_max_time, start_point

Method = Callable[..., Result]

__all__ = ["METHODS", "default_max_iter", "method_options", "minimize"]


def __getattr__(name: str) -> Any:
    # FUN_ONLY is read from the registry when first asked for (PEP 562), so that a plugin
    # working from f alone is in it too.
    if name == "FUN_ONLY":
        return fun_only_methods()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def default_max_iter(method: str, n: int | None = None) -> int | None:
    """The max_iter a registered method uses when none is given.

    Args:
        method: A registered name.
        n: The problem's number of free parameters N; the quasi-Newton methods' default is
            200·N, so without n they report None.

    Returns:
        The default of the method's ``max_iter`` parameter; 200·N for a default of None;
        None if the method has no ``max_iter`` parameter (a plugin with its own limit).
    """
    param = inspect.signature(get(method).fn).parameters.get("max_iter")
    if param is None or param.default is inspect.Parameter.empty:
        return None
    if param.default is None:
        return None if n is None else PER_PARAMETER * int(n)
    return param.default


def method_options(method: str) -> set[str] | None:
    """Names of the method-specific options a registered method accepts, or None if it
    takes ``**options`` (every option is then passed on unchecked)."""
    options = get(method).options
    return None if options is None else set(options)


def _resolve(method: str | Method) -> MethodSpec:
    if isinstance(method, str):
        return get(method)
    if callable(method):
        name = getattr(method, "__name__", type(method).__name__)
        return MethodSpec.from_callable(name, method)
    raise SolverError(f"method must be a registered name or a callable, got {method!r}")


class _DefaultFloat(float):
    """A keyword's default, told apart from the same value given (scipy-style options)."""

    __slots__ = ()


class _DefaultStr(str):
    """As :class:`_DefaultFloat`, for a string default."""

    __slots__ = ()


DEFAULT_TOL = _DefaultFloat(1e-2)
DEFAULT_CRITERION = _DefaultStr("absolute")
# The common keywords of minimize that options={...} may hold too (issue 23), and scipy's
# names that map onto them unambiguously (docs/solvers.md, "Options"): ``maxiter`` is the
# iteration limit in every scipy method; ``disp=True`` prints the run (on stdout, our
# per-iteration lines and summary).  scipy's ``gtol`` does not map: its test is its own
# (BFGS's is the ∞-norm of the gradient, ours the 2-norm of the projected gradient), so it
# is refused with a pointer to ``tol`` unless the method has a ``gtol`` of its own.
COMMON_OPTIONS = ("tol", "max_iter", "criterion", "max_time", "callback", "check_derivatives",
                  "gauss_newton", "output")  # fmt: skip
SCIPY_NAMES = {"maxiter": "max_iter", "disp": "output"}


def _given(value: Any) -> bool:
    """A common keyword given by the caller (not left at its default)."""
    return not (value is None or value is False or isinstance(value, _DefaultFloat | _DefaultStr))


def _same(a: Any, b: Any) -> bool:
    try:
        return bool(a is b or a == b)
    except (TypeError, ValueError):  # arrays and the like: only the same object is the same
        return False


def _common(spec: MethodSpec, options: dict[str, Any], given: dict[str, Any]) -> dict[str, Any]:
    """Take the common keywords (and scipy's names of them) out of ``options``, checked
    against the keywords ``given``; returns the common keywords that options= sets.  A
    name the method declares as an option of its own stays the method's."""
    own = spec.options or set()
    found: dict[str, tuple[str, Any]] = {}  # common keyword -> (name used, value)
    for name in list(options):
        key = SCIPY_NAMES.get(name, name)
        if key not in COMMON_OPTIONS or name in own:
            continue
        value = options.pop(name)
        if name == "disp":
            if not isinstance(value, bool | np.bool_):
                raise SolverError(f"options: disp: got {value!r}, expected True or False")
            value = sys.stdout if value else None
        if key in found and not _same(found[key][1], value):
            raise SolverError(f"options: {found[key][0]} and {name} differ ({found[key][1]!r}, "
                              f"{value!r}); give {key} once")  # fmt: skip
        found[key] = (name, value)
    if spec.options is not None and "gtol" in options and "gtol" not in own:
        raise SolverError(f"option 'gtol' for method {spec.name!r}: scipy's gradient test "
                          "(BFGS's ∞-norm of the gradient) is not ours; give tol (the 2-norm "
                          "of the projected gradient, docs/solvers.md) instead")  # fmt: skip
    out = {}
    for key, (name, value) in found.items():
        if _given(given[key]) and not _same(given[key], value):
            raise SolverError(f"{key} given as a keyword ({given[key]!r}) and as {name} in "
                              f"options= ({value!r}); give it once")  # fmt: skip
        out[key] = value
    return out


def _merge(options: Mapping[str, Any] | None, keywords: dict[str, Any]) -> dict[str, Any]:
    if options is None:
        return dict(keywords)
    both = sorted(set(options) & set(keywords))
    if both:
        raise SolverError(
            f"option(s) {', '.join(both)} given both as keywords and in options=; give each once"
        )
    return {**options, **keywords}


def minimize(
    problem: Objective,
    method: str | Method = "newton",
    x0: np.ndarray | None = None,
    tol: float = DEFAULT_TOL,
    max_iter: int | None = None,
    callback: Callback | None = None,
    *,
    criterion: str = DEFAULT_CRITERION,
    max_time: float | None = None,
    check_derivatives: bool | float = False,
    gauss_newton: bool = False,
    output: TextIO | None = None,
    options: Mapping[str, Any] | None = None,
    **keywords: Any,
) -> Result:
    """Minimise ``problem`` subject to its box bounds (and its constraints, if it has any).

    Every method stops when the projected gradient is small: ‖x − P(x − g)‖₂ ≤ tol
    ("absolute", the paper's ‖g‖ < 1e-2 when no bound is active; tol then has the units
    of J per unit of x, so it depends on how J is scaled) or ≤ tol·max(1, |f|)
    ("relative": scale-free for |f| ≥ 1; scaling J by c leaves the stopping point
    unchanged, and tol is the gradient's size relative to J, e.g. 1e-6). With constraints
    g is the gradient of the Lagrangian, and feasibility and complementarity must hold to
    ``ctol`` as well (:mod:`lienewton.solvers.augmented_lagrangian`).

    Args:
        problem: An :class:`~lienewton.solvers.objective.Objective`, optionally with
            ``constraints`` (:mod:`lienewton.solvers.constraints`).
        method: A registered name (:data:`METHODS`, :func:`lienewton.solvers.list_methods`)
            or a callable (module docstring).
        x0: Start, shape (N,); None for ``problem.x0``. Projected into the box.
        tol: Stopping tolerance on the projected-gradient 2-norm.
        max_iter: Iteration limit (per subproblem for a constrained run); None for the
            method's default (500 for steepest_descent, 200·N for bfgs and fd_bfgs, 200 for
            the Newton methods).
        callback: ``callback(record, x)`` after every iterate, including x0, with x a copy
            of the iterate; a truthy return value (True, or anything ``bool()`` takes as
            true, e.g. a non-empty string) stops the run with ``Status.CALLBACK_STOP``;
            None or another falsy value continues it. Callable or None.
        criterion: "absolute" or "relative".
        max_time: Wall-clock budget in seconds (a positive finite real number), or None;
            when exhausted the run ends with ``Status.BUDGET_EXHAUSTED`` at the last
            accepted iterate. Checked before every evaluation of the objective (every
            call, inside finite-difference derivatives too), so a run ends at most one
            evaluation after its budget; f and g at x0 are always evaluated (for
            fd_newton_f that is its 2N-call central-difference gradient), while the
            finite-difference Hessian at x0 of fd_newton / fd_newton_f is cut short.
        check_derivatives: True (rtol 1e-4) or an rtol (a positive finite real number;
            False or None for no check): first compare ``grad`` and
            ``hess`` with central finite differences at the projected x0 (see
            :mod:`lienewton.solvers.check`); the errors go into ``result.derivative_check``. Its
            evaluations are not counted in nfev/ngev/nhev.
        gauss_newton: Ask ``problem.hess`` for the Gauss–Newton approximation (methods
            that support "gauss_newton", i.e. "newton", or a callable).
        output: Text stream (an object with ``write``) for one line per iteration and a
            summary; None is silent.
        options: Method-specific options as a dict (scipy's ``options={...}``), beside or
            instead of keywords; a key given both ways is refused.  It may also hold the
            common keywords above (``tol``, ``max_iter``, ``criterion``, ``max_time``,
            ``callback``, ``check_derivatives``, ``gauss_newton``, ``output``) and scipy's
            ``maxiter`` (= max_iter) and ``disp`` (True: ``output`` = stdout); one given
            as a keyword too must have the same value.  scipy's ``gtol`` is refused (use
            ``tol``) unless the method has its own.
        **keywords: Method-specific options (see each method's docstring).

    Returns:
        The :class:`~lienewton.solvers.result.Result`.

    Raises:
        SolverError: Unknown or broken method, a method that cannot take the problem
            (:func:`lienewton.solvers.registry.check_supports`), an unknown option,
            invalid shapes, bounds or settings.
        DerivativeCheckError: ``check_derivatives`` found an error above rtol.
    """
    spec = _resolve(method)
    if options is not None:
        if not isinstance(options, Mapping):
            raise SolverError(f"options must be a mapping (dict), got {type(options).__name__}")
        options = dict(options)
        common = _common(spec, options, dict(
            tol=tol, max_iter=max_iter, criterion=criterion, max_time=max_time,
            callback=callback, check_derivatives=check_derivatives, gauss_newton=gauss_newton,
            output=output))  # fmt: skip
        tol = common.get("tol", tol)
        max_iter = common.get("max_iter", max_iter)
        criterion = common.get("criterion", criterion)
        max_time = common.get("max_time", max_time)
        callback = common.get("callback", callback)
        check_derivatives = common.get("check_derivatives", check_derivatives)
        gauss_newton = common.get("gauss_newton", gauss_newton)
        output = common.get("output", output)
    # the methods get plain values (their own checks refuse bad ones), not the markers
    tol = float(tol) if isinstance(tol, _DefaultFloat) else tol
    criterion = str(criterion) if isinstance(criterion, _DefaultStr) else criterion
    opts = _merge(options, keywords)
    check_supports(spec, problem)
    if spec.options is not None:
        unknown = set(opts) - spec.options
        if unknown:
            raise SolverError(
                f"unknown option(s) {', '.join(sorted(unknown))} for method {spec.name!r}; "
                f"valid: {', '.join(sorted(spec.options))}"
            )
    if not Flag().check(gauss_newton):  # "maybe" must not pass as True
        raise SolverError(f"gauss_newton must be True or False, got {gauss_newton!r}")
    if gauss_newton and isinstance(method, str) and "gauss_newton" not in spec.supports:
        raise SolverError(
            f"gauss_newton applies to methods that support it (newton), not {spec.name!r}"
        )
    # checked before anything is evaluated (the derivative check, the method's x0)
    check_max_time(max_time)
    check_callback(callback, output)
    if not (check_derivatives is None or Flag().check(check_derivatives)
            or Real(0).check(check_derivatives)):  # fmt: skip
        raise SolverError("check_derivatives must be True, False or a positive rtol, "
                          f"got {shown(check_derivatives)}")  # fmt: skip
    check = None
    if check_derivatives is not None and bool(check_derivatives):
        rtol = DEFAULT_RTOL if check_derivatives is True else float(check_derivatives)
        check = _check_derivatives(problem, start_point(problem, x0)[1], rtol, output=output)
    kwargs = dict(tol=tol, criterion=criterion, max_time=max_time, callback=callback, output=output)
    if max_iter is not None:
        kwargs["max_iter"] = max_iter
    if gauss_newton:
        kwargs["gauss_newton"] = True
    result = spec.fn(problem, x0, **kwargs, **opts)
    if not isinstance(result, Result):
        raise SolverError(f"method {method!r} returned {type(result).__name__}, not Result")
    if check is not None:
        result = dataclasses.replace(result, derivative_check=check)
    return _named_test(spec, result)


def _named_test(spec: MethodSpec, result: Result) -> Result:
    """``result``, with a ``stopped_by`` where a method not ours claims ``CONVERGED``
    and names no test: its message must not read as our test's ("projected gradient norm
    below tolerance"), which did not decide (docs/solvers.md, "Whose test stopped the
    run"); the harness's stationarity check then judges the point."""
    if result.status is not Status.CONVERGED or result.stopped_by or is_ours(spec):
        return result
    return dataclasses.replace(
        result, stopped_by=f"{spec.name}'s own stopping test, which it does not name")
