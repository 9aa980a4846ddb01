"""Real robots as their pip packages ship them (models/robots/*.toml), end to end.

Each problem file names a model that a third-party wheel installs (robosuite-models,
gymnasium, dm-control, example-robot-data; the test extra installs them, nothing is
downloaded and nothing is copied into this repository).  For each robot:

* our inverse dynamics equals MuJoCo's ``mj_inverse`` on the same compiled model (equality
  constraints and contacts off, frictionloss off where the problem ignores it) to 1e-9;
* the modified Newton method converges on the documented problem;
* the optimum gets the validation verdict PASS at the default 2 ms step.

The manipulator (fingers coupled by a tendon equality and driven through a fixed tendon) and
the Panda with its gripper (the URDF's finger mimic, a joint equality) also have their ∇J
and ∇²J checked against central differences.
"""

from __future__ import annotations

import time
import tomllib

import mujoco
import numpy as np
import pytest
from ci_require import require

from lienewton import dynamics, solvers
from lienewton.dynamics.build import build
from lienewton.harness.validation import validate as validation
from lienewton.models.mjcf import compile_source
from lienewton.models.problem import load_problem, robot_problems

ROBOTS = {p.stem: p for p in robot_problems()}
# the distribution that ships each robot (its problem's ``mjcf = "package:DIST/..."``)
DIST = {
    name: tomllib.loads(path.read_text())["mjcf"].removeprefix("package:").split("/")[0]
    for name, path in ROBOTS.items()
}
ARMS = ("arx5", "vx300s", "z1", "yumi", "jaco", "pusher", "ur5_urdf", "panda_urdf")


def _require(name: str) -> None:
    require(DIST[name])  # pip install -e '.[robots]'; CI's test extra has them (fails there)


@pytest.fixture(scope="module")
def solved():
    """name -> (built problem, Newton result, wall time), solved once per module."""
    cache = {}

    def get(name):
        if name not in cache:
            _require(name)
            built = build(load_problem(ROBOTS[name]))
            t0 = time.perf_counter()
            result = solvers.minimize(built.objective, method="newton", tol=1e-6,
                                      criterion="relative")  # fmt: skip
            cache[name] = (built, result, time.perf_counter() - t0)
        return cache[name]

    return get


def test_the_robot_problems_span_two_sources_and_six_arms():
    assert set(ARMS) <= set(ROBOTS)
    assert len({DIST[a] for a in ARMS}) >= 2


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_inverse_dynamics_matches_mj_inverse(name):
    _require(name)
    built = build(load_problem(ROBOTS[name]))
    model = built.model
    m = compile_source(model.source, ignore=built.problem.ignore)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    if "frictionloss" in built.problem.ignore:
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    T = 8
    lo = np.where(model.limited, model.range[:, 0], -np.pi)
    hi = np.where(model.limited, model.range[:, 1], np.pi)
    q = rng.uniform(np.maximum(lo, -3), np.minimum(hi, 3), (T, model.n))
    qd, qdd = rng.normal(size=(2, T, model.n))
    tau = dynamics.inverse_dynamics(model, q, qd, qdd)
    worst = 0.0
    for s in range(T):
        d.qpos[:], d.qvel[:], d.qacc[:] = q[s], qd[s], qdd[s]
        mujoco.mj_inverse(m, d)
        ref = d.qfrc_inverse
        worst = max(worst, float(np.abs(tau[s] - ref).max() / max(np.abs(ref).max(), 1.0)))
    assert worst <= 1e-9


# Replay step per robot where the default 2 ms is not stable for RK4 (MuJoCo integrates
# damping explicitly with RK4): pr2's damping 100 N·m·s/rad on armature 0.1 kg·m² is a 1 ms
# time constant (measured: 2.98 rad of drift at 2 ms, 2.1e-8 rad at 1 ms).
TIMESTEP = {"pr2": 1e-3, "pr2_fast": 1e-3}  # pr2_fast: the same arm in 0.4 s (docs/limits.md)
# The manipulator's fingers (about 3e-6 kg·m² behind damping 0.5) are a 6 µs time constant:
# RK4 diverges at every step tried (0.1–2 ms, measured), so only its plan's consistency with
# MuJoCo's equations (equality Jacobian, tendon moments) is checked, not its rollout.
NO_ROLLOUT = {"manipulator"}
# The under-actuated swing-ups (issue 24): their solves, their verdicts (the acrobot's plan
# needs more than its motor's 2 N·m, the double pendulum is not resolved at 128 spans)
# and their figures are tests/test_underactuated_solves.py's.
UNDERACTUATED = {"acrobot", "cartpole", "double_pendulum"}


@pytest.mark.parametrize("name", sorted(set(ROBOTS) - NO_ROLLOUT - UNDERACTUATED))
@pytest.mark.slow
def test_newton_converges_and_the_replay_passes(name, solved):
    built, result, wall = solved(name)
    assert result.status == solvers.Status.CONVERGED, result.message
    v = validation.validate(built, result.x, TIMESTEP.get(name, validation.DEFAULT_TIMESTEP))
    print(f"{name}: newton {result.nit} iterations, {wall:.3f} s, J = {result.fun:.8g}; "
          + "; ".join(v.lines()[-3:]))  # fmt: skip
    assert v.verdict == "pass", v.verdict_line()
    # an arm's optimum may drift open loop (arx5: 1.07e-3 rad at 2 ms, measured); the
    # windowed replay, restarted from the plan every 0.1 s, then carries the 1e-3 target
    windowed = v.windowed.window_defect if v.windowed is not None else np.inf
    assert min(v.replay.max_error.max(), windowed) <= 1e-3


def test_manipulator_plan_satisfies_mujocos_equations(solved):
    """Tendon-coupled fingers driven through a fixed tendon: forces and J agree with MuJoCo."""
    built, result, _ = solved("manipulator")
    assert result.status == solvers.Status.CONVERGED, result.message
    assert validation._residual(built, result.x) <= 1e-9
    J = built.objective.fun(result.x)
    assert abs(validation.mujoco_cost(built, result.x) - J) <= 1e-6 * J


@pytest.mark.parametrize("name", ["manipulator", "panda_urdf"])
def test_coupled_robot_derivatives_match_central_differences(name):
    """manipulator: tendon equality (thumb–finger), fixed-tendon actuator, holds; Panda: the
    URDF's finger mimic as a joint equality, fingers driven redundantly.  ∇J, ∇²J exact."""
    _require(name)
    obj = build(load_problem(ROBOTS[name])).objective
    _check_derivatives(obj, obj.x0 + 0.05 * np.random.default_rng(1).normal(size=obj.n))


def _check_derivatives(obj, x, h: float = 1e-6) -> None:
    """∇J and ∇²J at x against central differences of J and ∇J, 1e-6 relative (Frobenius)."""
    g, H = obj.grad(x)[1], obj.hess(x)[2].to_dense()
    E = np.eye(x.size)
    g_fd = np.array([(obj.fun(x + h * e) - obj.fun(x - h * e)) / (2 * h) for e in E])
    H_fd = np.array([(obj.grad(x + h * e)[1] - obj.grad(x - h * e)[1]) / (2 * h) for e in E])
    assert np.linalg.norm(g - g_fd) <= 1e-6 * np.linalg.norm(g)
    assert np.linalg.norm(H - H_fd) <= 1e-6 * np.linalg.norm(H)


def _panda_with_gripper_drive(tmp_path):
    """example-robot-data's Panda URDF with its gripper as a tendon-driven, mimic-coupled
    hand: the URDF's finger <mimic> (a joint equality) stays, and MjSpec adds the drive that
    MJCF Panda models use: position servos on the seven arm joints (general, gain kp, bias
    (0, −kp, −kv)) and one on a fixed tendon over both fingers.  The gains and force ranges
    are this test's choice (arm kp 200 N·m/rad or 100 on the wrist, kv 20; fingers kp 100
    N/m, kv 10; forceranges ±87 N·m, ±12 on the wrist, ±70 N on the hand)."""
    from lienewton.models import mjcf_compile

    _require("panda_urdf")
    src = str(load_problem(ROBOTS["panda_urdf"]).mjcf)
    spec = mujoco.MjSpec.from_file(src)
    mjcf_compile.strip_missing_meshes(spec, src)
    split = spec.add_tendon(name="split")
    split.wrap_joint("panda_finger_joint1", 0.5)
    split.wrap_joint("panda_finger_joint2", 0.5)
    drives = [(f"panda_joint{k}", mujoco.mjtTrn.mjTRN_JOINT, 200.0 if k < 5 else 100.0, 20.0,
               87.0 if k < 5 else 12.0) for k in range(1, 8)]  # fmt: skip
    drives.append(("split", mujoco.mjtTrn.mjTRN_TENDON, 100.0, 10.0, 70.0))
    for target, trn, kp, kv, limit in drives:
        a = spec.add_actuator(name=f"servo_{target}", target=target, trntype=trn)
        a.gaintype, a.biastype = mujoco.mjtGain.mjGAIN_FIXED, mujoco.mjtBias.mjBIAS_AFFINE
        a.gainprm[0] = kp
        a.biasprm[:3] = [0.0, -kp, -kv]
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.forcerange = [-limit, limit]
    (tmp_path / "panda_hand.xml").write_text(spec.to_xml())
    toml = ROBOTS["panda_urdf"].read_text().split("\n", 1)[1]
    lines = [ln for ln in toml.splitlines() if not ln.startswith(("mjcf", "name"))]
    path = tmp_path / "panda_hand.toml"
    path.write_text('name = "panda_hand"\nmjcf = "panda_hand.xml"\n' + "\n".join(lines) + "\n")
    return build(load_problem(path))


@pytest.mark.slow
def test_panda_with_a_tendon_driven_mimic_gripper(tmp_path):
    """The finger coupled through the joint equality and driven through the fixed tendon by a
    position servo: exact derivatives, Newton, and a torque replay that applies the planned
    forces (the servo replay, from the planned state, is reported beside it)."""
    built = _panda_with_gripper_drive(tmp_path)
    obj = built.objective
    assert built.actuated_names[-1] == "servo_split" and obj.d == 8  # finger2 follows finger1
    assert [a.kind for a in built.model.actuators] == ["general"] * 8  # kv: velocity bias too
    _check_derivatives(obj, obj.x0 + 0.02 * np.random.default_rng(2).normal(size=obj.n))
    result = solvers.minimize(obj, method="newton", tol=1e-6, criterion="relative")
    assert result.status == solvers.Status.CONVERGED, result.message
    v = validation.validate(built, result.x)
    print(f"panda_hand: newton {result.nit} iterations, J = {result.fun:.8g}; "
          + "; ".join(v.lines()[-4:]))  # fmt: skip
    assert v.verdict == "pass", v.verdict_line()
    assert v.replay_servo is not None
