"""A solver plugin installed as a user would install one: tests/plugin_pkg
(``lienewton-example-solver``, scipy's Powell search booked by the Tracker; docs/own_solver.md),
through the command line, a sweep on a two-worker pool and on a Dask LocalCluster, the
sweep's profiles and ``report``; its broken second entry point is listed with its error.
Plus the command-line plumbing the plugins need: ``lienewton solvers``, ``--option``,
``[options.NAME]`` and the harness's own stationarity measure in every row.

CI installs the package (.ci/run, and the README's test command): a missing install fails
here, it is not skipped.
"""

from __future__ import annotations

import importlib.metadata
import json
from pathlib import Path

import dask
import numpy as np
import pytest
from distributed import LocalCluster

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness.cli import app as cli
from lienewton.harness.sweep import run as sweeps
from lienewton.harness.validation.stationarity import measure
from lienewton.models.errors import ProblemError
from lienewton.models.problem import load_problem
from lienewton.solvers import Status

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "tests" / "plugin_pkg"
TOL = 1e-2


@pytest.fixture(scope="module", autouse=True)
def installed():
    try:
        dist = importlib.metadata.distribution("lienewton-example-solver")
    except importlib.metadata.PackageNotFoundError:
        pytest.fail("tests/plugin_pkg is not installed: pip install ./tests/plugin_pkg "
                    "(.ci/run does, after the project)")  # fmt: skip
    solvers.registry.reload()  # the package may have been installed after the first read
    return dist


def run(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_solvers_lists_the_plugin_its_origin_and_the_broken_entry(capsys, installed):
    code, out, _ = run(capsys, "solvers")
    assert code == 0
    origin = f"lienewton-example-solver {installed.version}"
    assert f"example_powell  ({origin}; lienewton_example_solver:SPEC)" in out
    assert f"example_broken  ({origin}; lienewton_example_solver.broken:SPEC)" in out
    assert ("BROKEN: ModuleNotFoundError: No module named "
            "'lienewton_example_solver_missing_dependency'") in out  # fmt: skip
    code, out, _ = run(capsys, "solvers", "--json")
    listing = {m["name"]: m for m in json.loads(out)["methods"]}
    assert listing["example_powell"]["options"] == ["xtol"]
    assert listing["example_powell"]["working"] and not listing["example_broken"]["working"]
    assert "ModuleNotFoundError" in listing["example_broken"]["error"]
    for name in ("newton", "ipopt", "scipy_lbfgsb"):
        assert listing[name]["origin"].startswith("lienewton ")
    assert "example_broken" not in solvers.METHODS  # listed, never silently usable
    code, _, err = run(capsys, "solve", "two_link", "--solver", "example_broken")
    assert code == 2 and err.count("\n") == 1
    # the registry's own line (Registry.failure), then the valid names
    assert err.startswith("lienewton: error: " + solvers.registry.load_failure(
        "example_broken", "solver") + "; valid solvers: steepest_descent, newton")  # fmt: skip


def test_solve_runs_the_plugin_and_the_harness_checks_its_claim(capsys):
    code, out, _ = run(capsys, "solve", "two_link", "--solver", "example_powell", "--json",
                       "--option", "xtol=1e-3")  # fmt: skip
    record = json.loads(out)
    assert record["solver"] == "example_powell" and record["settings"]["options"] == {
        "xtol": 0.001
    }
    st = record["stationarity"]
    obj = build(load_problem("two_link")).objective
    x = np.array(record["control_points"]).T[~np.array(record["fixed"]).T].reshape(-1)
    mine = measure(obj, x, tol=TOL)
    assert st["residual"] == pytest.approx(mine.residual, rel=1e-9)
    assert st["stationary"] is mine.stationary and st["threshold"] == TOL
    # Powell claims convergence by its own step test long before ‖pg‖ reaches 1e-2: the
    # record keeps its claim, and the exit status is the harness's (1: not confirmed)
    assert record["converged"] and not st["stationary"] and code == 1
    code, out, err = run(capsys, "solve", "two_link", "--solver", "example_powell")
    assert code == 1 and err.startswith("lienewton: two_link: example_powell claims converged, "
                                        "but the harness check finds the point not stationary")
    assert "harness check: ‖pg‖ " in out
    assert "NOT stationary: the method claims converged above the tolerance" in out
    # its status line names the plugin's test, not ours, which did not decide
    assert "converged (example_powell's own stopping test, which it does not name)" in out
    assert "projected gradient norm below tolerance" not in out


def test_a_converged_plugin_result_names_its_own_test_and_ours_keep_theirs():
    obj = build(load_problem("two_link")).objective
    r = solvers.minimize(obj, method="example_powell", xtol=1e-3)
    assert r.success
    assert r.stopped_by == "example_powell's own stopping test, which it does not name"
    assert r.message.startswith(r.stopped_by) and r.ended_by == r.stopped_by
    # our own method, by name or as the callable: our test's words
    for method in ("newton", solvers.METHODS["newton"]):
        r = solvers.minimize(obj, method=method)
        assert r.success and r.stopped_by == ""
        assert r.message == Status.CONVERGED.message


def test_option_is_checked_against_the_methods_declared_options(capsys):
    code, _, err = run(capsys, "solve", "two_link", "--solver", "example_powell",
                       "--option", "beta=1")  # fmt: skip
    assert code == 2 and "method 'example_powell' has no option 'beta' (its options: xtol)" in err
    code, _, err = run(capsys, "solve", "two_link", "--option", "tol=1")
    assert code == 2 and "set it with --tol" in err
    code, _, err = run(capsys, "compare", "two_link", "--solvers", "newton,example_powell",
                       "--option", "xtol=1")  # fmt: skip
    assert code == 2 and "method 'newton' has no option 'xtol'" in err and "M.xtol=" in err
    code, out, _ = run(capsys, "compare", "two_link", "--solvers", "newton,example_powell,ipopt",
                       "--option", "example_powell.xtol=1e-3", "--option",
                       "ipopt.mu_strategy=adaptive")  # fmt: skip
    assert code == 0
    table = out.splitlines()
    assert any(line.startswith("example_powell") and line.endswith("> tol") for line in table)
    assert "example_powell: claims converged, harness check:" in out


GRID = """
name = "plugin_grid"
problems = ["two_link"]
solvers = ["newton", "example_powell"]
control_points = [7, 9]
seeds = [0, 1]
tol = 1e-2
max_iter = 60

[options.example_powell]
xtol = 1e-3
"""


@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("plugin_grid") / "grid.toml"
    path.write_text(GRID)
    return path


def untimed(path: Path) -> list[str]:
    lines = path.read_text().splitlines()
    assert lines[0].split(",")[-2:] == list(sweeps.TIMING_COLUMNS)
    return sorted(line.rsplit(",", 2)[0] for line in lines[1:])


@pytest.fixture(scope="module")
def pool_csv(grid) -> Path:
    out = grid.parent / "pool" / "results.csv"
    assert cli.main(["sweep", str(grid), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    return out


def test_a_two_worker_sweep_runs_the_plugin_with_its_options(pool_csv):
    frame = sweeps.read_results(pool_csv)
    assert len(frame) == 8 and set(frame["solver"]) == {"newton", "example_powell"}
    powell = frame[frame["solver"] == "example_powell"]
    assert (powell["status"] != "error").all(), powell["message"].tolist()
    # every row carries the harness's measure at the sweep's one tolerance
    assert (frame["stationarity_tol"] == TOL).all()
    assert frame.loc[frame["solver"] == "newton", "stationary"].all()
    newton = frame[frame["solver"] == "newton"]  # the same measure as Newton's own test
    np.testing.assert_allclose(newton["stationarity"], newton["grad_norm"], rtol=1e-6)
    # the options reached the workers: a direct run with xtol = 1e-3 gives the same row
    spec = next(s for s in sweeps.load_sweep(pool_csv.parent.parent / "grid.toml").runs()
                if s.solver == "example_powell" and s.seed == 1 and s.control_points == 9)
    assert dict(spec.options) == {"xtol": 1e-3}
    row = sweeps.execute(spec, pin_threads=False)
    mine = frame[frame["run_id"] == spec.run_id].iloc[0]
    assert (row["iterations"], row["cost"]) == (mine["iterations"], mine["cost"])


@pytest.mark.slow
def test_the_same_sweep_on_a_dask_cluster_gives_the_same_rows(grid, pool_csv):
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                               dashboard_address=None, host="127.0.0.1")  # fmt: skip
    with cluster:
        out = grid.parent / "dask" / "results.csv"
        outcome = sweeps.run_sweep(sweeps.load_sweep(grid), out,
                                   scheduler=cluster.scheduler_address, progress=False,
                                   record=False)  # fmt: skip
    assert outcome.total == 8 and "error" not in outcome.statuses
    assert untimed(out) == untimed(pool_csv)


def test_sweep_report_profiles_judge_the_plugin_by_the_harness(capsys, pool_csv):
    code, out, _ = run(capsys, "sweep-report", pool_csv)
    assert code == 0
    text = sweeps.companions(pool_csv)["summary"].read_text()
    frame = sweeps.read_results(pool_csv)
    powell = frame[frame["solver"] == "example_powell"]
    claimed = int((powell["status"] == "converged").sum())
    flagged = int(((powell["status"] == "converged") & ~powell["stationary"]).sum())
    assert flagged > 0  # Powell's step test fires above the gradient tolerance
    row = next(line for line in text.splitlines() if line.startswith("| example_powell | 4 |"))
    assert row.startswith(f"| example_powell | 4 | {claimed} | ")
    assert f"Runs whose method claims convergence above the tolerance ({flagged})" in text
    for role in ("profile_time", "data_profile"):
        assert sweeps.companions(pool_csv)[role].stat().st_size > 10_000


def test_report_runs_the_plugin(capsys, tmp_path):
    out = tmp_path / "report"
    code, stdout, _ = run(capsys, "report", "two_link", "--solvers", "newton,example_powell",
                          "--budget", "1e6", "--starts", "1", "--out", out,
                          "--option", "example_powell.xtol=1e-3")  # fmt: skip
    assert code == 0
    text = (out / "summary.md").read_text()
    assert "| example_powell |" in text and "Harness ‖pg‖" in text
    assert "**example_powell** claims converged, but the harness's ‖pg‖" in text
    assert "solver options: example_powell: xtol=0.001" in text
    csv = (out / "results.csv").read_text().splitlines()
    assert "stationarity,stationary" in csv[0]


def test_sweep_files_check_options_when_read(tmp_path):
    base = 'problems = ["two_link"]\nsolvers = ["newton", "example_powell"]\n'
    cases = {
        "[options.example_powell]\nbeta = 1\n": ["options.example_powell.beta",
                                                 "one of 'example_powell''s options: xtol"],
        "[options.bfgs]\nc1 = 0.1\n": ["options.bfgs", "one of the sweep's solvers"],
        "[options.newton]\ntol = 1e-3\n": ["options.newton.tol", "set by the sweep's own key"],
        "options = 3\n": ["key 'options'", "a table of [options.SOLVER] tables"],
        # the plugin's own value check (MethodSpec.check_options), before any run
        "[options.example_powell]\nxtol = 2\n": [
            "key 'options.example_powell.xtol': method 'example_powell': xtol must be in "
            "(0, 1), got 2"],
    }
    for extra, fragments in cases.items():
        path = tmp_path / "bad.toml"
        path.write_text(base + extra)
        with pytest.raises(ProblemError) as info:
            sweeps.load_sweep(path)
        for fragment in fragments:
            assert fragment in str(info.value), (extra, str(info.value))
    path.write_text('problems = ["two_link"]\nsolvers = ["example_broken"]\n')
    with pytest.raises(ProblemError, match=r"key 'solvers\[0\]': solver 'example_broken' is "
                       r"registered \(lienewton_example_solver\.broken:SPEC from .*\) but "
                       r"broken: it failed to load.*ModuleNotFound"):  # fmt: skip
        sweeps.load_sweep(path)


def test_the_recipe_page_shows_the_tested_package():
    page = (ROOT / "docs" / "own_solver.md").read_text()
    module = (PKG / "lienewton_example_solver" / "__init__.py").read_text()
    toml = (PKG / "pyproject.toml").read_text()
    assert module in page
    entry = toml[toml.index('[project.entry-points."lienewton.solvers"]'):]
    entry = entry[: entry.index("\n\n")]
    assert entry in page
    code = [line for line in module.splitlines() if line.strip()]
    assert f"That is {len(code)} lines of Python" in page


def test_every_method_shipped_declares_its_value_check_and_it_is_the_runs_own():
    """MethodSpec.check_options (docs/own_solver.md): ours, the scipy adapters and ipopt
    declare one, and it refuses what their runs refuse, with the same message."""
    bad = {"newton": {"c1": 2.0}, "bfgs": {"c2": -1.0}, "steepest_descent": {"c1": 0.0},
           "scipy_trust_exact": {"gtol": -1.0}, "ipopt": {"ctol": -1.0},
           "example_powell": {"xtol": 2.0}}  # fmt: skip
    for name, options in bad.items():
        spec = solvers.registry.get(name)
        assert spec.check_options is not None, name
        with pytest.raises(solvers.SolverError) as checked:
            spec.check_options(options)
        with pytest.raises(solvers.SolverError) as ran:
            solvers.minimize(build(load_problem("two_link")).objective, method=name, **options)
        assert str(checked.value) == str(ran.value), name
        spec.check_options({})  # the defaults pass
    with pytest.raises(solvers.SolverError, match="check_options is not callable"):
        solvers.MethodSpec("m", lambda p, x0=None: None, check_options="no")
