"""The ``problems``, ``solve`` and ``compare`` commands.

Each subcommand is one function decorated with
:func:`lienewton.harness.cli.common.command`; the decorator registers its name, help text
and arguments, and the function receives the parsed :class:`argparse.Namespace` and returns
an exit code.  Exit codes: 0 success, 1 a solve (or refinement) that ended without
converging (its result is still printed), 2 a user error.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lienewton import models, solvers
from lienewton.dynamics.build import BuiltProblem, build
from lienewton.harness import output
from lienewton.harness.cli.common import (
    NOT_CONVERGED_EXIT,
    PROG,
    UsageError,
    arg,
    check_once,
    check_starts,
    command,
    plan_warnings,
    split_names,
    stdout_to_stderr,
    unknown_solver_error,
)
from lienewton.harness.cli.options import OPTION_ARG, parse_options
from lienewton.harness.tolerance import (  # noqa: F401 (the names stay importable from here)
    OTHER_TOLERANCE,
    PAPER_TOLERANCE,
    default_tolerance,  # (criterion, tol) per problem file: one rule for every command
    describe,
)
from lienewton.models import problem as problems
from lienewton.models.errors import ProblemError

COMPARE_MAX_TIME = 60.0  # s per run, so that the finite-difference methods cannot run forever


# Options shared by ``solve`` and ``compare``.
_PROBLEM_ARGS = (
    arg("problem", metavar="PROBLEM", help="bundled problem name or path to a TOML file"),
    arg("--control-points", type=int, metavar="M", help="control points per joint (override)"),
    arg("--degree", type=int, metavar="K", help="spline degree (override)"),
    arg("--tol", type=float, metavar="X",
        help="stop when the projected-gradient norm is below X (absolute) or X·max(1, |J|) "
             "(relative); default: 1e-2 absolute for the bundled paper problems (the "
             "paper's), 1e-6 relative for any other problem file"),
    arg("--criterion", choices=("relative", "absolute"),
        help="stopping criterion of --tol (default: absolute for the bundled paper problems, "
             "relative for any other problem file)"),
    arg("--max-iter", type=int, metavar="N",
        help="iteration limit (default: the solver's); for a problem with constraints, the "
             "limit of each augmented-Lagrangian subproblem (the outer loop has max_outer)"),
    OPTION_ARG,
)  # fmt: skip


def _load(args: argparse.Namespace):
    """The built problem ``args.problem`` with the command line's spline overrides; sets
    ``args.criterion`` and ``args.tol`` to the problem's defaults where not given."""
    problem = problems.load_problem(args.problem)
    args.criterion, args.tol = default_tolerance(problem, args.criterion, args.tol)
    problem, flags = spline_overrides(problem, args.control_points, args.degree)
    # build warms up the kernels the solve calls (warmup.kernels_for_structure): before any
    # solver's clock
    try:
        return build(problem)
    except ProblemError as e:
        if flags and "key 'spline." in str(e):  # the file's key, as the flags changed it
            raise ProblemError(f"{e} (with {flags} from the command line)") from None
        raise


def spline_overrides(problem: problems.Problem, control_points: int | None,
                     degree: int | None) -> tuple[problems.Problem, str]:  # fmt: skip
    """(the problem with ``--degree`` and ``--control-points``, the flags as given).  A file
    that gives ``[spline] spans`` keeps its spans under a new degree
    (:meth:`~lienewton.models.problem.Problem.with_degree`), not its control points, which
    would change S; ``--control-points`` then sets m."""
    flags = []
    if degree is not None:
        problem = problem.with_degree(degree)
        flags.append(f"--degree {degree}")
    if control_points is not None:
        problem = problem.replace(control_points=control_points)
        flags.insert(0, f"--control-points {control_points}")
    return problem, " ".join(flags)


def _check_solvers(names: Sequence[str]) -> list[str]:
    """``names`` if each is a method, once: else the UsageError of
    :func:`unknown_solver_error`, or of a repeated name."""
    for name in names:
        if name not in solvers.METHODS:
            raise unknown_solver_error(name)
    check_once(names)
    return list(names)


def _check_limits(args: argparse.Namespace) -> None:
    if args.tol is not None and not (math.isfinite(args.tol) and args.tol > 0):
        raise UsageError(f"--tol: got {args.tol!r}, expected a finite number > 0")
    if args.max_iter is not None and args.max_iter < 0:
        raise UsageError(f"--max-iter: got {args.max_iter}, expected an integer >= 0")
    if args.max_time is not None and not args.max_time > 0:
        raise UsageError(f"--max-time: got {args.max_time!r}, expected a time > 0 s")


def _run(built: BuiltProblem, solver: str, args: argparse.Namespace,
         options: dict | None = None) -> solvers.Result:  # fmt: skip
    return solvers.minimize(
        built.objective, method=solver, tol=args.tol, max_iter=args.max_iter,
        max_time=args.max_time, criterion=args.criterion, **_options(options),
    )


def _options(options: dict | None) -> dict:
    """``{"options": options}`` for minimize (and the helpers that pass its keywords on),
    nothing when there are none."""
    return {"options": dict(options)} if options else {}


def _measure(built: BuiltProblem, result: solvers.Result, args: argparse.Namespace,
             options: dict[str, Any] | None):  # fmt: skip
    """The harness's own stationarity measure at the returned x
    (:mod:`lienewton.harness.validation.stationarity`), at the run's tol, criterion and
    ``ctol`` (``--option ctol=...``, else the default)."""
    from lienewton.harness.validation.stationarity import ctol_of, measure_result

    return measure_result(built.objective, result, tol=args.tol, criterion=args.criterion,
                          ctol=ctol_of(options))  # fmt: skip


def _notes(built: BuiltProblem, result: solvers.Result, args: argparse.Namespace,
           first_level: bool) -> tuple[str, ...]:  # fmt: skip
    """The build's notes after the run, and a run that converged where it started (a
    tolerance the initial guess already meets: say so, or it reads as an optimum found)."""
    notes = tuple(built.notes_after(result))
    if first_level and result.success and result.nit == 0:
        notes += (f"converged at the initial guess (0 iterations): its ‖pg‖ "
                  f"{result.grad_norm:.3e} already meets {describe(args.criterion, args.tol)}; "
                  "a smaller --tol asks for more",)  # fmt: skip
    return notes


def _shown_path(path: str | Path) -> str:
    """A bundled file relative to the bundled folder, anything else as given."""
    p = Path(path)
    try:
        return str(p.resolve().relative_to(models.bundled.bundled_dir().resolve()))
    except ValueError:
        return str(p)


@command("problems", "list the bundled problems: model, joints, spline, final time")
def _problems(args: argparse.Namespace) -> int:
    paths = problems.bundled_problems()
    if not paths:
        print(f"no bundled problems found in {models.bundled.bundled_dir()}")
        return 0
    rows = []
    for path in paths:
        p = problems.load_problem(path)
        model = models.load_mjcf(p.mjcf)
        indep = len(p.independent) or model.n
        kind = f"{len(model.equalities)} loops" if model.equalities else "tree"
        rows.append(
            (p.name, _shown_path(p.mjcf), kind, str(indep), str(p.control_points),
             str(p.degree), f"{p.t_f:g}")
        )  # fmt: skip
    print(f"{len(paths)} bundled problem(s) in {models.bundled.bundled_dir()}:")
    headers = ("Problem", "Model", "Kind", "Independent joints", "Control points", "Degree",
               "t_f (s)")  # fmt: skip
    print(output.format_table(headers, rows, "<<<>>>>"))
    return 0


@command(
    "solve",
    "optimise one problem with one solver and print the result",
    *_PROBLEM_ARGS,
    arg("--solver", default="newton", metavar="NAME",
        help=f"one of: {', '.join(solvers.registry.method_names())} (default: newton; "
             "`lienewton solvers` says which work here)"),
    arg("--max-time", type=float, metavar="S", help="wall-clock budget, s (default: none)"),
    arg("--json", action="store_true",
        help="print one JSON object (schema lienewton.solve/2) on stdout, nothing else"),
    arg("--refine", type=float, metavar="RTOL",
        help="then re-solve with the knot spans halved, warm-started by knot insertion, "
             "until J changes by at most RTOL relative; print each level and the estimated "
             "continuous J (with --json: key 'refinement'; --max-time covers all levels)"),
    arg("--starts", type=int, default=1, metavar="K",
        help="run the solver from K starting points (the problem's guess, a minimum-jerk "
             "guess, seeded bumps of both; see lienewton.harness.multistart), list every "
             "distinct minimum, warn when they disagree and keep the best converged run "
             "(default: 1; --max-time applies per start; with --json: key 'starts')"),
    arg("--seed", type=int, default=None, metavar="S",
        help="seed of the --starts perturbations (default: 0; same seed, same starts)"),
)  # fmt: skip
def _solve(args: argparse.Namespace) -> int:
    (solver,) = _check_solvers([args.solver])
    _check_limits(args)
    # In JSON mode stdout carries the one object only: stray prints go to stderr.
    quiet = stdout_to_stderr(args.json)  # IPOPT's log too, past sys.stdout
    if args.refine is not None:
        _check_refine(args.refine)
    _check_starts(args)
    options = parse_options(args.option, [solver])[solver]
    refined = starts = None
    with quiet:
        built = _load(args)
        if args.starts > 1:
            starts = _multistart(built, solver, args, options)
        if args.refine is None:
            result = _run(built, solver, args, options) if starts is None else starts.result
        else:
            refined = _refine(built, solver, args, starts, options)
            built, result = refined.built, refined.result
        measured = _measure(built, result, args, options)
    if args.json:
        max_iter = args.max_iter
        if max_iter is None:
            max_iter = solvers.default_max_iter(solver, built.objective.n)
        record = output.solve_record(
            built, solver, result, tol=args.tol, criterion=args.criterion, max_iter=max_iter,
            max_time=args.max_time, starts=None if starts is None else starts.to_json(),
        )
        if refined is not None:  # schema stays lienewton.solve/2: one added key
            record["refinement"] = refined.to_json()
        record["stationarity"] = measured.to_json()
        notes = _notes(built, result, args, refined is None)
        if notes:  # schema stays lienewton.solve/2: one added key, as "refinement"
            record["notes"] = list(notes)
        if options:
            record["settings"]["options"] = options
        print(output.dumps(record))
    else:
        print(output.format_result(built.problem.name, solver, result, tol=args.tol,
                                   criterion=args.criterion))  # fmt: skip
        for line in between_nodes_lines(built, result.x):
            print(line)
        print(f"harness check: ‖pg‖ {measured.line(result.success)}")
        if starts is not None:
            print("\n".join(starts.lines()))
        if refined is not None:
            print("\n".join(refined.lines()))
    if starts is not None and starts.warning() is not None:  # on stderr with --json
        print(f"warning: {starts.warning()}", file=sys.stderr if args.json else sys.stdout)
    out = sys.stderr if args.json else sys.stdout  # --json keeps stdout for the record
    if args.json:  # the text mode printed them above, beside the constraints' line
        for line in between_nodes_lines(built, result.x):
            if line.startswith("warning: "):
                print(line, file=out)
    for line in plan_warnings(built, result.x):  # report prints the same lines
        print(f"warning: {line}", file=out)
    for line in range_lines(built, result.x):
        print(line, file=out)
    for line in _notes(built, result, args, refined is None):  # left out, why infeasible
        print(f"note: {line}", file=out)
    if built.model.actuators:
        for line in built.model.ignored:
            print(f"ignored: {line}", file=out)
    ok = result.success if refined is None else refined.converged
    if ok and not measured.stationary:  # a claim the harness's own measure does not bear out
        print(f"{PROG}: {built.problem.name}: {solver} claims converged, but the harness "
              f"check finds the point not stationary (‖pg‖ {measured.line(True)}); exit "
              f"{NOT_CONVERGED_EXIT}", file=sys.stderr)  # fmt: skip
        return NOT_CONVERGED_EXIT
    return 0 if ok else NOT_CONVERGED_EXIT


def _tolerance_text(name: str, relative: float) -> tuple[bool, str]:
    """(within, "<x> % of its range, within/beyond the 1 % tolerance ...") of an excess
    ``relative`` to its range, judged as the verdict's criterion ``name`` judges it at its
    default threshold (:data:`lienewton.harness.validation.validate.THRESHOLDS`: one
    tolerance, ``constraint_checks.RELATIVE_TOLERANCE``, for solve and validate)."""
    from lienewton.harness.validation.validate import THRESHOLDS, judge, range_share

    threshold = THRESHOLDS[name]
    within = judge(name, relative, threshold).passed
    share = range_share(relative)
    if within:
        return True, f"{share}, within the {100 * threshold:g} % tolerance"
    return False, (f"{share}, beyond the {100 * threshold:g} % tolerance (validate's "
                   f"{name} criterion fails)")  # fmt: skip


def between_nodes_lines(built: BuiltProblem, x) -> list[str]:
    """A constrained plan's largest excess over its limits between the nodes, which the
    node rows do not see, as ``validate``'s ``constraint_violation`` measures it
    (:func:`lienewton.harness.validation.constraint_checks.check_plan`: the rows on a grid
    ten times finer than the nodes, nodes included, relative to each row's range): one
    ``between nodes: ...`` line, prefixed ``warning: `` when the excess is beyond the
    verdict's tolerance; none for a plan without node rows or not finite."""
    cons = getattr(built.objective, "constraints", None)
    if cons is None or not cons.node_rows or not np.all(np.isfinite(x)):
        return []
    from lienewton.harness.validation import constraint_checks as cc
    from lienewton.models.errors import LieNewtonError

    try:
        check = cc.check_plan(built, x)
    except LieNewtonError as e:  # a closed chain whose loops do not close on the grid
        return [f"between nodes: not evaluated ({e})"]
    if check is None:
        return []
    grid = f"on a grid {check.factor} times finer than the nodes"
    if check.relative == 0 and check.grid_excess == 0:
        return [f"between nodes: within the limits {grid}"]
    within, share = _tolerance_text("constraint_violation", check.relative)
    if check.relative_label == check.grid_label:  # one row is the worst both ways
        text = (f"between nodes: largest excess over the limits {check.grid_excess:.3g} "
                f"({check.grid_label}) {grid}: {share}")  # fmt: skip
    else:  # the largest in row units is not the largest relative to its range
        text = (f"between nodes: largest excess over the limits relative to the range "
                f"({check.relative_label}) {grid}: {share}; in row units "
                f"{check.grid_excess:.3g} ({check.grid_label})")  # fmt: skip
    return [text if within else f"warning: {text}"]


def range_lines(built: BuiltProblem, x) -> list[str]:
    """The plan's actuators outside their MJCF ``ctrlrange`` or ``forcerange`` at the
    nodes (:func:`lienewton.harness.validation.validate.plan_limits`), each with its excess
    relative to the range's width as ``validate``'s ``clamped`` criterion judges it: a
    ``limits: ...`` line within the tolerance (a hard limit met at the nodes to ``ctol``),
    a ``warning: outside range: ...`` line beyond it (a soft or dropped limit the plan
    leaves).  The hardware's ranges hold at the nodes when hard ([limits], the default)."""
    if not built.model.actuators or not np.all(np.isfinite(x)):
        return []
    from lienewton.harness.validation import constraint_checks as cc
    from lienewton.harness.validation import validate as validation

    lines = []
    for clamp in validation.plan_limits(built, x):
        within, share = _tolerance_text("clamped", cc.clamp_relative_excess([clamp])[0])
        lines.append(f"limits: {clamp.line(within=True)}: {share}" if within
                     else f"warning: outside range: {clamp.line()}: {share}")  # fmt: skip
    return lines


def _check_refine(rtol: float) -> None:
    from lienewton.harness import refine

    if not (math.isfinite(rtol) and refine.MIN_RTOL <= rtol < 1):
        raise UsageError(f"--refine: got {rtol!r}, expected a relative change RTOL in "
                         f"[{refine.MIN_RTOL:g}, 1) (J's quadrature error is ~1e-8)")  # fmt: skip


def _refine(built: BuiltProblem, solver: str, args: argparse.Namespace, starts=None,
            options: dict | None = None):  # fmt: skip
    """``solve --refine RTOL``: :func:`lienewton.harness.refine.refine` from the problem, or
    from the kept run of ``--starts`` (level 0 is then not solved again)."""
    from lienewton.harness import refine

    if starts is not None:
        kept = starts.runs[0 if starts.kept is None else starts.kept]
        return refine.refine(built, kept.start.x, rtol=args.refine, method=solver,
                             tol=args.tol, max_time=args.max_time, max_iter=args.max_iter,
                             coarse=kept.result, criterion=args.criterion,
                             **_options(options))  # fmt: skip
    return refine.refine(built, rtol=args.refine, method=solver, tol=args.tol,
                         max_time=args.max_time, max_iter=args.max_iter,
                         criterion=args.criterion, **_options(options))  # fmt: skip


def _check_starts(args: argparse.Namespace) -> None:
    """``--starts`` and ``--seed`` as ``report`` checks them; ``args.seed`` gets its default."""
    args.seed = check_starts(args.starts, args.seed)


def _multistart(built: BuiltProblem, solver: str, args: argparse.Namespace,
                options: dict | None = None):  # fmt: skip
    """``solve --starts K --seed S``: :func:`lienewton.harness.multistart.multistart`."""
    from lienewton.harness import multistart

    return multistart.multistart(built, solver, args.starts, args.seed, tol=args.tol,
                                 max_iter=args.max_iter, max_time=args.max_time,
                                 criterion=args.criterion, **_options(options))  # fmt: skip


@command(
    "compare",
    "run several solvers on one problem and print a table like the paper's Table I",
    *_PROBLEM_ARGS,
    arg("--max-time", type=float, default=COMPARE_MAX_TIME, metavar="S",
        help=f"wall-clock budget per run, s (default: {COMPARE_MAX_TIME:g})"),
    arg("--solvers", metavar="A,B,...",
        help="comma-separated solver names (default: every method that can take the problem; "
             "`lienewton solvers` lists them)"),
    arg("--progress", action="store_true",
        help="show the progress bar on stderr even when stderr is not a terminal"),
)  # fmt: skip
def _compare(args: argparse.Namespace) -> int:
    given = None if args.solvers is None else split_names("--solvers", args.solvers)
    names = _check_solvers(given) if given is not None else []
    if given is not None and not names:
        raise UsageError(f"--solvers: no solver given; valid solvers: {', '.join(solvers.METHODS)}")
    _check_limits(args)
    built = _load(args)
    obj = built.objective
    skipped = []
    if given is None:  # every method that can take the problem (the registry's capabilities)
        names = list(solvers.registry.able(obj))
        skipped = [m for m in solvers.METHODS if m not in names]
    options = parse_options(args.option, names)
    runs = []
    # one tick per run on stderr (output.progress_bar: shown on a terminal or with --progress)
    with output.progress_bar(len(names), enabled=True if args.progress else None) as bar:
        for name in names:
            bar.set_description_str(f"{built.problem.name}/{name}")
            runs.append((name, _run(built, name, args, options[name])))
            bar.update(1)
    p = built.problem
    print(
        f"{p.name}: {len(obj.joint_names)} joints, {obj.spline.n_ctrl} control points, "
        f"degree {obj.spline.degree}, {obj.n} free parameters; "
        f"{describe(args.criterion, args.tol)}"
    )
    measures = {name: _measure(built, r, args, options[name]) for name, r in runs}
    print(output.format_comparison(runs, measures))
    for name, r in runs:  # the harness's own measure against each method's claim
        if r.success and not measures[name].stationary:
            print(f"{name}: claims converged, harness check: ‖pg‖ {measures[name].line(True)}")
    if skipped:
        print(f"not run (they cannot take this problem): {', '.join(skipped)}")
    return 0
