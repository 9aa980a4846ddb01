"""MuJoCo validation of an optimised motion: open-loop replay, inverse dynamics, and J.

Three independent checks of a plan (the spline solution x of a problem):

1. **Open-loop replay.** The planned torques drive the problem's own MJCF in MuJoCo's
   forward simulation (RK4, contacts off), from q0 at rest. MuJoCo holds ``ctrl`` and
   ``qfrc_applied`` fixed across the four RK4 stages, so each step applies the continuous
   solution's torque at the step's midpoint t_k + dt/2: a midpoint rule, second order in
   dt (torques taken at t_k would make the replay first order). Motors take u/gear through
   ``ctrl``; external joint torques go in through ``qfrc_applied``. The replay runs at dt
   and dt/2 and reports the observed order log₂(e(dt)/e(dt/2)); an error that does not
   shrink means the model or the torque sampling is wrong.
2. **Inverse dynamics.** At every quadrature node, ``mj_inverse``'s ``qfrc_inverse``
   equals the planned torque (trees: τ = u + τ_ext on every joint).
3. **The cost, recomputed.** J from ``mj_rne`` on a Gauss–Legendre rule ten times finer
   than the problem's, against the optimiser's J.

Closed chains (MJCF ``connect``/``weld`` loops) get the same three checks, adapted:

1. the replay keeps the loops as MuJoCo's equality constraints, made stiff: solref
   (2·dt, 1) for every equality (MuJoCo's constraints are soft; its model-tuning guide puts
   the time constant at no less than two timesteps) and solimp :data:`LOOP_SOLIMP`, and
   reports the largest loop residual along the rollout;
2. at every node, u must satisfy Bᵀu + τ_ext + Jᵀλ = M q̈ + bias − passive for some λ, with
   J MuJoCo's dense equality Jacobian and B its ``actuator_moment`` (the closed-chain
   issue's residual test); reported as the largest least-squares residual relative to
   max(‖M q̈ + bias‖, 1 N·m);
3. J from MuJoCo's terms alone: the weighted minimum-norm u solving those equations (in the
   null space of J), on the 10× finer rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from models.errors import ProblemError

DEFAULT_TIMESTEP = 2e-3  # s; RK4
# Equality impedance of the replayed loops: MuJoCo's largest (0.9999) over the whole width,
# so the loops are as hard as MuJoCo allows.  Measured on the Newton optima at dt = 2 ms:
# max |q_sim − q_plan| 2.8e-3 rad (closed_chain) and 1.0e-2 (rower) with it, 1.2e-2 and
# 6.7e-2 with MuJoCo's default solimp (0.9, 0.95, 0.001, 0.5, 2).
LOOP_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)


@dataclass(frozen=True)
class Replay:
    """One open-loop rollout.

    Attributes:
        timestep: dt, s.
        t: (K+1,) times of the recorded states.
        q_sim: (K+1, n) simulated joint positions.
        q_plan: (K+1, n) planned joint positions at the same times.
        max_error: (n,) max over time of |q_sim − q_plan| per joint, rad or m.
        clamped: True if MuJoCo clamped a control to its ctrlrange.
        loop_residual: closed chains: max over time of ‖h(q_sim)‖ (m and rad), else None.
        solref: closed chains: the equality solref (timeconst, dampratio) used, else None.
    """

    timestep: float
    t: np.ndarray
    q_sim: np.ndarray
    q_plan: np.ndarray
    max_error: np.ndarray
    clamped: bool
    loop_residual: float | None = None
    solref: tuple[float, float] | None = None


@dataclass(frozen=True)
class Validation:
    """Figures of :func:`validate`.

    Attributes:
        replay, replay_half: rollouts at dt and dt/2.
        order: observed order log₂(e(dt)/e(dt/2)) of the max error over all joints.
        inverse_rel_error: max over nodes of ‖τ_mj − τ‖ / ‖τ_mj‖ (mj_inverse).
        cost: the optimiser's J (its integral; a terminal penalty Φ is left out).
        cost_mujoco: J from mj_rne on a 10× finer quadrature.
        cost_rel_diff: |cost_mujoco − cost| / cost.
        replay_joint_names: joint names, for :meth:`lines`.
        replay_stage: a third rollout at dt with the torques set at every RK4 stage's
            own time (``torque_time="stage"``), reported beside the prescribed midpoint
            rule: it shows how much of the replay error is the midpoint hold itself.
    """

    replay: Replay
    replay_half: Replay
    order: float
    inverse_rel_error: float
    cost: float
    cost_mujoco: float
    cost_rel_diff: float
    replay_joint_names: tuple[str, ...] = ()
    replay_stage: Replay | None = None

    def lines(self) -> list[str]:
        """Human-readable summary, one figure per line."""
        names = self.replay_joint_names
        err = ", ".join(f"{n} {e:.3g}" for n, e in zip(names, self.replay.max_error, strict=True))
        err2 = ", ".join(
            f"{n} {e:.3g}" for n, e in zip(names, self.replay_half.max_error, strict=True)
        )
        out = [
            f"replay dt = {self.replay.timestep * 1e3:g} ms: max |q_sim − q_plan| {err}",
            f"replay dt = {self.replay_half.timestep * 1e3:g} ms: max |q_sim − q_plan| {err2}",
            f"observed order: {self.order:.2f}",
        ]
        if self.replay_stage is not None:
            rs = self.replay_stage
            out.append(
                f"replay dt = {rs.timestep * 1e3:g} ms with u set at every RK4 stage (MuJoCo's "
                f"control callback, not held over the step): max |q_sim − q_plan| "
                f"{float(rs.max_error.max()):.3g}"
            )
        for r in (self.replay, self.replay_half) if self.replay.solref else ():
            out.append(
                f"replay dt = {r.timestep * 1e3:g} ms: loop residual max {r.loop_residual:.3g} "
                f"with equality solref ({r.solref[0]:g}, {r.solref[1]:g}), solimp "
                f"({', '.join(f'{v:g}' for v in LOOP_SOLIMP)})"
            )
        inverse = (
            "equations of motion with MuJoCo's equality Jacobian: max relative residual"
            if self.replay.solref
            else "mj_inverse vs planned torques: max relative error"
        )
        return out + [
            f"{inverse} {self.inverse_rel_error:.3g}",
            f"J: optimiser {self.cost:.10g}, mj_rne on a 10x finer quadrature "
            f"{self.cost_mujoco:.10g}, relative difference {self.cost_rel_diff:.3g}",
        ]


def _mujoco_model(obj, timestep: float) -> mujoco.MjModel:
    m = mujoco.MjModel.from_xml_path(obj.model.source)
    m.opt.timestep = timestep
    m.opt.integrator = int(mujoco.mjtIntegrator.mjINT_RK4)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    return m


def _external(obj) -> np.ndarray:
    """(n,) the problem's constant external joint torques (zeros if none)."""
    return np.zeros(obj.model.n) if obj.stage.tau_ext is None else obj.stage.tau_ext


def replay(obj, x, timestep: float = DEFAULT_TIMESTEP, torque_time: str = "midpoint") -> Replay:
    """Open-loop MuJoCo rollout of the plan x of a tree problem (module docstring).

    Args:
        obj: the problem's objective (``models.problem.build``).
        x: (N,) free control points of the plan.
        timestep: dt, s; must divide t_f.
        torque_time: "midpoint" applies u(t_k + dt/2) during step k (second order; the
            default, as the harness issue prescribes); "start" applies u(t_k), which is
            only first order (kept as a control); "stage" sets u at each RK4 stage's own
            time through MuJoCo's control callback, so the torques are not held over the
            step at all (measured at 2 ms on the Newton optima: two_link 9.7e-7 rad,
            closed_chain 2.8e-5, rower 1.4e-3, against 4.1e-4, 2.8e-3 and 1.04e-2 with
            "midpoint").
    """
    closed = getattr(obj, "loop", None) is not None
    m = _mujoco_model(obj, timestep)
    solref = None
    if closed:  # stiff loops: time constant 2 dt, critical damping, impedance ≈ 1
        solref = (2 * timestep, 1.0)
        m.eq_solref[:] = solref
        m.eq_solimp[:] = LOOP_SOLIMP
    d = mujoco.MjData(m)
    steps = int(round(obj.spline.t_f / timestep))
    if not math.isclose(steps * timestep, obj.spline.t_f, rel_tol=1e-9):
        raise ProblemError(f"timestep {timestep} does not divide t_f = {obj.spline.t_f}")
    t = np.arange(steps + 1) * timestep
    q_plan = obj.joint_states(x, t)[0]
    if torque_time not in ("midpoint", "start", "stage"):
        raise ProblemError(
            f"torque_time: got {torque_time!r}, expected 'midpoint', 'start' or 'stage'"
        )
    # the times u is read at, on the half-step grid: every point for "stage" (t_k, t_k + dt/2,
    # t_k + dt), else one per step (t_k or t_k + dt/2), so tau[k] is step k's torque
    offset = {"start": 0, "midpoint": 1}.get(torque_time)
    half = np.arange(2 * steps + 1) * (timestep / 2)
    times = half if offset is None else half[offset : 2 * steps : 2]
    tau = obj.torques(x, times)  # u: what the joints must supply, τ_ext already counted
    # motors take u/gear through ctrl; joints without a motor take u through qfrc_applied
    motor = {a.joint: (i, a.gear) for i, a in enumerate(obj.model.actuators)}
    ext = _external(obj)
    gears = np.array([a.gear for a in obj.model.actuators])
    lim = m.actuator_ctrllimited.astype(bool)
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    clamped = False

    def apply(d, u):
        nonlocal clamped
        d.qfrc_applied[:] = ext
        if closed:  # u is per actuator, in obj.model.actuators' order
            d.ctrl[:] = u / gears
        else:
            for j in range(obj.model.n):
                if j in motor:
                    a, gear = motor[j]
                    d.ctrl[a] = u[j] / gear
                else:
                    d.qfrc_applied[j] += u[j]
        if m.nu:
            clamped |= bool(np.any(lim & ((d.ctrl < lo) | (d.ctrl > hi))))

    d.qpos[:] = q_plan[0]
    d.qvel[:] = 0.0
    q_sim = np.empty_like(q_plan)
    q_sim[0] = d.qpos
    if torque_time == "stage":
        # MuJoCo calls the control callback in each RK4 stage with d.time at the stage's
        # time (t_k, t_k + dt/2 twice, t_k + dt; checked in tests/test_validate.py).  The
        # callback is process-global: set for this rollout only, then restored.
        def control(_m, d):
            apply(d, tau[int(round(d.time / (timestep / 2)))])

        previous = mujoco.get_mjcb_control()
        mujoco.set_mjcb_control(control)
    try:
        for k in range(steps):
            if offset is not None:
                apply(d, tau[k])
            mujoco.mj_step(m, d)
            q_sim[k + 1] = d.qpos
    finally:
        if torque_time == "stage":
            mujoco.set_mjcb_control(previous)
    err = np.abs(q_sim - q_plan).max(axis=0)
    loop_res = None
    if closed:
        loop_res = float(np.linalg.norm(obj.loop.residual(q_sim), axis=1).max())
    return Replay(timestep, t, q_sim, q_plan, err, clamped, loop_res, solref)


def _equality_terms(m, d, q, qd, qdd):
    """At one state: MuJoCo's dense equality Jacobian J, B = actuator_moment (gear
    included), M q̈ + qfrc_bias (mj_rne) and qfrc_passive."""
    d.qpos[:], d.qvel[:] = q, qd
    mujoco.mj_forward(m, d)
    rows = d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    J = d.efc_J.reshape(d.nefc, m.nv)[rows].copy()
    B = np.zeros((m.nu, m.nv))
    mujoco.mju_sparse2dense(B, d.actuator_moment, d.moment_rownnz, d.moment_rowadr,
                            d.moment_colind)  # fmt: skip
    rne = np.zeros(m.nv)
    d.qacc[:] = qdd
    mujoco.mj_rne(m, d, 1, rne)
    return J, B, rne, d.qfrc_passive.copy()


def _dense_model(obj):
    m = _mujoco_model(obj, DEFAULT_TIMESTEP)
    m.opt.jacobian = int(mujoco.mjtJacobian.mjJAC_DENSE)
    return m, mujoco.MjData(m)


def _closed_chain_residual(obj, x) -> float:
    """max over nodes of the least-squares residual of Bᵀu + τ_ext + Jᵀλ = M q̈ + bias −
    passive, relative to max(‖M q̈ + bias‖, 1)."""
    m, d = _dense_model(obj)
    q, qd, qdd = obj.joint_states(x, obj.quad.t)
    u = obj.torques(x, obj.quad.t)
    gears = np.array([a.gear for a in obj.model.actuators])
    ext = _external(obj)
    worst = 0.0
    for s in range(q.shape[0]):
        J, B, rne, passive = _equality_terms(m, d, q[s], qd[s], qdd[s])
        rhs = rne - passive - ext - B.T @ (u[s] / gears)
        lam, *_ = np.linalg.lstsq(J.T, rhs, rcond=None)
        worst = max(worst, float(np.linalg.norm(J.T @ lam - rhs) / max(np.linalg.norm(rne), 1)))
    return worst


def inverse_dynamics_error(obj, x) -> float:
    """max over quadrature nodes of ‖qfrc_inverse − (u + τ_ext)‖ / ‖qfrc_inverse‖."""
    m = _mujoco_model(obj, DEFAULT_TIMESTEP)
    d = mujoco.MjData(m)
    q, qd, qdd = obj.trajectory(x, obj.quad.t)
    planned = obj.torques(x, obj.quad.t)
    planned = planned + _external(obj)
    worst = 0.0
    for s in range(q.shape[0]):
        d.qpos[:], d.qvel[:], d.qacc[:] = q[s], qd[s], qdd[s]
        mujoco.mj_inverse(m, d)
        ref = d.qfrc_inverse
        worst = max(
            worst, float(np.linalg.norm(ref - planned[s]) / max(np.linalg.norm(ref), 1e-12))
        )
    return worst


def mujoco_cost(obj, x, refine: int = 10) -> float:
    """J = ∫ Σ w_k u_k² dt with u from ``mj_rne``, on ``refine``× the problem's nodes.

    (The terminal penalty Φ, if any, is not part of this integral: compare with it removed.)
    """
    # each knot span cut into ``refine`` panels with the problem's Gauss–Legendre rule
    xg, wg = np.polynomial.legendre.leggauss(obj.quad.points_per_span)
    edges = np.concatenate(
        [np.linspace(a, b, refine + 1)[:-1] for a, b in obj.spline.spans] + [[obj.spline.t_f]]
    )
    half, mid = np.diff(edges)[:, None] / 2, (edges[1:] + edges[:-1])[:, None] / 2
    nodes, weights = (mid + half * xg).ravel(), (half * wg).ravel()
    ext = _external(obj)
    if getattr(obj, "loop", None) is not None:
        return _closed_chain_cost(obj, x, nodes, weights, ext)
    m = _mujoco_model(obj, DEFAULT_TIMESTEP)
    d = mujoco.MjData(m)
    q, qd, qdd = obj.trajectory(x, nodes)
    total = 0.0
    rne = np.zeros(m.nv)
    for s in range(q.shape[0]):
        d.qpos[:], d.qvel[:] = q[s], qd[s]
        mujoco.mj_forward(m, d)  # positions, velocities and passive forces at this state
        d.qacc[:] = qdd[s]
        mujoco.mj_rne(m, d, 1, rne)  # M q̈ + bias
        u = rne - d.qfrc_passive - ext
        total += weights[s] * float(obj.cost.value(u[None])[0])
    return total


def _closed_chain_cost(obj, x, nodes, weights, ext) -> float:
    """J with u from MuJoCo's terms alone: the Ŵ-minimum-norm u with Nᵀ(B/gear)ᵀu =
    Nᵀ(M q̈ + bias − passive − τ_ext), N = null(J) (the constraint forces drop out)."""
    m, d = _dense_model(obj)
    q, qd, qdd = obj.joint_states(x, nodes)
    gears = np.array([a.gear for a in obj.model.actuators])
    winv = 1.0 / obj.cost.weights[: obj.stage.n_torques]
    total = 0.0
    for s in range(q.shape[0]):
        J, B, rne, passive = _equality_terms(m, d, q[s], qd[s], qdd[s])
        _, sv, Vt = np.linalg.svd(J)
        rank = int(np.sum(sv > 1e-9 * max(1.0, sv.max(initial=0.0))))
        N = Vt[rank:].T
        A = N.T @ (B / gears[:, None]).T  # (dof, na)
        b = N.T @ (rne - passive - ext)
        u = winv * (A.T @ np.linalg.solve((A * winv) @ A.T, b))
        if obj.stage.ranged.size:  # the soft ranges' outputs, from the same poses
            u = np.concatenate([u, q[s, obj.stage.ranged] - obj.stage.range_mid])
        total += weights[s] * float(obj.cost.value(u[None])[0])
    return total


def validate(obj, x, timestep: float = DEFAULT_TIMESTEP) -> Validation:
    """Run the three checks of the module docstring on the plan x."""
    r1 = replay(obj, x, timestep)
    r2 = replay(obj, x, timestep / 2)
    rs = replay(obj, x, timestep, torque_time="stage")
    e1, e2 = float(r1.max_error.max()), float(r2.max_error.max())
    order = math.log2(e1 / e2) if e2 > 0 else math.inf
    J = obj.fun(x) - obj.terminal_penalty(x)[0]  # the integral only: Φ is not a torque
    Jm = mujoco_cost(obj, x)
    closed = getattr(obj, "loop", None) is not None
    inverse = _closed_chain_residual(obj, x) if closed else inverse_dynamics_error(obj, x)
    return Validation(
        r1, r2, order, inverse, J, Jm, abs(Jm - J) / abs(J),
        replay_joint_names=tuple(obj.model.joint_names), replay_stage=rs,
    )  # fmt: skip
