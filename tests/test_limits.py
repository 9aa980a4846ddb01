"""Actuator and joint limits (dynamics/limits.py, the [limits] keys, the loader's data).

* A servo's ctrl row and the force row, solved for the force at ctrl = lo and ctrl = hi at
  random states, equal MuJoCo's ``actuator_force`` with ctrl set to lo and hi (so gain,
  bias, the sign of the gain, the length and velocity of the transmission and the order of
  MuJoCo's clamps are all as MuJoCo applies them), on Hypothesis trees with random motors,
  position, velocity and general servos; the rows exist exactly where MuJoCo compiled
  ``ctrllimited`` / ``forcelimited`` (``ctrllimited="false"``, autolimits, the clampctrl
  flag).
* ``[limits] actuators`` / ``joints``: "hard" makes rows (and no penalty), "soft" is the
  pre-constraint penalty, "off" neither; the bundled paper problems declare no limits, so
  all three give J, ∇J and ∇²J bit for bit equal and no constraints.
* ``[limits] margin`` tightens the rows, not the limits the between-node check uses.
* URDF ``<limit velocity>`` reaches ``Model.velocity_limit``.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_constraints import actuated_xml

from lienewton.dynamics import limits
from lienewton.dynamics.build import build
from lienewton.dynamics.outputs import stage_outputs
from lienewton.models.errors import ProblemError
from lienewton.models.mjcf import load_mjcf
from lienewton.models.problem import load_problem, parse_problem, robot_problems
from randmodels import tree_spec

ROOT = Path(__file__).resolve().parents[1]

# -- against MuJoCo's actuator_force --------------------------------------------------


def _solve_force(rows, lay, k, q, qd, target):
    """The u_k at which each of ``rows`` (the ctrl rows of actuator k) equals ``target``."""
    n = lay.n
    Kq, Kqd = rows[:, lay.q(0) : lay.q(0) + n], rows[:, lay.qd(0) : lay.qd(0) + n]
    return (target - rows[:, -1] - Kq @ q - Kqd @ qd) / rows[:, k]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tree_spec(min_bodies=1, max_bodies=4, max_joints_per_body=2), st.integers(0, 2**32 - 1),
       st.booleans())  # fmt: skip
def test_ctrl_and_force_rows_give_mujocos_actuator_force(spec, seed, clamp_off):
    rng = np.random.default_rng(seed)
    xml, _, _ = actuated_xml(spec, rng)
    if clamp_off:  # <flag clampctrl="disable"/>: MuJoCo applies no ctrlrange at all
        xml = xml.replace('<flag contact="disable"', '<flag clampctrl="disable" contact="disable"')
    m = mujoco.MjModel.from_xml_string(xml)
    model = load_mjcf(xml)
    # a tree without couplings: the plain outputs layout of its actuator forces
    from lienewton.dynamics.coupled import CoupledTreeTorques

    lay = stage_outputs(CoupledTreeTorques(model)).layout
    names = [a.name for a in model.actuators]
    rows = limits.actuator_rows(model, lay, names, 0.0, "test")
    ctrl_rows = {lab.split("'")[1]: i for i, lab in enumerate(rows.labels) if " ctrl in " in lab}
    force_rows = {lab.split("'")[1]: i for i, lab in enumerate(rows.labels) if " force in " in lab}
    clamp = not clamp_off
    for k, name in enumerate(names):
        assert (name in ctrl_rows) == bool(m.actuator_ctrllimited[k] and clamp)
        assert (name in force_rows) == bool(m.actuator_forcelimited[k])
    d = mujoco.MjData(m)
    KK = np.concatenate([rows.K, rows.k0[:, None]], axis=1)
    for _ in range(4):
        q = rng.uniform(-1, 1, m.nq)
        qd = rng.uniform(-2, 2, m.nv)
        for k, name in enumerate(names):
            if name not in ctrl_rows:
                continue
            i = ctrl_rows[name]
            lo, hi = rows.lower[i], rows.upper[i]
            assert (lo, hi) == tuple(m.actuator_ctrlrange[k])
            u = _solve_force(KK[[i, i]], lay, lay.u(k), q, qd, np.array([lo, hi]))
            if name in force_rows:  # MuJoCo clamps the force last: forcerange wins
                j = force_rows[name]
                u = np.clip(u, rows.lower[j], rows.upper[j])
            for ctrl, want in zip((lo, hi), u, strict=True):
                d.qpos[:], d.qvel[:] = q, qd
                d.ctrl[:] = 0.0
                d.ctrl[k] = ctrl
                mujoco.mj_forward(m, d)
                got = d.actuator_force[k]
                assert got == pytest.approx(want, rel=1e-12, abs=1e-12), (name, ctrl)


# -- modes --------------------------------------------------------------------------------

_SERVO_ARM = """<mujoco model="servo_arm">
  <compiler angle="degree"/>
  <option gravity="0 0 -9.81"><flag contact="disable"/></option>
  <worldbody>
    <body name="link1">
      <joint name="shoulder" axis="0 -1 0"/>
      <inertial pos="0.5 0 0" mass="1" diaginertia="1e-6 0.0833 0.0833"/>
      <body name="link2" pos="1 0 0">
        <joint name="elbow" axis="0 -1 0"/>
        <inertial pos="0.5 0 0" mass="1" diaginertia="1e-6 0.0833 0.0833"/>
        <site name="tip" pos="1 0 0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="m_shoulder" joint="shoulder" gear="2" ctrlrange="-6 6" forcerange="-10 10"/>
    <position name="p_elbow" joint="elbow" kp="30" kv="2" ctrlrange="-1 2"/>
  </actuator>
</mujoco>
"""


def servo_arm(tmp_path, **extra):
    path = tmp_path / "servo_arm.xml"
    path.write_text(_SERVO_ARM)
    data = {
        "mjcf": str(path), "t_f": 1.0, "start": {"shoulder": -90.0, "elbow": 0.0},
        "end": {"shoulder": 0.0, "elbow": 90.0}, "spline": {"control_points": 7},
        "quadrature": {"points_per_span": 4},
    }  # fmt: skip
    data.update(extra)
    return build(parse_problem(data, str(path), base=tmp_path))


def test_actuator_modes(tmp_path):
    hard = servo_arm(tmp_path)
    obj = hard.objective
    labels = {obj.constraints.label(i).split(" at t")[0] for i in range(obj.constraints.m)}
    assert labels == {"actuator 'm_shoulder' ctrl in [-6, 6]", "actuator 'p_elbow' ctrl in [-1, 2]",
                      "actuator 'm_shoulder' force in [-10, 10]"}  # fmt: skip
    assert obj.cost.quadratic  # the MJCF's limits are rows, not also a penalty
    soft = servo_arm(tmp_path, limits={"actuators": "soft"}).objective
    assert soft.constraints is None
    # the penalty as before the constraints: forcerange ∩ gain·ctrlrange for the motor,
    # nothing for the servo (its ctrl bound moves with the state)
    np.testing.assert_array_equal(soft.cost.lower, [-6.0, -np.inf])
    np.testing.assert_array_equal(soft.cost.limits, [6.0, np.inf])
    off = servo_arm(tmp_path, limits={"actuators": "off"}).objective
    assert off.constraints is None and off.cost.quadratic
    x = obj.x0 + 0.1
    assert obj.fun(x) == off.fun(x)  # the rows leave J alone


def test_ctrl_row_of_a_position_servo_is_its_command(tmp_path):
    """The row's value is the ctrl MuJoCo needs: (u + kp q + kv q̇)/kp for the elbow."""
    built = servo_arm(tmp_path)
    obj = built.objective
    cons = obj.constraints
    x = obj.x0 + 0.05
    t = obj.quad.t
    q, qd, _ = obj.joint_states(x, t)
    u = obj.torques(x, t)
    c = cons.values(x).reshape(t.size, -1)
    i = [cons.label(r).startswith("actuator 'p_elbow' ctrl") for r in range(3)].index(True)
    np.testing.assert_allclose(c[:, i], (u[:, 1] + 30 * q[:, 1] + 2 * qd[:, 1]) / 30,
                               rtol=1e-13, atol=1e-14)  # fmt: skip


@pytest.mark.parametrize("name", ["two_link", "closed_chain", "rower", "rower_ranges"])
def test_bundled_problems_unchanged_by_the_limit_modes(name):
    """No bundled paper problem declares a limit: every mode gives no constraints and the
    same J, ∇J and ∇²J bit for bit (the pre-constraint code path is the "off" one)."""
    p = load_problem(name)
    base = build(p).objective
    assert base.constraints is None
    rng = np.random.default_rng(0)
    xs = [base.x0 + 0.05 * rng.standard_normal(base.n) for _ in range(2)]
    for a, j in [("off", "off"), ("soft", "soft"), ("hard", "off"), ("off", "hard")]:
        other = build(p.replace(limits_actuators=a, limits_joints=j)).objective
        assert other.constraints is None
        for x in xs:
            assert base.fun(x) == other.fun(x)
            f, g, H = base.hess(x)
            f2, g2, H2 = other.hess(x)
            assert f == f2 and np.array_equal(g, g2) and np.array_equal(H.ab, H2.ab)
            assert np.array_equal(base.grad(x)[1], other.grad(x)[1])


def test_robots_get_their_mjcf_limits_as_rows():
    """A real arm (robosuite-models' ARX5: motors with ctrlrange ±50 N·m) is constrained by
    default, and "soft" gives the former penalty instead."""
    path = next(p for p in robot_problems() if p.stem == "arx5")
    try:
        p = load_problem(path)
    except ProblemError:
        pytest.skip("robosuite-models is not installed (pip install -e '.[robots]')")
    built = build(p)
    cons = built.objective.constraints
    assert cons is not None
    n_act = len(built.model.actuators)
    assert cons.m == built.objective.quad.t.size * n_act  # one ctrl row per actuator and node
    soft = build(p.replace(limits_actuators="soft")).objective
    assert soft.constraints is None and np.isfinite(soft.cost.limits).all()


def test_margin_tightens_the_rows_not_the_limits(tmp_path):
    built = servo_arm(tmp_path, limits={"margin": 0.1})
    rows, _ = built.objective.constraints.node_rows[0]
    i = rows.labels.index("actuator 'p_elbow' ctrl in [-1, 2]")
    assert (rows.limit_lower[i], rows.limit_upper[i]) == (-1.0, 2.0)
    assert rows.lower[i] == pytest.approx(-1 + 0.15) and rows.upper[i] == pytest.approx(2 - 0.15)
    assert limits.tighten(np.array([-np.inf]), np.array([4.0]), 0.25)[1][0] == 3.0


def test_user_force_and_velocity_limits(tmp_path):
    built = servo_arm(tmp_path, limits={"actuators": "off", "force": {"elbow": [-3.0, 4.0],
                      "m_shoulder": 7.0}, "velocity": {"shoulder": 90.0}})  # fmt: skip
    cons = built.objective.constraints
    labels = {cons.label(i).split(" at t")[0] for i in range(cons.m)}
    assert labels == {
        "actuator 'p_elbow' (joint 'elbow') force in [-3, 4] ([limits.force])",
        "actuator 'm_shoulder' force in [-7, 7] ([limits.force])",
        f"joint 'shoulder' velocity in [{-np.pi / 2:.6g}, {np.pi / 2:.6g}] rad/s",
    }
    with pytest.raises(ProblemError, match=r"key 'limits.force.wrist': no such actuator or joint"):
        servo_arm(tmp_path, limits={"force": {"wrist": 1.0}})
    with pytest.raises(ProblemError, match=r"key 'limits.velocity.wrist': no such joint"):
        servo_arm(tmp_path, limits={"velocity": {"wrist": 1.0}})


@pytest.mark.parametrize("limits_table, message", [
    ({"actuators": "hrad"}, r"key 'limits.actuators': got 'hrad', expected one of"),
    ({"joints": 1}, r"key 'limits.joints': got 1, expected one of"),
    ({"margin": 1.0}, r"key 'limits.margin': got 1.0, expected a fraction in \[0, 1\)"),
    ({"margin": -0.1}, r"key 'limits.margin': got -0.1, expected a fraction"),
    ({"force": {"elbow": 0.0}}, r"key 'limits.force.elbow': got 0.0, expected a positive"),
    ({"force": {"elbow": [2.0, 1.0]}}, r"key 'limits.force.elbow': got \[2.0, 1.0\], expected "
                                       "lower < upper"),
    ({"velocity": {"elbow": "fast"}}, r"key 'limits.velocity.elbow': got 'fast'"),
    ({"speed": {}}, r"unknown key 'speed' in \[limits\]"),
])  # fmt: skip
def test_limits_keys_are_checked(tmp_path, limits_table, message):
    with pytest.raises(ProblemError, match=message) as info:
        servo_arm(tmp_path, limits=limits_table)
    assert "servo_arm.xml" in str(info.value) and "\n" not in str(info.value)


def test_urdf_velocity_limits_reach_the_model():
    p = next(p for p in robot_problems() if p.stem == "panda_urdf")
    try:
        problem = load_problem(p)
    except ProblemError:
        pytest.skip("example-robot-data is not installed")
    model = load_mjcf(problem.mjcf)
    import xml.etree.ElementTree as ET

    urdf = {j.get("name"): float(j.find("limit").get("velocity"))
            for j in ET.parse(problem.mjcf).getroot().iter("joint")
            if j.find("limit") is not None}  # fmt: skip
    for j, name in enumerate(model.joint_names):
        assert model.velocity_limit[j] == urdf[name]
    assert np.isinf(load_mjcf(load_problem("two_link").mjcf).velocity_limit).all()
    # [limits] joints = "hard" (the default) makes them rows, "off" drops them
    built = build(problem)
    cons = built.objective.constraints
    assert any("panda_joint4' velocity in [-2.175, 2.175] rad/s" in cons.label(i)
               for i in range(cons.m))  # fmt: skip
    assert build(problem.replace(limits_joints="off")).objective.constraints is None


def test_validate_follows_the_clampctrl_flag(tmp_path):
    """With ``<flag clampctrl="disable"/>`` MuJoCo clamps no ctrl: the plan has no ctrl row
    (above) and the replay's clamp check none either, so a plan beyond the ctrlrange that
    MuJoCo applies as planned passes; with the flag on the same range is a hard row."""
    from lienewton.harness.validation import validate
    from lienewton.solvers import minimize

    src = (ROOT / "models" / "two_link.xml").read_text()
    limited = src.replace('<motor name="elbow" joint="elbow" gear="1"/>',
                          '<motor name="elbow" joint="elbow" gear="1" ctrllimited="true" '
                          'ctrlrange="-5 5"/>')  # fmt: skip
    assert limited != src
    off = limited.replace('<flag contact="disable"/>',
                          '<flag contact="disable" clampctrl="disable"/>')  # fmt: skip
    assert off != limited
    toml = (ROOT / "models" / "two_link.toml").read_text()
    for name, xml in (("off", off), ("on", limited)):
        (tmp_path / f"{name}.xml").write_text(xml)
        (tmp_path / f"{name}.toml").write_text(
            toml.replace('mjcf = "two_link.xml"', f'mjcf = "{name}.xml"'))
    built = build(load_problem(tmp_path / "off.toml"))
    assert built.objective.constraints is None  # nothing to keep: MuJoCo clamps nothing
    r = minimize(built.objective, method="newton")
    elbow = built.objective.torques(r.x, built.objective.quad.t)[:, 1]
    assert r.success and np.abs(elbow).max() > 5  # beyond the ctrlrange MuJoCo ignores
    v = validate.validate(built, r.x)
    assert v.clamps == () and v.verdict == "pass", v.verdict
    on = build(load_problem(tmp_path / "on.toml")).objective
    assert on.constraints is not None
    assert {on.constraints.label(i).split(" at t")[0] for i in range(on.constraints.m)} == {
        "actuator 'elbow' ctrl in [-5, 5]"}
