"""scipy.optimize's gradient and second-order methods on our exact derivatives.

=====================  ==============  ==================================  ======  ===========
name                   scipy method    our derivatives as                  bounds  constraints
=====================  ==============  ==================================  ======  ===========
``scipy_trust_exact``  trust-exact     ∇J; ∇²J as a dense (N, N) array     no      no
``scipy_trust_krylov`` trust-krylov    ∇J; ``hessp`` v ↦ ∇²J v (banded)    no      no
``scipy_newton_cg``    Newton-CG       ∇J; ``hessp`` v ↦ ∇²J v (banded)    no      no
``scipy_trust_constr`` trust-constr    ∇J; ∇²J sparse (CSR, both halves)   yes     yes
``scipy_lbfgsb``       L-BFGS-B        ∇J (exact; the bench foil differs)  yes     no
=====================  ==============  ==================================  ======  ===========

A method that cannot take bounds does not declare "bounds", so the registry refuses it
on a bounded problem by name, with the methods that can
(:func:`lienewton.solvers.registry.check_supports`), instead of dropping the bounds.
trust-constr takes the box as ``scipy.optimize.Bounds`` and the constraints as one
``NonlinearConstraint(c, lower, upper, jac=Jc (sparse), hess=(x, v) ↦ Σ v_i ∇²c_i
(sparse))``; its multipliers ``v`` follow our convention (λ ≥ 0 on an upper bound).

Stopping, as for ``ipopt`` (:mod:`lienewton.solvers.plugins.ipopt`): the run starts by
recording x0 (iteration 0), then every accepted iterate scipy reports to its callback
(an iterate equal to the previous one, a rejected trust-region step, is not a new
iterate), and ends at the first of our projected-gradient test at ``tol``/``criterion``
(the KKT test of :mod:`lienewton.solvers.plugins.kkt` with trust-constr's multipliers
and ``ctol`` when constrained), ``max_iter``, ``max_time``, the callback, or the scipy
method's own termination with its own tolerances (its options below, at scipy's
defaults). ``max_iter`` counts accepted iterates, as for every method; scipy's own count
also counts rejected trust-region steps (and trust-constr its start), so its ``maxiter``
is 2·max_iter + 1: a run ends by our limit unless more than half its steps are rejected,
and then by scipy's, ``MAX_ITER`` either way. Status: scipy's ``success`` is
``CONVERGED`` (the method's own claim, whatever test made it: Newton-CG's is a step
length test, L-BFGS-B's may be its relative reduction of f, trust-constr's ``xtol``;
the message then says so, "scipy Newton-CG's own test (xtol 1e-05): scipy Newton-CG:
Optimization terminated successfully." (``stopped_by``, with the run's tolerances, and
scipy's message in ``detail``), never our "projected gradient norm below tolerance", and
the harness's own measure judges the point); otherwise
:data:`FAILURES`. ``max_iter=None`` means 200·N (scipy's default for all but
trust-constr, 1000, and L-BFGS-B, 15000; 200·N keeps them comparable with ``bfgs``).

Evaluations go through :class:`~lienewton.solvers.plugins.evaluations.PointCache`, so
a value scipy asks for twice at one point costs one call; nfev/ngev/nhev count our
objective's calls.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import scipy
import scipy.optimize
import scipy.sparse

from lienewton.solvers import MethodSpec, Result, SolverError, Status, Tracker
from lienewton.solvers.constraints import RowSides, constraints_of
from lienewton.solvers.options_check import Choice, Count, Flag, Real, Rule, check_options
from lienewton.solvers.plugins.evaluations import PointCache, to_dense, to_sparse
from lienewton.solvers.plugins.kkt import DEFAULT_CTOL, KKT, kkt, kkt_converged
from lienewton.solvers.result import unused_note, with_notes
from lienewton.solvers.tracker import all_finite, objective_n

PER_PARAMETER = 200
BOOKING_TOL = np.finfo(float).tiny  # a Tracker that only books (see ipopt.BOOKING_TOL)
INT_MAX = 2**31 - 1  # L-BFGS-B's counts are C ints
# Every option's valid values (scipy 1.17's checks and documentation), checked before the
# run: a value scipy would take for a crash (gtol="abc", 10**400) is one line of ours.
RULES: dict[str, Rule] = {
    "ctol": Real(0),
    "gtol": Real(0, closed_low=True),
    "xtol": Real(0, closed_low=True),
    "ftol": Real(0, closed_low=True),
    "barrier_tol": Real(0, closed_low=True),
    "initial_trust_radius": Real(0),
    "max_trust_radius": Real(0),
    "eta": Real(0, 0.25, closed_low=True),
    "inexact": Flag(),
    "c1": Real(0, "c2"),
    "c2": Real("c1", 1),
    "initial_tr_radius": Real(0),
    "initial_constr_penalty": Real(0),
    "initial_barrier_parameter": Real(0),
    "initial_barrier_tolerance": Real(0),
    "factorization_method": Choice(("NormalEquation", "AugmentedSystem", "QRFactorization",
                                    "SVDFactorization")),  # fmt: skip
    "maxcor": Count(1, INT_MAX),
    "maxls": Count(1, INT_MAX),
    "maxfun": Count(1, INT_MAX),
}
RELATED = {"c1": 1e-4, "c2": 0.9}  # scipy's defaults, for the bound c1 < c2 of the one given
SCIPY_DIR = Path(scipy.__file__).resolve().parent


@dataclasses.dataclass(frozen=True)
class Adapter:
    """One scipy method behind our method signature.

    Attributes:
        name: Our registry name.
        scipy_name: ``scipy.optimize.minimize``'s ``method``.
        options: scipy's own options it passes on (checked by name).
        hessian: How it takes our Hessian: "dense", "hessp", "sparse" or None.
        bounds: Takes the box bounds.
        constraints: Takes general constraints.
        combined: ``fun`` returns (f, ∇f) (the method wants both at every point).
        failures: scipy's status of an unsuccessful end → our status.
        own_tests: the method's own stopping tolerances at scipy's defaults (scipy 1.17's
            signatures: trust-exact/-krylov ``gtol`` 1e-4, Newton-CG ``xtol`` 1e-5,
            trust-constr ``gtol``/``xtol``/``barrier_tol`` 1e-8, L-BFGS-B ``ftol``
            2.2e-9 and ``gtol`` 1e-5), named with the values of the run in the message
            of a ``CONVERGED`` result that scipy's test ended.
    """

    name: str
    scipy_name: str
    options: frozenset[str]
    hessian: str | None
    bounds: bool = False
    constraints: bool = False
    combined: bool = False
    failures: dict[int, Status] = dataclasses.field(default_factory=dict)
    own_tests: dict[str, float] = dataclasses.field(default_factory=dict)

    def own_test_text(self, options: dict[str, Any]) -> str:
        """``scipy trust-exact's own test (gtol 0.0001)``, with the run's values."""
        tols = ", ".join(f"{k} {float(options.get(k, v)):g}" for k, v in self.own_tests.items())
        return f"scipy {self.scipy_name}'s own test ({tols})"

    @property
    def supports(self) -> frozenset[str]:
        out = {"banded_hessian", "dense_hessian", "gradient"}
        if self.bounds:
            out.add("bounds")
        if self.constraints:
            out.add("constraints")
        return frozenset(out)

    @property
    def needs(self) -> frozenset[str]:
        return frozenset({"fun", "grad", "hess"} if self.hessian else {"fun", "grad"})


_TRUST = {1: Status.MAX_ITER, 2: Status.LINE_SEARCH_FAILED, 3: Status.INDEFINITE}
ADAPTERS = {
    a.name: a
    for a in (
        Adapter("scipy_trust_exact", "trust-exact",
                frozenset({"initial_trust_radius", "max_trust_radius", "eta", "gtol"}),
                "dense", failures=_TRUST, own_tests={"gtol": 1e-4}),
        Adapter("scipy_trust_krylov", "trust-krylov",
                frozenset({"inexact", "initial_trust_radius", "max_trust_radius", "eta",
                           "gtol"}),
                "hessp", failures=_TRUST, own_tests={"gtol": 1e-4}),
        Adapter("scipy_newton_cg", "Newton-CG", frozenset({"xtol", "c1", "c2"}), "hessp",
                combined=True,
                failures={1: Status.MAX_ITER, 2: Status.LINE_SEARCH_FAILED,
                          3: Status.INDEFINITE}, own_tests={"xtol": 1e-5}),
        Adapter("scipy_trust_constr", "trust-constr",
                frozenset({"gtol", "xtol", "barrier_tol", "initial_tr_radius",
                           "initial_constr_penalty", "initial_barrier_parameter",
                           "initial_barrier_tolerance", "factorization_method"}),
                "sparse", bounds=True, constraints=True,
                failures={0: Status.MAX_ITER, 4: Status.INFEASIBLE},
                own_tests={"gtol": 1e-8, "xtol": 1e-8, "barrier_tol": 1e-8}),
        Adapter("scipy_lbfgsb", "L-BFGS-B",
                frozenset({"maxcor", "ftol", "gtol", "maxls", "maxfun"}), None,
                bounds=True, combined=True,
                failures={1: Status.MAX_ITER, 2: Status.LINE_SEARCH_FAILED},
                own_tests={"ftol": 2.220446049250313e-09, "gtol": 1e-5}),
    )
}  # fmt: skip


class _Run:
    """One run's book-keeping: the Tracker, the last recorded iterate, the ending status
    our test or limits gave (None while scipy goes on)."""

    def __init__(self, adapter: Adapter, tracker: Tracker, cache: PointCache,
                 cons, tol: float, ctol: float) -> None:  # fmt: skip
        self.adapter = adapter
        self.tracker = tracker
        self.cache = cache
        self.cons = cons
        self.sides = None if cons is None else RowSides.of(cons)
        self.tol = tol
        self.ctol = ctol
        self.x = tracker.x0
        self.f = math.nan
        self.g = np.zeros(int(tracker.problem.n))
        self.kkt: KKT | None = None
        self.stop: Status | None = None
        self.violations: list[float] = []
        self.notes: tuple[str, ...] = ()  # scipy's warnings (:func:`_minimize`)

    def record(self, x: np.ndarray, lam: np.ndarray | None = None) -> Status | None:
        f, g = self.cache.grad(x)
        step = float(np.linalg.norm(x - self.x)) if self.tracker.history else 0.0
        if self.cons is None:
            status = self.tracker.record(x, f, g, step)
        else:
            assert self.sides is not None
            c, Jc = self.cons.jacobian(x)
            lam = np.zeros(int(self.cons.m)) if lam is None else lam
            self.kkt = kkt(self.tracker.box, x, g, np.asarray(c, dtype=float),
                           scipy.sparse.csr_array(Jc), lam, self.sides)  # fmt: skip
            status = self.tracker.record(x, f, self.kkt.lagrangian_grad, step)
            self.violations.append(self.kkt.violation)
            if status is None and kkt_converged(self.kkt, f, self.tol,
                                                self.tracker.relative, self.ctol):  # fmt: skip
                status = Status.CONVERGED
        self.x, self.f, self.g, self.stop = x, f, g, status
        return status

    def callback(self, intermediate_result) -> None:
        x = np.array(intermediate_result.x, dtype=float)
        if np.array_equal(x, self.x):  # a rejected step: no new iterate
            return
        lam = None
        if self.cons is not None:
            v = intermediate_result.get("v")
            lam = None if not v else np.array(v[0], dtype=float)
        if self.record(x, lam) is not None:
            raise StopIteration

    def finish(self, status: Status, detail: str, stopped_by: str = "") -> Result:
        g = self.g if self.kkt is None else self.kkt.lagrangian_grad
        result = self.tracker.finish(self.x, self.f, g, status)
        if detail or stopped_by:
            return dataclasses.replace(result, detail=detail, stopped_by=stopped_by)
        return result


class _NonFiniteHessian(Exception):
    """``hess`` gave NaN or inf where scipy asked (trust-exact's own check would raise a
    bare ValueError): the run ends NON_FINITE at the last recorded iterate."""


def _finite_hess(cache: PointCache, x: np.ndarray):
    H = cache.hess(x)[2]
    if not all_finite(0.0, np.zeros(0), H):
        raise _NonFiniteHessian
    return H


def _objective(adapter: Adapter, cache: PointCache) -> dict[str, Any]:
    """scipy's ``fun``/``jac``/``hess``/``hessp`` keywords over the cache."""
    kw: dict[str, Any] = {}
    if adapter.combined:
        kw["fun"], kw["jac"] = cache.grad, True
    else:
        kw["fun"], kw["jac"] = cache.fun, lambda x: cache.grad(x)[1]
    if adapter.hessian == "dense":
        kw["hess"] = lambda x: to_dense(_finite_hess(cache, x))
    elif adapter.hessian == "sparse":
        kw["hess"] = lambda x: to_sparse(_finite_hess(cache, x))
    elif adapter.hessian == "hessp":
        kw["hessp"] = lambda x, p: _finite_hess(cache, x) @ np.asarray(p, dtype=float)
    return kw


def _nonlinear_constraint(cons, tracker: Tracker) -> scipy.optimize.NonlinearConstraint:
    """Our constraints as trust-constr's NonlinearConstraint (values and Jacobian of one
    point remembered: scipy asks for both)."""
    memo: dict[bytes, tuple[np.ndarray, Any]] = {}

    def both(x):
        key = np.ascontiguousarray(x, dtype=float).tobytes()
        if key not in memo:
            tracker.check_time()
            c, Jc = cons.jacobian(np.array(x, dtype=float))
            memo.clear()
            memo[key] = (np.asarray(c, dtype=float), scipy.sparse.csr_array(Jc))
        return memo[key]

    def hess(x, v):
        tracker.check_time()
        return to_sparse(cons.hessian(np.array(x, dtype=float), np.asarray(v, dtype=float)))

    return scipy.optimize.NonlinearConstraint(
        lambda x: both(x)[0], np.asarray(cons.lower, float), np.asarray(cons.upper, float),
        jac=lambda x: both(x)[1], hess=hess,
    )  # fmt: skip


def _minimize(run: _Run, **kw: Any) -> Any:
    """``scipy.optimize.minimize(**kw)`` with scipy's warnings kept, not printed: each
    distinct one (category and text) becomes one note of the run, with its count
    (``run.notes``, also when the run ends by an exception: the budget); a warning from
    elsewhere (our objective's) is issued again as it came, to the filters in force."""
    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.filterwarnings("always", module=r"scipy\.")  # every one counted
            return scipy.optimize.minimize(**kw)
    finally:  # the filters restored: the others meet the caller's filters and display
        counts: dict[str, int] = {}
        for w in caught:
            if Path(w.filename).resolve().is_relative_to(SCIPY_DIR):
                text = " ".join(f"{w.category.__name__}: {w.message}".split())
                counts[text] = counts.get(text, 0) + 1
            else:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        run.notes = tuple(
            f"scipy {run.adapter.scipy_name}: {text}" + (f" ({n} times)" if n > 1 else "")
            for text, n in counts.items()
        )  # fmt: skip


def _status(adapter: Adapter, res) -> tuple[Status, str]:
    """Our status for scipy's result (module docstring), and the detail naming it."""
    detail = f"scipy {adapter.scipy_name}: {res.message}"
    if res.success:
        return Status.CONVERGED, detail
    status = adapter.failures.get(int(res.status), Status.LINE_SEARCH_FAILED)
    if "nan" in str(res.message).lower():
        status = Status.NON_FINITE
    return status, detail


def _valid(adapter: Adapter) -> list[str]:
    return sorted(adapter.options | ({"ctol"} if adapter.constraints else set()))


def _check(adapter: Adapter) -> Callable[[Mapping[str, Any]], None]:
    """The adapter's option check (``MethodSpec.check_options``), which its method runs."""
    valid = _valid(adapter)
    related = {k: v for k, v in RELATED.items() if k in adapter.options}

    def check(options: Mapping[str, Any]) -> None:
        unknown = set(options) - set(valid)
        if unknown:
            raise SolverError(
                f"unknown option(s) {', '.join(sorted(unknown))} for method "
                f"{adapter.name!r}; valid: {', '.join(valid)}"
            )
        check_options(adapter.name, RULES, {**related, **options}, given=dict(options))

    return check


def _method(adapter: Adapter) -> Callable[..., Result]:
    check = _check(adapter)
    valid = _valid(adapter)

    def fn(
        problem,
        x0: np.ndarray | None = None,
        *,
        tol: float = 1e-2,
        max_iter: int | None = None,
        criterion: str = "absolute",
        max_time: float | None = None,
        callback: Callable | None = None,
        output: TextIO | None = None,
        **options: Any,
    ) -> Result:
        options0 = set(options)
        check(options)
        options = dict(options)
        ctol = float(options.pop("ctol", DEFAULT_CTOL))
        cons = constraints_of(problem)
        if cons is not None and not adapter.constraints:
            raise SolverError(f"method {adapter.name!r} does not support constraints")
        # max_iter as given: the Tracker refuses 2.5 or "3" as the built-ins do (no int())
        iters = PER_PARAMETER * objective_n(problem) if max_iter is None else max_iter
        tracker = Tracker(problem, x0, method=adapter.name,
                          tol=tol if cons is None else BOOKING_TOL, max_iter=iters,
                          criterion=criterion, max_time=max_time, callback=callback,
                          output=output)  # fmt: skip
        if tracker.box.bounded and not adapter.bounds:
            raise SolverError(f"method {adapter.name!r} does not support bounds")
        cache = PointCache(tracker)
        run = _Run(adapter, tracker, cache, cons, float(tol), ctol)

        def loop() -> Result:
            if run.record(tracker.x0) is not None:
                return run.finish(run.stop, "")
            kw = _objective(adapter, cache)
            if adapter.bounds:
                kw["bounds"] = scipy.optimize.Bounds(tracker.box.lower, tracker.box.upper)
            if cons is not None:
                kw["constraints"] = [_nonlinear_constraint(cons, tracker)]
            try:
                res = _minimize(
                    run, x0=tracker.x0, method=adapter.scipy_name, callback=run.callback,
                    options={**options, "maxiter": 2 * iters + 1}, **kw,
                )  # fmt: skip
            except _NonFiniteHessian:
                return run.finish(Status.NON_FINITE, "hess returned non-finite values")
            if run.stop is not None:  # our test or a limit ended it
                return run.finish(run.stop, "")
            status, detail = _status(adapter, res)
            by = adapter.own_test_text(options) if status is Status.CONVERGED else ""
            x = np.array(res.x, dtype=float)
            if not np.array_equal(x, run.x):  # scipy's last point was not reported
                lam = None
                if cons is not None and getattr(res, "v", None):
                    lam = np.array(res.v[0], dtype=float)
                mine = run.record(x, lam)
                if mine in (Status.CONVERGED, Status.NON_FINITE):
                    status, detail, by = mine, "", ""  # our test decided there
            return run.finish(status, detail, by)

        result = with_notes(tracker.run(loop), *run.notes)
        if cons is None:  # ctol given: checked, unused, and said so
            return with_notes(result, unused_note(["ctol"])) if "ctol" in options0 else result
        return _constrained(result, run, cons)

    fn.__name__ = fn.__qualname__ = adapter.name
    fn.__doc__ = (
        f"scipy.optimize.minimize(method={adapter.scipy_name!r}) on our exact derivatives "
        f"(:mod:`lienewton.solvers.plugins.scipy_methods`); options: {', '.join(valid)}."
    )
    return fn


def _constrained(result: Result, run: _Run, cons) -> Result:
    history = tuple(
        dataclasses.replace(rec, violation=v)
        for rec, v in zip(result.history, run.violations, strict=False)
    )
    k = run.kkt
    if k is None:
        return dataclasses.replace(result, history=history)
    return dataclasses.replace(
        result,
        history=history,
        constraint_violation=k.violation,
        multipliers=k.multipliers.copy(),
        multiplier_norm=float(np.abs(k.multipliers).max(initial=0.0)),
        complementarity=k.complementarity,
        worst_constraint="" if k.worst is None else str(cons.label(k.worst)),
    )


def _spec(name: str) -> MethodSpec:
    a = ADAPTERS[name]
    opts = a.options | ({"ctol"} if a.constraints else set())
    return MethodSpec(name, _method(a), options=opts, supports=a.supports, needs=a.needs,
                      check_options=_check(a))  # fmt: skip


TRUST_EXACT = _spec("scipy_trust_exact")
TRUST_KRYLOV = _spec("scipy_trust_krylov")
NEWTON_CG = _spec("scipy_newton_cg")
TRUST_CONSTR = _spec("scipy_trust_constr")
LBFGSB = _spec("scipy_lbfgsb")
