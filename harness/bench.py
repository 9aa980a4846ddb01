"""`lienewton bench`: our solvers and derivative core against their peers, side by side.

Every comparison is a ratio of two medians measured in this one process, one after the
other, because these machines are noisy.  Our code runs single-threaded (numba and BLAS
at one thread) unless a row says otherwise, like the peers.  Sections (``SECTIONS``):

* ``casadi``: the same B-spline transcription in CasADi SX solved by IPOPT with the
  exact Hessian (:mod:`harness.casadi_peer`), on the two-link and the closed chain;
  set-up (graph and solver; ours: loading the problem and building the objective) apart
  from the solve, iterations, the cost both reach, and one gradient-plus-Hessian
  evaluation.  With a C compiler, also with CasADi's generated code (of the mapped
  form, :func:`harness.casadi_peer.build_nlp`).
* ``pinocchio``: ``computeRNEADerivatives`` looped per sample from Python against our
  first derivatives and second-order contraction (τ, ∂τ/∂x and Σλ∂²τ/∂x²), serial chains.
* ``finite_differences``: ``fd_newton`` (the Hessian from central differences of the
  analytic gradient, dense and grouped), ``fd_newton_f`` (function values only) and
  ``fd_bfgs`` against their analytic twins, and scipy's L-BFGS-B with its finite-difference
  gradient and the same control-point bounds against our fastest solver, on every case
  study.  Runs that exhaust their budget give a lower bound on the ratio ("≥").  Where
  Curtis–Powell–Reid grouping pays (64 and 128 control points per joint), one Hessian
  approximation dense and grouped against the analytic ∇²J, and the two ``fd_newton``
  solves against ``newton``.
* ``threads``: one gradient-plus-Hessian evaluation with the kernels on one thread and on
  every core, first on an idle machine, then with one busy-loop process per core started
  by the bench for that measurement (and stopped after it).
* ``scaling_control_points``: time per Newton iteration (a Newton solve of a fixed
  number of iterations, divided by it) against the number of parameters, with the
  fitted log–log slope.
* ``scaling_bodies``: J, (J, ∇J) and (J, ∇J, ∇²J) evaluations against the number of
  bodies of a serial chain, with slopes.
* ``memory``: the peak resident memory of a rower solve, in a child process.

Our set-up is measured with the compiled kernels already loaded (numba's on-disk cache;
a cold first call in a fresh environment compiles them once, about a minute per kernel).
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SECTIONS = (
    "casadi",
    "pinocchio",
    "finite_differences",
    "scaling_control_points",
    "scaling_bodies",
    "memory",
    "threads",
)
COLUMNS = (
    "section", "case", "method", "quantity", "x", "seconds", "repeats", "iterations",
    "cost", "status", "baseline", "ratio", "bound", "target", "met", "note",
)  # fmt: skip


@dataclass(frozen=True)
class Settings:
    """What one bench run measures; :data:`FULL` and :data:`QUICK` (``--quick``, for CI).

    Attributes:
        casadi_cases: problems solved by CasADi + IPOPT.
        codegen: also CasADi with generated C code of the mapped per-node form (needs a
            compiler; set-up includes the compile: about 1 s for the two-link, 40 s for
            the closed chain).
        pin_dofs, pin_samples: chain sizes and samples per call of the Pinocchio loop.
        fd_cases: problems of the finite-difference comparison.
        fd_budget: wall-clock cap of one finite-difference run, s.
        cpr_cases, cpr_control_points: problems and control points per joint where
            Curtis–Powell–Reid grouping is measured against the dense FD Hessian.
        thread_cases: problems of the thread comparison.
        cp_cases, control_points: problems and control points per joint of the
            control-point scaling.
        bodies: chain sizes of the body scaling.
        memory_control_points: control points per joint of the rower's memory run.
        repeats: timed repetitions of a cheap measurement (median taken).
        min_time: seconds of alternating rounds per paired comparison (Pinocchio, and
            the evaluation cost against CasADi); see :func:`paired_medians`.
    """

    casadi_cases: tuple[str, ...] = ("two_link", "closed_chain")
    codegen: tuple[str, ...] = ("two_link", "closed_chain")
    pin_dofs: tuple[int, ...] = (2, 7, 12, 30)
    pin_samples: int = 256
    fd_cases: tuple[str, ...] = ("two_link", "closed_chain", "rower")
    fd_budget: float = 60.0
    cpr_cases: tuple[str, ...] = ("two_link", "rower")
    cpr_control_points: tuple[int, ...] = (64, 128)
    thread_cases: tuple[str, ...] = ("rower",)
    cp_cases: tuple[str, ...] = ("two_link", "rower")
    control_points: tuple[int, ...] = (8, 16, 32, 64, 128)
    bodies: tuple[int, ...] = (2, 4, 8, 16, 30)
    memory_control_points: int = 128
    repeats: int = 15
    min_time: float = 3.0


FULL = Settings()
QUICK = Settings(
    casadi_cases=("two_link",),
    codegen=(),
    pin_dofs=(2, 7),
    pin_samples=64,
    fd_cases=("two_link",),
    fd_budget=10.0,
    cpr_cases=("two_link",),
    cpr_control_points=(16,),
    thread_cases=("two_link",),
    cp_cases=("two_link",),
    control_points=(8, 16, 32),
    bodies=(2, 4, 8),
    memory_control_points=16,
    repeats=3,
    min_time=0.2,
)
NEWTON_STEPS = 5  # iterations of the timed Newton solves of the scaling curves


@dataclass
class Row:
    section: str
    case: str
    method: str
    quantity: str
    seconds: float = math.nan
    x: float = math.nan
    repeats: int = 0
    iterations: int | None = None
    cost: float = math.nan
    status: str = ""
    baseline: str = ""
    ratio: float = math.nan
    bound: str = ""  # "≥" a lower bound (the measured side was capped), "≤" an upper bound
    target: str = ""
    met: bool | None = None
    note: str = ""

    def judge(self, target: str) -> Row:
        """Set ``target`` ("<= 0.5" or ">= 10") and whether the ratio meets it."""
        op, value = target.split()
        self.target = target
        if math.isfinite(self.ratio):
            v = float(value)
            self.met = self.ratio <= v if op == "<=" else self.ratio >= v
        return self


@dataclass
class Bench:
    rows: list[Row] = field(default_factory=list)
    progress: Callable[[str], None] = print

    def add(self, row: Row) -> Row:
        self.rows.append(row)
        return row


def median_time(fn: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls, after ``warmup`` calls, s."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def paired_medians(fns, min_rounds: int = 10, max_rounds: int = 500, min_time: float = 2.0):
    """Medians of several callables timed in alternation, one call of each per round, s.

    Alternating puts every callable through the same machine state (a noisy VM speeds up
    under sustained load: 30 cold repetitions measured 2× slower than 300 warm ones, for
    both sides), so their ratio is fair.  Rounds go on until ``min_time`` has passed and
    ``min_rounds`` are done, at most ``max_rounds``.  Returns (medians, rounds).
    """
    for fn in fns:
        fn()
    times: list[list[float]] = [[] for _ in fns]
    t_start = time.perf_counter()
    rounds = 0
    while rounds < max_rounds and (rounds < min_rounds or time.perf_counter() - t_start < min_time):
        for fn, ts in zip(fns, times, strict=True):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        rounds += 1
    return [float(np.median(ts)) for ts in times], rounds


def loglog_slope(x, y) -> float:
    """Least-squares slope of log y against log x."""
    return float(np.polyfit(np.log(np.asarray(x, float)), np.log(np.asarray(y, float)), 1)[0])


def machine() -> dict[str, str]:
    """nproc, CPU model and the versions that the timings depend on."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info = {"nproc": str(os.cpu_count()), "cpu": cpu, "python": platform.python_version()}
    for mod in ("numpy", "scipy", "numba", "mujoco", "casadi", "pinocchio"):
        try:
            info[mod] = __import__(mod).__version__
        except ImportError:
            info[mod] = "not installed"
    info["c compiler"] = c_compiler() or "none"
    return info


def c_compiler() -> str | None:
    """The C compiler CasADi's code generation would call, or None."""
    return shutil.which("cc") or shutil.which("gcc")


def pinocchio_derivatives(pm, pd, q, qd, qdd) -> np.ndarray:
    """Pinocchio's computeRNEADerivatives called per sample from Python, copying dtau_dq,
    dtau_dv and M out: what a Python user of Pinocchio gets.  (T, n) arrays → (T, 3, n, n).
    """
    import pinocchio as pin

    T, n = q.shape
    out = np.empty((T, 3, n, n))
    for t in range(T):
        pin.computeRNEADerivatives(pm, pd, q[t], qd[t], qdd[t])
        out[t, 0], out[t, 1], out[t, 2] = pd.dtau_dq, pd.dtau_dv, pd.M
    return out


def _build(name: str, threads: int = 1, **changes):
    """A bundled problem's objective (``changes`` replace problem fields), on ``threads``."""
    from models.problem import build, load_problem

    problem = load_problem(name)
    return build(problem.replace(**changes) if changes else problem, threads=threads)


def _solve(obj, method: str, **kw):
    import solvers

    return solvers.minimize(obj, method=method, tol=1e-2, **kw)


# -- CasADi + IPOPT -------------------------------------------------------------------


def bench_casadi(bench: Bench, s: Settings) -> None:
    try:
        import casadi  # noqa: F401
    except ImportError:  # the other sections still run
        bench.add(Row("casadi", "-", "casadi ipopt", "solve",
                      note="casadi not installed (pip install 'lienewton[bench]')"))  # fmt: skip
        return
    for name in s.casadi_cases:
        _casadi_case(bench, s, name)


def _casadi_case(bench: Bench, s: Settings, name: str) -> None:
    from harness import casadi_peer

    bench.progress(f"casadi: {name}")
    t_setup = median_time(lambda n=name: _build(n), max(1, s.repeats // 3), warmup=1)
    obj = _build(name)
    ours = {}
    for method in ("newton", "bfgs"):
        res = _solve(obj, method)
        reps = s.repeats if res.wall_time < 0.05 else max(1, s.repeats // 5)
        ours[method] = (median_time(lambda m=method: _solve(obj, m), reps), res, reps)
    best = min((m for m in ours if ours[m][1].success), key=lambda m: ours[m][0])
    t_solve, res, reps = ours[best]
    add = bench.add
    add(Row("casadi", name, f"ours {best}", "setup", t_setup, repeats=s.repeats // 3,
            note="load the TOML and MJCF, build the objective"))  # fmt: skip
    for m, (t, r, k) in ours.items():
        add(Row("casadi", name, f"ours {m}", "solve", t, repeats=k, iterations=r.nit,
                cost=r.fun, status=r.status.name.lower()))  # fmt: skip
    add(Row("casadi", name, f"ours {best}", "end_to_end", t_setup + t_solve))
    variants = [("sx", False)] + ([("codegen", True)] if name in s.codegen else [])
    for label, cg in variants:
        if cg and c_compiler() is None:
            add(Row("casadi", name, "casadi codegen", "setup", note="no C compiler"))
            continue
        bench.progress(f"casadi: {name} ({label})")
        peer = casadi_peer.solve(obj, codegen=cg)
        # the solves alone, ours and IPOPT's from the same start, in alternation
        (t_solve, t_peer_solve), n_solves = paired_medians(
            [functools.partial(_solve, obj, best), functools.partial(casadi_peer.solve_only, peer)],
            min_rounds=3, max_rounds=200, min_time=s.min_time,
        )  # fmt: skip
        meth = f"casadi ipopt {label}"
        add(Row("casadi", name, f"ours {best}", f"solve (paired with {meth})", t_solve,
                repeats=n_solves))  # fmt: skip
        rel = abs(res.fun - peer.cost) / abs(peer.cost)
        note = (
            f"{peer.n_variables} variables, {peer.n_constraints} constraints; "
            f"|J_ours − J_ipopt|/J_ipopt = {rel:.2e}"
        )
        add(Row("casadi", name, meth, "setup", peer.setup_s, repeats=1))
        add(Row("casadi", name, meth, "solve", t_peer_solve, repeats=n_solves,
                iterations=peer.iterations, cost=peer.cost, status=peer.status,
                note=note))  # fmt: skip
        # ours and theirs in alternation (paired_medians), at each one's own optimum
        (t_eval, peer_eval), eval_reps = paired_medians(
            [functools.partial(obj.hess, res.x), peer.evaluate], min_time=s.min_time
        )
        add(Row("casadi", name, meth, "eval_grad_hess", peer_eval, repeats=eval_reps,
                note="nlp_grad_f, nlp_jac_g, nlp_hess_l"))  # fmt: skip
        add(Row("casadi", name, "ours", f"eval_grad_hess (paired with {meth})", t_eval,
                repeats=eval_reps, note="obj.hess: J, ∇J and the banded ∇²J"))  # fmt: skip
        add(
            Row(
                "casadi",
                name,
                f"ours {best} / {meth}",
                "same_cost",
                ratio=rel,
                note="relative difference of the optimal costs",
            )
        ).judge("<= 1e-6")
        targets = {"end_to_end": "<= 0.5", "solve": "<= 1", "eval_grad_hess": "<= 1"}
        pairs = {
            "end_to_end": (t_setup + t_solve, peer.setup_s + t_peer_solve),
            "solve": (t_solve, t_peer_solve),
            "eval_grad_hess": (t_eval, peer_eval),
        }
        for q, (a, b) in pairs.items():
            row = add(Row("casadi", name, f"ours {best} / {meth}", f"ratio {q}",
                          ratio=a / b, baseline=meth))  # fmt: skip
            if label == "sx":
                row.judge(targets[q])


# -- Pinocchio ------------------------------------------------------------------------


def bench_pinocchio(bench: Bench, s: Settings) -> None:
    try:
        import pinocchio as pin
    except ImportError:
        bench.add(Row("pinocchio", "-", "pinocchio", "first_derivatives",
                      note="pinocchio not installed (pip install pin)"))  # fmt: skip
        return
    for n in s.pin_dofs:
        _pinocchio_case(bench, s, n, pin)


def _pinocchio_case(bench: Bench, s: Settings, n: int, pin) -> None:
    import tempfile

    import dynamics
    import models
    from models.chains import chain_xml

    T = s.pin_samples
    bench.progress(f"pinocchio: {n} DOF")
    xml = chain_xml(n, passive=False)  # Pinocchio's RNEA has no damping or springs
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"chain{n}.xml"
        path.write_text(xml)
        pm = pin.buildModelFromMJCF(str(path))
    pd = pm.createData()
    model = models.load_mjcf(xml)
    rng = np.random.default_rng(0)
    q, qd, qdd, lam = (rng.uniform(-1, 1, (T, n)) for _ in range(4))

    pin_loop = functools.partial(pinocchio_derivatives, pm, pd, q, qd, qdd)
    # the two engines time the same quantity
    M = dynamics.inverse_dynamics_derivatives(model, q, qd, qdd, threads=1)[3]
    err = np.abs(pin_loop()[:, 2] - M).max() / np.abs(M).max()
    case = f"chain{n}"
    (t_pin, t_first, t_second), reps = paired_medians(
        [
            pin_loop,
            lambda: dynamics.inverse_dynamics_derivatives(model, q, qd, qdd, threads=1),
            lambda: dynamics.inverse_dynamics_second_order(model, q, qd, qdd, lam, threads=1),
        ],
        min_time=s.min_time,
    )
    note = f"T = {T}; max |M_pin − M_ours|/|M| = {err:.1e}"
    bench.add(Row("pinocchio", case, "pinocchio loop", "first_derivatives", t_pin, x=n,
                  repeats=reps, note=note))  # fmt: skip
    bench.add(Row("pinocchio", case, "ours", "first_derivatives", t_first, x=n,
                  repeats=reps))  # fmt: skip
    bench.add(Row("pinocchio", case, "ours", "second_order", t_second, x=n, repeats=reps,
                  note="τ, ∂τ/∂x and Σλ∂²τ/∂x² in one call"))  # fmt: skip
    r1 = bench.add(Row("pinocchio", case, "ours / pinocchio loop", "ratio first_derivatives",
                       x=n, ratio=t_first / t_pin, baseline="pinocchio loop"))  # fmt: skip
    r2 = bench.add(Row("pinocchio", case, "ours / pinocchio loop", "ratio second_order",
                       x=n, ratio=t_second / t_pin, baseline="pinocchio loop"))  # fmt: skip
    if n == 7:
        r1.judge("<= 1")
        r2.judge("<= 2")


# -- finite differences -----------------------------------------------------------------


SCIPY_FOIL = "scipy L-BFGS-B (FD gradient)"


def bound_violation(obj, x: np.ndarray) -> float:
    """The largest distance of ``x`` outside ``obj``'s box bounds (0 when inside)."""
    lo = np.full(obj.n, -np.inf) if obj.lower is None else np.asarray(obj.lower, float)
    hi = np.full(obj.n, np.inf) if obj.upper is None else np.asarray(obj.upper, float)
    return float(max(0.0, np.max(lo - x), np.max(x - hi)))


def scipy_bounds(obj):
    """``obj``'s box bounds as :class:`scipy.optimize.Bounds` (±inf where it has none)."""
    import scipy.optimize

    lo = np.full(obj.n, -np.inf) if obj.lower is None else obj.lower
    hi = np.full(obj.n, np.inf) if obj.upper is None else obj.upper
    return scipy.optimize.Bounds(lo, hi)


def _scipy_lbfgsb(obj, budget: float):
    """scipy's L-BFGS-B with its own finite-difference gradient and our control-point bounds,
    stopped by the budget.  (Plain BFGS ignores the bounds: on the closed chain it reached a
    lower J outside them, so its time was that of another problem.)"""
    import scipy.optimize

    t0 = time.perf_counter()

    def stop(intermediate_result):  # scipy ≥ 1.11: StopIteration ends the run
        if time.perf_counter() - t0 > budget:
            raise StopIteration

    res = scipy.optimize.minimize(
        obj.fun, obj.x0, method="L-BFGS-B", bounds=scipy_bounds(obj),
        callback=stop, options=dict(gtol=1e-2, maxiter=15000),
    )  # fmt: skip
    wall = time.perf_counter() - t0
    status = "converged" if res.success else ("budget_exhausted" if wall > budget else "failed")
    return wall, int(res.nit), float(res.fun), status, bound_violation(obj, res.x)


def bench_finite_differences(bench: Bench, s: Settings) -> None:
    for name in s.fd_cases:
        _fd_case(bench, s, name)
    for name in s.cpr_cases:
        for m in s.cpr_control_points:
            _cpr_case(bench, s, name, m)


FD_RUNS = (
    ("newton", "newton", {}),
    ("bfgs", "bfgs", {}),
    ("fd_newton dense", "fd_newton", {"hessian": "dense"}),
    ("fd_newton grouped", "fd_newton", {"hessian": "grouped"}),
    ("fd_newton_f", "fd_newton_f", {}),
    ("fd_bfgs", "fd_bfgs", {}),
)


def _timed_solves(bench: Bench, s: Settings, obj, case: str, runs) -> dict[str, tuple]:
    """Solve ``obj`` with each (label, method, options) of ``runs``; the cheap analytic ones
    as a median of several, the others once with the FD budget.  label → (s, nit, J,
    status, repeats, bound violation)."""
    out = {}
    for label, method, opts in runs:
        bench.progress(f"finite differences: {case} {label}")
        fd = method.startswith("fd_")
        # the paper's rower BFGS needs about 350 iterations: no solver stops at its default 200
        kw = dict(max_time=s.fd_budget, max_iter=1000) if fd else dict(max_iter=1000)
        res = _solve(obj, method, **kw, **opts)
        reps = 1
        if not fd and res.wall_time < 0.5:  # cheap: a median of several
            reps = s.repeats
            t = median_time(functools.partial(_solve, obj, method, **kw, **opts), reps, warmup=0)
        else:
            t = res.wall_time
        out[label] = (t, res.nit, res.fun, res.status.name.lower(), reps,
                      bound_violation(obj, res.x))  # fmt: skip
    return out


def _ratio_rows(bench: Bench, s: Settings, case: str, runs: dict, pairs, x=math.nan) -> None:
    """One "ratio solve" row per (slow, fast, target) of ``pairs``; "≥" when slow was capped."""
    for slow, fast, target in pairs:
        ts, _, Js, st, _, _ = runs[slow]
        tf, _, Jf, stf, _, _ = runs[fast]
        capped = st == "budget_exhausted"  # then the ratio is a lower bound
        rel = abs(Js - Jf) / abs(Jf)
        ended = f"{slow} ended {st}" + (f" at the {s.fd_budget:g} s budget" if capped else "")
        note = ("" if st == "converged" else ended + "; ") + f"|ΔJ|/J = {rel:.1e}"
        ratio, bound = ts / tf, "≥" if capped else ""
        if stf == "budget_exhausted":  # a capped baseline: an upper bound, or none if both are
            note = f"{fast} ended at the {s.fd_budget:g} s budget; " + note
            ratio, bound = (math.nan, "") if capped else (ratio, "≤")
        row = bench.add(Row(
            "finite_differences", case, f"{slow} / {fast}", "ratio solve", x=x,
            ratio=ratio, baseline=fast, bound=bound, note=note,
        ))  # fmt: skip
        if target:
            row.judge(target)


def _add_solve_rows(bench: Bench, case: str, runs: dict, x=math.nan, note: str = "") -> None:
    for label, (t, nit, J, status, reps, viol) in runs.items():
        out = f"outside the bounds by {viol:.2g}" if viol > 1e-9 else ""
        bench.add(Row("finite_differences", case, label, "solve", t, x=x, repeats=reps,
                      iterations=nit, cost=J, status=status,
                      note="; ".join(n for n in (note, out) if n)))  # fmt: skip


def _fd_case(bench: Bench, s: Settings, name: str) -> None:
    # issue 13's targets against the fair foils: newton ≥ 5× faster than fd_newton (Hessian by
    # differences of the analytic gradient) and ≥ 20× faster than fd_newton_f on the rower
    targets = {("rower", "fd_newton dense"): ">= 5", ("rower", "fd_newton_f"): ">= 20"}
    obj = _build(name)
    runs = _timed_solves(bench, s, obj, name, FD_RUNS)
    bench.progress(f"finite differences: {name} {SCIPY_FOIL}")
    t, nit, J, status, viol = _scipy_lbfgsb(obj, s.fd_budget)
    runs[SCIPY_FOIL] = (t, nit, J, status, 1, viol)
    _add_solve_rows(bench, name, runs)
    best = min(("newton", "bfgs"), key=lambda m: runs[m][0])
    _ratio_rows(bench, s, name, runs, (
        ("fd_newton dense", "newton", targets.get((name, "fd_newton dense"))),
        ("fd_newton grouped", "newton", None),
        ("fd_newton_f", "newton", targets.get((name, "fd_newton_f"))),
        ("fd_bfgs", "bfgs", None),
        (SCIPY_FOIL, best, None),
    ))  # fmt: skip


def _cpr_case(bench: Bench, s: Settings, name: str, m: int) -> None:
    """Curtis–Powell–Reid grouping where it pays: N large against the bandwidth b, so that
    2(2b + 1) gradient calls per Hessian replace 2N.  One Hessian approximation (dense,
    grouped) against the analytic ∇²J at x0, then the solves."""
    import solvers

    case = f"{name} m={m}"
    bench.progress(f"finite differences: {case} Hessian approximations")
    obj = _build(name, control_points=m)
    x = obj.x0

    def grad(z):
        return obj.grad(z)[1]

    def dense():
        return solvers.fd_hessian(grad, x)

    def grouped():
        return solvers.fd_hessian(grad, x, obj.bandwidth)

    def as_array(H):
        return H.to_dense() if hasattr(H, "to_dense") else np.asarray(H)

    t_grad = median_time(functools.partial(grad, x), 3)
    # the rower at 128 control points per joint: 2N = 1240 gradient calls of 0.2 s each
    # would take minutes per dense approximation; beyond the budget it is not timed
    dense_fits = 2 * obj.n * t_grad <= s.fd_budget
    approximations = [("ours hess", functools.partial(obj.hess, x)), ("fd_newton grouped", grouped)]
    if dense_fits:
        approximations.insert(1, ("fd_newton dense", dense))
    times = {}
    for label, fn in approximations:
        t0 = time.perf_counter()
        H = fn()
        first = time.perf_counter() - t0
        reps = s.repeats if first < 0.2 else (max(1, s.repeats // 5) if first < 2 else 0)
        times[label] = (median_time(fn, reps, warmup=0) if reps else first, max(reps, 1))
        if label == "fd_newton grouped":
            H_grouped = as_array(H)
    if dense_fits:
        H_dense = as_array(dense())
        err = np.abs(H_grouped - H_dense).max() / np.abs(H_dense).max()
        diff = f"max |H_grouped − H_dense| / max |H_dense| = {err:.1e}"
    else:
        diff = "dense not timed"
        bench.add(Row("finite_differences", case, "fd_newton dense", "hessian_approximation",
                      x=obj.n, note=f"not timed: {2 * obj.n} gradient calls of {t_grad:.3g} s "
                      f"exceed the {s.fd_budget:g} s budget"))  # fmt: skip
    calls = {"ours hess": "", "fd_newton dense": f"{2 * obj.n} gradient calls",
             "fd_newton grouped": f"{2 * min(2 * obj.bandwidth + 1, obj.n)} gradient calls "
             f"(b = {obj.bandwidth}); {diff}"}  # fmt: skip
    for label, (t, reps) in times.items():
        bench.add(Row("finite_differences", case, label, "hessian_approximation", t, x=obj.n,
                      repeats=reps, note=calls[label]))  # fmt: skip
    for slow, fast in (("fd_newton grouped", "fd_newton dense"), ("fd_newton dense", "ours hess"),
                       ("fd_newton grouped", "ours hess")):  # fmt: skip
        if slow not in times or fast not in times:
            continue
        bench.add(Row("finite_differences", case, f"{slow} / {fast}",
                      "ratio hessian_approximation", x=obj.n,
                      ratio=times[slow][0] / times[fast][0], baseline=fast))  # fmt: skip
    wanted = ("newton", "fd_newton dense", "fd_newton grouped")
    runs = _timed_solves(bench, s, obj, case, [r for r in FD_RUNS if r[0] in wanted])
    _add_solve_rows(bench, case, runs, x=obj.n, note=f"{m} control points per joint")
    _ratio_rows(bench, s, case, runs, (
        ("fd_newton grouped", "fd_newton dense", None),
        # issue 13: newton ≥ 10× faster than fd_newton at 64 control points per joint
        ("fd_newton dense", "newton", ">= 10" if m == 64 else None),
        ("fd_newton grouped", "newton", None),
    ), x=obj.n)  # fmt: skip


# -- scaling ----------------------------------------------------------------------------


def _newton_iteration_time(obj, repeats: int) -> float:
    """Wall time of NEWTON_STEPS Newton iterations from x0, divided by them (median)."""
    import solvers

    def run():
        return solvers.minimize(obj, method="newton", tol=1e-300, max_iter=NEWTON_STEPS)

    res = run()
    steps = max(1, res.nit)
    return median_time(run, repeats, warmup=0) / steps


def bench_scaling_control_points(bench: Bench, s: Settings) -> None:
    for name in s.cp_cases:
        xs, ts = [], []
        for m in s.control_points:
            bench.progress(f"scaling: {name} with {m} control points per joint")
            obj = _build(name, control_points=m)
            reps = max(1, s.repeats // (1 if m <= 32 else 3))
            t = _newton_iteration_time(obj, reps)
            xs.append(obj.n)
            ts.append(t)
            bench.add(Row("scaling_control_points", name, "ours newton", "per_iteration", t,
                          x=obj.n, repeats=reps, note=f"{m} control points per joint"))  # fmt: skip
        slope = loglog_slope(xs, ts)
        note = "time per iteration against parameters N"
        row = bench.add(Row("scaling_control_points", name, "ours newton", "loglog_slope",
                            ratio=slope, note=note))  # fmt: skip
        row.judge("<= 1.1")


def chain_objective(n: int, control_points: int = 9):
    """A serial chain of n bodies (models.chains) moving every joint 0 → 0.5 rad in 1 s."""
    import models
    from dynamics.bspline import ClampedBSpline, gauss_legendre
    from dynamics.objective import TorqueCost, TrajectoryObjective, TreeTorques
    from models.chains import chain_xml

    model = models.load_mjcf(chain_xml(n))
    spline = ClampedBSpline.uniform(control_points, 3, 1.0)
    cost = TorqueCost(np.ones(n), np.full(n, np.inf))
    return TrajectoryObjective(TreeTorques(model, threads=1), spline, gauss_legendre(spline, 10),
                               np.zeros(n), np.full(n, 0.5), cost)  # fmt: skip


def bench_scaling_bodies(bench: Bench, s: Settings) -> None:
    series = {"value": [], "gradient": [], "hessian": []}
    for n in s.bodies:
        bench.progress(f"scaling: chain of {n} bodies")
        obj = chain_objective(n)
        x = obj.x0
        for q, fn in (("value", obj.fun), ("gradient", obj.grad), ("hessian", obj.hess)):
            t = median_time(functools.partial(fn, x), s.repeats * 2)
            series[q].append(t)
            bench.add(Row("scaling_bodies", f"chain{n}", "ours", q, t, x=n,
                          repeats=s.repeats * 2))  # fmt: skip
    for q, ts in series.items():
        note = "time against bodies" + (
            "; ∇²J = Gauss–Newton term + contracted second-order term" if q == "hessian" else ""
        )
        row = bench.add(Row("scaling_bodies", "chain", "ours", f"loglog_slope {q}",
                            ratio=loglog_slope(s.bodies, ts), note=note))  # fmt: skip
        if q == "hessian":
            row.judge("<= 2")


# -- memory -----------------------------------------------------------------------------

# VmHWM (the peak RSS of this process's address space) rather than ru_maxrss: Linux carries
# ru_maxrss over from the parent through fork and exec, so a child of a large bench process
# reported the parent's 863 MiB right after its imports.
_MEMORY_SCRIPT = """
import json, sys, time


def hwm_kib():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1])


from models.problem import build, load_problem
import solvers
base = hwm_kib()
obj = build(load_problem("rower").replace(control_points=int(sys.argv[1])), threads=1)
t0 = time.perf_counter()
res = solvers.minimize(obj, method="newton", tol=1e-2, max_time=float(sys.argv[2]))
print(json.dumps(dict(base_kib=base, peak_kib=hwm_kib(), n=obj.n, nit=res.nit,
                      status=res.status.name.lower(), fun=res.fun,
                      wall=time.perf_counter() - t0)))
"""


def bench_memory(bench: Bench, s: Settings) -> None:
    m = s.memory_control_points
    bench.progress(f"memory: rower with {m} control points per joint")
    root = Path(__file__).resolve().parent.parent
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    env["PYTHONPATH"] = str(root) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT, str(m), "600"], env=env,
                         capture_output=True, text=True, check=False)  # fmt: skip
    if out.returncode != 0:
        bench.add(Row("memory", "rower", "ours newton", "peak_rss", note=out.stderr[-300:]))
        return
    r = json.loads(out.stdout.strip().splitlines()[-1])
    bench.add(Row("memory", "rower", "ours newton", "peak_rss_mib", x=r["n"],
                  ratio=r["peak_kib"] / 1024, seconds=r["wall"], iterations=r["nit"],
                  cost=r["fun"], status=r["status"],
                  note=f"{m} control points per joint; after imports "
                  f"{r['base_kib'] / 1024:.0f} MiB (VmHWM)"))  # fmt: skip


# -- threads ----------------------------------------------------------------------------

_BUSY_LOOP = "while True:\n    pass\n"


@contextlib.contextmanager
def busy_loops(count: int):
    """``count`` busy-loop child processes for the duration of the block, then stopped (each
    by its own handle: nothing else is touched)."""
    procs = [subprocess.Popen([sys.executable, "-c", _BUSY_LOOP]) for _ in range(count)]
    try:
        time.sleep(0.3)  # let them start spinning before the timing begins
        yield procs
    finally:
        for proc in procs:
            proc.kill()
        for proc in procs:
            proc.wait()


def bench_threads(bench: Bench, s: Settings) -> None:
    for name in s.thread_cases:
        _threads_case(bench, s, name)


def _threads_case(bench: Bench, s: Settings, name: str) -> None:
    """obj.hess at x0 with the kernels on one thread and on every core, timed in alternation,
    idle and then under one busy loop per core (a loaded machine, where threads compete)."""
    cores = os.cpu_count() or 1
    objs = {1: _build(name, threads=1), cores: _build(name, threads=cores)}
    x = objs[1].x0
    fns = [functools.partial(objs[k].hess, x) for k in objs]
    for load in ("idle", "loaded"):
        bench.progress(f"threads: {name} {load}")
        if load == "idle":
            medians, reps = paired_medians(fns, min_time=s.min_time)
        else:
            with busy_loops(cores):
                medians, reps = paired_medians(fns, min_time=s.min_time)
        note = f"{cores} busy-loop processes" if load == "loaded" else "no other load"
        for k, t in zip(objs, medians, strict=True):
            bench.add(Row("threads", name, f"ours threads={k}", f"eval_grad_hess {load}", t,
                          x=k, repeats=reps, note=note))  # fmt: skip
        if len(objs) > 1:
            bench.add(Row("threads", name, f"ours threads={cores} / threads=1",
                          f"ratio eval_grad_hess {load}", x=cores, ratio=medians[1] / medians[0],
                          baseline="ours threads=1", note=note))  # fmt: skip
    if len(objs) == 1:
        bench.add(Row("threads", name, "ours threads=1", "eval_grad_hess",
                      note="one core: no threaded kernels to compare"))  # fmt: skip


RUNNERS = {
    "casadi": bench_casadi,
    "pinocchio": bench_pinocchio,
    "finite_differences": bench_finite_differences,
    "scaling_control_points": bench_scaling_control_points,
    "scaling_bodies": bench_scaling_bodies,
    "memory": bench_memory,
    "threads": bench_threads,
}


def run(settings: Settings, sections=SECTIONS, progress=print) -> Bench:
    """Run the chosen sections; every row of every section in one :class:`Bench`."""
    bench = Bench(progress=progress)
    for sec in sections:
        RUNNERS[sec](bench, settings)
    return bench
