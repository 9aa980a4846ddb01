"""MuJoCo validation of an optimised motion: replay, inverse dynamics, J, and a verdict.

Checks of a plan (the spline solution x of a problem) against MuJoCo, on the problem's own
model as MuJoCo compiles it (``models.mjcf.compile_source`` when the loader provides it),
with contacts off, RK4, and every joint's q, q̇, q̈ from ``obj.joint_states`` and the
planned outputs u from ``obj.torques``.  u are the actuator forces f in
``obj.model.actuators`` order (the joints receive τ = Bᵀf, B = ``actuator_moment``, gear
included); a model without actuators takes u as joint torques through ``qfrc_applied``.

1. **Open-loop replay.** u drives MuJoCo's forward simulation from q_plan(0) at rest.  By
   default (``torque_hold="stage"``) u is set at every RK4 stage's own time (t_k,
   t_k + dt/2 twice, t_k + dt) through MuJoCo's control callback, so the replay error is
   RK4's own, fourth order on smooth plans.  ``torque_hold="midpoint"`` models a controller
   that holds its command over each step (u(t_k + dt/2) for the whole step, second order);
   ``"start"`` holds u(t_k) (first order, a control).  The replay runs at dt and dt/2 and
   reports the observed order log₂(e(dt)/e(dt/2)).

   Actuators: ctrl = (u − bias0 − bias1·L − bias2·L̇)/gain (MuJoCo's force law
   f = gain·ctrl + bias0 + bias1·L + bias2·L̇), with L, L̇ = ``actuator_length``,
   ``actuator_velocity`` of the *simulated* state (MuJoCo computes both before it calls the
   control callback), so the applied force is exactly the plan's: the *torque replay*, used
   for the verdict.  When some actuator has a bias (position, velocity, general servos) a
   *servo replay* also runs, with ctrl from the *planned* state, as a robot would be
   commanded; it is a feedback controller and is reported beside.  Motors: ctrl = u/gain.
   Clamping is never silent: every actuator whose ctrl leaves its ctrlrange (ctrllimited)
   or whose force leaves its forcerange (forcelimited) is recorded with the first time and
   the worst excess, and :func:`plan_limits` does the same for the planned forces and the
   planned ctrl at the quadrature nodes.

   Constraints: the model's equalities (closed-chain ``connect``/``weld`` loops, joint and
   tendon couplings) and the problem's ``hold`` (each held joint gets a one-joint
   ``<equality><joint>``, q = qpos0 + polycoef[0]) are kept as MuJoCo's equality
   constraints, made stiff: solref (2·dt, 1) (MuJoCo's constraints are soft; its
   model-tuning guide puts the time constant at no less than two timesteps) and solimp
   :data:`LOOP_SOLIMP`; the largest equality residual ‖efc_pos‖ along the rollout is
   reported.  A problem that ignores frictionloss (``Problem.ignore``) replays with
   MuJoCo's frictionloss disabled, and the report says so.

   Windowed replay: every ``window`` s (:data:`DEFAULT_WINDOW`) the rollout restarts from
   the planned q, q̇ of every joint; the largest end-of-window defect max|q_sim − q_plan|
   shows whether a plan whose open-loop replay drifts (an open-loop unstable motion) is
   nevertheless consistent with MuJoCo's dynamics.
2. **Inverse dynamics.** Trees: at every quadrature node ``mj_inverse``'s ``qfrc_inverse``
   (armature, damping and springs included) equals Bᵀu + τ_ext.  Models with equality
   rows: Bᵀu + τ_ext + Jᵀλ = M q̈ + bias + armature·q̈ − passive must hold for some λ (J
   MuJoCo's dense equality Jacobian); the largest least-squares residual relative to
   max(‖M q̈ + bias + armature·q̈‖, 1 N·m) is reported.
3. **The cost, recomputed.** J from MuJoCo's terms alone on a Gauss–Legendre rule ten times
   finer than the problem's: at each node u is the W-minimum-norm solution of
   Nᵀ Bᵀ u = Nᵀ (M q̈ + bias + armature·q̈ − passive − τ_ext), N = null(J) (N = I for a
   tree, where this is B⁻ᵀ(…) for square B), against the optimiser's J.
4. **Verdict.** :class:`Criterion` s with the thresholds of :data:`THRESHOLDS` (each
   overridable): the inverse-dynamics residual, the cost difference, the replay error at dt
   — or, when the full replay exceeds its threshold, the windowed defect (the verdict line
   names which decided) —, the equality residual along the replay (constrained models), and
   the number of clamping events (replay and plan; any is a failure).

JSON (:meth:`Validation.to_json`, schema :data:`JSON_SCHEMA`): non-finite numbers (an order
when e(dt/2) = 0, an infinite range) are written as null, since JSON has no inf or NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from models.errors import ProblemError

DEFAULT_TIMESTEP = 2e-3  # s; RK4
DEFAULT_WINDOW = 0.1  # s between restarts of the windowed replay
TORQUE_HOLDS = ("stage", "midpoint", "start")
JSON_SCHEMA = "lienewton.validate/1"
# Equality impedance of the replayed constraints: MuJoCo's largest (0.9999) over the whole
# width, so they are as hard as MuJoCo allows.  Measured on the Newton optima at dt = 2 ms
# with the midpoint hold: max |q_sim − q_plan| 2.8e-3 rad (closed_chain) and 1.0e-2
# (rower) with it, 1.2e-2 and 6.7e-2 with MuJoCo's default solimp (0.9, 0.95, 0.001, 0.5, 2).
LOOP_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)

# Default verdict thresholds.  Each is far above what a consistent plan gives and far below
# what a wrong model gives (measured figures in tests/test_validate_verdict.py):
# relative; consistent plans give ≤ 1e-8 (rounding of two independent dynamics codes)
INVERSE_THRESHOLD = 1e-6
# relative; the optimiser's own quadrature error, ≤ 1e-7 on the bundled problems; a 1 %
# mass error changes J by ~1e-2
COST_THRESHOLD = 1e-4
# rad or m, max over joints and time at the default 2 ms step
REPLAY_THRESHOLD = 1e-3
# rad or m, max end-of-window defect of the windowed replay
WINDOW_THRESHOLD = 1e-3
# ‖efc_pos‖ (m and rad) of the equality rows along the replay; the stiff constraints give
# ≤ 1e-4 on the bundled loops
LOOP_THRESHOLD = 1e-3
# clamping events allowed (replay and plan)
CLAMP_THRESHOLD = 0
THRESHOLDS: dict[str, float] = {
    "inverse_dynamics": INVERSE_THRESHOLD,
    "cost_relative_difference": COST_THRESHOLD,
    "replay_error": REPLAY_THRESHOLD,
    "windowed_defect": WINDOW_THRESHOLD,
    "loop_residual": LOOP_THRESHOLD,
    "clamped": CLAMP_THRESHOLD,
}

_EQ = int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)
_AFFINE = (int(mujoco.mjtBias.mjBIAS_NONE), int(mujoco.mjtBias.mjBIAS_AFFINE))


@dataclass(frozen=True)
class Clamp:
    """One actuator whose ctrl or force left its range.

    Attributes:
        actuator: actuator name (or ``#index`` if unnamed).
        kind: "ctrl" (ctrlrange) or "force" (forcerange).
        first_time: s, first time outside the range.
        worst_excess: largest distance beyond the range (ctrl units, or N / N·m).
        range: (lo, hi) the range.
        where: "replay", "servo replay", "windowed replay" or "plan".
    """

    actuator: str
    kind: str
    first_time: float
    worst_excess: float
    range: tuple[float, float]
    where: str

    def line(self) -> str:
        return (
            f"{self.where}: actuator {self.actuator!r} {self.kind} outside "
            f"[{self.range[0]:g}, {self.range[1]:g}] from t = {self.first_time:.4g} s, worst "
            f"excess {self.worst_excess:.3g}"
        )


@dataclass(frozen=True)
class Replay:
    """One rollout.

    Attributes:
        timestep: dt, s.
        t: (K+1,) times of the recorded states.
        q_sim: (K+1, n) simulated joint positions (for a windowed replay, before a restart).
        q_plan: (K+1, n) planned joint positions at the same times.
        max_error: (n,) max over time of |q_sim − q_plan| per joint, rad or m.
        clamped: True if some ctrl or force left its range (``clamps``).
        loop_residual: constrained models: max over time of ‖efc_pos‖ of the equality rows
            (m and rad), else None.
        solref: constrained models: the equality solref (timeconst, dampratio), else None.
        torque_hold: "stage", "midpoint" or "start" (module docstring).
        mode: "torque" (ctrl from the simulated state) or "servo" (from the planned state).
        clamps: every actuator that clamped, with first time and worst excess.
        window: s between restarts, or None for the open-loop replay.
        window_defects: (W,) max over joints of |q_sim − q_plan| at each window's end, or
            None.
    """

    timestep: float
    t: np.ndarray
    q_sim: np.ndarray
    q_plan: np.ndarray
    max_error: np.ndarray
    clamped: bool
    loop_residual: float | None = None
    solref: tuple[float, float] | None = None
    torque_hold: str = "stage"
    mode: str = "torque"
    clamps: tuple[Clamp, ...] = ()
    window: float | None = None
    window_defects: np.ndarray | None = None

    @property
    def error(self) -> float:
        """max over joints and time of |q_sim − q_plan|."""
        return float(self.max_error.max()) if self.max_error.size else 0.0

    @property
    def window_defect(self) -> float | None:
        """The largest end-of-window defect, or None for an open-loop replay."""
        return None if self.window_defects is None else float(self.window_defects.max())


@dataclass(frozen=True)
class Criterion:
    """One pass/fail test of the verdict: passed = value ≤ threshold."""

    name: str
    value: float
    threshold: float
    passed: bool

    def text(self) -> str:
        rel = "≤" if self.passed else ">"
        th = self.threshold
        shown = f"{th:g}" if float(th).is_integer() else f"{th:.0e}"  # counts as counts
        return f"{self.name.replace('_', ' ')} {self.value:.3g} {rel} {shown}"


def _hold_label(hold: str) -> str:
    return {
        "stage": "u set at every RK4 stage's own time",
        "midpoint": "a controller that holds its command over each step, u(t_k + dt/2)",
        "start": "a controller that holds its command over each step, u(t_k)",
    }[hold]


def _json_number(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


@dataclass(frozen=True)
class Validation:
    """Figures of :func:`validate`.

    Attributes:
        replay, replay_half: the default (torque) rollouts at dt and dt/2.
        order: observed order log₂(e(dt)/e(dt/2)) of the max error over all joints.
        inverse_rel_error: trees: max over nodes of ‖τ_mj − Bᵀu − τ_ext‖ / ‖τ_mj‖
            (mj_inverse); constrained models: the equations-of-motion residual.
        cost: the optimiser's J (its integral; a terminal penalty Φ is left out).
        cost_mujoco: J from MuJoCo's terms on a 10× finer quadrature.
        cost_rel_diff: |cost_mujoco − cost| / cost.
        replay_joint_names: joint names, for :meth:`lines`.
        windowed: the windowed rollout at dt (same torque hold).
        replay_servo: servo replay at dt (ctrl from the planned state), when some actuator
            has a bias; else None.
        plan_clamps: :func:`plan_limits` of the plan.
        criteria: the verdict's criteria.
        verdict: "pass" or "fail".
        decided_by: "replay" (the full replay met its threshold) or "windowed".
        notes: what the replay model changes on purpose (frictionloss disabled, holds).
        problem: the problem's name.
        replay_threshold: the replay_error threshold the verdict used.
    """

    replay: Replay
    replay_half: Replay
    order: float
    inverse_rel_error: float
    cost: float
    cost_mujoco: float
    cost_rel_diff: float
    replay_joint_names: tuple[str, ...] = ()
    windowed: Replay | None = None
    replay_servo: Replay | None = None
    plan_clamps: tuple[Clamp, ...] = ()
    criteria: list[Criterion] = field(default_factory=list)
    verdict: str = "pass"
    decided_by: str = "replay"
    notes: tuple[str, ...] = ()
    problem: str = ""
    replay_threshold: float = REPLAY_THRESHOLD

    @property
    def clamps(self) -> tuple[Clamp, ...]:
        """Every clamping event the verdict counts: the default replay's and the plan's."""
        return self.replay.clamps + self.plan_clamps

    def lines(self) -> list[str]:
        """Human-readable summary, one figure per line; the last line is the verdict."""
        names = self.replay_joint_names
        hold = _hold_label(self.replay.torque_hold)
        out = list(self.notes)
        for r in (self.replay, self.replay_half):
            err = ", ".join(f"{n} {e:.3g}" for n, e in zip(names, r.max_error, strict=True))
            out.append(f"replay dt = {r.timestep * 1e3:g} ms ({hold}): max |q_sim − q_plan| {err}")
        out.append(f"observed order: {self.order:.2f}")
        if self.windowed is not None:
            w = self.windowed
            out.append(
                f"windowed replay dt = {w.timestep * 1e3:g} ms, restarted from the plan every "
                f"{w.window:g} s: max end-of-window defect {w.window_defect:.3g}"
            )
        if self.replay_servo is not None:
            s = self.replay_servo
            out.append(
                f"servo replay dt = {s.timestep * 1e3:g} ms (ctrl from the planned state, as a "
                f"robot is commanded): max |q_sim − q_plan| {s.error:.3g}"
            )
        for r in (self.replay, self.replay_half) if self.replay.solref else ():
            out.append(
                f"replay dt = {r.timestep * 1e3:g} ms: loop residual max {r.loop_residual:.3g} "
                f"with equality solref ({r.solref[0]:g}, {r.solref[1]:g}), solimp "
                f"({', '.join(f'{v:g}' for v in LOOP_SOLIMP)})"
            )
        runs = [self.replay, self.replay_half, self.windowed, self.replay_servo]
        for r in runs:
            for c in r.clamps if r is not None else ():
                out.append(f"clamped: {c.line()}")
        out += [f"clamped: {c.line()}" for c in self.plan_clamps]
        inverse = (
            "equations of motion with MuJoCo's equality Jacobian: max relative residual"
            if self.replay.solref
            else "mj_inverse vs planned torques: max relative error"
        )
        out += [
            f"{inverse} {self.inverse_rel_error:.3g}",
            f"J: optimiser {self.cost:.10g}, MuJoCo on a 10x finer quadrature "
            f"{self.cost_mujoco:.10g}, relative difference {self.cost_rel_diff:.3g}",
        ]
        return out + [self.verdict_line()]

    def verdict_line(self) -> str:
        """``verdict: PASS (…)`` with every criterion, or ``verdict: FAIL (…)`` with the
        failing ones, value and threshold; says whether the replay or the windowed replay
        decided."""
        shown = self.criteria if self.verdict == "pass" else [
            c for c in self.criteria if not c.passed
        ]  # fmt: skip
        body = "; ".join(c.text() for c in shown)
        why = ""
        if self.decided_by == "windowed":  # say why the full replay did not decide
            why = f"replay error {self.replay.error:.3g} > {self.replay_threshold:.0e}, "
        return f"verdict: {self.verdict.upper()} ({why}decided by {self.decided_by}: {body})"

    def to_json(self) -> dict[str, Any]:
        """One JSON-safe object, schema :data:`JSON_SCHEMA` (non-finite numbers → null)."""
        w = self.windowed
        return {
            "schema": JSON_SCHEMA,
            "problem": self.problem,
            "verdict": self.verdict,
            "decided_by": self.decided_by,
            "criteria": [
                {
                    "name": c.name,
                    "value": _json_number(c.value),
                    "threshold": _json_number(c.threshold),
                    "passed": c.passed,
                }
                for c in self.criteria
            ],  # fmt: skip
            "replay_error": _json_number(self.replay.error),
            "replay_error_half": _json_number(self.replay_half.error),
            "replay_error_per_joint": dict(
                zip(self.replay_joint_names, map(float, self.replay.max_error), strict=True)
            ),
            "replay_order": _json_number(self.order),
            "inverse_dynamics_error": _json_number(self.inverse_rel_error),
            "cost": _json_number(self.cost),
            "cost_mujoco": _json_number(self.cost_mujoco),
            "cost_relative_difference": _json_number(self.cost_rel_diff),
            "clamped": bool(self.clamps),
            "clamps": [
                {
                    "actuator": c.actuator,
                    "kind": c.kind,
                    "where": c.where,
                    "first_time": c.first_time,
                    "worst_excess": c.worst_excess,
                    "range": [_json_number(v) for v in c.range],
                }
                for c in self.clamps
            ],  # fmt: skip
            "loop_residual": _json_number(self.replay.loop_residual),
            "windowed_defect": None if w is None else _json_number(w.window_defect),
            "window": None if w is None else w.window,
            "servo_replay_error": None
            if self.replay_servo is None
            else _json_number(self.replay_servo.error),
            "torque_hold": self.replay.torque_hold,
            "timestep": self.replay.timestep,
            "notes": list(self.notes),
        }


# -- the replay model ---------------------------------------------------------------------


def _ignore(obj) -> tuple[str, ...]:
    return tuple(getattr(getattr(obj, "problem", None), "ignore", ()) or ())


def _holds(obj) -> dict[str, float]:
    """Held joint -> value in SI units: the builder's ``obj.hold``, else the problem's
    ``hold`` table converted from file units (degrees for hinges)."""
    held = getattr(obj, "hold", None)
    if held is not None:
        return {k: float(v) for k, v in held.items()}
    table = dict(getattr(getattr(obj, "problem", None), "hold", {}) or {})
    out = {}
    for name, value in table.items():
        names = tuple(obj.model.joint_names)
        hinge = name in names and obj.model.joint_types[names.index(name)] == "hinge"
        out[name] = math.radians(float(value)) if hinge else float(value)
    return out


def _source(obj) -> str:
    """The model's file, or its MJCF text when it was loaded from a string."""
    src = obj.model.source or obj.model.xml
    if src is None:
        raise ProblemError(
            f"model {obj.model.name!r} has neither a source file nor MJCF text; expected a "
            "model loaded by models.load_mjcf"
        )
    return src


def _is_xml(src: str) -> bool:
    return src.lstrip().startswith("<")


def _compile(obj) -> mujoco.MjModel:
    """MuJoCo's model of the problem: the loader's own compile (``compile_source``) when
    available, with a one-joint equality per held joint added through MjSpec."""
    src = _source(obj)
    holds = _holds(obj)
    if holds:
        spec = mujoco.MjSpec.from_string(src) if _is_xml(src) else mujoco.MjSpec.from_file(src)
        base = spec.compile()
        for name, value in holds.items():
            j = mujoco.mj_name2id(base, mujoco.mjtObj.mjOBJ_JOINT, name)
            if j < 0:
                raise ProblemError(
                    f"hold: no joint named {name!r} in {src if not _is_xml(src) else 'MJCF'}"
                    f"; expected one of {list(obj.model.joint_names)}"
                )
            qpos0 = float(base.qpos0[base.jnt_qposadr[j]])
            e = spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=name, name=f"hold_{name}")
            data = np.zeros(len(e.data))
            data[0] = float(value) - qpos0  # MuJoCo: q1 = qpos0 + polycoef[0] without joint2
            e.data = data
        return spec.compile()
    from models import mjcf

    compile_source = getattr(mjcf, "compile_source", None)
    if compile_source is not None:
        return compile_source(src, ignore=_ignore(obj))
    return (
        mujoco.MjModel.from_xml_string(src) if _is_xml(src) else mujoco.MjModel.from_xml_path(src)
    )


def _mujoco_model(obj, timestep: float) -> tuple[mujoco.MjModel, tuple[str, ...]]:
    """The replay model (RK4, contacts off, stiff equalities) and the report's notes on what
    it changes on purpose."""
    m = _compile(obj)
    m.opt.timestep = timestep
    m.opt.integrator = int(mujoco.mjtIntegrator.mjINT_RK4)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    notes = []
    if "frictionloss" in _ignore(obj):
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS)
        notes.append("frictionloss disabled in the replay (the problem ignores it)")
    for name, value in _holds(obj).items():
        notes.append(f"joint {name!r} held at {value:g} by a stiff joint equality in the replay")
    if m.neq:  # stiff equalities: time constant 2 dt, critical damping, impedance ≈ 1
        m.eq_solref[:] = (2 * timestep, 1.0)
        m.eq_solimp[:] = LOOP_SOLIMP
    return m, tuple(notes)


def _constrained(m: mujoco.MjModel) -> bool:
    return bool(m.neq and np.any(m.eq_active0))


@dataclass(frozen=True)
class _Law:
    """MuJoCo's actuator force law f = gain·ctrl + b0 + b1·L + b2·L̇, per actuator (na,)."""

    names: tuple[str, ...]
    gain: np.ndarray
    bias: np.ndarray  # (na, 3)
    ctrl_limited: np.ndarray
    ctrl_range: np.ndarray  # (na, 2)
    force_limited: np.ndarray
    force_range: np.ndarray  # (na, 2)

    @property
    def na(self) -> int:
        return len(self.names)

    @property
    def has_bias(self) -> bool:
        return bool(np.any(self.bias != 0))

    def ctrl(self, u, L, Ld):
        """(…, na) ctrl giving force u at actuator lengths L and velocities L̇."""
        b = self.bias
        return (u - b[:, 0] - b[:, 1] * L - b[:, 2] * Ld) / self.gain

    def force(self, ctrl, L, Ld):
        """The force MuJoCo applies (ctrl clamped where ctrllimited, before forcerange)."""
        c = np.where(self.ctrl_limited, np.clip(ctrl, *self.ctrl_range.T), ctrl)
        b = self.bias
        return self.gain * c + b[:, 0] + b[:, 1] * L + b[:, 2] * Ld


def _law(obj, m: mujoco.MjModel) -> _Law:
    """The actuators' force law from MuJoCo's compiled model; refuses what it cannot invert."""
    na = len(obj.model.actuators)
    if m.nu != na:
        raise ProblemError(
            f"model {obj.model.name!r}: MuJoCo compiled {m.nu} actuators, the plan has {na}; "
            "expected the same actuators"
        )
    names = tuple(
        mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"#{i}" for i in range(m.nu)
    )
    for i in range(m.nu):
        if (
            int(m.actuator_dyntype[i]) != int(mujoco.mjtDyn.mjDYN_NONE)
            or int(m.actuator_gaintype[i]) != int(mujoco.mjtGain.mjGAIN_FIXED)
            or int(m.actuator_biastype[i]) not in _AFFINE
            or m.actuator_gainprm[i, 0] == 0
        ):
            raise ProblemError(
                f"actuator {names[i]!r}: the replay inverts f = gain·ctrl + affine bias; "
                "expected no activation dynamics, a fixed non-zero gain and an affine or no bias"
            )
    bias = m.actuator_biasprm[:, :3].copy()
    bias[m.actuator_biastype == int(mujoco.mjtBias.mjBIAS_NONE)] = 0.0
    return _Law(
        names, m.actuator_gainprm[:, 0].copy(), bias,
        m.actuator_ctrllimited.astype(bool), m.actuator_ctrlrange.copy(),
        m.actuator_forcelimited.astype(bool), m.actuator_forcerange.copy(),
    )  # fmt: skip


class _ClampLog:
    """First time and worst excess of every actuator outside its ctrl or force range."""

    def __init__(self, law: _Law, where: str):
        self.law, self.where = law, where
        self.first = {"ctrl": np.full(law.na, np.nan), "force": np.full(law.na, np.nan)}
        self.worst = {"ctrl": np.zeros(law.na), "force": np.zeros(law.na)}

    def check(self, time: float, ctrl, force) -> None:
        law = self.law
        for kind, v, lim, rng in (
            ("ctrl", ctrl, law.ctrl_limited, law.ctrl_range),
            ("force", force, law.force_limited, law.force_range),
        ):
            excess = np.where(lim, np.maximum(rng[:, 0] - v, v - rng[:, 1]), 0.0)
            out = excess > 0
            if out.any():
                new = out & np.isnan(self.first[kind])
                self.first[kind][new] = time
                self.worst[kind] = np.maximum(self.worst[kind], np.where(out, excess, 0.0))

    def records(self) -> tuple[Clamp, ...]:
        out = []
        for kind in ("ctrl", "force"):
            rng = self.law.ctrl_range if kind == "ctrl" else self.law.force_range
            for i in np.flatnonzero(~np.isnan(self.first[kind])):
                out.append(Clamp(self.law.names[i], kind, float(self.first[kind][i]),
                                 float(self.worst[kind][i]), (float(rng[i, 0]), float(rng[i, 1])),
                                 self.where))  # fmt: skip
        return tuple(out)


def _external(obj) -> np.ndarray:
    """(n,) the problem's constant external joint torques (zeros if none)."""
    ext = getattr(obj.stage, "tau_ext", None)
    return np.zeros(obj.model.n) if ext is None else np.asarray(ext, dtype=float)


def _lengths(m, q, qd) -> tuple[np.ndarray, np.ndarray]:
    """Actuator lengths L and velocities L̇ (T, na) at the states q, q̇ (T, n), by MuJoCo."""
    d = mujoco.MjData(m)
    L, Ld = np.empty((len(q), m.nu)), np.empty((len(q), m.nu))
    for s in range(len(q)):
        d.qpos[:], d.qvel[:] = q[s], qd[s]
        mujoco.mj_fwdPosition(m, d)
        mujoco.mj_fwdVelocity(m, d)
        L[s], Ld[s] = d.actuator_length, d.actuator_velocity
    return L, Ld


def _equality_residual(m, q_sim) -> float:
    """max over the states (K, n) of ‖efc_pos‖ of the equality rows (m and rad).

    MuJoCo's own violation measure of every active equality (loops, couplings, holds).  For
    connect loops it equals ``LoopClosure.residual`` (closed_chain: 7.7e-8 both, at 2 ms);
    a weld's rotational rows are MuJoCo's, not the loop code's, so the rower reads 1.5e-5
    here against 3.1e-5 from ``obj.loop.residual``.
    """
    d = mujoco.MjData(m)
    worst = 0.0
    for q in q_sim:
        d.qpos[:] = q
        mujoco.mj_fwdPosition(m, d)
        rows = d.efc_type == _EQ
        worst = max(worst, float(np.linalg.norm(d.efc_pos[rows])))
    return worst


def replay(
    obj,
    x,
    timestep: float = DEFAULT_TIMESTEP,
    torque_hold: str | None = None,
    *,
    mode: str = "torque",
    window: float | None = None,
    torque_time: str | None = None,
    trace: list | None = None,
) -> Replay:
    """MuJoCo rollout of the plan x (module docstring).

    Args:
        obj: the problem's objective (``models.problem.build``).
        x: (N,) free control points of the plan.
        timestep: dt, s; must divide t_f.
        torque_hold: "stage" (default): u set at every RK4 stage's own time through
            MuJoCo's control callback (measured at 2 ms on the Newton optima: two_link
            9.7e-7 rad, closed_chain 2.8e-5, rower 1.4e-3); "midpoint": a controller that
            holds its command over each step, u(t_k + dt/2) (second order; 4.1e-4, 2.8e-3,
            1.04e-2); "start": holds u(t_k) (first order, a control).
        mode: "torque" (ctrl from the simulated state: the plan's force exactly) or "servo"
            (ctrl from the planned state, as a robot would be commanded).
        window: s; restart from the planned q, q̇ every ``window`` s (rounded to whole
            steps), or None for one open-loop rollout.
        torque_time: the former name of ``torque_hold`` (accepted alias).
        trace: if a list, every control set is appended as (time, qpos, qvel, ctrl, u), for
            tests.
    """
    if torque_hold is not None and torque_time is not None and torque_hold != torque_time:
        raise ProblemError(f"torque_hold {torque_hold!r} and torque_time {torque_time!r} differ")
    hold = torque_hold or torque_time or "stage"
    if hold not in TORQUE_HOLDS:
        raise ProblemError(f"torque_hold: got {hold!r}, expected one of {TORQUE_HOLDS}")
    if mode not in ("torque", "servo"):
        raise ProblemError(f"mode: got {mode!r}, expected 'torque' or 'servo'")
    if window is not None and not window > 0:
        raise ProblemError(f"window: got {window!r}, expected a time > 0 s")
    m, _ = _mujoco_model(obj, timestep)
    constrained = _constrained(m)
    steps = int(round(obj.spline.t_f / timestep))
    if steps < 1 or not math.isclose(steps * timestep, obj.spline.t_f, rel_tol=1e-9):
        raise ProblemError(f"timestep {timestep} does not divide t_f = {obj.spline.t_f}")
    t = np.arange(steps + 1) * timestep
    q_plan, qd_plan, _ = obj.joint_states(x, t)
    if q_plan.shape[1] != m.nq or m.nq != m.nv:
        raise ProblemError(
            f"model {obj.model.name!r}: the plan has {q_plan.shape[1]} joints, MuJoCo "
            f"{m.nq} qpos and {m.nv} dofs; expected hinge and slide joints only"
        )
    # the times u is read at, on the half-step grid: every point for "stage" (t_k, t_k + dt/2,
    # t_k + dt), else one per step (t_k or t_k + dt/2), so u[k] is step k's
    offset = {"start": 0, "midpoint": 1}.get(hold)
    half = np.arange(2 * steps + 1) * (timestep / 2)
    times = half if offset is None else half[offset : 2 * steps : 2]
    u = np.asarray(obj.torques(x, times))
    law = _law(obj, m)
    width = law.na or obj.model.n
    if u.shape[1] != width:
        raise ProblemError(
            f"the plan's outputs have {u.shape[1]} columns, expected {width} (the actuator "
            "forces in obj.model.actuators order, or joint torques without actuators)"
        )
    ctrl_plan = None
    if law.na and mode == "servo":  # ctrl from the planned state at the same times
        L, Ld = _lengths(m, *obj.joint_states(x, times)[:2])
        ctrl_plan = law.ctrl(u, L, Ld)
    ext = _external(obj)
    where = "windowed replay" if window else ("servo replay" if mode == "servo" else "replay")
    log = _ClampLog(law, where)
    d = mujoco.MjData(m)

    def apply(d, i):
        d.qfrc_applied[:] = ext
        if not law.na:  # no actuators: every joint takes u as an applied torque
            d.qfrc_applied[:] += u[i]
            return
        if offset is not None and law.has_bias:  # held command: L, L̇ of this step's start
            mujoco.mj_fwdPosition(m, d)
            mujoco.mj_fwdVelocity(m, d)
        L, Ld = d.actuator_length, d.actuator_velocity
        d.ctrl[:] = law.ctrl(u[i], L, Ld) if ctrl_plan is None else ctrl_plan[i]
        log.check(d.time, d.ctrl, law.force(d.ctrl, L, Ld))
        if trace is not None:
            trace.append((d.time, d.qpos.copy(), d.qvel.copy(), d.ctrl.copy(), u[i].copy()))

    wsteps = None if window is None else max(1, int(round(window / timestep)))
    defects = []
    d.qpos[:] = q_plan[0]
    d.qvel[:] = 0.0  # at rest (the clamped spline starts at rest)
    d.time = 0.0
    q_sim = np.empty_like(q_plan)
    q_sim[0] = d.qpos
    if offset is None:
        # MuJoCo calls the control callback in each RK4 stage with d.time at the stage's
        # time (t_k, t_k + dt/2 twice, t_k + dt; checked in tests/test_validate.py), after
        # the position and velocity stages (so actuator_length/velocity are the stage's).
        # The callback is process-global: set for this rollout only, then restored.
        def control(_m, d):
            apply(d, int(round(d.time / (timestep / 2))))

        previous = mujoco.get_mjcb_control()
        mujoco.set_mjcb_control(control)
    try:
        for k in range(steps):
            if wsteps is not None and k > 0 and k % wsteps == 0:
                defects.append(float(np.abs(q_sim[k] - q_plan[k]).max()))
                d.qpos[:], d.qvel[:], d.time = q_plan[k], qd_plan[k], t[k]
            if offset is not None:
                apply(d, k)
            mujoco.mj_step(m, d)
            q_sim[k + 1] = d.qpos
    finally:
        if offset is None:
            mujoco.set_mjcb_control(previous)
    if wsteps is not None:
        defects.append(float(np.abs(q_sim[-1] - q_plan[-1]).max()))
    err = np.abs(q_sim - q_plan).max(axis=0)
    loop_res = _equality_residual(m, q_sim) if constrained else None
    solref = (2 * timestep, 1.0) if constrained else None
    clamps = log.records()
    return Replay(
        timestep, t, q_sim, q_plan, err, bool(clamps), loop_res, solref, hold, mode, clamps,
        window, None if wsteps is None else np.array(defects),
    )  # fmt: skip


# -- inverse dynamics and cost --------------------------------------------------------------


def _dense_model(obj):
    m, _ = _mujoco_model(obj, DEFAULT_TIMESTEP)
    m.opt.jacobian = int(mujoco.mjtJacobian.mjJAC_DENSE)
    return m, mujoco.MjData(m)


def _equality_terms(m, d, q, qd, qdd):
    """At one state: MuJoCo's dense equality Jacobian J (rows, nv), B (nu, nv) =
    actuator_moment (gear included; the identity without actuators), and
    M q̈ + bias + armature·q̈ (mj_rne leaves armature out) and qfrc_passive (nv,)."""
    d.qpos[:], d.qvel[:] = q, qd
    d.ctrl[:] = 0.0
    mujoco.mj_forward(m, d)
    rows = d.efc_type == _EQ
    J = d.efc_J.reshape(d.nefc, m.nv)[rows].copy()
    if m.nu:
        B = np.zeros((m.nu, m.nv))
        mujoco.mju_sparse2dense(B, d.actuator_moment, d.moment_rownnz, d.moment_rowadr,
                                d.moment_colind)  # fmt: skip
    else:
        B = np.eye(m.nv)
    rne = np.zeros(m.nv)
    d.qacc[:] = qdd
    mujoco.mj_rne(m, d, 1, rne)
    return J, B, rne + m.dof_armature * qdd, d.qfrc_passive.copy()


def _residual(obj, x) -> float:
    """max over nodes of the least-squares residual of Bᵀu + τ_ext + Jᵀλ = M q̈ + bias +
    armature·q̈ − passive, relative to max(‖M q̈ + bias + armature·q̈‖, 1)."""
    m, d = _dense_model(obj)
    q, qd, qdd = obj.joint_states(x, obj.quad.t)
    u = obj.torques(x, obj.quad.t)
    ext = _external(obj)
    worst = 0.0
    for s in range(q.shape[0]):
        J, B, rne, passive = _equality_terms(m, d, q[s], qd[s], qdd[s])
        rhs = rne - passive - ext - B.T @ u[s]
        if J.shape[0]:
            lam, *_ = np.linalg.lstsq(J.T, rhs, rcond=None)
            rhs = rhs - J.T @ lam
        worst = max(worst, float(np.linalg.norm(rhs) / max(np.linalg.norm(rne), 1)))
    return worst


def inverse_dynamics_error(obj, x) -> float:
    """Trees: max over quadrature nodes of ‖qfrc_inverse − (Bᵀu + τ_ext)‖ / ‖qfrc_inverse‖
    (mj_inverse: armature, damping and springs included).  Constrained models: the
    equations-of-motion residual of the module docstring."""
    m, d = _dense_model(obj)
    if _constrained(m):
        return _residual(obj, x)
    q, qd, qdd = obj.joint_states(x, obj.quad.t)
    u = obj.torques(x, obj.quad.t)
    ext = _external(obj)
    worst = 0.0
    for s in range(q.shape[0]):
        _, B, _, _ = _equality_terms(m, d, q[s], qd[s], qdd[s])
        d.qpos[:], d.qvel[:], d.qacc[:] = q[s], qd[s], qdd[s]
        mujoco.mj_inverse(m, d)
        ref = d.qfrc_inverse
        planned = B.T @ u[s] + ext
        worst = max(worst, float(np.linalg.norm(ref - planned) / max(np.linalg.norm(ref), 1e-12)))
    return worst


def mujoco_cost(obj, x, refine: int = 10) -> float:
    """J = ∫ ℓ(u) dt with u from MuJoCo's terms alone, on ``refine``× the problem's nodes.

    u at each node is the W-minimum-norm solution of Nᵀ Bᵀ u = Nᵀ (M q̈ + bias +
    armature·q̈ − passive − τ_ext), N = null(J_eq) (the constraint forces drop out; N = I
    without equalities), B = actuator_moment (the identity without actuators); a closed
    chain's soft-range outputs are appended from the same poses.  The terminal penalty Φ,
    if any, is not part of this integral: compare with it removed.
    """
    # each knot span cut into ``refine`` panels with the problem's Gauss–Legendre rule
    xg, wg = np.polynomial.legendre.leggauss(obj.quad.points_per_span)
    edges = np.concatenate(
        [np.linspace(a, b, refine + 1)[:-1] for a, b in obj.spline.spans] + [[obj.spline.t_f]]
    )
    half, mid = np.diff(edges)[:, None] / 2, (edges[1:] + edges[:-1])[:, None] / 2
    nodes, weights = (mid + half * xg).ravel(), (half * wg).ravel()
    ext = _external(obj)
    m, d = _dense_model(obj)
    q, qd, qdd = obj.joint_states(x, nodes)
    nu = m.nu or m.nv
    winv = 1.0 / np.asarray(obj.cost.weights[:nu], dtype=float)
    ranged = getattr(obj.stage, "ranged", None)
    total = 0.0
    for s in range(q.shape[0]):
        J, B, rne, passive = _equality_terms(m, d, q[s], qd[s], qdd[s])
        rhs = rne - passive - ext
        if J.shape[0]:
            _, sv, Vt = np.linalg.svd(J)
            rank = int(np.sum(sv > 1e-9 * max(1.0, sv.max(initial=0.0))))
            N = Vt[rank:].T
            A, b = N.T @ B.T, N.T @ rhs  # (dof, nu), (dof,)
        else:
            A, b = B.T, rhs
        u = winv * (A.T @ np.linalg.solve((A * winv) @ A.T, b))
        if ranged is not None and len(ranged):  # the soft ranges' outputs, same poses
            u = np.concatenate([u, q[s, ranged] - obj.stage.range_mid])
        total += weights[s] * float(obj.cost.value(u[None])[0])
    return total


def plan_limits(obj, x) -> tuple[Clamp, ...]:
    """The plan's own limit violations at the quadrature nodes, one :class:`Clamp` per
    actuator and kind (where = "plan"): planned forces u outside forcerange (forcelimited)
    and the ctrl that gives them at the planned state, (u − bias(q, q̇))/gain, outside
    ctrlrange (ctrllimited).  Empty for a model without actuators or a plan within range.
    ``solve`` can call it to warn before any replay."""
    m, _ = _mujoco_model(obj, DEFAULT_TIMESTEP)
    law = _law(obj, m)
    if not law.na:
        return ()
    t = obj.quad.t
    q, qd, _ = obj.joint_states(x, t)
    u = np.asarray(obj.torques(x, t))
    L, Ld = _lengths(m, q, qd)
    ctrl = law.ctrl(u, L, Ld)
    log = _ClampLog(law, "plan")
    for s in range(len(t)):
        log.check(float(t[s]), ctrl[s], u[s])
    return log.records()


# -- verdict ----------------------------------------------------------------------------------


def check_thresholds(thresholds: dict[str, float] | None) -> dict[str, float]:
    """:data:`THRESHOLDS` updated with ``thresholds``; ProblemError on an unknown name or a
    value that is not a number ≥ 0."""
    out = dict(THRESHOLDS)
    for name, value in (thresholds or {}).items():
        if name not in THRESHOLDS:
            raise ProblemError(
                f"threshold {name!r}: unknown; expected one of {', '.join(THRESHOLDS)}"
            )
        try:
            v = float(value)
        except (TypeError, ValueError):
            v = math.nan
        if not v >= 0:
            raise ProblemError(f"threshold {name!r}: got {value!r}, expected a number >= 0")
        out[name] = v
    return out


def _criteria(v: dict, th: dict[str, float]) -> tuple[list[Criterion], str]:
    def crit(name, value):
        return Criterion(name, float(value), th[name], bool(value <= th[name]))

    out = [
        crit("inverse_dynamics", v["inverse"]),
        crit("cost_relative_difference", v["cost"]),
    ]
    replay_c = crit("replay_error", v["replay"])
    decided = "replay"
    if not replay_c.passed and v["windowed"] is not None:
        # an open-loop replay that drifts is judged by the windowed defect instead
        out.append(crit("windowed_defect", v["windowed"]))
        decided = "windowed"
    else:
        out.append(replay_c)
    if v["loop"] is not None:
        out.append(crit("loop_residual", v["loop"]))
    out.append(crit("clamped", v["clamps"]))
    return out, decided


def validate(
    obj,
    x,
    timestep: float = DEFAULT_TIMESTEP,
    *,
    torque_hold: str = "stage",
    window: float = DEFAULT_WINDOW,
    thresholds: dict[str, float] | None = None,
) -> Validation:
    """Run the checks of the module docstring on the plan x and give a verdict.

    Args:
        obj: the problem's objective; x: (N,) its free control points.
        timestep: the default step dt, s (the replay also runs at dt/2).
        torque_hold: "stage" (default), "midpoint" or "start" (:func:`replay`).
        window: s between restarts of the windowed replay.
        thresholds: overrides of :data:`THRESHOLDS`, by name.
    """
    th = check_thresholds(thresholds)
    if not timestep > 0:
        raise ProblemError(f"timestep: got {timestep!r}, expected a positive time in s")
    r1 = replay(obj, x, timestep, torque_hold)
    r2 = replay(obj, x, timestep / 2, torque_hold)
    rw = replay(obj, x, timestep, torque_hold, window=window)
    e1, e2 = r1.error, r2.error
    order = math.log2(e1 / e2) if e2 > 0 and e1 > 0 else math.inf
    m, notes = _mujoco_model(obj, timestep)
    servo = None
    if _law(obj, m).has_bias:
        servo = replay(obj, x, timestep, torque_hold, mode="servo")
    J = obj.fun(x) - obj.terminal_penalty(x)[0]  # the integral only: Φ is not a torque
    Jm = mujoco_cost(obj, x)
    inverse = inverse_dynamics_error(obj, x)
    limits = plan_limits(obj, x)
    rel = abs(Jm - J) / abs(J) if J != 0 else abs(Jm)
    figures = {
        "inverse": inverse, "cost": rel, "replay": e1, "windowed": rw.window_defect,
        "loop": r1.loop_residual, "clamps": len(r1.clamps) + len(limits),
    }  # fmt: skip
    criteria, decided = _criteria(figures, th)
    return Validation(
        r1, r2, order, inverse, J, Jm, rel,
        replay_joint_names=tuple(obj.model.joint_names), windowed=rw, replay_servo=servo,
        plan_clamps=limits, criteria=criteria,
        verdict="pass" if all(c.passed for c in criteria) else "fail", decided_by=decided,
        notes=notes, problem=getattr(getattr(obj, "problem", None), "name", ""),
        replay_threshold=th["replay_error"],
    )  # fmt: skip
