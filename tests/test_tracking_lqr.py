"""The tracking replay of an underactuated model: a time-varying LQR on MuJoCo's step
(harness/validation/tracking.py), checked piece by piece against what we did not write:

* the Riccati recursion's gain, far from the horizon, against scipy's algebraic Riccati
  solution (``solve_discrete_are``) on Hypothesis' random systems;
* the linearisation against MuJoCo's own transition derivatives (``mjd_transitionFD``, which
  supports the implicit integrators, not RK4) on the two-link arm;
* the force-source plant: a position servo's copy applies ctrl as its force, outside its
  ctrlrange too;
* end to end: the cart-pole's plan is tracked within the criterion, and the double
  pendulum's (slow tier), whose poles joint-space PD lets fall by radians, is tracked too.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
import scipy.linalg
from ci_require import require
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness.validation import replay_model as RM
from lienewton.harness.validation import rollout, tracking
from lienewton.harness.validation import validate as V
from lienewton.harness.validation.stiffness import step_times
from lienewton.models.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
DT = 0.002


def _require(dist: str) -> None:
    require(dist)  # pip install -e '.[robots]'; CI's test extra has them (fails there without)


@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 4), w=st.integers(1, 3), seed=st.integers(0, 2**32 - 1))
def test_riccati_far_from_the_horizon_is_the_algebraic_riccati_gain(n, w, seed):
    """Constant (A, B): the finite-horizon gain K_0 of a long horizon equals the stationary
    gain (R + BᵀPB)⁻¹BᵀPA of scipy's solution P of the discrete algebraic Riccati equation."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((2 * n, 2 * n))
    A *= 1.2 / max(np.abs(np.linalg.eigvals(A)).max(), 1e-9)  # unstable, spectral radius 1.2
    B = rng.standard_normal((2 * n, w))
    ctrb = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(2 * n)])
    s = np.linalg.svd(ctrb, compute_uv=False)
    assume(s[-1] > 1e-3 * s[0])  # well controllable: the recursion converges geometrically
    Q = np.diag(rng.uniform(0.5, 2.0, 2 * n))
    R = np.diag(rng.uniform(0.5, 2.0, w))
    steps = 600
    K = tracking.riccati(np.repeat(A[None], steps, 0), np.repeat(B[None], steps, 0), Q, R)
    assert K.shape == (steps + 1, w, 2 * n)
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K_are = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    assert np.abs(K[0] - K_are).max() <= 1e-8 * max(1.0, np.abs(K_are).max())
    # the stationary closed loop is stable although A is not
    assert np.abs(np.linalg.eigvals(A - B @ K[0])).max() < 1.0
    # at the horizon the gain is the one-step gain with P = Q
    K_last = np.linalg.solve(R + B.T @ Q @ B, B.T @ Q @ A)
    assert np.allclose(K[steps - 1], K_last, rtol=1e-12, atol=1e-12)
    assert np.array_equal(K[steps], K[steps - 1])


def test_linearise_matches_mujocos_transition_derivatives():
    """On the two-link arm's plan, linearise()'s central differences of mj_step equal
    MuJoCo's mjd_transitionFD (centred) at every tenth step, with the implicitfast
    integrator (mjd_transitionFD has no RK4)."""
    built = build(load_problem("two_link"))
    obj = built.objective
    x = obj.x0
    m, _ = RM.replay_model(built, DT, "implicitfast")
    f = tracking.force_source_model(m)
    t = step_times(obj.spline.t_f, DT)[::10]
    q, qd, _ = obj.joint_states(x, t)
    u = np.asarray(obj.torques(x, t))
    A, B = tracking.linearise(f, q, qd, u, t)
    n, w = m.nv, m.nu
    d = mujoco.MjData(f)
    Am, Bm = np.zeros((2 * n, 2 * n)), np.zeros((2 * n, w))
    for k in range(len(t) - 1):
        d.qpos[:], d.qvel[:], d.ctrl[:], d.time = q[k], qd[k], u[k], t[k]
        mujoco.mjd_transitionFD(f, d, tracking.FD_STEP, 1, Am, Bm, None, None)
        assert np.abs(A[k] - Am).max() <= 1e-6 * np.abs(Am).max(), k
        assert np.abs(B[k] - Bm).max() <= 1e-6 * np.abs(Bm).max(), k


SERVO = """
<mujoco>
  <worldbody>
    <body><joint name="hinge" type="hinge" axis="0 1 0" damping="0.1"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="1"/>
    </body>
  </worldbody>
  <actuator>
    <position name="servo" joint="hinge" kp="50" kv="2" gear="2" ctrlrange="-1 1"
              forcerange="-3 3"/>
  </actuator>
</mujoco>
"""


def test_the_force_source_copy_applies_ctrl_as_its_force():
    """A position servo (bias −kp·L − kv·L̇, ctrl- and force-limited) becomes in the copy a
    pure force source: actuator_force = ctrl, beyond both ranges, and qfrc_actuator =
    gear·ctrl; the original model is unchanged."""
    m = mujoco.MjModel.from_xml_string(SERVO)
    f = tracking.force_source_model(m)
    for model in (m, f):
        d = mujoco.MjData(model)
        d.qpos[:], d.qvel[:], d.ctrl[:] = 0.4, -0.7, 5.0
        mujoco.mj_forward(model, d)
        if model is f:
            assert d.actuator_force[0] == pytest.approx(5.0, rel=1e-14)
            assert d.qfrc_actuator[0] == pytest.approx(10.0, rel=1e-14)
        else:  # the servo: ctrl clamped to 1, kp (1 − L) − kv L̇ (L = 2 q), then ±3 N·m
            assert 50 * (1 - 0.8) - 2 * (2 * -0.7) > 3
            assert d.actuator_force[0] == 3.0
    assert m.actuator_biastype[0] == mujoco.mjtBias.mjBIAS_AFFINE and m.actuator_ctrllimited[0]


def _solve(name: str | Path):
    built = build(load_problem(name))
    r = solvers.minimize(built.objective, method="newton")
    assert r.status == solvers.Status.CONVERGED, r.message
    return built, r.x


def _pd_replay(built, x, m) -> rollout.Replay:
    """The joint-space PD of fully actuated models, applied to this one (for comparison)."""
    q = built.objective.joint_states(x, step_times(built.objective.spline.t_f, DT))[0]
    g = tracking.tracking_gains(built, m, q)
    fb = rollout.Feedback(rollout.pd_gains(g.kp, g.kd, tracking.feedback_map(m, q[0])))
    return rollout.replay(built, x, DT, feedback=fb)


def test_the_cartpole_plan_is_tracked_by_lqr_within_the_criterion():
    """The shipped cart-pole swing-up: validate's tracking replay is the LQR (the JSON says
    so) and tracks the plan within the trackability criterion, below its open-loop drift."""
    _require("dm-control")
    built, x = _solve(ROOT / "models" / "robots" / "cartpole.toml")
    v = V.validate(built, x, DT)
    assert isinstance(v.gains, tracking.LQRGains)
    assert v.to_json()["tracking"]["gains"]["law"] == "lqr"
    assert "time-varying LQR feedback" in " ".join(v.lines())
    assert v.tracking.error <= tracking.TRACKING_THRESHOLD
    assert v.tracking.error < v.replay.error
    assert v.verdict == "pass", v.verdict_line()


@pytest.mark.slow
def test_the_double_pendulum_is_tracked_where_joint_space_pd_lets_it_fall():
    """gymnasium's inverted double pendulum from hanging (128 spans): the LQR tracks the plan
    within the criterion (measured 3.4e-3 rad), while the arms' joint-space PD, which acts
    on the cart alone, lets the poles fall (measured 5.5 rad) and the open loop drifts by
    radians."""
    _require("gymnasium")
    built, x = _solve(ROOT / "models" / "robots" / "double_pendulum.toml")
    m, _ = RM.replay_model(built, DT)
    fb, gains = tracking.feedback(built, x, m, DT)
    assert isinstance(gains, tracking.LQRGains) and fb.K is not None
    lqr = rollout.replay(built, x, DT, feedback=fb)
    pd = _pd_replay(built, x, m)
    open_loop = rollout.replay(built, x, DT)
    assert lqr.error <= tracking.TRACKING_THRESHOLD, lqr.error
    assert pd.error > 1.0 and open_loop.error > 1.0, (pd.error, open_loop.error)
