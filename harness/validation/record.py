"""A ``solve --json`` record read back for ``validate``: every field checked before use.

A record (schema :data:`lienewton.harness.output.SOLVE_SCHEMA`, ``lienewton.solve/2``) is
the plan a solve reached, and ``validate RECORD.json`` replays that plan, not the problem's:
so nothing in it is trusted.  :func:`plan_from_record` reads it in this order, each step
refused with one :class:`RecordError` line ``"<record>: key '<key>': got …, expected …"``
before any later step (and before any replay) starts:

1. the file: a regular file of at most :data:`MAX_BYTES`, UTF-8, strict JSON (no
   ``NaN``/``Infinity`` tokens, which the writer never emits; no key repeated within one
   object, at any depth, refused by its path: ``json`` would keep the last value and
   drop the first without a word), nested at most
   :data:`MAX_DEPTH` deep (a file nested deeper than the C parser's guard, about 1000
   levels, is refused from its RecursionError; the depth of the rest is measured without
   recursion);
2. the structure: an object whose ``schema`` is ``lienewton.solve/2`` — a
   ``lienewton.solve/1`` record is refused, not upgraded: it has no hashes of its files,
   so nothing could tell whether the plan still belongs to them (re-run
   ``lienewton solve --json``); the types and shapes of the keys used: ``joint_names``
   (strings), ``t_f`` (a finite number > 0), ``degree`` (an integer: 3.9 is refused, not
   truncated), ``knots`` (a flat list of finite numbers), ``control_points`` (d rows of m
   finite numbers each), ``quadrature.points_per_span`` (an integer), ``cost`` (a finite
   number), the paths and their SHA-256 hashes; the run's outcome: ``converged`` (a bool),
   ``status`` (a name of :class:`~lienewton.solvers.result.Status`, lower case, and
   ``converged`` true exactly when it is ``"converged"``), ``iterations`` (an integer ≥ 0),
   ``solver`` (a name), a ``refinement``'s ``converged`` and ``status`` likewise; and
   ``weights`` (finite numbers), ``units``, ``passive_joints`` (strings) and ``fixed`` (d rows
   of m bools); the harness's ``stationarity`` block, when present (``solve --json``
   writes it: :mod:`lienewton.harness.validation.stationarity`), an object of exactly its
   seven keys: ``residual``, ``violation`` and ``complementarity`` finite numbers >= 0 or
   null (a non-finite measure is written as null), ``threshold`` and ``ctol`` finite
   numbers >= 0, ``multipliers`` one of ``""``, ``"method"``, ``"least_squares"``, and
   ``stationary`` a bool that agrees with them (true exactly when the residual is at most
   the threshold and the violation and complementarity at most ctol).  A number is finite
   within a float's range: JSON allows an integer of any size (1 followed by 400 zeros),
   which is refused by key, not left to overflow;
3. the files: ``problem_file`` and ``mjcf`` must be absolute paths (so a record validates
   from any folder), their contents must hash to ``problem_sha256`` and ``mjcf_sha256``
   (a file whose content is not the one the record was made from, edited since or another
   file named in an edited record, is refused, never silently used in its place), and the
   problem must still name that model file;
4. the plan against the problem rebuilt at the record's spline size (m and the degree are
   the record's: ``solve --control-points/--degree/--refine`` change them): the quadrature
   (points per span, rule and keys), the problem's name, the joint names, t_f (relative
   :data:`T_F_RTOL`), the knot vector (length m + k + 1, values within :data:`KNOT_ATOL`
   s), the force ``weights`` (exactly: both are the problem file's numbers, written with 17
   digits), the joints' ``units``, the ``passive_joints``, the ``fixed`` mask, and the fixed
   control points, recomputed from the problem (start and end poses, a free end's repeated
   point), within :data:`FIXED_ATOL`;
5. J recomputed from the record's control points against its ``cost``, within
   :data:`COST_RTOL` relative.

A record whose run did not converge (``converged`` false, or a refinement that did not),
or whose method claimed convergence that the harness's own check did not confirm
(``stationarity.stationary`` false: the residual above its threshold, or with constraints
the violation or complementarity above ctol), is a valid record of a plan that is not an
optimum: :attr:`Record.not_converged` says so (naming the harness's residual and
threshold), and ``validate`` replays it but exits 1 with ``plan_converged`` false
(harness/cli/validate.py).  A record without ``stationarity`` (written before the harness
measured it) is judged on ``converged`` alone.  The other keys (``message``,
``grad_norm``, timings, ``evaluations``, ``settings``, ``starts``) describe the run,
cannot be recomputed without it, and are not read.

Tolerances: the writer stores every float with 17 significant digits, so the record's
numbers are bit-identical to the solve's; what can differ on another machine is only the
order of floating-point sums (numpy's BLAS kernel, numba's CPU target, threads), about
1e-13 relative in J on the bundled problems.  1e-9 is four orders above that and far
below any meaningful edit: moving one free control point of the two-link optimum by 1e-4
rad changes J by more than 1e-8 relative (J is at a minimum, so the change is second
order).  The fixed points and knots are recomputed by the same arithmetic from the same
inputs, so they agree to the last bit; 1e-12 (rad, m, s) only absorbs a different libm.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lienewton.harness import refine
from lienewton.harness.output import _UNITS, SOLVE_KEYS, SOLVE_SCHEMA, file_sha256
from lienewton.harness.validation.stationarity import verdict
from lienewton.models.errors import LieNewtonError
from lienewton.models.problem import MAX_CONTROL_POINTS
from lienewton.solvers.result import Status

MAX_BYTES = 64 * 2**20  # a 1000-point, 50-joint record is about 1 MB
MAX_DEPTH = 16  # a record nests 4 deep (starts.runs[i].key); the writer never goes deeper
COST_RTOL = 1e-9
T_F_RTOL = 1e-12
KNOT_ATOL = 1e-12  # s
FIXED_ATOL = 1e-12  # rad or m
OLD_SCHEMAS = ("lienewton.solve/1",)
_HEX = re.compile(r"[0-9a-f]{64}")
# the statuses a record can hold: the solvers' Status names as solve_record writes them, and
# a refinement's (harness/refine.py)
STATUSES = tuple(s.name.lower() for s in Status)
REFINE_STATUSES = (refine.CONVERGED, refine.LEVEL_NOT_CONVERGED, refine.MAX_CONTROL_POINTS,
                   refine.MAX_LEVELS, refine.BUDGET_EXHAUSTED)  # fmt: skip
QUADRATURE_RULE = "gauss-legendre"  # the one rule solve_record writes


class RecordError(LieNewtonError):
    """A ``solve --json`` record that ``validate`` cannot use (exit 2)."""


@dataclass(frozen=True)
class Record:
    """The fields of a record that :func:`plan_from_record` uses, checked for type and shape.

    Attributes:
        path: the record file.
        problem_file, mjcf: absolute paths; problem_sha256, mjcf_sha256: their hashes.
        joint_names: (d,) the splined joints.
        t_f: s.  degree: the spline degree.  points_per_span: quadrature nodes per span.
        knots: (m + degree + 1,) s.  control_points: (d, m), rad or m.
        cost: the solve's final J.
        quadrature: the ``quadrature`` object (its rule and keys are checked against the
            problem's in :func:`plan_from_record`).
        problem: the problem's name; solver: the method's name.
        converged, status, iterations: the run's outcome (``status`` a Status name).
        refinement: (converged, status) of a ``solve --refine`` record, else None.
        weights: the force weights; units, passive_joints: per joint; fixed: (d, m) bools.
    """

    path: Path
    problem_file: str
    problem_sha256: str
    mjcf: str
    mjcf_sha256: str
    joint_names: tuple[str, ...]
    t_f: float
    degree: int
    points_per_span: int
    knots: np.ndarray
    control_points: np.ndarray
    cost: float
    quadrature: dict[str, Any]
    problem: str
    solver: str
    converged: bool
    status: str
    iterations: int
    refinement: tuple[bool, str] | None
    weights: np.ndarray
    units: tuple[str, ...]
    passive_joints: tuple[str, ...]
    fixed: np.ndarray
    stationarity: dict[str, Any] | None = None

    @property
    def not_converged(self) -> str | None:
        """Why the recorded run is not an optimum, one clause (``"newton did not converge
        (max_iter, 3 iterations)"``, or a claim the harness's check did not confirm), or
        None when it converged (a refinement too) and the harness found it stationary."""
        if not self.converged:
            return (f"{self.solver} did not converge ({self.status}, {self.iterations} "
                    "iterations)")  # fmt: skip
        if self.refinement is not None and not self.refinement[0]:
            return f"its refinement did not converge ({self.refinement[1]})"
        st = self.stationarity
        if st is not None and not st["stationary"]:
            text = (f"{self.solver} claims converged, but the harness check found it NOT "
                    f"stationary: residual ‖pg‖ {_shown(st['residual'])} (threshold "
                    f"{st['threshold']:.3g})")  # fmt: skip
            if st["multipliers"]:
                text += (f", violation {_shown(st['violation'])}, complementarity "
                         f"{_shown(st['complementarity'])} (ctol {st['ctol']:g})")  # fmt: skip
            return text
        return None


def _shown(v: float | None) -> str:
    """A measure of the stationarity block: null (not finite when measured) as "not finite"."""
    return "not finite" if v is None else f"{v:.3e}"


def _error(path: Path, key: str, got: Any, expected: str) -> RecordError:
    shown = f"{got!r} ({type(got).__name__})"
    if isinstance(got, int) and len(repr(got)) > 60:  # JSON allows an integer of any size
        digits = repr(got).lstrip("-")
        shown = f"an integer of {len(digits)} digits ({repr(got)[:12]}...)"
    elif len(repr(got)) > 60:
        shown = f"{repr(got)[:57]}... ({type(got).__name__})"
    return RecordError(f"{path}: key {key!r}: got {shown}, expected {expected}")


def _depth(data: Any) -> int:
    """The deepest nesting of lists and objects in parsed JSON (iterative: no recursion)."""
    deepest, todo = 0, [(data, 1)]
    while todo:
        value, depth = todo.pop()
        if isinstance(value, dict | list):
            deepest = max(deepest, depth)
            items = value.values() if isinstance(value, dict) else value
            todo.extend((v, depth + 1) for v in items if isinstance(v, dict | list))
    return deepest


class _Repeated(dict):
    """A parsed JSON object in which a key was given more than once (:func:`_pairs`)."""

    repeated: tuple[str, ...] = ()


def _pairs(pairs: list[tuple[str, Any]]) -> dict:
    """``json``'s object hook: the object, marked when a key repeats (json itself keeps the
    last value and drops the others without a word); the path is found afterwards
    (:func:`_repeated_key`), since the hook does not know where the object is."""
    out: dict[str, Any] = {}
    repeated = []
    for key, value in pairs:
        if key in out and key not in repeated:
            repeated.append(key)
        out[key] = value
    if not repeated:
        return out
    marked = _Repeated(out)
    marked.repeated = tuple(repeated)
    return marked


def _repeated_key(data: Any) -> str | None:
    """The path (``cost``, ``refinement.status``, ``starts.runs[0].cost``) of the first key,
    in document order, repeated within its object; None when none is (iterative)."""
    todo = [(data, "")]
    while todo:
        value, where = todo.pop()
        if isinstance(value, _Repeated):
            return f"{where}.{value.repeated[0]}" if where else value.repeated[0]
        if isinstance(value, dict):
            items = [(v, f"{where}.{k}" if where else k) for k, v in value.items()]
        elif isinstance(value, list):
            items = [(v, f"{where}[{i}]") for i, v in enumerate(value)]
        else:
            continue
        todo.extend(reversed(items))
    return None


def _no_constants(token: str):
    raise ValueError(f"{token} is not strict JSON (the writer stores non-finite numbers as null)")


def read_record(path: str | Path) -> dict[str, Any]:
    """The parsed record file: size, encoding, strict JSON and nesting checked (step 1).

    Raises:
        RecordError: naming the file and what was expected.
    """
    path = Path(path)
    if path.exists() and not path.is_file():  # a folder, a FIFO that would block the read
        raise RecordError(f"{path}: not a regular file; expected a `solve --json` record")
    try:
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise RecordError(f"{path}: {size} bytes; expected a solve record of at most "
                              f"{MAX_BYTES} bytes")  # fmt: skip
        text = path.read_bytes().decode("utf-8")
    except OSError as e:
        raise RecordError(f"{path}: cannot read a solve record: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise RecordError(f"{path}: not UTF-8 text ({e.reason} at byte {e.start}); expected "
                          "a `solve --json` record") from None  # fmt: skip
    try:
        data = json.loads(text, parse_constant=_no_constants, object_pairs_hook=_pairs)
    except ValueError as e:
        raise RecordError(f"{path}: not a JSON solve record: {e}") from None
    except RecursionError:  # the C parser's own guard, deeper than about 1000 levels
        raise RecordError(f"{path}: JSON nested deeper than the parser allows; expected a "
                          f"solve record (at most {MAX_DEPTH} deep)") from None  # fmt: skip
    depth = _depth(data)
    if depth > MAX_DEPTH:
        raise RecordError(f"{path}: JSON nested {depth} deep; expected a solve record "
                          f"(at most {MAX_DEPTH} deep)")  # fmt: skip
    repeated = _repeated_key(data)
    if repeated is not None:
        raise RecordError(f"{path}: key {repeated!r}: given more than once in one object; "
                          "expected each key once (JSON would keep the last value and drop "
                          "the others: an edited record?)")  # fmt: skip
    if not isinstance(data, dict):
        raise RecordError(f"{path}: the JSON is a {type(data).__name__}; expected an object "
                          "(a `solve --json` record)")  # fmt: skip
    return data


def _get(path: Path, data: dict, key: str) -> Any:
    if key not in data:
        raise RecordError(f"{path}: missing key {key!r}; expected a `solve --json` record "
                          f"(schema {SOLVE_SCHEMA})")  # fmt: skip
    return data[key]


_FINITE = "a finite number (within a float's range, |x| <= 1.8e308)"


def _finite(v: Any) -> bool:
    """v is a JSON number that is a finite float: no bool, and no integer beyond a float's
    range (math.isfinite(10**400) raises OverflowError)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _number(path: Path, key: str, v: Any, *, positive: bool = False) -> float:
    if not _finite(v):
        raise _error(path, key, v, _FINITE)
    if positive and not v > 0:
        raise _error(path, key, v, "a finite number > 0")
    return float(v)


def _integer(path: Path, key: str, v: Any, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise _error(path, key, v, f"an integer in [{lo}, {hi}]")
    return v


def _absolute(path: Path, key: str, v: Any) -> str:
    if not isinstance(v, str) or not v or not Path(v).is_absolute():
        raise _error(path, key, v, "the absolute path of a file (the record's schema "
                                   f"{SOLVE_SCHEMA} stores absolute paths)")  # fmt: skip
    return v


def _hash(path: Path, key: str, v: Any) -> str:
    if not isinstance(v, str) or not _HEX.fullmatch(v):
        raise _error(path, key, v, "a SHA-256 hash (64 lower-case hex digits)")
    return v


def _vector(path: Path, key: str, v: Any) -> np.ndarray:
    """A flat list of finite numbers (no bools, strings or nested lists)."""
    if not isinstance(v, list) or not v:
        raise _error(path, key, v, "a non-empty list of finite numbers")
    for i, x in enumerate(v):
        if not _finite(x):
            raise _error(path, f"{key}[{i}]", x, _FINITE)
    return np.array(v, dtype=float)


def _strings(path: Path, key: str, v: Any, n: int | None) -> tuple[str, ...]:
    """A list of strings (of ``n`` of them, if given)."""
    size = "" if n is None else f"{n} "
    if not (isinstance(v, list) and all(isinstance(s, str) for s in v)) or (
            n is not None and len(v) != n):  # fmt: skip
        raise _error(path, key, v, f"a list of {size}strings")
    return tuple(v)


def _outcome(path: Path, where: str, data: dict, statuses: tuple[str, ...]) -> tuple[bool, str]:
    """(converged, status) of a run or a refinement: a bool, a known status, consistent."""
    converged = _get(path, data, "converged") if where == "" else data.get("converged")
    status = _get(path, data, "status") if where == "" else data.get("status")
    if not isinstance(converged, bool):
        raise _error(path, f"{where}converged", converged, "true or false")
    if status not in statuses:
        raise _error(path, f"{where}status", status, f"one of {', '.join(statuses)}")
    if converged != (status == "converged"):
        raise RecordError(f"{path}: key '{where}converged': got {str(converged).lower()} with "
                          f"status {status!r}; expected {str(not converged).lower()} (a run "
                          "has converged exactly when its status is 'converged')")  # fmt: skip
    return converged, status


def check_record(path: str | Path, data: dict[str, Any]) -> Record:
    """The schema, types and shapes of a parsed record (step 2 of the module docstring).

    Raises:
        RecordError: the first key at fault, with what was expected.
    """
    path = Path(path)
    schema = _get(path, data, "schema")
    if schema in OLD_SCHEMAS:
        raise RecordError(
            f"{path}: key 'schema': {schema!r} is an older schema without the hashes of its "
            f"files, so validate cannot tell whether they changed; expected {SOLVE_SCHEMA!r}: "
            "run `lienewton solve --json` again"
        )
    if schema != SOLVE_SCHEMA:
        raise _error(path, "schema", schema, f"{SOLVE_SCHEMA!r} (a `solve --json` record)")
    unknown = sorted(set(data) - SOLVE_KEYS)
    if unknown:
        raise RecordError(f"{path}: key {unknown[0]!r}: not a key of {SOLVE_SCHEMA} records; "
                          "expected only the keys `solve --json` writes (an edited record?)")
    names = _get(path, data, "joint_names")
    if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
        raise _error(path, "joint_names", names, "a non-empty list of joint names")
    if len(set(names)) != len(names):
        raise _error(path, "joint_names", names, "distinct joint names")
    degree = _integer(path, "degree", _get(path, data, "degree"), 2, MAX_CONTROL_POINTS - 1)
    rows = _get(path, data, "control_points")
    if not (isinstance(rows, list) and len(rows) == len(names)):
        raise _error(path, "control_points", rows,
                     f"a list of {len(names)} rows, one per joint of 'joint_names'")  # fmt: skip
    C = [_vector(path, f"control_points[{j}]", r) for j, r in enumerate(rows)]
    m = C[0].size
    for j, r in enumerate(C):
        if r.size != m:
            raise _error(path, f"control_points[{j}]", rows[j],
                         f"{m} numbers, as control_points[0] (rows of one length)")  # fmt: skip
    if not degree < m <= MAX_CONTROL_POINTS:
        raise _error(path, "control_points[0]", rows[0],
                     f"between degree + 1 = {degree + 1} and {MAX_CONTROL_POINTS} numbers")
    knots = _vector(path, "knots", _get(path, data, "knots"))
    if knots.size != m + degree + 1:
        raise _error(path, "knots", data["knots"],
                     f"m + degree + 1 = {m + degree + 1} knots (m = {m} control points)")
    quad = _get(path, data, "quadrature")
    if not isinstance(quad, dict):
        raise _error(path, "quadrature", quad, "an object with 'points_per_span'")
    pps = _integer(path, "quadrature.points_per_span", quad.get("points_per_span"), 1, 10**6)
    converged, status = _outcome(path, "", data, STATUSES)
    iterations = _get(path, data, "iterations")
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 0:
        raise _error(path, "iterations", iterations, "an integer >= 0")
    solver = _get(path, data, "solver")
    if not (isinstance(solver, str) and solver):
        raise _error(path, "solver", solver, "the name of the method that ran")
    refinement = None
    if "refinement" in data:  # solve --refine: its own outcome decides solve's exit code
        block = data["refinement"]
        if not isinstance(block, dict):
            raise _error(path, "refinement", block, "an object (solve --refine's)")
        refinement = _outcome(path, "refinement.", block, REFINE_STATUSES)
    if "notes" in data:  # solve's note: lines (BuiltProblem.notes_after), text only
        _strings(path, "notes", data["notes"], None)
    problem = _get(path, data, "problem")
    if not isinstance(problem, str):
        raise _error(path, "problem", problem, "the problem's name")
    stationarity = None
    if "stationarity" in data:  # the harness's own check at the plan (solve writes it)
        stationarity = _stationarity(path, data["stationarity"])
    fixed = _get(path, data, "fixed")
    if not (isinstance(fixed, list) and len(fixed) == len(names) and all(
            isinstance(r, list) and len(r) == m and all(isinstance(b, bool) for b in r)
            for r in fixed)):  # fmt: skip
        raise _error(path, "fixed", fixed, f"{len(names)} rows of {m} true/false, one per "
                                           "joint and control point")  # fmt: skip
    return Record(
        path=path,
        problem_file=_absolute(path, "problem_file", _get(path, data, "problem_file")),
        problem_sha256=_hash(path, "problem_sha256", _get(path, data, "problem_sha256")),
        mjcf=_absolute(path, "mjcf", _get(path, data, "mjcf")),
        mjcf_sha256=_hash(path, "mjcf_sha256", _get(path, data, "mjcf_sha256")),
        joint_names=tuple(names),
        t_f=_number(path, "t_f", _get(path, data, "t_f"), positive=True),
        degree=degree,
        points_per_span=pps,
        knots=knots,
        control_points=np.stack(C),
        cost=_number(path, "cost", _get(path, data, "cost")),
        quadrature=quad,
        problem=problem,
        solver=solver,
        converged=converged,
        status=status,
        iterations=iterations,
        refinement=refinement,
        weights=_vector(path, "weights", _get(path, data, "weights")),
        units=_strings(path, "units", _get(path, data, "units"), len(names)),
        passive_joints=_strings(path, "passive_joints", _get(path, data, "passive_joints"),
                                None),  # fmt: skip
        fixed=np.array(fixed, dtype=bool),
        stationarity=stationarity,
    )


STATIONARITY_KEYS = ("residual", "violation", "complementarity", "multipliers", "threshold",
                     "ctol", "stationary")  # Stationarity.to_json(), in its order
MULTIPLIER_SOURCES = ("", "method", "least_squares")


def _stationarity(path: Path, block: Any) -> dict[str, Any]:
    """The record's ``stationarity`` block (the harness's measure, Stationarity.to_json),
    checked for type and shape, and its verdict against its own numbers (module docstring,
    step 2)."""
    if not isinstance(block, dict):
        raise _error(path, "stationarity", block,
                     f"an object with the keys {', '.join(STATIONARITY_KEYS)}")  # fmt: skip
    for key in STATIONARITY_KEYS:
        if key not in block:
            raise RecordError(f"{path}: missing key 'stationarity.{key}'; expected the "
                              "harness's measure as `solve --json` writes it")  # fmt: skip
    extra = sorted(set(block) - set(STATIONARITY_KEYS))
    if extra:
        raise RecordError(f"{path}: key 'stationarity.{extra[0]}': not a key of the "
                          f"stationarity block; expected only {', '.join(STATIONARITY_KEYS)}")
    out: dict[str, Any] = {}
    for key in ("residual", "violation", "complementarity"):
        v = block[key]
        if v is not None and not (_finite(v) and v >= 0):
            raise _error(path, f"stationarity.{key}", v,
                         "a finite number >= 0, or null (not finite when measured)")
        out[key] = None if v is None else float(v)
    for key in ("threshold", "ctol"):
        v = block[key]
        if not (_finite(v) and v >= 0):
            raise _error(path, f"stationarity.{key}", v, "a finite number >= 0")
        out[key] = float(v)
    if block["multipliers"] not in MULTIPLIER_SOURCES:
        raise _error(path, "stationarity.multipliers", block["multipliers"],
                     "'' (no constraints), 'method' or 'least_squares'")  # fmt: skip
    out["multipliers"] = block["multipliers"]
    stationary = block["stationary"]
    if not isinstance(stationary, bool):
        raise _error(path, "stationarity.stationary", stationary, "true or false")
    # the measure's own rule; null (a measure that was not finite) fails it as NaN does
    r, v, c = (math.nan if out[k] is None else out[k]
               for k in ("residual", "violation", "complementarity"))
    ok = verdict(r, v, c, out["threshold"], out["ctol"])
    if stationary != ok:
        why = "the residual is at most the threshold" + (
            " and the violation and complementarity at most ctol" if out["multipliers"] else "")
        raise RecordError(
            f"{path}: key 'stationarity.stationary': got {str(stationary).lower()}, expected "
            f"{str(ok).lower()} from the block's own numbers (stationary exactly when {why})"
        )
    out["stationary"] = stationary
    return out


def _unchanged(rec: Record, key: str, file: str, expected: str) -> None:
    """The file still hashes to ``expected``, the record's hash ``key``."""
    got = file_sha256(file)
    if got is None:
        raise RecordError(f"{rec.path}: key {key!r}: {file} cannot be read; expected the "
                          "file the record was made from")  # fmt: skip
    if got != expected:  # edited since, or an edited record naming another file
        raise RecordError(
            f"{rec.path}: key {key!r}: {file} hashes to sha256 {got[:12]}…, not the "
            f"record's {expected[:12]}… (its content is not the one the record was made "
            "from); expected the file the plan was solved for: solve again"
        )


def plan_from_record(path: str | Path):
    """(built problem, x) of a ``solve --json`` record, checked as the module docstring says
    (:func:`load_plan` without the :class:`Record`)."""
    built, x, _ = load_plan(path)
    return built, x


def _differs(path: Path, key: str, got: list, expected: list, what: str) -> RecordError:
    return RecordError(f"{path}: key {key!r}: got {got}, expected {expected}, {what}")


def load_plan(path: str | Path):
    """(built problem, x, record) of a ``solve --json`` record, checked as the module
    docstring says.

    Args:
        path: the record file.
    Returns:
        The :class:`~lienewton.dynamics.build.BuiltProblem` at the record's spline size,
        the record's free control points x (N,), and its checked :class:`Record` (whose
        :attr:`Record.not_converged` says whether the plan is an optimum).
    Raises:
        RecordError: the first check that fails, naming the record, the key and what was
            expected; ProblemError / ModelError from loading the (unchanged) problem.
    """
    from lienewton.dynamics.build import build
    from lienewton.models import problem as problems

    path = Path(path)
    rec = check_record(path, read_record(path))
    _unchanged(rec, "problem_sha256", rec.problem_file, rec.problem_sha256)
    problem = problems.load_problem(rec.problem_file)
    now = str(Path(problem.mjcf).resolve())
    if now != rec.mjcf:
        raise RecordError(f"{path}: key 'mjcf': the problem now names {now}, the record "
                          f"{rec.mjcf}; expected the model the plan was solved for")  # fmt: skip
    _unchanged(rec, "mjcf_sha256", rec.mjcf, rec.mjcf_sha256)
    d, m = rec.control_points.shape
    if rec.points_per_span != problem.points_per_span:
        raise RecordError(
            f"{path}: key 'quadrature.points_per_span': got {rec.points_per_span}, expected "
            f"{problem.points_per_span}, the problem's"
        )
    extra = sorted(set(rec.quadrature) - {"rule", "points_per_span"})
    if extra:
        raise RecordError(f"{path}: key 'quadrature.{extra[0]}': not a key of the record's "
                          "quadrature; expected only 'rule' and 'points_per_span'")  # fmt: skip
    if rec.quadrature.get("rule") != QUADRATURE_RULE:
        raise _error(path, "quadrature.rule", rec.quadrature.get("rule"),
                     f"{QUADRATURE_RULE!r}, the rule of every solve")  # fmt: skip
    built = build(problem.replace(control_points=m, degree=rec.degree))
    obj = built.objective
    if rec.problem != built.problem.name:
        raise RecordError(f"{path}: key 'problem': got {rec.problem!r}, expected "
                          f"{built.problem.name!r}, the name of {rec.problem_file}")  # fmt: skip
    if rec.joint_names != tuple(obj.joint_names):
        raise RecordError(f"{path}: key 'joint_names': got {list(rec.joint_names)}, expected "
                          f"the problem's {list(obj.joint_names)}")  # fmt: skip
    if not math.isclose(rec.t_f, obj.spline.t_f, rel_tol=T_F_RTOL):
        raise RecordError(f"{path}: key 't_f': got {rec.t_f!r} s, expected the problem's "
                          f"{obj.spline.t_f!r} s")  # fmt: skip
    bad = np.flatnonzero(np.abs(rec.knots - obj.spline.knots) > KNOT_ATOL)
    if bad.size:
        i = int(bad[0])
        raise RecordError(
            f"{path}: key 'knots[{i}]': got {float(rec.knots[i])!r} s, expected "
            f"{float(obj.spline.knots[i])!r} "
            f"s (the problem's uniform knot vector of degree {rec.degree} on [0, t_f])"
        )
    _same_as_rebuilt(rec, built)
    C = rec.control_points.T  # (m, d)
    expected = obj.control_points(obj.parameters(C))
    off = np.abs(C - expected) > FIXED_ATOL
    if off.any():
        i, j = (int(v) for v in np.argwhere(off)[0])
        why = ("its free end: the last two control points are one parameter, p_{m−1} = p_m, "
               "so that the motion ends at rest" if not obj.fixed_mask()[i, j] else
               f"{rec.joint_names[j]}'s fixed control point, from the problem's start and end "
               "poses")  # fmt: skip
        raise RecordError(
            f"{path}: key 'control_points[{j}][{i}]': got {float(C[i, j])!r}, expected "
            f"{float(expected[i, j])!r} ({why})"
        )
    # x through obj.parameters, never by slicing: a free end's two points are one parameter
    x = obj.parameters(C)
    with np.errstate(all="ignore"):
        J = float(obj.fun(x))
    if not (math.isfinite(J) and abs(J - rec.cost) <= COST_RTOL * max(abs(rec.cost), 1e-300)):
        raise RecordError(
            f"{path}: key 'cost': got {rec.cost!r}, but J at the record's control points is "
            f"{J!r}; expected them to agree to {COST_RTOL:g} relative (the plan or its cost "
            "was edited)"
        )
    return built, x, rec


def _same_as_rebuilt(rec: Record, built) -> None:
    """``weights``, ``units``, ``passive_joints`` and ``fixed`` equal what solve_record
    writes for the rebuilt problem (harness/output.py): none of them is read by the replay,
    so an edited one would otherwise pass unnoticed.  Exact comparisons: each is the
    problem file's numbers or names, and the writer's 17 digits give back the same float."""
    obj, model, path = built.objective, built.model, rec.path
    weights = [float(w) for w in np.asarray(obj.cost.weights, dtype=float)]
    if rec.weights.tolist() != weights:
        raise _differs(path, "weights", rec.weights.tolist(), weights,
                       "the problem's force weights ([cost] weights)")  # fmt: skip
    units = [_UNITS.get(model.joint_types[model.joint_index(n)]) for n in obj.joint_names]
    if list(rec.units) != units:
        raise _differs(path, "units", list(rec.units), units,
                       "the units of the problem's joints (rad: hinge, m: slide)")  # fmt: skip
    passive = list(getattr(obj, "passive_joints", ()))
    if list(rec.passive_joints) != passive:
        raise _differs(path, "passive_joints", list(rec.passive_joints), passive,
                       "the problem's joints that no actuator drives")  # fmt: skip
    fixed = obj.fixed_mask().T  # (d, m)
    off = np.argwhere(rec.fixed != fixed)
    if off.size:
        j, i = (int(v) for v in off[0])
        raise RecordError(
            f"{path}: key 'fixed[{j}][{i}]': got {str(bool(rec.fixed[j, i])).lower()}, "
            f"expected {str(bool(fixed[j, i])).lower()}, the problem's: {rec.joint_names[j]}'s "
            f"control point {i} is {'fixed' if fixed[j, i] else 'free'}"
        )
