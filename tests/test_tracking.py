"""Trackability: the tracking replay (planned force + joint-space PD feedback) follows arm
plans that drift open loop by radians, the verdict names both parts, and the feedback's
share is small for a consistent plan and large without the feedforward."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
import regression
from ci_require import require

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness.validation import replay_model as RM
from lienewton.harness.validation import rollout, tracking
from lienewton.harness.validation import validate as V
from lienewton.models.problem import load_problem

MODELS = Path(__file__).resolve().parents[1] / "models"
ROBOTS = MODELS / "robots"

# Arms whose optimum drifts open loop (measured at 2 ms, Newton at tol 1e-6 relative):
# the shipped problems with a longer t_f, so that the unstable motion has time to diverge.
# name -> Pin((t_f, measured open-loop drift, rad)): tests/regression.py, with their spread
# across BLAS kernels.
DRIFTING = regression.DRIFTING


def _require(dist: str) -> None:
    require(dist)  # skipped when not installed, failed in CI (which installs them)


def _dist(path: Path) -> str:
    return tomllib.loads(path.read_text())["mjcf"].removeprefix("package:").split("/")[0]


def _solve(problem):
    built = build(problem)
    res = solvers.minimize(built.objective, method="newton", tol=1e-6, criterion="relative")
    assert res.status == solvers.Status.CONVERGED, res.message
    return built, res.x


def _check_both_parts(v: V.Validation, drift: float, pin: regression.Pin | None = None) -> None:
    """The verdict of a plan that drifts by ``drift`` rad open loop: consistent by the
    windowed replay, the drift said, tracked to ≤ 1e-2 rad, both in the verdict line."""
    line = v.verdict_line()
    assert v.verdict == "pass", line
    assert v.decided_by == "windowed" and v.replay.error > 0.1
    # the pins' spread across BLAS kernels: up to 1.9e-5 relative (tests/regression.py)
    assert v.replay.error == pytest.approx(drift, rel=1e-3), pin and pin.explain(v.replay.error)
    assert v.tracking.error <= 1e-2 and v.tracking.error < 1e-3 * v.replay.error
    assert line.startswith("verdict: PASS: consistent (windowed ")
    assert f"; open loop drifts {v.replay.error:.3g} rad (" in line
    assert f"; tracked with feedback to {v.tracking.error:.2g} (feedback " in line
    parts = {c.name: c.part for c in v.criteria}
    assert parts["tracking_error"] == V.TRACKABILITY and parts["windowed_defect"] == V.CONSISTENCY
    record = json.loads(json.dumps(v.to_json(), allow_nan=False))
    assert record["tracking"]["error"] == v.tracking.error
    assert record["tracking"]["feedback_share"] == v.tracking.feedback_share
    assert set(record["tracking"]["gains"]["kp_source"].values()) == {"mass matrix"}


@pytest.mark.parametrize("name", sorted(DRIFTING))
@pytest.mark.slow
def test_drifting_arm_plans_are_consistent_and_tracked(name):
    path = ROBOTS / f"{name}.toml"
    _require(_dist(path))
    t_f, drift = DRIFTING[name].value
    built, x = _solve(load_problem(path).replace(t_f=t_f))
    v = V.validate(built, x)
    print(f"{name} (t_f {t_f:g} s): {v.verdict_line()}")
    _check_both_parts(v, drift, DRIFTING[name])
    # the feedback corrects a drift of radians with a sliver of the planned force
    assert v.tracking.feedback_share <= 1e-4


# robosuite's own arms (the README's test command installs robosuite 1.5.2 with --no-deps:
# its MJCFs only, not its simulator's dependencies).  Motions of this file.
ROBOSUITE = {
    "ur5e": (  # drift measured with robosuite 1.5.2 (issue 21 quoted 5.76: 4 starts find
        # a minimum drifting 5.66, so another minimum or another robosuite): the pin
        3.0, regression.DRIFTING_ROBOSUITE["ur5e"],
        {"shoulder_pan_joint": (0, 60), "shoulder_lift_joint": (-90, -60),
         "elbow_joint": (0, 60), "wrist_1_joint": (-90, -60), "wrist_2_joint": (0, 30),
         "wrist_3_joint": (0, 30)},
    ),
    "iiwa": (
        4.0, regression.DRIFTING_ROBOSUITE["iiwa"],
        {"joint_1": (0, 45), "joint_2": (0, 30), "joint_3": (0, 30), "joint_4": (0, -45),
         "joint_5": (0, 30), "joint_6": (0, 30), "joint_7": (0, 30)},
    ),
}  # fmt: skip


def robosuite_problem(tmp_path: Path, robot: str, t_f: float, poses: dict) -> Path:
    """A problem file for robosuite's ``robot`` with the given (start, end) degrees."""
    start = "\n".join(f"{j} = {a:.1f}" for j, (a, _) in poses.items())
    end = "\n".join(f"{j} = {b:.1f}" for j, (_, b) in poses.items())
    path = tmp_path / f"rs_{robot}.toml"
    path.write_text(
        f'name = "rs_{robot}"\n'
        f'mjcf = "package:robosuite/robosuite/models/assets/robots/{robot}/robot.xml"\n'
        f'ignore = ["frictionloss"]\nt_f = {t_f}\n\n[start]\n{start}\n\n[end]\n{end}\n\n'
        "[spline]\ncontrol_points = 9\n"
    )
    return path


@pytest.mark.parametrize("robot", sorted(ROBOSUITE))
def test_robosuite_arms_drift_and_are_tracked(tmp_path, robot):
    _require("robosuite")
    t_f, pin, poses = ROBOSUITE[robot]
    built, x = _solve(load_problem(robosuite_problem(tmp_path, robot, t_f, poses)))
    v = V.validate(built, x)
    print(f"robosuite {robot}: {v.verdict_line()}")
    _check_both_parts(v, pin.value, pin)


# -- the feedback's share -----------------------------------------------------------------


@pytest.fixture(scope="module")
def two_link():
    built = build(load_problem("two_link"))
    res = solvers.minimize(built.objective, method="newton", tol=1e-8)
    return built, res.x


def test_feedback_share_is_small_for_a_consistent_plan_and_large_without_feedforward(two_link):
    """two_link's optimum replays to 1e-6 rad open loop: the feedback adds 9.2e-7 of the
    planned force (measured).  Without the feedforward the same feedback has to supply the
    whole motion: its share is about 1 and it tracks far worse."""
    built, x = two_link
    m, _ = RM.replay_model(built, 2e-3)
    with_ff, gains = tracking.feedback(built, x, m, 2e-3)
    r = rollout.replay(built, x, 2e-3, feedback=with_ff)
    assert r.mode == "tracking" and r.feedback_share <= 1e-5
    assert r.error <= rollout.replay(built, x, 2e-3).error  # feedback only helps
    alone = tracking.feedback(built, x, m, 2e-3, feedforward=False)[0]
    r0 = rollout.replay(built, x, 2e-3, feedback=alone)
    assert 0.5 <= r0.feedback_share <= 2.0
    assert r0.error > 1e3 * r.error
    # the gains: k_p = m_i ω_n², k_d = 2 ζ m_i ω_n with m_i = 1/(M⁻¹)_ii along the plan
    assert set(gains.kp_source) == {"mass matrix"}
    w, z = tracking.NATURAL_FREQUENCY, tracking.DAMPING_RATIO
    np.testing.assert_allclose(gains.kp, gains.inertia * w * w, rtol=1e-12)
    np.testing.assert_allclose(gains.kd, 2 * z * gains.inertia * w, rtol=1e-12)


def test_the_applied_force_is_the_plan_plus_the_sampled_feedback(two_link):
    """At every RK4 stage the force set equals u_plan(stage time) + the feedback computed
    from the true state at the step's start with that step's gains."""
    built, x = two_link
    obj = built.objective
    m, _ = RM.replay_model(built, 2e-3)
    fb, gains = tracking.feedback(built, x, m, 2e-3)
    P = tracking.feedback_map(m, obj.joint_states(x, np.zeros(1))[0][0])
    trace = []
    rollout.replay(built, x, 2e-3, feedback=fb, trace=trace)
    t = np.array([row[0] for row in trace])
    grid = np.round(t / 1e-3) * 1e-3  # the half-step grid the replay reads u on
    u = obj.torques(x, np.minimum(grid, obj.spline.t_f))
    applied = np.array([row[4] for row in trace])
    scale = float(np.abs(u).max())  # rounding of u evaluated on two time arrays
    starts = trace[::4]  # the first stage of every step is the step's true state
    q_ref, qd_ref, _ = obj.joint_states(x, np.array([row[0] for row in starts]))
    for k, (_, q, qd, _, _) in enumerate(starts):
        expect = P @ (gains.kp[k] * (q_ref[k] - q) + gains.kd[k] * (qd_ref[k] - qd))
        np.testing.assert_allclose(applied[4 * k : 4 * k + 4], u[4 * k : 4 * k + 4] + expect,
                                   rtol=0, atol=1e-12 * scale)  # fmt: skip


SERVO_XML = (MODELS / "two_link.xml").read_text().replace(
    '<motor name="shoulder" joint="shoulder" gear="1"/>',
    '<position name="shoulder" joint="shoulder" kp="200" kv="5"/>',
).replace(
    '<motor name="elbow" joint="elbow" gear="1"/>',
    '<motor name="elbow" joint="elbow" gear="2"/>',
)


def test_the_models_own_servo_gains_are_used_where_it_has_them(tmp_path):
    """A position servo (kp 200, kv 5) on the shoulder: its gains are the feedback's there;
    the elbow's gear-2 motor has none, so it gets the mass-matrix gains, and P = pinv(Bᵀ)
    halves the elbow's torque into its motor's force."""
    (tmp_path / "servo.xml").write_text(SERVO_XML)
    toml = (MODELS / "two_link.toml").read_text().replace('"two_link.xml"', '"servo.xml"')
    (tmp_path / "servo.toml").write_text(toml.replace('name = "two_link"', 'name = "servo"'))
    built = build(load_problem(tmp_path / "servo.toml"))
    x = solvers.minimize(built.objective, method="newton", tol=1e-8).x
    m, _ = RM.replay_model(built, 2e-3)
    fb, gains = tracking.feedback(built, x, m, 2e-3)
    assert gains.kp_source == ("servo", "mass matrix") and gains.kd_source == gains.kp_source
    np.testing.assert_array_equal(gains.kp[:, 0], 200.0)
    np.testing.assert_array_equal(gains.kd[:, 0], 5.0)
    # the feedback's gain is P [diag k_p, diag k_d]: its position block over k_p is P
    np.testing.assert_allclose(fb.K[:, :, :2] / gains.kp[:, None, :],
                               np.broadcast_to(np.diag([1.0, 0.5]), (len(gains.kp), 2, 2)),
                               atol=1e-12)  # fmt: skip
    v = V.validate(built, x)
    assert v.verdict == "pass" and v.tracking.error <= 1e-5, v.verdict_line()
    assert "the model's servo gains for 2 of 4" in "\n".join(v.lines())


def test_pd_gains_apply_the_pd_law_through_the_full_state_gain():
    """rollout's one feedback law K_k [e; ė] with pd_gains' K equals P (k_p ∘ e + k_d ∘ ė)
    at every step, for random gains, maps and errors (3 actuators on 4 joints)."""
    rng = np.random.default_rng(7)
    kp, kd = rng.uniform(1, 100, (5, 4)), rng.uniform(0.1, 10, (5, 4))
    P = rng.normal(size=(3, 4))
    K = rollout.pd_gains(kp, kd, P)
    assert K.shape == (5, 3, 8)
    for k in range(5):
        e, ed = rng.normal(size=4), rng.normal(size=4)
        np.testing.assert_allclose(K[k] @ np.r_[e, ed], P @ (kp[k] * e + kd[k] * ed),
                                   rtol=1e-13, atol=1e-13)  # fmt: skip
