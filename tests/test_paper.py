"""`lienewton paper`, end to end in-process: the report it writes, number by number."""

from __future__ import annotations

import contextlib
import io
import math

import pandas as pd
import pytest
from paperchecks import NEWTON_J, check_results

from lienewton.harness.cli import app as cli
from lienewton.harness.cli import common
from lienewton.harness.cli import paper as paper_cmd

# A budget no run reaches: every outcome below is decided by the runs' iteration caps and
# tolerances, never by the machine's load (at load 5-9 the rower's Newton run hit the 5 s
# of --quick after 13 iterations, and four tests here failed).  The foils keep their own
# caps (report.FOIL_BUDGETS), so steepest descent may stop at either; the tests accept both.
NO_BUDGET = "1e6"


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    """(report folder, exit code, stdout) of `lienewton paper --quick --budget 1e6`."""
    out = tmp_path_factory.mktemp("paper") / "paper"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = cli.main(["paper", "--quick", "--budget", NO_BUDGET, "--out", str(out)])
    return out, code, buf.getvalue()


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_exit_status_and_stdout(paper):
    out, code, stdout = paper
    assert code == 0
    assert f"summary: {out / 'summary.md'}" in stdout
    assert "Algorithm" in stdout and "Iterations" in stdout and "Status" in stdout
    newtons = [line for line in stdout.splitlines() if line.startswith("newton ")]
    # columns: algorithm, iterations, time, J, |g|, status, the harness stationarity measure
    assert len(newtons) == 3 and all(line.split()[5] == "converged" for line in newtons)
    assert math.isclose(float(newtons[0].split()[3]), NEWTON_J, rel_tol=1e-6)
    assert "closed_chain: 3 joints" in stdout and "rower: 5 joints" in stdout
    assert "not yet supported" not in stdout


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_results_every_problem_solved_by_newton(paper):
    check_results(paper[0])


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_summary_mentions_every_problem_and_the_paper(paper):
    out, _, _ = paper
    text = (out / "summary.md").read_text(encoding="utf-8")
    for name in paper_cmd.PAPER_PROBLEMS:
        assert f"## {name}" in text
    newton_row = next(line for line in text.splitlines() if line.startswith("| newton |"))
    cells = [c.strip() for c in newton_row.strip("|").split("|")]
    assert cells[1] == "10" and cells[5] == "converged"
    assert math.isclose(float(cells[3]), NEWTON_J, rel_tol=1e-6)
    assert "**Not yet supported:**" not in text
    assert "not validated" not in text
    # every problem's best converged run is replayed in MuJoCo; the loops with stiff solref
    assert text.count("### MuJoCo validation (") == 3
    assert text.count("loop residual max") == 4  # closed_chain and rower, dt and dt/2
    # the validation of the best converged solution (newton)
    # stage-time torques: the two-link replay is third order (3.05 measured; the cubic
    # spline's third derivative jumps at the knots), no longer the midpoint rule's 2.0
    assert "### MuJoCo validation (newton)" in text and "observed order: 3.0" in text
    # the side-by-side with the paper: its numbers next to ours
    assert "## Comparison with the paper" in text
    row = next(line for line in text.splitlines()
               if line.startswith("| two_link | Modified Newton |"))  # fmt: skip
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2:4] == ["13", "1.1"] and cells[5] == "10" and cells[7] == "converged"
    table_i = {
        "Steepest descent": ("200+", "58.184"),
        "Modified Newton": ("7", "6.94"),
        "BFGS quasi-Newton": ("18", "4.086"),
    }
    for label, (its, secs) in table_i.items():
        row = next(line for line in text.splitlines()
                   if line.startswith(f"| closed_chain | {label} |"))  # fmt: skip
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[2:4] == [its, secs] and cells[7] != "not yet supported"
        if label == "Modified Newton":
            assert cells[7] == "converged" and int(cells[5]) > 0
    row = next(line for line in text.splitlines()
               if line.startswith("| rower | BFGS quasi-Newton |"))  # fmt: skip
    assert "| 38 | 54.43 |" in row and "not yet supported" not in row


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_recording_and_plots_exist(paper):
    from rerun.chunk import RrdReader

    out, _, _ = paper
    rrd = out / "recording.rrd"
    assert rrd.stat().st_size > 10_000
    entities = {chunk.entity_path for chunk in RrdReader(rrd).stream()}
    for solver in paper_cmd.QUICK_SOLVERS:
        assert f"/convergence/two_link/{solver}/J" in entities
    assert {"/two_link/plan/link2", "/two_link/replay/link2"} <= entities
    for kind in ("convergence", "torques", "snapshots"):
        assert (out / f"{kind}_two_link.png").stat().st_size > 5_000
    for name in ("closed_chain", "rower"):
        for kind in ("convergence", "torques", "snapshots"):
            assert (out / f"{kind}_{name}.png").stat().st_size > 5_000
        for kind in ("plan", "replay"):
            assert any(e.startswith(f"/{name}/{kind}/") for e in entities), (name, kind)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_existing_report_needs_force_and_budget_exhaustion_shows(paper, capsys):
    out, _, _ = paper
    assert cli.main(["paper", "--quick", "--out", str(out)]) == common.ERROR_EXIT
    assert "already exists" in capsys.readouterr().err
    # a budget too small for anything after the evaluations at x0, on any machine (0.02 s
    # was too small for steepest descent's iterations only as long as the machine was slow)
    assert cli.main(["paper", "--quick", "--force", "--budget", "1e-6", "--out", str(out)]) == 0
    capsys.readouterr()
    df = pd.read_csv(out / "results.csv")
    sd = df[(df.problem == "two_link") & (df.solver == "steepest_descent")].iloc[0]
    assert sd.status == "budget_exhausted" and not sd.converged
    assert sd.iterations < 500 and math.isfinite(sd.best_cost) and sd.best_cost <= sd.cost
    text = (out / "summary.md").read_text(encoding="utf-8")
    row = next(line for line in text.splitlines() if line.startswith("| steepest_descent |"))
    assert "| budget_exhausted |" in row and f"{sd.best_cost:.10g}" in row


def test_bad_budget_is_a_usage_error(tmp_path, capsys):
    assert cli.main(["paper", "--budget", "-1", "--out", str(tmp_path / "x")]) == common.ERROR_EXIT
    assert "--budget" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
