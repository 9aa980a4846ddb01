"""MuJoCo validation of an optimised motion: replay, inverse dynamics, J, and a verdict.

Checks of a plan (the spline solution x of a problem) against MuJoCo, on the problem's own
model as MuJoCo compiles it (``lienewton.models.mjcf.compile_source`` when the loader provides it),
with contacts off, RK4, and every joint's q, q̇, q̈ from ``obj.joint_states`` and the
planned outputs u from ``obj.torques``.  u are the actuator forces f in
``BuiltProblem.model.actuators`` order (the joints receive τ = Bᵀf, B = ``actuator_moment``, gear
included); a model without actuators takes u as joint torques through ``qfrc_applied``.

1. **Open-loop replay** (:func:`lienewton.harness.validation.rollout.replay`). u drives MuJoCo's
   forward simulation from q_plan(0) at rest, with u set at every RK4 stage's own time by
   default (``torque_hold``); it runs at dt and dt/2 and reports the observed order
   log₂(e(dt)/e(dt/2)).  When some actuator has a bias (position, velocity, general servos)
   a *servo replay* also runs, with ctrl from the planned state, reported beside; the
   windowed replay restarts from the plan every ``window`` s (:data:`DEFAULT_WINDOW`).
   Clamping is never silent, and :func:`plan_limits` does the same for the planned forces
   and the planned ctrl at the quadrature nodes.  The replay model, with stiff equality
   constraints for loops, couplings and holds, is :mod:`lienewton.harness.validation.replay_model`.
2. **Inverse dynamics.** Trees: at every quadrature node ``mj_inverse``'s ``qfrc_inverse``
   (armature, damping and springs included) equals Bᵀu + τ_ext.  Models with equality
   rows: Bᵀu + τ_ext + Jᵀλ = M q̈ + bias + armature·q̈ − passive must hold for some λ (J
   MuJoCo's dense equality Jacobian); the largest least-squares residual relative to
   max(‖M q̈ + bias + armature·q̈‖, 1 N·m) is reported.
3. **The cost, recomputed.** J from MuJoCo's terms alone on a Gauss–Legendre rule ten times
   finer than the problem's: at each node u is the W-minimum-norm solution of
   Nᵀ Bᵀ u = Nᵀ (M q̈ + bias + armature·q̈ − passive − τ_ext), N = null(J) (N = I for a
   tree, where this is B⁻ᵀ(…) for square B), against the optimiser's J.
4. **Tracking replay** (:mod:`lienewton.harness.validation.tracking`): the planned force as
   feedforward plus joint-space PD feedback (a time-varying LQR for an underactuated model),
   its error and the feedback's share of the force.
5. **Verdict**, in two named parts (docs/validation.md).  *Consistency*, "is the plan
   physically right?": the inverse-dynamics residual, the cost difference, the replay error
   at dt — or, when the full replay drifts beyond its threshold (a finite error), the
   windowed defect (the verdict line names which decided) —, the equality residual along the
   replay (constrained models), the largest clamp of ctrl or force beyond its range (the
   plan's and the deciding replay's) relative to the range's width, and for a constrained
   plan (:mod:`lienewton.harness.validation.constraint_checks`) its largest excess over its
   limits on a grid 10× finer than the nodes, relative to each range
   (``constraint_violation``), and each target's error by MuJoCo's kinematics on the plan
   and in the deciding replay (``target_error``).  *Trackability*, "can a controller follow
   it?": the tracking replay's error.
   Each is a :class:`Criterion` with its threshold from :data:`THRESHOLDS` (each
   overridable); the table :data:`CRITERIA` lists them, so a new one is one entry there
   and one figure in :func:`validate`.  A non-finite value (NaN, ±inf) fails its criterion.

The replay step: by default the largest step ≤ 2 ms that divides t_f and that RK4 keeps
stable for the model's smallest joint time constant
(:mod:`lienewton.harness.validation.stiffness`); an explicit ``timestep`` overrides it, and
``integrator="implicitfast"`` replays with MuJoCo's implicit-in-damping integrator instead.
A replay that blows up names the joint MuJoCo flagged and the smallest time constant.

JSON (:meth:`Validation.to_json`, schema :data:`JSON_SCHEMA`): non-finite numbers (an order
when e(dt/2) = 0, an infinite range, a failed criterion's NaN) are written as null, since
JSON has no inf or NaN.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from lienewton.harness.validation import bounds
from lienewton.harness.validation import constraint_checks as cc
from lienewton.harness.validation import stiffness as stiff
from lienewton.harness.validation import tracking as track
from lienewton.harness.validation.replay_model import (
    DEFAULT_TIMESTEP,
    LOOP_SOLIMP,
    actuator_lengths,
    dense_model,
    equality_terms,
    external_torques,
    has_equalities,
    replay_model,
)
from lienewton.harness.validation.rollout import Clamp, Replay, _ClampLog, force_law, replay
from lienewton.models.arrays import real_array
from lienewton.models.errors import ProblemError

DEFAULT_WINDOW = 0.1  # s between restarts of the windowed replay
JSON_SCHEMA = "lienewton.validate/1"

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
# the largest clamp beyond its ctrlrange or forcerange, relative to the range's width (the
# verdict's replay and the plan): 1 % passes a hard limit's small excess between the nodes
# and fails a plan that leaves its hardware (measured figures: constraint_checks' docstring)
CLAMP_THRESHOLD = cc.RELATIVE_TOLERANCE
# a constrained plan's largest excess over its limits on a grid 10x finer than the nodes,
# relative to each limit's range (the same 1 %)
CONSTRAINT_THRESHOLD = cc.RELATIVE_TOLERANCE
# m or rad: each target's pose by MuJoCo, on the plan and in the verdict's replay (as
# replay_error: the plan meets its targets to ctol = 1e-6)
TARGET_THRESHOLD = 1e-3
# rad or m, max over joints and time of the tracking replay's error; the arms of
# tests/test_tracking.py that drift 0.1–6 rad open loop are tracked to ≤ 1e-3
TRACKING_THRESHOLD = track.TRACKING_THRESHOLD
THRESHOLDS: dict[str, float] = {
    "inverse_dynamics": INVERSE_THRESHOLD,
    "cost_relative_difference": COST_THRESHOLD,
    "replay_error": REPLAY_THRESHOLD,
    "windowed_defect": WINDOW_THRESHOLD,
    "loop_residual": LOOP_THRESHOLD,
    "clamped": CLAMP_THRESHOLD,
    "constraint_violation": CONSTRAINT_THRESHOLD,
    "target_error": TARGET_THRESHOLD,
    "tracking_error": TRACKING_THRESHOLD,
}
CONSISTENCY, TRACKABILITY = "consistency", "trackability"
# The verdict's criteria, in order: (name, part).  Each reads the figure of its name from
# validate()'s figures (None: not applicable, e.g. loop_residual of a tree); replay_error
# and windowed_defect are exclusive (_criteria).  A new criterion is one entry here, one
# threshold in THRESHOLDS and one figure.
CRITERIA: tuple[tuple[str, str], ...] = (
    ("inverse_dynamics", CONSISTENCY),
    ("cost_relative_difference", CONSISTENCY),
    ("replay_error", CONSISTENCY),
    ("windowed_defect", CONSISTENCY),
    ("loop_residual", CONSISTENCY),
    ("clamped", CONSISTENCY),
    ("constraint_violation", CONSISTENCY),
    ("target_error", CONSISTENCY),
    ("tracking_error", TRACKABILITY),
)


@dataclass(frozen=True)
class Criterion:
    """One pass/fail test of the verdict: passed = value is finite and ≤ threshold.

    Attributes:
        name: a key of :data:`THRESHOLDS`.
        value: the figure (NaN or ±inf fail).
        threshold: its threshold.
        passed: the outcome.
        part: "consistency" or "trackability".
    """

    name: str
    value: float
    threshold: float
    passed: bool
    part: str = CONSISTENCY

    def text(self) -> str:
        rel = "≤" if self.passed else ">"
        th = self.threshold
        shown = f"{th:g}" if float(th).is_integer() else f"{th:.0e}"  # counts as counts
        if not math.isfinite(self.value):
            return f"{self.name.replace('_', ' ')} {self.value:g}, not a finite number"
        return f"{self.name.replace('_', ' ')} {self.value:.3g} {rel} {shown}"


def judge(name: str, value: float, threshold: float, part: str = CONSISTENCY) -> Criterion:
    """The :class:`Criterion` of one figure: passed only when it is finite and ≤ threshold."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    return Criterion(name, v, float(threshold), bool(math.isfinite(v) and v <= threshold), part)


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


def _worst(values) -> float:
    """The largest of ``values``, NaN if any is not finite (a failure: Python's
    max(worst, nan) would keep the old value), 0 for none."""
    a = np.asarray(list(values), dtype=float)
    if a.size == 0:
        return 0.0
    return float(a.max()) if np.all(np.isfinite(a)) else math.nan


def _unit(built, joint: str) -> str:
    """"m" for a slide joint, else "rad"."""
    model = built.model
    if joint in model.joint_names and model.joint_types[model.joint_index(joint)] == "slide":
        return "m"
    return "rad"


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
        tracking: the tracking replay at dt (planned force plus PD or LQR feedback), or None.
        gains: its gains, or None.
        stiffness: the model's joint time constants along the plan (with the tracking
            gains), or None.
        timestep_source: "chosen" (the largest stable step ≤ 2 ms dividing t_f) or "given".
        integrator: "rk4" or "implicitfast".
        replay_joint_units: "rad" or "m" per joint.
        step_bound: the largest RK4 step the model allows, s (SAFETY × 2.785 τ; inf if
            nothing limits it).
        constraint_check: a constrained plan's rows at the nodes and on the check grid
            (:func:`lienewton.harness.validation.constraint_checks.check_plan`), or None.
        targets: each target's errors, on the plan by MuJoCo and in the replays
            (:class:`~lienewton.harness.validation.constraint_checks.TargetCheck`).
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
    tracking: Replay | None = None
    gains: track.Gains | track.LQRGains | None = None
    stiffness: stiff.Stiffness | None = None
    timestep_source: str = "given"
    integrator: str = "rk4"
    replay_joint_units: tuple[str, ...] = ()
    step_bound: float = math.inf
    constraint_check: cc.ConstraintCheck | None = None
    targets: tuple[cc.TargetCheck, ...] = ()

    @property
    def clamps(self) -> tuple[Clamp, ...]:
        """Every clamping event the verdict weighs: the plan's, and those of the replay that
        decided (the default replay, or the windowed one when the default drifted: a drift
        moves a servo's ctrl, so its clamps are the drift's, not the plan's)."""
        run = self.windowed if self.decided_by == "windowed" and self.windowed else self.replay
        return run.clamps + self.plan_clamps

    def _worst_joint(self, r: Replay) -> str:
        """The joint of r's largest error ("" if none is finite)."""
        err = np.where(np.isfinite(r.max_error), r.max_error, -np.inf)
        if not err.size or not np.isfinite(err.max()):
            return ""
        return self.replay_joint_names[int(np.argmax(err))]

    def step_line(self) -> str:
        """How the replay step was chosen, and the integrator."""
        dt = self.replay.timestep
        integ = "RK4" if self.integrator == "rk4" else "MuJoCo's implicitfast"
        bound = self.step_bound
        if self.timestep_source == "chosen" and self.integrator == "rk4":
            why = f"RK4 needs dt ≤ {bound:.3g} s" if bound < stiff.MAX_STEP else (
                f"stable for RK4 up to {bound:.3g} s")  # fmt: skip
            how = f"chosen: the largest step ≤ {stiff.MAX_STEP * 1e3:g} ms that divides t_f; " \
                  f"{why}"  # fmt: skip
        elif self.timestep_source == "chosen":
            how = f"chosen: the largest step ≤ {stiff.MAX_STEP * 1e3:g} ms that divides t_f"
        else:
            how = "given" + (f"; RK4 needs dt ≤ {bound:.3g} s" if self.integrator == "rk4"
                             and dt > bound else "")  # fmt: skip
        return f"replay step dt = {dt * 1e3:.4g} ms ({how}), {integ}"

    def lines(self) -> list[str]:
        """Human-readable summary, one figure per line; the last line is the verdict."""
        names = self.replay_joint_names
        hold = _hold_label(self.replay.torque_hold)
        out = list(self.notes)
        if self.stiffness is not None:
            out.append(self.stiffness.line())
        out.append(self.step_line())
        for r in (self.replay, self.replay_half):
            err = ", ".join(f"{n} {e:.3g}" for n, e in zip(names, r.max_error, strict=True))
            out.append(f"replay dt = {r.timestep * 1e3:.4g} ms ({hold}): max |q_sim − q_plan| "
                       f"{err}")  # fmt: skip
        out.append(f"observed order: {self.order:.2f}")
        if self.windowed is not None:
            out.append(self.window_line())
        if self.replay_servo is not None:
            s = self.replay_servo
            out.append(
                f"servo replay dt = {s.timestep * 1e3:.4g} ms (ctrl from the planned state, as "
                f"a robot is commanded): max |q_sim − q_plan| {s.error:.3g}"
            )
        if self.tracking is not None:
            t = self.tracking
            out.append(
                f"tracking replay dt = {t.timestep * 1e3:.4g} ms (planned force plus "
                f"{self.gains.law if self.gains else 'feedback'}; gains: "
                f"{self.gains.text() if self.gains else '-'}): max "
                f"|q_sim − q_plan| {t.error:.3g} ({self._worst_joint(t) or '-'}), feedback "
                f"{_percent(t.feedback_share)} of the planned force (RMS)"
            )
        for r in (self.replay, self.replay_half) if self.replay.solref else ():
            out.append(
                f"replay dt = {r.timestep * 1e3:.4g} ms: loop residual max {r.loop_residual:.3g} "
                f"with equality solref ({r.solref[0]:g}, {r.solref[1]:g}), solimp "
                f"({', '.join(f'{v:g}' for v in LOOP_SOLIMP)})"
            )
        runs = [self.replay, self.replay_half, self.windowed, self.replay_servo, self.tracking]
        for r in runs:
            if r is not None and r.blowup is not None:
                out.append(self.blowup_line(r))
        out += self.clamp_lines()
        if self.constraint_check is not None:
            out.append(self.constraint_check.line())
        out += [f"target: {t.line()}" for t in self.targets]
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

    def window_line(self) -> str:
        """The windowed replay: the window as replayed (whole steps of dt), and the window
        asked for when rounding changed it, or that it never restarted (window ≥ t_f)."""
        w = self.windowed
        used = w.window_used if w.window_used is not None else w.window
        if not w.restarted:
            how = f"not restarted (the window {used:g} s is not shorter than t_f = {w.t[-1]:g} s)"
        else:
            how = f"restarted from the plan every {used:g} s"
        if w.window is not None and not math.isclose(used, w.window, rel_tol=1e-9):
            how += f" ({w.window_steps} steps of dt: the window {w.window:g} s, rounded)"
        return (f"windowed replay dt = {w.timestep * 1e3:.4g} ms, {how}: max end-of-window "
                f"defect {w.window_defect:.3g}")  # fmt: skip

    def clamp_lines(self) -> list[str]:
        """One ``clamped: ...`` line per actuator and kind that left its range anywhere,
        each fact once: the runs (the replay at dt and dt/2, the windowed, servo and
        tracking replays, the plan at its nodes) that give the same first time and worst
        excess (to the digits shown) share one clause, e.g. ``clamped: actuator 'elbow'
        force outside [-3, 3]: replay dt = 2 ms, replay dt = 1 ms from t = 0 s, worst
        excess 7.16 (119 % of its range); plan from t = 0.002174 s, ...``."""
        runs = [self.replay, self.replay_half, self.windowed, self.replay_servo, self.tracking]
        found: dict[tuple, list[tuple[str, Clamp]]] = {}
        for r in runs:
            for c in r.clamps if r is not None else ():
                name = _run_name(r)
                found.setdefault((c.actuator, c.kind, c.range), []).append((name, c))
        for c in self.plan_clamps:
            found.setdefault((c.actuator, c.kind, c.range), []).append(("plan", c))
        out = []
        for (actuator, kind, (lo, hi)), events in found.items():
            clauses: dict[str, list[str]] = {}  # the figures, then the runs that give them
            for name, c in events:
                figures = (f"from t = {c.first_time:.4g} s, worst excess {c.worst_excess:.3g}"
                           f" ({range_share(cc.clamp_relative_excess([c])[0])})")  # fmt: skip
                clauses.setdefault(figures, []).append(name)
            text = "; ".join(f"{', '.join(names)} {fig}" for fig, names in clauses.items())
            out.append(f"clamped: actuator {actuator!r} {kind} outside [{lo:g}, {hi:g}]: {text}")
        return out

    def blowup_line(self, r: Replay) -> str:
        """``<which> replay dt = … blew up at t = … (MuJoCo's QACC warning at joint 'j'):
        …`` with the joint's and the model's smallest time constant."""
        b = r.blowup
        where = {"torque": "replay", "servo": "servo replay", "tracking": "tracking replay"}[
            r.mode]  # fmt: skip
        if r.window is not None:
            where = "windowed replay"
        text = f"{where} dt = {r.timestep * 1e3:.4g} ms {b.line()}"
        s = self.stiffness
        if s is not None and s.smallest is not None:
            above = r.timestep > s.rk4_step
            text += (f": the smallest joint time constant is {s.smallest.text()}; RK4 needs "
                     f"dt ≤ {s.rk4_step:.3g} s")  # fmt: skip
            if above:
                text += (", the step is above it: leave --timestep out (a stable step is "
                         "chosen) or use --integrator implicitfast")  # fmt: skip
            else:
                text += ", the step is within it"
        return text

    def verdict_line(self) -> str:
        """``verdict: PASS: consistent (…); open loop drifts …; tracked with feedback to …
        (decided by …: criteria)`` — both parts named; a PASS lists every criterion, a FAIL
        the failing ones, each with value and threshold."""
        cons = [c for c in self.criteria if c.part == CONSISTENCY]
        trk = [c for c in self.criteria if c.part == TRACKABILITY]
        parts = []
        decider = next((c for c in cons if c.name in ("replay_error", "windowed_defect")), None)
        if all(c.passed for c in cons):
            shown = "windowed" if self.decided_by == "windowed" else "replay"
            fig = f" ({shown} {decider.value:.2g})" if decider is not None else ""
            parts.append(f"consistent{fig}")
        else:
            parts.append(
                "not consistent (" + "; ".join(c.text() for c in cons if not c.passed) + ")"
            )
        if self.decided_by == "windowed":  # say why the full replay did not decide
            joint = self._worst_joint(self.replay)
            units = dict(zip(self.replay_joint_names, self.replay_joint_units, strict=False))
            unit = units.get(joint, "rad")
            parts.append(
                f"open loop drifts {self.replay.error:.3g} {unit} ({joint}; > "
                f"{self.replay_threshold:.0e})"
            )
        for c in trk:
            share = self.tracking.feedback_share if self.tracking is not None else math.nan
            if c.passed:
                parts.append(f"tracked with feedback to {c.value:.2g} (feedback "
                             f"{_percent(share)} of the force)")  # fmt: skip
            else:
                parts.append(f"not tracked ({c.text()})")
        # a PASS lists every criterion; a FAIL's parts already name the failing ones
        body = ": " + "; ".join(c.text() for c in self.criteria) if self.verdict == "pass" else ""
        return (f"verdict: {self.verdict.upper()}: {'; '.join(parts)} (decided by "
                f"{self.decided_by}{body})")  # fmt: skip

    def to_json(self) -> dict[str, Any]:
        """One JSON-safe object, schema :data:`JSON_SCHEMA` (non-finite numbers → null)."""
        return _json_safe(self._record())

    def _record(self) -> dict[str, Any]:
        w = self.windowed
        t = self.tracking
        names = self.replay_joint_names
        return {
            "schema": JSON_SCHEMA,
            "problem": self.problem,
            "verdict": self.verdict,
            "decided_by": self.decided_by,
            "verdict_line": self.verdict_line(),
            "criteria": [
                {
                    "name": c.name,
                    "part": c.part,
                    "value": _json_number(c.value),
                    "threshold": _json_number(c.threshold),
                    "passed": c.passed,
                }
                for c in self.criteria
            ],  # fmt: skip
            "replay_error": _json_number(self.replay.error),
            "replay_error_half": _json_number(self.replay_half.error),
            "replay_error_per_joint": dict(
                zip(names, map(_json_number, self.replay.max_error), strict=True)
            ),
            "replay_order": _json_number(self.order),
            "blowups": [
                {"replay": r.mode if r.window is None else "windowed", "time": r.blowup.time,
                 "joint": r.blowup.joint, "reason": r.blowup.reason}
                for r in (self.replay, self.replay_half, w, self.replay_servo, t)
                if r is not None and r.blowup is not None
            ],  # fmt: skip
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
                    "first_time": _json_number(c.first_time),
                    "worst_excess": _json_number(c.worst_excess),
                    "relative_excess": _json_number(cc.clamp_relative_excess([c])[0]),
                    "range": [_json_number(v) for v in c.range],
                }
                for c in self.clamps
            ],  # fmt: skip
            "constraints": None if self.constraint_check is None
            else self.constraint_check.to_json(),
            "targets": [tg.to_json() for tg in self.targets],
            "loop_residual": _json_number(self.replay.loop_residual),
            "windowed_defect": None if w is None else _json_number(w.window_defect),
            "window": None if w is None else w.window_used,  # as replayed: whole steps
            "window_requested": None if w is None else w.window,
            "servo_replay_error": None
            if self.replay_servo is None
            else _json_number(self.replay_servo.error),
            "tracking": None if t is None else {
                "error": _json_number(t.error),
                "error_per_joint": dict(zip(names, map(_json_number, t.max_error), strict=True)),
                "feedback_share": _json_number(t.feedback_share),
                "feedback_share_definition": "RMS(u_fb) / RMS(u_plan) over every force "
                                             "evaluation of the tracking replay",
                "timestep": t.timestep,
                "gains": None if self.gains is None else self.gains.to_json(names),
            },  # fmt: skip
            "time_constant": None if self.stiffness is None else self.stiffness.to_json(),
            "torque_hold": self.replay.torque_hold,
            "timestep": self.replay.timestep,
            "timestep_source": self.timestep_source,
            "integrator": self.integrator,
            "notes": list(self.notes),
        }


def _json_safe(value):
    """``value`` with every non-finite float, at any depth, replaced by None."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, float | np.floating):
        return _json_number(value)
    return value


def range_share(relative: float) -> str:
    """``"0.36 % of its range"``: an excess relative to its range (a clamp's over the
    range's width, :func:`~lienewton.harness.validation.constraint_checks.
    clamp_relative_excess`; a row's over :func:`~lienewton.harness.validation.
    constraint_checks.row_scale`) as a percentage, two digits below 10 %."""
    pct = 100 * relative
    return f"{pct:.2g} % of its range" if not pct >= 10 else f"{pct:.0f} % of its range"


def _run_name(r: Replay) -> str:
    """``replay dt = 2 ms``, ``replay dt = 1 ms``, ``windowed replay``, ``servo replay`` or
    ``tracking replay``: the run a clamp happened in, as the lines name it."""
    if r.window is not None:
        return "windowed replay"
    if r.mode == "torque":
        return f"replay dt = {r.timestep * 1e3:.4g} ms"
    return {"servo": "servo replay", "tracking": "tracking replay"}[r.mode]


def _percent(share: float | None) -> str:
    """A feedback share as a percentage, ``nan`` when not finite."""
    if share is None or not math.isfinite(share):
        return "nan %"
    return f"{100 * share:.2g} %"



# -- inverse dynamics and cost --------------------------------------------------------------


def _residual(built, x) -> float:
    """max over nodes of the least-squares residual of Bᵀu + τ_ext + Jᵀλ = M q̈ + bias +
    armature·q̈ − passive, relative to max(‖M q̈ + bias + armature·q̈‖, 1)."""
    obj = built.objective
    m, d = dense_model(built)
    q, qd, qdd = obj.joint_states(x, obj.quad.t)
    u = obj.torques(x, obj.quad.t)
    ext = external_torques(built)
    residuals = []
    for s in range(q.shape[0]):
        J, B, rne, passive = equality_terms(m, d, q[s], qd[s], qdd[s])
        rhs = rne - passive - ext - B.T @ u[s]
        if J.shape[0] and np.all(np.isfinite(rhs)):
            lam, *_ = np.linalg.lstsq(J.T, rhs, rcond=None)
            rhs = rhs - J.T @ lam
        residuals.append(float(np.linalg.norm(rhs) / max(np.linalg.norm(rne), 1)))
    return _worst(residuals)  # NaN if any node's residual is not finite


def inverse_dynamics_error(built, x) -> float:
    """Trees: max over quadrature nodes of ‖qfrc_inverse − (Bᵀu + τ_ext)‖ / ‖qfrc_inverse‖
    (mj_inverse: armature, damping and springs included).  Constrained models: the
    equations-of-motion residual of the module docstring."""
    if getattr(built, "underactuated", False):  # issue 24: what the actuators deliver
        from lienewton.harness.validation.passive import actuated_inverse_error

        return actuated_inverse_error(built, x)
    obj = built.objective
    m, d = dense_model(built)
    if has_equalities(m):
        return _residual(built, x)
    q, qd, qdd = obj.joint_states(x, obj.quad.t)
    u = obj.torques(x, obj.quad.t)
    ext = external_torques(built)
    errors = []
    for s in range(q.shape[0]):
        _, B, _, _ = equality_terms(m, d, q[s], qd[s], qdd[s])
        d.qpos[:], d.qvel[:], d.qacc[:] = q[s], qd[s], qdd[s]
        mujoco.mj_inverse(m, d)
        ref = d.qfrc_inverse
        planned = B.T @ u[s] + ext
        errors.append(float(np.linalg.norm(ref - planned) / max(np.linalg.norm(ref), 1e-12)))
    return _worst(errors)  # NaN if any node's error is not finite


def mujoco_cost(built, x, refine: int = 10) -> float:
    """J = ∫ ℓ(u) dt with u from MuJoCo's terms alone, on ``refine``× the problem's nodes.

    u at each node is the W-minimum-norm solution of Nᵀ Bᵀ u = Nᵀ (M q̈ + bias +
    armature·q̈ − passive − τ_ext), N = null(J_eq) (the constraint forces drop out; N = I
    without equalities), B = actuator_moment (the identity without actuators); a closed
    chain's soft-range outputs are appended from the same poses.  The terminal penalty Φ,
    if any, is not part of this integral: compare with it removed.
    """
    obj = built.objective
    # each knot span cut into ``refine`` panels with the problem's Gauss–Legendre rule
    xg, wg = np.polynomial.legendre.leggauss(obj.quad.points_per_span)
    edges = np.concatenate(
        [np.linspace(a, b, refine + 1)[:-1] for a, b in obj.spline.spans] + [[obj.spline.t_f]]
    )
    half, mid = np.diff(edges)[:, None] / 2, (edges[1:] + edges[:-1])[:, None] / 2
    nodes, weights = (mid + half * xg).ravel(), (half * wg).ravel()
    ext = external_torques(built)
    m, d = dense_model(built)
    q, qd, qdd = obj.joint_states(x, nodes)
    nu = m.nu or m.nv
    winv = 1.0 / np.asarray(obj.cost.weights[:nu], dtype=float)
    ranged = getattr(obj.stage, "ranged", None)
    total = 0.0
    for s in range(q.shape[0]):
        J, B, rne, passive = equality_terms(m, d, q[s], qd[s], qdd[s])
        rhs = rne - passive - ext
        if J.shape[0]:
            _, sv, Vt = np.linalg.svd(J)
            rank = int(np.sum(sv > 1e-9 * max(1.0, sv.max(initial=0.0))))
            N = Vt[rank:].T
            A, b = N.T @ B.T, N.T @ rhs  # (dof, nu), (dof,)
        else:
            A, b = B.T, rhs
        if A.shape[0] > A.shape[1]:  # under-actuated (issue 24): the forces' least squares,
            sw = np.sqrt(winv)  # W-minimum-norm; the passive part is not theirs to deliver
            u = sw * np.linalg.lstsq(A * sw, b, rcond=None)[0]
        else:
            u = winv * (A.T @ np.linalg.solve((A * winv) @ A.T, b))
        if ranged is not None and len(ranged):  # the soft ranges' outputs, same poses
            u = np.concatenate([u, q[s, ranged] - obj.stage.range_mid])
        total += weights[s] * float(obj.cost.value(u[None])[0])
    return total


def plan_limits(built, x) -> tuple[Clamp, ...]:
    """The plan's own limit violations at the quadrature nodes, one :class:`Clamp` per
    actuator and kind (where = "plan"): planned forces u outside forcerange (forcelimited)
    and the ctrl that gives them at the planned state, (u − bias(q, q̇))/gain, outside
    ctrlrange (ctrllimited).  Empty for a model without actuators or a plan within range.
    ``solve`` can call it to warn before any replay."""
    obj = built.objective
    m, _ = replay_model(built, DEFAULT_TIMESTEP)
    law = force_law(built, m)
    if not law.na:
        return ()
    t = obj.quad.t
    q, qd, _ = obj.joint_states(x, t)
    u = np.asarray(obj.torques(x, t))
    L, Ld = actuator_lengths(m, q, qd)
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
    if thresholds is not None and not isinstance(thresholds, Mapping):
        raise ProblemError(f"thresholds: got {type(thresholds).__name__}, expected a mapping "
                           f"of names ({', '.join(THRESHOLDS)}) to numbers >= 0, or None")
    for name, value in (thresholds or {}).items():
        if name not in THRESHOLDS:
            raise ProblemError(
                f"threshold {name!r}: unknown; expected one of {', '.join(THRESHOLDS)}"
            )
        real = isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)
        v = float(value) if real else math.nan
        if not v >= 0:
            raise ProblemError(f"threshold {name!r}: got {value!r}, expected a number >= 0")
        out[name] = v
    return out


def check_applicable(built, thresholds: dict[str, float] | None) -> None:
    """Refuse a threshold of a criterion the problem cannot have (ProblemError), before any
    solve or replay: ``target_error`` without a ``[[target]]``, ``constraint_violation``
    without node rows (limits or passive joints), ``loop_residual`` without an equality
    constraint in the replay model (a tree: no loop, coupling or hold; the replay reads its
    residual exactly when ``has_equalities``, at any step). A threshold that no criterion
    reads would otherwise be dropped without a word. The rest (``tracking_error``) are
    checked once the figures exist."""
    cons = getattr(built.objective, "constraints", None)

    def no_equality() -> bool:  # compiles the replay model: only when the threshold is set
        return not has_equalities(replay_model(built, DEFAULT_TIMESTEP)[0])

    absent = {
        "target_error": (lambda: cons is None or not cons.target_list, "no [[target]]"),
        "constraint_violation": (lambda: cons is None or not cons.node_rows,
                                 "no hard limits or passive joints at the nodes"),
        "loop_residual": (no_equality, "no loop, coupling or hold (no equality constraint "
                                       "in its replay model)"),
    }  # fmt: skip
    for name in thresholds or {}:
        if name in absent and absent[name][0]():
            raise ProblemError(f"threshold {name!r}: problem {built.problem.name!r} has "
                               f"{absent[name][1]}, so no {name} criterion; expected a "
                               "threshold of a criterion it has")  # fmt: skip


def _unused(thresholds: dict[str, float] | None, figures: dict, name: str) -> None:
    """Refuse a threshold whose criterion the run had no figure for (after the replays:
    ``loop_residual`` of a model without equality rows, ``tracking_error`` without the
    tracking replay)."""
    for key in thresholds or {}:
        if figures.get(key, 0.0) is None:
            raise ProblemError(f"threshold {key!r}: problem {name!r} has no {key} figure "
                               "(not applicable to it); expected a threshold of a criterion "
                               "it has")  # fmt: skip


def _criteria(v: dict, th: dict[str, float]) -> tuple[list[Criterion], str]:
    """The verdict's criteria (:data:`CRITERIA`) from the figures ``v`` (name -> value,
    None or absent when not applicable) and the thresholds, and which replay decided.

    The full replay decides unless it drifted, i.e. its error is finite and above its
    threshold: then the windowed defect replaces it.  A replay that blew up (non-finite
    error) fails itself, whatever the windowed replay gives.
    """
    replay = v.get("replay_error")
    drifted = replay is not None and math.isfinite(replay) and not replay <= th["replay_error"]
    decided = "windowed" if drifted and v.get("windowed_defect") is not None else "replay"
    skip = {"replay_error"} if decided == "windowed" else {"windowed_defect"}
    out = [
        judge(name, v[name], th[name], part)
        for name, part in CRITERIA
        if name not in skip and v.get(name) is not None
    ]  # fmt: skip
    return out, decided


def chosen_timestep(built, m0, x: np.ndarray, integrator: str = "rk4"):
    """The stiffness along the plan and the replay step ``validate`` chooses for it.

    Args:
        m0: the replay's model (:func:`replay_model`).  x: the free control points, (N,).
        integrator: "rk4" (the step also keeps RK4 stable) or "implicitfast".
    Returns:
        (:class:`~lienewton.harness.validation.stiffness.Stiffness` at 41 poses of the
        plan, the largest step ≤ 2 ms dividing t_f, and with RK4 ≤ its stable step).
    """
    t_f = built.objective.spline.t_f
    poses = built.objective.joint_states(x, np.linspace(0.0, t_f, 41))[0]
    stiffness = stiff.time_constants(m0, poses)  # the model's own (servos included)
    bound = stiffness.rk4_step if integrator == "rk4" else math.inf
    return stiffness, stiff.stable_timestep(t_f, bound)


def check_plan(n: int, x: Any, where: str = "validate: x") -> np.ndarray:
    """The plan x as a float (n,) array; ProblemError naming ``where`` unless x (or, for a
    solver Result, its x) is an array of n finite real numbers (ints and floats; no bool,
    no strings, no other shape: nothing is flattened or coerced)."""
    from lienewton.solvers.result import Result

    if isinstance(x, Result):
        x, where = x.x, f"{where} (a Result's x)"
    a = real_array(x, where, f"({n},) finite real numbers", ProblemError)
    if a.shape != (n,):
        raise ProblemError(f"{where}: got shape {a.shape}, expected ({n},)")
    if not np.all(np.isfinite(a)):
        raise ProblemError(f"{where}: not finite (NaN or inf at index "
                           f"{int(np.flatnonzero(~np.isfinite(a))[0])}), expected ({n},) "
                           "finite real numbers")  # fmt: skip
    return a


def validate(
    built,
    x,
    timestep: float | None = None,
    *,
    torque_hold: str = "stage",
    window: float = DEFAULT_WINDOW,
    thresholds: dict[str, float] | None = None,
    integrator: str = "rk4",
    tracking: bool = True,
) -> Validation:
    """Run the checks of the module docstring on the plan x and give a verdict.

    Args:
        built: the problem (:func:`lienewton.dynamics.build.build`); x: (N,) its free
            control points (finite real numbers, exactly that shape), or a solver
            :class:`~lienewton.solvers.Result` (its x).  Another x is ProblemError
            (:func:`check_plan`), another ``built`` TypeError; ``timestep``, ``tracking``
            and ``thresholds`` of the wrong type are ProblemError naming them.
        timestep: the default step dt, s (the replay also runs at dt/2); None: the
            largest step ≤ 2 ms that divides t_f and keeps RK4 stable for the smallest
            joint time constant along the plan, the tracking gains included
            (:func:`lienewton.harness.validation.stiffness.stable_timestep`; with
            implicitfast, 2 ms or the largest divisor of t_f below).
        torque_hold: "stage" (default), "midpoint" or "start" (:func:`replay`).
        window: s between restarts of the windowed replay: at least one step dt, else
            refused (WindowError) before any replay; rounded to whole steps.
        thresholds: overrides of :data:`THRESHOLDS`, by name.
        integrator: "rk4" (default) or "implicitfast" (MuJoCo's, damping implicit).
        tracking: run the tracking replay (the trackability criterion).
    """
    from lienewton.dynamics.build import BuiltProblem

    if not isinstance(built, BuiltProblem):
        raise TypeError(f"validate: built: got {type(built).__name__}, expected a BuiltProblem "
                        "(what lienewton.build returns)")  # fmt: skip
    x = check_plan(built.objective.n, x)
    if timestep is not None and not (
            isinstance(timestep, numbers.Real) and not isinstance(timestep, bool | np.bool_)
            and math.isfinite(timestep) and timestep > 0):  # fmt: skip
        raise ProblemError(f"timestep: got {timestep!r}, expected a finite positive time in s "
                           "or None")  # fmt: skip
    if not isinstance(tracking, bool | np.bool_):
        raise ProblemError(f"tracking: got {tracking!r}, expected True or False")
    th = check_thresholds(thresholds)
    check_applicable(built, thresholds)
    if timestep is not None:  # a window shorter than one step, refused before any work
        bounds.window_steps(window, timestep)
    obj = built.objective
    t_f = obj.spline.t_f
    m0, notes = replay_model(built, DEFAULT_TIMESTEP, integrator)
    from lienewton.harness.validation import passive as pas  # issue 24: passive joints

    notes = notes + tuple(pas.notes(built, x))
    stiffness, chosen = chosen_timestep(built, m0, x, integrator)
    source = "given" if timestep is not None else "chosen"
    if timestep is None:
        timestep = chosen
    # before the first replay: at most MAX_REPLAY_STEPS steps at dt/2 (harness/validation/bounds)
    bounds.check_replay(t_f, timestep, "timestep" if source == "given" else "chosen timestep",
                        stability=stiffness.rk4_step if integrator == "rk4" else None)
    bounds.window_steps(window, timestep, "replay step" if source == "given" else
                        "chosen replay step")  # fmt: skip
    track_step, fb, gains = timestep, None, None
    if tracking:
        fb, gains = track.feedback(built, x, m0, timestep)
        added = gains.joint_stiffness()
        if integrator == "rk4" and added is not None:
            steps = stiff.step_times(t_f, timestep)  # the gains' poses (track.feedback)
            with_gains = stiff.time_constants(m0, obj.joint_states(x, steps)[0], kp=added[0],
                                              kd=added[1]).rk4_step  # fmt: skip
            if timestep > with_gains:
                track_step = stiff.stable_timestep(t_f, with_gains)
                fb, gains = track.feedback(built, x, m0, track_step)
    r1 = replay(built, x, timestep, torque_hold, integrator=integrator)
    r2 = replay(built, x, timestep / 2, torque_hold, integrator=integrator)
    rw = replay(built, x, timestep, torque_hold, window=window, integrator=integrator)
    e1, e2 = r1.error, r2.error
    with np.errstate(all="ignore"):
        order = math.log2(e1 / e2) if e2 > 0 and e1 > 0 else math.inf
    m, _ = replay_model(built, timestep, integrator)
    servo = None
    if force_law(built, m).has_bias:
        servo = replay(built, x, timestep, torque_hold, mode="servo", integrator=integrator)
    rt = None
    if fb is not None:
        rt = replay(built, x, track_step, torque_hold, integrator=integrator, feedback=fb)
    J = obj.fun(x) - obj.terminal_penalty(x)[0]  # the integral only: Φ is not a torque
    Jm = mujoco_cost(built, x)
    inverse = inverse_dynamics_error(built, x)
    limits = plan_limits(built, x)
    rel = abs(Jm - J) / abs(J) if J != 0 else abs(Jm)
    figures = {
        "inverse_dynamics": inverse, "cost_relative_difference": rel, "replay_error": e1,
        "windowed_defect": rw.window_defect, "loop_residual": r1.loop_residual,
        "tracking_error": None if rt is None else rt.error,
    }  # fmt: skip
    decided = _criteria(figures, th)[1]
    # the constraint criteria (issue 19 §4, constraint_checks): clamps of the plan and of the
    # replay that decided, relative to their ranges; the limits on a 10x finer grid; targets
    run = rw if decided == "windowed" else r1
    figures["clamped"] = cc.clamp_relative_excess(run.clamps + limits)[0]
    check = cc.check_plan(built, x)
    figures["constraint_violation"] = None if check is None else check.relative
    targets = cc.target_checks(built, x, m, run, decided, rt)
    figures["target_error"] = _worst(t.worst() for t in targets) if targets else None
    _unused(thresholds, figures, built.problem.name)
    criteria, decided = _criteria(figures, th)
    names = tuple(built.model.joint_names)
    return Validation(
        r1, r2, order, inverse, J, Jm, rel,
        replay_joint_names=names, windowed=rw, replay_servo=servo,
        plan_clamps=limits, criteria=criteria,
        verdict="pass" if all(c.passed for c in criteria) else "fail", decided_by=decided,
        notes=notes, problem=built.problem.name,
        replay_threshold=th["replay_error"], tracking=rt, gains=gains, stiffness=stiffness,
        timestep_source=source, integrator=integrator, step_bound=stiffness.rk4_step,
        replay_joint_units=tuple(_unit(built, n) for n in names),
        constraint_check=check, targets=targets,
    )  # fmt: skip
