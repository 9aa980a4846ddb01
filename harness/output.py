"""Text and JSON output of solver runs, and the progress bar, shared by the commands and reports.

Text: :func:`format_table` lays out aligned columns; :func:`format_comparison` is the
paper's Table I (algorithm, iterations, time) extended with the final J, the projected
gradient norm ‖g‖ and the status; :func:`format_result` is the summary of one run.

JSON: :func:`solve_record` is the machine-readable record of one run (schema
:data:`SOLVE_SCHEMA`, keys documented there); :func:`dumps` serialises any record through
:func:`to_jsonable`, which turns numpy values into plain Python ones and every NaN or ±inf
into ``null``, so the output is strict JSON (``json.dumps(..., allow_nan=False)``).

Progress: :func:`progress_bar` is the tqdm bar on stderr of ``compare``, ``report`` and
``paper`` (one tick per solver run); stdout never carries it.

Units: control points and knots as the project uses them inside, radians (hinges) or metres
(slides) and seconds; never the degrees of the problem files.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from lienewton.solvers.result import Result

SOLVE_SCHEMA = "lienewton.solve/2"  # /2 added the files' absolute paths and sha256 hashes
# Every top-level key a ``solve --json`` record can hold (solve_record, source_files and the
# command's "starts", "refinement" and "stationarity"): validate refuses any other, since an
# edited record's extra key would otherwise be dropped without a word
SOLVE_KEYS = frozenset({
    "schema", "problem", "problem_file", "problem_sha256", "mjcf", "mjcf_sha256", "solver",
    "converged", "status", "message", "iterations", "cost", "grad_norm", "wall_time_s",
    "best_cost", "time_to_best_s", "evaluations", "active_bounds", "constraint_violation",
    "outer_iterations", "multiplier_norm", "worst_constraint", "settings", "joint_names",
    "units", "passive_joints", "t_f", "degree", "knots", "control_points", "fixed", "weights",
    "quadrature", "starts", "refinement", "stationarity", "notes",
})  # fmt: skip

_UNITS = {"hinge": "rad", "slide": "m"}


# --------------------------------------------------------------------------- JSON


def to_jsonable(value: Any) -> Any:
    """A copy of ``value`` made of dict / list / str / int / float / bool / None only.

    numpy arrays and scalars become lists and Python numbers, tuples become lists,
    mapping keys become strings, and every non-finite float (NaN, ±inf) becomes None.

    Raises:
        TypeError: for a value of any other type (so nothing is silently stringified).
    """
    if value is None or isinstance(value, str | bool):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    raise TypeError(f"cannot write {type(value).__name__} to JSON: {value!r}")


def dumps(record: Any, indent: int | None = None) -> str:
    """Strict JSON text of ``record`` (sanitised by :func:`to_jsonable`; never NaN/Infinity).

    With the default ``indent=None`` the text is a single line.
    """
    return json.dumps(to_jsonable(record), indent=indent, allow_nan=False, ensure_ascii=False)


def solve_record(
    built,
    solver: str,
    result: Result,
    *,
    tol: float | None = None,
    criterion: str | None = None,
    max_iter: int | None = None,
    max_time: float | None = None,
    starts: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The JSON record of one run of ``solver`` on the built problem ``built``.

    Keys (schema ``lienewton.solve/2``):

    * ``schema``, ``problem`` (name), ``problem_file`` (absolute), ``problem_sha256``,
      ``mjcf`` (the model file, absolute; a ``package:`` path resolved), ``mjcf_sha256``
      (:func:`source_files`), ``solver``;
    * ``converged`` (``result.success``), ``status`` (lower-case name, e.g. ``"max_iter"``),
      ``message``, ``iterations``, ``cost`` (final J), ``grad_norm`` (projected), ``wall_time_s``,
      ``best_cost``, ``time_to_best_s``, ``evaluations`` ({fun, grad, hess}),
      ``active_bounds`` ({lower, upper}: free control points on a bound);
    * ``constraint_violation`` (the largest row violation at the nodes, each row in its own
      units; 0.0 without constraints), ``outer_iterations`` (augmented-Lagrangian outer
      iterations, 0 without), ``multiplier_norm`` (‖λ‖∞) and ``worst_constraint`` (the
      most violated row's label, "" if none is violated);
    * ``settings``: {tol, criterion, max_iter, max_time_s} of the run (None: not recorded /
      no limit; ``criterion`` ``"relative"`` (tol × max(1, |J|)) or ``"absolute"``);
    * ``joint_names`` (the d splined independent joints), ``units`` (per joint, rad or m),
      ``passive_joints``;
    * ``t_f``, ``degree``, ``knots`` (m + degree + 1, s);
    * ``control_points``: (d, m) list of lists by joint, fixed ones included;
    * ``fixed``: (d, m) booleans, true for the control points that are not free: the first
      ``n_fixed_start`` and last ``n_fixed_end`` of each joint, but a free end's last two
      (``obj.fixed_mask()``);
    * ``weights`` (d,), ``quadrature``: {"rule": "gauss-legendre", "points_per_span": K};
    * ``starts``, only for a multi-start (``solve --starts K``, K > 1; the rest of the record
      is then its kept run): ``count``, ``seed``, ``method``, ``rtol`` and ``angle_rad``
      (the distinctness tolerances), ``kept`` (start index of the record's run),
      ``distinct_minima``, ``disagree``, ``spread`` {lowest, highest} (J over the minima),
      ``wall_time_s`` (all starts), ``runs`` (per start: start, label, status, converged,
      iterations, cost, best_cost, wall_time_s, minimum: index into ``minima`` or null)
      and ``minima`` (lowest J first: cost, starts) (``MultiStart.to_json`` of
      :mod:`lienewton.harness.multistart`).

    Args:
        built: a :class:`lienewton.dynamics.build.BuiltProblem`.
        solver: the method name.
        result: its :class:`~solvers.result.Result`.
        tol, criterion, max_iter, max_time: the settings of the run, recorded as given.
        starts: the ``starts`` block, or None for a single start (no key).
    """
    obj, problem, model = built.objective, built.problem, built.model
    spline = obj.spline
    C = obj.control_points(result.x)  # (m, d)
    fixed = obj.fixed_mask().T  # (d, m)
    units = [_UNITS.get(model.joint_types[model.joint_index(n)]) for n in obj.joint_names]
    record = {
        "schema": SOLVE_SCHEMA,
        "problem": problem.name,
        "problem_file": problem.source,
        "solver": solver,
        "converged": bool(result.success),
        "status": result.status.name.lower(),
        "message": result.message,
        "iterations": result.nit,
        "cost": result.fun,
        "grad_norm": result.grad_norm,
        "wall_time_s": result.wall_time,
        "best_cost": result.best_fun,
        "time_to_best_s": result.time_to_best,
        "evaluations": {"fun": result.nfev, "grad": result.ngev, "hess": result.nhev},
        "active_bounds": {
            "lower": int(np.count_nonzero(result.active_lower)),
            "upper": int(np.count_nonzero(result.active_upper)),
        },
        "constraint_violation": result.constraint_violation,
        "outer_iterations": result.outer_iterations,
        "multiplier_norm": result.multiplier_norm,
        "worst_constraint": result.worst_constraint,
        "settings": {"tol": tol, "criterion": criterion, "max_iter": max_iter,
                     "max_time_s": max_time},
        "joint_names": list(obj.joint_names),
        "units": units,
        "passive_joints": list(getattr(obj, "passive_joints", ())),
        "t_f": spline.t_f,
        "degree": spline.degree,
        "knots": spline.knots,
        "control_points": C.T,
        "fixed": fixed,
        "weights": obj.cost.weights,
        "quadrature": {"rule": "gauss-legendre", "points_per_span": obj.quad.points_per_span},
    }
    record.update(source_files(problem))  # after "problem_file", which it replaces
    if starts is not None:  # schema stays lienewton.solve/2: one added key
        record["starts"] = dict(starts)
    return record


def file_sha256(path: str | None) -> str | None:
    """The SHA-256 of a file's bytes (hex), None if there is no such file."""
    import hashlib

    try:
        with open(path, "rb") as f:  # type: ignore[arg-type]
            return hashlib.file_digest(f, "sha256").hexdigest()
    except (OSError, TypeError):
        return None


def source_files(problem) -> dict[str, str | None]:
    """The absolute paths and SHA-256 hashes of a problem's TOML file and its model file,
    as a solve record holds them (None where the problem has no file), so that
    ``validate`` can use the record from any folder and refuse it once a file changed."""
    from pathlib import Path

    def absolute(path):
        return None if path is None else str(Path(path).resolve())

    toml, mjcf = absolute(problem.source), absolute(problem.mjcf)
    if getattr(problem, "mjb", None) is not None:  # in memory: its label, no file to hash
        mjcf = problem.mjcf
    return {"problem_file": toml, "problem_sha256": file_sha256(toml), "mjcf": mjcf,
            "mjcf_sha256": file_sha256(mjcf)}  # fmt: skip


# --------------------------------------------------------------------------- text


def format_table(
    headers: Sequence[str], rows: Sequence[Sequence[str]], align: str | None = None
) -> str:
    """Aligned plain-text columns: a header line, a rule, one line per row.

    Args:
        headers: column titles.
        rows: cells, already formatted as strings.
        align: one character per column, ``"<"`` (left) or ``">"`` (right); default
            left for the first column and right for the others.
    """
    ncol = len(headers)
    align = align or "<" + ">" * (ncol - 1)
    if len(align) != ncol or any(len(r) != ncol for r in rows):
        raise ValueError(f"every row and the alignment need {ncol} columns")
    widths = [max([len(headers[c])] + [len(r[c]) for r in rows]) for c in range(ncol)]

    def line(cells):
        cols = zip(cells, align, widths, strict=True)
        return "  ".join(f"{s:{a}{w}}" for s, a, w in cols).rstrip()

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(headers), rule, *(line(r) for r in rows)])


def _num(v: float, spec: str) -> str:
    return format(v, spec) if math.isfinite(v) else str(v)


COMPARISON_HEADERS = ("Algorithm", "Iterations", "Time (s)", "Final J", "‖g‖", "Status")


STATIONARITY_HEADER = "Harness ‖pg‖"


def format_comparison(runs: Sequence[tuple[str, Result]],
                      measures: Mapping[str, Any] | None = None) -> str:  # fmt: skip
    """Table I of the paper (iterations and time per method), with J, ‖g‖ and the status.

    Args:
        runs: (method name, result) pairs, in the order to print.
        measures: method name → the harness's own stationarity measure of its run
            (:class:`lienewton.harness.validation.stationarity.Stationarity`); given, a
            last column :data:`STATIONARITY_HEADER` shows it (:func:`stationarity_cell`).
    Returns:
        The table; ``Status`` is the lower-case status name, so a run stopped by its
        iteration or time limit reads ``max_iter`` / ``budget_exhausted``, never
        ``converged``.
    """
    if measures is None:
        return format_table(COMPARISON_HEADERS, [comparison_cells(n, r) for n, r in runs],
                            "<>>>><")  # fmt: skip
    rows = [comparison_cells(n, r) + (stationarity_cell(measures.get(n)),) for n, r in runs]
    return format_table(COMPARISON_HEADERS + (STATIONARITY_HEADER,), rows, "<>>>><>")


def stationarity_cell(measure: Any | None) -> str:
    """The harness's residual at the returned x, ``"> tol"`` after it when not stationary
    ("-" without a measure)."""
    if measure is None:
        return "-"
    text = _num(measure.residual, ".3e")
    return text if measure.stationary else f"{text} > tol"


def comparison_cells(name: str, r: Result) -> tuple[str, ...]:
    """One row of :data:`COMPARISON_HEADERS`: name, iterations, time, J, ‖g‖, status."""
    return (name, str(r.nit), _num(r.wall_time, ".3f"), _num(r.fun, ".10g"),
            _num(r.grad_norm, ".3e"), r.status.name.lower())  # fmt: skip


def format_result(problem: str, solver: str, result: Result, tol: float | None = None,
                  criterion: str = "absolute") -> str:  # fmt: skip
    """A few lines summarising one run: solver, status (with the test that ended it), the
    run's own account where it gives one (``detail``: e.g. how the augmented Lagrangian
    reached its KKT point), iterations, J, ‖g‖ beside the threshold it was held to (the
    relative criterion's tol·max(1, |J|) at the returned J), time, bounds, and a
    constrained run's rows."""
    n = result.x.size
    active = int(np.count_nonzero(result.active_lower) + np.count_nonzero(result.active_upper))
    gline = _num(result.grad_norm, ".3e")
    if tol is not None and criterion == "relative":
        scale = max(1.0, abs(result.fun)) if math.isfinite(result.fun) else math.nan
        gline += f" (tol {tol:g}·max(1, |J|) = {_num(tol * scale, '.3g')}, relative)"
    elif tol is not None:
        gline += f" (tol {tol:g})"
    lines = [
        ("problem", problem),
        ("solver", solver),
        # the test that ended the run beside the status, and how it got there on its own
        # line (one parenthesis, not nested ones)
        ("status", f"{result.status.name.lower()} ({result.ended_by})"),
        *([("detail", result.detail)] if result.detail else []),
        ("iterations", str(result.nit)),
        ("J", _num(result.fun, ".10g")),
        ("‖g‖", gline),
        ("wall time", f"{_num(result.wall_time, '.3f')} s"),
        ("active bounds", f"{active} of {n} free control-point coordinates"),
    ]
    if result.multipliers.size:  # a constrained run: how well its rows hold
        worst = f"; most violated: {result.worst_constraint}" if result.worst_constraint else ""
        lines.append(("constraints", f"violation {_num(result.constraint_violation, '.3e')} "
                      f"(largest over the rows, in their units), {result.outer_iterations} "
                      f"outer iterations, ‖λ‖∞ = {_num(result.multiplier_norm, '.4g')}"
                      f"{worst}"))  # fmt: skip
    width = max(len(k) for k, _ in lines) + 1
    return "\n".join(f"{k + ':':<{width}} {v}" for k, v in lines)


# --------------------------------------------------------------------------- progress


def stderr_is_terminal() -> bool:
    """True when stderr is an interactive terminal (a replaced stream without isatty: no)."""
    isatty = getattr(sys.stderr, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:  # a closed stream
        return False


def progress_bar(total: int, *, desc: str = "", enabled: bool | None = None):
    """A tqdm bar on stderr, one tick per solver run (``unit="run"``); use it with ``with``.

    Args:
        total: the number of runs.
        desc: the first label; callers set ``problem/solver`` before each run.
        enabled: None shows the bar only when stderr is a terminal (a log file or a pipe
            would get one line per refresh), True always (``--progress``), False never.
    """
    from tqdm import tqdm

    show = stderr_is_terminal() if enabled is None else enabled
    return tqdm(
        total=total, desc=desc, unit="run", file=sys.stderr, disable=not show,
        dynamic_ncols=True, leave=True,
    )  # fmt: skip
