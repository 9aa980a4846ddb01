"""The method factory: one place that builds a method's function from its loop (issue 23).

A method module writes its iteration as a loop on a prepared
:class:`~lienewton.solvers.tracker.Tracker`, ``run_x(tracker, *, option=default, ...)``,
whose keyword-only parameters are the method's options with their defaults (declared
once, there), and calls :func:`make_method`. That returns the method's
:class:`~lienewton.solvers.registry.MethodSpec`, whose ``fn`` is the public function

    x(problem, x0=None, *, tol=1e-2, max_iter=<the method's>, criterion="absolute",
      max_time=None, callback=None, output=None, **options) -> Result

with the loop's options (and those of ``prepare``, and the augmented-Lagrangian options
for a method that supports constraints) in its signature. The function

* refuses an unknown option with :class:`~lienewton.solvers.errors.SolverError`, and
  checks every option's value (given or default) against the rule the method module
  declares for it (:mod:`lienewton.solvers.options_check`), before anything is evaluated;
* optionally wraps the problem first (``prepare``, e.g. the finite-difference objective
  of the foils, whose call counters and budget check the tracker then uses);
* builds the Tracker with the common keywords and runs the loop under
  :meth:`Tracker.run` (the budget checked inside evaluations);
* for a constrained problem (:func:`lienewton.solvers.constraints.is_constrained`), runs
  :func:`lienewton.solvers.augmented_lagrangian.augmented_lagrangian` with the same loop
  on every subproblem, if the method supports "constraints", and refuses the problem
  otherwise. The augmented-Lagrangian options (``ctol``, ``max_outer``, ``rho0``, ...) are
  accepted by such a method for any problem, and checked, and have no effect when it has
  no constraints (a sweep can pass one set of options to constrained and unconstrained
  problems); the result then says so, in a note of its ``message`` ("options ctol, rho0
  unused: the problem has no constraints", :attr:`Result.notes`).

``max_iter=None`` means 200·N (:data:`PER_PARAMETER`), the quasi-Newton default.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Iterable, Mapping
from typing import Any, TextIO

import numpy as np

from lienewton.solvers.augmented_lagrangian import AL_RULES, augmented_lagrangian
from lienewton.solvers.constraints import is_constrained
from lienewton.solvers.errors import SolverError
from lienewton.solvers.objective import Objective
from lienewton.solvers.options_check import Rule, check_options, missing_rules
from lienewton.solvers.registry import COMMON, MethodSpec, check_supports
from lienewton.solvers.result import Result, unused_note, with_notes
from lienewton.solvers.tracker import Callback, Tracker, check_settings, objective_n

PER_PARAMETER = 200

COMMON_DOC = """
Common arguments (every method; :mod:`lienewton.solvers.method`):
    problem: The objective (:class:`~lienewton.solvers.objective.Objective`).
    x0: Start, shape (N,); None for ``problem.x0``. Projected into the box.
    tol: Stop when ‖x − P(x − g)‖₂ ≤ tol (times max(1, |f|) if relative).
    max_iter: Maximum number of iterations (of each subproblem, for a constrained run).
    criterion: "absolute" or "relative".
    max_time: Wall-clock budget in seconds (shared by all subproblems).
    callback: ``callback(record, x)`` after each iterate (x a copy); a truthy return value
        (not only True) stops the run.
    output: Text stream for per-iteration lines.
"""

AL_DOC = """
Constrained problems (``problem.constraints`` with m > 0) are solved by the augmented
Lagrangian of :mod:`lienewton.solvers.augmented_lagrangian`, this method on every
subproblem; its options (without constraints unused, which the result's message notes):
    ctol: Feasibility and complementarity tolerance per row (1e-6).
    max_outer: Outer iterations (50).
    rho0: Initial penalty (None: Birgin–Martínez's scaled formula).
    rho_growth, rho_ratio: Penalty increase γ (10) and the decrease τ (0.5) of the
        feasibility measure that avoids it.
    rho_max: Largest penalty (1e20); reaching it while infeasible ends INFEASIBLE.
    multiplier_bound: Safeguard B on the multipliers (1e20).
    multipliers0: Initial multipliers, shape (m,).
    scaling: ALGENCAN's scaling of J and the rows at x⁰ (True).

Returns:
    The :class:`~lienewton.solvers.result.Result`.
"""


@dataclasses.dataclass(frozen=True)
class Prepared:
    """The problem a method's tracker works on, after ``prepare``.

    Attributes:
        problem: The (possibly wrapped) objective.
        fun_calls, grad_calls: Where the tracker reads nfev/ngev when the wrapper calls the
            problem itself (:class:`~lienewton.solvers.tracker.Tracker`); None to count
            the tracker's own calls.
        bind_budget: Called with the tracker's budget check, for a wrapper that evaluates
            the problem many times per call (finite differences).
        bind_start: Called with the tracker's ``provisional(x, f, g)``, for a wrapper
            whose Hessian at x0 is many evaluations (finite differences): x0 is then
            reportable, and a budget spent inside that Hessian ends the run there.
    """

    problem: Objective
    fun_calls: Callable[[], int] | None = None
    grad_calls: Callable[[], int] | None = None
    bind_budget: Callable[[Callable[[], None]], None] | None = None
    bind_start: Callable[[Callable[[np.ndarray, float, np.ndarray], None]], None] | None = None


def keyword_defaults(fn: Callable) -> dict[str, Any]:
    """A function's keyword-only parameters with their defaults, in order."""
    return {
        p.name: p.default
        for p in inspect.signature(fn).parameters.values()
        if p.kind is inspect.Parameter.KEYWORD_ONLY and p.default is not inspect.Parameter.empty
    }


# The augmented Lagrangian's own options: its keyword-only parameters after the common ones.
AL_OPTIONS = {
    k: v
    for k, v in keyword_defaults(augmented_lagrangian).items()
    if k not in {"method", "tol", "criterion", "max_time", "callback", "output",
                 "exact_hessian"}
}


def _signature(max_iter: int | None, options: dict[str, Any]) -> inspect.Signature:
    kw = inspect.Parameter.KEYWORD_ONLY
    params = [
        inspect.Parameter("problem", inspect.Parameter.POSITIONAL_OR_KEYWORD),
        inspect.Parameter("x0", inspect.Parameter.POSITIONAL_OR_KEYWORD, default=None),
        inspect.Parameter("tol", kw, default=1e-2),
        inspect.Parameter("max_iter", kw, default=max_iter),
        inspect.Parameter("criterion", kw, default="absolute"),
        inspect.Parameter("max_time", kw, default=None),
        inspect.Parameter("callback", kw, default=None),
        inspect.Parameter("output", kw, default=None),
    ]
    params += [inspect.Parameter(k, kw, default=v) for k, v in options.items()]
    return inspect.Signature(params, return_annotation="Result")


def make_method(
    name: str,
    loop: Callable[..., Result],
    *,
    rules: Mapping[str, Rule],
    max_iter: int | None,
    supports: Iterable[str],
    needs: Iterable[str],
    doc: str,
    module: str,
    prepare: Callable[..., Prepared] | None = None,
) -> MethodSpec:
    """Build a method's function and spec (module docstring).

    Args:
        name: Registry name, stored in every result.
        loop: ``loop(tracker, **options) -> Result``; its keyword-only parameters with
            defaults are the method's options.
        rules: Each option's valid values (:mod:`lienewton.solvers.options_check`), for
            the loop's and ``prepare``'s options; the augmented Lagrangian's are added.
        max_iter: Default iteration limit; None for 200·N.
        supports: Capabilities (:data:`lienewton.solvers.registry.SUPPORTS`);
            "constraints" adds the augmented-Lagrangian dispatch and its options,
            "gauss_newton" keeps the loop's ``gauss_newton`` keyword.
        needs: What the method calls on the objective.
        doc: The method's docstring (summary and its own options); the common arguments
            (and the constrained case) are appended.
        module: ``__name__`` of the defining module (for ``fn.__module__``).
        prepare: ``prepare(problem, **options) -> Prepared``, wrapping the problem before
            the tracker is built; its keyword-only parameters are options too.
    """
    supports = frozenset(supports)
    own = keyword_defaults(loop)
    if "gauss_newton" not in supports:
        own.pop("gauss_newton", None)
    prep = keyword_defaults(prepare) if prepare is not None else {}
    constrained = "constraints" in supports
    al = AL_OPTIONS if constrained else {}
    clash = (set(own) & set(prep)) | ((set(own) | set(prep)) & set(al))
    if clash:
        raise SolverError(f"method {name!r}: option(s) {sorted(clash)} declared twice")
    accepted = {**own, **prep, **al}
    valid = ", ".join(sorted(set(accepted) - COMMON))
    checks = {**rules, **AL_RULES} if constrained else dict(rules)
    unchecked = missing_rules(checks, accepted)
    if unchecked:  # every option is checked: a new one must come with its rule
        raise SolverError(f"method {name!r}: option(s) {unchecked} have no value rule")
    checks = {k: checks[k] for k in accepted}

    def check(options: Mapping[str, Any]) -> None:  # MethodSpec.check_options
        unknown = set(options) - set(accepted)
        if unknown:
            raise SolverError(
                f"unknown option(s) {', '.join(sorted(unknown))} for method {name!r}; "
                f"valid: {valid}"
            )
        # The augmented Lagrangian's options too, constrained problem or not: one set of
        # options for a sweep is refused the same everywhere, not ignored where unused.
        check_options(name, checks, {**accepted, **options}, given=dict(options))

    def fn(
        problem: Objective,
        x0: np.ndarray | None = None,
        *,
        tol: float = 1e-2,
        max_iter: int | None = max_iter,
        criterion: str = "absolute",
        max_time: float | None = None,
        callback: Callback | None = None,
        output: TextIO | None = None,
        **options: Any,
    ) -> Result:
        check(options)
        loop_kw = {k: v for k, v in options.items() if k in own}
        prep_kw = {k: v for k, v in options.items() if k in prep}
        iters = PER_PARAMETER * objective_n(problem) if max_iter is None else max_iter

        def solve(sub, start, tol_k, max_time_k, callback_k, *, criterion_k=criterion,
                  max_iter_k=None) -> Result:  # fmt: skip
            # criterion_k, max_iter_k: the augmented Lagrangian's absolute inner tolerance
            # and its short first subproblem (solvers/augmented_lagrangian.py).
            prepared = prepare(sub, **prep_kw) if prepare is not None else Prepared(sub)
            tracker = Tracker(
                prepared.problem,
                start,
                method=name,
                tol=tol_k,
                max_iter=iters if max_iter_k is None else min(iters, max_iter_k),
                criterion=criterion_k,
                max_time=max_time_k,
                callback=callback_k,
                output=output,
                fun_calls=prepared.fun_calls,
                grad_calls=prepared.grad_calls,
            )
            if prepared.bind_budget is not None:
                prepared.bind_budget(tracker.check_time)
            if prepared.bind_start is not None:  # fd_newton: x0 before its FD Hessian
                prepared.bind_start(tracker.provisional)
            return tracker.run(lambda: loop(tracker, **loop_kw))

        if is_constrained(problem):
            if not constrained:
                check_supports(spec, problem)  # raises, naming the methods that can
            check_settings(tol, iters, criterion, max_time=max_time, callback=callback,
                           output=output)
            al_kw = {k: v for k, v in options.items() if k in al}
            return augmented_lagrangian(
                problem,
                x0,
                solve,
                method=name,
                tol=tol,
                criterion=criterion,
                max_time=max_time,
                callback=callback,
                output=output,
                exact_hessian="hess" in spec.needs,
                **al_kw,
            )
        unused = set(options) & set(al)  # given, not used without constraints: say so
        result = solve(problem, x0, tol, max_time, callback)
        return with_notes(result, unused_note(unused)) if unused else result

    fn.__name__ = fn.__qualname__ = name
    fn.__module__ = module
    fn.__doc__ = doc.rstrip() + "\n" + COMMON_DOC + (AL_DOC if constrained else "")
    fn.__signature__ = _signature(max_iter, accepted)  # type: ignore[attr-defined]
    spec = MethodSpec(name, fn, "", frozenset(accepted), supports, frozenset(needs), check)
    return spec
