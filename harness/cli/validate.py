"""The ``validate`` command: a plan (a `solve --json` record, or a problem solved with
newton first) checked in MuJoCo, with its verdict.  Exit codes: 0 PASS, 1 FAIL, 2 a user
error.

A record is read by :func:`lienewton.harness.validation.record.plan_from_record`, which
checks every field (schema, types, shapes, the files' hashes, the fixed control points,
t_f, joint names, degree, knots, J against the record's cost) before any replay; the replay
bounds of :mod:`lienewton.harness.validation.bounds` (``--timestep`` at least 1 µs, at most
5e5 steps at dt/2) are checked before the plan is solved or replayed.  A record's plan is
rebuilt with ``obj.parameters`` (a joint whose end a target frees has its last two control
points as one parameter), never by slicing the control points.

A record is told from a problem by :func:`_is_record`: a ``.json`` suffix in any case, else
a regular file whose first character is ``{`` (a JSON object: a TOML file cannot start
so); a file that is neither is refused naming both.  A record whose run did not converge,
or whose method's claim of convergence the harness's own check did not confirm (its
``stationarity.stationary`` false: the residual and threshold are named), is replayed
(the verdict is on the plan as recorded, not an optimum) but exits 1 with
``plan_converged`` false in ``--json``, as ``validate PROBLEM`` does for a solve that does
not converge (:attr:`~lienewton.harness.validation.record.Record.not_converged`).
``--window`` must be at least one replay step (checked before anything when ``--timestep``
is given, else once the step is chosen, before any replay)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness import output
from lienewton.harness.cli.common import (
    NOT_CONVERGED_EXIT,
    PROG,
    UsageError,
    arg,
    command,
    stdout_to_stderr,
)
from lienewton.harness.tolerance import default_tolerance
from lienewton.harness.validation import bounds  # light: math only (mujoco stays lazy)
from lienewton.models import problem as problems
from lienewton.models import toml_check
from lienewton.models.errors import LieNewtonError, ProblemError

SNIFF_BYTES = 4096  # enough to find a record's "{" past any leading whitespace


def _is_record(target: Path) -> bool:
    """True for a `solve --json` record: a ``.json`` suffix in any case, else a file that
    starts with ``{`` (a JSON object, whatever its name: ``r.out``).  A ``.toml`` file or a
    bundled problem's name is a problem; any other file must parse as TOML, else it is
    refused naming both kinds (the TOML reader alone would say only "not valid TOML")."""
    suffix = target.suffix.lower()
    if suffix == ".json":
        return True
    if suffix == ".toml" or not target.is_file():
        return False
    try:
        with open(target, "rb") as f:
            head = f.read(SNIFF_BYTES)
    except OSError:
        return False  # the problem loader names the file and why it cannot be read
    if head.removeprefix(b"\xef\xbb\xbf").lstrip().startswith(b"{"):
        return True
    try:
        toml_check.read_toml(target, "problem")
    except ProblemError as e:
        why = str(e).removeprefix(f"{target}: ")
        raise UsageError(f"{target}: neither a `solve --json` record (a JSON object, "
                         f"starting with '{{') nor a problem file ({why}); expected a record "
                         "or a problem's TOML file") from None  # fmt: skip
    return False


@command(
    "validate",
    "check a plan in MuJoCo: replay, inverse dynamics, J on a finer quadrature, and a verdict",
    arg("target", metavar="RESULT_OR_PROBLEM",
        help="a JSON file written by `solve --json`, or a problem (solved with newton first)"),
    arg("--timestep", type=float, metavar="DT",
        help="replay timestep, s (default: the largest step <= 0.002 that divides t_f and "
             "that RK4 keeps stable for the model's smallest joint time constant, "
             "docs/validation.md; the replay also runs at DT/2)"),
    arg("--integrator", choices=("rk4", "implicitfast"), default="rk4",
        help="MuJoCo's integrator of the replays: rk4 (default) or implicitfast (damping "
             "implicit, first order; for stiff models)"),
    arg("--torque-hold", choices=("stage", "midpoint", "start"), default="stage",
        help="stage (default): u set at every RK4 stage's own time; midpoint/start: a "
             "controller that holds its command over each step (u at its midpoint/start)"),
    arg("--window", type=float, default=0.1, metavar="W",
        help="s between restarts of the windowed replay from the plan (default 0.1)"),
    arg("--threshold", action="append", default=[], metavar="NAME=VALUE",
        help="override a verdict threshold (repeatable), e.g. replay_error=1e-3; names: "
             "inverse_dynamics, cost_relative_difference, replay_error, windowed_defect, "
             "loop_residual, clamped, constraint_violation, target_error, tracking_error "
             "(docs/validation.md)"),
    arg("--json", action="store_true",
        help="print one JSON object (schema lienewton.validate/1) on stdout, nothing else"),
)  # fmt: skip
def _validate(args: argparse.Namespace) -> int:
    """Exit 0 on a PASS verdict, 1 on FAIL or on a plan that is not an optimum (a problem
    whose solve, or a record whose run, did not converge: NOT_CONVERGED_EXIT), 2 on a user
    error."""
    from lienewton.harness.validation import validate as validation
    from lienewton.harness.validation.record import load_plan

    if not (math.isfinite(args.window) and args.window > 0):
        raise UsageError(f"--window: got {args.window}, expected a finite time > 0 s")
    if args.timestep is not None:  # refused before anything is loaded, solved or replayed
        bounds.check_timestep(args.timestep)
        _window(args.window, args.timestep)
    thresholds = {}
    for item in args.threshold:
        name, sep, value = item.partition("=")
        if name.strip() in thresholds:
            raise UsageError(f"--threshold: {name.strip()} given twice; give each once")
        try:
            thresholds[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise UsageError(f"--threshold: got {item!r}, expected NAME=NUMBER, e.g. "
                             "replay_error=1e-3")  # fmt: skip
    try:
        validation.check_thresholds(thresholds)
    except LieNewtonError as e:
        raise UsageError(f"--threshold: {e}") from None
    # In JSON mode stdout carries the one object only: the solve's line goes to stderr,
    # and so does what a C library writes (common.stdout_to_stderr, as solve --json).
    quiet = stdout_to_stderr(args.json)
    unconverged = None  # why a record's plan is not an optimum
    with quiet:
        target = Path(args.target)
        if _is_record(target):  # every field checked (harness/validation/record.py)
            built, x, rec = load_plan(target)  # its build warms up the kernels
            unconverged = rec.not_converged
            if args.timestep is not None:
                bounds.check_replay(built.objective.spline.t_f, args.timestep)
            try:  # before any replay, as for a problem
                validation.check_applicable(built, thresholds)
            except LieNewtonError as e:
                raise UsageError(f"--threshold: {e}") from None
        else:
            problem = problems.load_problem(args.target)
            built = build(problem)
            if args.timestep is not None:  # before the solve, not after it
                bounds.check_replay(built.objective.spline.t_f, args.timestep)
            try:
                validation.check_applicable(built, thresholds)
            except LieNewtonError as e:
                raise UsageError(f"--threshold: {e}") from None
            # (build warmed up the kernels the solve calls) the problem's own stopping test,
            # as `solve PROBLEM` uses it
            criterion, tol = default_tolerance(problem, None, None)
            result = solvers.minimize(built.objective, method="newton", tol=tol,
                                      criterion=criterion)  # fmt: skip
            print(output.format_result(built.problem.name, "newton", result, tol=tol,
                                       criterion=criterion))  # fmt: skip
            if not result.success:  # a run that does not converge exits 1, as `solve`'s
                print(f"{PROG}: {built.problem.name}: newton did not converge "
                      f"({result.status.name.lower()}); nothing to validate", file=sys.stderr)
                return NOT_CONVERGED_EXIT
            x = result.x
        try:
            v = validation.validate(built, x, args.timestep, torque_hold=args.torque_hold,
                                    window=args.window, thresholds=thresholds,
                                    integrator=args.integrator)  # fmt: skip
        except bounds.WindowError as e:  # the chosen step is known only now
            raise UsageError(f"--{e}") from None
    if args.json:
        out = v.to_json()
        out["plan_converged"] = unconverged is None  # False: the verdict is not an optimum's
        print(json.dumps(out, allow_nan=False))
    else:
        lines = v.lines()
        if unconverged is not None:  # said beside the verdict, which is about this plan
            lines.insert(-1, f"plan: as recorded, not an optimum: {unconverged}")
        for line in lines:
            print(line)
    if unconverged is not None:  # exit 1 whatever the verdict, as `solve` did
        print(f"{PROG}: {target}: {unconverged}; the verdict is on the plan as recorded, not "
              "an optimum", file=sys.stderr)  # fmt: skip
        return NOT_CONVERGED_EXIT
    return 0 if v.verdict == "pass" else NOT_CONVERGED_EXIT


def _window(window: float, dt: float) -> None:
    """--window is at least the given --timestep (bounds.window_steps), as a usage error."""
    try:
        bounds.window_steps(window, dt, "--timestep")
    except bounds.WindowError as e:
        raise UsageError(f"--{e}") from None
