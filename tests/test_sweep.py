"""``lienewton sweep``: grids run in-process, on a process pool and on Dask give the same rows.

Rows are compared as CSV text with the timing columns (the last two, ``*_s``) cut off, so
"identical" means byte-identical; costs are checked against direct ``lienewton.solvers.minimize``
calls. The kill tests start the sweep as a subprocess in its own session and kill the
whole process group, pool workers included.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import dask
import numpy as np
import pytest
from distributed import LocalCluster
from regression import TWO_LINK_J

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness.cli import app as cli
from lienewton.harness.sweep import record as sweep_record
from lienewton.harness.sweep import run as sweeps
from lienewton.harness.sweep import runner
from lienewton.harness.sweep.runner import GATE_ENV
from lienewton.models.errors import ProblemError
from lienewton.models.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
MAX_ITER = 25
GRID = f"""
name = "grid"
problems = ["two_link"]
solvers = ["newton", "bfgs"]
control_points = [7, 9]
seeds = [0, 1]
tol = 1e-2
max_iter = {MAX_ITER}
"""
GRID_IDS = {
    f"two_link|{s}|m{m}|k3|q10|s{seed}"
    for s in ("newton", "bfgs")
    for m in (7, 9)
    for seed in (0, 1)
}
# Slow enough to be killed midway (each run stops at max_iter, deterministically).
SLOW = """
name = "slow"
problems = ["two_link"]
solvers = ["steepest_descent"]
control_points = [9]
seeds = [0, 1, 2, 3, 4, 5, 6, 7]
tol = 1e-8
max_iter = 1200
"""
J_TWO_LINK_M9 = TWO_LINK_J.value  # Newton on the bundled two-link (tests/regression.py)


def untimed(text: str) -> list[str]:
    """Data lines without the two timing columns, sorted by run id (header dropped)."""
    lines = text.splitlines()
    assert lines[0].split(",")[-2:] == list(sweeps.TIMING_COLUMNS)
    return sorted(line.rsplit(",", 2)[0] for line in lines[1:])


def untimed_row(row: dict) -> str:
    return sweeps.format_row(row).rstrip("\n").rsplit(",", 2)[0]


def untimed_iterations(results: Path) -> list[str]:
    """The iterations CSV beside ``results``, without its timing column, sorted."""
    lines = sweeps.companions(results)["iterations"].read_text().splitlines()
    assert lines[0] == ",".join(sweeps.ITERATION_COLUMNS)
    assert lines[0].split(",")[-1:] == list(sweeps.ITERATION_TIMING_COLUMNS)
    return sorted(line.rsplit(",", 1)[0] for line in lines[1:])


def iteration_counts(results: Path) -> dict[str, int]:
    """run id -> its number of rows in the iterations CSV beside ``results``."""
    frame = sweeps.read_iterations(sweeps.companions(results)["iterations"])
    return frame.groupby("run_id").size().to_dict()


def recording_rows(path: Path) -> dict[str, int]:
    """entity path -> rows in the rerun recording (read back with RrdReader)."""
    from rerun.chunk import RrdReader

    out: dict[str, int] = {}
    for chunk in RrdReader(path).stream():
        out[chunk.entity_path] = out.get(chunk.entity_path, 0) + chunk.to_record_batch().num_rows
    return out


def recorded_runs(path: Path) -> dict[str, int]:
    """run entity -> its number of J values in the recording; asserts each has its status."""
    rows = recording_rows(path)
    runs = {e.rsplit("/", 1)[0] for e in rows if e.startswith("/runs/")}
    for run in runs:
        assert rows.get(f"{run}/status") == 1, run
    return {run: rows.get(f"{run}/J", 0) for run in runs}


def run_entity(run_id: str) -> str:
    problem, solver = run_id.split("|")[:2]
    return "/" + sweep_record.entity(problem, solver, run_id)


def ids_of(path: Path) -> list[str]:
    return sorted(sweeps.read_results(path)["run_id"])


def sweep_cli(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main(["sweep", *map(str, argv)])
    out = capsys.readouterr()
    return code, out.out, out.err


def _die(problem, x0, **kwargs):
    """A "solver" that kills its process, as a segfault would (never run in-process)."""
    os._exit(3)


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def grid_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("grid") / "grid.toml"
    path.write_text(GRID)
    return path


@pytest.fixture(scope="module")
def serial_csv(grid_file) -> Path:
    out = grid_file.parent / "serial.csv"
    assert cli.main(["sweep", str(grid_file), "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def cluster():
    # Kill a task's worker twice and the scheduler gives up on it (KilledWorker).
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                               dashboard_address=None, host="127.0.0.1")  # fmt: skip
    with cluster:
        yield cluster


@pytest.fixture(scope="module")
def slow_sweep(tmp_path_factory) -> tuple[Path, Path]:
    """The slow sweep's file and its uninterrupted in-process CSV (the reference)."""
    folder = tmp_path_factory.mktemp("slow")
    path = folder / "slow.toml"
    path.write_text(SLOW)
    ref = folder / "reference.csv"
    outcome = sweeps.run_sweep(sweeps.load_sweep(path), ref, progress=False)
    assert (outcome.total, outcome.ran, outcome.statuses) == (8, 8, {"max_iter": 8})
    return path, ref


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def _default_sigint() -> None:
    # A process started in the background of a non-interactive shell (as CI may start this
    # suite) inherits SIGINT ignored, and Python then keeps it ignored: give the sweep the
    # disposition of a foreground terminal job, which is what a Ctrl-C test is about.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(sweep_file: Path, out: Path, *extra: str, gate: Path | None = None
           ) -> subprocess.Popen:  # fmt: skip
    """The sweep in a process group of its own; with ``gate``, each run waits for its
    seed's file there (harness/sweep/runner.py, ``GATE_ENV``; :func:`_gate`)."""
    env = _env() if gate is None else {**_env(), GATE_ENV: str(gate)}
    return subprocess.Popen(
        [sys.executable, "-m", "lienewton", "sweep", str(sweep_file), "--out", str(out), *extra],
        cwd=out.parent, env=env, start_new_session=True, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint,
    )  # fmt: skip


def _gate(tmp_path: Path, *seeds: int) -> Path:
    """A gate folder with ``seeds`` released: the rows a test waits for are the ones it
    let through, not the ones the machine's speed gave before the test looked."""
    gate = tmp_path / "gate"
    gate.mkdir()
    for seed in seeds:
        (gate / f"s{seed}").touch()
    return gate


@pytest.fixture
def interruptible():
    """This process's SIGINT raises KeyboardInterrupt for the test, whatever it inherited."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def _wait_rows(proc: subprocess.Popen, out: Path, n: int, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if out.exists() and out.read_bytes().count(b"\n") - 1 >= n:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.01)
    raise AssertionError(f"fewer than {n} rows in {out} after {timeout} s")


def _group_gone(pgid: int, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


# --------------------------------------------------------------------------- grids


def test_serial_grid_has_every_run_once_with_the_right_numbers(serial_csv):
    rows = sweeps.read_results(serial_csv)
    assert list(rows.columns) == list(sweeps.COLUMNS)
    assert sorted(rows["run_id"]) == sorted(GRID_IDS)
    r = rows.set_index("run_id")
    m9 = r.loc["two_link|newton|m9|k3|q10|s0"]
    assert m9["status"] == "converged" and m9["converged"]
    assert m9["cost"] == pytest.approx(J_TWO_LINK_M9, rel=1e-10)
    assert m9["grad_norm"] < 1e-2 and m9["best_cost"] == m9["cost"]
    # The perturbed start converges to the same minimum in a different number of steps.
    s1 = r.loc["two_link|newton|m9|k3|q10|s1"]
    assert s1["cost"] == pytest.approx(J_TWO_LINK_M9, rel=1e-8) and s1["cost"] != m9["cost"]
    # BFGS needs 67 iterations at m = 9: with max_iter 25 it keeps its solver status.
    bfgs = r.loc["two_link|bfgs|m9|k3|q10|s0"]
    assert (bfgs["status"], bfgs["converged"], bfgs["iterations"]) == ("max_iter", False, 25)
    assert bfgs["message"] == solvers.Status.MAX_ITER.message
    assert not r.loc[r["status"] != "converged", "converged"].any()
    assert r.loc[r["status"] == "converged", "converged"].all()
    assert (r["wall_time_s"] > 0).all() and (r["time_to_best_s"] <= r["wall_time_s"]).all()


@pytest.mark.parametrize(
    ("solver", "m", "seed"), [("newton", 9, 0), ("bfgs", 7, 1), ("newton", 7, 1)]
)
def test_rows_equal_a_direct_minimize_call(serial_csv, solver, m, seed):
    row = (
        sweeps.read_results(serial_csv)
        .set_index("run_id")
        .loc[f"two_link|{solver}|m{m}|k3|q10|s{seed}"]
    )
    obj = build(load_problem("two_link").replace(control_points=m), threads=1).objective
    x0 = obj.x0
    if seed:  # the documented seed rule, written out independently of sweep.start_point
        x0 = np.clip(obj.x0 + np.random.default_rng(seed).normal(0, 0.1, obj.n), obj.lower,
                     obj.upper)  # fmt: skip
    res = solvers.minimize(obj, method=solver, x0=x0, tol=1e-2, max_iter=MAX_ITER, max_time=60)
    assert row["cost"] == res.fun  # exact: floats are written and read back round-trip
    assert row["grad_norm"] == res.grad_norm and row["best_cost"] == res.best_fun
    assert row["status"] == res.status.name.lower() and row["converged"] == res.success
    got = tuple(int(row[c]) for c in ("iterations", "nfev", "ngev", "nhev"))
    assert got == (res.nit, res.nfev, res.ngev, res.nhev)


def test_pool_of_two_workers_gives_identical_rows(capsys, serial_csv, tmp_path):
    out = tmp_path / "pool.csv"
    code, stdout, _ = sweep_cli(capsys, serial_csv.parent / "grid.toml", "--out", out,
                                "--workers", 2, "--quiet")  # fmt: skip
    assert code == 0
    assert "8 runs, 0 already in" in stdout and "on 2 local workers" in stdout
    assert untimed(out.read_text()) == untimed(serial_csv.read_text())
    assert ids_of(out) == sorted(GRID_IDS)
    # Every run's iterations too, and the parent's recording of them.
    assert untimed_iterations(out) == untimed_iterations(serial_csv)
    assert recorded_runs(sweeps.companions(out)["recording"]) == recorded_runs(
        sweeps.companions(serial_csv)["recording"]
    )


@pytest.mark.slow
def test_dask_cluster_gives_identical_rows(serial_csv, cluster, tmp_path):
    out = tmp_path / "dask.csv"
    sweep = sweeps.load_sweep(serial_csv.parent / "grid.toml")
    outcome = sweeps.run_sweep(sweep, out, scheduler=cluster.scheduler_address, progress=False,
                               report=False)  # fmt: skip
    assert (outcome.total, outcome.ran, outcome.skipped) == (8, 8, 0)
    assert untimed(out.read_text()) == untimed(serial_csv.read_text())
    assert ids_of(out) == sorted(GRID_IDS)
    assert untimed_iterations(out) == untimed_iterations(serial_csv)
    assert outcome.recording == sweeps.companions(out)["recording"]
    assert recorded_runs(outcome.recording) == recorded_runs(
        sweeps.companions(serial_csv)["recording"]
    )
    assert outcome.report == {} and not sweeps.companions(out)["summary"].exists()


def test_iterations_csv_holds_every_iterate_of_every_run(serial_csv):
    rows = sweeps.read_results(serial_csv).set_index("run_id")
    its = sweeps.read_iterations(sweeps.companions(serial_csv)["iterations"])
    assert list(its.columns) == list(sweeps.ITERATION_COLUMNS)
    assert not its.duplicated(["run_id", "iteration"]).any()
    for rid, hist in its.groupby("run_id"):
        row = rows.loc[rid]
        assert hist["iteration"].tolist() == list(range(int(row["iterations"]) + 1))
        last = hist.iloc[-1]
        assert (last["J"], last["grad_norm"]) == (row["cost"], row["grad_norm"])
        assert hist["J"].min() == row["best_cost"]
        for c in ("nfev", "ngev", "nhev"):  # counted at each iterate (IterationRecord); a
            # run may evaluate after its last accepted iterate (a failed line search)
            assert hist[c].notna().all() and hist[c].is_monotonic_increasing, (rid, c)
            assert last[c] <= row[c]
        assert hist["wall_time_s"].is_monotonic_increasing
        assert last["wall_time_s"] <= row["wall_time_s"]
    assert sorted(its["run_id"].unique()) == sorted(GRID_IDS)
    # Against a direct run: the history exactly, and Newton's one Hessian per iterate.
    obj = build(load_problem("two_link").replace(control_points=7), threads=1).objective
    res = solvers.minimize(obj, method="newton", tol=1e-2, max_iter=MAX_ITER, max_time=60)
    mine = its[its["run_id"] == "two_link|newton|m7|k3|q10|s0"]
    assert mine["J"].tolist() == [h.fun for h in res.history]
    assert mine["step"].tolist() == [h.step for h in res.history]
    assert mine["nhev"].tolist() == list(range(1, res.nit + 2))


def test_recording_has_one_entity_per_run_with_every_iteration(serial_csv):
    rrd = sweeps.companions(serial_csv)["recording"]
    assert rrd.name == "serial.sweep.rrd"
    counts = iteration_counts(serial_csv)
    assert recorded_runs(rrd) == {run_entity(rid): n for rid, n in counts.items()}
    rows = recording_rows(rrd)
    for rid, n in counts.items():
        assert rows[run_entity(rid) + "/grad_norm"] == n
    # J on both timelines: iteration (a sequence) and wall_time (a duration).
    from rerun.chunk import RrdReader

    entity = run_entity("two_link|newton|m9|k3|q10|s0") + "/J"
    frames = [c.to_record_batch().to_pandas() for c in RrdReader(rrd).stream()
              if c.entity_path == entity]  # fmt: skip
    frame = frames[0].sort_values("iteration")
    assert {"iteration", "wall_time"} <= set(frame.columns)
    its = sweeps.read_iterations(sweeps.companions(serial_csv)["iterations"])
    mine = its[its["run_id"] == "two_link|newton|m9|k3|q10|s0"]
    assert [float(v[0]) for v in frame["Scalars:scalars"]] == mine["J"].tolist()


def test_sweep_report_of_a_finished_sweep(capsys, serial_csv):
    files = sweeps.companions(serial_csv)
    assert files["summary"].exists()  # written by the sweep itself
    first = files["summary"].read_text()
    assert cli.main(["sweep-report", str(serial_csv), "--recording"]) == 0
    out = capsys.readouterr().out
    assert f"summary: {files['summary']}" in out and f"recording: {files['recording']}" in out
    text = files["summary"].read_text()
    assert text.split("\n", 1)[1] == first.split("\n", 1)[1]  # the title aside
    assert "8 runs, 2 solvers, 4 complete problem instances" in text
    # runs, claims converged, stationary (harness), claims not stationary, solved, success
    assert "| newton | 4 | 4 | 4 | 0 | 4 | 100% |" in text
    assert "| bfgs | 4 | 2 | 2 | 0 | 2 | 50% |" in text
    for role in ("profile_time", "profile_evaluations", "data_profile", "median_J"):
        assert files[role].stat().st_size > 10_000, role


def test_the_recording_is_copied_into_place_at_each_checkpoint(grid_file, tmp_path, monkeypatch):
    monkeypatch.setattr(sweeps, "CHECKPOINT_RUNS", 3)
    seen: list[int] = []
    checkpoint = sweep_record.SweepRecorder.checkpoint

    def spy(self):
        path = checkpoint(self)
        seen.append(len(recorded_runs(path)))  # read back while the sweep goes on
        return path

    monkeypatch.setattr(sweep_record.SweepRecorder, "checkpoint", spy)
    out = tmp_path / "results.csv"
    with pytest.warns(Warning, match="no footer"):  # a checkpoint copy: legacy format
        sweeps.run_sweep(sweeps.load_sweep(grid_file), out, progress=False)
    assert seen == [3, 6]
    assert len(recorded_runs(sweeps.companions(out)["recording"])) == 8
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "iterations.csv",
        "results.csv",
        "settings.json",
        "sweep.rrd",
    ]  # no temporary file left, no report


def test_no_record_and_no_report_leave_only_the_csvs_and_the_settings(capsys, tmp_path):
    sweep_file = tmp_path / "tiny.toml"
    sweep_file.write_text('problems = ["two_link"]\nsolvers = ["newton"]\n'
                          "control_points = [7]\nmax_iter = 3\n")  # fmt: skip
    out = tmp_path / "out" / "results.csv"
    code, stdout, _ = sweep_cli(capsys, sweep_file, "--out", out, "--no-record", "--no-report")
    assert code == 0 and "recording:" not in stdout and "summary" not in stdout
    assert sorted(p.name for p in out.parent.iterdir()) == [
        "iterations.csv", "results.csv", "settings.json"]  # fmt: skip


@pytest.mark.slow
def test_a_run_that_kills_its_pool_worker_is_an_error_row_and_the_rest_finish(serial_csv):
    specs = sweeps.load_sweep(serial_csv.parent / "grid.toml").runs()[:3]
    die = dataclasses.replace(specs[0], run_id="two_link|die|m7|k3|q10|s0", solver=_die)
    rows: list[dict] = []
    sweeps.run_specs([specs[0], die, specs[1], specs[2]], rows.append, workers=2)
    by_id = {r["run_id"]: r for r in rows}
    assert len(rows) == 4 and len(by_id) == 4
    assert by_id[die.run_id]["status"] == "error"
    assert "worker process died" in by_id[die.run_id]["message"]
    assert "two_link" in by_id[die.run_id]["message"]
    # The runs in flight with it were retried alone and are exact, not failed.
    reference = dict(zip(ids_of(serial_csv), untimed(serial_csv.read_text()), strict=True))
    for spec in specs:
        assert untimed_row(by_id[spec.run_id]) == reference[spec.run_id]


@pytest.mark.slow
def test_a_run_that_kills_its_dask_worker_is_an_error_row(serial_csv, cluster):
    spec = sweeps.load_sweep(serial_csv.parent / "grid.toml").runs()[0]
    die = dataclasses.replace(spec, run_id="two_link|die|m7|k3|q10|s0", solver=_die)
    rows: list[dict] = []
    sweeps.run_specs([die, spec], rows.append, scheduler=cluster.scheduler_address)
    by_id = {r["run_id"]: r for r in rows}
    assert set(by_id) == {die.run_id, spec.run_id}
    assert by_id[die.run_id]["status"] == "error"
    assert "KilledWorker" in by_id[die.run_id]["message"]
    reference = dict(zip(ids_of(serial_csv), untimed(serial_csv.read_text()), strict=True))
    assert untimed_row(by_id[spec.run_id]) == reference[spec.run_id]


def test_failed_runs_become_error_rows_and_the_sweep_goes_on(capsys, tmp_path):
    # Bounds that exclude the start pose (-90 degrees): build() raises ProblemError.
    (tmp_path / "bad_bounds.toml").write_text(textwrap.dedent(f"""
        mjcf = "{ROOT / "models" / "two_link.xml"}"
        t_f = 1.0
        [start]
        shoulder = -90.0
        elbow = 0.0
        [end]
        shoulder = 0.0
        elbow = 90.0
        [spline]
        control_points = 9
        [bounds]
        shoulder = [-45.0, 45.0]
    """))  # fmt: skip
    (tmp_path / "errors.toml").write_text(
        textwrap.dedent("""
        problems = ["two_link", "bad_bounds.toml"]
        solvers = ["newton"]
        control_points = [3, 9]    # 3 is too few for a cubic: an error row as well
    """)
    )
    out = tmp_path / "errors.csv"
    code, stdout, _ = sweep_cli(capsys, tmp_path / "errors.toml", "--out", out, "--quiet")
    assert code == 1  # complete, but some runs failed
    assert "4 runs (4 run now, 0 already done): 1 converged, 3 error" in stdout
    r = sweeps.read_results(out).set_index("run_id")
    assert sorted(r.index) == sorted(
        f"{p}|newton|m{m}|k3|q10|s0" for p in ("two_link", "bad_bounds") for m in (3, 9)
    )
    good = r.loc["two_link|newton|m9|k3|q10|s0"]
    assert good.notna().all() and good["status"] == "converged"
    assert good["cost"] == pytest.approx(J_TWO_LINK_M9, rel=1e-10)
    for m in (3, 9):
        bad = r.loc[f"bad_bounds|newton|m{m}|k3|q10|s0"]
        assert (bad["status"], bad["converged"]) == ("error", False)
        assert bad["message"].startswith("ProblemError: ")
        assert "bad_bounds" in bad["message"] and "start.shoulder" in bad["message"]
        assert bad[["iterations", "cost", "grad_norm", "best_cost"]].isna().all()
    few = r.loc["two_link|newton|m3|k3|q10|s0"]
    assert few["status"] == "error" and "two_link" in few["message"]
    assert "control points" in few["message"]


# --------------------------------------------------------------------------- resume


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_resume_after_sigkill_midway_and_a_torn_last_line(slow_sweep, tmp_path):
    sweep_file, reference = slow_sweep
    out = tmp_path / "results.csv"
    proc = _start(sweep_file, out, "--workers", "2", gate=_gate(tmp_path, 0, 1))
    _wait_rows(proc, out, 2)  # seeds 2 to 7 wait at the gate
    os.killpg(proc.pid, signal.SIGKILL)  # the parent and its pool workers
    proc.communicate()
    assert _group_gone(proc.pid)
    before = out.read_bytes()
    complete = before[: before.rfind(b"\n") + 1]
    n_before = complete.count(b"\n") - 1
    assert n_before == 2, "the sweep was not killed where the gate held it"
    # A torn row of a run not yet on disk, as a kill during the write leaves it.
    missing = sorted(set(untimed(reference.read_text())) - set(untimed(complete.decode())))
    torn = missing[0][: len(missing[0]) // 2].encode()
    out.write_bytes(complete + torn)
    assert sweeps.read_results(out).shape[0] == n_before  # the reader ignores the torn line
    # iterations.csv: the rows of a run killed before its results row, then a torn line.
    its = sweeps.companions(out)["iterations"]
    ref_its = sweeps.companions(reference)["iterations"].read_text().splitlines(True)
    orphan = [line for line in ref_its if line.startswith(missing[0].split(",", 1)[0] + ",")]
    its.write_bytes(its.read_bytes() + "".join(orphan).encode() + orphan[0][:20].encode())
    assert set(iteration_counts(out)) > set(ids_of(out))
    # sweep-report on the interrupted sweep: the runs so far.
    report = subprocess.run(
        [sys.executable, "-m", "lienewton", "sweep-report", str(out)],
        cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert report.returncode == 0, report.stderr
    summary = sweeps.companions(out)["summary"].read_text()
    assert f"{n_before} runs, 1 solvers, {n_before} complete problem instances" in summary

    done = subprocess.run(
        [sys.executable, "-m", "lienewton", "sweep", str(sweep_file), "--out", str(out),
         "--resume", "--workers", "2"],
        cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert f"discarded a torn last line ({len(torn)} bytes)" in done.stdout
    assert f"8 runs ({8 - n_before} run now, {n_before} already done): 8 max_iter" in done.stdout
    after = out.read_bytes()
    assert after.startswith(complete)  # rows on disk before the kill are kept as they were
    assert ids_of(out) == ids_of(reference)  # each run exactly once
    assert untimed(after.decode()) == untimed(reference.read_text())
    # Every run's iterations exactly once (the orphan's dropped, then rerun), and the
    # recording rebuilt with every run.
    assert f"dropped {len(orphan) + 1} row(s) of {its}" in done.stdout
    assert untimed_iterations(out) == untimed_iterations(reference)
    counts = iteration_counts(out)
    assert counts == iteration_counts(reference) and set(counts) == set(ids_of(reference))
    assert recorded_runs(sweeps.companions(out)["recording"]) == {
        run_entity(rid): n for rid, n in counts.items()
    }


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_ctrl_c_keeps_finished_rows_exits_130_with_one_line(slow_sweep, tmp_path):
    sweep_file, reference = slow_sweep
    out = tmp_path / "results.csv"
    # no --quiet: stderr is not a TTY; seed 0 runs, seeds 1 to 7 wait at the gate
    proc = _start(sweep_file, out, "--workers", "2", gate=_gate(tmp_path, 0))
    _wait_rows(proc, out, 1)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole group
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, (stdout, stderr)
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("lienewton: sweep interrupted: ")
    assert "--resume" in lines[0] and str(out) in lines[0]
    assert _group_gone(proc.pid), "pool workers outlived the interrupted sweep"
    text = out.read_text()
    assert text.endswith("\n")  # only complete rows
    n = text.count("\n") - 1
    assert n == 1 and f" {n} of 8 runs are in " in lines[0]
    assert set(untimed(text)) <= set(untimed(reference.read_text()))
    outcome = sweeps.run_sweep(sweeps.load_sweep(sweep_file), out, resume=True, progress=False)
    assert (outcome.skipped, outcome.ran) == (n, 8 - n)
    assert untimed(out.read_text()) == untimed(reference.read_text())


def test_existing_csv_needs_resume_or_force(capsys, serial_csv, tmp_path):
    grid = serial_csv.parent / "grid.toml"
    out = tmp_path / "results.csv"
    shutil.copy(serial_csv, out)
    # with its iterations: the report at the end refuses runs without theirs
    shutil.copy(sweeps.companions(serial_csv)["iterations"], sweeps.companions(out)["iterations"])
    original = out.read_bytes()
    code, _, err = sweep_cli(capsys, grid, "--out", out)
    assert code == 2
    assert err.startswith("lienewton: error: ") and err.count("\n") == 1
    assert str(out) in err and "--resume" in err and "--force" in err
    assert out.read_bytes() == original
    code, stdout, _ = sweep_cli(capsys, grid, "--out", out, "--resume")
    assert code == 0 and "8 runs (0 run now, 8 already done)" in stdout
    assert out.read_bytes() == original
    assert sweep_cli(capsys, grid, "--out", out, "--resume", "--force")[0] == 2
    code, stdout, _ = sweep_cli(capsys, grid, "--out", out, "--force", "--quiet")
    assert code == 0 and "8 runs (8 run now, 0 already done)" in stdout
    assert untimed(out.read_text()) == untimed(original.decode())


def test_resume_refuses_a_csv_of_another_kind(capsys, serial_csv, tmp_path):
    out = tmp_path / "other.csv"
    out.write_text("a,b\n1,2\n")
    code, _, err = sweep_cli(capsys, serial_csv.parent / "grid.toml", "--out", out, "--resume")
    assert code == 2 and "not a sweep CSV" in err
    assert out.read_text() == "a,b\n1,2\n"


def test_default_output_is_under_reports_sweeps(capsys, grid_file, tmp_path, monkeypatch):
    sweep = sweeps.load_sweep(grid_file)
    assert sweep.output_path == Path("reports/sweeps/grid/results.csv")
    monkeypatch.chdir(tmp_path)
    small = tmp_path / "one.toml"
    small.write_text('name = "one"\nproblems = ["two_link"]\nsolvers = ["newton"]\n')
    code, _, err = sweep_cli(capsys, small)
    assert code == 0 and err == ""  # no progress bar: stderr is not a terminal here
    default = tmp_path / "reports/sweeps/one/results.csv"
    rows = sweeps.read_results(default)
    # The problem's own spline (9 control points) when the sweep gives none.
    assert list(rows["run_id"]) == ["two_link|newton|m9|k3|q10|s0"]
    assert rows["cost"][0] == pytest.approx(J_TWO_LINK_M9, rel=1e-10)
    sweeps.run_sweep(sweeps.load_sweep(small), default, force=True, progress=True)
    bar = capsys.readouterr().err
    assert "one: 100%" in bar and "1/1 [" in bar and "run/s]" in bar


# --------------------------------------------------------------------------- CSV


def test_csv_rows_round_trip_exactly_and_a_torn_tail_is_ignored(tmp_path):
    spec = sweeps.load_sweep(ROOT / "models" / "sweeps" / "two_link_grid.toml").runs()[0]
    ok = {
        "run_id": "a|newton|m9|k3|q10|s0", "problem": "a", "solver": "newton",
        "control_points": 9, "degree": 3, "points_per_span": 10, "seed": 0,
        "status": "max_iter", "converged": False, "message": 'commas, "quotes"',
        "iterations": 3, "nfev": 4, "ngev": 0, "nhev": 3, "cost": 0.1 + 0.2,
        "grad_norm": 5e-324, "best_cost": math.inf, "time_to_best_s": 0.5, "wall_time_s": 1.0,
    }  # fmt: skip
    bad = sweeps.error_row(spec, ValueError("line one\nline two"), 0.25)
    assert bad["message"] == "two_link: ValueError: line one; line two"
    path = tmp_path / "r.csv"
    path.write_bytes(
        b",".join(c.encode() for c in sweeps.COLUMNS) + b"\n"
        + sweeps.format_row(ok).encode() + sweeps.format_row(bad).encode()
        + b"b|newton|m9,b,new" + b"\0" * 8
    )  # fmt: skip
    rows = sweeps.read_results(path)
    assert rows.shape == (2, len(sweeps.COLUMNS))
    first = rows.iloc[0]
    assert first["cost"] == 0.30000000000000004 and first["grad_norm"] == 5e-324
    assert first["best_cost"] == math.inf and first["message"] == 'commas, "quotes"'
    assert first["iterations"] == 3 and first["converged"] is np.False_
    second = rows.iloc[1]
    assert second["status"] == "error" and second["wall_time_s"] == 0.25
    assert second[["iterations", "nfev", "cost", "time_to_best_s"]].isna().all()
    # Opening for resume cuts the torn tail off the file itself.
    results = sweeps.ResultsFile(path, resume=True, force=False)
    results.close()
    assert results.done == {ok["run_id"], spec.run_id}
    assert results.discarded == len(b"b|newton|m9,b,new") + 8
    assert path.read_bytes().endswith(sweeps.format_row(bad).encode())


def test_seed_perturbs_the_start_and_clips_it_into_the_bounds(tmp_path):
    obj = build(load_problem("two_link"), threads=1).objective
    assert np.array_equal(sweeps.start_point(obj, 0, 0.1), obj.x0)
    x = sweeps.start_point(obj, 3, 0.1)
    assert np.array_equal(x, obj.x0 + np.random.default_rng(3).normal(0, 0.1, obj.n))
    problem = load_problem("two_link").replace(bounds={"shoulder": (-95.0, 5.0)})
    bounded = build(problem, threads=1).objective
    x = sweeps.start_point(bounded, 3, 1.0)  # σ = 1 rad: some points leave [-95°, 5°]
    shoulder = x.reshape(-1, 2)[:, 0]
    lo, hi = np.deg2rad(-95.0), np.deg2rad(5.0)
    assert shoulder.min() >= lo and shoulder.max() <= hi
    assert np.isin(shoulder, [lo, hi]).any()


# --------------------------------------------------------------------------- sweep files

BASE = 'problems = ["two_link"]\nsolvers = ["newton"]\n'


@pytest.mark.parametrize(
    ("text", "fragments"),
    [
        (BASE + "problem = ['two_link']\n", ["unknown key 'problem'"]),
        (BASE + "control_points = 9\n", ["key 'control_points'", "got 9 (int)", "list"]),
        (BASE + "seeds = [0, 1.5]\n", ["key 'seeds[1]'", "1.5"]),
        (BASE + "degree = [3, 3]\n", ["key 'degree'", "repeat"]),
        (BASE + "tol = 0\n", ["key 'tol'", "> 0"]),
        (BASE + "max_iter = true\n", ["key 'max_iter'", "integer"]),
        (BASE + "perturbation = -0.1\n", ["key 'perturbation'", ">= 0"]),
        (BASE + "output = 3\n", ["key 'output'", ".csv"]),
        (BASE + "name = 'a/b'\n", ["key 'name'"]),
        ('problems = ["two_link"]\nsolvers = ["newton", "gauss"]\n',
         ["key 'solvers[1]'", "unknown solver 'gauss'", "bfgs"]),
        ('problems = ["two_link"]\nsolvers = []\n', ["key 'solvers'", "empty"]),
        (BASE + "seeds = []\n", ["key 'seeds'", "empty"]),
        ('problems = []\nsolvers = ["newton"]\n', ["key 'problems'", "empty"]),
        ('problems = ["two_link"]\n', ["missing key 'solvers'"]),
        ('problems = ["nope"]\nsolvers = ["newton"]\n', ["key 'problems[0]'", "'nope'"]),
        ('problems = ["missing.toml"]\nsolvers = ["newton"]\n',
         ["key 'problems[0]'", "missing.toml", "not found"]),
        ('problems = ["two_link", "../models/two_link.toml"]\nsolvers = ["newton"]\n',
         ["key 'problems'", "both named 'two_link'"]),
        ("problems = [\n", ["not valid TOML"]),
    ],
)  # fmt: skip
def test_bad_sweep_files_name_the_file_and_the_key(capsys, tmp_path, text, fragments):
    folder = tmp_path / "sweeps"
    folder.mkdir()
    (tmp_path / "models").symlink_to(ROOT / "models")
    path = folder / "bad.toml"
    path.write_text(text)
    with pytest.raises(ProblemError) as info:
        sweeps.load_sweep(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ")
    for fragment in fragments:
        assert fragment in message
    code, _, err = sweep_cli(capsys, path, "--out", tmp_path / "never.csv")
    assert code == 2 and err == f"lienewton: error: {message}\n"
    assert not (tmp_path / "never.csv").exists()


def test_bad_command_line_options(capsys, grid_file, tmp_path):
    out = tmp_path / "never.csv"
    code, _, err = sweep_cli(capsys, grid_file, "--out", out, "--workers", 0)
    assert code == 2 and "--workers" in err
    code, _, err = sweep_cli(capsys, grid_file, "--out", out, "--workers", 2, "--scheduler",
                             "tcp://127.0.0.1:1")  # fmt: skip
    assert code == 2 and "exclude each other" in err
    assert not out.exists()


def test_example_sweep_file_is_valid():
    sweep = sweeps.load_sweep(ROOT / "models" / "sweeps" / "two_link_grid.toml")
    runs = sweep.runs()
    assert len(runs) == len({r.run_id for r in runs}) == 2 * 3 * 3
    assert runs[0].run_id == "two_link|newton|m7|k3|q10|s0"
    assert (sweep.tol, sweep.max_time, sweep.perturbation) == (1e-2, 60.0, 0.1)
    assert sweep.output_path == Path("reports/sweeps/two_link_grid/results.csv")


def test_paper_grid_example_is_valid():
    sweep = sweeps.load_sweep(ROOT / "models" / "sweeps" / "paper_grid.toml")
    runs = sweep.runs()
    assert len(runs) == len({r.run_id for r in runs}) == 3 * 5 * 3 * 5
    assert {p.name for p in sweep.problems} == {"two_link", "closed_chain", "rower"}
    assert sweep.solvers == ("steepest_descent", "newton", "bfgs", "fd_newton", "fd_bfgs")
    assert (sweep.max_iter, sweep.max_time) == (300, 10.0)  # per-run budgets


@pytest.mark.slow
def test_ctrl_c_between_a_rows_csv_line_and_its_recording_loses_neither(
    slow_sweep, tmp_path, interruptible, monkeypatch
):
    """Ctrl-C delivered just after the second run's CSV line is written (not on a timer:
    the signal is raised from inside that write): the run is in the CSV and in the
    recording, and the sweep stops there."""
    sweep_file, _ = slow_sweep
    out = tmp_path / "results.csv"
    write = sweeps.ResultsFile.write
    calls = {"n": 0}

    def write_then_ctrl_c(self, row):
        write(self, row)
        calls["n"] += 1
        if calls["n"] == 2:
            signal.raise_signal(signal.SIGINT)

    monkeypatch.setattr(sweeps.ResultsFile, "write", write_then_ctrl_c)
    with pytest.raises(sweeps.SweepInterrupted) as info:
        sweeps.run_sweep(sweeps.load_sweep(sweep_file), out, progress=False)
    assert info.value.done == 2
    assert len(recorded_runs(sweeps.companions(out)["recording"])) == 2
    assert len(iteration_counts(out)) == 2


def test_ctrl_c_in_process_raises_sweep_interrupted_after_the_finished_rows(
    slow_sweep, tmp_path, interruptible, monkeypatch
):
    """Ctrl-C delivered while the third run is solving (raised from inside that run, not
    on a timer, so that no machine is too fast or too slow for it): the two finished rows
    are kept, the run in progress is not, and the handler is restored."""
    sweep_file, reference = slow_sweep
    out = tmp_path / "results.csv"
    sweep = sweeps.load_sweep(sweep_file)
    execute = runner.execute
    calls = {"n": 0}

    def ctrl_c_in_the_third(spec, pin_threads=True):
        calls["n"] += 1
        if calls["n"] == 3:
            signal.raise_signal(signal.SIGINT)
        return execute(spec, pin_threads=pin_threads)

    monkeypatch.setattr(runner, "execute", ctrl_c_in_the_third)
    with pytest.raises(sweeps.SweepInterrupted) as info:
        sweeps.run_sweep(sweep, out, progress=False)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    text = out.read_text()
    n = text.count("\n") - 1
    assert (info.value.done, info.value.total, info.value.path) == (n, 8, out) and n == 2
    assert text.endswith("\n")
    assert set(untimed(text)) <= set(untimed(reference.read_text()))
    # The recording is closed and renamed into place on Ctrl-C: every finished run.
    assert len(recorded_runs(sweeps.companions(out)["recording"])) == n
