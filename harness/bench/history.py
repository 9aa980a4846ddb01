"""The stored benchmark ratios, run by run (the `lienewton bench-history` command,
:mod:`lienewton.harness.cli.bench`).

``lienewton bench-history [DIR] [--threshold F] [--against first|previous]`` reads the runs
that pytest-benchmark stored under DIR (default ``.benchmarks``; every
``<machine>/NNNN_*.json`` written by ``--benchmark-autosave`` or ``--benchmark-save``) and
prints one row per run per ratio: the ratios of medians that tests/bench/conftest.py puts
in ``extra_info["ratio"]`` (this benchmark / its ``extra_info["baseline"]``: ours / a peer,
analytic / finite differences, ...).  Absolute times differ between machines; these
ratios much less, so runs from every machine folder are put in one history, ordered by
their date.

The rule: every ratio is "this / its baseline"; lower is better when "this" is ours
(ours / a peer, ``bfgs`` / ``newton``) and higher when it is a foil or a peer against ours
(finite differences / analytic).  The run stores which, as ``extra_info["better"]``
(``"lower"`` or ``"higher"``, from :func:`better_direction`; ``"lower"`` when absent).  A
ratio *worsened* when it moved the wrong way by more than ``--threshold`` (default 0.25,
i.e. 25 %) relative to the reference: the first run holding that ratio (``--against
first``, the default) or the previous one (``--against previous``).  Its row is marked
``WORSE``.

Every stored file is checked by structure before it is used (:func:`parse_run`): a list
or string instead of an object, a missing or non-string name or date, an ``extra_info``
that is not an object, a ratio that is not a finite number > 0 (a first ratio of 0 was
taken as a reference that nothing could worsen), a ratio without a baseline, an unknown
``better``, a repeated name: each is one line naming the file, the entry and what was
expected, with exit 2.

Exit codes: 0 no ratio of the latest run worsened, 1 one did (older marked rows are
history and do not fail), 2 a usage error (no stored runs, stored runs none of which
carries a ratio, unreadable or malformed JSON).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from lienewton.models.errors import LieNewtonError


class HistoryError(LieNewtonError):
    """The benchmark storage cannot be read as pytest-benchmark runs (the CLI: exit 2)."""

DEFAULT_DIR = Path(".benchmarks")
# benchmarks of our own code; any other (a peer, a finite-difference foil) is not ours
OURS_PREFIXES = ("test_ours", "test_newton", "test_bfgs")


@dataclass(frozen=True)
class Run:
    """One stored pytest-benchmark run: its file, when, which commit and machine, and its
    ratios keyed by ``fullname / baseline``: (value, "lower" or "higher" is better)."""

    path: Path
    datetime: str
    commit: str
    machine: str
    ratios: dict[str, tuple[float, str]]


@dataclass(frozen=True)
class HistoryRow:
    """A ratio in one run, with the reference it is judged against (None for the first)."""

    run: Run
    key: str
    value: float
    reference: float | None
    change: float | None  # relative change in the direction that is worse, e.g. 0.3 = 30 %
    worse: bool


def better_direction(name: str) -> str:
    """"lower" if a smaller ratio of benchmark ``name`` to its baseline is an improvement (the
    benchmark times our code), else "higher" (a peer or a foil against ours)."""
    return "lower" if name.split("[", 1)[0].startswith(OURS_PREFIXES) else "higher"


MAX_BYTES = 256 * 2**20  # a stored run of the two suites is about 100 kB
BETTER = ("lower", "higher")


def _malformed(path: Path, where: str, got, expected: str) -> HistoryError:
    shown = repr(got)
    shown = shown if len(shown) <= 60 else shown[:57] + "..."
    return HistoryError(f"{path}: {where}: got {shown} ({type(got).__name__}), expected "
                        f"{expected}")  # fmt: skip


def _read(path: Path) -> dict:
    """The parsed JSON object of one stored run (size, encoding and nesting checked)."""
    try:
        if path.stat().st_size > MAX_BYTES:
            raise HistoryError(f"{path}: larger than {MAX_BYTES} bytes; expected a "
                               "pytest-benchmark JSON")  # fmt: skip
        data = json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, ValueError, RecursionError) as exc:  # UnicodeDecodeError: ValueError
        reason = "nested too deeply" if isinstance(exc, RecursionError) else exc
        raise HistoryError(
            f"{path}: expected a pytest-benchmark JSON with a 'benchmarks' list ({reason})"
        ) from None
    if not isinstance(data, dict):
        raise _malformed(path, "the file", data, "a JSON object with a 'benchmarks' list")
    return data


def parse_run(path: Path, data: dict) -> Run | None:
    """One stored run, every field it uses checked by structure; None if it has no ratio.

    A pytest-benchmark JSON is an object with ``benchmarks`` (a list of objects, each with a
    string ``fullname`` or ``name`` and an optional ``extra_info`` object) and a
    ``datetime`` string; ``commit_info``, if present, is an object (``id`` a string or
    null, ``dirty`` a boolean).  A benchmark that names a ``baseline`` (a non-empty string)
    must give a ``ratio`` that is a finite number > 0 (a ratio of two medians of positive
    times: 0, a negative number, NaN or a boolean is a corrupt record, never a reference)
    and ``better``, if present, ``"lower"`` or ``"higher"``; a ratio without a baseline is
    refused too.  A name repeated within one run is refused (its two ratios would be one).

    Raises:
        HistoryError: ``"<file>: <where>: got …, expected …"``.
    """
    benchmarks = data.get("benchmarks")
    if not isinstance(benchmarks, list):
        raise _malformed(path, "key 'benchmarks'", benchmarks,
                         "a pytest-benchmark JSON with a 'benchmarks' list")  # fmt: skip
    stamp = data.get("datetime")
    if not isinstance(stamp, str) or not stamp:
        raise _malformed(path, "key 'datetime'", stamp, "an ISO date string (runs are ordered "
                         "by it)")  # fmt: skip
    commit = data.get("commit_info", {})
    if commit is None:
        commit = {}
    if not isinstance(commit, dict):
        raise _malformed(path, "key 'commit_info'", commit, "an object")
    cid, dirty = commit.get("id"), commit.get("dirty", False)
    if not (cid is None or isinstance(cid, str)) or not isinstance(dirty, bool):
        raise _malformed(path, "key 'commit_info'", commit,
                         "an object with 'id' a string or null and 'dirty' true/false")
    ratios: dict[str, tuple[float, str]] = {}
    for i, b in enumerate(benchmarks):
        where = f"benchmarks[{i}]"
        if not isinstance(b, dict):
            raise _malformed(path, where, b, "an object")
        name = b.get("fullname", b.get("name"))
        if not isinstance(name, str) or not name:
            raise _malformed(path, f"{where}.fullname", name, "the benchmark's name (a string)")
        info = b.get("extra_info")
        if info is None:
            info = {}
        if not isinstance(info, dict):
            raise _malformed(path, f"{where}.extra_info", info, "an object")
        ratio, base = info.get("ratio"), info.get("baseline")
        if ratio is None and base is None:
            continue
        if not isinstance(base, str) or not base:
            raise _malformed(path, f"{where}.extra_info.baseline", base,
                             "the name of the benchmark the ratio divides by")  # fmt: skip
        if isinstance(ratio, bool) or not isinstance(ratio, int | float) or not (
            math.isfinite(ratio) and ratio > 0
        ):
            raise _malformed(path, f"{where}.extra_info.ratio", ratio,
                             "a finite ratio of medians > 0")  # fmt: skip
        better = info.get("better", "lower")
        if better not in BETTER:
            raise _malformed(path, f"{where}.extra_info.better", better, "'lower' or 'higher'")
        key = f"{name} / {base}"
        if key in ratios:
            raise _malformed(path, f"{where}.fullname", name, "a name not repeated in the run")
        ratios[key] = (float(ratio), better)
    if not ratios:
        return None
    commit_id = (cid or "")[:10] + ("+dirty" if dirty else "")
    return Run(path, stamp, commit_id or "-", path.parent.name, ratios)


def stored(folder: Path) -> list[Path]:
    """The pytest-benchmark run files under ``folder`` (``<machine>/NNNN_*.json``), sorted."""
    return sorted(p for p in folder.glob("*/[0-9][0-9][0-9][0-9]_*.json") if p.is_file())


def load_runs(folder: Path) -> list[Run]:
    """Every stored run under ``folder`` with at least one ratio, oldest first (never
    empty: a gate must not pass on nothing).

    Raises:
        HistoryError: the folder holds no stored runs, or runs of which none carries a
            ratio, or a file is not a pytest-benchmark JSON (naming the file, the entry and
            what was expected: :func:`parse_run`).
    """
    paths = stored(folder)
    if not folder.is_dir() or not paths:
        raise HistoryError(
            f"{folder}: expected pytest-benchmark runs <machine>/NNNN_*.json (run "
            "`python -m pytest tests/bench --benchmark-only --benchmark-autosave`), found none"
        )
    runs = [r for r in (parse_run(p, _read(p)) for p in paths) if r is not None]
    if not runs:  # a gate must not pass on nothing
        raise HistoryError(
            f"{folder}: {len(paths)} stored run{'s' if len(paths) != 1 else ''} but none "
            "carried a ratio (extra_info 'ratio' and 'baseline', which tests/bench stores); "
            "expected at least one run of `python -m pytest tests/bench --benchmark-only "
            "--benchmark-autosave`, so that there is a ratio to judge"
        )
    # file numbers restart in every machine folder; the run's date orders them all
    runs.sort(key=lambda r: (r.datetime, str(r.path)))
    return runs


def history(runs: list[Run], threshold: float, against: str = "first") -> list[HistoryRow]:
    """One row per run per ratio, judged against the first or the previous run holding it."""
    if against not in ("first", "previous"):
        raise HistoryError(f"--against: expected 'first' or 'previous', got {against!r}")
    if not (threshold >= 0 and math.isfinite(threshold)):
        raise HistoryError(f"--threshold: expected a non-negative number, got {threshold}")
    first: dict[str, float] = {}
    previous: dict[str, float] = {}
    rows = []
    for run in runs:
        for key, (value, better) in sorted(run.ratios.items()):
            ref = (first if against == "first" else previous).get(key)
            change = worse = None
            if ref is not None and ref > 0:
                # relative change in the direction that is worse for this ratio
                change = (value - ref) / ref if better == "lower" else (ref - value) / ref
                worse = change > threshold
            rows.append(HistoryRow(run, key, value, ref, change, bool(worse)))
            first.setdefault(key, value)
            previous[key] = value
    return rows


def format_rows(rows: list[HistoryRow]) -> str:
    """A plain-text table of ``rows``."""
    head = f"{'date':19s}  {'commit':16s}  {'machine':24s}  {'ratio':>9s}  {'vs ref':>8s}      name"
    lines = [head]
    for r in rows:
        change = "" if r.change is None else f"{r.change:+.1%}"
        flag = "WORSE" if r.worse else ""
        lines.append(
            f"{r.run.datetime[:19]:19s}  {r.run.commit:16s}  {r.run.machine[:24]:24s}  "
            f"{r.value:9.4g}  {change:>8s}  {flag:5s} {r.key}"
        )
    return "\n".join(lines)
