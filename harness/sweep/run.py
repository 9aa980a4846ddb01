"""Sweeps: a grid of runs (problems × solvers × splines × quadrature × seeds), compared.

The parts, by responsibility:

* :mod:`lienewton.harness.sweep.spec` — the sweep file (every key documented there), the grid and
  the seeded start points;
* :mod:`lienewton.harness.sweep.runner` — one run (:func:`execute`, the worker entry point) and
  the process pool and Dask executors (:func:`run_specs`), with the thread pinning;
* :mod:`lienewton.harness.sweep.store` — ``results.csv`` (one row per run) and ``iterations.csv``
  (every run's convergence), fsync'ed appends, torn tails, the companion file names;
* :mod:`lienewton.harness.sweep.record` — the rerun recording ``sweep.rrd``;
* :mod:`lienewton.harness.sweep.profiles` — performance and data profiles, per-solver summary,
  ``summary.md`` and the PNG plots;
* this module — :func:`run_sweep`, which ties them together.  Its public names, and
  those of the parts that callers use, are importable from here.

What a sweep writes, beside its results CSV (names: :func:`companions`): each finished
run's iterations and then its row, at once (flushed and fsync'ed), in completion order;
the recording, each run logged as it ends into one stream on a temporary name, copied
into place at every checkpoint (every :data:`CHECKPOINT_RUNS` runs or
:data:`CHECKPOINT_S` seconds, whichever comes first) and renamed into place at the end
(``--resume`` first rebuilds it from the two CSVs); and at the end of a finished
sweep the profiles, ``summary.md`` and plots (``lienewton sweep-report`` writes them for
an interrupted one).  ``record=False`` turns the recording off; the report is written
with ``report=True`` (the ``lienewton sweep`` default).

One sweep per output: :func:`run_sweep` holds an exclusive lock on the CSV
(:mod:`lienewton.harness.sweep.lock`, ``.<name>.lock`` beside it, with the pid) from before
it opens any file until it returns; a second sweep on the same output is refused with the
holder's pid, and a lock left by a killed sweep is released by the kernel and taken over.

Resuming: with ``resume`` the run ids already in the CSV are skipped, error rows
included (delete a row to have it run again); a torn last line left by a kill is cut
off first, and the iterations of runs without a row are dropped (they run again).  The
CSV must be this sweep's: a row whose run id is not a run of this grid refuses the
resume before anything is changed, and so does a finished run whose settings outside
its id (``tol``, ``criterion``, ``max_iter``, ``max_time``, ``perturbation``,
``[options]``, the problem's definition and model file) differ from those the sweep
recorded in ``settings.json`` when it ran (:mod:`lienewton.harness.sweep.settings`).
Without ``resume`` an existing CSV is an error unless ``force`` starts it anew.  Ctrl-C
stops the workers and raises :class:`SweepInterrupted`; every finished row is already
on disk, and the recording is brought up to date first.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

from lienewton import solvers  # noqa: F401  (``lienewton.harness.sweep.run.solvers`` is the registry module, for callers)
from lienewton.harness.sweep import settings
from lienewton.harness.sweep.lock import OutputLocked, output_lock  # noqa: F401
from lienewton.harness.sweep.record import SweepRecorder, entity, write_recording  # noqa: F401
from lienewton.harness.sweep.runner import (  # noqa: F401  (re-exported)
    ERROR_STATUS,
    HISTORY,
    THREAD_ENV,
    error_row,
    execute,
    run_specs,
)
from lienewton.harness.sweep.spec import (  # noqa: F401  (re-exported)
    _KEYS,
    DEFAULT_MAX_TIME,
    DEFAULT_PERTURBATION,
    RunSpec,
    Sweep,
    SweepError,
    load_sweep,
    one_line,
    parse_sweep,
    run_id,
    start_point,
)
from lienewton.harness.sweep.store import (  # noqa: F401  (re-exported)
    COLUMNS,
    ITERATION_COLUMNS,
    ITERATION_TIMING_COLUMNS,
    TIMING_COLUMNS,
    IterationsFile,
    ResultsFile,
    companions,
    format_iterations,
    format_row,
    read_iterations,
    read_results,
)

# --workers above this many per CPU is refused: local workers are processes, and far more
# of them than CPUs only adds memory and start-up time (the cap says so, with the numbers).
WORKERS_PER_CPU = 4
CHECKPOINT_RUNS = 10  # runs between two rewrites of the recording ...
CHECKPOINT_S = 30.0  # ... or seconds, whichever comes first


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep; every finished run is already on disk.

    Attributes:
        path: the CSV.
        done: runs of this sweep with a row in the CSV.
        total: runs in the grid.
    """

    def __init__(self, path: Path, done: int, total: int):
        super().__init__(f"{done} of {total} runs are in {path}")
        self.path, self.done, self.total = path, done, total


class _CtrlC:
    """Ctrl-C that cannot get lost.

    Python raises KeyboardInterrupt wherever the main thread happens to be; raised inside
    a ``__del__`` or a weakref callback (pandas, multiprocessing and concurrent.futures
    run some) it is printed and swallowed, and the sweep would go on.  This handler also
    sets a flag, which the sweep loops check after every row and while they wait.
    """

    def __init__(self) -> None:
        self.pressed = False
        self.deferred = False  # inside a row's writes (:meth:`held`): raise after them
        self._previous: Any = None

    def _handler(self, signum, frame) -> None:
        self.pressed = True
        if not self.deferred:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def held(self):
        """Ctrl-C waits until the block ends (a row's CSV lines and its recording are
        written together, or neither), then raises."""
        self.deferred = True
        try:
            yield
        finally:
            self.deferred = False
        self.check()

    def check(self) -> None:
        """Raise KeyboardInterrupt if Ctrl-C was pressed."""
        if self.pressed:
            raise KeyboardInterrupt

    def __enter__(self) -> _CtrlC:
        # Only over Python's own handler, and only where handlers can be set at all.
        main = threading.current_thread() is threading.main_thread()
        if main and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


@dataclasses.dataclass
class SweepOutcome:
    """What :func:`run_sweep` did.

    Attributes:
        path: the CSV.
        total: runs in the grid.
        skipped: runs already in the CSV (``resume``).
        ran: runs executed now.
        statuses: status -> count over the grid's rows in the CSV.
        discarded_bytes: size of a torn last line dropped on resume.
        foreign: rows in the CSV that are not runs of this grid (always 0 now: such a
            CSV is refused on resume, and without it the CSV starts anew).
        iterations: the iterations CSV.
        dropped_iterations: its rows dropped on resume (runs without a results row).
        missing_histories: non-error runs in the results CSV without iterations (a CSV
            from before ``iterations.csv`` existed).
        recording: the rerun recording, or None (``record=False``).
        report: role -> file of the profiles and summary written (empty: ``report=False``).
    """

    path: Path
    total: int
    skipped: int
    ran: int
    statuses: dict[str, int]
    discarded_bytes: int = 0
    foreign: int = 0
    iterations: Path | None = None
    dropped_iterations: int = 0
    missing_histories: int = 0
    recording: Path | None = None
    report: dict[str, Path] = dataclasses.field(default_factory=dict)


def _is_tty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # None (no console) or closed
        return False


def run_sweep(
    sweep: Sweep,
    out: str | os.PathLike | None = None,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    resume: bool = False,
    force: bool = False,
    progress: bool | None = None,
    log: Callable[[str], None] | None = None,
    record: bool = True,
    report: bool = False,
) -> SweepOutcome:
    """Run every grid point of ``sweep`` not yet in the CSV, appending one row per run.

    Args:
        sweep: from :func:`load_sweep`.
        out: the CSV, anywhere (the command line's ``--out``); default the sweep's
            ``output`` key, which must stay inside the working directory
            (:func:`output_path`).
        workers: 1 runs in this process, serially; more uses a spawn process pool, of at
            most as many processes as runs to do (the log line says when that caps it);
            above :data:`WORKERS_PER_CPU` × ``os.cpu_count()`` it is refused.
        scheduler: address of a Dask scheduler; runs there instead (``workers`` unused).
        resume: skip the run ids already in the CSV (a torn last line is dropped).
        force: start an existing CSV anew.
        progress: tqdm bar on stderr; None shows it when stderr is a terminal.
        log: called with one line saying what is about to run (e.g. ``print``).
        record: keep the rerun recording beside the CSV (module docstring).
        report: write the profiles, ``summary.md`` and plots once every run has a row
            (``lienewton sweep`` does unless ``--no-report``; off by default here, since
            plotting a large sweep costs the calling process some seconds and memory).

    Raises:
        SweepError: the CSV exists without ``resume``/``force``, or is not a sweep CSV,
            or (``resume``) holds runs of another grid; the cluster is unreachable; the
            ``output`` key leaves the working directory, ``out`` does not end in .csv;
            ``workers`` is above its cap.
        OutputLocked: another sweep holds the output's lock (:mod:`.lock`; its pid named).
        SweepInterrupted: on Ctrl-C, after the pool is stopped (finished rows are kept).
    """
    if resume and force:
        raise SweepError("--resume and --force exclude each other: finish the CSV, or redo it")
    if not (isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1):
        raise SweepError(f"--workers: got {workers!r}, expected an integer >= 1")
    cpus = os.cpu_count() or 1
    cap = WORKERS_PER_CPU * cpus
    if workers > cap:  # a typo, not a plan: each worker is a process
        why = f"{WORKERS_PER_CPU} x the {cpus} CPUs os.cpu_count() reports"
        raise SweepError(f"--workers: got {workers}, expected at most {cap} ({why})")
    path = output_path(sweep, out)
    with output_lock(path):  # before any file is opened, truncated or resumed
        return _run_locked(sweep, path, workers=workers, scheduler=scheduler, resume=resume,
                           force=force, progress=progress, log=log, record=record,
                           report=report)  # fmt: skip


def output_path(sweep: Sweep, out: str | os.PathLike | None) -> Path:
    """The results CSV, resolved as the OS resolves it (so ``a/../dd`` creates no ``a``).

    ``out`` (the command line's ``--out``) may name any path ending in ``.csv`` (the rule
    of the ``output`` key; not a directory).  Without it the sweep file's
    ``output`` key (relative to the working directory) is used, and it must stay inside the
    working directory: an absolute path, or one that leaves it through ``..`` or a symbolic
    link, is refused (a sweep file from elsewhere must not write files anywhere; give such
    a path with ``--out``).  Without either, ``reports/sweeps/<name>/results.csv``.

    Raises:
        SweepError: naming the sweep file, the key and what was expected.
    """
    if out is not None:
        # the rule of the file's ``output`` key: the companions are named after a .csv
        if not str(out).endswith(".csv"):
            raise SweepError(f"--out: got {str(out)!r}, expected a path ending in .csv")
        resolved = Path(out).resolve()
        if resolved.is_dir():
            raise SweepError(f"--out: {str(out)!r} is a directory; expected the results "
                             f"CSV's path (e.g. {resolved / 'results.csv'})")  # fmt: skip
        return resolved
    if sweep.output:
        root, given = Path.cwd().resolve(), Path(sweep.output)
        resolved = (root / given).resolve()
        if given.is_absolute() or root not in resolved.parents:
            raise SweepError(
                f"{sweep.source}: key 'output': {sweep.output!r} resolves to {resolved}, "
                f"outside the working directory {root}; expected a relative path inside it "
                "(give a path elsewhere with --out on the command line)"
            )
        return resolved
    return sweep.output_path.resolve()


def _run_locked(sweep: Sweep, path: Path, *, workers: int, scheduler: str | None, resume: bool,
                force: bool, progress: bool | None, log: Callable[[str], None] | None,
                record: bool, report: bool) -> SweepOutcome:  # fmt: skip
    """:func:`run_sweep` once the output's lock is held."""
    from tqdm import tqdm

    files = companions(path)
    runs = sweep.runs()
    ids = {s.run_id for s in runs}
    checked: list[bool] = []

    def check(done: set[str]) -> None:  # before the resume changes anything on disk
        checked.append(settings.check(files["settings"], runs, done, sweep.source))

    results = ResultsFile(path, resume=resume, force=force, runs=ids, source=sweep.source,
                          check=check)  # fmt: skip
    try:
        iterations = IterationsFile(files["iterations"], resume=resume, keep=set(results.done))
    except BaseException:
        results.close()
        raise
    try:
        settings.write(files["settings"], runs)  # before the first run
    except BaseException:
        results.close()
        iterations.close()
        raise
    if results.done and checked == [False] and log is not None:
        log(f"note: {files['settings'].name} was missing beside {path} (a sweep from before "
            f"it was written): the settings of its {len(results.done)} finished runs were "
            "not checked against the sweep file")
    done_before = results.done & ids
    todo = [s for s in runs if s.run_id not in results.done]
    # No more pool workers than runs to do (the pool would start no more processes
    # anyway: one run per worker is in flight); the log line says so when it caps.
    pool = min(workers, max(len(todo), 1))
    capped = ""
    if todo and pool < workers:
        capped = f" (--workers {workers}, capped at the {len(todo)} run(s) to do)"
    if log is not None:
        where = (
            f"on Dask at {scheduler}"
            if scheduler is not None
            else f"on {pool} local worker{'s' if pool > 1 else ''}{capped}"
            if workers > 1
            else "in-process"
        )
        log(
            f"sweep {sweep.name}: {len(runs)} runs, {len(done_before)} already in {path}, "
            f"{len(todo)} to run {where}"
        )
    show = _is_tty(sys.stderr) if progress is None else progress
    bar = tqdm(
        total=len(runs),
        initial=len(done_before),
        desc=sweep.name,
        unit="run",
        file=sys.stderr,
        disable=not show,
        dynamic_ncols=True,
    )
    ran = 0
    since = 0  # runs since the last checkpoint of the recording
    last_checkpoint = time.monotonic()
    recorder = None
    if record:
        try:
            recorder = SweepRecorder(files["recording"])
            if resume:  # --resume rebuilds the recording from the CSVs first
                recorder.add_frames(read_results(path), read_iterations(files["iterations"]))
        except BaseException:
            bar.close()
            results.close()
            iterations.close()
            if recorder is not None:
                recorder.close()
            raise

    ctrl_c = _CtrlC()

    def sink(row: dict[str, Any]) -> None:
        nonlocal ran, since, last_checkpoint
        history = row.get(HISTORY) or ()
        # A Ctrl-C between the CSV row and the recording's run lost that run from the
        # recording (seen once in a loaded test run): it waits for the row's writes.
        with ctrl_c.held():
            # Iterations first: a run with a results row then always has its iterations.
            iterations.write(row["run_id"], history)
            results.write(row)
            ran += 1
            since += 1
            bar.update(1)
            if recorder is not None:
                cols = [(h[0], h[1], h[2], h[-1]) for h in history]  # iteration, J, ‖pg‖, t
                recorder.add(row["problem"], row["solver"], row["run_id"], row["status"],
                             row.get("message"), cols)  # fmt: skip
                if since >= CHECKPOINT_RUNS or time.monotonic() - last_checkpoint >= CHECKPOINT_S:
                    recorder.checkpoint()
                    since, last_checkpoint = 0, time.monotonic()

    interrupted = False
    try:
        with ctrl_c:
            # a pool stays a pool (crash isolation) even for one run: at least 2 slots,
            # of which it starts only as many processes as it has runs
            slots = max(pool, 2) if workers > 1 else 1
            run_specs(todo, sink, workers=slots, scheduler=scheduler, poll=ctrl_c.check)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        results.close()  # flushes a row that Ctrl-C caught between write and flush
        iterations.close()
        if recorder is not None:
            recorder.close()  # also after Ctrl-C: the recording of every finished run
    frame = read_results(path)  # the counts come from what is on disk
    mine = frame[frame["run_id"].isin(ids)]
    if interrupted:
        raise SweepInterrupted(path, int(mine["run_id"].nunique()), len(runs))
    written: dict[str, Path] = {}
    if report:
        from lienewton.harness.sweep.profiles import write_report

        written = write_report(path, files["iterations"], name=sweep.name)
    statuses = dict(sorted(Counter(mine["status"]).items()))
    no_history = iterations.missing - set(frame.loc[frame["status"] == ERROR_STATUS, "run_id"])
    return SweepOutcome(
        path=path,
        total=len(runs),
        skipped=len(done_before),
        ran=ran,
        statuses=statuses,
        discarded_bytes=results.discarded,
        foreign=int((~frame["run_id"].isin(ids)).sum()),
        iterations=files["iterations"],
        dropped_iterations=iterations.dropped,
        missing_histories=len(no_history),
        recording=files["recording"] if record else None,
        report=written,
    )
