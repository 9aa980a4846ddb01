"""Inputs the hostile-input tests edit (a finished one-run sweep with its companions, solve
records written back with some keys changed) and the command line they are given to."""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

from lienewton.harness.cli.app import main
from lienewton.harness.sweep import run as sweeps

NEWTON = 'name = "a"\nproblems = ["two_link"]\nsolvers = ["newton"]\n'


def finished_sweep(folder: Path) -> Path:
    """Run the one-run sweep :data:`NEWTON` (Newton on the two-link, converged) in
    ``folder``; its results.csv."""
    (folder / "a.toml").write_text(NEWTON)
    out = folder / "results.csv"
    sweeps.run_sweep(sweeps.load_sweep(folder / "a.toml"), out, progress=False, record=False)
    return out


def copy_pair(results: Path, folder: Path) -> Path:
    """A copy of a results CSV and its iterations CSV in ``folder``; the copy's results."""
    folder.mkdir(parents=True, exist_ok=True)
    for src in (results, sweeps.companions(results)["iterations"]):
        shutil.copy(src, folder / src.name)
    return folder / results.name


def write_record(path: Path, rec: dict, **changes) -> Path:
    """``rec`` with ``changes`` (key -> value) written to ``path`` as a record would be."""
    rec = copy.deepcopy(rec)
    rec.update(changes)
    path.write_text(json.dumps(rec))
    return path


def run(capsys, *argv) -> tuple[int, str, str]:
    """``lienewton *argv`` in-process: (exit code, stdout, stderr)."""
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def refused(code: int, out: str, err: str, message: str) -> None:
    """Exit 2, nothing on stdout, and exactly the one line ``lienewton: error: <message>``."""
    assert (code, out) == (2, ""), (code, out, err)
    assert err == f"lienewton: error: {message}\n", err
