"""Problem definitions: a TOML file that names an MJCF model and a motion to optimise.

A problem is plain data (picklable, so sweep workers receive the definition,
never live MuJoCo objects); ``lienewton.dynamics.build.build`` turns it into the
objective.  This module reads and checks the file (with :mod:`lienewton.models.toml_check`)
and imports nothing above ``models``.  The file format, with every key (optional ones
marked):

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
    control_points = 9            # per joint, fixed ones included (or spans = S: one of
                                  # the two; m = (S − 1)(degree − continuity) + degree + 1)
    degree = 3                    # optional, default 3 (cubic); at least 2 (q̈ is needed)
    continuity = 2                # optional: C^c at the interior knots, 1 ≤ c ≤ degree − 1
                                  # (each knot repeated degree − c times); default degree − 1,
                                  # or 1 for a tree with passive joints (issue 24)
    fix_acceleration = false      # optional: also fix q̈ = 0 at both ends

    [quadrature]                  # optional
    points_per_span = 10          # Gauss–Legendre nodes per knot span

    [collocation]                 # optional, trees with passive (unactuated) joints only
    points_per_span = 2           # Gauss–Legendre points per span where τ_passive = 0;
                                  # default degree − continuity (2 for the C1 cubic)

    [hold]                        # optional: joints held still (an undriven gripper
    finger = 0.0                  # finger, an object's slide), degrees or metres

    [cost]                        # optional; names actuators (or the joint a single
    weights = { elbow = 2.0 }     # actuator drives): w_k of ∫ Σ w_k f_k² dt, default 1
    torque_limits = { elbow = 50.0 }  # soft limits on the actuator force, N·m or N;
                                  # default none (actuators = "hard" makes forcerange and
                                  # ctrlrange constraints); with [limits] actuators = "soft":
                                  # forcerange (and gain·ctrlrange without bias)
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

    [initial_guess]               # optional free control points per joint (a joint
    shoulder = [-80.0, -60.0, -40.0, -20.0, -10.0]  # with a free end: one more, its end),
                                  # every independent joint, each value within its bounds

    [limits]                      # optional: hard limits (constraints at the nodes)
    actuators = "hard"            # the MJCF's forcerange and ctrlrange: "hard" (default;
                                  # constraints), "soft" (the [cost] penalty, as before
                                  # issue 19) or "off" (none)
    joints = "hard"               # the model's joint limits the control-point bounds
                                  # cannot reach: dependent joints' MJCF ranges and a
                                  # URDF's <limit velocity>; "hard" (default), "soft" (a
                                  # closed chain's soft ranges, no velocity limit) or "off"
    margin = 0.0                  # fraction of each node limit's half-range by which it
                                  # is tightened (default 0; 0.01 = 1 %), in [0, 1); a
                                  # margin > 0 needs a hard limit to tighten

    [limits.force]                # optional, always hard: an actuator's force, or the
    elbow = 9.7                   # torque the actuators apply at a joint, N·m or N; a
    shoulder = [-5.0, 12.0]       # number is symmetric (±v, v > 0), a pair is [lo, hi]

    [limits.velocity]             # optional, always hard: |q̇| ≤ v, degrees/s (hinge) or
    elbow = 180.0                 # m/s (slide); a pair is [lo, hi]

    [[target]]                    # optional, repeatable: a task-space target (equality
    site = "grip"                 # constraints); "site" or "body", one of the two
    time = 1.0                    # s, in [0, t_f]; default t_f
    position = [0.4, 0.0, 0.3]    # m, world frame; and/or
    orientation = [1.0, 0.0, 0.0, 0.0]  # quaternion (w, x, y, z), normalised on reading

With a ``[[target]]``, ``[end]`` may leave joints out: their end is free (the target
decides it) and they still end at rest; a passive joint (no actuator drives it) may be left
out of ``[end]`` too.  The hard limits are imposed at the cost's
Gauss–Legendre nodes; between nodes a limit may be exceeded slightly (``[limits]
margin`` tightens the node limits to keep that inside).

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

Problems from Python: :meth:`Problem.create` takes the file's keys as keyword arguments
(docs/problem_format.md has the table; ``[spline] degree`` is ``degree``, ``[cost] weights``
is ``weights``, ``[[target]]`` is ``targets``, ``mjcf`` is ``model``), in the file's units,
and runs the same checks: :func:`parse_problem` checks the file's structure (its tables and
keys) and hands the values to the constructor's checks, so each error is worded once, with
the file's key (``"p.toml: key 'spline.degree': ..."``) or the argument
(``"Problem.create: argument 'degree': ..."``).  ``model`` may also be a ``mujoco.MjSpec``
or a ``mujoco.MjModel``: the Problem then keeps MuJoCo's binary model (``mjb``, MJB bytes)
and ``mjcf`` names it (``"<MjSpec 'two_link'>"``).  Why MJB and not the spec's XML:
``MjSpec.to_xml`` writes every number with %g (6 significant digits; the two-link's inertia
1/12 came back 3.3e-8 off), while MJB is MuJoCo's exact image of the compiled model,
immutable, picklable (sweep workers) and comparable, and it is read from memory, so nothing
is written to disk.  What an in-memory model cannot have: ``hold`` (the replay adds each
held joint's equality through ``MjSpec``, which a compiled model cannot give back; a joint
equality in the spec does the same), a URDF's ``<limit velocity>`` (MuJoCo's import drops
it; the file path keeps it), and a ``solve --json`` record that ``lienewton validate
RESULT.json`` can reload (there is no file to reload or hash).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lienewton.models import toml_check as check
from lienewton.models.bundled import bundled_dir
from lienewton.models.errors import ProblemError

_TOP = {
    "name", "mjcf", "t_f", "start", "end", "spline", "quadrature", "cost", "bounds",
    "external_torques", "initial_guess", "terminal", "independent", "keyframe", "ignore",
    "hold", "limits", "target", "collocation",
}  # fmt: skip
# [limits] actuators / joints: hard constraints, the soft penalty, or none
LIMIT_MODES = ("hard", "soft", "off")
_TARGET_KEYS = {"site", "body", "time", "position", "orientation"}
# μ of a closed chain's dependent-joint soft ranges, (N·m)² per rad² (or m²): 0.01 rad
# outside a range for 0.1 s then costs 10, against J of 10² (closed_chain) to 10⁴ (rower).
DEFAULT_RANGE_WEIGHT = 1e6

_SECTIONS = {
    "spline": {"control_points", "spans", "degree", "continuity", "fix_acceleration"},
    "quadrature": {"points_per_span"},
    "collocation": {"points_per_span"},
    "cost": {"weights", "torque_limits", "limit_weight", "range_weight"},
    "terminal": {"position_weight", "velocity_weight"},
    "limits": {"actuators", "joints", "margin", "force", "velocity"},
}


@dataclass(frozen=True)
class TargetSpec:
    """One ``[[target]]`` table (file units: s, m; the quaternion normalised).

    Attributes:
        key: its key in messages, ``target[i]`` (i from 0, in file order).
        site, body: the frame's name (exactly one is set).
        time: s, or None for t_f.
        position: (x, y, z) in m, world frame, or None.
        orientation: (w, x, y, z) of unit norm (the file's, normalised), or None.
    """

    key: str
    site: str | None = None
    body: str | None = None
    time: float | None = None
    position: tuple[float, float, float] | None = None
    orientation: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class Problem:
    """A movement-optimisation problem (values in file units: degrees, metres).

    Attributes:
        name: problem name.
        mjcf: resolved path of the model file.
        t_f: final time, s.
        start, end: joint name -> pose.
        control_points, degree: spline per joint; when the file gives ``spans`` instead,
            m = (S − 1)(degree − continuity) + degree + 1 if it states the continuity, else
            None (the builder derives it from the default continuity).
        spans: ``[spline] spans``, or None (given ``control_points`` wins when both are
            set, e.g. after ``replace(control_points=...)``).
        continuity: ``[spline] continuity`` c (C^c at the interior knots), or None for the
            default (degree − 1; 1 for a tree with passive joints).
        collocation_points: ``[collocation] points_per_span``, or None for the default
            (degree − continuity); only for trees with passive joints.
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
        ignore: MJCF terms left out of the plan and the replay
            (``lienewton.models.mjcf.IGNORABLE``).
        hold: joint name -> value (file units) of joints held still.
        start_keyframe, end_keyframe: keyframe names when ``start``/``end`` named one
            (their poses are read when the model is loaded).
        source: the TOML file, if any.
        limits_actuators, limits_joints: ``[limits]`` modes, "hard", "soft" or "off".
        limits_margin: ``[limits] margin``, a fraction in [0, 1).
        force_limits: name -> (lo, hi) of ``[limits.force]``, N·m or N.
        velocity_limits: joint name -> (lo, hi) of ``[limits.velocity]``, degrees/s or m/s.
        targets: the ``[[target]]`` tables.
        mjb: MuJoCo's binary model (MJB bytes) of an in-memory model (a ``mujoco.MjSpec``,
            compiled, or a ``mujoco.MjModel``) given to :meth:`create`, or None for a model
            file; ``mjcf`` then names it, ``"<MjSpec 'name'>"`` or ``"<MjModel 'name'>"``
            (module docstring, "Problems from Python").
    """

    name: str
    mjcf: str
    t_f: float
    start: dict[str, float]
    end: dict[str, float]
    control_points: int | None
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
    limits_actuators: str = "hard"
    limits_joints: str = "hard"
    limits_margin: float = 0.0
    force_limits: dict[str, tuple[float, float]] = field(default_factory=dict)
    velocity_limits: dict[str, tuple[float, float]] = field(default_factory=dict)
    targets: tuple[TargetSpec, ...] = ()
    spans: int | None = None
    continuity: int | None = None
    collocation_points: int | None = None
    mjb: bytes | None = field(default=None, repr=False)

    def replace(self, **changes) -> Problem:
        """A copy with some fields changed (e.g. ``control_points``, ``degree``)."""
        return dataclasses.replace(self, **changes)

    def with_degree(self, degree: int) -> Problem:
        """A copy at spline degree ``degree``: a file that gives ``[spline] spans`` keeps
        its spans (its control points derived again, as at parse time; None for the builder
        to derive when the continuity is the model's default or does not fit the degree),
        any other keeps its control points (``solve --degree``, a sweep's degree axis)."""
        if self.spans is None:
            return self.replace(degree=degree)
        return self.replace(degree=degree, control_points=_span_control_points(
            self.spans, degree, self.continuity))  # fmt: skip

    @property
    def model_file(self) -> str | None:
        """The model's file, or None for an in-memory model (``mjb``)."""
        return None if self.mjb is not None else self.mjcf

    @classmethod
    def create(
        cls,
        model: str | os.PathLike | Any,
        *,
        start: Mapping[str, float] | str,
        end: Mapping[str, float] | str,
        t_f: float,
        control_points: int | None = None,
        spans: int | None = None,
        degree: int = 3,
        continuity: int | None = None,
        fix_acceleration: bool = False,
        points_per_span: int = 10,
        collocation_points: int | None = None,
        weights: Mapping[str, float] | None = None,
        torque_limits: Mapping[str, float] | None = None,
        limit_weight: float = 100.0,
        range_weight: float = DEFAULT_RANGE_WEIGHT,
        terminal: Mapping[str, float] | None = None,
        bounds: Mapping[str, Sequence[float]] | None = None,
        external_torques: Mapping[str, float] | None = None,
        initial_guess: Mapping[str, Sequence[float]] | None = None,
        independent: Sequence[str] = (),
        keyframe: str | None = None,
        ignore: Sequence[str] = (),
        hold: Mapping[str, float] | None = None,
        limits: Mapping[str, Any] | None = None,
        targets: Sequence[Mapping[str, Any]] = (),
        name: str | None = None,
    ) -> Problem:
        """A problem stated in Python: the TOML file's keys as keyword arguments.

        Every value is checked as the problem file's (``parse_problem`` calls this
        constructor's checks), and a bad one raises a one-line ``ProblemError`` naming the
        argument: ``"Problem.create: argument 'start.elbow': got 'x', expected a finite
        number"``.  Units are the file's: degrees for hinges, metres for slides (poses,
        ``bounds``, ``hold``, ``initial_guess``; ``limits["velocity"]`` in degrees/s or m/s),
        seconds, N·m or N.  The TOML key of each argument: docs/problem_format.md.

        Args:
            model: the robot: a path (``str`` or ``os.PathLike``, relative to the current
                folder) to an MJCF or URDF file, ``"package:DIST/PATH"`` (a file a pip
                distribution installed, as the ``mjcf`` key), a ``mujoco.MjSpec`` (compiled
                here, a copy, so later edits of the spec do not change the problem) or a
                ``mujoco.MjModel``.  An in-memory model is kept as MuJoCo's binary model
                (``mjb``), exactly (the spec's ``to_xml`` rounds every number to 6
                significant digits); nothing is written to disk.
            start, end: joint name -> pose (degrees or metres), or an MJCF keyframe's name.
                ``end`` may leave out joints a target or passivity frees.
            t_f: final time, s.
            control_points, spans: one of the two: control points per joint (fixed ones
                included), or knot spans S (m = (S − 1)(degree − continuity) + degree + 1).
            degree, continuity, fix_acceleration: the spline (``[spline]``).
            points_per_span: Gauss–Legendre nodes per span (``[quadrature]``).
            collocation_points: passive trees' collocation points per span
                (``[collocation] points_per_span``).
            weights, torque_limits, limit_weight, range_weight: ``[cost]``.
            terminal: ``{"position_weight": ρ_q, "velocity_weight": ρ_v}`` (``[terminal]``),
                or None for a fixed end.
            bounds: joint name -> (lo, hi) control-point bounds.
            external_torques, initial_guess, independent, keyframe, ignore, hold: the keys of
                the same names.  ``hold`` needs a model file (the replay holds the joint by an
                equality added through ``MjSpec``); in memory, add the joint equality to the
                spec instead.
            limits: ``{"actuators": ..., "joints": ..., "margin": ..., "force": {...},
                "velocity": {...}}`` (``[limits]``).
            targets: the ``[[target]]`` tables, each a mapping with ``site`` or ``body``,
                ``time``, ``position``, ``orientation``.
            name: the problem's name; default the model file's stem, or the in-memory
                model's name (``"model"`` when it has none).
        Returns:
            The frozen :class:`Problem` (``source`` None).
        Raises:
            ProblemError: naming the argument and what was expected.
        """
        args = dict(locals())
        del args["cls"]
        try:
            return _create(_Origin(PYTHON), **{k: _plain(v) if k != "model" else v
                                               for k, v in args.items()})
        except ProblemError as e:  # the file's wording -> the argument's, in one place
            raise ProblemError(_argument_wording(str(e))) from None


def bundled_problems() -> list[Path]:
    """The problem files shipped in the ``lienewton.models`` package, sorted."""
    return sorted(p for p in bundled_dir().glob("*.toml") if p.is_file())


def robot_problems() -> list[Path]:
    """The problem files of ``models/robots/``: third-party robots that pip packages ship
    (``mjcf = "package:..."``), sorted.  Not in :func:`bundled_problems`, since each needs
    its package (the ``robots`` extra)."""
    return sorted(p for p in (bundled_dir() / "robots").glob("*.toml") if p.is_file())


def check_name_or_path(value: Any, where: str, accepted: str = "") -> None:
    """TypeError unless ``value`` is a ``str`` or a ``str`` ``os.PathLike`` (a bundled
    problem's name or a TOML file's path); ``where`` names the function and argument,
    ``accepted`` lists the other kinds the caller takes ("a Problem, ")."""
    if isinstance(value, str) or (isinstance(value, os.PathLike)
                                  and isinstance(os.fspath(value), str)):  # fmt: skip
        return
    raise TypeError(f"{where}: got {type(value).__name__}, expected {accepted}a bundled "
                    "problem's name or a TOML file's path (str or os.PathLike)")


def resolve_problem(name_or_path: str | os.PathLike) -> Path:
    """A bundled problem name (``two_link``, or a robot's such as ``arx5``) or a path to a
    TOML file -> its path."""
    check_name_or_path(name_or_path, "resolve_problem: name_or_path")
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


def package_file(spec: str, where: str, key: str = "mjcf") -> Path:
    """The file ``package:DIST/PATH`` names: PATH inside the install folder of DIST.

    PATH is resolved (``..`` and symbolic links followed, as the OS would) and must stay
    inside the folder DIST was installed into (``locate_file("")``, e.g. site-packages);
    when DIST lists its files (the ``RECORD`` of a wheel install), PATH must also be one of
    them, so that ``package:numpy/../scipy/...`` cannot name another distribution's file.

    Returns:
        The resolved path.
    Raises:
        ProblemError: naming ``where``, the key (``mjcf``, or the constructor's
            ``model``) and what was expected.
    """
    import importlib.metadata
    from pathlib import PurePosixPath

    rest = spec[len(PACKAGE_PREFIX) :]
    dist, _, rel = rest.partition("/")
    if not dist or not rel or PurePosixPath(rel).is_absolute() or Path(rel).is_absolute():
        raise ProblemError(
            f"{where}: key {key!r}: got {spec!r}, expected 'package:DIST/PATH' (a pip "
            "distribution and a relative file path inside its install folder)"
        )
    try:
        found = importlib.metadata.distribution(dist)
    except (importlib.metadata.PackageNotFoundError, ValueError):
        raise ProblemError(
            f"{where}: key {key!r}: the pip distribution {dist!r} is not installed "
            f"(pip install {dist}); expected it to provide {rel}"
        ) from None
    root = Path(str(found.locate_file(""))).resolve()
    try:
        path = Path(str(found.locate_file(rel))).resolve()
    except (OSError, RuntimeError) as e:  # a symbolic-link loop
        raise ProblemError(f"{where}: key {key!r}: {spec!r} does not resolve: {e}") from None
    if root not in path.parents:
        raise ProblemError(
            f"{where}: key {key!r}: {spec!r} resolves to {path}, which leaves the install "
            f"folder {root} of {dist!r}; expected a file inside it"
        )
    if not path.is_file():
        raise ProblemError(f"{where}: key {key!r}: {dist!r} has no file {rel} ({path})")
    listed = found.files
    inside = path.relative_to(root).as_posix()
    if listed is not None and inside not in {PurePosixPath(f).as_posix() for f in listed}:
        raise ProblemError(
            f"{where}: key {key!r}: {spec!r} ({path}) is not a file that {dist!r} installed; "
            f"expected one of the files its RECORD lists"
        )
    return path


# Where a problem's values come from, for messages: the constructor (PYTHON) or a TOML file.
PYTHON = "Problem.create"
# The constructor's argument of each TOML key whose name differs (others are the same);
# a key inside a table keeps its tail: "cost.weights.elbow" -> "weights.elbow".
_ARGUMENTS = {
    "mjcf": "model",
    "spline.control_points": "control_points",
    "spline.spans": "spans",
    "spline.degree": "degree",
    "spline.continuity": "continuity",
    "spline.fix_acceleration": "fix_acceleration",
    "quadrature.points_per_span": "points_per_span",
    "collocation.points_per_span": "collocation_points",
    "cost.weights": "weights",
    "cost.torque_limits": "torque_limits",
    "cost.limit_weight": "limit_weight",
    "cost.range_weight": "range_weight",
    "target": "targets",
}


@dataclass(frozen=True)
class _Origin:
    """Where the values came from: ``where`` is the TOML file (``base`` its folder) or
    :data:`PYTHON`; :meth:`key` names a TOML key as that origin calls it."""

    where: str
    base: Path | None = None

    @property
    def python(self) -> bool:
        return self.where == PYTHON

    def key(self, key: str) -> str:
        if not self.python:
            return key
        for toml, arg in _ARGUMENTS.items():
            if key == toml or key.startswith((toml + ".", toml + "[")):
                return arg + key[len(toml):]
        return key


def in_memory_wording(text: str, where: str) -> str:
    """A build-time message about a problem made by :meth:`Problem.create` (worded for a
    file, "<where>: key 'cost.weights.x'", "<where>: missing key 'start.elbow' ...") as the
    constructor's arguments: "Problem.create (<where>): argument 'weights.x'", "...:
    argument 'start': missing key 'elbow' ..." (:func:`_argument_wording`, the create-time
    checks' wording, on the keys renamed to arguments); a key named later in the line
    becomes an argument too; other messages keep their text after the new head."""
    head = f"{where}: "
    if not text.startswith(head):
        return text
    origin = _Origin(PYTHON)
    body = re.sub(r"key '([^']*)'", lambda k: f"key {origin.key(k.group(1))!r}",
                  text[len(head):])  # fmt: skip
    worded = _argument_wording(f"{PYTHON}: {body}")[len(PYTHON) + 2:]
    if worded == body:  # no key at the head
        worded = re.sub(r"key '([^']*)'", r"argument '\1'", body)
    return f"{PYTHON} ({where}): {worded}"


def _argument_wording(text: str) -> str:
    """A check's message (worded for a file: "key 'x'", "unknown key 'y' in [t]") as the
    constructor's: "argument 'x'", "argument 't': unknown key 'y'"."""
    head = f"{PYTHON}: key "
    if text.startswith(head):
        return f"{PYTHON}: argument {text[len(head):]}"
    unknown = re.match(rf"{re.escape(PYTHON)}: unknown key ('[^']*') in \[([^\]]*)\]; (.*)",
                       text)  # fmt: skip
    if unknown:
        key, table, rest = unknown.groups()
        return f"{PYTHON}: argument {table!r}: unknown key {key}; {rest}"
    missing = re.match(rf"{re.escape(PYTHON)}: missing key '([^'.]*)\.([^']*)'(.*)", text)
    if missing:
        table, key, rest = missing.groups()
        return f"{PYTHON}: argument {table!r}: missing key {key!r}{rest}"
    return text


def _plain(v: Any) -> Any:
    """A Python argument as TOML would give it: mappings -> dict, tuples and arrays ->
    list, numpy scalars -> int/float/bool (so that ``np.int64(9)`` control points and
    ``(lo, hi)`` bounds pass the file's checks)."""
    if isinstance(v, Mapping):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, np.ndarray) and v.ndim == 0:  # np.array(1.0): a scalar
        return _plain(v[()])
    if isinstance(v, tuple | list | np.ndarray):
        return [_plain(x) for x in v]
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return v


def _mjcf_path(o: _Origin, mjcf: Any) -> Path:
    """The model file: ``package:DIST/PATH``, absolute, or relative to the TOML file's
    folder (and inside it) or, from Python, to the current folder."""
    key = o.key("mjcf")
    path_like = isinstance(mjcf, str) or (o.python and isinstance(mjcf, os.PathLike))
    if not path_like or not isinstance(os.fspath(mjcf), str) or not os.fspath(mjcf):
        expected = ("a file path, 'package:DIST/PATH', a mujoco.MjSpec or a mujoco.MjModel"
                    if o.python else "a file path")  # fmt: skip
        raise check.error(o.where, key, check.shown(mjcf), expected)
    mjcf = os.fspath(mjcf)
    if o.python and mjcf.lstrip().startswith("<"):  # the XML text itself, not its path
        raise ProblemError(
            f"{o.where}: argument 'model': got an XML string, expected a file path, "
            "'package:DIST/PATH', a mujoco.MjSpec (mujoco.MjSpec.from_string(xml)) or a "
            "mujoco.MjModel"
        )
    mpath = Path(mjcf)
    if mjcf.startswith(PACKAGE_PREFIX):
        return package_file(mjcf, o.where, key)
    if o.python:
        return mpath.resolve()
    if not mpath.is_absolute():
        base = (o.base or Path.cwd()).resolve()
        mpath = (base / mpath).resolve()
        if mpath.is_dir():  # "." is the problem's folder itself, not outside it
            raise ProblemError(
                f"{o.where}: key 'mjcf': {mjcf!r} is a folder ({mpath}), not a model file; "
                "expected an MJCF .xml or a URDF file"
            )
        if base not in mpath.parents:
            raise ProblemError(
                f"{o.where}: key 'mjcf': {mjcf!r} leaves the problem's folder {base}; "
                "give an absolute path to use a file elsewhere"
            )
    return mpath


def _in_memory(o: _Origin, model: Any) -> tuple[str, bytes, str] | None:
    """(label, MJB bytes, model name) of a ``mujoco.MjSpec`` or ``mujoco.MjModel``, or None
    for anything else.  A spec is compiled on a copy; MJB is MuJoCo's own exact format
    (``MjSpec.to_xml`` writes %g, 6 significant digits: the two-link's inertia 1/12 came
    back 3.3e-8 off), picklable and comparable, so the Problem stays plain data."""
    if not o.python or isinstance(model, str | os.PathLike):
        return None
    import mujoco

    if isinstance(model, mujoco.MjSpec):
        try:
            m = model.copy().compile()
            # MjSpec.copy drops an element whose target does not exist (a motor or an
            # equality on an unknown joint) instead of refusing it: the original's compile
            # gives MuJoCo's own refusal, and a copy that lost elements is never used
            if _spec_counts(model) != _model_counts(m):
                model.compile()
                raise ValueError("the compiled copy lost elements of the spec (bodies, "
                                 "joints, geoms, sites, actuators, tendons, sensors, "
                                 f"equalities: {_spec_counts(model)} in the spec, "
                                 f"{_model_counts(m)} compiled)")  # fmt: skip
        except ValueError as e:
            raise ProblemError(f"{o.where}: argument 'model': MuJoCo cannot compile the "
                               f"MjSpec: {' '.join(str(e).split())}") from None  # fmt: skip
        kind = "MjSpec"
    elif isinstance(model, mujoco.MjModel):
        m, kind = model, "MjModel"
    else:
        return None
    from lienewton.models.mjcf import binary_model_name

    name = binary_model_name(m)
    buf = np.zeros(mujoco.mj_sizeModel(m), dtype=np.uint8)
    mujoco.mj_saveModel(m, None, buf)
    label = f"<{kind} {name!r}>" if name else f"<{kind}>"
    return label, buf.tobytes(), name or "model"


def _spec_counts(spec) -> tuple[int, ...]:
    """The element counts of a ``mujoco.MjSpec`` that :func:`_model_counts` compares."""
    return (len(spec.bodies), len(spec.joints), len(spec.geoms), len(spec.sites),
            len(spec.actuators), len(spec.tendons), len(spec.sensors),
            len(spec.equalities))  # fmt: skip


def _model_counts(m) -> tuple[int, ...]:
    """The same counts of a compiled ``mujoco.MjModel`` (``nbody`` includes the world, as
    ``spec.bodies`` does)."""
    return (m.nbody, m.njnt, m.ngeom, m.nsite, m.nu, m.ntendon, m.nsensor, m.neq)


def _terminal(o: _Origin, term: Any) -> tuple[float, float] | None:
    """(ρ_q, ρ_v) of ``[terminal]``, or None when the end is fixed."""
    if term is None:
        return None
    term = check.table(o.where, "terminal", term)
    check.check_keys(o.where, term, _SECTIONS["terminal"], "terminal")
    check.require(o.where, term, ["position_weight"], "terminal.")
    terminal = (
        float(check.number(o.where, "terminal.position_weight", term["position_weight"],
                           positive=True)),
        float(check.number(o.where, "terminal.velocity_weight",
                           term.get("velocity_weight", 0.0))),
    )  # fmt: skip
    if terminal[1] < 0:
        raise ProblemError(
            f"{o.where}: key 'terminal.velocity_weight': got {terminal[1]}, expected >= 0"
        )
    return terminal


def _limits(o: _Origin, lim: Any) -> dict[str, Any]:
    """The Problem fields of ``[limits]`` (with its ``force`` and ``velocity`` tables)."""
    where = o.where
    lim = check.table(where, "limits", {} if lim is None else lim)
    check.check_keys(where, lim, _SECTIONS["limits"], "limits")
    modes = {}
    for key in ("actuators", "joints"):
        v = lim.get(key, "hard")
        if v not in LIMIT_MODES:
            raise check.error(where, f"limits.{key}", check.shown(v), f"one of {list(LIMIT_MODES)}")
        modes[key] = v
    margin = lim.get("margin", 0.0)
    check.number(where, "limits.margin", margin)
    if not 0 <= margin < 1:
        raise check.error(where, "limits.margin", repr(margin), "a fraction in [0, 1)")
    tables = {}
    for table in ("force", "velocity"):
        key = f"limits.{table}"
        tables[table] = check.limit_table(where, key, lim.get(table, {}))
        for name, (lo, hi) in tables[table].items():
            _check_tightened(where, f"{key}.{name}", lo, hi, float(margin))
    return {
        "limits_actuators": modes["actuators"],
        "limits_joints": modes["joints"],
        "limits_margin": float(margin),
        "force_limits": tables["force"],
        "velocity_limits": tables["velocity"],
    }


def _check_tightened(where: str, key: str, lo: float, hi: float, margin: float) -> None:
    """``[lo, hi]`` tightened by ``margin`` (``lienewton.dynamics.limits.tighten``'s
    arithmetic: inward by margin · (hi/2 − lo/2), which does not overflow for finite bounds,
    or margin · |bound| when one side is infinite) stays finite and ordered.  Python floats,
    so an overflow is inf here rather than a numpy warning; tests/test_loader_refusals.py
    holds the two to the same numbers."""
    if margin == 0:
        return
    both = math.isfinite(lo) and math.isfinite(hi)
    half = hi / 2 - lo / 2 if both else 0.0
    d_lo = margin * half if both else margin * abs(lo) if math.isfinite(lo) else 0.0
    d_hi = margin * half if both else margin * abs(hi) if math.isfinite(hi) else 0.0
    t_lo, t_hi = lo + d_lo, hi - d_hi
    overflows = (math.isfinite(lo) and not math.isfinite(t_lo)) or (
        math.isfinite(hi) and not math.isfinite(t_hi))  # fmt: skip
    if overflows or not t_lo < t_hi:
        raise ProblemError(
            f"{where}: key {key!r}: [{lo:g}, {hi:g}] tightened by limits.margin = {margin:g} "
            f"gives [{t_lo:g}, {t_hi:g}] (the tightening overflows or the bounds cross); "
            "expected limits of finite width, or limits.margin = 0"
        )


def _span_control_points(spans: int, degree: int, continuity: int | None) -> int | None:
    """m = (S − 1)(degree − c) + degree + 1 of S spans at a stated continuity c in
    [1, degree) (``dynamics.bspline.control_points_for``), else None: the builder derives m
    from the default continuity, or refuses the stated one by its key."""
    if continuity is None or not 1 <= continuity < degree:
        return None
    return (spans - 1) * (degree - continuity) + degree + 1


def _targets(o: _Origin, raw: Any, t_f: float) -> tuple[TargetSpec, ...]:
    """The ``[[target]]`` tables, each checked (module docstring); ``TargetSpec.key`` is
    ``target[i]`` from either origin (the builder's messages use the file's keys)."""
    where = o.where
    if not (isinstance(raw, list) and all(isinstance(t, dict) for t in raw)):
        raise check.error(where, o.key("target"), type(raw).__name__,
                          "a list of mappings" if o.python
                          else "an array of tables ([[target]])")  # fmt: skip
    out = []
    for i, t in enumerate(raw):
        spec_key = f"target[{i}]"
        key = o.key(spec_key)
        check.check_keys(where, t, _TARGET_KEYS, key)
        frames = [k for k in ("site", "body") if k in t]
        if len(frames) != 1:
            raise ProblemError(
                f"{where}: key '{key}': names {frames or 'no frame'}; expected exactly one of "
                "'site' or 'body'"
            )
        name = t[frames[0]]
        if not isinstance(name, str) or not name:
            raise check.error(where, f"{key}.{frames[0]}", check.shown(name), "a site or body name")
        if "position" not in t and "orientation" not in t:
            raise ProblemError(
                f"{where}: key '{key}': no 'position' or 'orientation'; expected one or both"
            )
        time = None
        if "time" in t:
            time = float(check.number(where, f"{key}.time", t["time"]))
            if not 0 <= time <= t_f:
                raise check.error(where, f"{key}.time", repr(t["time"]),
                                  f"a time in [0, t_f = {t_f:g}] s")  # fmt: skip
        pos = check.numbers(where, f"{key}.position", t["position"], 3) if "position" in t else None
        quat = None
        if "orientation" in t:
            quat = _unit_quaternion(check.numbers(where, f"{key}.orientation",
                                                  t["orientation"], 4))  # fmt: skip
            if quat is None:
                raise check.error(where, f"{key}.orientation", repr(t["orientation"]),
                                  "a nonzero quaternion (w, x, y, z)")  # fmt: skip
        out.append(TargetSpec(spec_key, name if frames[0] == "site" else None,
                              name if frames[0] == "body" else None, time, pos,
                              quat))  # fmt: skip
    return tuple(out)


def _unit_quaternion(q: tuple[float, ...]) -> tuple[float, float, float, float] | None:
    """q / ‖q‖, or None for a zero q.  Scaled by max |q_i| first, so that a finite q whose
    squares overflow (1e300) or underflow (1e-300) is normalised, not refused as zero."""
    scale = max(abs(v) for v in q)
    if scale == 0:
        return None
    u = np.asarray(q, dtype=float) / scale
    w, x, y, z = (float(v) for v in u / np.linalg.norm(u))
    return w, x, y, z


def _create(o: _Origin, *, model, start, end, t_f, control_points, spans, degree, continuity,
            fix_acceleration, points_per_span, collocation_points, weights, torque_limits,
            limit_weight, range_weight, terminal, bounds, external_torques, initial_guess,
            independent, keyframe, ignore, hold, limits, targets, name,
            source=None) -> Problem:  # fmt: skip
    """The one validation of a problem's values, from :meth:`Problem.create` or
    :func:`parse_problem` (``o`` names the keys in messages as each caller's user wrote
    them); values as TOML gives them (:func:`_plain`), None for an absent optional key."""
    where = o.where

    def k(key: str) -> str:
        return o.key(key)

    memory = _in_memory(o, model)
    if memory is None:
        mjcf, mjb = str(_mjcf_path(o, model)), None
        default_name = Path(mjcf).stem
    else:
        mjcf, mjb, default_name = memory
    if (control_points is None) == (spans is None):
        if o.python:
            raise ProblemError(
                f"{where}: argument 'control_points': "
                + ("missing (or 'spans')" if control_points is None else "given with 'spans'")
                + "; expected one of the two (m = (S − 1)(degree − continuity) + degree + 1)"
            )
        raise ProblemError(
            f"{where}: key 'spline': " + ("missing key 'spline.control_points' (or "
            "'spline.spans')" if control_points is None else "gives both 'control_points' "
            "and 'spans'") + "; expected one of the two (m = (S − 1)(degree − continuity) "
            "+ degree + 1)"
        )
    terminal = _terminal(o, terminal)
    independent = check.strings(where, "independent", [] if independent is None else independent,
                                "a list of joint names")  # fmt: skip
    if len(set(independent)) != len(independent):
        raise ProblemError(f"{where}: key 'independent': joint names repeat: {list(independent)}")
    if keyframe is not None and not isinstance(keyframe, str):
        raise check.error(where, "keyframe", check.shown(keyframe), "a keyframe name")
    fix_acc = check.boolean(where, k("spline.fix_acceleration"), fix_acceleration)
    name = default_name if name is None else name
    if not isinstance(name, str):
        raise check.error(where, "name", check.shown(name), "a string")
    ignore = check.strings(where, "ignore", [] if ignore is None else ignore,
                           'a list of names such as ["frictionloss"]')  # fmt: skip
    if len(set(ignore)) != len(ignore):  # as a sweep axis's repeats are refused
        raise ProblemError(f"{where}: key 'ignore': values repeat in {list(ignore)}, expected "
                           'a list of distinct names such as ["frictionloss"]')  # fmt: skip
    poses = {}
    for key, v in (("start", start), ("end", end)):  # joint values, or an MJCF keyframe's name
        poses[key] = (v, {}) if isinstance(v, str) else (None, check.number_table(where, key, v))

    def num(key, v, **kind):
        return check.number(where, k(key), v, **kind)

    def jt(key, v, **kind):
        return check.number_table(where, k(key), {} if v is None else v, **kind)

    count = {"positive": True, "integer": True}
    t_f = float(num("t_f", t_f, positive=True))
    degree = num("spline.degree", degree, **count)
    spans = num("spline.spans", spans, **count) if spans is not None else None
    continuity = (num("spline.continuity", continuity, **count)
                  if continuity is not None else None)  # fmt: skip
    if control_points is not None:
        control_points = num("spline.control_points", control_points, **count)
    else:  # None when the continuity's default depends on the model's actuators: build decides
        control_points = _span_control_points(spans, degree, continuity)
    held = jt("hold", hold)
    if held and mjb is not None:
        raise ProblemError(
            f"{where}: argument 'hold': an in-memory model cannot hold joints (the replay "
            "holds each by an equality added through MjSpec, which MJB cannot give back); "
            "expected a joint equality in the spec (MjSpec.add_equality(type=mjEQ_JOINT, "
            "name1=joint, data=[value - qpos0, 0, ...])) or the model's file path"
        )
    return Problem(
        name=name,
        mjcf=mjcf,
        t_f=t_f,
        start=poses["start"][1],
        end=poses["end"][1],
        control_points=control_points,
        spans=spans,
        continuity=continuity,
        collocation_points=(num("collocation.points_per_span", collocation_points, **count)
                            if collocation_points is not None else None),  # fmt: skip
        degree=degree,
        fix_acceleration=fix_acc,
        points_per_span=num("quadrature.points_per_span", points_per_span, **count),
        weights=_positive_table(where, k("cost.weights"), jt("cost.weights", weights),
                                "a weight > 0"),
        torque_limits=_positive_table(where, k("cost.torque_limits"),
                                      jt("cost.torque_limits", torque_limits), "a limit > 0"),
        range_weight=float(num("cost.range_weight", range_weight, positive=True)),
        limit_weight=float(num("cost.limit_weight", limit_weight, positive=True)),
        bounds=jt("bounds", bounds, pair=True),
        external_torques=jt("external_torques", external_torques),
        initial_guess=jt("initial_guess", initial_guess, vector=True),
        terminal=terminal,
        independent=independent,
        keyframe=keyframe,
        ignore=ignore,
        hold=held,
        start_keyframe=poses["start"][0],
        end_keyframe=poses["end"][0],
        source=source,
        targets=_targets(o, [] if targets is None else targets, t_f),
        mjb=mjb,
        **_limits(o, limits),
    )


def _positive_table(where: str, key: str, values: dict[str, float], expected: str) -> dict:
    """``values`` (name -> number), each > 0, refused by its key (``cost.weights.elbow``)."""
    for name, v in values.items():
        if not v > 0:
            raise check.error(where, f"{key}.{name}", repr(v), expected)
    return values


def _section(where: str, data: dict, key: str) -> dict:
    """An optional ``[key]`` table, its keys checked against :data:`_SECTIONS`."""
    t = check.table(where, key, data.get(key, {}))
    check.check_keys(where, t, _SECTIONS[key], key)
    return t


def parse_problem(data: dict[str, Any], where: str, base: Path | None = None) -> Problem:
    """Validate a parsed TOML table and build the :class:`Problem`.

    The file's own structure (its keys and tables) is checked here; its values by the
    checks :meth:`Problem.create` runs (``_create``), worded with the file's keys.

    Args:
        data: the parsed file.
        where: file name for messages.
        base: folder that relative paths are resolved against.
    """
    check.check_keys(where, data, _TOP, "top level")
    check.require(where, data, ("mjcf", "t_f", "start", "end", "spline"))
    spline = check.table(where, "spline", data["spline"])
    check.check_keys(where, spline, _SECTIONS["spline"], "spline")
    quad = _section(where, data, "quadrature")
    colloc = _section(where, data, "collocation")
    cost = _section(where, data, "cost")
    return _create(
        _Origin(where, base),
        model=data["mjcf"],
        start=data["start"],
        end=data["end"],
        t_f=data["t_f"],
        control_points=spline.get("control_points"),
        spans=spline.get("spans"),
        degree=spline.get("degree", 3),
        continuity=spline.get("continuity"),
        fix_acceleration=spline.get("fix_acceleration", False),
        points_per_span=quad.get("points_per_span", 10),
        collocation_points=colloc.get("points_per_span"),
        weights=cost.get("weights", {}),
        torque_limits=cost.get("torque_limits", {}),
        limit_weight=cost.get("limit_weight", 100.0),
        range_weight=cost.get("range_weight", DEFAULT_RANGE_WEIGHT),
        terminal=data.get("terminal"),
        bounds=data.get("bounds", {}),
        external_torques=data.get("external_torques", {}),
        initial_guess=data.get("initial_guess", {}),
        independent=data.get("independent", []),
        keyframe=data.get("keyframe"),
        ignore=data.get("ignore", []),
        hold=data.get("hold", {}),
        limits=data.get("limits", {}),
        targets=data.get("target", []),
        name=data.get("name", Path(where).stem),
        source=where,
    )


def load_problem(name_or_path: str | os.PathLike) -> Problem:
    """Load a bundled problem by name, or a TOML problem file by path.

    Raises:
        ProblemError: naming the file, the key and what was expected.
    """
    check_name_or_path(name_or_path, "load_problem: name_or_path")
    path = resolve_problem(name_or_path)
    return parse_problem(check.read_toml(path, "problem"), str(path), base=path.parent)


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


def to_si(joint_type: str, value):
    """File units -> SI: degrees -> radians for hinges; slides are already metres."""
    return np.deg2rad(value) if joint_type == "hinge" else np.asarray(value, dtype=float)
