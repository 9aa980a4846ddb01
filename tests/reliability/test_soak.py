"""Soak: 200 short runs on 2 local workers leak no memory, processes or files (issue 7, part 6).

The cheapest grid point: the two-link with 5 control points (one free point per joint),
Newton, at most 3 iterations; 200 seeds.  A background thread samples the workers' RSS
(psutil) against the number of rows on disk; the growth per run after a warm-up must stay
below :data:`MAX_GROWTH_PER_RUN`, and so must the Python memory the parent keeps
(tracemalloc).  After the sweep the parent has the children, open files and threads it had
before.
"""

from __future__ import annotations

import gc
import threading
import time
import tracemalloc
from pathlib import Path

import numpy as np
import psutil
import pytest
from procs import pool_workers

from lienewton.harness.sweep import run as sweeps

# the soak: 200 runs on 2 workers (docs/layout.md, Tests)
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

RUNS = 200
WARM_UP = 40  # rows before the baseline: imports, numba caches, first allocations
# A worker's RSS may grow by less than this per run after the warm-up (both workers
# summed).  Measured here: 0 to 3 KiB per run (the allocator's arenas grow in steps);
# a leaked objective (its basis and quadrature arrays, ~50 KiB even at 5 control points)
# or a kept result per run would exceed it.
MAX_GROWTH_PER_RUN = 32 * 1024  # bytes
SOAK = f"""
name = "soak"
problems = ["two_link"]
solvers = ["newton"]
control_points = [5]
seeds = {list(range(RUNS))}
max_iter = 3
"""


class Sampler(threading.Thread):
    """(rows on disk, summed worker RSS) every 20 ms while the sweep runs."""

    def __init__(self, csv: Path) -> None:
        super().__init__(daemon=True)
        self.csv, self.samples, self.stop = csv, [], threading.Event()
        self.pids: set[int] = set()

    def run(self) -> None:
        me = psutil.Process()
        while not self.stop.is_set():
            rows = self.csv.read_bytes().count(b"\n") - 1 if self.csv.exists() else 0
            rss = 0
            workers = pool_workers(me.pid)
            for w in workers:
                try:
                    rss += w.memory_info().rss
                except psutil.NoSuchProcess:
                    rss = -1  # a worker left mid-sample: drop it
                    break
            if len(workers) == 2 and rss > 0:
                self.pids.update(w.pid for w in workers)
                self.samples.append((rows, rss))
            time.sleep(0.02)


def _alive(pid: int) -> bool:
    """Whether ``pid`` still runs (not reaped, not a zombie); it may vanish between looks."""
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def test_soak_200_runs_on_2_workers_no_growth_no_leaks(tmp_path):
    sweep_file = tmp_path / "soak.toml"
    sweep_file.write_text(SOAK)
    sweep = sweeps.load_sweep(sweep_file)
    me = psutil.Process()
    # The same sweep first, whole: what a process keeps once, whatever the number of
    # sweeps (multiprocessing's resource tracker, tqdm's monitor thread, the lazily imported
    # pandas of read_results: 7 MiB, counted as 35 KiB per run when it was left out) and the
    # allocator's high-water marks for a sweep of this size (a 2-run warm-up left 32 KiB
    # per run after the other reliability modules had run in the same process).  A leak
    # grows again in the second sweep; that is what is measured.
    sweeps.run_sweep(sweep, tmp_path / "warm.csv", workers=2, progress=False)
    sweeps.read_results(tmp_path / "warm.csv")
    gc.collect()
    before = {
        "children": {c.pid for c in me.children(recursive=True)},
        "fds": me.num_fds(),
        "files": {f.path for f in me.open_files()},
        "threads": {t.ident for t in threading.enumerate()},
    }
    rss_before = me.memory_info().rss
    # The parent's own leak check counts the Python memory the sweep keeps (tracemalloc):
    # its RSS depends on the allocator's history in this process (34 KiB per run after the
    # rest of the slow tier had run here, with the same sweep run once before; -15 KiB per
    # run alone), while a kept row, result or objective per run shows in both.
    tracemalloc.start()
    out = tmp_path / "soak.csv"
    sampler = Sampler(out)
    sampler.start()
    start = time.perf_counter()
    try:
        outcome = sweeps.run_sweep(sweep, out, workers=2, progress=False)
    finally:
        sampler.stop.set()
        sampler.join()
    elapsed = time.perf_counter() - start
    assert (outcome.total, outcome.ran, sum(outcome.statuses.values())) == (RUNS, RUNS, RUNS)
    assert sweeps.ERROR_STATUS not in outcome.statuses
    assert sorted(sweeps.read_results(out)["run_id"]) == sorted(s.run_id for s in sweep.runs())

    # Memory: the summed worker RSS's median over the first and the last quarter of the rows
    # after the warm-up.  Not two single samples: one may catch a worker mid-run or, once the
    # last row is written, exiting (rows == RUNS, left out); under load such endpoints gave
    # -46 to +65 KiB per run for a sweep whose medians grow by 2 KiB per run.
    late = [(r, m) for r, m in sampler.samples if WARM_UP <= r < RUNS]
    assert len(late) >= 20, f"too few samples ({len(sampler.samples)}) in {elapsed:.1f} s"
    quarter = (RUNS - WARM_UP) // 4
    first = [(r, m) for r, m in late if r < WARM_UP + quarter]
    last = [(r, m) for r, m in late if r >= RUNS - quarter]
    assert first and last, (len(first), len(last))
    (r0, m0), (r1, m1) = (np.median(np.array(w, dtype=float), axis=0) for w in (first, last))
    assert r1 - r0 >= RUNS // 2, (r0, r1)
    growth = (m1 - m0) / (r1 - r0)
    print(f"soak: {RUNS} runs in {elapsed:.1f} s; worker RSS {m0 / 2**20:.1f} -> "
          f"{m1 / 2**20:.1f} MiB over rows {r0:.0f}..{r1:.0f}: "
          f"{growth / 1024:.2f} KiB/run")  # fmt: skip
    assert growth < MAX_GROWTH_PER_RUN
    gc.collect()
    kept, _ = tracemalloc.get_traced_memory()  # what the sweep allocated and still holds
    tracemalloc.stop()
    rss = (me.memory_info().rss - rss_before) / RUNS  # the sweep's own process
    parent = kept / RUNS
    print(f"soak: parent keeps {parent / 1024:.2f} KiB per run of Python memory (RSS "
          f"{rss / 1024:.2f} KiB per run)")  # fmt: skip
    assert parent < MAX_GROWTH_PER_RUN
    assert len(sampler.pids) == 2  # one pool, never rebuilt: no worker died

    # Nothing left behind: no live workers, no open CSV, no extra threads or descriptors.
    def leftovers() -> tuple[list[int], list[str]]:
        alive = [p for p in sampler.pids if _alive(p)]
        threads = [t.name for t in threading.enumerate() if t.ident not in before["threads"]]
        return alive, threads

    deadline = time.monotonic() + 30  # generous: the workers are joined before return
    while any(leftovers()) and time.monotonic() < deadline:
        time.sleep(0.05)
    alive, threads = leftovers()
    assert not alive, f"pool workers {alive} outlived the sweep"
    assert not threads, f"threads {threads} outlived the sweep"
    assert {c.pid for c in me.children(recursive=True)} <= before["children"]
    assert {f.path for f in me.open_files()} <= before["files"]
    assert str(out) not in {f.path for f in me.open_files()}
    assert me.num_fds() <= before["fds"]
