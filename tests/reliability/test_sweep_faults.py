"""Faults mid-sweep, from outside (issue 7, part 3).

``tests/test_sweep.py`` covers a run that kills its own worker (pool and Dask), SIGKILL of
the whole sweep followed by ``--resume``, and Ctrl-C.  Added here: a pool worker killed by
someone else mid-sweep, then the whole sweep killed, then ``--resume``; and a Dask worker
process killed mid-run on a LocalCluster.  In both, every run ends with exactly one row,
equal to the uninterrupted reference run's (the timing columns aside), or, for Dask, an
error row naming the loss: never silently missing.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import dask
import psutil
import pytest
from distributed import Client, LocalCluster
from procs import pool_workers

from lienewton.harness.sweep import run as sweeps
from lienewton.harness.sweep.runner import GATE_ENV

# long reliability tests: workers and sweeps killed and resumed (docs/layout.md, Tests)
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

ROOT = Path(__file__).resolve().parents[2]
# Each run ~0.5 s, stopping at max_iter deterministically: long enough to be killed midway.
SLOW = """
name = "faults"
problems = ["two_link"]
solvers = ["steepest_descent"]
control_points = [9]
seeds = [0, 1, 2, 3, 4, 5]
tol = 1e-8
max_iter = 1000
"""
TIMEOUT = 120.0  # s, for anything that waits on a process (a noisy 2-core machine)


def untimed(path: Path) -> dict[str, str]:
    """run id -> its CSV line without the timing columns; asserts each id appears once."""
    lines = path.read_text().splitlines()[1:]
    ids = [line.split(",", 1)[0] for line in lines]
    assert len(ids) == len(set(ids)), f"repeated rows in {path}"
    n = len(sweeps.TIMING_COLUMNS)
    return {i: line.rsplit(",", n)[0] for i, line in zip(ids, lines, strict=True)}


def rows(path: Path) -> int:
    return path.read_bytes().count(b"\n") - 1 if path.exists() else 0


def release(gate: Path, *seeds: int) -> None:
    """Let the runs of ``seeds`` start (harness/sweep/runner.py, ``GATE_ENV``): the rows
    the test waits for are the ones it released, whatever the machine's speed."""
    for seed in seeds:
        (gate / f"s{seed}").touch()


def wait_for(condition, what: str, timeout: float = TIMEOUT, proc=None) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        if proc is not None:
            assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture(scope="module")
def slow(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """The sweep file and the rows of its uninterrupted run (the reference): the same
    command on the same 2-worker pool as the runs it is compared with, in a fresh process.
    (An in-process reference differed from the workers' rows in J, 69.03 against 70.27
    after 1000 steepest-descent steps, when the module ran after the rest of
    tests/reliability/ in one pytest process: the pytest process's state, not the sweep's,
    decided its last bits, which 1000 steps amplify.)"""
    folder = tmp_path_factory.mktemp("faults")
    path = folder / "faults.toml"
    path.write_text(SLOW)
    ref = folder / "reference.csv"
    run = subprocess.run([sys.executable, "-m", "lienewton", "sweep", str(path), "--out",
                          str(ref), "--workers", "2", "--quiet"], cwd=folder,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True,
                         text=True, timeout=TIMEOUT)  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert set(sweeps.read_results(ref)["status"]) == {"max_iter"}
    return path, untimed(ref)


def _group_gone(pgid: int, timeout: float = TIMEOUT) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def test_killing_a_pool_worker_then_the_sweep_then_resume_gives_every_row_once(slow, tmp_path):
    sweep_file, reference = slow
    out = tmp_path / "results.csv"
    cmd = [sys.executable, "-m", "lienewton", "sweep", str(sweep_file), "--out", str(out),
           "--workers", "2", "--quiet"]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    gate = tmp_path / "gate"
    gate.mkdir()
    release(gate, 0)
    proc = subprocess.Popen(cmd, cwd=tmp_path, env={**env, GATE_ENV: str(gate)},
                            start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        # Seed 0's row on disk; seeds 1 and 2 wait at the gate, one in each worker.
        wait_for(lambda: rows(out) >= 1, "the first row", proc=proc)
        first = pool_workers(proc.pid)
        assert len(first) == 2, [w.cmdline() for w in first]
        victim = first[0]
        victim.kill()  # SIGKILL, as the OOM killer would
        victim.wait(TIMEOUT)
        assert rows(out) == 1
        # The pool breaks; the runs it held are retried (alone) in new pools and the
        # sweep goes on: the two released rows, from workers other than the first two.
        release(gate, 1, 2)
        wait_for(lambda: rows(out) >= 3, "rows after the worker was killed", proc=proc)
        assert not {w.pid for w in pool_workers(proc.pid)} & {w.pid for w in first}
        os.killpg(proc.pid, signal.SIGKILL)  # now the whole sweep, parent and workers
        proc.communicate(timeout=TIMEOUT)
        assert _group_gone(proc.pid)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    n_before = rows(out)
    assert n_before == 3  # seeds 3 to 5 never passed the gate
    done = subprocess.run([*cmd, "--resume"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=TIMEOUT)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert f"({6 - n_before} run now, {n_before} already done): 6 max_iter" in done.stdout
    assert untimed(out) == reference  # every run once, none failed, each exact
    # And every run's iterations once, equal to the reference run's (timing aside).
    its, ref_its = (sweeps.companions(p)["iterations"] for p in (out, sweep_file.parent
                                                                   / "reference.csv"))  # fmt: skip
    got, want = (sorted(line.rsplit(",", 1)[0] for line in p.read_text().splitlines()[1:])
                 for p in (its, ref_its))  # fmt: skip
    assert got == want


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """(cluster, gate): its worker processes start with the gate in their environment
    (harness/sweep/runner.py, ``GATE_ENV``; a nanny's restart keeps it), this process
    without it."""
    gate = tmp_path_factory.mktemp("gate")
    # Three deaths of a task's worker before the scheduler gives up on it (KilledWorker):
    # one kill below is retried, and the run must come back exact.
    os.environ[GATE_ENV] = str(gate)
    try:
        with dask.config.set({"distributed.scheduler.allowed-failures": 3}):
            cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                   dashboard_address=None, host="127.0.0.1")  # fmt: skip
    finally:
        del os.environ[GATE_ENV]
    with cluster:
        yield cluster, gate


def _gone(pid: int) -> bool:
    """Whether ``pid`` has exited (reaped, or a zombie); it may vanish between two looks."""
    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def test_killing_a_dask_worker_mid_run_retries_the_run(slow, cluster, tmp_path):
    sweep_file, reference = slow
    cluster, gate = cluster
    release(gate, 0)  # seed 0 runs; the rest wait at the gate, one in each worker
    out = tmp_path / "dask.csv"
    sweep = sweeps.load_sweep(sweep_file)
    outcome: list = []
    failure: list[BaseException] = []

    def run() -> None:
        try:
            outcome.append(sweeps.run_sweep(sweep, out, scheduler=cluster.scheduler_address,
                                            progress=False))  # fmt: skip
        except BaseException as e:  # reported by the test thread below
            failure.append(e)

    runner = threading.Thread(target=run, daemon=True)
    with Client(cluster.scheduler_address, timeout="20s") as client:
        pids = client.run(os.getpid)  # worker address -> pid
        runner.start()

        def busy() -> list[str]:
            return [w for w, keys in client.processing().items()
                    if any(str(k).startswith("lienewton-sweep-") for k in keys)]  # fmt: skip

        # A worker holding a run, after at least one row: the runs are mid-flight.
        wait_for(lambda: rows(out) >= 1 and busy(), "a worker running a sweep task")
        victim = busy()[0]
        os.kill(pids[victim], signal.SIGKILL)
        wait_for(lambda: _gone(pids[victim]), "the killed worker to go")
        release(gate, *range(6))  # the killed run is rescheduled; let every run finish
        runner.join(TIMEOUT)
    assert not runner.is_alive(), "the sweep did not finish after the worker was killed"
    assert not failure, failure
    assert outcome[0].total == 6 and outcome[0].ran == 6
    got = untimed(out)
    assert set(got) == set(reference)  # every run has exactly one row
    errors = {i: line for i, line in got.items() if line != reference[i]}
    # allowed-failures = 3, one kill: the run was rescheduled and came back exact
    assert not errors, errors
