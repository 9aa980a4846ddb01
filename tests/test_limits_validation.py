"""The validation of constrained plans (issue 19 §4) on the two-link arm, and its peers.

* **Between the nodes.**  The two-link with MuJoCo ``forcerange`` ±9.7 N·m on both motors
  (a copy of ``two_link.xml``), solved with the default hard limits from the unconstrained
  optimum at m = 12, 24 and 48 control points: the validation's grid excess equals the one
  computed from MuJoCo's own ``mj_inverse`` at the same times (an engine we did not write),
  shrinks with m, stays below the 1 % tolerance of its range, and the verdict is PASS,
  although MuJoCo does clamp the force between the nodes in the replay (a count of clamps
  would have failed it).  The figures are printed (they justify the tolerance: the
  docstring of ``harness/validation/constraint_checks.py``).
* **A plan that leaves its hardware fails.**  The same arm with the limits off
  (``[limits] actuators = "off"``) needs more than ±9.7 N·m: ``clamped`` fails, far above
  the tolerance, and J is below the constrained J.
* **The criteria in the CLI.**  ``validate --json`` carries ``constraint_violation``,
  ``clamped`` with their thresholds and the ``constraints`` block; a threshold given with
  ``--threshold`` decides.
* **Infeasible.**  A hinge behind damping b asked to move Δq in t_f at rest at both ends
  needs ∫u dt = b Δq, so max|u| ≥ b Δq / t_f: with a forcerange of 0.8 × that, ``solve``
  ends ``infeasible`` (exit 1, never ``converged``); with 2 × it converges.
* **CasADi + IPOPT on the same nodes** (``harness/bench/casadi_peer.py``): the two-link
  with hard torque limits |u| ≤ 9.7 N·m (``[limits.force]``) reaches the same J to 1e-8
  relative with the same active set; the multipliers have the convention's signs (λ ≥ 0 on
  an upper bound, ≤ 0 on a lower one, 0 off the bounds) in both and agree; the peer's
  expanded and mapped forms give the same rows as ours.  Also with position servos, whose
  ctrl rows depend on the state (q, q̇).
* **Targets by MuJoCo.**  The validation's plan target error (``mj_kinematics``) equals
  our kinematics' to 1e-9 on the two-link's tip.
"""

from __future__ import annotations

import json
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
from lienewton.models.problem import load_problem

MODELS = Path(__file__).resolve().parents[1] / "models"
TWO_LINK_XML = (MODELS / "two_link.xml").read_text()
TWO_LINK_TOML = (MODELS / "two_link.toml").read_text()
LIMIT = 9.7
CTOL = 1e-6


def _two_link(tmp_path: Path, name: str, motor: str) -> Path:
    """A copy of two_link.toml on a copy of two_link.xml whose motors read ``motor`` (the
    attributes after gear="1")."""
    xml = TWO_LINK_XML
    for j in ("shoulder", "elbow"):
        xml = xml.replace(f'<motor name="{j}" joint="{j}" gear="1"/>',
                          f'<motor name="{j}" joint="{j}" gear="1" {motor}/>')  # fmt: skip
    (tmp_path / f"{name}.xml").write_text(xml)
    toml = TWO_LINK_TOML.replace('mjcf = "two_link.xml"', f'mjcf = "{name}.xml"')
    path = tmp_path / f"{name}.toml"
    path.write_text(toml.replace('name = "two_link"', f'name = "{name}"'))
    return path


@pytest.fixture(scope="module")
def limited(tmp_path_factory) -> Path:
    return _two_link(tmp_path_factory.mktemp("fr"), "two_link_fr",
                     f'forcerange="-{LIMIT} {LIMIT}" forcelimited="true"')  # fmt: skip


def _newton(obj, x0=None, **kw):
    kw = {"tol": 1e-6, "criterion": "relative", **kw}
    return solvers.minimize(obj, method="newton", x0=x0, **kw)


def _unconstrained_optimum(m: int) -> np.ndarray:
    """The bundled two-link's optimum at m control points: the start of the constrained runs
    (from the default guess at m = 48 the augmented Lagrangian ended a false `infeasible`;
    tests/test_limits_two_link.py)."""
    obj = build(load_problem("two_link").replace(control_points=m)).objective
    return _newton(obj).x


def _mujoco_grid_excess(built, x, times) -> float:
    """max over times of max(|τ| − 9.7, 0), τ from MuJoCo's mj_inverse at the plan's states
    (gear-1 motors: the actuator force is the joint torque)."""
    m = mujoco.MjModel.from_xml_path(str(built.model.source))
    d = mujoco.MjData(m)
    q, qd, qdd = built.objective.joint_states(x, times)
    worst = 0.0
    for s in range(len(times)):
        d.qpos[:], d.qvel[:], d.qacc[:] = q[s], qd[s], qdd[s]
        mujoco.mj_inverse(m, d)
        worst = max(worst, float(np.max(np.abs(d.qfrc_inverse) - LIMIT)))
    return worst


@pytest.mark.parametrize("m", [12, 24, 48])
def test_between_node_excess_is_measured_and_passes_within_the_tolerance(limited, m):
    built = build(load_problem(limited).replace(control_points=m))
    obj = built.objective
    result = _newton(obj, _unconstrained_optimum(m))
    assert result.status == solvers.Status.CONVERGED, result.message
    assert result.constraint_violation <= CTOL
    v = V.validate(built, result.x)
    check = v.constraint_check
    # the same grid by MuJoCo's inverse dynamics: the rows' nodes and 10 × nodes + 1 times
    grid = np.concatenate([obj.quad.t, np.linspace(0, obj.spline.t_f, 10 * obj.quad.t.size
                                                   + 1)])  # fmt: skip
    ref = _mujoco_grid_excess(built, result.x, grid)
    assert check.grid_excess == pytest.approx(ref, rel=1e-9, abs=1e-12)
    assert check.relative == pytest.approx(ref / (2 * LIMIT), rel=1e-9, abs=1e-12)
    assert check.node_violation <= CTOL
    crit = {c.name: c for c in v.criteria}
    print(f"m = {m}: J = {result.fun:.10g}; between-node excess {check.grid_excess:.3g} N·m "
          f"({check.relative:.2g} of the 19.4 N·m range; {check.grid_label}); replay clamps "
          f"{[c.where for c in v.clamps]}, clamped {crit['clamped'].value:.2g}; "
          f"{v.verdict_line()}")  # fmt: skip
    assert 0 < check.relative <= cc.RELATIVE_TOLERANCE
    assert crit["constraint_violation"].passed and crit["clamped"].passed
    assert any(c.where != "plan" for c in v.clamps)  # MuJoCo clamps between the nodes ...
    assert v.verdict == "pass", v.verdict_line()  # ... within the tolerance


def test_between_node_excess_shrinks_with_the_control_points(limited):
    worst = []
    for m in (12, 24, 48):
        built = build(load_problem(limited).replace(control_points=m))
        result = _newton(built.objective, _unconstrained_optimum(m))
        worst.append(cc.check_plan(built, result.x).grid_excess)
    assert worst[0] > worst[1] > worst[2] > 0


def test_a_plan_that_leaves_its_hardware_fails_clamped(limited):
    built = build(load_problem(limited).replace(limits_actuators="off"))
    result = _newton(built.objective)
    assert result.status == solvers.Status.CONVERGED and built.objective.constraints is None
    v = V.validate(built, result.x)
    crit = {c.name: c for c in v.criteria}
    assert "constraint_violation" not in crit  # no hard constraint to check
    print(f"unconstrained: J = {result.fun:.10g}, clamped {crit['clamped'].value:.3g} of the "
          f"range; {v.verdict_line()}")  # fmt: skip
    assert not crit["clamped"].passed and crit["clamped"].value > 3 * cc.RELATIVE_TOLERANCE
    assert v.verdict == "fail"
    hard = build(load_problem(limited))
    constrained = _newton(hard.objective, result.x)
    assert constrained.status == solvers.Status.CONVERGED
    assert constrained.fun >= result.fun


def test_validate_json_carries_the_constraint_criteria(limited, capsys):
    assert main(["validate", str(limited), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    crit = {c["name"]: c for c in rec["criteria"]}
    assert crit["clamped"]["threshold"] == cc.RELATIVE_TOLERANCE
    assert crit["constraint_violation"]["threshold"] == cc.RELATIVE_TOLERANCE
    assert crit["constraint_violation"]["part"] == "consistency"
    assert "target_error" not in crit  # no target
    cons = rec["constraints"]
    assert cons["grid_factor"] == 10 and cons["node_violation"] <= CTOL
    assert cons["between_nodes_relative"] == crit["constraint_violation"]["value"]
    assert all("relative_excess" in c for c in rec["clamps"])
    assert rec["targets"] == []
    # a threshold below the between-node excess decides, as any other
    assert main(["validate", str(limited), "--threshold", "constraint_violation=1e-9"]) == 1
    last = capsys.readouterr().out.splitlines()[-1]
    assert last.startswith("verdict: FAIL: not consistent (") and "constraint violation" in last
    assert main(["validate", "two_link", "--json"]) == 0  # unconstrained: no such criterion
    rec = json.loads(capsys.readouterr().out)
    assert rec["constraints"] is None and "constraint_violation" not in {
        c["name"] for c in rec["criteria"]}  # fmt: skip


# -- infeasible ---------------------------------------------------------------------------------

DAMPED_XML = """<mujoco model="damped">
  <option gravity="0 0 0"/>
  <worldbody>
    <body name="rotor">
      <joint name="hinge" type="hinge" axis="0 0 1" damping="{b}"/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="drive" joint="hinge" gear="1" forcerange="-{f} {f}" forcelimited="true"/>
  </actuator>
</mujoco>
"""


def _damped(tmp_path: Path, f: float, b: float = 20.0, dq_deg: float = 90.0,
            t_f: float = 0.5) -> Path:  # fmt: skip
    (tmp_path / "damped.xml").write_text(DAMPED_XML.format(b=b, f=f))
    path = tmp_path / "damped.toml"
    path.write_text(f'name = "damped"\nmjcf = "damped.xml"\nt_f = {t_f}\n[start]\nhinge = 0.0\n'
                    f"[end]\nhinge = {dq_deg}\n[spline]\ncontrol_points = 9\n")  # fmt: skip
    return path


def test_a_move_a_damped_joint_cannot_make_in_time_ends_infeasible(tmp_path, capsys):
    """b = 20 N·m·s/rad, Δq = 90°, t_f = 0.5 s: at rest at both ends ∫u dt = I Δq̇ + b Δq =
    b Δq, so max|u| ≥ b Δq / t_f = 62.8 N·m.  A forcerange of ±0.8 × that is infeasible."""
    b, dq, t_f = 20.0, np.deg2rad(90.0), 0.5
    need = b * dq / t_f
    path = _damped(tmp_path, 0.8 * need)
    # the bound itself, on the unconstrained optimum (MuJoCo's mj_inverse)
    free = build(load_problem(path).replace(limits_actuators="off"))
    r0 = _newton(free.objective)
    assert np.abs(free.objective.torques(r0.x, free.objective.quad.t)).max() >= need
    code = main(["solve", str(path), "--json"])
    rec = json.loads(capsys.readouterr().out)
    with capsys.disabled():
        print(f"need {need:.4g} N·m, limit {0.8 * need:.4g}: {rec['status']}, violation "
              f"{rec['constraint_violation']:.3g} N·m ({rec['message'][:120]})")  # fmt: skip
    assert code == 1 and rec["status"] == "infeasible" and rec["converged"] is False
    assert rec["constraint_violation"] > CTOL
    result = _newton(build(load_problem(path)).objective)
    assert result.status == solvers.Status.INFEASIBLE and not result.success
    # with twice the bound the same move is feasible
    assert main(["solve", str(_damped(tmp_path, 2.0 * need))]) == 0
    capsys.readouterr()


# -- CasADi + IPOPT on the same nodes ---------------------------------------------------------


def _torque_limited():
    p = load_problem("two_link").replace(force_limits={"shoulder": (-LIMIT, LIMIT),
                                                       "elbow": (-LIMIT, LIMIT)})  # fmt: skip
    return build(p)


def _signs_ok(c, lam, lower, upper, tol=1e-6) -> np.ndarray:
    """The rows on each side, with the convention's signs checked (λ ≥ 0 on an upper bound,
    ≤ 0 on a lower one, 0 strictly inside); returns the active set."""
    on_hi, on_lo = c >= upper - tol, c <= lower + tol
    scale = max(1.0, float(np.abs(lam).max()))
    assert np.all(lam[on_hi] >= -1e-6 * scale) and np.all(lam[on_lo] <= 1e-6 * scale)
    assert np.all(np.abs(lam[~(on_hi | on_lo)]) <= 1e-6 * scale)
    return on_hi | on_lo


def test_two_link_hard_torque_limits_equal_casadi_ipopt():
    require("casadi", "casadi")
    from lienewton.harness.bench import casadi_peer

    built = _torque_limited()
    obj, cons = built.objective, built.objective.constraints
    ours = _newton(obj, _unconstrained_optimum(9), tol=1e-10, ctol=1e-10)
    assert ours.status == solvers.Status.CONVERGED, ours.message
    peer = casadi_peer.solve(built, tol=1e-10)  # IPOPT from the problem's own guess
    assert peer.success, peer.status
    print(f"two_link |u| <= {LIMIT}: ours J = {ours.fun!r} ({ours.nit} iterations, "
          f"{ours.outer_iterations} outer), IPOPT J = {peer.cost!r} ({peer.iterations} "
          f"iterations), relative {(peer.cost - ours.fun) / ours.fun:.2e}")  # fmt: skip
    assert peer.cost == pytest.approx(ours.fun, rel=1e-8)
    c = cons.values(ours.x)
    active = _signs_ok(c, ours.multipliers, cons.lower, cons.upper)
    peer_active = _signs_ok(peer.constraint_values, peer.multipliers, peer.lower, peer.upper)
    assert active.any()
    np.testing.assert_array_equal(active, peer_active)
    print("active rows: " + "; ".join(cons.label(i) for i in np.flatnonzero(active)))
    lam = ours.multipliers
    np.testing.assert_allclose(peer.multipliers, lam, rtol=1e-4, atol=1e-6 * np.abs(lam).max())


def test_peer_rows_equal_ours_in_both_forms():
    """The expanded SX graph and the mapped form give our f and our constraint rows."""
    ca = require("casadi", "casadi")
    from lienewton.harness.bench import casadi_peer

    built = _torque_limited()
    obj = built.objective
    x = obj.x0 + 0.1 * np.random.default_rng(0).normal(size=obj.n)
    for mapped in (False, True):
        nlp, *_ = casadi_peer.build_nlp(built, mapped=mapped)
        f = ca.Function("f", [nlp["x"]], [nlp["f"], nlp["g"]])
        fv, gv = (np.asarray(v).ravel() for v in f(x))
        assert fv[0] == pytest.approx(obj.fun(x), rel=1e-12)
        np.testing.assert_allclose(gv, obj.constraints.values(x), rtol=1e-12, atol=1e-10)
    lbg, ubg = casadi_peer.constraint_bounds(built)
    np.testing.assert_array_equal(lbg, obj.constraints.lower)
    np.testing.assert_array_equal(ubg, obj.constraints.upper)


def test_servo_ctrl_rows_equal_casadi_ipopt(tmp_path):
    """Position servos (gain kp, bias (0, −kp, −kv)) with a ctrlrange: the ctrl row
    (u + kp q + kv q̇)/kp ∈ ctrlrange depends on the state.  The unconstrained plan commands
    the shoulder down to −1.97 rad and the elbow up to 2.73 (kp 50, kv 5): ctrlranges
    [−1.85, 0.3] and [0, 2.5] bind mid-motion and hold the ends; the peer reaches our J with
    the same active set."""
    require("casadi", "casadi")
    from lienewton.harness.bench import casadi_peer

    xml = TWO_LINK_XML
    for j, (lo, hi) in (("shoulder", (-1.85, 0.3)), ("elbow", (0.0, 2.5))):
        servo = (f'<general name="{j}" joint="{j}" gainprm="50" biasprm="0 -50 -5" '
                 f'biastype="affine" ctrlrange="{lo} {hi}" ctrllimited="true"/>')
        xml = xml.replace(f'<motor name="{j}" joint="{j}" gear="1"/>', servo)
    (tmp_path / "servo.xml").write_text(xml)
    toml = TWO_LINK_TOML.replace('mjcf = "two_link.xml"', 'mjcf = "servo.xml"')
    (tmp_path / "servo.toml").write_text(toml)
    built = build(load_problem(tmp_path / "servo.toml"))
    obj, cons = built.objective, built.objective.constraints
    free = _newton(build(load_problem(tmp_path / "servo.toml").replace(
        limits_actuators="off")).objective)  # fmt: skip
    ours = _newton(obj, free.x, tol=1e-10, ctol=1e-10)
    assert ours.status == solvers.Status.CONVERGED, ours.message
    assert ours.fun > free.fun * (1 + 1e-6)  # the ctrl limits bind
    peer = casadi_peer.solve(built, tol=1e-10, x0=free.x)
    assert peer.success, peer.status
    print(f"servo two_link: unconstrained J = {free.fun:.10g}; ours {ours.fun!r}, IPOPT "
          f"{peer.cost!r}")  # fmt: skip
    assert peer.cost == pytest.approx(ours.fun, rel=1e-8)
    active = _signs_ok(cons.values(ours.x), ours.multipliers, cons.lower, cons.upper)
    np.testing.assert_array_equal(
        active, _signs_ok(peer.constraint_values, peer.multipliers, peer.lower, peer.upper))


# -- targets by MuJoCo --------------------------------------------------------------------------


def test_plan_target_errors_by_mujoco_equal_ours(tmp_path):
    i = TWO_LINK_XML.rindex('<geom fromto="0 0 0 1 0 0"/>')
    xml = TWO_LINK_XML[:i] + '<site name="tip" pos="1 0 0" quat="0.9 0.1 0.3 0.2"/>\n' \
        + TWO_LINK_XML[i:]  # fmt: skip
    (tmp_path / "tip.xml").write_text(xml)
    (tmp_path / "tip.toml").write_text(
        'name = "tip"\nmjcf = "tip.xml"\nt_f = 1.0\n[start]\nshoulder = -90.0\nelbow = 0.0\n'
        "[end]\nshoulder = 0.0\nelbow = 90.0\n[spline]\ncontrol_points = 9\n[[target]]\n"
        'site = "tip"\ntime = 0.37\nposition = [0.9, 0.0, -0.4]\n'
        "orientation = [0.8, 0.1, 0.5, 0.2]\n")  # fmt: skip
    built = build(load_problem(tmp_path / "tip.toml"))
    x = built.objective.x0 + 0.2 * np.random.default_rng(1).normal(size=built.objective.n)
    from lienewton.harness.validation.replay_model import replay_model

    m, _ = replay_model(built, 2e-3)
    ((pos, ang),) = cc.mujoco_target_errors(built, x, m)
    ((_, p_ours, a_ours),) = built.objective.constraints.target_errors(x)
    assert pos == pytest.approx(p_ours, rel=1e-9) and ang == pytest.approx(a_ours, rel=1e-9)
    assert pos > 0.1 and ang > 0.1  # a plan far from its target: the figures are not zero


def test_the_replay_reads_the_plan_at_t_f_when_its_steps_round_past_it():
    """175 × 0.002 s exceeds t_f = 0.35 s by a rounding, where the spline's basis is 0: the
    replay's grid stops at t_f (the fast z1 problem of models/robots/ met it: its replay
    error was the whole motion, 1.05 rad)."""
    from lienewton.harness.validation.rollout import replay

    built = build(load_problem("two_link").replace(t_f=0.35))
    obj = built.objective
    assert 175 * 0.002 > 0.35
    x = _newton(obj).x
    r = replay(built, x, 2e-3)
    np.testing.assert_array_equal(r.q_plan[-1], obj.joint_states(x, np.array([0.35]))[0][0])
    assert r.error <= 1e-3


# -- the peer's targets: position and orientation ---------------------------------------------

ARM6_XML = """<mujoco model="arm6">
  <compiler angle="degree"/>
  <option gravity="0 0 -9.81"/>
  <worldbody>
    <body name="b1">
      <joint name="j1" axis="0 0 1"/>
      <inertial pos="0 0 0.1" mass="1.5" diaginertia="0.012 0.012 0.006"/>
      <body name="b2" pos="0 0 0.2">
        <joint name="j2" axis="0 1 0"/>
        <inertial pos="0.15 0 0" mass="1.2" diaginertia="0.004 0.011 0.011"/>
        <body name="b3" pos="0.3 0 0">
          <joint name="j3" axis="0 1 0"/>
          <inertial pos="0.12 0 0" mass="0.8" diaginertia="0.002 0.006 0.006"/>
          <body name="b4" pos="0.25 0 0">
            <joint name="j4" axis="1 0 0"/>
            <inertial pos="0.03 0 0" mass="0.4" diaginertia="0.0008 0.0009 0.0009"/>
            <body name="b5" pos="0.06 0 0">
              <joint name="j5" axis="0 1 0"/>
              <inertial pos="0.03 0 0" mass="0.3" diaginertia="0.0005 0.0006 0.0006"/>
              <body name="b6" pos="0.06 0 0">
                <joint name="j6" axis="1 0 0"/>
                <inertial pos="0.02 0 0" mass="0.2" diaginertia="0.0003 0.0003 0.0003"/>
                <site name="tool" pos="0.08 0.01 0" quat="0.96 0.2 0.1 0.15"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="j1"/><motor joint="j2"/><motor joint="j3"/>
    <motor joint="j4"/><motor joint="j5"/><motor joint="j6"/>
  </actuator>
</mujoco>
"""


def test_peer_so3_log_equals_scipys_rotation_vector():
    """The peer's SX log(R) (θ/(2 sin θ) vee(R − Rᵀ), its series near θ = 0) against scipy's
    rotation vector, from θ = 1e-7 to 3 rad, and a finite Jacobian at R = I."""
    ca = require("casadi", "casadi")
    from scipy.spatial.transform import Rotation

    from lienewton.harness.bench import casadi_peer

    E = ca.SX.sym("E", 3, 3)
    f = ca.Function("log", [E], [casadi_peer._log_so3(ca, E)])
    rng = np.random.default_rng(4)
    for theta in (1e-7, 1e-5, 1e-3, 0.3, 1.0, 2.0, 3.0):
        axis = rng.normal(size=3)
        rv = theta * axis / np.linalg.norm(axis)
        R = Rotation.from_rotvec(rv).as_matrix()
        np.testing.assert_allclose(np.asarray(f(R)).ravel(), rv, rtol=1e-9, atol=1e-15)
    J = ca.Function("J", [E], [ca.jacobian(casadi_peer._log_so3(ca, E), E)])
    assert np.all(np.isfinite(np.asarray(J(np.eye(3)))))


def test_peer_position_and_orientation_target_on_a_six_joint_arm(tmp_path):
    """A 6-joint spatial arm whose tool site must reach, at t_f, the pose MuJoCo gives it at
    another configuration (every end free: six rows for six joints).  From our optimum IPOPT
    stays there: J to 1e-8 relative, the target rows and their multipliers equal."""
    require("casadi", "casadi")
    from lienewton.harness.bench import casadi_peer

    (tmp_path / "arm6.xml").write_text(ARM6_XML)
    m = mujoco.MjModel.from_xml_string(ARM6_XML)
    d = mujoco.MjData(m)
    d.qpos[:] = np.deg2rad([30.0, -10.0, 40.0, 20.0, 30.0, 10.0])
    mujoco.mj_kinematics(m, d)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, d.site_xmat[0])
    (tmp_path / "arm6.toml").write_text(
        'name = "arm6"\nmjcf = "arm6.xml"\nt_f = 1.0\n[start]\nj1 = 0.0\nj2 = -30.0\n'
        "j3 = 60.0\nj4 = 0.0\nj5 = 0.0\nj6 = 0.0\n[end]\n[spline]\ncontrol_points = 9\n"
        f'[[target]]\nsite = "tool"\nposition = {d.site_xpos[0].tolist()}\n'
        f"orientation = {quat.tolist()}\n")  # fmt: skip
    built = build(load_problem(tmp_path / "arm6.toml"))
    obj = built.objective
    assert obj.free_end.size == 6 and obj.constraints.m == 6
    ours = _newton(obj, tol=1e-9, ctol=1e-10)
    assert ours.status == solvers.Status.CONVERGED, ours.message
    peer = casadi_peer.solve(built, tol=1e-10, x0=ours.x)
    assert peer.success, peer.status
    print(f"arm6 pose target: ours J = {ours.fun!r}, IPOPT {peer.cost!r}; λ ours "
          f"{np.round(ours.multipliers, 5).tolist()}, IPOPT "
          f"{np.round(peer.multipliers, 5).tolist()}")  # fmt: skip
    assert peer.cost == pytest.approx(ours.fun, rel=1e-8)
    x = obj.x0 + 0.1 * np.random.default_rng(2).normal(size=obj.n)  # rows away from the optimum
    nlp, *_ = casadi_peer.build_nlp(built)
    import casadi as ca

    g = np.asarray(ca.Function("g", [nlp["x"]], [nlp["g"]])(x)).ravel()
    np.testing.assert_allclose(g, obj.constraints.values(x), rtol=1e-10, atol=1e-12)
    lam = ours.multipliers
    np.testing.assert_allclose(peer.multipliers, lam, rtol=1e-4, atol=1e-6 * np.abs(lam).max())


def test_equality_rows_count_at_their_nodes_not_between_them():
    """An equality row on a node set of its own (as issue 24's τ_p = 0 at 2 Gauss points per
    span) is checked at its nodes; the grid between them weighs the limits only."""
    import dataclasses

    from lienewton.dynamics.constraints import ConstraintSpec, NodeRows
    from lienewton.dynamics.nodes import NodeSet
    from lienewton.dynamics.objective import TrajectoryObjective

    built = build(load_problem("two_link"))
    obj = built.objective
    from lienewton.dynamics.outputs import stage_outputs

    K = np.zeros((1, stage_outputs(obj.stage).layout.size))  # o = (u, τ, q, q̇, q̈)
    K[0, 0] = 1.0  # u_0, the shoulder's torque
    nodes = NodeSet.gauss(obj.spline, 2, "passive")
    spec = ConstraintSpec(rows=(NodeRows(K, [0.0], [0.0], [0.0], ("u0 = 0",), nodes=nodes),))
    eq = TrajectoryObjective(obj.stage, obj.spline, obj.quad, obj.q0, obj.qf, obj.cost,
                             lower=obj.lower[: obj.d], upper=obj.upper[: obj.d],
                             constraints=spec)  # fmt: skip
    check = cc.check_plan(dataclasses.replace(built, objective=eq), obj.x0)
    u0 = obj.torques(obj.x0, nodes.t)[:, 0]
    assert check.node_violation == pytest.approx(np.abs(u0).max(), rel=1e-12)
    assert check.grid_excess == 0.0 and check.relative == 0.0
