"""Running a sweep's runs: one run (:func:`execute`), a process pool, a Dask cluster.

Execution (:func:`run_specs`): in-process and serial by default, or a local process
pool (``workers > 1``, spawn context), or an existing Dask cluster (``scheduler``).
Workers receive the picklable :class:`~models.problem.Problem` and the run parameters
(:class:`~harness.sweep_spec.RunSpec`) and build the objective themselves.  Pool and
Dask workers run with BLAS and numba limited to one thread (see :data:`THREAD_ENV`).
On a Dask cluster the workers must import this project and read the problem's MJCF path
(a shared file system); a run whose worker dies is retried by Dask and, if it cannot
finish, recorded as an error row.  A pool run that kills its worker is retried alone
once, then recorded as an error row (see :func:`_run_pool`).

Workers write nothing: each run comes back as one row dict (the keys of
:data:`~harness.sweep_store.COLUMNS`) which also holds, under :data:`HISTORY`, the run's
per-iterate history (the values of ``ITERATION_COLUMNS[1:]``, one tuple per iterate;
empty for an error row).  The caller's sink writes both.  A run with ``starts`` > 1 is a
multi-start (:func:`_multistart_row`; the row's meaning is in
:mod:`lienewton.harness.sweep.spec`).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness import multistart
from lienewton.harness.sweep.spec import (
    ERROR_STATUS,
    RunSpec,
    SweepError,
    one_line,
    start_point,
)
from lienewton.harness.validation.stationarity import ctol_of, measure_result

HISTORY = "history"  # the row key of a run's per-iterate history (not a CSV column)

# One thread for BLAS/OpenMP and numba in every pool or Dask worker.  Several workers
# share the cores anyway, and a reduction split over a varying number of threads sums in a
# varying order: pinning to one thread makes every run's floating-point result bitwise
# repeatable, whatever the machine's core count or the number of workers.  (The objective
# is also built with ``threads=1``, which fixes numba's split in every mode; the in-process
# serial mode leaves the caller's environment, and so its BLAS threads, alone.)
THREAD_ENV: dict[str, str] = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}


def _history(result) -> list[tuple]:
    """The row's history: (iteration, J, grad_norm, step, nfev, ngev, nhev,
    constraint_violation, outer, wall_time_s), the counts as each iterate's record has them
    (``lienewton.solvers.result.IterationRecord``; violation 0.0 and outer 0 for a run
    without constraints)."""
    return [(int(h.iteration), float(h.fun), float(h.grad_norm), float(h.step), int(h.nfev),
             int(h.ngev), int(h.nhev), float(h.violation or 0.0), int(h.outer or 0),
             float(h.elapsed)) for h in result.history]  # fmt: skip


def _constraint_columns(result) -> dict[str, Any]:
    """The row's constraint columns (:mod:`lienewton.solvers.augmented_lagrangian`)."""
    return {"constraint_violation": float(result.constraint_violation),
            "outer_iterations": int(result.outer_iterations),
            "multiplier_norm": float(result.multiplier_norm)}  # fmt: skip


def _base_row(spec: RunSpec) -> dict[str, Any]:
    return {
        "run_id": spec.run_id,
        "problem": spec.problem.name,
        "solver": spec.solver,
        "control_points": spec.control_points,
        "degree": spec.degree,
        "points_per_span": spec.points_per_span,
        "seed": spec.seed,
    }


def error_row(spec: RunSpec, exc: BaseException | str, wall_time: float | None = None) -> dict:
    """The row of a failed run: status "error", the exception as its message."""
    if isinstance(exc, BaseException):
        text = f"{type(exc).__name__}: {one_line(str(exc)) or 'no message'}"
    else:
        text = one_line(exc)
    if spec.problem.name not in text:
        text = f"{spec.problem.name}: {text}"
    row = _base_row(spec)
    row.update(status=ERROR_STATUS, converged=False, message=text, wall_time_s=wall_time)
    row[HISTORY] = []
    return row


# The environment variable of a gate: with GATE_ENV=DIR, the run of seed s waits until the
# file DIR/s<s> exists before it starts.  It lets a test stop a sweep at a row it chooses
# (tests/test_sweep.py, tests/reliability/test_sweep_faults.py: killed midway, resumed)
# without racing the sweep's own speed; unset, as it is for every user, nothing waits.
GATE_ENV = "LIENEWTON_SWEEP_GATE"
GATE_POLL = 0.01  # s between looks at the gate


def _wait_at_gate(gate: str, seed: int) -> None:
    """Block until ``gate``/s<seed> exists (:data:`GATE_ENV`)."""
    path = os.path.join(gate, f"s{seed}")
    while not os.path.exists(path):
        time.sleep(GATE_POLL)


def _pin_threads() -> None:
    # Effective for every library imported after this call (numba, if not yet loaded);
    # the pools also set these before their workers start, which covers numpy's BLAS.
    os.environ.update(THREAD_ENV)


def execute(spec: RunSpec, pin_threads: bool = True) -> dict[str, Any]:
    """Build and solve one run; never raises :class:`Exception` (failures become rows).

    This is the worker entry point.  The row holds the run's history under
    :data:`HISTORY` (see the module docstring).  ``pin_threads`` sets :data:`THREAD_ENV` in the
    process (pool and Dask workers; not the in-process serial mode, whose environment
    belongs to the caller).
    """
    if pin_threads:
        _pin_threads()
    gate = os.environ.get(GATE_ENV)
    if gate:
        _wait_at_gate(gate, spec.seed)
    start = time.perf_counter()
    try:
        problem = spec.problem.replace(
            control_points=spec.control_points,
            degree=spec.degree,
            points_per_span=spec.points_per_span,
        )
        built = build(problem, threads=1)
        obj = built.objective
        if spec.starts > 1:
            found = multistart.multistart(built, spec.solver, spec.starts, spec.seed,
                                          tol=spec.tol, criterion=spec.criterion,
                                          max_iter=spec.max_iter, max_time=spec.max_time,
                                          options=dict(spec.options))  # fmt: skip
            return {**_multistart_row(spec, found), **_stationarity(obj, found.result, spec)}
        x0 = start_point(obj, spec.seed, spec.perturbation)
        result = solvers.minimize(
            obj,
            method=spec.solver,
            x0=x0,
            tol=spec.tol,
            criterion=spec.criterion,
            max_iter=spec.max_iter,
            max_time=spec.max_time,
            options=dict(spec.options),
        )
        measured = _stationarity(obj, result, spec)
    except Exception as exc:  # a failed run is a row; the sweep goes on
        return error_row(spec, exc, time.perf_counter() - start)
    row = _base_row(spec)
    row.update(
        status=result.status.name.lower(),
        converged=bool(result.success),
        message=one_line(result.message),
        iterations=int(result.nit),
        nfev=int(result.nfev),
        ngev=int(result.ngev),
        nhev=int(result.nhev),
        cost=float(result.fun),
        grad_norm=float(result.grad_norm),
        best_cost=float(result.best_fun),
        time_to_best_s=float(result.time_to_best),
        wall_time_s=float(result.wall_time),
        **measured,
        **_constraint_columns(result),
    )
    row[HISTORY] = _history(result)
    return row


def _stationarity(obj, result, spec: RunSpec) -> dict[str, Any]:
    """The harness's own measure at the returned x, the row's ``stationarity*`` columns
    (:mod:`lienewton.harness.validation.stationarity`; one test per problem, the run's
    ``criterion`` and ``tol``, for every method)."""
    st = measure_result(obj, result, tol=spec.tol, criterion=spec.criterion,
                        ctol=ctol_of(spec.options))  # the run's own ctol option, if any
    return {"stationarity": st.residual, "stationarity_violation": st.violation,
            "stationary": st.stationary, "stationarity_tol": st.threshold}  # fmt: skip


def _multistart_row(spec: RunSpec, found: multistart.MultiStart) -> dict[str, Any]:
    """The row of a multi-start run: the kept run's outcome, the starts' summed work, and
    their histories one after another (:mod:`lienewton.harness.sweep.spec`)."""
    kept = found.result
    results = [r.result for r in found.runs]
    k = 0 if found.kept is None else found.kept
    before = sum(r.wall_time for r in results[:k])  # the starts run one after another
    lo, hi = found.spread
    minima = f"; {len(results)} starts: {found.minima_text}"
    if found.minima:
        minima += f", J {lo:.10g}" + (f" to {hi:.10g}" if found.disagree else "")
    row = _base_row(spec)
    row.update(
        status=kept.status.name.lower(),
        converged=bool(kept.success),
        message=one_line(kept.message) + minima,
        iterations=int(sum(r.nit for r in results)),
        nfev=int(sum(r.nfev for r in results)),
        ngev=int(sum(r.ngev for r in results)),
        nhev=int(sum(r.nhev for r in results)),
        cost=float(kept.fun),
        grad_norm=float(kept.grad_norm),
        best_cost=float(min(r.best_fun for r in results)),
        time_to_best_s=float(before + kept.time_to_best),
        wall_time_s=float(sum(r.wall_time for r in results)),
        **_constraint_columns(kept),
    )
    history: list[tuple] = []
    it = nf = ng = nh = 0
    elapsed = 0.0
    for r in results:
        for h in _history(r):
            history.append((it + h[0], h[1], h[2], h[3], nf + h[4], ng + h[5], nh + h[6],
                            h[7], h[8], elapsed + h[9]))  # fmt: skip
        it, nf, ng, nh = it + r.nit + 1, nf + r.nfev, ng + r.ngev, nh + r.nhev
        elapsed += r.wall_time
    row[HISTORY] = history
    return row


# --------------------------------------------------------------------------- execution


@contextlib.contextmanager
def _thread_env() -> Iterator[None]:
    """:data:`THREAD_ENV` in os.environ while a pool lives (spawned workers inherit it)."""
    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _init_worker() -> None:
    # Runs first in each spawned worker.  By now the worker has imported this module (and
    # so numpy) to unpickle this function, which is why the parent puts THREAD_ENV into
    # os.environ before it creates the pool: the variables are then in the worker's
    # environment from its first instruction, before numpy or numba load.
    # Ctrl-C is the parent's to handle: it stops the workers itself (see _run_pool).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _pin_threads()


Sink = Callable[[dict[str, Any]], None]


def _run_serial(todo: Sequence[RunSpec], sink: Sink) -> None:
    for spec in todo:
        sink(execute(spec, pin_threads=False))


def _run_pool(todo: Sequence[RunSpec], workers: int, sink: Sink, poll: Callable[[], None]) -> None:
    """The runs on a spawn process pool; a run that kills its worker becomes an error row.

    At most one run per worker is in flight, so when a worker dies (segfault, OOM killer)
    and the pool breaks, the runs in flight are the only suspects.  Each suspect is then
    run again alone in a fresh pool: the one that breaks it a second time is the culprit
    and gets an error row; the others finish normally.  No run is lost.  ``poll`` is
    called about every 0.2 s while waiting (it raises KeyboardInterrupt after Ctrl-C).
    """
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    pending = deque(todo)
    suspects: deque[RunSpec] = deque()
    ctx = multiprocessing.get_context("spawn")
    with _thread_env():
        while pending or suspects:
            pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker)
            inflight: dict[Any, RunSpec] = {}
            alone: set[str] = set()  # run ids of suspects now running alone
            broken = clean = False
            try:
                while True:
                    if not broken and suspects and not inflight:
                        spec = suspects.popleft()
                        try:
                            inflight[pool.submit(execute, spec)] = spec
                            alone.add(spec.run_id)
                        except BrokenProcessPool:  # broke since its last future came back
                            suspects.appendleft(spec)
                            broken = True
                    while not (broken or suspects or alone) and pending and len(inflight) < workers:
                        spec = pending.popleft()
                        try:
                            inflight[pool.submit(execute, spec)] = spec
                        except BrokenProcessPool:
                            # A worker died while the finished runs were being written: the
                            # pool is found broken here, before any future says so.  The
                            # run was never started; it goes back to the queue, and the
                            # runs in flight come back as suspects below.
                            pending.appendleft(spec)
                            broken = True
                    if not inflight:
                        break
                    done, _ = wait(inflight, timeout=0.2, return_when=FIRST_COMPLETED)
                    poll()
                    for fut in done:
                        spec = inflight.pop(fut)
                        was_alone = spec.run_id in alone
                        alone.discard(spec.run_id)
                        try:
                            row = fut.result()
                        except BrokenProcessPool as exc:
                            broken = True
                            if not was_alone:
                                suspects.append(spec)
                                continue
                            row = error_row(
                                spec,
                                "the worker process died during this run, twice (the second "
                                f"time running alone): {exc}",
                            )
                        except Exception as exc:  # e.g. a pickling error
                            row = error_row(spec, exc)
                        sink(row)
                clean = True
            finally:
                if not clean:  # Ctrl-C or a failing sink: stop the workers now
                    for proc in list((getattr(pool, "_processes", None) or {}).values()):
                        proc.terminate()
                pool.shutdown(wait=True, cancel_futures=True)


def _dask_plugin():
    """A Dask worker plugin that applies :data:`THREAD_ENV` on every worker.

    Dask's nanny already starts workers with OMP/MKL/OPENBLAS_NUM_THREADS=1 (its default
    ``distributed.nanny.pre-spawn-environ``); the plugin adds NUMBA_NUM_THREADS before
    the first task imports numba.  Defined in a function so that importing this module
    does not import distributed; cloudpickle ships the class by value.
    """
    from distributed import WorkerPlugin

    env = dict(THREAD_ENV)

    class PinThreads(WorkerPlugin):
        idempotent = True

        def setup(self, worker) -> None:
            # Only the captured dict and os: calling _pin_threads made the worker import
            # this module to unpickle the plugin, and numba with it, before the variable
            # was set, so Dask workers ran numba on every core (found by
            # tests/reliability/test_sweep_determinism.py).
            import os

            os.environ.update(env)

    return PinThreads()


def _run_dask(todo: Sequence[RunSpec], address: str, sink: Sink) -> None:
    from distributed import Client, as_completed

    try:
        client = Client(address, timeout="20s")
    except (OSError, TimeoutError, ValueError) as e:
        raise SweepError(f"--scheduler {address}: cannot connect: {one_line(str(e))}") from None
    futures: dict[Any, RunSpec] = {}
    try:
        client.register_plugin(_dask_plugin(), name="lienewton-pin-threads")
        for spec in todo:
            # retries=1: a run whose task fails outside execute() is tried once more; a
            # worker that dies is handled by the scheduler (distributed.scheduler.
            # allowed-failures), which reschedules the task and finally raises
            # KilledWorker, recorded below as an error row: no run is silently lost.
            fut = client.submit(
                execute,
                spec,
                pure=False,
                retries=1,
                key=f"lienewton-sweep-{spec.run_id}-{os.urandom(4).hex()}",
            )
            futures[fut] = spec
        for fut in as_completed(list(futures)):
            spec = futures.pop(fut)
            try:
                row = fut.result()
            except Exception as exc:  # KilledWorker, lost data, ...
                row = error_row(spec, exc)
            fut.release()
            sink(row)
    finally:
        if futures:
            client.cancel(list(futures))
        client.close()


def run_specs(
    specs: Sequence[RunSpec],
    sink: Callable[[dict[str, Any]], None],
    *,
    workers: int = 1,
    scheduler: str | None = None,
    poll: Callable[[], None] = lambda: None,
) -> None:
    """Execute runs and hand each row to ``sink`` (in the calling process) as it finishes.

    In-process for ``workers == 1``, on a spawn process pool for more, on the Dask
    cluster at ``scheduler`` if given.  Every spec yields exactly one row, a failed or
    lost run an error row.  The pool calls ``poll`` while it waits.
    """
    if not specs:
        return
    if scheduler is not None:
        _run_dask(specs, scheduler, sink)
    elif workers > 1:
        _run_pool(specs, workers, sink, poll)
    else:
        _run_serial(specs, sink)
