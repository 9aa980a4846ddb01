"""Hard actuator limits on third-party robots (issue 19's proofs), end to end.

* **The Panda as the ecosystem drives it.**  example-robot-data's Panda URDF (as
  ``models/robots/panda_urdf.toml``) with the drive MuJoCo Menagerie's
  ``franka_emika_panda/panda.xml`` gives it, added here with MjSpec: position servos on the
  seven joints (``general``, gain kp, bias (0, −kp, −kv); kp 4500/4500/3500/3500/2000/2000/
  2000, kv = kp/10, ``ctrlrange`` = the joint's range, ``forcerange`` ±87 N·m on joints 1–4
  and ±12 on 5–7), the joints' armature 0.1 kg·m² and damping 1 N·m·s/rad, and a
  tendon-driven gripper (a fixed tendon ``split`` over both fingers, coefficients 0.5, gain
  0.01568627451, bias (0, −100, −10), ``ctrlrange`` 0–255, ``forcerange`` ±100 N; the URDF's
  finger mimic stays a joint equality).  A 1.5 s motion whose unconstrained plan
  (``[limits] actuators = "off"``) commands joint 6's servo 0.15 rad below its ``ctrlrange``
  (3.9 % of it, and its force 0.96 N·m beyond ±12) gets FAIL; with the default hard limits
  its plan meets every row to 1e-6 at the nodes, has J ≥ the unconstrained J, and gets PASS.
  The between-node excess is printed.  17 control points: at 9 the between-node excess of
  the servo's ctrl (1.9e-3 rad, 5e-4 of its range) is, through kp = 2000, a 3.8 N·m clamp
  that moves the windowed replay 1.04e-3 rad (just over its 1e-3); ``[limits] margin =
  0.001`` cures it too (docs/limits.md).
* **Six third-party arms with an actuator limit active at the optimum**: the Panda above
  and five problem files of ``models/robots/`` (vx300s as shipped, whose ±1 N·m wrist
  binds; z1, yumi, pr2 and pusher moved faster: ``*_fast.toml``).  Each converges with the
  limit active, meets its rows to 1e-6, has
  J ≥ the unconstrained J, while the unconstrained plan leaves the limit by more than the
  clamping tolerance, and gets PASS.  The per-robot figures (the active limit, the
  violation, J unconstrained and constrained, outer and inner iterations, time and verdict)
  are printed.
* **A real robot's infeasible move**: the PR2's head tilt (damping 100 N·m·s/rad, a
  ±100 N·m motor) asked to turn 20° in 0.35 s needs at least b Δq / t_f = 99.7 N·m for the
  damping alone, plus gravity: ``solve`` ends ``infeasible``, exit 1.
"""

from __future__ import annotations

import json
import time
import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pytest
from ci_require import require

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness.cli.app import main
from lienewton.harness.validation import constraint_checks as cc
from lienewton.harness.validation import validate as V
from lienewton.models.problem import load_problem, robot_problems

ROBOTS = {p.stem: p for p in robot_problems()}
CTOL = 1e-6
# Menagerie's panda.xml (google-deepmind/mujoco_menagerie, franka_emika_panda/panda.xml):
# joint, kp, kv, forcerange
MENAGERIE_PANDA = (
    ("panda_joint1", 4500.0, 450.0, 87.0), ("panda_joint2", 4500.0, 450.0, 87.0),
    ("panda_joint3", 3500.0, 350.0, 87.0), ("panda_joint4", 3500.0, 350.0, 87.0),
    ("panda_joint5", 2000.0, 200.0, 12.0), ("panda_joint6", 2000.0, 200.0, 12.0),
    ("panda_joint7", 2000.0, 200.0, 12.0),
)  # fmt: skip
PANDA_START = (0.0, -45.0, 0.0, -135.0, 0.0, 90.0, 45.0)  # the "ready" pose, degrees
PANDA_END = (30.0, -20.0, 20.0, -30.0, 20.0, 120.0, 60.0)


def _require(name: str) -> None:
    """pip install -e '.[robots]'; CI's test extra has them (fails there without)."""
    dist = tomllib.loads(ROBOTS[name].read_text())["mjcf"].removeprefix("package:")
    require(dist.split("/")[0])


def _solve(obj, x0=None):
    t0 = time.perf_counter()
    r = solvers.minimize(obj, method="newton", x0=x0, tol=1e-6, criterion="relative")
    return r, time.perf_counter() - t0


def _active(obj, x, tol: float = 1e-5) -> list[str]:
    """The labels (without their times) of the rows within ``tol`` of a bound."""
    cons = obj.constraints
    c = cons.values(x)
    rows = np.flatnonzero((c >= cons.upper - tol) | (c <= cons.lower + tol))
    return sorted({cons.label(i).split(" at t = ")[0] for i in rows})


def _relative_clamp(built, x) -> float:
    """The plan's largest ctrl or force excess at the nodes, relative to its range."""
    return cc.clamp_relative_excess(V.plan_limits(built, x))[0]


# -- the Panda with Menagerie's drive ----------------------------------------------------------


def panda_servo_problem(folder: Path, control_points: int = 17, extra: str = "") -> Path:
    """Write ``panda_servo.xml`` (example-robot-data's Panda with Menagerie's drive, module
    docstring) and ``panda_servo.toml`` (the 1.5 s motion) into ``folder``; returns the
    TOML.  docs/limits.md's before/after figures are of this problem."""
    from lienewton.models import mjcf_compile

    src = str(load_problem(ROBOTS["panda_urdf"]).mjcf)
    spec = mujoco.MjSpec.from_file(src)
    mjcf_compile.strip_missing_meshes(spec, src)
    base = spec.compile()
    split = spec.add_tendon(name="split")
    split.wrap_joint("panda_finger_joint1", 0.5)
    split.wrap_joint("panda_finger_joint2", 0.5)

    def servo(name, target, trn, gain, kp, kv, ctrl, force):
        a = spec.add_actuator(name=name, target=target, trntype=trn)
        a.gaintype, a.biastype = mujoco.mjtGain.mjGAIN_FIXED, mujoco.mjtBias.mjBIAS_AFFINE
        a.gainprm[0] = gain
        a.biasprm[:3] = [0.0, -kp, -kv]
        a.ctrllimited = a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.ctrlrange, a.forcerange = list(ctrl), [-force, force]

    for k, (joint, kp, kv, force) in enumerate(MENAGERIE_PANDA):
        j = spec.joint(joint)
        j.armature, j.damping = 0.1, [1.0, 0.0, 0.0]  # Menagerie's joint defaults
        rng = base.jnt_range[mujoco.mj_name2id(base, mujoco.mjtObj.mjOBJ_JOINT, joint)]
        servo(f"actuator{k + 1}", joint, mujoco.mjtTrn.mjTRN_JOINT, kp, kp, kv, rng, force)
    # the gripper: ctrl 0–255 mapped onto the fingers' 0–0.04 m (Menagerie: 0.04·100/255)
    servo("actuator8", "split", mujoco.mjtTrn.mjTRN_TENDON, 0.01568627451, 100.0, 10.0,
          (0.0, 255.0), 100.0)  # fmt: skip
    (folder / "panda_servo.xml").write_text(spec.to_xml())
    poses = "".join(f"panda_joint{i + 1} = {{}}\n" for i in range(7))
    path = folder / "panda_servo.toml"
    path.write_text(
        'name = "panda_servo"\nmjcf = "panda_servo.xml"\nt_f = 1.5\n\n[start]\n'
        + poses.format(*PANDA_START) + "panda_finger_joint1 = 0.01\n\n[end]\n"
        + poses.format(*PANDA_END) + "panda_finger_joint1 = 0.035\n\n[spline]\n"
        + f"control_points = {control_points}\n" + extra
    )  # fmt: skip
    return path


@pytest.mark.slow
def test_panda_with_menageries_servos_passes_with_hard_limits(tmp_path):
    _require("panda_urdf")
    path = panda_servo_problem(tmp_path)
    off = build(load_problem(path).replace(limits_actuators="off"))
    r_off, t_off = _solve(off.objective)
    assert r_off.status == solvers.Status.CONVERGED, r_off.message
    # the unconstrained plan commands a servo outside its ctrlrange, beyond the tolerance
    before = V.validate(off, r_off.x)
    leaves = [c for c in V.plan_limits(off, r_off.x) if c.kind == "ctrl"]
    assert leaves and _relative_clamp(off, r_off.x) > cc.RELATIVE_TOLERANCE
    assert before.verdict == "fail"
    hard = build(load_problem(path))
    r, t_hard = _solve(hard.objective)
    assert r.status == solvers.Status.CONVERGED, r.message
    assert r.constraint_violation <= CTOL
    active = _active(hard.objective, r.x)
    assert any(a.startswith("actuator") and " ctrl " in a for a in active)
    assert r.fun >= r_off.fun
    after = V.validate(hard, r.x)
    check = after.constraint_check
    assert check.node_violation <= CTOL
    print(f"panda_servo before: J = {r_off.fun:.10g} ({r_off.nit} iterations, {t_off:.2f} s); "
          + "; ".join(c.line() for c in leaves) + f"; {before.verdict_line()}")  # fmt: skip
    print(f"panda_servo after: J = {r.fun:.10g} ({r.nit} inner, {r.outer_iterations} outer, "
          f"{t_hard:.2f} s), violation {r.constraint_violation:.2e}, active {active}; "
          f"{check.line()}; {after.verdict_line()}")  # fmt: skip
    assert after.verdict == "pass", after.verdict_line()


# -- six arms -------------------------------------------------------------------------------

# problem -> the actuator whose limit binds (measured: the unconstrained optimum needs 1.1 to
# 3.9 times its range; the problem files' comments)
ARMS = {
    "vx300s": "right/wrist_angle",
    "z1_fast": "torq_j6",
    "yumi_fast": "yumi_actuator_1_",
    "pr2_fast": "head_tilt_actuator",
    "pusher_fast": "actuator0",
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(ARMS))
def test_arm_with_an_active_actuator_limit_passes(name):
    _require(name)
    problem = load_problem(ROBOTS[name])
    off = build(problem.replace(limits_actuators="off"))
    r_off, _ = _solve(off.objective)
    assert r_off.status == solvers.Status.CONVERGED, r_off.message
    leaves = _relative_clamp(off, r_off.x)
    built = build(problem)
    r, wall = _solve(built.objective)
    assert r.status == solvers.Status.CONVERGED, r.message
    assert r.constraint_violation <= CTOL
    active = [a for a in _active(built.objective, r.x) if a.startswith("actuator")]
    assert any(ARMS[name] in a for a in active), active
    assert r.fun >= r_off.fun * (1 - 1e-12)
    v = V.validate(built, r.x)
    print(f"{name}: active {active}; violation {r.constraint_violation:.2e}; J unconstrained "
          f"{r_off.fun:.8g} (its plan leaves the limit by {leaves:.3g} of the range), "
          f"constrained {r.fun:.8g}; {r.outer_iterations} outer, {r.nit} inner iterations, "
          f"{wall:.2f} s (loaded machine); between nodes {v.constraint_check.relative:.2g} of "
          f"the range; {v.verdict_line()}")  # fmt: skip
    assert leaves > cc.RELATIVE_TOLERANCE  # without the rows the plan leaves its hardware
    assert v.verdict == "pass", v.verdict_line()


@pytest.mark.slow
def test_pr2_head_tilt_too_fast_ends_infeasible(capsys, tmp_path):
    _require("pr2_fast")
    path = tmp_path / "pr2_faster.toml"
    path.write_text(ROBOTS["pr2_fast"].read_text().replace("t_f = 0.4", "t_f = 0.35"))
    b, dq, t_f = 100.0, np.deg2rad(20.0), 0.35
    code = main(["solve", str(path), "--json"])
    rec = json.loads(capsys.readouterr().out)
    with capsys.disabled():
        print(f"pr2 head tilt 20° in 0.35 s: the damping alone needs b Δq / t_f = "
              f"{b * dq / t_f:.4g} N·m of the ±100, gravity more; "
              f"{rec['status']}, violation {rec['constraint_violation']:.3g} "
              f"({rec['worst_constraint']})")  # fmt: skip
    assert b * dq / t_f > 99.0
    assert code == 1 and rec["status"] == "infeasible" and rec["converged"] is False
    assert "head_tilt" in rec["worst_constraint"]
