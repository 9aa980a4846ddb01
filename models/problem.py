"""Problem definitions: a TOML file that names an MJCF model and a motion to optimise.

A problem is plain data (picklable, so sweep workers receive the definition,
never live MuJoCo objects); :func:`build` turns it into the objective.  The
file format, with every key (optional ones marked):

.. code-block:: toml

    name = "two_link"             # optional; default: the file stem
    mjcf = "two_link.xml"         # relative to this file, absolute, or a file installed
                                  # by a pip package: "package:DIST/PATH" (below)
    t_f = 1.0                     # s
    independent = ["shoulder", "elbow"]  # optional: the splined joints (closed chains)
    keyframe = "start"            # optional: MJCF keyframe fixing a loop's assembly mode
    ignore = ["frictionloss"]     # optional: MJCF terms the plan and the replay leave out

    [start]                       # every independent joint; degrees (hinge), metres (slide)
    shoulder = -90.0              # (or start = "home": an MJCF keyframe's pose)
    elbow = 0.0

    [end]
    shoulder = 0.0
    elbow = 90.0

    [spline]
    control_points = 9            # per joint, fixed ones included
    degree = 3                    # optional, default 3 (cubic); at least 2 (q̈ is needed)
    fix_acceleration = false      # optional: also fix q̈ = 0 at both ends

    [quadrature]                  # optional
    points_per_span = 10          # Gauss–Legendre nodes per knot span

    [hold]                        # optional: joints held still (an undriven gripper
    finger = 0.0                  # finger, an object's slide), degrees or metres

    [cost]                        # optional; names actuators (or the joint a single
    weights = { elbow = 2.0 }     # actuator drives): w_k of ∫ Σ w_k f_k² dt, default 1
    torque_limits = { elbow = 50.0 }  # soft limits on the actuator force, N·m or N;
                                  # default: the actuator's forcerange (and gain·ctrlrange
                                  # for an actuator without bias)
    limit_weight = 100.0          # μ of the soft-limit penalty
    range_weight = 1e6            # closed chains: μ of the dependent joints' soft ranges

    [terminal]                    # optional penalty Φ (eq. 2) instead of a fixed end:
    position_weight = 1e4         # ρ_q of Σ ρ_q (q(t_f) − q_f)², per rad² or m²
    velocity_weight = 1e2         # ρ_v of Σ ρ_v q̇(t_f)²

    [bounds]                      # optional control-point bounds [lo, hi],
    shoulder = [-180.0, 180.0]    # degrees or metres; default: MJCF ranges.  Closed
                                  # chains: a dependent joint named here (or with an
                                  # MJCF range) is kept in range by a soft penalty

    [external_torques]            # optional constant joint torques, N·m or N
    elbow = 0.0

    [initial_guess]               # optional free control points per joint
    shoulder = [-80.0, -60.0, -40.0, -20.0, -10.0]

Hinge angles are degrees in the file (MJCF's default unit) and radians
everywhere inside the project.  Unknown keys are errors, never ignored.

``mjcf = "package:robosuite-models/robosuite_models/assets/robots/arx5/robot.xml"`` names
a file that the pip distribution ``robosuite-models`` installed, PATH relative to the
folder it was installed into (site-packages), so a problem can use a robot shipped in a
wheel wherever that wheel is installed; a missing distribution or file names the key.

What the cost weighs: the *actuator forces* f (MuJoCo's ``actuator_force``, N·m or N per
unit of the actuator's length), one per actuator in MJCF order; the joints receive
τ = Aᵀf through the actuators' constant moment arms A (gear, or gear × fixed-tendon
coefficients).  For a gear-1 motor on each joint f is the joint torque.  A model without
actuators counts every joint as driven directly (f = τ).  ``[cost]`` tables name
actuators, or a joint driven by exactly one actuator (the bundled problems do).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from models.bundled import bundled_dir
from models.errors import LieNewtonError, ProblemError
from models.mjcf import load_mjcf
from models.model import Model

_TOP = {
    "name", "mjcf", "t_f", "start", "end", "spline", "quadrature", "cost", "bounds",
    "external_torques", "initial_guess", "terminal", "independent", "keyframe", "ignore",
    "hold",
}  # fmt: skip
# μ of a closed chain's dependent-joint soft ranges, (N·m)² per rad² (or m²): 0.01 rad
# outside a range for 0.1 s then costs 10, against J of 10² (closed_chain) to 10⁴ (rower).
DEFAULT_RANGE_WEIGHT = 1e6

_SECTIONS = {
    "spline": {"control_points", "degree", "fix_acceleration"},
    "quadrature": {"points_per_span"},
    "cost": {"weights", "torque_limits", "limit_weight", "range_weight"},
    "terminal": {"position_weight", "velocity_weight"},
}


@dataclass(frozen=True)
class Problem:
    """A movement-optimisation problem (values in file units: degrees, metres).

    Attributes:
        name: problem name.
        mjcf: resolved path of the model file.
        t_f: final time, s.
        start, end: joint name -> pose.
        control_points, degree: spline per joint.
        fix_acceleration: fix end accelerations to zero too.
        points_per_span: Gauss–Legendre nodes per knot span.
        weights, torque_limits: joint name -> w_k, soft limit.
        limit_weight: μ of the soft-limit penalty.
        range_weight: μ of the soft ranges of a closed chain's dependent joints, per rad²
            or m² per second (default 1e6).
        bounds: joint name -> (lo, hi) control-point bounds.
        external_torques: joint name -> constant torque.
        initial_guess: joint name -> free control points.
        terminal: (ρ_q, ρ_v) of a terminal penalty, freeing the end; None fixes it.
        independent: names of the splined joints; empty means every joint (trees).
        keyframe: MJCF keyframe whose pose picks the loops' assembly mode, or None.
        ignore: MJCF terms left out of the plan and the replay (``models.mjcf.IGNORABLE``).
        hold: joint name -> value (file units) of joints held still.
        start_keyframe, end_keyframe: keyframe names when ``start``/``end`` named one
            (their poses are read when the model is loaded).
        source: the TOML file, if any.
    """

    name: str
    mjcf: str
    t_f: float
    start: dict[str, float]
    end: dict[str, float]
    control_points: int
    degree: int = 3
    fix_acceleration: bool = False
    points_per_span: int = 10
    weights: dict[str, float] = field(default_factory=dict)
    torque_limits: dict[str, float] = field(default_factory=dict)
    limit_weight: float = 100.0
    range_weight: float = DEFAULT_RANGE_WEIGHT
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    external_torques: dict[str, float] = field(default_factory=dict)
    initial_guess: dict[str, list[float]] = field(default_factory=dict)
    terminal: tuple[float, float] | None = None
    independent: tuple[str, ...] = ()
    keyframe: str | None = None
    ignore: tuple[str, ...] = ()
    hold: dict[str, float] = field(default_factory=dict)
    start_keyframe: str | None = None
    end_keyframe: str | None = None
    source: str | None = None

    def replace(self, **changes) -> Problem:
        """A copy with some fields changed (e.g. ``control_points``, ``degree``)."""
        return dataclasses.replace(self, **changes)


def bundled_problems() -> list[Path]:
    """The problem files shipped in the ``models`` package, sorted."""
    return sorted(p for p in bundled_dir().glob("*.toml") if p.is_file())


def robot_problems() -> list[Path]:
    """The problem files of ``models/robots/``: third-party robots that pip packages ship
    (``mjcf = "package:..."``), sorted.  Not in :func:`bundled_problems`, since each needs
    its package (the ``robots`` extra)."""
    return sorted(p for p in (bundled_dir() / "robots").glob("*.toml") if p.is_file())


def resolve_problem(name_or_path: str | os.PathLike) -> Path:
    """A bundled problem name (``two_link``, or a robot's such as ``arx5``) or a path to a
    TOML file -> its path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists() or os.sep in str(name_or_path):
        if not p.is_file():
            raise ProblemError(f"{p}: problem file not found")
        return p
    for q in bundled_problems() + robot_problems():
        if q.stem == str(name_or_path):
            return q
    names = ", ".join(q.stem for q in bundled_problems() + robot_problems()) or "none"
    raise ProblemError(f"unknown problem {str(name_or_path)!r}; bundled problems: {names}")


PACKAGE_PREFIX = "package:"


def package_file(spec: str, where: str) -> Path:
    """The file ``package:DIST/PATH`` names: PATH inside the install folder of DIST."""
    import importlib.metadata

    rest = spec[len(PACKAGE_PREFIX) :]
    dist, _, rel = rest.partition("/")
    if not dist or not rel:
        raise ProblemError(
            f"{where}: key 'mjcf': got {spec!r}, expected 'package:DIST/PATH' (a pip "
            "distribution and a file path inside its install folder)"
        )
    try:
        path = Path(str(importlib.metadata.distribution(dist).locate_file(rel)))
    except importlib.metadata.PackageNotFoundError:
        raise ProblemError(
            f"{where}: key 'mjcf': the pip distribution {dist!r} is not installed "
            f"(pip install {dist}); expected it to provide {rel}"
        ) from None
    if not path.is_file():
        raise ProblemError(f"{where}: key 'mjcf': {dist!r} has no file {rel} ({path})")
    return path


def _number(where, key, v, *, positive=False, integer=False, finite=True):
    ok = isinstance(v, int | float) and not isinstance(v, bool)
    if ok and integer:
        ok = isinstance(v, int)
    if ok and finite and not math.isfinite(v):
        ok = False
    if ok and positive and not v > 0:
        ok = False
    if not ok:
        what = "a positive " if positive else "a finite "
        what += "integer" if integer else "number"
        raise ProblemError(f"{where}: key {key!r}: got {v!r}, expected {what}")
    return v


def _table(where, key, v) -> dict:
    if not isinstance(v, dict):
        raise ProblemError(f"{where}: key {key!r}: got {type(v).__name__}, expected a table")
    return v


def _check_keys(where, section, table, allowed):
    extra = sorted(set(table) - allowed)
    if extra:
        raise ProblemError(
            f"{where}: unknown key {extra[0]!r} in [{section}]; expected one of {sorted(allowed)}"
        )


def _joint_table(where, key, v, *, pair=False, vector=False):
    out = {}
    for name, val in _table(where, key, v).items():
        k = f"{key}.{name}"
        if pair:
            if not (isinstance(val, list) and len(val) == 2):
                raise ProblemError(f"{where}: key {k!r}: got {val!r}, expected [lower, upper]")
            lo, hi = (_number(where, k, x, finite=False) for x in val)
            if math.isnan(lo) or math.isnan(hi) or not lo < hi:
                raise ProblemError(f"{where}: key {k!r}: got {val!r}, expected lower < upper")
            out[name] = (float(lo), float(hi))
        elif vector:
            if not isinstance(val, list) or not val:
                raise ProblemError(f"{where}: key {k!r}: got {val!r}, expected a list of numbers")
            out[name] = [float(_number(where, k, x)) for x in val]
        else:
            out[name] = float(_number(where, k, val))
    return out


def parse_problem(data: dict[str, Any], where: str, base: Path | None = None) -> Problem:
    """Validate a parsed TOML table and build the :class:`Problem`.

    Args:
        data: the parsed file.
        where: file name for messages.
        base: folder that relative paths are resolved against.
    """
    _check_keys(where, "top level", data, _TOP)
    for key in ("mjcf", "t_f", "start", "end", "spline"):
        if key not in data:
            raise ProblemError(f"{where}: missing key {key!r}")
    mjcf = data["mjcf"]
    if not isinstance(mjcf, str) or not mjcf:
        raise ProblemError(f"{where}: key 'mjcf': got {mjcf!r}, expected a file path")
    mpath = Path(mjcf)
    if mjcf.startswith(PACKAGE_PREFIX):
        mpath = package_file(mjcf, where)
    elif not mpath.is_absolute():
        base = (base or Path.cwd()).resolve()
        mpath = (base / mpath).resolve()
        if base not in mpath.parents:
            raise ProblemError(
                f"{where}: key 'mjcf': {mjcf!r} leaves the problem's folder {base}; "
                "give an absolute path to use a file elsewhere"
            )
    spline = _table(where, "spline", data["spline"])
    _check_keys(where, "spline", spline, _SECTIONS["spline"])
    if "control_points" not in spline:
        raise ProblemError(f"{where}: missing key 'spline.control_points'")
    quad = _table(where, "quadrature", data.get("quadrature", {}))
    _check_keys(where, "quadrature", quad, _SECTIONS["quadrature"])
    cost = _table(where, "cost", data.get("cost", {}))
    _check_keys(where, "cost", cost, _SECTIONS["cost"])
    terminal = None
    if "terminal" in data:
        term = _table(where, "terminal", data["terminal"])
        _check_keys(where, "terminal", term, _SECTIONS["terminal"])
        if "position_weight" not in term:
            raise ProblemError(f"{where}: missing key 'terminal.position_weight'")
        terminal = (
            float(
                _number(where, "terminal.position_weight", term["position_weight"], positive=True)
            ),
            float(_number(where, "terminal.velocity_weight", term.get("velocity_weight", 0.0))),
        )
        if terminal[1] < 0:
            raise ProblemError(
                f"{where}: key 'terminal.velocity_weight': got {terminal[1]}, expected >= 0"
            )
    independent = data.get("independent", [])
    if not (isinstance(independent, list) and all(isinstance(v, str) for v in independent)):
        raise ProblemError(
            f"{where}: key 'independent': got {independent!r}, expected a list of joint names"
        )
    if len(set(independent)) != len(independent):
        raise ProblemError(f"{where}: key 'independent': joint names repeat: {independent}")
    keyframe = data.get("keyframe")
    if keyframe is not None and not isinstance(keyframe, str):
        raise ProblemError(f"{where}: key 'keyframe': got {keyframe!r}, expected a keyframe name")
    fix_acc = spline.get("fix_acceleration", False)
    if not isinstance(fix_acc, bool):
        raise ProblemError(
            f"{where}: key 'spline.fix_acceleration': got {fix_acc!r}, expected true/false"
        )
    name = data.get("name", Path(where).stem)
    if not isinstance(name, str):
        raise ProblemError(f"{where}: key 'name': got {name!r}, expected a string")
    ignore = data.get("ignore", [])
    if not (isinstance(ignore, list) and all(isinstance(v, str) for v in ignore)):
        raise ProblemError(
            f"{where}: key 'ignore': got {ignore!r}, expected a list of names such as "
            '["frictionloss"]'
        )
    poses = {}
    for key in ("start", "end"):  # a table of joint values, or the name of an MJCF keyframe
        v = data[key]
        poses[key] = (v, {}) if isinstance(v, str) else (None, _joint_table(where, key, v))
    num = functools.partial(_number, where)
    jt = functools.partial(_joint_table, where)
    return Problem(
        name=name,
        mjcf=str(mpath),
        t_f=float(num("t_f", data["t_f"], positive=True)),
        start=poses["start"][1],
        end=poses["end"][1],
        control_points=num(
            "spline.control_points", spline["control_points"], positive=True, integer=True
        ),
        degree=num("spline.degree", spline.get("degree", 3), positive=True, integer=True),
        fix_acceleration=fix_acc,
        points_per_span=num(
            "quadrature.points_per_span",
            quad.get("points_per_span", 10),
            positive=True,
            integer=True,
        ),
        weights=jt("cost.weights", cost.get("weights", {})),
        torque_limits=jt("cost.torque_limits", cost.get("torque_limits", {})),
        range_weight=float(
            num("cost.range_weight", cost.get("range_weight", DEFAULT_RANGE_WEIGHT),
                positive=True)
        ),
        limit_weight=float(
            num("cost.limit_weight", cost.get("limit_weight", 100.0), positive=True)
        ),
        bounds=jt("bounds", data.get("bounds", {}), pair=True),
        external_torques=jt("external_torques", data.get("external_torques", {})),
        initial_guess=jt("initial_guess", data.get("initial_guess", {}), vector=True),
        terminal=terminal,
        independent=tuple(independent),
        keyframe=keyframe,
        ignore=tuple(ignore),
        hold=jt("hold", data.get("hold", {})),
        start_keyframe=poses["start"][0],
        end_keyframe=poses["end"][0],
        source=where,
    )


def load_problem(name_or_path: str | os.PathLike) -> Problem:
    """Load a bundled problem by name, or a TOML problem file by path.

    Raises:
        ProblemError: naming the file, the key and what was expected.
    """
    path = resolve_problem(name_or_path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ProblemError(f"{path}: not valid TOML: {e}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ProblemError(f"{path}: cannot read the problem file: {e}") from None
    return parse_problem(data, str(path), base=path.parent)


# Largest start or end joint position accepted (rad or m): far beyond any joint, and small
# enough that J cannot overflow (a fuzzed 7e78 degrees made it +inf).  Initial-guess
# control points are held to the same limit.
MAX_POSE = 1e3
# Shortest motion accepted, s: a subnormal t_f (5e-324) collapsed the knot vector and
# raised scipy's ValueError; at 1e-6 s J is still far from overflowing (J ~ Δq²/t_f³).
MIN_T_F = 1e-6
# Most control points per joint: 100 times the paper's 9 or 10.  The basis matrices are
# dense (samples × control points), so a fuzzed 10**9 (or 2**70) control points raised
# MemoryError (or ValueError) instead of naming the key.
MAX_CONTROL_POINTS = 1000


def _joint_vector(model: Model, names, table: dict, where: str, key: str, default, convert,
                  kind: str = "independent joint"):  # fmt: skip
    """Per-joint values from a name table, in model units; unknown names are errors."""
    unknown = sorted(set(table) - set(names))
    if unknown:
        raise ProblemError(
            f"{where}: key '{key}.{unknown[0]}': no such {kind}; expected one of {list(names)}"
        )
    out = []
    for name in names:
        if name in table:
            out.append(convert(model.joint_types[model.joint_index(name)], table[name]))
        elif default is None:
            raise ProblemError(f"{where}: missing key '{key}.{name}' (every {kind} needs one)")
        else:
            out.append(default)
    return np.array(out, dtype=float)


def _to_si(joint_type: str, value):
    """Degrees -> radians for hinges; slides are already metres."""
    return np.deg2rad(value) if joint_type == "hinge" else np.asarray(value, dtype=float)


def build(problem: Problem, threads: int | None = None):
    """Load the model and assemble the objective of a problem.

    A tree splines all its joints, or, with couplings (MJCF joint/tendon equalities, the
    problem's ``[hold]``), its independent joints; the couplings fix the others.  A closed
    chain (MJCF equality ``connect``/``weld``) splines its independent joints, named by the
    problem or, when not, chosen among the actuated joints as the DOF-sized set with the
    best-conditioned J_w at the reference pose (the keyframe, or qpos0).  The stage's
    outputs are the actuator forces (exactly or redundantly actuated).  Dependent joints
    of a closed chain with an MJCF range, or named in [bounds], are kept in range by a
    soft penalty μ Σ max(0, |q − mid| − half)² in the cost (μ = ``[cost] range_weight``),
    since control-point bounds cannot reach them; the split still minimises only the
    weighted forces.

    Returns:
        A :class:`dynamics.objective.TrajectoryObjective` with the loaded ``model``,
        ``problem``, ``loop`` (closed chains) and ``couplings`` (coupled trees) attached.
    Raises:
        ProblemError / ModelError: with the file and key at fault.
    """
    from dynamics.bspline import ClampedBSpline, gauss_legendre
    from dynamics.objective import TorqueCost, TrajectoryObjective, TreeTorques

    where = problem.source or problem.name
    model = _load_model(problem, where)
    all_names = model.joint_names
    holds = _holds(problem, model, where)
    couplings = [c for c in model.couplings if c.active] + holds
    A, act_names, alias = _actuation(model, holds)
    loop = coupled = None
    if model.equalities:
        if couplings:
            kinds = sorted({c.type for c in couplings})
            raise ProblemError(
                f"{where}: model {problem.mjcf} has connect/weld loops and {kinds} couplings; "
                "a closed chain with joint/tendon equalities or [hold] is not supported yet "
                "(expected one of the two)"
            )
        loop = _closed_chain(problem, model, where)
        names = tuple(all_names[i] for i in loop.independent)
    elif couplings:
        coupled = _couplings(problem, model, couplings, where)
        names = tuple(all_names[i] for i in coupled.independent)
    else:
        names = all_names
        if problem.independent and set(problem.independent) != set(names):
            raise ProblemError(
                f"{where}: key 'independent': a tree's independent joints are all of its "
                f"joints {list(names)}, got {list(problem.independent)}"
            )
    if loop is None:
        _check_actuated(problem, model, A, coupled, names, where)
    index = [model.joint_index(j) for j in names]
    try:
        q0 = _pose(problem, model, names, "start", where)
        qf = _pose(problem, model, names, "end", where)
    except ProblemError as e:
        if loop is None or problem.independent:
            raise
        raise ProblemError(
            f"{e}; the key 'independent' is not given, so the independent joints were chosen "
            f"among the motors as {list(names)} (name them to choose)"
        ) from None
    for label, pose in (("start", q0), ("end", qf)):
        big = np.flatnonzero(np.abs(pose) > MAX_POSE)
        if big.size:
            j = big[0]
            raise ProblemError(
                f"{where}: key '{label}.{names[j]}': pose {pose[j]:.6g} (SI units) is beyond "
                f"±{MAX_POSE:g} rad or m; expected a joint position"
            )
    w = _actuator_vector(act_names, alias, problem.weights, where, "cost.weights", None)
    if np.any(w <= 0):
        raise ProblemError(f"{where}: key 'cost.weights': expected weights > 0, got {w.tolist()}")
    lim = _actuator_vector(act_names, alias, problem.torque_limits, where, "cost.torque_limits",
                           np.nan)  # fmt: skip
    if np.any(lim <= 0):
        raise ProblemError(f"{where}: key 'cost.torque_limits': expected limits > 0")
    lim_lo, lim_hi = _force_limits(model, holds, lim)
    ext = _joint_vector(
        model, all_names, problem.external_torques, where, "external_torques", 0.0,
        lambda t, v: v, "joint",
    )  # fmt: skip
    lo = np.where(model.limited, model.range[:, 0], -np.inf)[index]
    hi = np.where(model.limited, model.range[:, 1], np.inf)[index]
    dependent = [] if loop is None else [all_names[j] for j in loop.dependent]
    follow = [] if coupled is None else [all_names[j] for j in coupled.dependent]
    for name, (a, b) in problem.bounds.items():
        if name in dependent:
            continue  # a soft range (_soft_ranges)
        if name in follow:
            raise ProblemError(
                f"{where}: key 'bounds.{name}': the joint follows a coupling or a [hold], so "
                f"its range is fixed by them; expected one of the independent joints "
                f"{list(names)}"
            )
        if name not in names:
            raise ProblemError(
                f"{where}: key 'bounds.{name}': no such joint; expected one of "
                f"{list(names) + dependent}"
            )
        j = names.index(name)
        t = model.joint_types[model.joint_index(name)]
        lo[j], hi[j] = _to_si(t, a), _to_si(t, b)
    for label, pose in (("start", q0), ("end", qf)):
        bad = np.flatnonzero((pose < lo) | (pose > hi))
        if bad.size:
            j = bad[0]
            raise ProblemError(
                f"{where}: key '{label}.{names[j]}': pose {pose[j]:.6g} lies outside the "
                f"joint's bounds [{lo[j]:.6g}, {hi[j]:.6g}] (SI units); expected a pose "
                "within them"
            )
    if isinstance(problem.t_f, int | float) and 0 < problem.t_f < MIN_T_F:
        raise ProblemError(
            f"{where}: key 't_f': got {problem.t_f:.6g} s, expected a time >= {MIN_T_F:g} s"
        )
    # Checked here rather than in parse_problem: a sweep replaces control_points.
    m = problem.control_points
    if isinstance(m, int | np.integer) and m > MAX_CONTROL_POINTS:
        raise ProblemError(
            f"{where}: key 'spline.control_points': got {m}, expected an integer in "
            f"(degree, {MAX_CONTROL_POINTS}]"
        )
    # the torques need q̈ (eqs. 22–25): a degree-1 spline has none (scipy raised ValueError)
    if isinstance(problem.degree, int | np.integer) and problem.degree < 2:
        raise ProblemError(
            f"{where}: key 'spline.degree': got {problem.degree}, expected an integer >= 2 "
            "(the torques need joint accelerations)"
        )
    try:
        spline = ClampedBSpline.uniform(problem.control_points, problem.degree, problem.t_f)
        quad = gauss_legendre(spline, problem.points_per_span)
    except ProblemError as e:
        raise ProblemError(f"{where}: {e}") from None
    nfix = 3 if problem.fix_acceleration else 2
    nfree = problem.control_points - nfix - (0 if problem.terminal else nfix)
    x0 = None
    if problem.initial_guess:
        if set(problem.initial_guess) != set(names):
            missing = sorted(set(names) - set(problem.initial_guess))
            raise ProblemError(
                f"{where}: key 'initial_guess': give every independent joint; missing {missing}"
            )
        cols = []
        for name in names:
            vals = problem.initial_guess[name]
            if len(vals) != nfree:
                raise ProblemError(
                    f"{where}: key 'initial_guess.{name}': {len(vals)} values, expected {nfree} "
                    f"(the free control points of {problem.control_points})"
                )
            col = _to_si(model.joint_types[model.joint_index(name)], vals)
            big = np.flatnonzero(np.abs(col) > MAX_POSE)
            if big.size:  # as start/end: 1e300 degrees made J NaN at x0
                raise ProblemError(
                    f"{where}: key 'initial_guess.{name}[{big[0]}]': {col[big[0]]:.6g} (SI "
                    f"units) is beyond ±{MAX_POSE:g} rad or m; expected a joint position"
                )
            cols.append(col)
        x0 = np.stack(cols, axis=1).ravel()
    cost = TorqueCost(w, lim_hi, problem.limit_weight, lower=lim_lo)
    tau_ext = ext if np.any(ext) else None
    if loop is not None:
        from dynamics.closed_chain import ClosedChainTorques

        start = _check_closes(loop, q0, qf, where)
        ranges = _soft_ranges(problem, model, loop, where)
        # gear-1 joint motors: the index form of the split (the bundled chains' figures)
        stage = ClosedChainTorques(model, loop, _split_actuation(model, A), w, tau_ext,
                                   threads=threads, ranges=ranges)  # fmt: skip
        stage.start = start
        if ranges is not None:  # outputs after u: range-penalised only (weight 0)
            nr = len(ranges[0])
            half = (np.asarray(ranges[2]) - np.asarray(ranges[1])) / 2
            cost = TorqueCost(
                np.concatenate([w, np.zeros(nr)]), np.concatenate([lim_hi, half]),
                np.concatenate([np.full(w.size, problem.limit_weight),
                                np.full(nr, problem.range_weight)]),
                lower=np.concatenate([lim_lo, -half]),
            )  # fmt: skip
    elif coupled is None and A.shape == (model.n, model.n) and np.array_equal(A, np.eye(model.n)):
        stage = TreeTorques(model, tau_ext, threads=threads)  # u = τ: the plain tree
    else:
        from dynamics.coupled import CoupledTreeTorques, LinearCouplings

        if coupled is None:
            coupled = LinearCouplings(model, [])
        try:
            stage = CoupledTreeTorques(model, coupled, A, w, tau_ext, threads=threads)
        except ProblemError as e:
            raise ProblemError(f"{where}: {e}") from None
    try:
        obj = TrajectoryObjective(
            stage, spline, quad, q0, qf, cost,
            fix_acceleration=problem.fix_acceleration, terminal=problem.terminal,
            lower=lo, upper=hi, x0=x0, joint_names=names,
        )  # fmt: skip
    except ProblemError as e:
        raise ProblemError(f"{where}: {e}") from None
    obj.model, obj.problem, obj.loop, obj.couplings = model, problem, loop, coupled
    obj.actuated_names = tuple(act_names)
    obj.hold = {c.name: c.a0 for c in holds}  # SI units
    # Values that each pass their own check can still overflow J together (fuzzed: t_f =
    # 1e-200 s gave NaN, a weight of 1e308 or an external torque of 1e300 gave +inf).  Such
    # a problem is refused here, naming the keys that scale J, instead of ending every run
    # non_finite.  A loop that cannot close at x0 is not this error: that run ends
    # non_finite with the failed closure in its message (README, "Closed chains").
    with np.errstate(all="ignore"):
        f0 = obj.fun(obj.x0)
    if not math.isfinite(f0) and not obj.infeasible:
        raise ProblemError(
            f"{where}: J at the initial guess is {f0}, not a finite number: the magnitudes "
            f"of the keys 't_f' ({problem.t_f:.6g} s), 'cost', 'external_torques', "
            "'terminal' and 'initial_guess', or the MJCF's masses and lengths, overflow "
            "floating point; expected values for which J is finite"
        )
    return obj


def _closed_chain(problem: Problem, model: Model, where: str):
    """The problem's loop closures and independent joints (see :func:`build`)."""
    from dynamics.loops import LoopClosure

    names = model.joint_names
    motors = [a for a in model.actuators]
    if not motors:
        raise ProblemError(
            f"{where}: model {problem.mjcf} has loop closures but no actuators; name the "
            "driven joints with <motor joint=...>"
        )
    # joints an actuator drives on its own (joint transmissions): the candidates
    actuated = [a.joint for a in motors if a.joint >= 0]
    for j in problem.independent:
        if j not in names:
            raise ProblemError(
                f"{where}: key 'independent': no joint {j!r} in {problem.mjcf}; "
                f"joints are {list(names)}"
            )
    indep = [model.joint_index(j) for j in problem.independent] or None
    if indep is not None:
        idle = [names[j] for j in indep if j not in actuated]
        if idle:
            raise ProblemError(
                f"{where}: key 'independent': joints {idle} are not actuated; the "
                f"independent joints are a subset of the actuated ones "
                f"{[names[j] for j in actuated]}"
            )
    q_ref = dict(model.keyframes)[problem.keyframe] if problem.keyframe else model.qpos0
    try:
        loop = LoopClosure(model, indep, q_ref, candidates=actuated)
    except ProblemError as e:
        key = "independent" if indep is not None else "keyframe"
        raise ProblemError(f"{where}: key '{key}': {e}") from None
    if len(motors) < loop.dof:
        raise ProblemError(
            f"{where}: model {problem.mjcf} has {loop.dof} DOF but only {len(motors)} "
            "actuators: an underactuated chain cannot follow an arbitrary spline"
        )
    return loop


def _load_model(problem: Problem, where: str) -> Model:
    """The problem's model, loaded with its ``ignore`` list; the keyframe checked."""
    try:
        model = load_mjcf(problem.mjcf, ignore=problem.ignore)
    except LieNewtonError as e:
        key = "ignore" if "ignore" in str(e) and problem.ignore else "mjcf"
        raise ProblemError(f"{where}: key '{key}': {e}") from None
    keys = [k for k, _ in model.keyframes]
    for key, name in (("keyframe", problem.keyframe), ("start", problem.start_keyframe),
                      ("end", problem.end_keyframe)):  # fmt: skip
        if name is not None and name not in keys:
            raise ProblemError(
                f"{where}: key '{key}': no keyframe {name!r} in {problem.mjcf}; "
                f"keyframes are {keys}"
            )
    return model


def _holds(problem: Problem, model: Model, where: str) -> list:
    """One "hold" :class:`~models.model.Coupling` per ``[hold]`` entry (SI values)."""
    from models.model import Coupling

    out = []
    for name, value in problem.hold.items():
        if name not in model.joint_names:
            raise ProblemError(
                f"{where}: key 'hold.{name}': no such joint; expected one of "
                f"{list(model.joint_names)}"
            )
        j = model.joint_index(name)
        v = float(_to_si(model.joint_types[j], value))
        if abs(v) > MAX_POSE:
            raise ProblemError(
                f"{where}: key 'hold.{name}': {v:.6g} (SI units) is beyond ±{MAX_POSE:g} "
                "rad or m; expected a joint position"
            )
        a = np.zeros(model.n)
        a[j] = 1.0
        out.append(Coupling(name, "hold", a, v, np.zeros(model.n), 0.0, np.zeros(5),
                            element1=name))  # fmt: skip
    return out


def _actuation(model: Model, holds) -> tuple[np.ndarray, list[str], dict[str, int]]:
    """The moment matrix A (na, n) of the cost's forces, their names, and joint aliases.

    With actuators: A = ``model.actuator_moments`` and the names are the actuators'
    (``actuatorK`` if unnamed); a joint driven by exactly one joint-transmission actuator
    is an alias of it in ``[cost]`` tables.  Without actuators every joint that is not
    held is driven directly (A its identity rows), named as the joint.
    """
    if model.actuators:
        A = model.actuator_moments
        names = [a.name or f"actuator{i}" for i, a in enumerate(model.actuators)]
        drivers: dict[int, list[int]] = {}
        for i, a in enumerate(model.actuators):
            if a.joint >= 0:
                drivers.setdefault(a.joint, []).append(i)
        alias = {model.joint_names[j]: v[0] for j, v in drivers.items() if len(v) == 1}
        return A, names, alias
    held = {int(np.flatnonzero(c.a)[0]) for c in holds}
    free = [j for j in range(model.n) if j not in held]
    return np.eye(model.n)[free], [model.joint_names[j] for j in free], {}


def _split_actuation(model: Model, A: np.ndarray):
    """The closed-chain split's actuation: joint indices when every actuator is a gear-1
    joint motor (the split's index form, which the bundled figures were measured with),
    else the moment matrix."""
    joints = [a.joint for a in model.actuators]
    if all(j >= 0 for j in joints) and np.array_equal(A, np.eye(model.n)[joints]):
        return joints
    return A


def _couplings(problem: Problem, model: Model, couplings, where: str):
    """The linear couplings of a tree, with its independent joints (named or chosen)."""
    from dynamics.coupled import LinearCouplings

    for j in problem.independent:
        if j not in model.joint_names:
            raise ProblemError(
                f"{where}: key 'independent': no joint {j!r} in {problem.mjcf}; "
                f"joints are {list(model.joint_names)}"
            )
    held = [c.name for c in couplings if c.type == "hold"]
    both = sorted(set(held) & set(problem.independent))
    if both:
        raise ProblemError(
            f"{where}: key 'independent': joints {both} are held by [hold]; expected joints "
            "that move"
        )
    indep = [model.joint_index(j) for j in problem.independent] or None
    try:
        return LinearCouplings(model, couplings, independent=indep)
    except ProblemError as e:
        key = "independent" if indep is not None else "mjcf"
        raise ProblemError(f"{where}: key '{key}': {e}") from None


def _check_actuated(problem: Problem, model: Model, A, coupled, names, where: str) -> None:
    """A tree (coupled or not) must be fully actuated: rank(A E) = d."""
    E = np.eye(model.n) if coupled is None else coupled.E
    M = A @ E
    if M.shape[0] and np.linalg.matrix_rank(M) == M.shape[1]:
        return
    idle = [names[k] for k in range(M.shape[1]) if not np.any(M[:, k])]
    which = f"joints {idle} have no actuator" if idle else (
        f"the {M.shape[0]} actuators cannot drive the {M.shape[1]} joints {list(names)} "
        "independently")  # fmt: skip
    raise ProblemError(
        f"{where}: {which} in {problem.mjcf}; an underactuated tree cannot follow an "
        "arbitrary spline: hold such joints still with a [hold] table (e.g. "
        f"[hold] {idle[0] if idle else names[-1]} = 0.0) or add actuators"
    )


def _pose(problem: Problem, model: Model, names, key: str, where: str) -> np.ndarray:
    """(d,) start or end pose of the independent joints: the TOML table, or a keyframe."""
    frame = problem.start_keyframe if key == "start" else problem.end_keyframe
    if frame is not None:
        q = dict(model.keyframes)[frame]
        return np.array([q[model.joint_index(j)] for j in names], dtype=float)
    table = problem.start if key == "start" else problem.end
    return _joint_vector(model, names, table, where, key, None, _to_si)


def _actuator_vector(names, alias, table: dict, where: str, key: str, default) -> np.ndarray:
    """Per-actuator values from a ``[cost]`` table naming actuators or alias joints.

    ``default`` None means 1.0 (weights); NaN marks "not given" (limits).
    """
    out = np.full(len(names), 1.0 if default is None else default)
    for name, v in table.items():
        if name in names:
            out[names.index(name)] = v
        elif name in alias:
            out[alias[name]] = v
        else:
            choices = list(names) + [a for a in alias if a not in names]
            raise ProblemError(
                f"{where}: key '{key}.{name}': no such actuator; expected one of {choices}"
            )
    return out


def _force_limits(model: Model, holds, given: np.ndarray):
    """(lo, hi) soft limits of the forces: the TOML's symmetric ``torque_limits`` where
    given, else the actuator's ``forcerange``, narrowed for an actuator without bias by
    gain · ``ctrlrange`` (its force is gain · ctrl); ±inf where there is none."""
    n = given.size
    lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
    for i, a in enumerate(model.actuators):
        lo[i], hi[i] = (float(v) for v in a.forcerange)
        if not a.has_bias and np.all(np.isfinite(a.ctrlrange)):
            c = sorted(float(a.gain) * np.asarray(a.ctrlrange, dtype=float))
            lo[i], hi[i] = max(lo[i], c[0]), min(hi[i], c[1])
    set_ = ~np.isnan(given)
    lo[set_], hi[set_] = -given[set_], given[set_]
    return lo, hi


def _soft_ranges(problem: Problem, model: Model, loop, where: str):
    """(joints, lo, hi) of the dependent joints kept in range softly: their MJCF ranges,
    overridden by [bounds] entries naming them; None if there are none."""
    ranges = {}
    for j in loop.dependent:
        if model.limited[j]:
            ranges[int(j)] = (float(model.range[j, 0]), float(model.range[j, 1]))
    for name, (a, b) in problem.bounds.items():
        j = model.joint_index(name) if name in model.joint_names else -1
        if j in set(loop.dependent.tolist()):
            t = model.joint_types[j]
            ranges[j] = (float(_to_si(t, a)), float(_to_si(t, b)))
    if not ranges:
        return None
    for j, (a, b) in ranges.items():
        if not a < b:
            raise ProblemError(
                f"{where}: key 'bounds.{model.joint_names[j]}': range [{a:.6g}, {b:.6g}] "
                "(SI units); expected lo < hi"
            )
    idx = sorted(ranges)
    return idx, [ranges[j][0] for j in idx], [ranges[j][1] for j in idx]


def _check_closes(loop, q0, qf, where: str) -> np.ndarray:
    """The loops close at the start and end poses, reached by continuation from q_ref
    without crossing a singular pose (det J_w keeps the reference pose's sign).

    Returns:
        (y, w) at the start pose, (d,) and (n − d,).
    """
    from models.errors import LoopClosureError

    y_ref = loop.q_ref[loop.independent]
    path = [("start", y_ref, q0), ("end", q0, qf)]
    start = None
    # both poses in the reference pose's assembly mode: det J_w keeps its sign on the way
    sign = loop.mode_sign(y_ref, loop.q_ref[loop.dependent])
    for label, a, b in path:
        y = a + np.linspace(0.0, 1.0, 41)[:, None] * (b - a)
        try:
            q = loop.solve(y, start=start)
            loop.check_conditioning(q, mode_sign=sign)
            if start is None:
                start = (q[-1, loop.independent].copy(), q[-1, loop.dependent].copy())
        except LoopClosureError as e:
            origin = "reference pose" if label == "start" else "start"
            raise ProblemError(
                f"{where}: key '{label}': the loops cannot be closed at the {label} pose, "
                f"reached from the {origin} along a straight line: {e}; expected a pose "
                f"the loops reach from the {origin}"
            ) from None
    return start
