"""The `lienewton report` command and the pipeline it shares with `lienewton paper`.

``lienewton report PROBLEM... [--solvers A,B,...] [--out DIR] [--force] [--budget S] [--quick]
[--progress] [--starts K] [--seed S] [--criterion relative|absolute] [--tol X]`` solves each
problem (a bundled name or a TOML file)
with each solver from :data:`DEFAULT_STARTS` starting points (``--starts``; the multi-start
of :mod:`lienewton.harness.multistart`, keeping each solver's best converged run), each run
with a wall-clock budget, validates the best converged solution of each problem in MuJoCo
(:mod:`lienewton.harness.validation.validate`) and writes a report folder
(:mod:`lienewton.harness.report.folder`: ``summary.md``
with the Table-I style tables and the validation figures and verdict, ``results.csv``,
``iterations.csv``, convergence / torque / snapshot plots, ``recording.rrd``). On stdout it
prints, per problem, the same table as ``compare`` and the validation verdict, then the path
of ``summary.md``.  When a solver's starts reach more than one distinct minimum, stdout and
``summary.md`` say so, with the spread of J; ``summary.md`` lists the minima.  When the
shown solution swings a joint beyond its start–end interval by more than 90° (0.1 m on a
slide), stdout and ``summary.md`` say so, naming the joint, the excursion and the time
(:mod:`lienewton.harness.swing`, the same lines as ``solve``), and so they do when it
leaves a closed chain's soft range (:mod:`lienewton.harness.soft_ranges`), and both carry
the build's notes on it (``note: ...``: what a mode leaves out, why ``infeasible`` may
concern the fixed split of redundant actuators).

Stopping test: per problem, by :func:`lienewton.harness.tolerance.default_tolerance` (the
rule of ``solve``): the paper's absolute ‖pg‖ ≤ 1e-2 for the bundled paper problems, the
relative ‖pg‖ ≤ 1e-6·max(1, |J|) for any other problem file; ``--criterion`` and ``--tol``
override it for every problem (a criterion alone takes its own default tol).  Each
problem's line on stdout and its section of ``summary.md`` state the test it ran with, and
its harness stationarity measure uses the same one.

Defaults: solvers :data:`DEFAULT_SOLVERS` (modified Newton and BFGS, the paper's two working
methods; ``--solvers all`` runs every one), folder ``reports/<first problem's name>``, budget
:data:`DEFAULT_BUDGET` s per run (:data:`QUICK_BUDGET` s with ``--quick``); the
foils get less (:data:`FOIL_BUDGETS`): the finite-difference methods at most
:data:`FD_BUDGET` s each, steepest descent at most :data:`SD_BUDGET` s. Every run may take up to
:data:`MAX_ITER` iterations; the budget is the real cap. A run that exhausts it shows
``budget_exhausted`` with its best J. A problem that cannot be loaded or built is listed
with its error, never with numbers.

Progress: a tqdm bar on stderr, one tick per solver run, labelled ``problem/solver``. It is
shown when stderr is a terminal, and always with ``--progress`` (e.g. for a log file); stdout
never carries it (:func:`lienewton.harness.output.progress_bar`).

``lienewton paper`` (:mod:`lienewton.harness.cli.paper`) is this pipeline on the paper's
three problems
with every solver, plus its comparison section: both go through :func:`run_report`.

Exit codes: 0 when every problem was solved by every solver (converged or not), 1 when a
problem could not be loaded or built or a run raised (the report is still written, the
failure listed), 2 on a usage error (e.g. the report folder exists and ``--force`` was not
given).
"""

from __future__ import annotations

import argparse
import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness import output as report
from lienewton.harness import tolerance
from lienewton.harness.cli.common import (
    UsageError,
    arg,
    check_once,
    check_starts,
    command,
    plan_warnings,
    split_names,
    unknown_solver_error,
)
from lienewton.harness.cli.options import OPTION_ARG, options_note, parse_options
from lienewton.models import problem as problems
from lienewton.models.errors import LieNewtonError, ProblemError

DEFAULT_SOLVERS = ("newton", "bfgs")
DEFAULT_STARTS = 4  # `report` runs each solver from 4 starts (``paper``: 1, the paper's guess)
REPORTS_DIR = Path("reports")
DEFAULT_BUDGET = 30.0  # s per run
QUICK_BUDGET = 5.0
TOL = 1e-2  # the paper's ‖g_k‖ < 10⁻²: the writer's fallback (each problem has its own test)
MAX_ITER = 1000  # per run; the budget decides first for the slow methods
# The foils' caps per run, s (the budget applies when it is lower).  They are budget-limited
# by design and reported as such: the finite-difference runs converge on the two-link and the
# closed chain well within FD_BUDGET (0.1–3.9 s measured) and stop at it on the rower; steepest
# descent never converges on the bundled problems, and stops at MAX_ITER (the two-link in
# 0.3 s, the closed chain in 3–5 s) or at SD_BUDGET (the rower: its 1000 iterations took
# 8.5–17 s with the machine loaded).  Neither cap touches Newton or BFGS.
FD_BUDGET = 10.0  # s, cap per finite-difference run (fd_newton, fd_newton_f, fd_bfgs)
FD_METHODS = ("fd_newton", "fd_newton_f", "fd_bfgs")
SD_BUDGET = 5.0  # s, cap per steepest-descent run
FOIL_BUDGETS = {"steepest_descent": SD_BUDGET, **dict.fromkeys(FD_METHODS, FD_BUDGET)}


def check_budget(budget: float | None, quick: bool) -> float:
    """The budget per run: ``budget`` if given (> 0, finite), else the default."""
    if budget is None:
        return QUICK_BUDGET if quick else DEFAULT_BUDGET
    if not (math.isfinite(budget) and budget > 0):
        raise UsageError(f"--budget: got {budget!r}, expected a time > 0 s")
    return budget


def parse_solvers(text: str) -> list[str]:
    """``--solvers``: comma-separated names, or ``all`` for every solver."""
    if text.strip() == "all":
        return list(solvers.METHODS)
    names = split_names("--solvers", text)
    if not names:
        raise UsageError(f"--solvers: no solver given; valid solvers: {', '.join(solvers.METHODS)}")
    for name in names:
        if name not in solvers.METHODS:
            raise unknown_solver_error(name, ", or all")
    check_once(names)
    return names


def _safe_name(text: str) -> str:
    """A report name usable in file names (``convergence_<name>.png``) and entity paths."""
    return re.sub(r"[^\w.-]+", "_", text).strip("._") or "problem"


def _report_name(writer, given: str, problem=None) -> str:
    """The problem's own name (else the file stem), made unique within the report."""
    if problem is not None:
        base = problem.name
    else:
        base = Path(given).stem if Path(given).suffix == ".toml" else given
    base = _safe_name(base)
    taken = {p.name for p in writer.problems}
    name, k = base, 2
    while name in taken:  # two files with one problem name: keep both, apart
        name, k = f"{base}_{k}", k + 1
    return name


def solve_problem(
    writer, given: str, names: Sequence[str], budget: float, debug: bool, bar=None,
    starts: int = 1, seed: int = 0, found: dict | None = None,
    options: dict | None = None, skip_unable: bool = False,
    criterion: str | None = None, tol: float | None = None,
) -> bool:
    """Run every solver on one problem and add it to the report; False on a real failure.

    Args:
        writer: the :class:`lienewton.harness.report.folder.ReportWriter`.
        given: a bundled problem name or a TOML path, as on the command line.
        names: the solvers, in order.
        budget: wall-clock budget per run, s (the foils: at most FOIL_BUDGETS[solver]).
        debug: re-raise instead of recording failures (``--debug``).
        bar: a progress bar ticked once per solver run (skipped runs included), or None.
        starts, seed: with ``starts`` > 1 each solver runs from that many starting points
            (:func:`lienewton.harness.multistart.multistart`, budget per start) and the
            report shows its kept run; the minima go into the problem's notes.
        found: filled with ``{problem: {solver: MultiStart}}`` for ``starts`` > 1.
        options: ``{solver: {option: value}}`` (``--option``), passed to each run.
        skip_unable: leave out, with a note, a solver that cannot take the problem
            (``--solvers all``) instead of recording its refusal as a failure.
        criterion, tol: the stopping test (``--criterion``, ``--tol``); None: the
            problem's default (:func:`lienewton.harness.tolerance.default_tolerance`).
    """
    from lienewton.harness.validation import validate as validation

    tick = bar.update if bar is not None else (lambda n=1: None)
    problem = None
    try:
        problem = problems.load_problem(given)
        built = build(problem)  # ModelError for a model lienewton cannot use
        criterion, tol = tolerance.default_tolerance(problem, criterion, tol)
    except LieNewtonError as e:
        if debug:
            raise
        writer.add_unsupported(_report_name(writer, given, problem), str(e), names, status="error")
        tick(len(names))
        return False
    name = _report_name(writer, given, problem)
    runs, failures, unable = [], [], []
    for solver in names:
        if bar is not None:
            bar.set_description_str(f"{name}/{solver}")
        opts = (options or {}).get(solver) or None
        if skip_unable:
            try:
                solvers.check_supports(solver, built.objective)
            except solvers.SolverError as e:
                unable.append(f"- **{solver}** not run: {e}")
                tick(1)
                continue
        try:
            cap = min(budget, FOIL_BUDGETS.get(solver, budget))
            if starts > 1:
                from lienewton.harness import multistart

                ms = multistart.multistart(built, solver, starts, seed, tol=tol,
                                           criterion=criterion, max_iter=MAX_ITER,
                                           max_time=cap, options=opts)  # fmt: skip
                if found is not None:
                    found.setdefault(name, {})[solver] = ms
                runs.append((solver, ms.result))
            else:
                r = solvers.minimize(built.objective, method=solver, tol=tol,
                                     criterion=criterion, max_iter=MAX_ITER, max_time=cap,
                                     options=opts)  # fmt: skip
                runs.append((solver, r))
        except Exception as e:  # one broken run must not lose the others
            if debug:
                raise
            failures.append((solver, f"{type(e).__name__}: {e}"))
        finally:
            tick(1)
    from lienewton.harness.validation.stationarity import ctol_of

    ctols = {s: ctol_of(o) for s, o in (options or {}).items() if o and "ctol" in o}
    p = writer.add_problem(name, built, runs, failures=failures, tol=tol, criterion=criterion,
                           ctols=ctols)  # fmt: skip
    p.notes.extend(starts_markdown((found or {}).get(name, {})))
    p.notes.extend(unable + ([""] if unable else []))
    best = p.shown()
    swung = [] if best is None else [f"- **Warning:** {line}" for line in shown_warnings(p)]
    swung += [f"- **Note:** {line}" for line in plan_notes(p)]
    p.notes.extend(swung + ([""] if swung else []))
    if best is None or not best[3]:
        p.validation_note = "no run converged; the best point shown is not validated"
    else:
        try:
            p.validation = validation.validate(built, best[2])
        except ProblemError as e:  # e.g. a model the replay cannot handle yet
            p.validation_note = f"not yet supported: {e}"
    return not failures


def shown_warnings(p) -> list[str]:
    """The shown solution's warnings, as ``solve`` prints them (:func:`plan_warnings`)."""
    shown = p.shown()
    if shown is None or not p.solved:
        return []
    return plan_warnings(p.built, shown[2])


def plan_notes(p) -> list[str]:
    """The build's notes on the shown run, as ``solve`` prints them
    (:meth:`lienewton.dynamics.build.BuiltProblem.notes_after`: what the problem's modes
    leave out, and why an ``infeasible`` end may not mean that no plan exists)."""
    shown = p.shown()
    if shown is None or p.built is None:
        return []
    return list(p.built.notes_after(shown[1]))


def starts_markdown(found) -> list[str]:
    """``summary.md`` lines of one problem's multi-starts (``{solver: MultiStart}``)."""
    from lienewton.harness.report.tables import markdown_table

    out = []
    for solver, ms in found.items():
        warning = ms.warning()
        head = (f"**Starts ({solver}):** {len(ms.runs)} (seed {ms.seed}; the problem's guess, "
                "a minimum-jerk guess and seeded bumps of both: `lienewton.harness.multistart`)"
                f", {ms.minima_text}, kept start {ms.kept}.")  # fmt: skip
        if warning is not None:
            head += f" **Warning: {warning}.**"
        rows = [(f"start {r.start.index}", r.start.label, f"{r.result.fun:.10g}",
                 str(r.result.nit), r.result.status.name.lower(),
                 "-" if r.minimum is None else str(r.minimum + 1)) for r in ms.runs]  # fmt: skip
        out += [head, "", markdown_table(("Start", "Guess", "Final J", "Iterations", "Status",
                                          "Minimum"), rows, "<<>><>"), ""]  # fmt: skip
    return out


def starts_lines(found) -> list[str]:
    """stdout lines of one problem's multi-starts: a summary per solver, then any warning."""
    out = []
    for solver, ms in found.items():
        lo, hi = ms.spread
        span = "" if not ms.minima else f", J {lo:.10g}" + (f" to {hi:.10g}" if ms.disagree
                                                          else "")  # fmt: skip
        out.append(f"starts ({solver}): {len(ms.runs)}, {ms.minima_text}{span}; "
                   f"kept start {ms.kept}")  # fmt: skip
        if ms.warning() is not None:
            out.append(f"warning ({solver}): {ms.warning()}")
    return out


def verdict_line(p) -> str:
    """One stdout line: the validation verdict of a problem's shown solution.

    ``lienewton.harness.validation.validate.Validation.lines()`` ends with its verdict line
    when the Validation
    has a ``verdict``; an older Validation without one is said to have none.
    """
    shown = p.shown()
    solver = shown[0] if shown else "-"
    if p.validation is None:
        return f"validation ({solver}): not validated: {p.validation_note or 'no solution'}"
    if getattr(p.validation, "verdict", None) is None:
        return f"validation ({solver}): no verdict (figures in summary.md)"
    return f"validation ({solver}): {p.validation.lines()[-1]}"


@dataclass
class ReportOutcome:
    """What :func:`run_report` did: the writer, ``summary.md``, success, times (s)."""

    writer: object
    summary: Path
    ok: bool
    solve_time: float
    start: float
    starts: dict | None = None  # {problem: {solver: MultiStart}} when starts > 1


def run_report(
    given: Sequence[str],
    names: Sequence[str],
    *,
    out: Path,
    force: bool,
    title: str,
    budget: float,
    debug: bool = False,
    progress: bool | None = None,
    sections: Callable[[object, float], Sequence[str]] = lambda writer, solve_time: (),
    starts: int = 1,
    seed: int = 0,
    options: dict | None = None,
    skip_unable: bool = False,
    criterion: str | None = None,
    tol: float | None = None,
) -> ReportOutcome:
    """Solve every problem with every solver, validate, write the folder, print the summary.

    Args:
        given: problem names or TOML paths.
        names: solver names (already checked).
        out, force, title: the report folder, overwrite it, ``summary.md``'s heading.
        budget: per run, s.
        debug: re-raise failures.
        progress: the stderr bar: None when stderr is a terminal, True always, False never.
        sections: ``(writer, solve_time) -> Markdown sections`` appended to ``summary.md``
            after the problems (``paper`` adds its comparison and settings).
        starts, seed: starting points per solver and their seed (1: the problem's guess
            only, as ``paper`` runs; :func:`solve_problem`).
        options, skip_unable: per-solver options, and whether a solver that cannot take a
            problem is left out with a note (:func:`solve_problem`).
        criterion, tol: the stopping test of every problem; None: each problem's default
            (:func:`solve_problem`).
    Raises:
        ReportExistsError: before any run, if ``out`` exists and ``force`` is false.
    """
    from lienewton.dynamics import warmup
    from lienewton.harness.report import folder as reports

    writer = reports.ReportWriter(out, force=force, title=title, tol=TOL)
    warmup.warm_up()  # compile (or load) the kernels before the clock and budgets start
    start = time.perf_counter()
    ok = True
    found: dict = {}
    with report.progress_bar(len(given) * len(names), enabled=progress) as bar:
        for item in given:
            ok &= solve_problem(writer, item, names, budget, debug, bar, starts, seed, found,
                                options, skip_unable, criterion, tol)  # fmt: skip
    solve_time = time.perf_counter() - start
    for section in sections(writer, solve_time):
        writer.add_section(section)
    summary = writer.write()
    print_summary(writer, budget, found)
    print()
    print(f"total {time.perf_counter() - start:.1f} s")
    print(f"summary: {summary}")
    return ReportOutcome(writer, summary, ok, solve_time, start, found if starts > 1 else None)


def print_summary(writer, budget: float, found: dict | None = None) -> None:
    """Per problem on stdout: its sizes, the comparison table, failures, the verdict."""
    from lienewton.harness.report import folder as reports

    for p in writer.problems:
        print()
        if not p.solved:
            label = "not yet supported" if p.status == reports.NOT_SUPPORTED else "error"
            print(f"{p.name}: {label}: {p.message}")
            continue
        o = p.obj
        print(f"{p.name}: {len(o.joint_names)} joints, {o.spline.n_ctrl} control points, "
              f"degree {o.spline.degree}, {o.n} free parameters; "
              f"{tolerance.describe(p.criterion, TOL if p.tol is None else p.tol)}, "
              f"budget {budget:g} s per run")  # fmt: skip
        if p.runs:
            from lienewton.harness.report.tables import measures

            print(report.format_comparison(p.runs, measures(p, TOL)))  # p.tol if it has one
        for n, msg in p.failures:
            print(f"{n}: error: {msg}")
        for line in starts_lines((found or {}).get(p.name, {})):
            print(line)
        for line in shown_warnings(p):
            print(f"warning: {line}")
        for line in plan_notes(p):
            print(f"note: {line}")
        print(verdict_line(p))


def settings_section(names: Sequence[str], budget: float, solve_time: float, note: str = "",
                     starts: int = 1, seed: int = 0, options: dict | None = None,
                     criterion: str | None = None, tol: float | None = None) -> str:  # fmt: skip
    """The ``## Settings`` section of ``summary.md`` (``criterion``, ``tol``: the command
    line's, None where each problem takes its default)."""
    caps = {}  # cap -> the foils run with it
    for n in names:
        if n in FOIL_BUDGETS and FOIL_BUDGETS[n] < budget:
            caps.setdefault(FOIL_BUDGETS[n], []).append(n)
    parts = [f"{c:g} s for {', '.join(ns)}" for c, ns in caps.items()]
    cap = f" (at most {'; '.join(parts)})" if parts else ""
    return (
        "## Settings\n\n"
        f"- solvers: {', '.join(names)}{note}\n"
        f"- budget per run: {budget:g} s{cap}; at most {MAX_ITER} iterations\n"
        f"- stopping test: {stopping_text(criterion, tol)}\n"
        + (f"- starts per solver: {starts} (seed {seed}; `lienewton.harness.multistart`), "
           "the budget per start\n" if starts > 1 else "")
        + (f"- solver options: {options_note(options)}\n" if options_note(options or {})
           else "")
        + f"- solving and validation took {solve_time:.1f} s\n"
    )


def stopping_text(criterion: str | None, tol: float | None) -> str:
    """The settings' stopping-test line: the command line's, or the per-problem default."""
    given = []
    if criterion is not None:
        given.append(f"--criterion {criterion}")
    if tol is not None:
        given.append(f"--tol {tol:g}")
    p_crit, p_tol = tolerance.PAPER_TOLERANCE
    o_crit, o_tol = tolerance.OTHER_TOLERANCE
    if criterion is None and tol is None:
        return (f"per problem: {tolerance.describe(p_crit, p_tol)} for the bundled paper "
                f"problems (the paper's), {tolerance.describe(o_crit, o_tol)} for any other "
                "problem file (each problem's section states its own)")  # fmt: skip
    return (f"{' '.join(given)} for every problem (a criterion's own default tol, or each "
            "problem's default criterion, where not given; each problem's section states "
            "its test)")  # fmt: skip


CRITERION_HELP = (
    "stopping criterion of the projected-gradient norm: relative stops at ‖pg‖ ≤ "
    "tol·max(1, |J|), absolute at ‖pg‖ ≤ tol (default: absolute with tol 1e-2 for the "
    "bundled paper problems, the paper's; relative with tol 1e-6 for any other problem file)"
)


def _first_name(given: str) -> str:
    """The default folder name: the first problem's own name (its file stem if unreadable).

    An unreadable problem is not an error here: the report lists it with its error.
    """
    try:
        return _safe_name(problems.load_problem(given).name)
    except LieNewtonError:
        return _safe_name(Path(given).stem if given.endswith(".toml") else given)


PROGRESS_ARG = arg(
    "--progress", action="store_true",
    help="show the progress bar on stderr even when stderr is not a terminal",
)  # fmt: skip


@command(
    "report",
    "solve problems with several solvers, validate in MuJoCo, and write a report folder",
    arg("problems", nargs="+", metavar="PROBLEM",
        help="bundled problem names or paths to TOML files"),
    arg("--solvers", default=",".join(DEFAULT_SOLVERS), metavar="A,B,...",
        help=f"comma-separated solver names, or all (default: {','.join(DEFAULT_SOLVERS)})"),
    arg("--out", type=Path, metavar="DIR",
        help=f"report folder (default: {REPORTS_DIR}/<first problem's name>)"),
    arg("--force", action="store_true", help="overwrite an existing report folder"),
    arg("--budget", type=float, metavar="S",
        help=f"wall-clock budget per run, s (default: {DEFAULT_BUDGET:g}, "
             f"{QUICK_BUDGET:g} with --quick)"),
    arg("--quick", action="store_true", help=f"{QUICK_BUDGET:g} s per run (for tests)"),
    PROGRESS_ARG,
    arg("--starts", type=int, default=DEFAULT_STARTS, metavar="K",
        help=f"starting points per solver (default: {DEFAULT_STARTS}; the problem's guess, a "
             "minimum-jerk guess, seeded bumps of both); each solver's best converged run is "
             "shown, and the report says when the starts disagree; the budget is per start"),
    arg("--seed", type=int, default=None, metavar="S",
        help="seed of the --starts perturbations (default: 0)"),
    arg("--criterion", choices=tolerance.CRITERIA, help=CRITERION_HELP),
    arg("--tol", type=float, metavar="X",
        help="the stopping tolerance (default: 1e-2 absolute for the bundled paper problems, "
             "the paper's; 1e-6 relative for any other problem file; a --criterion given "
             "alone takes its own: 1e-6 relative, 1e-2 absolute)"),
    OPTION_ARG,
)  # fmt: skip
def _report(args: argparse.Namespace) -> int:
    if args.quick and args.budget is not None:  # report's --quick sets the budget, no more
        raise UsageError(f"--quick with --budget {args.budget:g}: --quick only sets the budget "
                         f"per run ({QUICK_BUDGET:g} s); expected one of the two")  # fmt: skip
    budget = check_budget(args.budget, args.quick)
    if args.tol is not None and not (math.isfinite(args.tol) and args.tol > 0):
        raise UsageError(f"--tol: got {args.tol!r}, expected a finite number > 0")
    names = parse_solvers(args.solvers)
    options = parse_options(args.option, names)
    args.seed = check_starts(args.starts, args.seed)
    out = args.out if args.out is not None else REPORTS_DIR / _first_name(args.problems[0])
    shown = ", ".join(Path(g).stem if g.endswith(".toml") else g for g in args.problems)
    outcome = run_report(
        args.problems, names, out=out, force=args.force, title=f"lienewton report: {shown}",
        budget=budget, debug=bool(getattr(args, "debug", False)),
        progress=True if args.progress else None,
        sections=lambda writer, t: [settings_section(
            names, budget, t, " (--quick)" if args.quick else "", args.starts, args.seed,
            options, args.criterion, args.tol)],
        starts=args.starts, seed=args.seed, options=options,
        skip_unable=args.solvers.strip() == "all", criterion=args.criterion, tol=args.tol,
    )  # fmt: skip
    return 0 if outcome.ok else 1
