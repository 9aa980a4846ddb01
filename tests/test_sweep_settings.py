"""``lienewton sweep --resume`` against an edited sweep: the settings record
(harness/sweep/settings.py, ``settings.json`` beside the CSV) refuses a finished run whose
settings outside its run id changed, by run, key and both values, and changes nothing."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from lienewton.harness.cli import app as cli
from lienewton.harness.sweep import run as sweeps

ROOT = Path(__file__).resolve().parents[1]
RUN = "two_link|newton|m7|k3|q10|s0"
SWEEP = """
name = "edited"
problems = ["problem/two_link.toml"]
solvers = ["newton"]
control_points = [7]
seeds = [0, 1]
tol = 1e-2
max_iter = 25
"""


def sweep_cli(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main(["sweep", *map(str, argv), "--quiet", "--no-report", "--no-record"])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture
def done(tmp_path, capsys) -> Path:
    """A folder with the sweep file, its problem and model, and the finished sweep's CSV."""
    (tmp_path / "problem").mkdir()
    for name in ("two_link.toml", "two_link.xml"):
        shutil.copy(ROOT / "models" / name, tmp_path / "problem" / name)
    (tmp_path / "sweep.toml").write_text(SWEEP)
    code, out, err = sweep_cli(capsys, tmp_path / "sweep.toml", "--out", tmp_path / "r.csv")
    assert code == 0, err
    return tmp_path


def files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def test_the_record_holds_every_run_and_a_resume_of_the_same_sweep_runs_nothing(done, capsys):
    record = json.loads((done / "r.settings.json").read_text())
    assert set(record["runs"]) == {RUN, RUN[:-1] + "1"}
    assert record["runs"][RUN]["tol"] == "0.01" and record["runs"][RUN]["max_iter"] == "25"
    problem = record["problems"]["two_link"]
    assert problem["t_f"] == "1.0" and len(problem["model_sha256"]) == 64
    assert "source" not in problem and "mjcf" not in problem  # places, not definitions
    code, out, err = sweep_cli(capsys, done / "sweep.toml", "--out", done / "r.csv", "--resume")
    assert code == 0 and "2 runs (0 run now, 2 already done)" in out, err


@pytest.mark.parametrize(("edit", "said"), [
    (lambda d: _sub(d / "sweep.toml", "tol = 1e-2", "tol = 1e-8"),
     f"run {RUN!r} ran with tol = 0.01; the sweep {{sweep}} now gives 1e-08."),
    (lambda d: _sub(d / "sweep.toml", "max_iter = 25", "max_iter = 30"),
     f"run {RUN!r} ran with max_iter = 25; the sweep {{sweep}} now gives 30."),
    (lambda d: _sub(d / "sweep.toml", "max_iter = 25", "max_iter = 25\n[options.newton]\n"
                    "c1 = 0.001"),
     f"run {RUN!r} ran with options = {{}}; the sweep {{sweep}} now gives {{'c1': 0.001}}."),
    (lambda d: _sub(d / "problem/two_link.toml", "t_f = 1.0", "t_f = 1.5"),
     f"run {RUN!r} ran with problem 'two_link': t_f = 1.0; the sweep {{sweep}} now gives 1.5."),
    (lambda d: _sub(d / "problem/two_link.xml", "<mujoco", "<!-- edited -->\n<mujoco"),
     f"run {RUN!r} ran with problem 'two_link': model_sha256 = "),
], ids=["tol", "max_iter", "options", "problem", "model"])
def test_a_resume_of_an_edited_sweep_is_refused_and_changes_nothing(done, capsys, edit, said):
    # A torn last line, as a kill leaves it: the refused resume must not cut it either.
    with open(done / "r.csv", "ab") as fh:
        fh.write(b"two_link|newton|m7")
    edit(done)
    before = files(done)
    code, _, err = sweep_cli(capsys, done / "sweep.toml", "--out", done / "r.csv", "--resume")
    assert code == 2 and err.count("\n") == 1
    assert err.startswith(f"lienewton: error: {done / 'r.settings.json'}: --resume: ")
    assert said.replace("{sweep}", str(done / "sweep.toml")) in err
    assert "another --out" in err and "--force" in err
    assert files(done) == before


def test_a_moved_sweep_folder_resumes(done, tmp_path_factory, capsys):
    moved = tmp_path_factory.mktemp("moved") / "here"
    shutil.copytree(done, moved)
    code, out, err = sweep_cli(capsys, moved / "sweep.toml", "--out", moved / "r.csv", "--resume")
    assert code == 0 and "0 run now, 2 already done" in out, err


def test_a_csv_without_a_record_resumes_unchecked_and_says_so(done, capsys):
    (done / "r.settings.json").unlink()
    _sub(done / "sweep.toml", "tol = 1e-2", "tol = 1e-8")  # not detectable without it
    code, out, err = sweep_cli(capsys, done / "sweep.toml", "--out", done / "r.csv", "--resume")
    assert code == 0 and "0 run now, 2 already done" in out
    assert ("note: r.settings.json was missing beside" in out
            and "the settings of its 2 finished runs were not checked" in out), err
    assert json.loads((done / "r.settings.json").read_text())["runs"][RUN]["tol"] == "1e-08"


@pytest.mark.parametrize("text", ["{not json", '{"format": 99}', '"a string"'])
def test_a_broken_record_is_refused_by_name(done, capsys, text):
    (done / "r.settings.json").write_text(text)
    before = files(done)
    code, _, err = sweep_cli(capsys, done / "sweep.toml", "--out", done / "r.csv", "--resume")
    assert code == 2 and err.count("\n") == 1
    assert f"{done / 'r.settings.json'}: not a sweep settings record" in err
    assert "delete it to resume without the check" in err
    assert files(done) == before


def test_force_rewrites_the_record(done, capsys):
    _sub(done / "sweep.toml", "tol = 1e-2", "tol = 1e-3")
    code, out, err = sweep_cli(capsys, done / "sweep.toml", "--out", done / "r.csv", "--force")
    assert code == 0, err
    record = json.loads((done / "r.settings.json").read_text())
    assert {r["tol"] for r in record["runs"].values()} == {"0.001"}
    assert sweeps.companions(done / "r.csv")["settings"] == done / "r.settings.json"


def _sub(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
