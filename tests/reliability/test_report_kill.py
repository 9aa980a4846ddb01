"""`report --force` killed at every step of its writes (issue 22): each time the folder is the
old report whole or the new one whole.

A subprocess writes a two-solver report over a one-solver one with ``force=True``, counting
every file-system step of the writer (each file written into the staging folder, the link
of the user's own file, the manifest, the exchange, the removal of the old folder), and
SIGKILLs itself just before step k, for every k.  It imports, builds and solves once, then
forks one writer per k, each on its own copy of the old report (the fork is the process
that is killed; its parent only waits), so the imports are not paid once per step.  After
each kill the folder must be, byte for byte, the old report (with the user's file), or the
new report whole: exactly the files its manifest lists, each with the SHA-256 it lists, the
new runs in results.csv, and the user's file.  The outcome must be "old" exactly when the
kill came before the exchange.  No step is timed: the kill points are counted, so the test
does not depend on load.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pandas as pd
import pytest

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness.report import folder as reports
from lienewton.models.problem import load_problem

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.slow, pytest.mark.timeout(2400)]

WRITER = textwrap.dedent("""
    import json, os, shutil, signal, sys
    from pathlib import Path
    from lienewton import solvers
    from lienewton.dynamics.build import build
    from lienewton.harness.report import folder, staging
    from lienewton.models.problem import load_problem

    # argv: the old report, then the work folder: k/report is written with a kill before
    # step k (0: never), the steps of the unkilled write go to 0/steps.txt
    pristine, work = Path(sys.argv[1]), Path(sys.argv[2])
    steps, kill_at = [], [0]

    def hook(module, name):
        step = getattr(module, name)

        def counted(*args, **kwargs):
            steps.append(name)
            if len(steps) == kill_at[0]:
                os.kill(os.getpid(), signal.SIGKILL)
            return step(*args, **kwargs)

        setattr(module, name, counted)

    for module, name in ((folder, "_write_frame"), (folder, "_write_png"),
                         (folder, "write_recording"), (folder, "_write_text"),
                         (staging, "_link"), (staging, "write_manifest"),
                         (staging, "exchange"), (staging, "_remove_tree")):
        hook(module, name)
    built = build(load_problem("two_link"))
    runs = [(s, solvers.minimize(built.objective, method=s, max_iter=200))
            for s in ("newton", "bfgs")]

    def write(name, k, copy=True):
        # work/name/report, killed before step k (0: never): its exit code
        out = work / name / "report"
        if copy:
            shutil.copytree(pristine, out)
        pid = os.fork()
        if pid == 0:  # the writer
            kill_at[0] = k
            writer = folder.ReportWriter(out, force=True)
            writer.add_problem("two_link", built, runs)
            writer.write()
            (work / name / "steps.txt").write_text(" ".join(steps))
            os._exit(0)
        _, status = os.waitpid(pid, 0)
        return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)

    def staged(name):
        return [p.name for p in (work / name).iterdir() if folder.TMP_MARK in p.name]

    codes = {0: write("0", 0)}
    n = len((work / "0" / "steps.txt").read_text().split()) if codes[0] == 0 else 0
    codes.update((k, write(str(k), k)) for k in range(1, n + 1))
    # a staging folder left by a killed writer is removed by the next write
    again = [write("again", 3), staged("again")]
    again += [write("again", 0, copy=False), staged("again")]
    print(json.dumps(dict(codes=codes, again=again)))
""")


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _write_all(pristine: Path, work: Path) -> dict:
    run = subprocess.run([sys.executable, "-c", WRITER, str(pristine), str(work)],
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True,
                         text=True, timeout=900)  # fmt: skip
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1])


def _outcome(out: Path, old: dict[str, bytes]) -> str:
    """ "old" or "new" if the folder is one of the two whole, else an AssertionError."""
    now = _snapshot(out)
    assert not [n for n in now if reports.TMP_MARK in n]
    assert now["notes.txt"] == b"the user's own notes"
    if now.get(reports.MANIFEST) == old[reports.MANIFEST]:
        assert now == old
        return "old"
    manifest = json.loads(now[reports.MANIFEST])
    assert set(now) == set(manifest["files"]) | {reports.MANIFEST, "notes.txt"}
    for name, digest in manifest["files"].items():
        assert hashlib.sha256(now[name]).hexdigest() == digest, name
    assert pd.read_csv(out / "results.csv").solver.tolist() == ["newton", "bfgs"]
    return "new"


def test_report_force_killed_at_every_step_leaves_one_whole_report(tmp_path):
    out = tmp_path / "report"
    built = build(load_problem("two_link"))
    earlier = reports.ReportWriter(out)
    earlier.add_problem("two_link", built, [("newton", solvers.minimize(built.objective))])
    earlier.write()
    (out / "notes.txt").write_bytes(b"the user's own notes")
    old = _snapshot(out)
    pristine = tmp_path / "pristine"
    shutil.copytree(out, pristine)

    work = tmp_path / "work"
    done = _write_all(pristine, work)
    codes = {int(k): c for k, c in done["codes"].items()}
    assert codes[0] == 0  # never killed: the list of steps
    steps = (work / "0" / "steps.txt").read_text().split()
    assert _outcome(work / "0" / "report", old) == "new"
    assert steps.count("exchange") == 1 and steps.count("_link") == 1
    swap = steps.index("exchange") + 1  # the 1-based step that swaps the folders
    assert len(steps) >= 10, steps
    assert sorted(codes) == list(range(len(steps) + 1))
    seen = []
    for k in range(1, len(steps) + 1):
        assert codes[k] == -signal.SIGKILL, (k, codes[k])
        outcome = _outcome(work / str(k) / "report", old)
        assert outcome == ("old" if k <= swap else "new"), (k, steps[k - 1], outcome)
        seen.append(outcome)
    assert {"old", "new"} == set(seen) and len(seen) >= 10
    # a staging folder left by a killed writer is removed by the next write
    killed, left, rewritten, left_after = done["again"]
    assert killed == -signal.SIGKILL and len(left) == 1, (killed, left)
    assert rewritten == 0 and left_after == [], (rewritten, left_after)
    assert _outcome(work / "again" / "report", old) == "new"
