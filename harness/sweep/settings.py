"""What each run of a sweep ran with, kept beside its CSV so that ``--resume`` can tell an
edited sweep file (``settings.json``; :func:`lienewton.harness.sweep.store.companions`).

A run id names a grid point (problem, solver, spline, quadrature, seed, starts), not the
settings outside it: ``tol``, ``criterion``, ``max_iter``, ``max_time``, ``perturbation``
and the solver's ``[options]``, nor the problem's own definition (its TOML keys) and its
model file.  Editing any of those between a run and its resume would mix rows of two
sweeps in one CSV under the same ids.  So the sweep writes, before its first run, each
run's settings and each problem's definition (every field of
:class:`lienewton.models.problem.Problem` but the paths, as text) with the SHA-256 of its
model file; ``--resume`` compares them for the runs already in the CSV and refuses a
difference by run, key and both values, before anything on disk changes.

Not covered: files the model file includes (meshes, ``<include>``), and a solver plugin's
code; a CSV written before this record existed is resumed unchecked, with a log line.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from lienewton.harness.output import file_sha256
from lienewton.harness.report.folder import atomic_write_text
from lienewton.harness.sweep.spec import RunSpec, SweepError

FORMAT = 1
# The problem's fields that say where it came from, not what it is: moving a sweep's
# folder must not make its resume refuse.
_PLACES = ("source", "mjcf", "mjb")


def problem_record(problem) -> dict[str, str]:
    """A problem's definition as field -> text, with ``model_sha256`` of its model file
    (of the MJB bytes for an in-memory model; ``"unreadable"`` if the file cannot be read,
    which the run itself then reports)."""
    out = {f.name: repr(getattr(problem, f.name)) for f in dataclasses.fields(problem)
           if f.name not in _PLACES}  # fmt: skip
    digest = (file_sha256(problem.mjcf) if problem.mjb is None
              else hashlib.sha256(problem.mjb).hexdigest())  # fmt: skip
    out["model_sha256"] = digest or "unreadable"
    return out


def run_record(spec: RunSpec) -> dict[str, str]:
    """A run's settings outside its run id, as key -> text (the sweep file's key names)."""
    return {
        "problem": spec.problem.name,
        "tol": repr(spec.tol),
        "criterion": repr(spec.criterion),
        "max_iter": repr(spec.max_iter),
        "max_time": repr(spec.max_time),
        "perturbation": repr(spec.perturbation),
        "options": repr(dict(spec.options)),
    }


def record(specs: Iterable[RunSpec]) -> dict[str, Any]:
    """The whole record of a sweep's runs (what :func:`write` stores)."""
    specs = list(specs)
    # one record (and one read of its model file) per problem, not per run of the grid
    unique = {s.problem.name: s.problem for s in specs}
    problems = {name: problem_record(p) for name, p in unique.items()}
    return {"format": FORMAT, "problems": problems,
            "runs": {s.run_id: run_record(s) for s in specs}}  # fmt: skip


def read(path: Path) -> dict[str, Any] | None:
    """The stored record, or None when there is none.

    Raises:
        SweepError: the file is not a record this module wrote.
    """
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise SweepError(f"{path}: not a sweep settings record ({type(exc).__name__}: "
                         f"{exc}); expected the JSON `lienewton sweep` writes beside its CSV "
                         "(delete it to resume without the check)") from None  # fmt: skip
    ok = (isinstance(data, dict) and data.get("format") == FORMAT
          and isinstance(data.get("problems"), dict) and isinstance(data.get("runs"), dict))
    if not ok:
        raise SweepError(f"{path}: not a sweep settings record of format {FORMAT}; expected "
                         "the JSON `lienewton sweep` writes beside its CSV (delete it to "
                         "resume without the check)")  # fmt: skip
    return data


def check(path: Path, specs: Iterable[RunSpec], done: set[str], source: str) -> bool:
    """Refuse a resume whose runs already in the CSV (``done``) ran with other settings.

    Returns:
        False when there is no record to check against (a CSV from before it existed).

    Raises:
        SweepError: naming the first differing run, key and both values.
    """
    stored = read(path)
    if stored is None:
        return False
    now = record(s for s in specs if s.run_id in done)
    for rid in sorted(now["runs"]):
        was = stored["runs"].get(rid)
        if not isinstance(was, dict):
            raise SweepError(f"{path}: --resume: run {rid!r} is in the CSV but not in its "
                             "settings record; expected the record the sweep wrote with it "
                             "(delete it to resume without the check)")  # fmt: skip
        diff = _first_difference(was, now["runs"][rid])
        if diff is None:
            name = now["runs"][rid]["problem"]
            diff = _first_difference(stored["problems"].get(name, {}), now["problems"][name])
            if diff is not None:
                diff = (f"problem {name!r}: {diff[0]}", diff[1], diff[2])
        if diff is not None:
            key, old, new = diff
            raise SweepError(
                f"{path}: --resume: run {rid!r} ran with {key} = {old}; the sweep {source} "
                f"now gives {new}. Expected the settings its runs ran with: restore them, "
                "or give the edited sweep another --out (or --force to start it anew)")
    return True


def _first_difference(was: dict, now: dict) -> tuple[str, str, str] | None:
    for key in sorted(set(was) | set(now)):
        if was.get(key) != now.get(key):
            return key, str(was.get(key, "(not set)")), str(now.get(key, "(not set)"))
    return None


def write(path: Path, specs: Iterable[RunSpec]) -> None:
    """Store the record of ``specs``, atomically (a temporary file, then a rename)."""
    atomic_write_text(path, json.dumps(record(specs), indent=1, sort_keys=True))
