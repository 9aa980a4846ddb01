"""Open-loop MuJoCo replay of an optimised motion: :func:`replay` and its :class:`Replay`.

u (``obj.torques``) drives MuJoCo's forward simulation of the replay model
(:mod:`lienewton.harness.validation.replay_model`) from q_plan(0) at rest.  u are the actuator
forces f
in ``built.model.actuators`` order (the joints receive τ = Bᵀf, B = ``actuator_moment``, gear
included); a model without actuators takes u as joint torques through ``qfrc_applied``.

By default (``torque_hold="stage"``) u is set at every RK4 stage's own time (t_k,
t_k + dt/2 twice, t_k + dt) through MuJoCo's control callback, so the replay error is RK4's
own, fourth order on smooth plans.  ``torque_hold="midpoint"`` models a controller that
holds its command over each step (u(t_k + dt/2) for the whole step, second order);
``"start"`` holds u(t_k) (first order, a control).

Actuators: ctrl = (u − bias0 − bias1·L − bias2·L̇)/gain (MuJoCo's force law
f = gain·ctrl + bias0 + bias1·L + bias2·L̇, :class:`ForceLaw`), with L, L̇ = ``actuator_length``,
``actuator_velocity`` of the *simulated* state (MuJoCo computes both before it calls the
control callback), so the applied force is exactly the plan's: the *torque replay*.  The
*servo replay* (``mode="servo"``) takes ctrl from the *planned* state, as a robot would be
commanded; it is a feedback controller.  Motors: ctrl = u/gain.  Clamping is never silent:
every actuator whose ctrl leaves its ctrlrange (ctrllimited) or whose force leaves its
forcerange (forcelimited) is recorded (:class:`Clamp`, via :class:`_ClampLog`) with the
first time and the worst excess.

Constrained models: the largest equality residual ‖efc_pos‖ along the rollout is reported.

Windowed replay (``window``): every ``window`` s the rollout restarts from the planned q, q̇
of every joint; the largest end-of-window defect max|q_sim − q_plan| shows whether a plan
whose open-loop replay drifts (an open-loop unstable motion) is nevertheless consistent
with MuJoCo's dynamics.

Tracking replay (``feedback``, :class:`Feedback`; gains from
:mod:`lienewton.harness.validation.tracking`): the planned force as feedforward plus
joint-space PD feedback on the error, u = u_plan + P (K_p (q_plan − q) + K_d (q̇_plan − q̇)),
P mapping joint torques to the forces u; it shows whether a controller can follow a plan
that drifts open loop.  The feedforward is set at every RK4 stage's time as in the torque
replay; the feedback is sampled from the true state at each step's start and held over the
step, as a digital controller at 1/dt would (fed the RK4 stages' intermediate states it
would react to the integrator's own stage errors: two_link's feedback share was 1.7e-2
instead of 9.2e-7, its tracking error 1.7e-6 instead of 5.0e-8 rad, measured at 2 ms at
b546aeb; today's held feedback: share 5.2e-7, error 5.0e-8).

A rollout that blows up (MuJoCo's QACC warning, after which MuJoCo resets the state, or a
non-finite state) stops there: the rest of ``q_sim`` is NaN, so its error is NaN, and
:class:`Blowup` names the time and MuJoCo's degree of freedom.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from lienewton.harness.validation import bounds
from lienewton.harness.validation.replay_model import (
    DEFAULT_TIMESTEP,
    EQUALITY,
    actuator_lengths,
    external_torques,
    has_equalities,
    replay_model,
)
from lienewton.harness.validation.stiffness import step_times
from lienewton.models.errors import ProblemError

TORQUE_HOLDS = ("stage", "midpoint", "start")
_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)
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

    def line(self, within: bool = False) -> str:
        """One line; ``within``: the excess is inside the verdict's tolerance (a hard limit
        met at the nodes to ctol), so the actuator is said to be *at* its range."""
        span = f"[{self.range[0]:g}, {self.range[1]:g}]"
        if within:
            return (f"{self.where}: actuator {self.actuator!r} {self.kind} at its range {span} "
                    f"from t = {self.first_time:.4g} s, beyond it by at most "
                    f"{self.worst_excess:.3g}")  # fmt: skip
        return (
            f"{self.where}: actuator {self.actuator!r} {self.kind} outside {span} from "
            f"t = {self.first_time:.4g} s, worst excess {self.worst_excess:.3g}"
        )


@dataclass(frozen=True)
class Blowup:
    """Where a rollout blew up.

    Attributes:
        time: s, the end of the step that blew up.
        joint: the joint MuJoCo names (its QACC warning's degree of freedom), or the first
            joint whose state is not finite.
        dof: its degree-of-freedom index.
        reason: "MuJoCo's QACC warning" or "non-finite state".
    """

    time: float
    joint: str
    dof: int
    reason: str

    def line(self) -> str:
        return f"blew up at t = {self.time:.4g} s ({self.reason} at joint {self.joint!r})"


@dataclass(frozen=True)
class Feedback:
    """The tracking replay's feedback, one law for every tracker: the force

        u_fb = K_k [q_plan − q; q̇_plan − q̇]

    sampled at step k's start and held over the step.  The joint-space PD is the gain
    P [diag k_p, diag k_d] (:func:`pd_gains`), the time-varying LQR of an underactuated
    model its Riccati gains (:mod:`lienewton.harness.validation.tracking`).

    Attributes:
        K: (K+1, width, 2n) gains at each step's start: forces u (N·m or N; width the
            actuators, or n joint torques without actuators) per position error (rad or
            m) in its first n columns and per velocity error in its last n.
        feedforward: apply the planned force too (False: feedback alone, for tests).
    """

    K: np.ndarray
    feedforward: bool = True


def pd_gains(kp: np.ndarray, kd: np.ndarray, P: np.ndarray) -> np.ndarray:
    """K (K+1, width, 2n) of joint-space PD, u_fb = P (k_p ∘ e + k_d ∘ ė).

    Args:
        kp: (K+1, n) position gains, N·m/rad or N/m.
        kd: (K+1, n) velocity gains, N·m·s/rad or N·s/m.
        P: (width, n) joint torques -> forces u.
    """
    return np.concatenate([P[None] * kp[:, None, :], P[None] * kd[:, None, :]], axis=2)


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
        window: s between restarts as asked, or None for the open-loop replay.
        window_defects: (W,) max over joints of |q_sim − q_plan| at each window's end, or
            None.
        integrator: "rk4" or "implicitfast".
        blowup: where the rollout blew up, or None.
        feedback_share: tracking replay: RMS of the feedback force over RMS of the planned
            force at the step starts (sqrt of their energy ratio); else None.
        window_steps: the whole number of steps between restarts
            (:func:`~lienewton.harness.validation.bounds.window_steps`), or None.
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
    integrator: str = "rk4"
    blowup: Blowup | None = None
    feedback_share: float | None = None
    window_steps: int | None = None

    @property
    def window_used(self) -> float | None:
        """s between restarts as replayed (whole steps), or None for an open-loop replay."""
        return None if self.window_steps is None else self.window_steps * self.timestep

    @property
    def restarted(self) -> bool:
        """A windowed replay that restarted at least once (its window shorter than t_f)."""
        return self.window_steps is not None and self.window_steps < len(self.t) - 1

    @property
    def error(self) -> float:
        """max over joints and time of |q_sim − q_plan|."""
        return float(self.max_error.max()) if self.max_error.size else 0.0

    @property
    def window_defect(self) -> float | None:
        """The largest end-of-window defect, or None for an open-loop replay."""
        return None if self.window_defects is None else float(self.window_defects.max())



@dataclass(frozen=True)
class ForceLaw:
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


def force_law(built, m: mujoco.MjModel) -> ForceLaw:
    """The actuators' force law from MuJoCo's compiled model; refuses what it cannot invert."""
    na = len(built.model.actuators)
    if m.nu != na:
        raise ProblemError(
            f"model {built.model.name!r}: MuJoCo compiled {m.nu} actuators, the plan has {na}; "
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
    # <flag clampctrl="disable"/>: MuJoCo clamps no ctrl at all, as the plan's limits know
    clamp = not int(m.opt.disableflags) & int(mujoco.mjtDisableBit.mjDSBL_CLAMPCTRL)
    return ForceLaw(
        names, m.actuator_gainprm[:, 0].copy(), bias,
        m.actuator_ctrllimited.astype(bool) & clamp, m.actuator_ctrlrange.copy(),
        m.actuator_forcelimited.astype(bool), m.actuator_forcerange.copy(),
    )  # fmt: skip


class _ClampLog:
    """First time and worst excess of every actuator outside its ctrl or force range."""

    def __init__(self, law: ForceLaw, where: str):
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
        if not np.all(np.isfinite(q)):  # a rollout that blew up: no finite residual
            return math.nan
        d.qpos[:] = q
        mujoco.mj_fwdPosition(m, d)
        rows = d.efc_type == EQUALITY
        r = float(np.linalg.norm(d.efc_pos[rows]))
        worst = max(worst, r) if math.isfinite(r) else math.nan
        if not math.isfinite(worst):
            return math.nan
    return worst


def replay(
    built,
    x,
    timestep: float = DEFAULT_TIMESTEP,
    torque_hold: str | None = None,
    *,
    mode: str = "torque",
    window: float | None = None,
    torque_time: str | None = None,
    trace: list | None = None,
    integrator: str = "rk4",
    feedback: Feedback | None = None,
) -> Replay:
    """MuJoCo rollout of the plan x (module docstring).

    Args:
        built: the problem (:func:`lienewton.dynamics.build.build`).
        x: (N,) free control points of the plan.
        timestep: dt, s; must divide t_f.
        torque_hold: "stage" (default): u set at every RK4 stage's own time through
            MuJoCo's control callback (measured at 2 ms on the Newton optima: two_link
            9.7e-7 rad, closed_chain 2.8e-5, rower 1.4e-3); "midpoint": a controller that
            holds its command over each step, u(t_k + dt/2) (second order; 4.1e-4, 2.8e-3,
            1.04e-2); "start": holds u(t_k) (first order, a control).
        mode: "torque" (ctrl from the simulated state: the plan's force exactly) or "servo"
            (ctrl from the planned state, as a robot would be commanded).
        window: s; restart from the planned q, q̇ every ``window`` s (at least one step,
            else refused; rounded to whole steps: ``Replay.window_used``), or None for one
            open-loop rollout.
        torque_time: the former name of ``torque_hold`` (accepted alias).
        trace: if a list, every control set is appended as (time, qpos, qvel, ctrl, u), for
            tests.
        integrator: "rk4" (default) or "implicitfast" (MuJoCo calls the control callback
            once per step, at t_k, so "stage" reads u(t_k)).
        feedback: the tracking replay's feedback (PD, or an underactuated model's LQR), or
            None.
    """
    if torque_hold is not None and torque_time is not None and torque_hold != torque_time:
        raise ProblemError(f"torque_hold {torque_hold!r} and torque_time {torque_time!r} differ")
    hold = torque_hold or torque_time or "stage"
    if hold not in TORQUE_HOLDS:
        raise ProblemError(f"torque_hold: got {hold!r}, expected one of {TORQUE_HOLDS}")
    if mode not in ("torque", "servo"):
        raise ProblemError(f"mode: got {mode!r}, expected 'torque' or 'servo'")
    obj = built.objective
    m, _ = replay_model(built, timestep, integrator)
    constrained = has_equalities(m)
    steps = int(round(obj.spline.t_f / timestep))
    if steps < 1 or not math.isclose(steps * timestep, obj.spline.t_f, rel_tol=1e-9):
        raise ProblemError(f"timestep {timestep} does not divide t_f = {obj.spline.t_f}")
    # before any step: a window shorter than dt would be rounded up to one step unseen
    wsteps = None if window is None else bounds.window_steps(window, timestep)
    # k·dt may exceed t_f by a rounding (175 × 0.002 > 0.35), where the spline's basis is 0
    t = step_times(obj.spline.t_f, timestep)  # capped at t_f
    q_plan, qd_plan, _ = obj.joint_states(x, t)
    if q_plan.shape[1] != m.nq or m.nq != m.nv:
        raise ProblemError(
            f"model {built.model.name!r}: the plan has {q_plan.shape[1]} joints, MuJoCo "
            f"{m.nq} qpos and {m.nv} dofs; expected hinge and slide joints only"
        )
    # the times u is read at, on the half-step grid: every point for "stage" (t_k, t_k + dt/2,
    # t_k + dt), else one per step (t_k or t_k + dt/2), so u[k] is step k's
    offset = {"start": 0, "midpoint": 1}.get(hold)
    half = step_times(obj.spline.t_f, timestep / 2)
    times = half if offset is None else half[offset : 2 * steps : 2]
    u = np.asarray(obj.torques(x, times))
    law = force_law(built, m)
    width = law.na or built.model.n
    if u.shape[1] != width:
        raise ProblemError(
            f"the plan's outputs have {u.shape[1]} columns, expected {width} (the actuator "
            "forces in obj.model.actuators order, or joint torques without actuators)"
        )
    ctrl_plan = None
    if law.na and mode == "servo":  # ctrl from the planned state at the same times
        L, Ld = actuator_lengths(m, *obj.joint_states(x, times)[:2])
        ctrl_plan = law.ctrl(u, L, Ld)
    if feedback is not None:  # the planned state at the step starts
        q_ref, qd_ref = q_plan, qd_plan
        if feedback.K.shape != (steps + 1, width, 2 * m.nv):
            raise ProblemError(f"feedback gains of shape {feedback.K.shape}, expected "
                               f"{(steps + 1, width, 2 * m.nv)} (one per step of "
                               f"dt = {timestep} s)")  # fmt: skip
    held_fb = [None]  # the feedback of the current step, set at its start
    energy = [0.0, 0.0]  # Σ‖u_fb‖², Σ‖u_plan(t_k)‖² over the steps
    ext = external_torques(built)
    where = "windowed replay" if window else ("servo replay" if mode == "servo" else "replay")
    if feedback is not None:
        where = "tracking replay"
    log = _ClampLog(law, where)
    d = mujoco.MjData(m)

    def sample(d, k):
        """A tracking replay's feedback at step k's start, held over the step: a digital
        controller sampling the true state at 1/dt (the RK4 stages' intermediate states are
        the integrator's, not the robot's)."""
        if feedback is None:
            return
        e, ed = q_ref[k] - d.qpos, qd_ref[k] - d.qvel
        fb = feedback.K[k] @ np.concatenate([e, ed])
        held_fb[0] = fb
        up = u[2 * k] if offset is None else u[k]
        energy[0] += float(fb @ fb)
        energy[1] += float(up @ up)

    def force(d, i):
        """The force u of evaluation i: planned, plus the feedback of a tracking replay."""
        if feedback is None:
            return u[i]
        return held_fb[0] + u[i] if feedback.feedforward else held_fb[0]

    def apply(d, i):
        d.qfrc_applied[:] = ext
        if not law.na:  # no actuators: every joint takes u as an applied torque
            d.qfrc_applied[:] += force(d, i)
            return
        if offset is not None and law.has_bias:  # held command: L, L̇ of this step's start
            mujoco.mj_fwdPosition(m, d)
            mujoco.mj_fwdVelocity(m, d)
        L, Ld = d.actuator_length, d.actuator_velocity
        f = force(d, i)
        d.ctrl[:] = law.ctrl(f, L, Ld) if ctrl_plan is None else ctrl_plan[i]
        log.check(d.time, d.ctrl, law.force(d.ctrl, L, Ld))
        if trace is not None:
            trace.append((d.time, d.qpos.copy(), d.qvel.copy(), d.ctrl.copy(), f.copy()))

    defects = []
    d.qpos[:] = q_plan[0]
    d.qvel[:] = 0.0  # at rest (the clamped spline starts at rest)
    d.time = 0.0
    q_sim = np.full_like(q_plan, np.nan)
    q_sim[0] = d.qpos
    blowup = None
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
            sample(d, k)
            if offset is not None:
                apply(d, k)
            mujoco.mj_step(m, d)
            blowup = _blowup(m, d, t[k + 1])
            if blowup is not None:  # MuJoCo reset the state, or it is not finite: stop
                if wsteps is not None:
                    defects.append(math.nan)
                break
            q_sim[k + 1] = d.qpos
    finally:
        if offset is None:
            mujoco.set_mjcb_control(previous)
    if wsteps is not None and blowup is None:
        defects.append(float(np.abs(q_sim[-1] - q_plan[-1]).max()))
    err = np.abs(q_sim - q_plan).max(axis=0)  # NaN after a blow-up: the error is not finite
    loop_res = _equality_residual(m, q_sim) if constrained else None
    solref = (2 * timestep, 1.0) if constrained else None
    clamps = log.records()
    share = None
    if feedback is not None:
        share = math.sqrt(energy[0] / energy[1]) if energy[1] > 0 else math.inf
        if blowup is not None:
            share = math.nan
    return Replay(
        timestep, t, q_sim, q_plan, err, bool(clamps), loop_res, solref, hold,
        "tracking" if feedback is not None else mode, clamps,
        window, None if wsteps is None else np.array(defects), integrator, blowup, share,
        wsteps,
    )  # fmt: skip


def _blowup(m: mujoco.MjModel, d: mujoco.MjData, time: float) -> Blowup | None:
    """A :class:`Blowup` if MuJoCo warned of a bad qacc (and reset the state) during the
    step, or the state is not finite; else None."""
    w = d.warning[_BADQACC]
    if w.number:
        dof = int(w.lastinfo)
        reason = "MuJoCo's QACC warning"
    elif not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
        bad = ~(np.isfinite(d.qvel) & np.isfinite(d.qpos[: m.nv]))
        dof = int(np.flatnonzero(bad)[0]) if bad.any() else 0
        reason = "non-finite state"
    else:
        return None
    j = int(m.dof_jntid[min(max(dof, 0), m.nv - 1)]) if m.nv else 0
    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint #{j}"
    return Blowup(float(time), name, dof, reason)

