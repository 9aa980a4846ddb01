"""The `lienewton paper` command (registered with harness.cli.command).

``lienewton paper [--out DIR] [--force] [--quick] [--budget S]`` runs the paper's three case
studies (section VI: the two-link arm, the exactly actuated closed chain, the rower) with
every solver in :data:`solvers.METHODS`, each run with a wall-clock budget, validates the
best converged solution of each problem in MuJoCo, and writes a report folder
(:mod:`harness.reports`, default ``reports/paper``) whose ``summary.md`` ends with a
side-by-side comparison with the paper's iterations and times.

Every run may take up to :data:`MAX_ITER` iterations (the rower's BFGS needs about 350); the
wall-clock budget is the real cap. The finite-difference methods are the foil, not the
subject: they get at most :data:`FD_BUDGET` seconds each, so the whole job stays near two
minutes. A run that exhausts its budget shows ``budget_exhausted`` with its best J and the
time it was reached. A problem that cannot be built is listed with the error, never with
numbers. The closed chains are replayed with their loops as stiff equality constraints
(:mod:`harness.validate`).

``--quick`` (for tests) runs only the paper's three methods (steepest descent, modified
Newton, BFGS) with a 5 s budget each.

Exit codes: 0 when the job completed (unsupported problems included), 1 when a run or a
problem failed unexpectedly (the report is still written, the failure listed), 2 on a
usage error (e.g. the report folder exists and ``--force`` was not given).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import solvers
from harness import report
from harness.cli import UsageError, arg, command
from models import problem as problems
from models.errors import LieNewtonError, ProblemError

PAPER_PROBLEMS = ("two_link", "closed_chain", "rower")
DEFAULT_OUT = Path("reports") / "paper"
DEFAULT_BUDGET = 30.0  # s per run
QUICK_BUDGET = 5.0
QUICK_SOLVERS = ("steepest_descent", "newton", "bfgs")
TOL = 1e-2  # the paper's ‖g_k‖ < 10⁻²
MAX_ITER = 1000  # per run; the budget decides first for the slow methods
FD_BUDGET = 10.0  # s, cap per finite-difference run (fd_newton, fd_bfgs)
FD_METHODS = ("fd_newton", "fd_bfgs")

# The paper's numbers, section VI and Table I: problem -> solver -> (iterations, time s, outcome).
# "—" where the paper gives no figure. Its times are on a 392 MHz Pentium II.
PAPER = {
    "two_link": {
        "steepest_descent": ("229 (stopped)", "—", "forcefully terminated, J = 314.069"),
        "newton": ("13", "1.1", "converged, J = 314.069"),
        "bfgs": ("45 (stopped)", "1.27", "forcefully terminated, slow near the solution"),
    },
    "closed_chain": {
        "steepest_descent": ("200+", "58.184", "failed to converge (ill-conditioning)"),
        "newton": ("7", "6.94", "converged"),
        "bfgs": ("18", "4.086", "converged"),
    },
    "rower": {
        "newton": ("—", "> 54.43", "same optimum as BFGS, longer computation time"),
        "bfgs": ("38", "54.43", "converged"),
    },
}
PAPER_LABELS = {
    "steepest_descent": "Steepest descent",
    "newton": "Modified Newton",
    "bfgs": "BFGS quasi-Newton",
    "fd_newton": "Newton, finite-difference Hessian (not in the paper)",
    "fd_bfgs": "BFGS, finite-difference gradient (not in the paper)",
}


def _solve_problem(writer, name: str, names: list[str], budget: float, debug: bool) -> bool:
    """Run every solver on one problem and add it to the report; False on a real failure."""
    from harness import validate as validation

    try:
        problem = problems.load_problem(name)
    except LieNewtonError as e:
        if debug:
            raise
        writer.add_unsupported(name, str(e), names, status="error")
        return False
    try:
        obj = problems.build(problem)
    except ProblemError as e:
        if debug:
            raise
        writer.add_unsupported(name, str(e), names, status="error")
        return False
    runs, failures = [], []
    for solver in names:
        try:
            cap = min(budget, FD_BUDGET) if solver in FD_METHODS else budget
            runs.append((solver, solvers.minimize(obj, method=solver, tol=TOL,
                                                  max_iter=MAX_ITER, max_time=cap)))  # fmt: skip
        except Exception as e:  # one broken run must not lose the others
            if debug:
                raise
            failures.append((solver, f"{type(e).__name__}: {e}"))
    p = writer.add_problem(name, obj, runs)
    p.failures = failures
    best = p.shown()
    if best is None or not best[3]:
        p.validation_note = "no run converged; the best point shown is not validated"
    else:
        try:
            p.validation = validation.validate(obj, best[2])
        except ProblemError as e:  # e.g. the replay of closed chains
            p.validation_note = f"not yet supported: {e}"
    return not failures


def paper_comparison(writer) -> str:
    """The summary section comparing our runs with the paper's (Markdown)."""
    from harness import reports

    headers = ("Problem", "Algorithm", "Paper: iterations", "Paper: time (s)", "Paper: outcome",
               "Ours: iterations", "Ours: time (s)", "Ours: status", "Ours: J")  # fmt: skip
    rows = []
    for p in writer.problems:
        paper = PAPER.get(p.name, {})
        ours = dict(p.runs)
        failed = dict(p.failures)
        names = list(dict.fromkeys([*(n for n, _ in p.runs), *failed, *p.solvers, *paper]))
        for n in names:
            pi, pt, po = paper.get(n, ("—", "—", "not in the paper"))
            label = PAPER_LABELS.get(n, n)
            if not p.solved:
                what = "not yet supported" if p.status == reports.NOT_SUPPORTED else "error"
                rows.append((p.name, label, pi, pt, po, "—", "—", what, "—"))
            elif n in ours:
                r = ours[n]
                J = r.fun if r.success else r.best_fun
                jtext = f"{J:.10g}" if r.success else f"{J:.10g} (best)"
                rows.append((p.name, label, pi, pt, po, str(r.nit), f"{r.wall_time:.3f}",
                             r.status.name.lower(), jtext))  # fmt: skip
            elif n in failed:
                rows.append((p.name, label, pi, pt, po, "—", "—", "error", "—"))
            else:
                rows.append((p.name, label, pi, pt, po, "—", "—", "not run", "—"))
    out = [
        "## Comparison with the paper",
        "",
        "Paper: Lee et al. 2005, section VI (two-link, rower) and Table I (closed chain); its "
        "times were measured on a 392 MHz Pentium II. Its arm and human parameters are not all "
        "published, so its J (314.069 for the two-link arm) is not expected here; compare "
        "iteration counts and outcomes. Ours: wall time of each run on this machine, stopping "
        f"test ‖g‖ < {TOL:g}, budget per run as given below.",
        "",
        reports.markdown_table(headers, rows, "<<>><>><>"),
        "",
    ]
    for p in writer.problems:
        if not p.solved:
            out += [f"- **{p.name}**: {p.message}"]
    return "\n".join(out).rstrip() + "\n"


@command(
    "paper",
    "run the paper's case studies with every solver and write a report folder",
    arg("--out", type=Path, default=DEFAULT_OUT, metavar="DIR",
        help=f"report folder (default: {DEFAULT_OUT})"),
    arg("--force", action="store_true", help="overwrite an existing report folder"),
    arg("--quick", action="store_true",
        help=f"only {', '.join(QUICK_SOLVERS)}, {QUICK_BUDGET:g} s each (for tests)"),
    arg("--budget", type=float, metavar="S",
        help=f"wall-clock budget per run, s (default: {DEFAULT_BUDGET:g}, "
             f"{QUICK_BUDGET:g} with --quick)"),
)  # fmt: skip
def _paper(args: argparse.Namespace) -> int:
    from harness import reports

    budget = args.budget
    if budget is None:
        budget = QUICK_BUDGET if args.quick else DEFAULT_BUDGET
    if not (math.isfinite(budget) and budget > 0):
        raise UsageError(f"--budget: got {budget!r}, expected a time > 0 s")
    names = [n for n in (QUICK_SOLVERS if args.quick else solvers.METHODS) if n in solvers.METHODS]
    debug = bool(getattr(args, "debug", False))
    writer = reports.ReportWriter(
        args.out, force=args.force, title="lienewton paper: the case studies of Lee et al. 2005",
        tol=TOL,
    )  # fmt: skip
    start = time.perf_counter()
    ok = True
    for name in PAPER_PROBLEMS:
        ok &= _solve_problem(writer, name, names, budget, debug)
    solve_time = time.perf_counter() - start
    writer.add_section(paper_comparison(writer))
    writer.add_section(
        "## Settings\n\n"
        f"- solvers: {', '.join(names)}{' (--quick)' if args.quick else ''}\n"
        f"- budget per run: {budget:g} s ({FD_BUDGET:g} s at most for "
        f"{', '.join(FD_METHODS)}); at most {MAX_ITER} iterations; tol ‖g‖ < {TOL:g}\n"
        f"- solving and validation took {solve_time:.1f} s\n"
    )
    summary = writer.write()
    for p in writer.problems:
        print()
        if not p.solved:
            label = "not yet supported" if p.status == reports.NOT_SUPPORTED else "error"
            print(f"{p.name}: {label}: {p.message}")
            continue
        o = p.obj
        print(f"{p.name}: {len(o.joint_names)} joints, {o.spline.n_ctrl} control points, "
              f"degree {o.spline.degree}, {o.n} free parameters; tol {TOL:g}, "
              f"budget {budget:g} s per run")  # fmt: skip
        if p.runs:
            print(report.format_comparison(p.runs))
        for n, msg in p.failures:
            print(f"{n}: error: {msg}")
    print()
    print(f"total {time.perf_counter() - start:.1f} s")
    print(f"summary: {summary}")
    return 0 if ok else 1
