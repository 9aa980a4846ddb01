"""The `lienewton bench` command (registered with harness.cli.command).

``lienewton bench [--quick] [--out DIR] [--force] [--section NAME ...]`` measures our
solvers and derivative core against their peers (:mod:`lienewton.harness.bench.sections`) and
writes a folder (default ``reports/bench``):

* ``bench.csv``: one row per measurement (:data:`lienewton.harness.bench.rows.COLUMNS`): medians in
  seconds, ratios ours/peer with their baseline, the issue's target and whether it is met;
* ``summary.md``: one table per comparison, naming the machine (nproc, CPU model and
  the library versions);
* ``scaling_control_points.png``, ``scaling_bodies.png``, ``pinocchio.png``: log–log
  curves.

``--quick`` runs a reduced set (the two-link only, small sizes, few repeats) to prove
that the bench works; its timings are not the ones to quote.  Files are written
atomically; an existing folder is replaced only with ``--force``.

Exit codes: 0 measured (targets missed or not), 2 a usage error.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

from lienewton.harness.bench import history
from lienewton.harness.bench import rows as bench_rows
from lienewton.harness.bench import sections as benches
from lienewton.harness.cli.common import arg, command

DEFAULT_OUT = Path("reports") / "bench"

SECTION_TITLES = {
    "casadi": "CasADi + IPOPT on the same transcription",
    "pinocchio": "Pinocchio's computeRNEADerivatives, looped per sample from Python",
    "finite_differences": "Finite-difference solvers against their analytic twins",
    "scaling_control_points": "Time per Newton iteration against the number of parameters",
    "scaling_bodies": "Evaluation time against the number of bodies (serial chain)",
    "memory": "Peak resident memory",
    "threads": "Kernels on one thread and on every core, idle and under load",
    "peers": "Crocoddyl FDDP and Drake DirectCollocation + IPOPT at equal accuracy",
    "ipopt": "IPOPT on our derivatives, against our Newton and against CasADi's IPOPT",
    "limits": "Hard limits: CasADi + IPOPT at the same J, Crocoddyl BoxFDDP at equal accuracy",
    "underactuated": "Swing-ups: the cart-pole against Drake DirectCollocation + IPOPT at "
                     "equal accuracy",
}


def _fmt(v, spec: str = ".4g") -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else format(v, spec)
    return str(v)


def _ms(v: float) -> str:
    return "" if math.isnan(v) else f"{v * 1e3:.4g}"


def _met(row) -> str:
    if not row.target:
        return ""
    return "yes" if row.met else ("no" if row.met is False else "n/a")


def summary_markdown(bench: benches.Bench, settings, info: dict, quick: bool, wall: float) -> str:
    from lienewton.harness.report.folder import markdown_table

    out = [
        "# lienewton bench",
        "",
        "Every ratio is ours / the peer's, from medians measured one after the other in this "
        "one process (`lienewton bench" + (" --quick" if quick else "") + "`).  Our code ran "
        "on one thread, as the peers, except in the threads section.  A ratio marked ≥ is "
        "a lower bound: the slower side ended at its time budget before converging; ≤ an "
        "upper bound: the baseline did.  The `end_to_end cold` rows are one fresh process "
        "each, with empty caches (harness/bench/casadi_rows.py).",
        "",
        "Machine: " + ", ".join(f"{k} {v}" for k, v in info.items()),
        "",
        f"Took {wall:.0f} s." + (" Reduced `--quick` set: not the figures to quote." if quick
                                 else ""),  # fmt: skip
        "",
    ]
    for sec in benches.SECTIONS:
        rows = [r for r in bench.rows if r.section == sec]
        if not rows:
            continue
        out += [f"## {SECTION_TITLES[sec]}", ""]
        timed = [r for r in rows if not r.quantity.startswith(("ratio", "loglog", "same", "peak"))]
        if timed:
            out.append(markdown_table(
                ("case", "method", "quantity", "x", "median (ms)", "repeats", "iterations",
                 "J", "status", "note"),
                [(r.case, r.method, r.quantity, _fmt(r.x, "g"), _ms(r.seconds), _fmt(r.repeats),
                  _fmt(r.iterations), _fmt(r.cost, ".10g"), r.status, r.note) for r in timed],
                "<<<>>>>><<",
            ))  # fmt: skip
            out.append("")
        judged = [r for r in rows if r not in timed]
        if judged:
            out.append(markdown_table(
                ("case", "comparison", "quantity", "x", "value", "target", "met", "note"),
                [(r.case, r.method, r.quantity, _fmt(r.x, "g"), r.bound + _fmt(r.ratio, ".4g"),
                  r.target, _met(r), r.note) for r in judged],
                "<<<>><<<",
            ))  # fmt: skip
            out.append("")
    return "\n".join(out)


def _plot(path: Path, title: str, xlabel: str, series: dict[str, tuple[list, list]]):
    from lienewton.harness.report.folder import _save_png
    from lienewton.harness.report.plots import _figure

    fig = _figure(figsize=(6, 4))
    ax = fig.add_subplot()
    for label, (x, y) in series.items():
        ax.loglog(x, [v * 1e3 for v in y], "o-", label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("median time (ms)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return _save_png(path, fig)


def write_plots(folder: Path, bench: benches.Bench) -> list[Path]:
    out = []

    def series(section, key):
        s: dict[str, tuple[list, list]] = {}
        for r in bench.rows:
            if r.section == section and not math.isnan(r.seconds) and not math.isnan(r.x):
                label = key(r)
                s.setdefault(label, ([], []))
                s[label][0].append(r.x)
                s[label][1].append(r.seconds)
        return s

    cp = series("scaling_control_points", lambda r: f"{r.case}: one Newton iteration")
    if cp:
        out.append(_plot(folder / "scaling_control_points.png",
                         "Newton iteration vs parameters", "free parameters N", cp))  # fmt: skip
    bodies = series("scaling_bodies", lambda r: r.quantity)
    if bodies:
        out.append(_plot(folder / "scaling_bodies.png", "Serial chain: evaluation vs bodies",
                         "bodies", bodies))  # fmt: skip
    pin = series("pinocchio", lambda r: f"{r.method}: {r.quantity}")
    if pin:
        out.append(_plot(folder / "pinocchio.png", "Derivatives of 256 samples vs DOF", "DOF",
                         pin))  # fmt: skip
    return out


def write_report(folder: Path, bench: benches.Bench, settings, quick: bool, wall: float) -> Path:
    """bench.csv, summary.md and the plots into ``folder``; returns summary.md's path."""
    import dataclasses

    import pandas as pd

    from lienewton.harness.report.folder import _write_frame, atomic_write, atomic_write_text

    folder.mkdir(parents=True, exist_ok=True)
    frame = pd.DataFrame([dataclasses.asdict(r) for r in bench.rows], columns=bench_rows.COLUMNS)
    atomic_write(folder / "bench.csv", lambda tmp: _write_frame(tmp, frame))
    write_plots(folder, bench)
    text = summary_markdown(bench, settings, bench_rows.machine(), quick, wall)
    return atomic_write_text(folder / "summary.md", text)


@command(
    "bench",
    "benchmark against CasADi+IPOPT, Pinocchio and finite differences; scaling curves",
    arg("--quick", action="store_true", help="a reduced set, to prove the bench works (CI)"),
    arg("--out", type=Path, default=DEFAULT_OUT, help="report folder (default reports/bench)"),
    arg("--force", action="store_true", help="replace the files of an existing report folder"),
    arg(
        "--section",
        action="append",
        choices=benches.SECTIONS,
        help="run only this section (repeatable; default all)",
    ),
    arg(
        "--peer-python",
        type=Path,
        default=None,
        help="the Python that has crocoddyl and drake (default $LIENEWTON_PEER_PYTHON; "
        "without one the peers' rows say 'not installed')",
    ),
)
def _bench(args: argparse.Namespace) -> int:
    from lienewton.harness.report.folder import check_report_folder

    folder: Path = args.out.resolve()  # as the OS resolves it: --out a/../dd makes no "a"
    check_report_folder(folder, args.force)
    settings = benches.QUICK if args.quick else benches.FULL
    sections = tuple(args.section) if args.section else benches.SECTIONS
    if args.peer_python is not None:
        os.environ["LIENEWTON_PEER_PYTHON"] = str(args.peer_python)
    t0 = time.perf_counter()
    bench = benches.run(settings, sections, progress=lambda m: print(m, flush=True))
    wall = time.perf_counter() - t0
    summary = write_report(folder, bench, settings, args.quick, wall)
    print()
    for r in bench.rows:
        if r.target:
            print(f"{r.section:24s} {r.case:14s} {r.method:40s} {r.quantity:24s} "
                  f"{r.bound}{r.ratio:.4g} (target {r.target}: {_met(r)})")  # fmt: skip
    print(f"total {wall:.1f} s")
    print(f"summary: {summary}")
    return 0


@command(
    "bench-history",
    "the stored pytest-benchmark ratios run by run; exit 1 if the latest run's worsened",
    arg("dir", nargs="?", type=Path, default=history.DEFAULT_DIR,
        help="pytest-benchmark storage (default .benchmarks)"),
    arg("--threshold", type=float, default=0.25,
        help="relative worsening that fails (default 0.25 = 25%%)"),
    arg("--against", choices=("first", "previous"), default="first",
        help="reference run of each ratio (default first)"),
)  # fmt: skip
def _bench_history(args: argparse.Namespace) -> int:
    runs = history.load_runs(args.dir)
    rows = history.history(runs, args.threshold, args.against)
    print(history.format_rows(rows))
    shown = {r.path for r in runs}
    left = [p for p in history.stored(args.dir) if p not in shown]
    if left:  # stored runs that carry no ratio: said, not dropped without a word
        names = ", ".join(str(p.relative_to(args.dir)) for p in left[:3])
        more = f" and {len(left) - 3} more" if len(left) > 3 else ""
        print(f"note: {len(left)} stored run{'s' if len(left) != 1 else ''} carried no ratio "
              f"and {'are' if len(left) != 1 else 'is'} not shown: {names}{more}")
    latest = runs[-1] if runs else None
    worse = [r for r in rows if r.worse and r.run is latest]
    print(
        f"{len(runs)} runs, {len({r.key for r in rows})} ratios; latest run "
        + (f"{len(worse)} worsened by more than {args.threshold:.0%} against the "
           f"{args.against} run" if worse else "no ratio worsened beyond the threshold")
    )  # fmt: skip
    return 1 if worse else 0
