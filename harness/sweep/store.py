"""The sweep's CSV files: ``results.csv`` (one row per run) and ``iterations.csv``.

Results: one CSV row per run, appended (and flushed and fsync'ed) the moment the run
finishes, so rows are in completion order.  Columns are :data:`COLUMNS`; ``run_id`` is
``problem|solver|m<control points>|k<degree>|q<points per span>|s<seed>`` (e.g.
``two_link|newton|m9|k3|q10|s0``).  ``status`` is the solver's status in lower case
(``converged``, ``max_iter``, ``budget_exhausted``, ...) or ``error`` when building
or solving raised (``message`` then holds the exception, one line).  ``cost`` is J at
the final iterate, ``best_cost`` the lowest J seen.  ``grad_norm`` is what the solver
reported; ``stationarity`` is the harness's own measure at the returned x
(:mod:`lienewton.harness.validation.stationarity`: the projected-gradient norm, or with
constraints the KKT residual), ``stationarity_violation`` its constraint violation (0.0
without constraints), ``stationary`` its verdict against ``stationarity_tol`` (the
sweep's ``tol``, times max(1, |J|) for the relative criterion; the violation against
ctol 1e-6): one tolerance for every method, beside the method's own ``converged``.
``constraint_violation``, ``outer_iterations`` and ``multiplier_norm`` are the solver's
(``Result``: the largest row violation at the nodes, the augmented-Lagrangian outer
iterations, ‖λ‖∞; 0.0, 0 and 0.0 without constraints).  A results file written before
these three columns existed (:data:`LEGACY_COLUMNS`) is still read, with those values.
Timing columns, and only they, end in ``_s`` (:data:`TIMING_COLUMNS`); everything else is
deterministic: the same sweep gives the same rows whichever way it is executed.
:func:`read_results` reads the file back, ignoring a torn last line, and checks each row
against the rules the writer keeps (:func:`check_rows`): ``converged`` is True exactly when
``status`` is ``converged`` (the writer takes both from one ``Result``, whose ``success`` is
derived from its status; an error row is ``error`` and False), an error row is not
``stationary``, and a ``stationary`` row has a finite ``stationarity`` at most its
``stationarity_tol`` and a finite ``cost`` (the harness measured a finite J there).  A row
that claims ``converged`` without being ``stationary`` (a plugin whose claim the harness
does not confirm) is a legitimate row, kept, whatever its cost.

Line ends: the writer writes LF.  The reader (``sweep-report``, the recording) also reads
a file with CRLF line ends, as a spreadsheet or Python's ``csv.writer`` re-saves it: a
header ending in CRLF makes every CRLF an LF before parsing (a cell never holds a CR:
messages are one line, :func:`~lienewton.harness.sweep.spec.one_line`).  ``sweep
--resume`` refuses such a file naming "CRLF line endings": it appends LF lines and cuts a
torn last line at the last LF, which would leave a file of mixed line ends.

Iterations: every run's history, ``nit + 1`` rows a run (iteration 0 is the start; an
error row has none), columns :data:`ITERATION_COLUMNS`: ``J`` and ``grad_norm`` (the
projected-gradient 2-norm) at the iterate, ``step`` (‖x_k − x_{k−1}‖₂), the evaluations
``nfev``/``ngev``/``nhev`` made up to and including that iterate (counted as the run's
row counts them), ``constraint_violation`` and ``outer`` (the iterate's largest row
violation and its outer iteration; 0.0 and 0 without constraints, and when read from a
file written before them), and ``wall_time_s`` since the run started (the only timing column,
and the last).  A run's rows are appended in one write, flushed and fsync'ed, *before*
its results row: so every run in the results has all its iterations on disk, and on
resume (:class:`IterationsFile`) the rows of runs without a results row (a kill between
the two writes, or a torn last write) are dropped before the run is redone: every
run's iterations are then in the file exactly once.

File names (:func:`companions`): beside ``results.csv`` the sweep writes
``iterations.csv``, ``sweep.rrd``, ``summary.md`` and the ``*.png`` profiles; beside a
results file of another name, ``<stem>.iterations.csv``, ``<stem>.sweep.rrd`` and so
on, so that two sweeps' CSVs can share a folder.
"""

from __future__ import annotations

import io
import math
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lienewton.harness.report.folder import atomic_write
from lienewton.harness.sweep.spec import ERROR_STATUS, SweepError, one_line

COLUMNS: tuple[str, ...] = (
    "run_id", "problem", "solver", "control_points", "degree", "points_per_span", "seed",
    "status", "converged", "message", "iterations", "nfev", "ngev", "nhev", "cost",
    "grad_norm", "best_cost", "stationarity", "stationarity_violation", "stationary",
    "stationarity_tol", "constraint_violation", "outer_iterations", "multiplier_norm",
    "time_to_best_s", "wall_time_s",
)  # fmt: skip
TIMING_COLUMNS: tuple[str, ...] = tuple(c for c in COLUMNS if c.endswith("_s"))
# The timing column last, so that cutting it leaves a deterministic prefix of each line.
ITERATION_COLUMNS: tuple[str, ...] = (
    "run_id", "iteration", "J", "grad_norm", "step", "nfev", "ngev", "nhev",
    "constraint_violation", "outer", "wall_time_s",
)  # fmt: skip
# Columns added for constrained runs (issue 19), with the value an older file's runs (all
# unconstrained) have: files written before them are read as if they had them.
ADDED_COLUMNS: dict[str, Any] = {"constraint_violation": 0.0, "outer_iterations": 0,
                                 "multiplier_norm": 0.0}  # fmt: skip
ADDED_ITERATION_COLUMNS: dict[str, Any] = {"constraint_violation": 0.0, "outer": 0}
LEGACY_COLUMNS = tuple(c for c in COLUMNS if c not in ADDED_COLUMNS)
LEGACY_ITERATION_COLUMNS = tuple(c for c in ITERATION_COLUMNS if c not in ADDED_ITERATION_COLUMNS)
ITERATION_TIMING_COLUMNS: tuple[str, ...] = ("wall_time_s",)

_INT_COLUMNS = (
    "control_points", "degree", "points_per_span", "seed", "iterations", "nfev", "ngev",
    "nhev", "outer_iterations",
)  # fmt: skip
_FLOAT_COLUMNS = ("cost", "grad_norm", "best_cost", "stationarity", "stationarity_violation",
                  "stationarity_tol", "constraint_violation", "multiplier_norm",
                  "time_to_best_s", "wall_time_s")  # fmt: skip
_BOOL_COLUMNS = ("converged", "stationary")
_READ_DTYPES = (
    {c: "Int64" for c in _INT_COLUMNS}
    | {c: "float64" for c in _FLOAT_COLUMNS}
    | {
        "run_id": str,
        "problem": str,
        "solver": str,
        "status": str,
        "message": str,
    }
    | {c: bool for c in _BOOL_COLUMNS}
)
_IT_INT = ("iteration", "nfev", "ngev", "nhev", "outer")
_IT_FLOAT = ("J", "grad_norm", "step", "constraint_violation", "wall_time_s")
_IT_DTYPES = {"run_id": str} | {c: "Int64" for c in _IT_INT} | {c: "float64" for c in _IT_FLOAT}

RESULTS_NAME = "results.csv"


def companions(results: str | os.PathLike) -> dict[str, Path]:
    """The files a sweep writes beside its results CSV, by role.

    Roles: ``iterations``, ``recording``, ``summary``, ``profile_time``,
    ``profile_evaluations``, ``data_profile``, ``median_J``, and ``settings`` (what each
    run ran with, :mod:`lienewton.harness.sweep.settings`).
    """
    path = Path(results)
    prefix = "" if path.name == RESULTS_NAME else f"{path.stem}."
    names = {
        "iterations": "iterations.csv",
        "recording": "sweep.rrd",
        "summary": "summary.md",
        "profile_time": "profile_time.png",
        "profile_evaluations": "profile_evaluations.png",
        "data_profile": "data_profile.png",
        "median_J": "median_J.png",
        "settings": "settings.json",
    }
    return {role: path.with_name(prefix + name) for role, name in names.items()}


def _header(columns: Sequence[str] = COLUMNS) -> bytes:
    return (",".join(columns) + "\n").encode()


def format_row(row: dict[str, Any]) -> str:
    """One CSV line (with its newline) for a row dict; missing values are empty."""
    import pandas as pd

    frame = pd.DataFrame([{c: row.get(c) for c in COLUMNS}], columns=list(COLUMNS))
    frame = frame.astype(
        {c: "Int64" for c in _INT_COLUMNS} | {c: "float64" for c in _FLOAT_COLUMNS}
    )
    for c in _BOOL_COLUMNS:  # an error row has none: False
        frame[c] = frame[c].fillna(False).astype(bool)
    return frame.to_csv(header=False, index=False, lineterminator="\n")


def _complete_prefix(data: bytes) -> int:
    """Length of ``data`` up to and including its last newline.

    A process killed while appending can leave a torn last line (no newline yet); some
    file systems pad a crashed file with NUL bytes.  Every complete row ends in a newline
    (messages are one line), so whatever follows the last newline is a torn row.
    """
    return data.rstrip(b"\0").rfind(b"\n") + 1


# The remedy a header mismatch names when ``lienewton sweep --resume`` hit it (a reader,
# e.g. ``sweep-report``, has no --out or --force: its message names none).
RESUME_HINT = "; give `lienewton sweep` another --out, or --force to start it anew"


def _crlf(data: bytes) -> bool:
    """The file's first line ends in CRLF (re-saved by a spreadsheet or ``csv.writer``)."""
    end = data.find(b"\n")
    return end > 0 and data[end - 1 : end] == b"\r"


def _lf(data: bytes) -> bytes:
    """``data`` with CRLF line ends made LF when its header ends in CRLF (module docstring:
    the reader accepts both), else unchanged."""
    return data.replace(b"\r\n", b"\n") if _crlf(data) else data


def _crlf_error(path: Path, hint: str) -> SweepError:
    return SweepError(
        f"{path}: CRLF line endings (re-saved by a spreadsheet or csv.writer?); --resume "
        "appends the sweep's LF lines and needs the LF line ends it wrote (sweep-report "
        f"reads either): convert the file back, e.g. with dos2unix{hint}"
    )


def _check_header(path: Path, data: bytes, columns: Sequence[str] = COLUMNS,
                  hint: str = "") -> None:  # fmt: skip
    first = data[: data.find(b"\n") + 1]
    if first != _header(columns) and first.replace(b"\r\n", b"\n") == _header(columns):
        raise _crlf_error(path, hint)  # the header as expected but for its line end
    if first != _header(columns):
        got = first.decode(errors="replace").strip()
        raise SweepError(
            f"{path}: not a sweep CSV of this version: header {got!r}, expected "
            f"{','.join(columns)!r}{hint}"
        )


def read_results(path: str | os.PathLike):
    """The rows of a sweep CSV as a pandas DataFrame (columns :data:`COLUMNS`).

    A torn last line (a run killed while being written) is ignored; floats are read
    back exactly (Python's correctly rounded float()); every cell is checked by its
    column's dtype and range (:func:`_read_csv`).

    Raises:
        SweepError: the file is not a sweep CSV.
    """
    frame = _read_current_or_legacy(path, COLUMNS, LEGACY_COLUMNS, ADDED_COLUMNS,
                                    _READ_DTYPES, "sweep CSV")
    check_rows(Path(path), frame)
    return frame


def _row_error(path: Path, bad: np.ndarray, column: str, got, expected: str) -> SweepError:
    """The error naming the first row of ``bad`` (a bool mask): file, line, column;
    ``got(i)`` the text of that row's cell."""
    i = int(np.flatnonzero(bad)[0])
    return SweepError(f"{path}: line {i + 2}: column {column!r}: got {got(i)}, expected "
                      f"{expected(i) if callable(expected) else expected}")  # fmt: skip


def check_rows(path: Path, frame) -> None:
    """Each results row against the rules the writer keeps (module docstring): the cells
    are already checked one by one (:func:`_typed`); these rules tie cells of a row.

    Raises:
        SweepError: ``"<file>: line <n>: column '<c>': got …, expected …"``.
    """
    if frame.empty:
        return
    status = frame["status"].astype(str).to_numpy()
    converged = frame["converged"].to_numpy(dtype=bool)
    stationary = frame["stationary"].to_numpy(dtype=bool)
    r = frame["stationarity"].to_numpy(dtype=float)
    tol = frame["stationarity_tol"].to_numpy(dtype=float)
    cost = frame["cost"].to_numpy(dtype=float)
    with np.errstate(invalid="ignore"):
        rules = (
            (converged != (status == "converged"), "converged",
             lambda i: f"{converged[i]} with status {status[i]!r}",
             lambda i: f"{not converged[i]} (a run has converged exactly when its status is "
                       "'converged')"),
            (stationary & (status == ERROR_STATUS), "stationary",
             lambda i: f"{stationary[i]} with status {status[i]!r}",
             "False (an error row has no point to measure)"),
            (stationary & ~(np.isfinite(r) & (r <= tol)), "stationarity",
             lambda i: f"{float(r[i])!r} on a stationary row",
             lambda i: f"a finite number at most its stationarity_tol {float(tol[i])!r} "
                       "(the harness's verdict is that test)"),
            (stationary & ~np.isfinite(cost), "cost",
             lambda i: f"{float(cost[i])!r} on a stationary row",
             "a finite number (the harness measured a finite J at that run's point)"),
        )  # fmt: skip
    for bad, column, got, expected in rules:
        if bad.any():
            raise _row_error(path, bad, column, got, expected)


class ResultsFile:
    """The CSV, opened for appending: each row is written, flushed and fsync'ed at once.

    Args:
        runs: on ``resume``, the run ids of the sweep resuming (``source`` names its
            file): a CSV holding any other run is refused before anything in it changes.
            The CSV has no column naming its sweep; a run id names its grid point
            (problem, solver, spline, quadrature, seed, starts), so a row of another grid
            is another sweep's.  None (a caller that knows the file) checks nothing.
        check: on ``resume``, called with the run ids in the CSV after that test and
            before anything changes; it raises to refuse the resume (the sweep's settings
            record, :mod:`lienewton.harness.sweep.settings`).
    """

    def __init__(self, path: Path, *, resume: bool, force: bool,
                 runs: set[str] | None = None, source: str = "",
                 check: Callable[[set[str]], None] | None = None) -> None:  # fmt: skip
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
                _check_header(path, data, hint=RESUME_HINT)
                self.done = set(read_results(path)["run_id"])  # a torn tail is not read
            foreign = sorted(self.done - runs) if runs is not None else []
            if foreign:  # before the torn tail is cut: another sweep's file stays as it is
                more = f" (and {len(foreign) - 1} more)" if len(foreign) > 1 else ""
                raise SweepError(
                    f"{path}: --resume: run id {foreign[0]!r}{more} is not a run of the sweep "
                    f"{source or 'resuming'}; expected the results CSV of this sweep"
                    f"{RESUME_HINT}"
                )
            if check is not None:
                check(self.done)
            if keep < len(data):
                with open(path, "r+b") as fh:
                    fh.truncate(keep)
                    fh.flush()
                    os.fsync(fh.fileno())
                self.discarded = len(data) - keep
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


# --------------------------------------------------------------------------- iterations


def format_iterations(run_id: str, history: Iterable[Sequence[Any]]) -> str:
    """The ``iterations.csv`` lines (each with its newline) of one run.

    Args:
        run_id: the run's id.
        history: one tuple per iterate, the values of ``ITERATION_COLUMNS[1:]`` in order
            (iteration, J, grad_norm, step, nfev, ngev, nhev, wall_time_s); counts may be
            None (written empty).
    """
    import pandas as pd

    rows = [(run_id, *h) for h in history]
    if not rows:
        return ""
    frame = pd.DataFrame(rows, columns=list(ITERATION_COLUMNS))
    frame = frame.astype({c: "Int64" for c in _IT_INT} | {c: "float64" for c in _IT_FLOAT})
    return frame.to_csv(header=False, index=False, lineterminator="\n")


def read_iterations(path: str | os.PathLike):
    """The rows of an ``iterations.csv`` as a DataFrame (columns :data:`ITERATION_COLUMNS`).

    A torn last line is ignored; floats are read back exactly.

    Raises:
        SweepError: the file is not a sweep's iterations CSV.
    """
    return _read_current_or_legacy(path, ITERATION_COLUMNS, LEGACY_ITERATION_COLUMNS,
                                   ADDED_ITERATION_COLUMNS, _IT_DTYPES, "iterations CSV")


def _read_current_or_legacy(path, columns, legacy, added: dict, dtypes: dict, what: str):
    """:func:`_read_csv` of a file with the current header, or with the header written
    before the ``added`` columns existed: those then get their ``added`` values."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            first = f.readline()
    except OSError:
        first = b""
    if first.replace(b"\r\n", b"\n") != _header(legacy):  # CRLF is read too (_lf)
        return _read_csv(path, columns, dtypes, what)
    frame = _read_csv(path, legacy, {c: dtypes[c] for c in legacy}, what)
    for c, v in added.items():
        frame[c] = v
    return frame[list(columns)].astype({c: dtypes[c] for c in added})


# What the reader accepts in a cell, by kind: integers in decimal digits (a 20-digit one
# overflowed pandas' Int64 with a traceback), floats as Python writes them (nan and inf
# included: a non_finite run's J), booleans as pandas writes them.
_INT_TEXT = r"[+-]?[0-9]+"
_FLOAT_TEXT = r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:nan|inf)"
_BOOL_TEXT = {"True": True, "False": False}
MAX_COUNT = 2**53  # largest count the reader accepts (exact as a float, and far above any run)
# Closed ranges the reader checks (NaN, an empty cell, passes: an error row has no numbers).
# Counts and times are never negative, and times are finite.
_RANGES: dict[str, tuple[float, float]] = {
    "control_points": (1, MAX_COUNT), "degree": (1, MAX_COUNT), "points_per_span": (1, MAX_COUNT),
    "seed": (0, MAX_COUNT), "iterations": (0, MAX_COUNT), "iteration": (0, MAX_COUNT),
    "nfev": (0, MAX_COUNT), "ngev": (0, MAX_COUNT), "nhev": (0, MAX_COUNT),
    "grad_norm": (0.0, math.inf), "step": (0.0, math.inf),
    "stationarity": (0.0, math.inf), "stationarity_violation": (0.0, math.inf),
    "time_to_best_s": (0.0, sys.float_info.max), "wall_time_s": (0.0, sys.float_info.max),
}  # fmt: skip


def _bad_cell(path: Path, frame, column: str, bad, expected: str) -> SweepError:
    """The error naming the first bad cell: file, line (the header is line 1), column."""
    row = int(np.flatnonzero(np.asarray(bad))[0])
    got = frame[column].iloc[row]
    return SweepError(f"{path}: line {row + 2}: column {column!r}: got {got!r}, expected "
                      f"{expected}")  # fmt: skip


def _typed(path: Path, frame, columns, dtypes: dict):
    """The frame of strings converted column by column, every cell checked (dtype, range)."""
    import pandas as pd

    out = {}
    for c in columns:
        kind = dtypes[c]
        text = frame[c]
        given = text.notna()
        if kind == "Int64" or kind == "float64":
            pattern = _INT_TEXT if kind == "Int64" else _FLOAT_TEXT
            ok = ~given | text.str.fullmatch(pattern, case=False).fillna(False).astype(bool)
            if not ok.all():
                what = "an integer" if kind == "Int64" else "a number"
                raise _bad_cell(path, frame, c, ~ok, f"{what} (or an empty cell)")
            if kind == "Int64":
                values = [int(v) if isinstance(v, str) else None for v in text]
            else:
                values = [float(v) if isinstance(v, str) else math.nan for v in text]
            lo, hi = _RANGES.get(c, (-math.inf, math.inf) if kind == "float64" else
                                 (-MAX_COUNT, MAX_COUNT))  # fmt: skip
            # NaN (a non-finite J, or an error row's empty cell) is not out of range
            bad = [v is not None and v == v and not (lo <= v <= hi) for v in values]
            if any(bad):
                if kind == "Int64":
                    what = f"an integer in [{lo}, {'2^53' if hi == MAX_COUNT else hi}]"
                else:
                    what = f"a {'finite ' if hi < math.inf else ''}number >= {lo:g}"
                raise _bad_cell(path, frame, c, bad, what)
            out[c] = pd.array(values, dtype="Int64") if kind == "Int64" else np.array(values)
        elif kind is bool:
            ok = text.isin(list(_BOOL_TEXT))
            if not ok.all():
                raise _bad_cell(path, frame, c, ~ok, "True or False")
            out[c] = text.map(_BOOL_TEXT).astype(bool)
        else:
            out[c] = text
    return pd.DataFrame(out, columns=list(columns))


def _read_csv(path: str | os.PathLike, columns, dtypes: dict, what: str):
    """Both CSVs' reader: the complete lines only, the header checked, then every cell by
    its column's dtype and range (:data:`_RANGES`), floats exact.

    Raises:
        SweepError: ``"<file>: line <n>: column '<c>': got <cell>, expected <what>"``, or
            a malformed line (a cell count that does not match the header).
    """
    import pandas as pd

    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise SweepError(f"{path}: cannot read the {what}: {e.strerror or e}") from None
    data = _lf(data[: _complete_prefix(data)])  # CRLF line ends read as LF
    if not data:
        return pd.DataFrame(columns=list(columns)).astype(dtypes)
    _check_header(path, data, columns)
    try:
        frame = pd.read_csv(io.BytesIO(data), dtype=str, keep_default_na=False,
                            na_values=[""], encoding="utf-8")  # fmt: skip
    except (ValueError, pd.errors.ParserError) as e:  # UnicodeDecodeError is a ValueError
        raise SweepError(f"{path}: cannot parse the {what}: {one_line(str(e))}") from None
    return _typed(path, frame, columns, dtypes)


def check_iterations(results, iterations, results_path, iterations_path) -> None:
    """The iterations CSV belongs to the results CSV, both ways.

    Every run id it holds has a results row, except the run of its last write, which a
    kill between the two appends leaves without one.  And every results row that is not
    an error and made iterations (``iterations`` > 0) has its rows: the sweep writes them
    before the results row, so a run without them means a truncated or foreign file, and
    the profiles would count that run unsolved (it never reached any J level).  (An
    iterations CSV of another sweep of the same grid has the same run ids and passes; a
    sweep's rows are deterministic but for the timing columns.)

    Raises:
        SweepError: naming both files and the first run id at fault.
    """
    known = set(results["run_id"])
    ids = iterations["run_id"]
    tail = ids.iloc[-1] if len(ids) else None
    seen = list(dict.fromkeys(ids))
    foreign = [r for r in seen if r not in known and r != tail]
    if not foreign and seen and not known.intersection(seen):  # nothing in common at all
        foreign = seen
    if foreign:
        raise SweepError(
            f"{iterations_path}: run id {foreign[0]!r} (and {len(foreign) - 1} more) has no "
            f"row in {results_path}; expected the iterations CSV of the same sweep"
        )
    have = set(seen)
    made = results["iterations"].fillna(0) > 0
    need = results.loc[(results["status"] != ERROR_STATUS) & made.astype(bool)]
    lacking = [r for r in dict.fromkeys(need["run_id"]) if r not in have]
    if lacking:
        row = need.loc[need["run_id"] == lacking[0]].iloc[0]
        more = f" (and {len(lacking) - 1} more)" if len(lacking) > 1 else ""
        raise SweepError(
            f"{iterations_path}: no rows for run id {lacking[0]!r}{more} of {results_path} "
            f"(status {row['status']} after {int(row['iterations'])} iterations); expected "
            "every run that is not an error to have its iterations (the complete iterations "
            "CSV of the same sweep)"
        )


class IterationsFile:
    """``iterations.csv``, opened for appending: one write, flush and fsync per run.

    Args:
        path: the file.
        keep: on ``resume``, the run ids whose rows are kept (those with a results row);
            the rows of any other run, and a torn last line, are dropped first (the file
            is rewritten under a temporary name and renamed).  Without ``resume`` the file
            is started anew: it belongs to the results CSV beside it, which the caller has
            already checked (:class:`ResultsFile`).

    Attributes:
        dropped: rows dropped on resume (runs without a results row, or a torn line).
        missing: run ids of ``keep`` with no rows in the file (a CSV written before
            ``iterations.csv`` existed, or an error row: those have no history).
    """

    def __init__(self, path: Path, *, resume: bool, keep: set[str]):
        self.path = path
        self.dropped = 0
        self.missing: set[str] = set()
        path.parent.mkdir(parents=True, exist_ok=True)
        if resume and path.exists() and path.stat().st_size > 0:
            data = path.read_bytes()
            cut = _complete_prefix(data)
            if _crlf(data):  # the reader reads it, but the rewrite below keeps LF only
                raise _crlf_error(path, RESUME_HINT)
            try:
                frame = read_iterations(path)
            except SweepError as e:  # refused on --resume: name the sweep's remedy
                raise SweepError(f"{e}{RESUME_HINT}") from None
            mine = frame["run_id"].isin(keep)
            self.dropped = int((~mine).sum()) + (1 if cut < len(data.rstrip(b"\0")) else 0)
            if self.dropped or cut < len(data):
                lines = data[:cut].split(b"\n")[1:-1]
                kept = [ln for ln, ok in zip(lines, mine, strict=True) if ok]
                text = _header(ITERATION_COLUMNS) + b"".join(ln + b"\n" for ln in kept)
                atomic_write(path, lambda tmp: _write_synced(tmp, text))
            self.missing = keep - set(frame.loc[mine, "run_id"])
            self._fh = open(path, "ab")  # closed in close()
        else:
            self.missing = set(keep)
            self._fh = open(path, "wb")  # closed in close()
        if self._fh.tell() == 0:
            self._write(_header(ITERATION_COLUMNS))

    def _write(self, data: bytes) -> None:
        self._fh.write(data)
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def write(self, run_id: str, history: Iterable[Sequence[Any]]) -> None:
        """Append one run's rows (nothing for an empty history)."""
        text = format_iterations(run_id, history)
        if text:
            self._write(text.encode())

    def close(self) -> None:
        self._fh.close()


def _write_synced(tmp: Path, data: bytes) -> None:
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
