"""Hostile input, round 4, on the command line: a claimed convergence the harness does not
bear out exits 1, Ctrl-C is one line, an environment variable is checked whether or not
anything compiles, an empty ``--solvers`` entry is refused, a badly scaled cost keeps a
finite gradient norm, and refinement notes no option the user did not give."""

from __future__ import annotations

import contextlib
import io
import json
import re
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from lienewton.harness.cli import app as cli
from lienewton.harness.cli import solve as solve_cli
from lienewton.harness.validation.stationarity import projected_residual
from lienewton.solvers.tracker import safe_norm

ROOT = Path(__file__).resolve().parents[1]


def _main(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def _two_link(folder: Path, extra: str = "") -> Path:
    shutil.copy(ROOT / "models" / "two_link.xml", folder / "two_link.xml")
    path = folder / "two_link.toml"
    path.write_text((ROOT / "models" / "two_link.toml").read_text() + extra)
    return path


def test_a_claim_the_harness_check_does_not_bear_out_exits_1():
    # scipy's own test at gtol 1e10 stops at the guess, J 10⁵ × the optimum's
    code, out, err = _main("solve", "two_link", "--solver", "scipy_trust_exact",
                           "--option", "gtol=1e10")  # fmt: skip
    assert code == 1
    assert re.search(r"^status:\s+converged \(scipy trust-exact's own test", out, re.M)
    assert "NOT stationary: the method claims converged above the tolerance" in out
    assert err.count("\n") == 1 and err.startswith(
        "lienewton: two_link: scipy_trust_exact claims converged, but the harness check finds "
        "the point not stationary (‖pg‖ ")
    assert err.rstrip().endswith("; exit 1")
    code, out, err = _main("solve", "two_link", "--solver", "scipy_trust_exact",
                           "--option", "gtol=1e10", "--json")  # fmt: skip
    record = json.loads(out)
    assert code == 1 and record["converged"] is True  # the method's claim, as recorded
    assert record["stationarity"]["stationary"] is False
    assert _main("solve", "two_link", "--solver", "scipy_trust_exact")[0] == 0  # confirmed


def test_ctrl_c_is_one_line_and_exit_130(monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(solve_cli, "_run", interrupted)
    code, out, err = _main("solve", "two_link")
    assert (code, out, err) == (130, "", "lienewton: interrupted\n")
    with pytest.raises(KeyboardInterrupt):  # --debug keeps the traceback
        _main("--debug", "solve", "two_link")


def test_compile_jobs_is_checked_when_the_cache_is_warm(monkeypatch):
    monkeypatch.setenv("LIENEWTON_COMPILE_JOBS", "abc")
    code, out, err = _main("solve", "two_link")
    assert (code, out) == (2, "")
    assert err == "lienewton: error: $LIENEWTON_COMPILE_JOBS: got 'abc', expected 1 or 2\n"


@pytest.mark.parametrize("argv", [
    ("compare", "two_link", "--solvers", "newton,,bfgs"),
    ("compare", "two_link", "--solvers", "newton,"),
    ("report", "two_link", "--solvers", "newton,,bfgs", "--out", "{tmp}/r"),
    ("info", ROOT / "models" / "two_link.xml", "--ignore", "frictionloss,"),
], ids=["compare", "trailing", "report", "info"])
def test_an_empty_name_in_a_list_is_refused(argv, tmp_path):
    code, out, err = _main(*(str(a).replace("{tmp}", str(tmp_path)) for a in argv))
    assert code == 2 and out == "" and err.count("\n") == 1
    assert re.fullmatch(r"lienewton: error: --(solvers|ignore): entry 2 of '[^']*' is empty; "
                        r"expected comma-separated names\n", err), err
    assert not (tmp_path / "r").exists()


def test_a_finite_gradient_of_a_badly_scaled_cost_has_a_finite_norm(tmp_path):
    v = np.array([3e301, -4e301, 0.0])
    assert safe_norm(v) == pytest.approx(5e301, rel=1e-15)
    assert projected_residual(np.zeros(3), v, np.full(3, -np.inf), np.full(3, np.inf)) == (
        pytest.approx(5e301, rel=1e-15))
    assert safe_norm(np.zeros(2)) == 0.0 and np.isnan(safe_norm(np.array([np.nan, 1.0])))
    problem = _two_link(tmp_path, "\n[cost]\nweights = { elbow = 1e300 }\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's overflow in the squares used to leak
        code, out, err = _main("solve", problem)
    assert code == 0, err
    g = re.search(r"^‖g‖:\s+(\S+)", out, re.M).group(1)
    assert np.isfinite(float(g))
    assert re.search(r"^harness check: ‖pg‖ \S+ \(tol \S+\): stationary$", out, re.M), out


def test_refinement_notes_no_option_the_user_did_not_give():
    code, out, _ = _main("solve", "two_link", "--refine", "1e-3", "--json")
    assert code == 0 and "warm_start" not in out


def test_a_run_that_converges_where_it_starts_says_so():
    code, out, _ = _main("solve", "two_link", "--tol", "1e5")
    assert code == 0 and re.search(r"^iterations:\s+0$", out, re.M)
    assert re.search(r"^note: converged at the initial guess \(0 iterations\): its ‖pg‖ \S+ "
                     r"already meets ‖pg‖ ≤ 100000 \(absolute\); a smaller --tol asks for "
                     r"more$", out, re.M), out
    code, out, err = _main("solve", "two_link", "--tol", "1e5", "--json")
    assert code == 0 and json.loads(out)["notes"][0].startswith("converged at the initial")
    assert err.startswith("note: converged at the initial guess")
    code, out, _ = _main("solve", "two_link")
    assert code == 0 and "converged at the initial guess" not in out
