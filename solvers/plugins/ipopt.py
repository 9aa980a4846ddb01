"""``ipopt``: IPOPT (Wächter & Biegler 2006) through cyipopt, on our exact derivatives.

IPOPT gets, through cyipopt's problem interface (``objective``, ``gradient``,
``constraints``, ``jacobian``, ``hessianstructure``, ``hessian``, ``intermediate``):

* our J and exact ∇J, and our exact banded Hessian of the Lagrangian as a sparse lower
  triangle: σ∇²J + Σ λ_i ∇²c_i on the band |i − j| ≤ b (the objective's ``bandwidth``;
  the full lower triangle for a dense Hessian), in one ``lagrangian_hess`` pass when the
  objective offers it, else ``hess`` plus ``constraints.hessian``; likewise J with c at a
  point in one ``fun_and_values`` pass and ∇J with the Jacobian in one
  ``grad_and_jacobian`` pass (the same iterates as the separate passes, bit for bit:
  tests/test_solvers_plugins.py; measured on the 128-span cart-pole: docs/solvers.md);
* the box bounds as IPOPT's variable bounds, and for a constrained objective
  (:mod:`lienewton.solvers.constraints`) its rows lower ≤ c(x) ≤ upper as IPOPT's
  constraint bounds with the sparse Jacobian, each row's b + 1 entries in its window
  (the structure is fixed from the Jacobian at x0 and checked at every evaluation).

IPOPT's Lagrangian is f + λᵀg, which is our convention (λ ≥ 0 on an upper bound), so its
``mult_g`` are the result's ``multipliers`` as they come.

Stopping. Every iterate (IPOPT's ``intermediate`` callback, from iteration 1; iteration
0 is our x0, recorded before IPOPT starts, so that J(x0) is the same for every method) is
recorded by a :class:`~lienewton.solvers.tracker.Tracker`. The run ends at the first of:

* our test, as the built-in methods stop: ‖x − P(x − ∇J)‖₂ ≤ tol (× max(1, |J|) for
  ``criterion="relative"``); with constraints the KKT test of
  :mod:`lienewton.solvers.plugins.kkt` with IPOPT's current multipliers (stationarity of
  the Lagrangian ≤ tol, violation and complementarity ≤ ``ctol``). IPOPT is stopped
  from its callback and the status is ``CONVERGED``;
* IPOPT's own termination, with IPOPT's own tolerances (its ``tol`` on the scaled NLP
  error, given here as the option ``ipopt_tol`` because ``tol`` is ours; its
  ``dual_inf_tol``, ``acceptable_*``, ...): its return status is mapped by
  :data:`STATUS` and named in the result's ``detail``, and a ``CONVERGED`` result it ended
  says so in its ``message`` (``stopped_by``: "IPOPT's own convergence test (tol 1e-08,
  dual_inf_tol 1, constr_viol_tol 0.0001, compl_inf_tol 0.0001): IPOPT Solve_Succeeded:
  ...", the tolerances of the run, :data:`OWN_TESTS` at IPOPT's defaults), not "projected
  gradient norm below tolerance", which is ours;
* ``max_iter``, ``max_time`` (checked before every evaluation, as for the built-ins),
  or the callback.

Mapping of IPOPT's return status (what counts as converged):

* ``Solve_Succeeded`` → ``CONVERGED``: IPOPT's tolerances were met. They are not ours
  (IPOPT's error is scaled, and ∞-norms), so the harness judges the returned point by its
  own measure (docs/solvers.md, "One stopping measure"); an IPOPT claim above our
  tolerance is shown as such there.
* ``Solved_To_Acceptable_Level`` → ``LINE_SEARCH_FAILED``: IPOPT stopped because it made
  no more progress for ``acceptable_iter`` iterations at its looser ``acceptable_tol``;
  the requested tolerance was *not* reached, which is what our line-search failure also
  says (no measurable progress), so it never counts as converged.
* ``Infeasible_Problem_Detected`` → ``INFEASIBLE``; ``Restoration_Failed`` →
  ``INFEASIBLE`` when the point violates a row by more than ``ctol``, else
  ``LINE_SEARCH_FAILED``; ``Search_Direction_Becomes_Too_Small`` and
  ``Feasible_Point_Found`` (square problems only) → ``LINE_SEARCH_FAILED``;
  ``Maximum_Iterations_Exceeded`` → ``MAX_ITER``; ``Maximum_CpuTime_Exceeded``,
  ``Maximum_WallTime_Exceeded`` → ``BUDGET_EXHAUSTED``; ``Diverging_Iterates``,
  ``Invalid_Number_Detected`` → ``NON_FINITE``; ``Error_In_Step_Computation`` →
  ``INDEFINITE`` (the KKT matrix could not be factorised with inertia correction);
  ``User_Requested_Stop`` → the status our callback ended it with.
* Set-up errors (``Not_Enough_Degrees_Of_Freedom``, ``Invalid_Problem_Definition``,
  ``Invalid_Option``) and IPOPT's internal failures raise
  :class:`~lienewton.solvers.SolverError` with IPOPT's message.

Options: any IPOPT option by its name (``--option mu_strategy=adaptive``,
``[options.ipopt]``), except ``tol`` (ours; IPOPT's is ``ipopt_tol``) and ``max_iter``
(ours is passed on, at most 2³¹ − 1 to IPOPT), and except the options that make IPOPT
read or write a file (``output_file``, ``option_file_name``, ``hsllib``, ...). Each is
checked against the installed IPOPT's own option list, its type and range, before
anything is evaluated (:mod:`lienewton.solvers.plugins.ipopt_options`): a bad one is
refused with one line of ours and IPOPT prints nothing; an integer for a real option is
passed as a float (``ipopt_tol=1``). Defaults that differ from IPOPT's: ``print_level``
0 and ``sb`` "yes" (silent; IPOPT prints to the process's stdout, so a ``print_level``
above 0 shows IPOPT's own log there), ``option_file_name`` "" (no ``ipopt.opt`` of the
working directory is read), ``bound_relax_factor`` 0 (IPOPT
widens every bound by 1e-8 relative by default, which on the closed chain gave a J
2.7e-8 below the box's optimum: :mod:`lienewton.harness.bench.casadi_peer`), and with
constraints ``constr_viol_tol`` = ``ctol`` (default 1e-6, in each row's units, as for
the augmented Lagrangian). ``max_iter`` defaults to 3000, IPOPT's own.

Evaluations: IPOPT asks for f, ∇f and ∇²L at each iterate in separate calls; they are
answered from one evaluation where possible (:class:`PointCache`: without constraints
``gradient`` evaluates our Hessian, which IPOPT asks for next), and nfev/ngev/nhev
count our objective's calls. A non-finite f or c (a closed chain whose loops do not
close) is reported to IPOPT as an evaluation error, on which it shortens the step.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any, TextIO

import numpy as np
import scipy.sparse

try:
    import cyipopt
except ImportError as err:  # the `ipopt` extra; the registry lists the entry with this reason
    raise ImportError(
        "the 'ipopt' method needs cyipopt: pip install 'lienewton[ipopt]' (the "
        f"cyipopt-wheels distribution, IPOPT with MUMPS) ({err})"
    ) from err

from lienewton.solvers import MethodSpec, Result, SolverError, Status, Tracker
from lienewton.solvers.constraints import (
    Constraints,
    RowSides,
    check_jacobian,
    constraints_of,
    row_extents,
)
from lienewton.solvers.options_check import Real, shown
from lienewton.solvers.plugins.evaluations import PointCache, lower_structure, lower_values
from lienewton.solvers.plugins.ipopt_options import INT_MAX, checked
from lienewton.solvers.plugins.kkt import DEFAULT_CTOL, KKT, kkt, kkt_converged
from lienewton.solvers.result import unused_note, with_notes

NAME = "ipopt"
MAX_ITER = 3000  # IPOPT's own default
# The smallest positive normal float: the tolerance of a Tracker that only books a
# constrained run (its own test knows nothing of feasibility; ours is kkt_converged).
BOOKING_TOL = np.finfo(float).tiny
# option_file_name "": IPOPT would otherwise read ./ipopt.opt, options nobody gave here.
DEFAULTS: dict[str, Any] = {"print_level": 0, "sb": "yes", "bound_relax_factor": 0.0,
                            "option_file_name": ""}  # fmt: skip
# IPOPT's own convergence test (its documented defaults, IPOPT 3.14 options reference):
# the scaled NLP error below ``tol`` and the unscaled dual infeasibility, constraint
# violation and complementarity below these; named in a CONVERGED result it ended.
OWN_TESTS: dict[str, float] = {"tol": 1e-8, "dual_inf_tol": 1.0, "constr_viol_tol": 1e-4,
                               "compl_inf_tol": 1e-4}  # fmt: skip

# IPOPT's ApplicationReturnStatus: number -> (name, our status or None for an error).
STATUS: dict[int, tuple[str, Status | None]] = {
    0: ("Solve_Succeeded", Status.CONVERGED),
    1: ("Solved_To_Acceptable_Level", Status.LINE_SEARCH_FAILED),
    2: ("Infeasible_Problem_Detected", Status.INFEASIBLE),
    3: ("Search_Direction_Becomes_Too_Small", Status.LINE_SEARCH_FAILED),
    4: ("Diverging_Iterates", Status.NON_FINITE),
    5: ("User_Requested_Stop", Status.CALLBACK_STOP),
    6: ("Feasible_Point_Found", Status.LINE_SEARCH_FAILED),
    -1: ("Maximum_Iterations_Exceeded", Status.MAX_ITER),
    -2: ("Restoration_Failed", Status.INFEASIBLE),
    -3: ("Error_In_Step_Computation", Status.INDEFINITE),
    -4: ("Maximum_CpuTime_Exceeded", Status.BUDGET_EXHAUSTED),
    -5: ("Maximum_WallTime_Exceeded", Status.BUDGET_EXHAUSTED),
    -10: ("Not_Enough_Degrees_Of_Freedom", None),
    -11: ("Invalid_Problem_Definition", None),
    -12: ("Invalid_Option", None),
    -13: ("Invalid_Number_Detected", Status.NON_FINITE),
    -100: ("Unrecoverable_Exception", None),
    -101: ("NonIpopt_Exception_Thrown", None),
    -102: ("Insufficient_Memory", None),
    -199: ("Internal_Error", None),
}


class _Jacobian:
    """Constraint values and the Jacobian in IPOPT's fixed sparse structure.

    Each row's entries lie in a window of b + 1 consecutive columns (the constraint
    spec); the window is fixed from the Jacobian at x0, so that IPOPT's structure is.
    Without a bandwidth the structure is the dense (m, N) one.
    """

    def __init__(self, cons: Constraints, x0: np.ndarray, n: int, bandwidth: int | None):
        self.cons = cons
        self.m = int(cons.m)
        self.n = n
        c, Jc = cons.jacobian(x0)
        Jc = check_jacobian(c, Jc, self.m, n, bandwidth, cons.label)
        if bandwidth is None:
            self.width = n
            self.start = np.zeros(self.m, dtype=np.int64)
        else:
            self.width = max(0, min(int(bandwidth), n - 1)) + 1
            first, _ = row_extents(Jc)
            self.start = np.minimum(first, n - self.width)
        self.rows = np.repeat(np.arange(self.m), self.width)
        self.cols = (self.start[:, None] + np.arange(self.width)).ravel()

    def values(self, Jc: scipy.sparse.sparray | scipy.sparse.spmatrix) -> np.ndarray:
        """Jc's entries in the structure, shape (m·(b + 1),).

        Raises:
            SolverError: an entry outside its row's window.
        """
        Jc = scipy.sparse.csr_array(Jc)
        counts = np.diff(Jc.indptr)
        row = np.repeat(np.arange(self.m), counts)
        offset = Jc.indices - self.start[row]
        bad = np.flatnonzero((offset < 0) | (offset >= self.width))
        if bad.size:
            i = int(row[bad[0]])
            raise SolverError(
                f"constraint row {i} ({self.cons.label(i)}) has an entry in column "
                f"{Jc.indices[bad[0]]}, outside its window {self.start[i]}.."
                f"{self.start[i] + self.width - 1} fixed at x0"
            )
        W = np.zeros((self.m, self.width))
        np.add.at(W, (row, offset), Jc.data)
        return W.ravel()


@dataclasses.dataclass
class _Last:
    """The last recorded iterate: x, J, ∇J, the KKT measures (constrained), the status our
    test or limits ended the run with (None while IPOPT goes on)."""

    x: np.ndarray
    f: float
    g: np.ndarray
    kkt: KKT | None = None
    stop: Status | None = None


class _Problem(cyipopt.Problem):
    """cyipopt's problem interface over our objective (module docstring)."""

    def __init__(self, tracker: Tracker, cache: PointCache, cons: Constraints | None,
                 sides: RowSides | None, jac: _Jacobian | None, ctol: float,
                 violations: list[float | None]) -> None:  # fmt: skip
        problem = tracker.problem
        self.tracker = tracker
        self.cache = cache
        self.cons = cons
        self.sides = sides
        self.jac = jac
        self.ctol = ctol
        self.violations = violations
        self.n = int(problem.n)
        self.bandwidth = problem.bandwidth
        self.fast = cons is not None and hasattr(problem, "lagrangian_hess")
        # J with c, and ∇J with Jc, each in one pass where the objective offers it
        self.fused_values = cons is not None and hasattr(problem, "fun_and_values")
        self.fused_first = cons is not None and hasattr(problem, "grad_and_jacobian")
        self.c_cache: dict[bytes, tuple[np.ndarray, Any]] = {}
        self.last = _Last(tracker.x0, math.nan, np.zeros(self.n))
        m = 0 if cons is None else int(cons.m)
        super().__init__(
            n=self.n,
            m=m,
            lb=tracker.box.lower,
            ub=tracker.box.upper,
            cl=None if cons is None else np.asarray(cons.lower, dtype=float),
            cu=None if cons is None else np.asarray(cons.upper, dtype=float),
        )

    # Evaluations (a non-finite value is an evaluation error: IPOPT shortens the step).

    def objective(self, x: np.ndarray) -> float:
        self._fused_pass(x, first_order=False)
        f = self.cache.fun(x)
        if not math.isfinite(f):
            raise cyipopt.CyIpoptEvaluationError()
        return f

    def gradient(self, x: np.ndarray) -> np.ndarray:
        # Unconstrained, IPOPT asks for the Hessian at this point next: evaluate it now.
        self._fused_pass(x, first_order=True)
        f, g = self.cache.grad(x) if self.cons is not None else self.cache.hess(x)[:2]
        if not (math.isfinite(f) and np.isfinite(g).all()):
            raise cyipopt.CyIpoptEvaluationError()
        return g

    def _fused_pass(self, x: np.ndarray, first_order: bool) -> bool:
        """Where the objective offers it and the point cache lacks J at x (∇J for
        ``first_order``): J with c (∇J with Jc) in one pass, into the point cache and
        ``c_cache``. True if it ran."""
        what = "g" if first_order else "f"
        if not (self.fused_first if first_order else self.fused_values) or \
                self.cache.knows(x, what):  # fmt: skip
            return False
        key = np.ascontiguousarray(x, dtype=float).tobytes()
        if first_order:
            f, g, c, Jc = self.tracker.grad_and_jacobian(np.array(x, dtype=float))
            self.cache.put(x, f, g)
            self.c_cache = {key: (c, Jc)}
        else:
            f, c = self.tracker.fun_and_values(np.array(x, dtype=float))
            self.cache.put(x, f)
            if key not in self.c_cache:
                self.c_cache = {key: (c, None)}
        return True

    def _c(self, x: np.ndarray, jacobian: bool) -> tuple[np.ndarray, Any]:
        key = np.ascontiguousarray(x, dtype=float).tobytes()
        got = self.c_cache.get(key)
        if got is None or (jacobian and got[1] is None):
            if self._fused_pass(x, first_order=jacobian):
                return self.c_cache[key]
            self.tracker.check_time()
            assert self.cons is not None
            if jacobian:
                got = self.cons.jacobian(np.array(x, dtype=float))
            else:
                got = (self.cons.values(np.array(x, dtype=float)), None)
            self.c_cache = {key: (np.asarray(got[0], dtype=float), got[1])}
            got = self.c_cache[key]
        return got

    def constraints(self, x: np.ndarray) -> np.ndarray:
        c = self._c(x, jacobian=False)[0]
        if not np.isfinite(c).all():
            raise cyipopt.CyIpoptEvaluationError()
        return c

    def jacobianstructure(self) -> tuple[np.ndarray, np.ndarray]:
        if self.jac is None:  # cyipopt asks even without constraints
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        return self.jac.rows, self.jac.cols

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        if self.jac is None:
            return np.zeros(0)
        return self.jac.values(self._c(x, jacobian=True)[1])

    def hessianstructure(self) -> tuple[np.ndarray, np.ndarray]:
        return lower_structure(self.n, self.bandwidth)

    def hessian(self, x: np.ndarray, lagrange: np.ndarray, obj_factor: float) -> np.ndarray:
        if self.cons is None:
            H = self.cache.hess(x)[2]
            return obj_factor * lower_values(H, self.n, self.bandwidth)
        lam = np.asarray(lagrange, dtype=float)
        if self.fast:  # one kernel pass: σ∇²J + Σ λ_i ∇²c_i
            self.tracker.check_time()
            self.tracker.nhev += 1
            _, _, c, Jc, H = self.tracker.problem.lagrangian_hess(
                np.array(x, dtype=float), lam, obj_factor
            )
            key = np.ascontiguousarray(x, dtype=float).tobytes()
            self.c_cache = {key: (np.asarray(c, dtype=float), Jc)}
            return lower_values(H, self.n, self.bandwidth)
        HJ = self.cache.hess(x)[2]
        self.tracker.check_time()
        Hc = self.cons.hessian(np.array(x, dtype=float), lam)
        return obj_factor * lower_values(HJ, self.n, self.bandwidth) + lower_values(
            Hc, self.n, self.bandwidth
        )

    # Book-keeping: one record per IPOPT iteration.

    def intermediate(self, alg_mod, iter_count, obj_value, inf_pr, inf_du, mu, d_norm,
                     regularization_size, alpha_du, alpha_pr, ls_trials) -> bool:  # fmt: skip
        if iter_count == 0:  # IPOPT's start (x0 pushed inside the box): x0 is recorded
            self.tracker.check_time()
            return True
        iterate = self.get_current_iterate(scaled=False)
        if not iterate:  # not available (IPOPT's restoration phase): nothing to record
            self.tracker.check_time()
            return True
        x = np.array(iterate["x"], dtype=float)
        lam = None if self.cons is None else np.array(iterate["mult_g"], dtype=float)
        return self.record(x, lam) is None

    def record(self, x: np.ndarray, lam: np.ndarray | None) -> Status | None:
        """Record x (with IPOPT's multipliers λ when constrained); the status that ends the
        run, or None."""
        self._fused_pass(x, first_order=True)  # x0: c and Jc with ∇J
        f, g = self.cache.grad(x)
        step = float(np.linalg.norm(x - self.last.x)) if self.tracker.history else 0.0
        if self.cons is None:
            status = self.tracker.record(x, f, g, step)
            self.last = _Last(x, f, g, None, status)
            return status
        assert self.sides is not None and lam is not None
        c, Jc = self._c(x, jacobian=True)
        k = kkt(self.tracker.box, x, g, c, scipy.sparse.csr_array(Jc), lam, self.sides)
        status = self.tracker.record(x, f, k.lagrangian_grad, step)
        self.violations.append(k.violation)
        if status is None and kkt_converged(k, f, self.tracker.tol_kkt, self.tracker.relative,
                                            self.ctol):  # fmt: skip
            status = Status.CONVERGED
        self.last = _Last(x, f, g, k, status)
        return status


class _KKTTracker(Tracker):
    """A Tracker that only books a constrained run: its projected-gradient test is off
    (tolerance :data:`BOOKING_TOL`), and ``tol_kkt`` is the run's real tolerance, which
    the KKT test (with feasibility) applies."""

    def __init__(self, problem, x0, *, tol: float, **kwargs) -> None:
        super().__init__(problem, x0, tol=BOOKING_TOL, **kwargs)
        self.tol_kkt = float(tol)


def _add_options(nlp: _Problem, options: dict[str, Any]) -> None:
    for key, value in options.items():
        if isinstance(value, bool):
            value = "yes" if value else "no"
        try:
            nlp.add_option(key, value)
        except (TypeError, OverflowError):
            raise SolverError(
                f"IPOPT refused option {key}={value!r}: unknown name or invalid value "
                "(see IPOPT's options reference)"
            ) from None


def ipopt(
    problem,
    x0: np.ndarray | None = None,
    *,
    tol: float = 1e-2,
    max_iter: int | None = MAX_ITER,
    criterion: str = "absolute",
    max_time: float | None = None,
    callback: Callable | None = None,
    output: TextIO | None = None,
    **options: Any,
) -> Result:
    """IPOPT on our exact gradient and banded Hessian (module docstring).

    Args:
        problem: The objective, optionally with ``constraints``.
        x0: Start, shape (N,); None for ``problem.x0``. Projected into the box.
        tol: Our stopping test (module docstring).
        max_iter: Iteration limit (also IPOPT's ``max_iter``); None for 3000.
        criterion: "absolute" or "relative".
        max_time: Wall-clock budget, s.
        callback: ``callback(record, x)`` after each iterate; True stops the run.
        output: Text stream for the per-iteration lines.
        **options: IPOPT options by name; ``ipopt_tol`` for IPOPT's ``tol``; ``ctol`` the
            feasibility tolerance per row (1e-6).

    Returns:
        The :class:`~lienewton.solvers.Result`; with constraints ``multipliers`` are
        IPOPT's ``mult_g``.

    Raises:
        SolverError: an option IPOPT refuses, a Jacobian outside its structure, or an
            IPOPT set-up or internal error.
    """
    ctol_given = "ctol" in options
    options, ctol = _options(options)
    # as given: the Tracker refuses 2.5 or "3" as the built-ins do (no int())
    iters = MAX_ITER if max_iter is None else max_iter
    cons = constraints_of(problem)
    kw = dict(method=NAME, tol=tol, max_iter=iters, criterion=criterion, max_time=max_time,
              callback=callback, output=output)  # fmt: skip
    tracker = Tracker(problem, x0, **kw) if cons is None else _KKTTracker(problem, x0, **kw)
    cache = PointCache(tracker)
    sides = None if cons is None else RowSides.of(cons)
    jac = None
    if cons is not None:
        jac = _Jacobian(cons, tracker.x0, int(problem.n), problem.bandwidth)
    violations: list[float | None] = []
    nlp = _Problem(tracker, cache, cons, sides, jac, ctol, violations)
    settings = {**DEFAULTS, "max_iter": min(iters, INT_MAX)}  # ours counts beyond C's int
    if cons is not None:
        settings["constr_viol_tol"] = ctol
    settings.update(options)
    _add_options(nlp, settings)

    own = own_test_text(settings)

    def loop() -> Result:
        x0 = tracker.x0
        lam0 = None if cons is None else np.zeros(int(cons.m))
        status = nlp.record(x0, lam0)
        if status is None:
            x, info = nlp.solve(x0)
            status = nlp.last.stop
            detail, by = "", ""
            if status is None:  # IPOPT ended by its own tests
                status, detail = _ipopt_status(info, nlp, ctol)
                by = own if status is Status.CONVERGED else ""
                x = np.array(x, dtype=float)
                if not np.array_equal(x, nlp.last.x):  # a last point it did not report
                    lam = None if cons is None else np.array(info["mult_g"], dtype=float)
                    mine = nlp.record(x, lam)
                    if mine in (Status.CONVERGED, Status.NON_FINITE):
                        status, detail, by = mine, "", ""  # our test decided there
            return _finish(tracker, nlp, status, detail, by)
        return _finish(tracker, nlp, status, "")

    result = tracker.run(loop)  # a budget spent inside IPOPT ends it here
    if cons is None:  # ctol given: checked, unused, and said so
        return with_notes(result, unused_note(["ctol"])) if ctol_given else result
    return _constrained(result, nlp, cons)


def _ipopt_status(info: dict, nlp: _Problem, ctol: float) -> tuple[Status, str]:
    code = int(info["status"])
    msg = info["status_msg"]
    msg = msg.decode(errors="replace") if isinstance(msg, bytes) else str(msg)
    name, status = STATUS.get(code, (f"status {code}", None))
    if status is None:
        raise SolverError(f"IPOPT: {name}: {msg}")
    if name == "Restoration_Failed":
        k = nlp.last.kkt
        if k is None or (math.isfinite(k.violation) and k.violation <= ctol):
            status = Status.LINE_SEARCH_FAILED
    return status, f"IPOPT {name}: {msg}"


def own_test_text(settings: dict[str, Any]) -> str:
    """``IPOPT's own convergence test (tol 1e-08, dual_inf_tol 1, ...)``: the test a
    ``Solve_Succeeded`` met, with the tolerances of this run (:data:`OWN_TESTS` updated by
    the options given; ``tol`` is IPOPT's, given as ``ipopt_tol``)."""
    tols = {k: settings.get(k, v) for k, v in OWN_TESTS.items()}
    text = ", ".join(f"{k} {float(v):g}" for k, v in tols.items())
    return f"IPOPT's own convergence test ({text})"


def _finish(tracker: Tracker, nlp: _Problem, status: Status, detail: str,
            stopped_by: str = "") -> Result:  # fmt: skip
    last = nlp.last
    g = last.g if last.kkt is None else last.kkt.lagrangian_grad
    result = tracker.finish(last.x, last.f, g, status)
    if detail or stopped_by:
        return dataclasses.replace(result, detail=detail, stopped_by=stopped_by)
    return result


def _constrained(result: Result, nlp: _Problem, cons: Constraints) -> Result:
    """The constrained fields of the result, from the last recorded iterate, and each
    history record's violation."""
    k = nlp.last.kkt
    history = tuple(
        dataclasses.replace(rec, violation=v) if v is not None else rec
        for rec, v in zip(result.history, nlp.violations, strict=False)
    )
    if k is None:
        return dataclasses.replace(result, history=history)
    worst = "" if k.worst is None else str(cons.label(k.worst))
    return dataclasses.replace(
        result,
        history=history,
        constraint_violation=k.violation,
        multipliers=k.multipliers.copy(),
        multiplier_norm=float(np.abs(k.multipliers).max(initial=0.0)),
        complementarity=k.complementarity,
        worst_constraint=worst,
    )


def _options(options: Mapping[str, Any]) -> tuple[dict[str, Any], float]:
    """IPOPT's options under IPOPT's names (``ipopt_tol`` as ``tol``) and our ``ctol``,
    checked before anything is evaluated: ``ctol`` by its rule, the rest against the
    installed IPOPT's options, so that IPOPT never prints its own refusal
    (solvers/plugins/ipopt_options.py)."""
    options = dict(options)
    ctol = options.pop("ctol", DEFAULT_CTOL)
    if not Real(0).check(ctol):  # the type before ">" (options_check's rule)
        raise SolverError(f"method 'ipopt': ctol must be a positive finite real number, got "
                          f"{shown(ctol)}")  # fmt: skip
    if "ipopt_tol" in options:
        options["tol"] = options.pop("ipopt_tol")
    return checked(options, {"tol": "ipopt_tol"}), float(ctol)


def check_ipopt_options(options: Mapping[str, Any]) -> None:
    """``MethodSpec.check_options``: what :func:`ipopt` refuses before it runs."""
    _options(options)


SPEC = MethodSpec(
    NAME,
    ipopt,
    options=None,  # any IPOPT option, passed through (module docstring)
    supports={"bounds", "constraints", "banded_hessian", "dense_hessian", "gradient"},
    needs={"fun", "grad", "hess"},
    check_options=check_ipopt_options,
)
