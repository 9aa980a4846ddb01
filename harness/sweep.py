"""Sweeps: a grid of runs (problems × solvers × splines × quadrature × seeds), one CSV row each.

A sweep file is TOML.  Every key, with its default (all but ``problems`` and
``solvers`` are optional):

.. code-block:: toml

    name = "two_link_grid"        # default: the file stem; names the default output folder
    description = "..."           # free text, ignored
    problems = ["two_link", "my_arm.toml"]  # bundled names, or paths (ending in .toml or
                                  # holding a "/") relative to this file, or absolute
    solvers = ["newton", "bfgs"]  # names from solvers.METHODS
    control_points = [7, 9]       # per joint; default: each problem's own
    degree = [3]                  # spline degree; default: each problem's own
    points_per_span = [10]        # Gauss–Legendre nodes per knot span; default: the problem's
    seeds = [0, 1]                # start points, default [0] (see below)
    perturbation = 0.1            # σ of the start perturbation, rad (hinges) or m (slides)
    tol = 1e-2                    # projected-gradient tolerance (absolute criterion)
    max_iter = 50                 # iteration limit; default: each solver's own
    max_time = 60.0               # wall-clock budget per run, s
    output = "results.csv"        # CSV path, relative to the working directory;
                                  # default reports/sweeps/<name>/results.csv

The grid axes (``problems`` ... ``seeds``) are non-empty lists without repeats; the
runs are their Cartesian product, in that order.  Unknown keys, wrong types and
unknown solvers or problems are :class:`~models.errors.ProblemError` naming the file
and the key.  Problems are loaded when the sweep file is read (so a typo fails before
any run), but built per run: a problem that fails to build (a closed chain, bounds
that exclude the start, a spline with too few control points for its degree) is a
failed run, not a failed sweep.  A problem with an ``[initial_guess]`` has a fixed
number of free control points, so sweeping its ``control_points`` gives error rows.

Start points: seed 0 is the problem's own x0 (its ``[initial_guess]`` or the even
spacing between start and end).  Seed k > 0 is
``clip(x0 + numpy.random.default_rng(k).normal(0.0, perturbation, n), lower, upper)``,
so every solver of a grid point starts from the same perturbed point.

Results: one CSV row per run, appended (and flushed and fsync'ed) the moment the run
finishes, so rows are in completion order.  Columns are :data:`COLUMNS`; ``run_id`` is
``problem|solver|m<control points>|k<degree>|q<points per span>|s<seed>`` (e.g.
``two_link|newton|m9|k3|q10|s0``).  ``status`` is the solver's status in lower case
(``converged``, ``max_iter``, ``budget_exhausted``, ...) or ``error`` when building
or solving raised (``message`` then holds the exception, one line).  ``cost`` is J at
the final iterate, ``best_cost`` the lowest J seen.  Timing columns, and only they,
end in ``_s`` (:data:`TIMING_COLUMNS`); everything else is deterministic: the same
sweep gives the same rows whichever way it is executed.  :func:`read_results` reads
the file back, ignoring a torn last line.

Execution (:func:`run_sweep`): in-process and serial by default, or a local process
pool (``workers > 1``, spawn context), or an existing Dask cluster (``scheduler``).
Workers receive the picklable :class:`~models.problem.Problem` and the run parameters
(:class:`RunSpec`) and build the objective themselves.  Pool and Dask workers run with
BLAS and numba limited to one thread (see :data:`THREAD_ENV`).  On a Dask cluster the
workers must import this project and read the problem's MJCF path (a shared file
system); a run whose worker dies is retried by Dask and, if it cannot finish, recorded
as an error row.  A pool run that kills its worker is retried alone once, then recorded
as an error row (see :func:`_run_pool`).

Resuming: with ``resume`` the run ids already in the CSV are skipped, error rows
included (delete a row to have it run again); a torn last line left by a kill is cut
off first.  Without ``resume`` an existing CSV is an error unless ``force`` starts it
anew.  Ctrl-C stops the workers and raises :class:`SweepInterrupted`; every finished
row is already on disk.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import itertools
import math
import multiprocessing
import os
import re
import signal
import sys
import threading
import time
import tomllib
from collections import Counter, deque
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import solvers
from models import problem as problems
from models.errors import LieNewtonError, ProblemError

COLUMNS: tuple[str, ...] = (
    "run_id", "problem", "solver", "control_points", "degree", "points_per_span", "seed",
    "status", "converged", "message", "iterations", "nfev", "ngev", "nhev", "cost",
    "grad_norm", "best_cost", "time_to_best_s", "wall_time_s",
)  # fmt: skip
TIMING_COLUMNS: tuple[str, ...] = tuple(c for c in COLUMNS if c.endswith("_s"))
ERROR_STATUS = "error"
DEFAULT_MAX_TIME = 60.0  # s per run
DEFAULT_PERTURBATION = 0.1  # rad (hinges) or m (slides)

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

_INT_COLUMNS = (
    "control_points", "degree", "points_per_span", "seed", "iterations", "nfev", "ngev",
    "nhev",
)  # fmt: skip
_FLOAT_COLUMNS = ("cost", "grad_norm", "best_cost", "time_to_best_s", "wall_time_s")
_READ_DTYPES = (
    {c: "Int64" for c in _INT_COLUMNS}
    | {c: "float64" for c in _FLOAT_COLUMNS}
    | {
        "run_id": str,
        "problem": str,
        "solver": str,
        "status": str,
        "message": str,
        "converged": bool,
    }
)
_KEYS = {
    "name",
    "description",
    "problems",
    "solvers",
    "control_points",
    "degree",
    "points_per_span",
    "seeds",
    "perturbation",
    "tol",
    "max_iter",
    "max_time",
    "output",
}


class SweepError(LieNewtonError):
    """A sweep cannot run as asked (existing CSV, foreign CSV header, unreachable cluster)."""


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


# --------------------------------------------------------------------------- sweep file


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One grid point: everything a worker needs, all picklable (no live MuJoCo objects)."""

    run_id: str
    problem: problems.Problem
    solver: str
    control_points: int
    degree: int
    points_per_span: int
    seed: int
    perturbation: float
    tol: float
    max_iter: int | None
    max_time: float


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A validated sweep file (see the module docstring for the keys)."""

    name: str
    source: str
    problems: tuple[problems.Problem, ...]
    solvers: tuple[str, ...]
    control_points: tuple[int, ...] | None
    degree: tuple[int, ...] | None
    points_per_span: tuple[int, ...] | None
    seeds: tuple[int, ...]
    perturbation: float = DEFAULT_PERTURBATION
    tol: float = 1e-2
    max_iter: int | None = None
    max_time: float = DEFAULT_MAX_TIME
    output: str | None = None

    @property
    def output_path(self) -> Path:
        """The CSV: ``output`` or ``reports/sweeps/<name>/results.csv`` (cwd-relative)."""
        return (
            Path(self.output)
            if self.output
            else Path("reports", "sweeps", self.name, "results.csv")
        )

    def runs(self) -> list[RunSpec]:
        """Every grid point, in grid order."""
        out = []
        for p, solver in itertools.product(self.problems, self.solvers):
            axes = (
                self.control_points or (p.control_points,),
                self.degree or (p.degree,),
                self.points_per_span or (p.points_per_span,),
                self.seeds,
            )
            for m, k, q, seed in itertools.product(*axes):
                out.append(
                    RunSpec(
                        run_id(p.name, solver, m, k, q, seed),
                        p,
                        solver,
                        m,
                        k,
                        q,
                        seed,
                        self.perturbation,
                        self.tol,
                        self.max_iter,
                        self.max_time,
                    )
                )
        return out


def run_id(
    problem: str, solver: str, control_points: int, degree: int, points_per_span: int, seed: int
) -> str:
    """The stable key of a grid point, e.g. ``two_link|newton|m9|k3|q10|s0``."""
    return f"{problem}|{solver}|m{control_points}|k{degree}|q{points_per_span}|s{seed}"


def _what(v: Any) -> str:
    return f"{v!r} ({type(v).__name__})"


def _int_list(where: str, key: str, v: Any, minimum: int) -> tuple[int, ...]:
    expected = f"a non-empty list of distinct integers >= {minimum}"
    if not isinstance(v, list):
        raise ProblemError(f"{where}: key {key!r}: got {_what(v)}, expected {expected}")
    if not v:
        raise ProblemError(f"{where}: key {key!r}: empty list (no runs), expected {expected}")
    for i, x in enumerate(v):
        if not isinstance(x, int) or isinstance(x, bool) or x < minimum:
            raise ProblemError(
                f"{where}: key '{key}[{i}]': got {_what(x)}, expected an integer >= {minimum}"
            )
    if len(set(v)) != len(v):
        raise ProblemError(f"{where}: key {key!r}: values repeat in {v}, expected {expected}")
    return tuple(v)


def _str_list(where: str, key: str, v: Any) -> tuple[str, ...]:
    expected = "a non-empty list of distinct strings"
    if not isinstance(v, list):
        raise ProblemError(f"{where}: key {key!r}: got {_what(v)}, expected {expected}")
    if not v:
        raise ProblemError(f"{where}: key {key!r}: empty list (no runs), expected {expected}")
    for i, x in enumerate(v):
        if not isinstance(x, str) or not x:
            raise ProblemError(
                f"{where}: key '{key}[{i}]': got {_what(x)}, expected a non-empty string"
            )
    if len(set(v)) != len(v):
        raise ProblemError(f"{where}: key {key!r}: values repeat in {v}, expected {expected}")
    return tuple(v)


def _positive(where: str, key: str, v: Any, *, zero: bool = False) -> float:
    ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    if not ok or not (v >= 0 if zero else v > 0):
        what = "a finite number >= 0" if zero else "a finite number > 0"
        raise ProblemError(f"{where}: key {key!r}: got {_what(v)}, expected {what}")
    return float(v)


def _load_entry(where: str, base: Path, i: int, entry: str) -> problems.Problem:
    """A ``problems`` entry: a bundled name, or a path relative to the sweep file."""
    target: str | Path = entry
    if entry.endswith(".toml") or "/" in entry or os.sep in entry:
        path = Path(entry)
        target = path if path.is_absolute() else base / path
    try:
        return problems.load_problem(target)
    except LieNewtonError as e:
        raise ProblemError(f"{where}: key 'problems[{i}]': {e}") from None


def parse_sweep(data: dict[str, Any], where: str, base: Path | None = None) -> Sweep:
    """Validate a parsed sweep table (``where`` names the file in messages).

    Raises:
        ProblemError: naming ``where``, the key and what was expected.
    """
    base = base if base is not None else Path.cwd()
    extra = sorted(set(data) - _KEYS)
    if extra:
        raise ProblemError(f"{where}: unknown key {extra[0]!r}; expected one of {sorted(_KEYS)}")
    for key in ("problems", "solvers"):
        if key not in data:
            raise ProblemError(f"{where}: missing key {key!r}")
    name = data.get("name", Path(where).stem)
    if (
        not isinstance(name, str)
        or not re.fullmatch(r"[A-Za-z0-9_.-]+", name)
        or name in {".", ".."}
    ):
        raise ProblemError(
            f"{where}: key 'name': got {_what(name)}, expected a name of letters, "
            "digits, '_', '-' or '.' (it names the output folder)"
        )
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ProblemError(
            f"{where}: key 'description': got {_what(description)}, expected a string"
        )
    entries = _str_list(where, "problems", data["problems"])
    loaded = tuple(_load_entry(where, base, i, e) for i, e in enumerate(entries))
    seen: dict[str, int] = {}
    for i, p in enumerate(loaded):
        if "|" in p.name:
            raise ProblemError(
                f"{where}: key 'problems[{i}]': problem name {p.name!r} contains "
                "'|', which separates the fields of a run id"
            )
        if p.name in seen:
            raise ProblemError(
                f"{where}: key 'problems': entries {seen[p.name]} and {i} are "
                f"both named {p.name!r}; run ids need distinct problem names"
            )
        seen[p.name] = i
    names = _str_list(where, "solvers", data["solvers"])
    for i, s in enumerate(names):
        if s not in solvers.METHODS:
            raise ProblemError(
                f"{where}: key 'solvers[{i}]': unknown solver {s!r}; expected one "
                f"of {', '.join(solvers.METHODS)}"
            )
    axes = {}
    for key in ("control_points", "degree", "points_per_span"):
        axes[key] = _int_list(where, key, data[key], 1) if key in data else None
    seeds = _int_list(where, "seeds", data["seeds"], 0) if "seeds" in data else (0,)
    max_iter = data.get("max_iter")
    if max_iter is not None and (
        not isinstance(max_iter, int) or isinstance(max_iter, bool) or max_iter < 0
    ):
        raise ProblemError(
            f"{where}: key 'max_iter': got {_what(max_iter)}, expected an integer >= 0"
        )
    output = data.get("output")
    if output is not None and (not isinstance(output, str) or not output.endswith(".csv")):
        raise ProblemError(
            f"{where}: key 'output': got {_what(output)}, expected a path ending in .csv"
        )
    return Sweep(
        name=name,
        source=where,
        problems=loaded,
        solvers=names,
        control_points=axes["control_points"],
        degree=axes["degree"],
        points_per_span=axes["points_per_span"],
        seeds=seeds,
        perturbation=_positive(
            where, "perturbation", data.get("perturbation", DEFAULT_PERTURBATION), zero=True
        ),
        tol=_positive(where, "tol", data.get("tol", 1e-2)),
        max_iter=max_iter,
        max_time=_positive(where, "max_time", data.get("max_time", DEFAULT_MAX_TIME)),
        output=output,
    )


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and validate a sweep file.

    Raises:
        ProblemError: unreadable file, invalid TOML, or a bad key (named in the message).
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ProblemError(f"{path}: not valid TOML: {e}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ProblemError(f"{path}: cannot read the sweep file: {e}") from None
    return parse_sweep(data, str(path), base=path.parent)


# --------------------------------------------------------------------------- one run


def start_point(obj, seed: int, perturbation: float) -> np.ndarray:
    """x0 of a seed: the problem's own for 0, else x0 + N(0, σ²) clipped into the bounds."""
    x0 = np.array(obj.x0, dtype=float)
    if seed == 0:
        return x0
    x = x0 + np.random.default_rng(seed).normal(0.0, perturbation, size=x0.shape)
    lo = np.full(x.shape, -np.inf) if obj.lower is None else np.asarray(obj.lower, dtype=float)
    hi = np.full(x.shape, np.inf) if obj.upper is None else np.asarray(obj.upper, dtype=float)
    return np.clip(x, lo, hi)


def one_line(text: str) -> str:
    """``text`` on one line (so that every CSV row is exactly one line of the file)."""
    return "; ".join(s.strip() for s in str(text).splitlines() if s.strip())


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
    return row


def _pin_threads() -> None:
    # Effective for every library imported after this call (numba, if not yet loaded);
    # the pools also set these before their workers start, which covers numpy's BLAS.
    os.environ.update(THREAD_ENV)


def execute(spec: RunSpec, pin_threads: bool = True) -> dict[str, Any]:
    """Build and solve one run; never raises :class:`Exception` (failures become rows).

    This is the worker entry point.  ``pin_threads`` sets :data:`THREAD_ENV` in the
    process (pool and Dask workers; not the in-process serial mode, whose environment
    belongs to the caller).
    """
    if pin_threads:
        _pin_threads()
    start = time.perf_counter()
    try:
        problem = spec.problem.replace(
            control_points=spec.control_points,
            degree=spec.degree,
            points_per_span=spec.points_per_span,
        )
        obj = problems.build(problem, threads=1)
        x0 = start_point(obj, spec.seed, spec.perturbation)
        result = solvers.minimize(
            obj,
            method=spec.solver,
            x0=x0,
            tol=spec.tol,
            max_iter=spec.max_iter,
            max_time=spec.max_time,
        )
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
    )
    return row


# --------------------------------------------------------------------------- CSV


def _header() -> bytes:
    return (",".join(COLUMNS) + "\n").encode()


def format_row(row: dict[str, Any]) -> str:
    """One CSV line (with its newline) for a row dict; missing values are empty."""
    import pandas as pd

    frame = pd.DataFrame([{c: row.get(c) for c in COLUMNS}], columns=list(COLUMNS))
    frame = frame.astype(
        {c: "Int64" for c in _INT_COLUMNS} | {c: "float64" for c in _FLOAT_COLUMNS}
    )
    frame["converged"] = frame["converged"].astype(bool)
    return frame.to_csv(header=False, index=False, lineterminator="\n")


def _complete_prefix(data: bytes) -> int:
    """Length of ``data`` up to and including its last newline.

    A process killed while appending can leave a torn last line (no newline yet); some
    file systems pad a crashed file with NUL bytes.  Every complete row ends in a newline
    (messages are one line), so whatever follows the last newline is a torn row.
    """
    return data.rstrip(b"\0").rfind(b"\n") + 1


def _check_header(path: Path, data: bytes) -> None:
    first = data[: data.find(b"\n") + 1]
    if first != _header():
        got = first.decode(errors="replace").strip()
        raise SweepError(
            f"{path}: not a sweep CSV of this version: header {got!r}, expected "
            f"{','.join(COLUMNS)!r}; give another --out or --force"
        )


def _exact_floats(version: str) -> dict[str, str]:
    # pandas < 3.1 reads floats exactly only with the round-trip converter; from 3.1 on
    # every converter is exact and the argument is deprecated.
    major, minor = (int(re.match(r"\d+", v).group()) for v in version.split(".")[:2])
    return {} if (major, minor) >= (3, 1) else {"float_precision": "round_trip"}


def read_results(path: str | os.PathLike):
    """The rows of a sweep CSV as a pandas DataFrame (columns :data:`COLUMNS`).

    A torn last line (a run killed while being written) is ignored; floats are read
    back exactly (the round-trip converter).

    Raises:
        SweepError: the file is not a sweep CSV.
    """
    import pandas as pd

    path = Path(path)
    data = path.read_bytes()
    data = data[: _complete_prefix(data)]
    if not data:
        return pd.DataFrame(columns=list(COLUMNS))
    _check_header(path, data)
    try:
        frame = pd.read_csv(
            io.BytesIO(data),
            dtype=_READ_DTYPES,
            **_exact_floats(pd.__version__),
            keep_default_na=False,
            na_values=[""],
        )
    except (ValueError, pd.errors.ParserError) as e:
        raise SweepError(f"{path}: cannot parse the sweep CSV: {one_line(str(e))}") from None
    return frame


class ResultsFile:
    """The CSV, opened for appending: each row is written, flushed and fsync'ed at once."""

    def __init__(self, path: Path, *, resume: bool, force: bool):
        self.path = path
        self.discarded = 0  # bytes of a torn last line dropped on resume
        self.done: set[str] = set()
        exists = path.exists() and path.stat().st_size > 0
        if exists and not (resume or force):
            raise SweepError(
                f"{path}: results already exist; use --resume to finish that "
                "sweep or --force to start it anew"
            )
        path.parent.mkdir(parents=True, exist_ok=True)
        if exists and resume:
            data = path.read_bytes()
            keep = _complete_prefix(data)
            if keep:
                _check_header(path, data)
            if keep < len(data):
                with open(path, "r+b") as fh:
                    fh.truncate(keep)
                    fh.flush()
                    os.fsync(fh.fileno())
                self.discarded = len(data) - keep
            if keep:
                self.done = set(read_results(path)["run_id"])
        self._fh = open(path, "ab" if resume else "wb")  # closed in close()
        if self._fh.tell() == 0:
            self._write(_header())

    def _write(self, data: bytes) -> None:
        # One write of the whole line, then flush and fsync: the row is on disk when this
        # returns, and a kill can only tear the line being written (see _complete_prefix).
        self._fh.write(data)
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def write(self, row: dict[str, Any]) -> None:
        """Append one row."""
        self._write(format_row(row).encode())
        self.done.add(row["run_id"])

    def close(self) -> None:
        self._fh.close()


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
                        alone.add(spec.run_id)
                        inflight[pool.submit(execute, spec)] = spec
                    while not (broken or suspects or alone) and pending and len(inflight) < workers:
                        spec = pending.popleft()
                        inflight[pool.submit(execute, spec)] = spec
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


class _CtrlC:
    """Ctrl-C that cannot get lost.

    Python raises KeyboardInterrupt wherever the main thread happens to be; raised inside
    a ``__del__`` or a weakref callback (pandas, multiprocessing and concurrent.futures
    run some) it is printed and swallowed, and the sweep would go on.  This handler also
    sets a flag, which the sweep loops check after every row and while they wait.
    """

    def __init__(self) -> None:
        self.pressed = False
        self._previous: Any = None

    def _handler(self, signum, frame) -> None:
        self.pressed = True
        raise KeyboardInterrupt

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
        foreign: run ids in the CSV that are not in this grid (kept).
    """

    path: Path
    total: int
    skipped: int
    ran: int
    statuses: dict[str, int]
    discarded_bytes: int = 0
    foreign: int = 0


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
) -> SweepOutcome:
    """Run every grid point of ``sweep`` not yet in the CSV, appending one row per run.

    Args:
        sweep: from :func:`load_sweep`.
        out: the CSV; default ``sweep.output_path``.
        workers: 1 runs in this process, serially; more uses a spawn process pool.
        scheduler: address of a Dask scheduler; runs there instead (``workers`` unused).
        resume: skip the run ids already in the CSV (a torn last line is dropped).
        force: start an existing CSV anew.
        progress: tqdm bar on stderr; None shows it when stderr is a terminal.
        log: called with one line saying what is about to run (e.g. ``print``).

    Raises:
        SweepError: the CSV exists without ``resume``/``force``, or is not a sweep CSV;
            the cluster is unreachable.
        SweepInterrupted: on Ctrl-C, after the pool is stopped (finished rows are kept).
    """
    from tqdm import tqdm

    if resume and force:
        raise SweepError("--resume and --force exclude each other: finish the CSV, or redo it")
    if not (isinstance(workers, int) and workers >= 1):
        raise SweepError(f"--workers: got {workers!r}, expected an integer >= 1")
    path = Path(out) if out is not None else sweep.output_path
    runs = sweep.runs()
    ids = {s.run_id for s in runs}
    results = ResultsFile(path, resume=resume, force=force)
    done_before = results.done & ids
    todo = [s for s in runs if s.run_id not in results.done]
    if log is not None:
        where = (
            f"on Dask at {scheduler}"
            if scheduler is not None
            else f"on {workers} local workers"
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

    ctrl_c = _CtrlC()

    def sink(row: dict[str, Any]) -> None:
        nonlocal ran
        results.write(row)
        ran += 1
        bar.update(1)
        ctrl_c.check()

    interrupted = False
    try:
        with ctrl_c:
            run_specs(todo, sink, workers=workers, scheduler=scheduler, poll=ctrl_c.check)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        results.close()  # flushes a row that Ctrl-C caught between write and flush
    frame = read_results(path)  # the counts come from what is on disk
    mine = frame[frame["run_id"].isin(ids)]
    if interrupted:
        raise SweepInterrupted(path, int(mine["run_id"].nunique()), len(runs))
    statuses = dict(sorted(Counter(mine["status"]).items()))
    return SweepOutcome(
        path=path,
        total=len(runs),
        skipped=len(done_before),
        ran=ran,
        statuses=statuses,
        discarded_bytes=results.discarded,
        foreign=int((~frame["run_id"].isin(ids)).sum()),
    )
