"""Hostile command lines, round three: flags that changed a problem silently, flags that
did nothing, errors that blamed the wrong thing, and foreign output on stdout."""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ci_require import require

from lienewton.harness.cli import app as cli

ROOT = Path(__file__).resolve().parents[1]


def _main(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(list(argv))
    return code, out.getvalue(), err.getvalue()


def _cartpole_spans(tmp_path: Path, spans: int) -> Path:
    text = (ROOT / "models" / "robots" / "cartpole.toml").read_text()
    text = text.replace("spans = 32", f"spans = {spans}")
    assert f"spans = {spans}" in text
    path = tmp_path / "cartpole_spans.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("degree", [4, 5])
def test_degree_flag_keeps_the_files_spans(tmp_path, degree):
    """``[spline] spans = 8, continuity = 1`` with ``--degree``: still 8 spans, each interior
    knot repeated degree − continuity times, so m = 7·(degree − 1) + degree + 1 (before, the
    file's degree-3 count was kept and the spans changed, or the build was refused)."""
    path = _cartpole_spans(tmp_path, 8)
    code, out, _ = _main("solve", str(path), "--degree", str(degree), "--max-iter", "0",
                         "--json")  # fmt: skip
    record = json.loads(out)
    knots = np.asarray(record["knots"])
    inner, counts = np.unique(knots[(knots > 0) & (knots < record["t_f"])], return_counts=True)
    assert record["degree"] == degree and inner.size == 7
    assert set(counts.tolist()) == {degree - 1}
    np.testing.assert_allclose(inner, np.linspace(0, record["t_f"], 9)[1:-1], rtol=0, atol=1e-12)
    m = len(knots) - degree - 1
    assert m == 7 * (degree - 1) + degree + 1
    assert code == 1  # --max-iter 0 does not converge, and says so


def test_spline_flag_errors_name_the_flag(tmp_path):
    code, _, err = _main("solve", "two_link", "--control-points", "0")
    assert code == 2 and "key 'spline.control_points': got 0" in err
    assert "(with --control-points 0 from the command line)" in err
    code, _, err = _main("solve", "two_link", "--degree", "30")
    assert code == 2 and "(with --degree 30 from the command line)" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("command", [["solve", "two_link"],
                                     ["report", "two_link", "--starts", "1"]])
def test_seed_without_starts_is_refused(tmp_path, command):
    extra = ["--out", str(tmp_path / "r")] if command[0] == "report" else []
    code, _, err = _main(*command, "--seed", "5", *extra)
    assert code == 2 and "--seed 5: given with one start" in err
    assert "expected --starts K > 1" in err
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("command", [["compare", "two_link"], ["report", "two_link"]])
def test_a_solver_named_twice_is_refused(tmp_path, command):
    extra = ["--out", str(tmp_path / "r")] if command[0] == "report" else []
    code, _, err = _main(*command, "--solvers", "newton,bfgs,newton", *extra)
    assert code == 2 and "--solvers: 'newton' given more than once" in err
    assert not (tmp_path / "r").exists()


def test_report_quick_with_a_budget_is_refused(tmp_path):
    code, _, err = _main("report", "two_link", "--quick", "--budget", "100", "--out",
                         str(tmp_path / "r"))  # fmt: skip
    assert code == 2 and "--quick with --budget 100" in err and "one of the two" in err
    assert not (tmp_path / "r").exists()


def test_info_names_what_it_was_given(tmp_path):
    code, _, err = _main("info", str(tmp_path))
    assert code == 2 and f"{tmp_path}: a folder; expected a model file" in err
    code, _, err = _main("info", os.devnull)
    assert code == 2 and f"{os.devnull}: not a regular file; expected a model file" in err
    toml = ROOT / "models" / "robots" / "cartpole.toml"
    code, _, err = _main("info", str(toml))
    assert code == 2 and f"{toml}: a problem file; expected a model file" in err
    # the model it points at is the one the problem loads, and info describes it
    model = err.strip().rsplit("lienewton info ", 1)[1]
    assert model == "package:dm-control/dm_control/suite/cartpole.xml"
    code, out, _ = _main("info", model)
    assert code == 0 and "model 'cartpole'" in out


def test_json_stdout_is_one_object_even_with_ipopts_own_log():
    """IPOPT's ``print_level`` writes to the C stdout, past ``sys.stdout``: under ``--json``
    it goes to stderr, and stdout holds the record alone (a subprocess, so that the
    descriptors are real)."""
    require("cyipopt-wheels", "cyipopt")
    p = subprocess.run([sys.executable, "-m", "lienewton", "solve", "two_link", "--solver",
                        "ipopt", "--option", "print_level=5", "--json"],
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert p.returncode == 0, p.stderr
    record = json.loads(p.stdout)  # the whole of stdout: one object
    assert record["solver"] == "ipopt" and record["converged"]
    assert "This is Ipopt version" in p.stderr


def test_a_closed_pipe_ends_quietly():
    """``lienewton solve … | head -1``: the reader is gone before the first line; the
    command stops with the shell's SIGPIPE status and no traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "lienewton", "solve", "two_link"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    proc.stdout.close()  # before the child can print: it is still importing
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == cli.BROKEN_PIPE_EXIT
    assert b"Traceback" not in err and b"BrokenPipe" not in err
