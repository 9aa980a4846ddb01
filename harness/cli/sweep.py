"""The `lienewton sweep` command (registered with ``cli_common.command``).

The sweep file format is documented in :mod:`lienewton.harness.sweep.spec`, the CSV columns in
:mod:`lienewton.harness.sweep.store`.
Exit codes: 0 every run of the grid has a row; 1 the same, but some runs failed
(status "error"); 2 a user error (bad sweep file, existing CSV without --resume or
--force); 130 interrupted (Ctrl-C; the finished rows are kept, --resume goes on).
Besides the results CSV it writes each run's iterations, a rerun recording and, at the
end, profiles and a summary (see :mod:`lienewton.harness.sweep.run`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lienewton.harness.cli.common import INTERRUPTED_EXIT, PROG, UsageError, arg, command
from lienewton.harness.sweep import run as sweeps

FAILED_RUNS_EXIT = 1


@command(
    "sweep",
    "run a grid of problems x solvers x splines x seeds: CSVs, recording, profiles",
    arg("sweep", metavar="SWEEP.toml", help="sweep file (keys: see harness/sweep/spec.py)"),
    arg(
        "--workers",
        type=int,
        metavar="N",
        help="local worker processes (default 1: serial, in this process; at most "
        f"{sweeps.WORKERS_PER_CPU} per CPU, and no more than the runs to do are started)",
    ),
    arg(
        "--scheduler",
        metavar="ADDRESS",
        help="run on an existing Dask cluster instead, e.g. tcp://127.0.0.1:8786",
    ),
    arg(
        "--resume",
        action="store_true",
        help="skip the runs already in the CSV (after a crash or Ctrl-C)",
    ),
    arg(
        "--out",
        type=Path,
        metavar="CSV",
        help="results file (default: the sweep's output, else reports/sweeps/<name>/results.csv)",
    ),
    arg("--force", action="store_true", help="overwrite an existing CSV"),
    arg("--no-record", action="store_true",
        help="no rerun recording (sweep.rrd) beside the CSV"),
    arg("--no-report", action="store_true",
        help="no profiles, summary.md or plots at the end (lienewton sweep-report writes "
             "them later)"),
    arg("--quiet", action="store_true", help="no progress bar"),
    arg("--progress", action="store_true",
        help="show the progress bar on stderr even when stderr is not a terminal "
             "(default: only on a terminal)"),
)  # fmt: skip
def _sweep(args: argparse.Namespace) -> int:
    if args.quiet and args.progress:
        raise UsageError("--quiet and --progress exclude each other")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers: got {args.workers}, expected an integer >= 1")
    if args.workers is not None and args.scheduler is not None:
        raise UsageError("--workers and --scheduler exclude each other (Dask sizes its cluster)")
    sweep = sweeps.load_sweep(args.sweep)
    try:
        outcome = sweeps.run_sweep(
            sweep,
            args.out,
            workers=args.workers or 1,
            scheduler=args.scheduler,
            resume=args.resume,
            force=args.force,
            progress=False if args.quiet else True if args.progress else None,
            log=lambda line: print(line, flush=True),
            record=not args.no_record,
            report=not args.no_report,
        )
    except sweeps.SweepInterrupted as exc:
        print(
            f"{PROG}: sweep interrupted: {exc.done} of {exc.total} runs are in {exc.path}; "
            "run again with --resume to finish",
            file=sys.stderr,
        )
        return INTERRUPTED_EXIT
    except KeyboardInterrupt:  # before the first run (loading, opening the CSV)
        print(f"{PROG}: sweep interrupted before it started; nothing was run", file=sys.stderr)
        return INTERRUPTED_EXIT
    if outcome.discarded_bytes:
        print(f"discarded a torn last line ({outcome.discarded_bytes} bytes) of {outcome.path}")
    if outcome.dropped_iterations:
        print(
            f"dropped {outcome.dropped_iterations} row(s) of {outcome.iterations} of runs "
            "without a results row (they ran again)"
        )
    if outcome.missing_histories:
        print(
            f"note: {outcome.missing_histories} run(s) of {outcome.path} have no rows in "
            f"{outcome.iterations} (written before it existed)"
        )
    counts = ", ".join(f"{n} {status}" for status, n in outcome.statuses.items()) or "none"
    print(
        f"{outcome.total} runs ({outcome.ran} run now, {outcome.skipped} already done): "
        f"{counts}; results in {outcome.path}"
    )
    if outcome.recording is not None:
        print(f"recording: {outcome.recording}")
    if "summary" in outcome.report:
        print(f"summary and profiles: {outcome.report['summary']}")
    return FAILED_RUNS_EXIT if outcome.statuses.get(sweeps.ERROR_STATUS) else 0
