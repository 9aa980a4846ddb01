"""The README's Benchmarks figures are the recorded `lienewton bench` run's (docs/record/bench/).

Every number in the value column of the README's Benchmarks table, and the run's wall time
quoted above it, must be a figure of ``bench.csv`` (a ratio, a median, a count or a number
in a note), rounded to as many significant digits as the README prints (from the value
itself or from ``summary.md``'s four significant digits, which the README copies).  Regenerating the
record (``lienewton bench --out docs/record/bench --force``) without copying its figures
into the README fails this test.
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "docs" / "record" / "bench"
NUMBER = re.compile(r"(?<![\w.])[-−]?\d+(?:\.\d+)?(?:e[-−+]?\d+)?(?![\w.])")


def _benchmarks_section() -> str:
    return (ROOT / "README.md").read_text().split("\n## Benchmarks\n", 1)[1].split("\n## ", 1)[0]


def _value_cells(section: str) -> list[str]:
    """The second column of the section's table, header and rule excluded."""
    rows = [line for line in section.splitlines() if line.startswith("|")]
    assert len(rows) > 2, "the README's Benchmarks section has no table"
    return [[c.strip() for c in row.strip("|").split("|")][1] for row in rows[2:]]


def _significant(text: str) -> int:
    mantissa = text.lstrip("-−").split("e")[0].replace(".", "").lstrip("0")
    return max(1, len(mantissa))


def _record_values() -> list[float]:
    values = []
    with (RECORD / "bench.csv").open() as f:
        for row in csv.DictReader(f):
            for key in ("ratio", "seconds", "iterations", "x", "cost"):
                if row[key]:
                    values.append(float(row[key]))
            if row["seconds"]:  # the README quotes some medians in ms
                values.append(float(row["seconds"]) * 1e3)
            values += [float(m.replace("−", "-")) for m in NUMBER.findall(row["note"])]
    return [v for v in values if math.isfinite(v)]


def _rounded(v: float, digits: int) -> float:
    return float(f"{v:.{digits}g}")


def _in_record(text: str, values: list[float]) -> bool:
    """Whether ``text`` is a value of the record at its precision, rounded from the value or
    from summary.md's four significant digits (the README copies summary.md)."""
    target = float(text.replace("−", "-"))
    digits = _significant(text)
    want = _rounded(target, digits)
    return any(want in (_rounded(v, digits), _rounded(_rounded(v, 4), digits)) for v in values)


def test_readme_benchmarks_table_is_the_recorded_run():
    section = _benchmarks_section()
    values = _record_values()
    missing = []
    for cell in _value_cells(section):
        for number in NUMBER.findall(cell.replace("≥", " ").replace("≤", " ")):
            if not _in_record(number, values):
                missing.append(f"{number} (in {cell!r})")
    assert not missing, "README Benchmarks figures not in docs/record/bench/bench.csv: " + (
        ", ".join(missing)
    )


def test_readme_benchmarks_wall_time_is_the_recorded_run():
    section = _benchmarks_section()
    took = re.search(r"Took (\d+) s\.", (RECORD / "summary.md").read_text())
    assert took, "docs/record/bench/summary.md does not say how long the run took"
    assert f"{took.group(1)} s" in section, "the README's bench wall time is not the record's"


def test_the_check_catches_a_figure_not_in_the_record():
    """The rounding rule: 0.0537 is 0.05369 at three digits, 0.0321 is summary.md's 0.03205
    at three; 0.0538 is neither."""
    values = [0.05369, 249.6, 2.273e-16, 0.032047]
    assert _in_record("0.0537", values) and _in_record("250", values)
    assert _in_record("0.0321", values) and _in_record("0.032", values)
    assert _in_record("2.3e-16", values)
    assert not _in_record("0.0538", values) and not _in_record("2.4e-16", values)
