"""Trackability: can a controller follow the plan?  The tracking replay and its gains.

A plan can be consistent with MuJoCo's dynamics (its windowed replay restarts from the plan
and stays on it) and still drift open loop by radians, when the motion is unstable (an arm
passing upright).  A robot follows such a plan with feedback.  The *tracking replay*
(:func:`lienewton.harness.validation.rollout.replay` with a
:class:`~lienewton.harness.validation.rollout.Feedback`) applies

    u = u_plan + P (K_p (q_plan − q) + K_d (q̇_plan − q̇))

(the feedback's one law u_fb = K_k [q_plan − q; q̇_plan − q̇] with K_k = P [K_p, K_d],
:func:`~lienewton.harness.validation.rollout.pd_gains`)

at every RK4 stage, from the plan's start at rest: the planned force as feedforward plus
joint-space PD feedback on the error, mapped to the forces u by P = pinv(Bᵀ) (B the
actuator moment matrix; the identity for a model without actuators).  Its figures:

* the *tracking error*, max over joints and time of |q_sim − q_plan| (rad or m);
* the *feedback share*, RMS(u_fb) / RMS(u_plan) over every force evaluation of the
  rollout: the square root of the feedback's energy over the plan's.  A consistent plan
  needs little (two_link: 1e-5); the same replay without the feedforward makes the
  feedback carry the whole force (share ≈ 1).

Gains per joint (:func:`tracking_gains`, docs/validation.md):

* the model's own servo gains where it has them: the position and velocity gains of its
  actuators' affine bias in joint space, K = −Bᵀ diag(bias₁) B and D = −Bᵀ diag(bias₂) B
  (a position servo kp, kv on a joint of gear g gives g²·kp, g²·kv): the diagonal, per gain;
* else gains from the mass matrix, scheduled along the plan: k_p(t) = m_i ω_n²,
  k_d(t) = 2 ζ m_i ω_n with m_i = 1/(M⁻¹)_ii at the planned pose q_plan(t_k) of each
  step, the inertia joint i sees with the other joints free
  (M is MuJoCo's mass matrix, armature on its diagonal; m_i ≤ M_ii + armature, the
  inertia with the others locked), ω_n = :data:`NATURAL_FREQUENCY` (2π·10 rad/s, a 10 Hz
  joint servo loop) and ζ = :data:`DAMPING_RATIO` (1, critical).  With m_i the closed
  loop's matrix M⁻¹ diag(m_i) has a unit diagonal, so its modes stay near ω_n; gains scaled
  by the locked M_ii made a three-link arm's fastest closed-loop mode 1/(1.0 ms) instead of
  1/(8 ms), below the 2 ms step's RK4 limit (measured: two_link with a wrist, shoulder
  M_ii/m_i = 6.5), and gains fixed at the start pose did the same where the inertia falls
  along the motion (robosuite's Spot arm: m_i of arm_sh0 from 0.42 to 0.023 kg·m²).
Held joints get no feedback (their equality holds them).  The tracking replay runs at the
consistency replay's step unless its gains need a smaller one
(:func:`lienewton.harness.validation.validate.validate`).

An underactuated model (passive joints, ``built.actuation.underactuated``) cannot be held by
joint-space PD: no actuator acts on a passive joint's error, and the double pendulum's two
poles fell 5.5 rad from its 128-span plan, whose windowed replay stays within 3.8e-3 rad.
Such models get a finite-horizon, time-varying LQR instead (:func:`lqr_feedback`), the
standard stabiliser of a swing-up (Tedrake, *Underactuated Robotics*, ch. "Linear Quadratic
Regulators"):

* the linearisation: (A_k, B_k) of MuJoCo's own step x_{k+1} = f(x_k, u_k) (RK4 at the
  replay's dt, the force u held over the step as the sampled feedback is), by central
  differences (:data:`FD_STEP`) on a copy of the replay model whose actuators are pure
  force sources (gain 1, no bias, no limits: the rollout applies u exactly, whatever the
  servo's bias), about the planned state and force at each step's start;
* the weights, by Bryson's rule: Q = diag(1/δq², 1/δq̇²) with δq = :data:`TRACKING_THRESHOLD`
  (the criterion's tolerance) and δq̇ = δq · :data:`LQR_VELOCITY_SCALE`; R = diag(1/u_max²)
  with u_max the plan's largest |u| per actuator; P_K = Q;
* the backward Riccati recursion K_k = (R + B_kᵀ P B_k)⁻¹ B_kᵀ P A_k,
  P ← Q + A_kᵀ P (A_k − B_k K_k), and u = u_plan + K_k [q_plan − q; q̇_plan − q̇], sampled
  at each step's start and held, like the PD.  The design is for the discrete step, so the
  closed loop needs no smaller step than the replay's.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import ClassVar

import mujoco
import numpy as np

from lienewton.harness.validation.replay_model import held_joints
from lienewton.harness.validation.rollout import Feedback, pd_gains
from lienewton.harness.validation.stiffness import actuator_gains, step_times

NATURAL_FREQUENCY = 2 * math.pi * 10.0  # rad/s, ω_n of the mass-matrix-scaled gains
DAMPING_RATIO = 1.0  # ζ, critical damping
TRACKING_THRESHOLD = 1e-2  # rad or m: the trackability criterion's default
LQR_VELOCITY_SCALE = math.sqrt(10.0)  # 1/s: Bryson's velocity tolerance δq̇ = δq · this
FD_STEP = 1e-6  # the linearisation's central-difference step, relative (absolute below 1)


@dataclass(frozen=True)
class Gains:
    """The tracking replay's joint-space gains.

    Attributes:
        kp: (K+1, n) N·m/rad or N/m, at each step's planned pose.
        kd: (K+1, n) N·m·s/rad or N·s/m.
        kp_source, kd_source: (n,) per joint "servo" (the model's actuators), "mass
            matrix" (m_i ω_n², 2 ζ m_i ω_n) or "held" (no feedback).
        inertia: (K+1, n) m_i = 1/(M⁻¹)_ii at each step's planned pose, kg·m² or kg.
    """

    kp: np.ndarray
    kd: np.ndarray
    kp_source: tuple[str, ...]
    kd_source: tuple[str, ...]
    inertia: np.ndarray
    law: ClassVar[str] = "joint-space PD feedback"

    def text(self) -> str:
        """How the gains were chosen, in one phrase."""
        servo = sum(s == "servo" for s in self.kp_source + self.kd_source)
        mass = sum(s == "mass matrix" for s in self.kp_source + self.kd_source)
        parts = []
        if servo:
            parts.append(f"the model's servo gains for {servo} of {2 * self.kp.shape[1]}")
        if mass:
            parts.append(
                f"k_p = m_i ω_n², k_d = 2 ζ m_i ω_n (m_i = 1/(M⁻¹)_ii along the plan, ω_n = "
                f"{NATURAL_FREQUENCY:.3g} rad/s, ζ = {DAMPING_RATIO:g}) for {mass} of "
                f"{2 * self.kp.shape[1]}"
            )
        return "; ".join(parts) or "none"

    def joint_stiffness(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(k_p, k_d) that the feedback adds to the joints, each (K+1, n): RK4's stability
        bound must hold with them (validate shortens the tracking replay's step)."""
        return self.kp, self.kd

    def to_json(self, names) -> dict:
        """Per joint: the gains' range along the plan ([min, max]) and their source."""
        def span(a):
            return {n: [float(lo), float(hi)]
                    for n, lo, hi in zip(names, a.min(axis=0), a.max(axis=0), strict=True)}

        return {
            "law": "pd",
            "kp": span(self.kp),
            "kd": span(self.kd),
            "kp_source": dict(zip(names, self.kp_source, strict=True)),
            "kd_source": dict(zip(names, self.kd_source, strict=True)),
            "natural_frequency": NATURAL_FREQUENCY,
            "damping_ratio": DAMPING_RATIO,
        }


def tracking_gains(built, m: mujoco.MjModel, q: np.ndarray) -> Gains:
    """The gains of the module docstring at the planned poses q (K+1, n) of the steps."""
    d = mujoco.MjData(m)
    M = np.zeros((m.nv, m.nv))
    inertia = np.empty((len(q), m.nv))
    for k, qk in enumerate(q):
        if not np.all(np.isfinite(qk)):  # a plan that is not finite: no gains (NaN)
            inertia[k] = np.nan
            continue
        d.qpos[:] = qk
        mujoco.mj_fwdPosition(m, d)
        mujoco.mj_fullM(m, d, M)
        inertia[k] = 1.0 / np.diag(np.linalg.pinv(M))  # with the other joints free
    K, D = actuator_gains(m, d)  # constant moment arms: any pose
    k_servo, d_servo = np.diag(K), np.diag(D)
    w, z = NATURAL_FREQUENCY, DAMPING_RATIO
    kp = np.where(k_servo > 0, k_servo, inertia * w * w)
    kd = np.where(d_servo > 0, d_servo, 2 * z * inertia * w)
    kp_src = ["servo" if k > 0 else "mass matrix" for k in k_servo]
    kd_src = ["servo" if k > 0 else "mass matrix" for k in d_servo]
    names = list(built.model.joint_names)
    for name in held_joints(built):
        j = names.index(name)
        kp[:, j] = kd[:, j] = 0.0
        kp_src[j] = kd_src[j] = "held"
    return Gains(kp, kd, tuple(kp_src), tuple(kd_src), inertia)


def feedback_map(m: mujoco.MjModel, q0: np.ndarray) -> np.ndarray:
    """P (width, n): joint torques -> forces u; pinv(Bᵀ) at q0 (the moment arms are
    constant for joint and fixed-tendon transmissions), the identity without actuators."""
    if not m.nu:
        return np.eye(m.nv)
    d = mujoco.MjData(m)
    d.qpos[:] = q0 if np.all(np.isfinite(q0)) else m.qpos0
    mujoco.mj_fwdPosition(m, d)
    B = np.zeros((m.nu, m.nv))
    mujoco.mju_sparse2dense(B, d.actuator_moment, d.moment_rownnz, d.moment_rowadr,
                            d.moment_colind)  # fmt: skip
    return np.linalg.pinv(B.T)


def feedback(built, x, m: mujoco.MjModel, timestep: float, *, feedforward: bool = True
             ) -> tuple[Feedback, Gains | LQRGains]:  # fmt: skip
    """The tracking replay's :class:`Feedback` and its gains for the plan x at the steps of
    ``timestep`` (which divides t_f): joint-space PD (:class:`Gains`), or for an
    underactuated model the time-varying LQR of :func:`lqr_feedback`."""
    if built.underactuated:
        return lqr_feedback(built, x, m, timestep, feedforward=feedforward)
    obj = built.objective
    q = obj.joint_states(x, step_times(obj.spline.t_f, timestep))[0]  # the replay's steps
    g = tracking_gains(built, m, q)
    return Feedback(pd_gains(g.kp, g.kd, feedback_map(m, q[0])), feedforward), g


@dataclass(frozen=True)
class LQRGains:
    """The tracking replay's time-varying LQR of an underactuated model (module docstring).

    Attributes:
        K: (K+1, width, 2n) u_fb = K_k [q_plan − q; q̇_plan − q̇] at step k's start (the
            last row repeats K_{K−1}: it is never sampled).
        q_tol, v_tol: Bryson's δq (rad or m) and δq̇ (per s).
        u_scale: (width,) u_max per actuator, N·m or N.
        actuators: (width,) their names.
    """

    K: np.ndarray
    q_tol: float
    v_tol: float
    u_scale: np.ndarray
    actuators: tuple[str, ...]
    law: ClassVar[str] = "time-varying LQR feedback"

    def joint_stiffness(self) -> None:
        """None: the LQR is designed for the discrete step it runs at, so it needs no
        smaller one (:meth:`Gains.joint_stiffness`)."""
        return None

    def gain_norms(self) -> np.ndarray:
        """(K,) ‖K_k‖₂ at the steps the replay samples (the last row never is)."""
        return np.linalg.norm(self.K[:-1], ord=2, axis=(1, 2))

    def text(self) -> str:
        norms = self.gain_norms()
        return (f"LQR on MuJoCo's step linearised along the plan, Bryson's weights δq = "
                f"{self.q_tol:g}, δq̇ = {self.v_tol:.3g} per s, δu = the plan's largest force "
                f"per actuator; ‖K_k‖₂ from {norms.min():.3g} to {norms.max():.3g}")  # fmt: skip

    def to_json(self, names) -> dict:
        norms = self.gain_norms()
        return {
            "law": "lqr",
            "q_tol": self.q_tol,
            "v_tol": self.v_tol,
            "u_scale": dict(zip(self.actuators, map(float, self.u_scale), strict=True)),
            "gain_norm": [float(norms.min()), float(norms.max())],
        }


def force_source_model(m: mujoco.MjModel) -> mujoco.MjModel:
    """A copy of the replay model whose actuators apply ctrl as their force: gain 1, no
    bias, no activation, no ctrl or force limits (the linearisation's plant)."""
    f = copy.copy(m)
    f.actuator_dyntype[:] = mujoco.mjtDyn.mjDYN_NONE
    f.actuator_gaintype[:] = mujoco.mjtGain.mjGAIN_FIXED
    f.actuator_gainprm[:] = 0.0
    f.actuator_gainprm[:, 0] = 1.0
    f.actuator_biastype[:] = mujoco.mjtBias.mjBIAS_NONE
    f.actuator_biasprm[:] = 0.0
    f.actuator_ctrllimited[:] = 0
    f.actuator_forcelimited[:] = 0
    return f


def linearise(m: mujoco.MjModel, q: np.ndarray, qd: np.ndarray, u: np.ndarray, t: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(A, B): (K, 2n, 2n) and (K, 2n, width), the derivatives of one ``mj_step`` of m
    (its integrator and timestep) from (q_k, q̇_k) with ctrl u_k held, by central
    differences (:data:`FD_STEP`); q, qd: (K+1, n), u: (K+1, width), t: (K+1,) s.
    m: a model whose ctrl is the force (:func:`force_source_model`), hinge and slide joints
    only (nq = nv)."""
    n, w = m.nv, m.nu
    d = mujoco.MjData(m)
    K = len(t) - 1
    A, B = np.empty((K, 2 * n, 2 * n)), np.empty((K, 2 * n, w))

    def step(k, z, v):
        d.qpos[:], d.qvel[:], d.ctrl[:], d.time = z[:n], z[n:], v, t[k]
        d.qacc_warmstart[:] = 0.0
        mujoco.mj_step(m, d)
        return np.concatenate([d.qpos, d.qvel])

    for k in range(K):
        z0, v0 = np.concatenate([q[k], qd[k]]), u[k]
        for i in range(2 * n):
            e = np.zeros(2 * n)
            e[i] = FD_STEP * max(1.0, abs(z0[i]))
            A[k, :, i] = (step(k, z0 + e, v0) - step(k, z0 - e, v0)) / (2 * e[i])
        for j in range(w):
            e = np.zeros(w)
            e[j] = FD_STEP * max(1.0, abs(v0[j]))
            B[k, :, j] = (step(k, z0, v0 + e) - step(k, z0, v0 - e)) / (2 * e[j])
    return A, B


def riccati(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """K: (K+1, width, 2n), the finite-horizon discrete LQR gains of x_{k+1} = A_k x_k +
    B_k u_k with stage cost xᵀQx + uᵀRu and terminal cost x_Kᵀ Q x_K (module docstring);
    A: (K, 2n, 2n), B: (K, 2n, width).  Row K repeats row K−1."""
    steps, w = len(A), B.shape[2]
    gains = np.empty((steps + 1, w, A.shape[1]))
    P = Q.copy()
    for k in range(steps - 1, -1, -1):
        Ak, Bk = A[k], B[k]
        BtP = Bk.T @ P
        gains[k] = np.linalg.solve(R + BtP @ Bk, BtP @ Ak)
        P = Q + Ak.T @ P @ (Ak - Bk @ gains[k])
        P = 0.5 * (P + P.T)  # symmetric against rounding
    gains[steps] = gains[steps - 1]
    return gains


def lqr_feedback(built, x, m: mujoco.MjModel, timestep: float, *, feedforward: bool = True
                 ) -> tuple[Feedback, LQRGains]:  # fmt: skip
    """The tracking replay's LQR :class:`Feedback` and its :class:`LQRGains` for the plan x
    at the steps of ``timestep`` (module docstring); m: the replay model."""
    obj = built.objective
    t = step_times(obj.spline.t_f, timestep)
    q, qd, _ = obj.joint_states(x, t)
    u = np.asarray(obj.torques(x, t))
    A, B = linearise(force_source_model(m), q, qd, u, t)
    n = m.nv
    q_tol, v_tol = TRACKING_THRESHOLD, TRACKING_THRESHOLD * LQR_VELOCITY_SCALE
    Q = np.diag(np.r_[np.full(n, q_tol**-2), np.full(n, v_tol**-2)])
    u_scale = np.abs(u).max(axis=0)
    u_scale = np.where(u_scale > 0, u_scale, 1.0)  # an idle actuator: unit scale
    gains = riccati(A, B, Q, np.diag(u_scale**-2))
    names = tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"actuator {i}"
                  for i in range(m.nu))  # fmt: skip
    g = LQRGains(gains, q_tol, v_tol, u_scale, names)
    return Feedback(gains, feedforward), g

