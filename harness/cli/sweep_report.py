"""The `lienewton sweep-report` command (registered with ``cli_common.command``).

Writes the profiles, ``summary.md`` and plots of a finished or interrupted sweep beside
its results CSV (see :mod:`lienewton.harness.sweep.profiles`), and with ``--recording`` rebuilds
its rerun recording from the CSVs.  Exit codes: 0 written; 2 a user error (no such
CSV, not a sweep's CSV, no runs yet, a row whose cells contradict each other or a run with
two rows, each named by file and line).  CSVs with CRLF line ends (re-saved by a
spreadsheet or Python's ``csv.writer``) are read as the LF ones the sweep writes
(:mod:`lienewton.harness.sweep.store`; ``sweep --resume`` refuses them).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lienewton.harness.cli.common import arg, command
from lienewton.harness.sweep.lock import output_lock
from lienewton.harness.sweep.profiles import write_report
from lienewton.harness.sweep.record import write_recording
from lienewton.harness.sweep.spec import SweepError
from lienewton.harness.sweep.store import companions, read_iterations, read_results


@command(
    "sweep-report",
    "performance and data profiles, summary.md and plots of a sweep's results CSV",
    arg("results", type=Path, metavar="RESULTS.csv",
        help="the sweep's results CSV (its iterations CSV must be beside it)"),
    arg("--iterations", type=Path, metavar="CSV",
        help="the iterations CSV (default: the one beside RESULTS.csv)"),
    arg("--title", metavar="NAME",
        help="the sweep's name in titles (default: the CSV's folder name)"),
    arg("--recording", action="store_true",
        help="also rebuild the rerun recording (sweep.rrd) from the CSVs"),
)  # fmt: skip
def _sweep_report(args: argparse.Namespace) -> int:
    results = Path(args.results)
    if not results.is_file():
        return _write(args)  # refused there, naming the file; no lock file left behind
    # the sweep's own lock: refused while a sweep still writes this output (its pid named)
    with output_lock(results.resolve()):
        return _write(args)


def _write(args: argparse.Namespace) -> int:
    written = write_report(args.results, args.iterations, name=args.title)
    if args.recording:
        iterations = args.iterations or companions(args.results)["iterations"]
        if not Path(iterations).is_file():
            raise SweepError(f"{iterations}: no such file; expected the sweep's iterations CSV")
        written["recording"] = write_recording(
            companions(args.results)["recording"],
            read_results(args.results),
            read_iterations(iterations),
        )
    for role, path in written.items():
        print(f"{role}: {path}")
    return 0
