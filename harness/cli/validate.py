"""The ``validate`` command: a plan (a `solve --json` record, or a problem solved with
newton first) checked in MuJoCo, with its verdict.  Exit codes: 0 PASS, 1 FAIL, 2 a user
error.

A record is read by :func:`lienewton.harness.validation.record.plan_from_record`, which
checks every field (schema, types, shapes, the files' hashes, the fixed control points,
t_f, joint names, degree, knots, J against the record's cost) before any replay; the replay
bounds of :mod:`lienewton.harness.validation.bounds` (``--timestep`` at least 1 µs, at most
5e5 steps at dt/2) are checked before the plan is solved or replayed.  A record's plan is
rebuilt with ``obj.parameters`` (a joint whose end a target frees has its last two control
points as one parameter), never by slicing the control points."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from pathlib import Path

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness import output
from lienewton.harness.cli.common import NOT_CONVERGED_EXIT, PROG, UsageError, arg, command
from lienewton.harness.tolerance import default_tolerance
from lienewton.models import problem as problems
from lienewton.models.errors import LieNewtonError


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
    """Exit 0 on a PASS verdict, 1 on FAIL or a problem whose solve does not converge
    (NOT_CONVERGED_EXIT), 2 on a user error."""
    from lienewton.harness.validation import bounds
    from lienewton.harness.validation import validate as validation
    from lienewton.harness.validation.record import plan_from_record

    if args.timestep is not None:  # refused before anything is loaded, solved or replayed
        bounds.check_timestep(args.timestep)
    if not (math.isfinite(args.window) and args.window > 0):
        raise UsageError(f"--window: got {args.window}, expected a finite time > 0 s")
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
    # In JSON mode stdout carries the one object only: the solve's line goes to stderr.
    quiet = contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext()
    with quiet:
        target = Path(args.target)
        if target.suffix == ".json":  # every field checked (harness/validation/record.py)
            built, x = plan_from_record(target)  # its build warms up the kernels
            if args.timestep is not None:
                bounds.check_replay(built.objective.spline.t_f, args.timestep)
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
            print(output.format_result(built.problem.name, "newton", result, tol=tol))
            if not result.success:  # a run that does not converge exits 1, as `solve`'s
                print(f"{PROG}: {built.problem.name}: newton did not converge "
                      f"({result.status.name.lower()}); nothing to validate", file=sys.stderr)
                return NOT_CONVERGED_EXIT
            x = result.x
        v = validation.validate(built, x, args.timestep, torque_hold=args.torque_hold,
                                window=args.window, thresholds=thresholds,
                                integrator=args.integrator)  # fmt: skip
    if args.json:
        print(json.dumps(v.to_json(), allow_nan=False))
    else:
        for line in v.lines():
            print(line)
    return 0 if v.verdict == "pass" else NOT_CONVERGED_EXIT
