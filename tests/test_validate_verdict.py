"""The validation's verdict: armature in MuJoCo's J, servos replayed through their force
law, clamping reported, holds and ignored frictionloss in the replay model, the windowed
replay of an open-loop unstable plan, and the CLI's exit codes and JSON."""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness.cli.app import main
from lienewton.harness.validation import replay_model as RM
from lienewton.harness.validation import validate as V
from lienewton.models import load_mjcf
from lienewton.models.errors import ProblemError
from lienewton.models.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]

MODELS = Path(__file__).resolve().parents[1] / "models"
TWO_LINK_XML = (MODELS / "two_link.xml").read_text()
TWO_LINK_TOML = (MODELS / "two_link.toml").read_text()


def _problem(tmp_path: Path, name: str, xml: str) -> Path:
    """A copy of two_link.toml on the MJCF text ``xml``, written to tmp_path."""
    (tmp_path / f"{name}.xml").write_text(xml)
    toml = TWO_LINK_TOML.replace('mjcf = "two_link.xml"', f'mjcf = "{name}.xml"')
    toml = toml.replace('name = "two_link"', f'name = "{name}"')
    path = tmp_path / f"{name}.toml"
    path.write_text(toml)
    return path


def _solve(path):
    built = build(load_problem(path))
    res = solvers.minimize(built.objective, method="newton", tol=1e-8)
    assert res.success
    return built, res.x


# -- armature, damping and springs in MuJoCo's J --------------------------------------------

PASSIVE_XML = TWO_LINK_XML.replace(
    '<joint name="shoulder" type="hinge" axis="0 -1 0"/>',
    '<joint name="shoulder" type="hinge" axis="0 -1 0" armature="0.3" damping="0.7" '
    'stiffness="4" springref="20"/>',
).replace(
    '<joint name="elbow" type="hinge" axis="0 -1 0"/>',
    '<joint name="elbow" type="hinge" axis="0 -1 0" armature="0.1" damping="0.2" '
    'stiffness="1.5" springref="-10"/>',
)


@pytest.fixture(scope="module")
def passive(tmp_path_factory):
    assert PASSIVE_XML.count("armature") == 2
    return _solve(_problem(tmp_path_factory.mktemp("passive"), "passive", PASSIVE_XML))


def test_mujoco_cost_includes_armature_damping_and_springs(passive):
    """On the optimiser's own nodes (refine=1) MuJoCo's J equals the optimiser's to
    rounding, on the 10x finer rule to its quadrature error; mj_inverse agrees."""
    built, x = passive
    obj = built.objective
    J = obj.fun(x)
    assert abs(V.mujoco_cost(built, x, refine=1) - J) <= 1e-12 * J
    assert abs(V.mujoco_cost(built, x) - J) <= 1e-8 * J
    assert V.inverse_dynamics_error(built, x) <= 1e-12
    v = V.validate(built, x)
    assert v.verdict == "pass" and v.replay.error <= 1e-5


def test_equality_terms_include_armature_as_mj_inverse_does(passive):
    """The constrained models' path (mj_rne + armature·q̈ − passive) equals qfrc_inverse."""
    built, x = passive
    obj = built.objective
    m, d = V.dense_model(built)
    q, qd, qdd = obj.joint_states(x, obj.quad.t[::7])
    for s in range(len(q)):
        _, _, rne, passive_f = V.equality_terms(m, d, q[s], qd[s], qdd[s])
        d.qpos[:], d.qvel[:], d.qacc[:] = q[s], qd[s], qdd[s]
        mujoco.mj_inverse(m, d)
        np.testing.assert_allclose(rne - passive_f, d.qfrc_inverse, rtol=1e-12, atol=1e-12)
    assert np.any(m.dof_armature > 0)


# -- servos: the torque replay applies the plan's force exactly ------------------------------

SERVO_XML = TWO_LINK_XML.replace(
    '<motor name="shoulder" joint="shoulder" gear="1"/>',
    '<position name="shoulder" joint="shoulder" kp="200" kv="5"/>',
).replace(
    '<motor name="elbow" joint="elbow" gear="1"/>',
    '<position name="elbow" joint="elbow" kp="100"/>',
)


def test_position_servo_torque_replay_applies_the_planned_force(tmp_path):
    """ctrl = (u − bias(L, L̇))/gain from the simulated state: at every RK4 stage MuJoCo's
    actuator_force is the plan's u to 1e-12 relative, and the replay error is the motor's
    (9.7e-7 rad at 2 ms, measured for both); the servo replay (ctrl from the planned state)
    is reported too (measured 8.2e-8 rad)."""
    built, x = _solve(_problem(tmp_path, "servo", SERVO_XML))
    assert [a.kind for a in built.model.actuators] == ["general", "position"]
    trace = []
    r = V.replay(built, x, trace=trace)
    assert len(trace) == 4 * 500
    m = mujoco.MjModel.from_xml_string(SERVO_XML)
    d = mujoco.MjData(m)
    worst = 0.0
    for _, q, qd, ctrl, u in trace:
        d.qpos[:], d.qvel[:], d.ctrl[:] = q, qd, ctrl
        mujoco.mj_forward(m, d)
        worst = max(worst, float(np.abs(d.actuator_force - u).max() / np.abs(u).max()))
    assert worst <= 1e-12
    motor = V.replay(build(load_problem("two_link")), x).error
    assert r.error <= 1.01 * motor and r.error <= 1e-5
    v = V.validate(built, x)
    assert v.replay_servo is not None and v.replay_servo.mode == "servo"
    assert v.replay_servo.error <= 1e-5
    assert any(line.startswith("servo replay dt = 2 ms") for line in v.lines())
    assert v.verdict == "pass"


# -- clamping is never silent -----------------------------------------------------------------

CLAMP_XML = TWO_LINK_XML.replace(
    '<motor name="shoulder" joint="shoulder" gear="1"/>',
    '<motor name="shoulder" joint="shoulder" gear="1" ctrlrange="-5 5" ctrllimited="true"/>',
).replace(
    '<motor name="elbow" joint="elbow" gear="1"/>',
    '<motor name="elbow" joint="elbow" gear="1" forcerange="-3 3" forcelimited="true"/>',
)


@pytest.fixture(scope="module")
def clamp_problem(tmp_path_factory):
    path = _problem(tmp_path_factory.mktemp("clamp"), "clamp", CLAMP_XML)
    # the ranges as hard limits make the lift infeasible (its end holds 14.7 N·m against
    # gravity): solve without them, so that the plan leaves them and MuJoCo clamps it
    path.write_text(path.read_text() + '\n[limits]\nactuators = "off"\n')
    return path


def test_clamping_is_recorded_with_actuator_time_and_excess(clamp_problem):
    built, x = _solve(clamp_problem)
    obj = built.objective
    u = obj.torques(x, obj.quad.t)
    planned = V.plan_limits(built, x)
    by = {(c.actuator, c.kind): c for c in planned}
    assert set(by) == {("shoulder", "ctrl"), ("elbow", "force")}
    sh = by["shoulder", "ctrl"]
    assert sh.where == "plan" and sh.range == (-5.0, 5.0)
    np.testing.assert_allclose(sh.worst_excess, np.abs(u[:, 0]).max() - 5, rtol=1e-12)
    first = obj.quad.t[np.flatnonzero(np.abs(u[:, 0]) > 5)[0]]
    assert sh.first_time == first
    v = V.validate(built, x)
    assert v.replay.clamped and {c.actuator for c in v.replay.clamps} == {"shoulder", "elbow"}
    assert v.verdict == "fail"
    failed = [c.name for c in v.criteria if not c.passed]
    assert "clamped" in failed
    text = "\n".join(v.lines())
    assert "clamped: actuator 'shoulder' ctrl outside [-5, 5]: replay dt = 2 ms" in text
    assert re.search(r"clamped: actuator 'elbow' force outside \[-3, 3\]: .*; plan from t = ",
                     text)  # fmt: skip
    last = v.lines()[-1]
    assert last.startswith("verdict: FAIL: not consistent (") and "clamped " in last


def test_cli_validate_exits_1_on_fail_and_its_json_has_the_keys(clamp_problem, capsys):
    assert main(["validate", str(clamp_problem), "--json"]) == 1
    out = capsys.readouterr().out
    record = json.loads(out)  # stdout is the one object: the solve's line went to stderr
    for key in ("schema", "problem", "verdict", "criteria", "replay_error", "replay_order",
                "cost_relative_difference", "clamped", "loop_residual", "windowed_defect",
                "torque_hold", "timestep"):  # fmt: skip
        assert key in record, key
    assert record["schema"] == "lienewton.validate/1" and record["problem"] == "clamp"
    assert record["verdict"] == "fail" and record["clamped"] is True
    assert record["loop_residual"] is None and record["torque_hold"] == "stage"
    assert {"name", "value", "threshold", "passed"} <= set(record["criteria"][0])


def test_cli_validate_json_passes_and_thresholds_override(tmp_path, capsys):
    assert main(["validate", "two_link", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["verdict"] == "pass" and record["replay_error"] <= 1e-5
    assert record["timestep"] == 2e-3 and record["clamped"] is False
    # a threshold below the measured 1.4e-14 turns the same plan into a FAIL
    assert main(["validate", "two_link", "--threshold", "inverse_dynamics=1e-16"]) == 1
    last = capsys.readouterr().out.splitlines()[-1]
    assert last.startswith("verdict: FAIL: not consistent (inverse dynamics ")
    assert last.endswith("(decided by replay)")
    assert main(["validate", "two_link", "--threshold", "bogus=1"]) == 2
    assert "unknown; expected one of inverse_dynamics" in capsys.readouterr().err
    assert main(["validate", "two_link", "--threshold", "replay_error"]) == 2
    assert "expected NAME=NUMBER" in capsys.readouterr().err
    # one name twice: refused, not the last one silently winning
    assert main(["validate", "two_link", "--threshold", "replay_error=1",
                 "--threshold", "replay_error=2"]) == 2  # fmt: skip
    assert "--threshold: replay_error given twice; give each once" in capsys.readouterr().err


@pytest.mark.parametrize("name, why", [
    ("target_error", "has no [[target]], so no target_error criterion"),
    ("constraint_violation", "has no hard limits or passive joints at the nodes"),
    ("loop_residual", "has no loop, coupling or hold (no equality constraint in its replay "
                      "model), so no loop_residual criterion"),
])  # fmt: skip
def test_a_threshold_of_a_criterion_the_problem_has_not_is_refused(name, why, capsys):
    """The two-link has no target, no node rows and no loop: a threshold for any of them
    would be read by no criterion. All three are refused before the solve."""
    assert main(["validate", "two_link", "--threshold", f"{name}=1"]) == 2
    out, err = capsys.readouterr()
    assert f"threshold {name!r}: problem 'two_link' {why}" in err, err
    assert "iterations:" not in out  # nothing solved
    built = build(load_problem("two_link"))
    with pytest.raises(ProblemError, match=f"threshold {name!r}"):
        V.validate(built, built.objective.x0, thresholds={name: 1.0})


# -- a plan checked against a model it was not made for ----------------------------------------


def test_a_plan_replayed_on_a_heavier_model_fails(monkeypatch):
    """MuJoCo's model 1 % heavier than the planner's: every figure shows it."""
    built = build(load_problem("two_link"))
    obj = built.objective
    x = solvers.minimize(obj, method="newton", tol=1e-8).x
    heavy = TWO_LINK_XML.replace('mass="1"', 'mass="1.01"')
    assert heavy.count('mass="1.01"') == 2
    monkeypatch.setattr(RM, "compile_model", lambda _b: mujoco.MjModel.from_xml_string(heavy))
    v = V.validate(built, x)
    assert v.verdict == "fail"
    failed = {c.name: c for c in v.criteria if not c.passed}
    assert {"inverse_dynamics", "cost_relative_difference"} <= set(failed)
    assert failed["inverse_dynamics"].value > 1e-3
    assert v.cost_rel_diff > 1e-3
    assert v.replay.error > 1e-2


# -- the replay model: holds, ignored frictionloss ---------------------------------------------

HOLD_XML = """<mujoco><compiler angle="degree"/><option gravity="0 0 -9.81"/>
<worldbody><body><joint name="a" type="hinge" axis="0 1 0"/>
<inertial pos="0.5 0 0" mass="1" diaginertia="0.01 0.08 0.08"/>
<body pos="1 0 0"><joint name="b" type="hinge" axis="0 1 0" ref="30" frictionloss="0.1"/>
<inertial pos="0.5 0 0" mass="1" diaginertia="0.01 0.08 0.08"/></body></body></worldbody>
</mujoco>"""


def test_held_joint_stays_at_its_value_and_frictionloss_is_disabled():
    """A hold is a one-joint equality at value (qpos0 = 30° here, so polycoef[0] = value −
    qpos0), stiff; the problem's ignore turns MuJoCo's frictionloss off, and both are said.
    The value is the builder's ``BuiltProblem.hold`` (SI)."""
    model = load_mjcf(HOLD_XML, ignore=("frictionloss",))
    stub = SimpleNamespace(model=model, hold={"b": 0.2},
                           problem=SimpleNamespace(ignore=("frictionloss",)))  # fmt: skip
    assert RM.held_joints(stub) == {"b": 0.2}
    m, notes = V.replay_model(stub, 2e-3)
    assert m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS)
    assert m.neq == 1 and tuple(m.eq_solref[0]) == (4e-3, 1.0)
    assert any("frictionloss disabled" in n for n in notes)
    assert any("'b' held at 0.2" in n for n in notes)
    d = mujoco.MjData(m)
    d.qpos[:] = [0.5, 0.2]
    for _ in range(250):  # 0.5 s of swinging under gravity
        mujoco.mj_step(m, d)
        assert abs(d.qpos[1] - 0.2) < 1e-3
    assert abs(d.qpos[0] - 0.5) > 0.1  # the free joint did swing
    with pytest.raises(V.ProblemError, match="no joint named 'c'"):
        V.replay_model(SimpleNamespace(model=model, hold={"c": 0.0},
                                       problem=SimpleNamespace(ignore=())), 2e-3)  # fmt: skip


# -- the windowed replay of an open-loop unstable plan ----------------------------------------


@pytest.mark.slow
def test_rower_ranges_windowed_defect_is_small_where_the_open_loop_replay_drifts():
    """rower_ranges drifts open loop (measured 0.142 rad at 2 ms with stage-time torques,
    5.0 rad with the midpoint hold), yet restarted from the plan every 0.1 s it ends each
    window within 4.1e-5 rad (measured): the plan is MuJoCo's motion, only unstable.  The
    bound, the default windowed threshold 1e-3, is 25x the measured defect and still 100x
    below the drift."""
    built = build(load_problem("rower_ranges"))
    obj = built.objective
    res = solvers.minimize(obj, method="newton")
    assert res.success
    v = V.validate(built, res.x)
    assert v.replay.error > 5e-2
    assert v.windowed.window == 0.1 and len(v.windowed.window_defects) == 12
    assert v.windowed.window_defect <= V.WINDOW_THRESHOLD
    assert v.decided_by == "windowed" and v.verdict == "pass"
    assert v.cost_rel_diff <= V.COST_THRESHOLD  # measured 2.4e-5: its soft ranges' kinks
    assert "decided by windowed: " in v.lines()[-1]
    record = v.to_json()
    json.dumps(record, allow_nan=False)
    assert record["windowed_defect"] == v.windowed.window_defect


def test_thresholds_are_checked_and_non_finite_json_is_null():
    assert V.check_thresholds({"replay_error": 1e-2})["replay_error"] == 1e-2
    with pytest.raises(V.ProblemError, match="expected a number >= 0"):
        V.check_thresholds({"replay_error": -1})
    assert V._json_number(float("inf")) is None and V._json_number(2.0) == 2.0


# -- holds and MJCF couplings, end to end ------------------------------------------------------

FINGER = (
    '<body name="finger" pos="1 0 0"><joint name="finger" type="slide" axis="1 0 0" '
    'frictionloss="0.5" ref="0.02"/><inertial pos="0 0 0" mass="0.3" '
    'diaginertia="1e-3 1e-3 1e-3"/></body>'
)
WRIST = (
    '<body name="hand" pos="1 0 0"><joint name="wrist" type="hinge" axis="0 -1 0" '
    'armature="0.05" damping="0.1"/><inertial pos="0.1 0 0" mass="0.3" '
    'diaginertia="1e-3 1e-3 1e-3"/></body>'
)
COUPLING = '<equality><joint joint1="wrist" joint2="elbow" polycoef="0.1 0.5 0 0 0"/></equality>'


def _third_joint(body: str) -> str:
    """two_link with ``body`` hung from link 2's tip."""
    old = '<geom fromto="0 0 0 1 0 0"/>\n      </body>'
    assert TWO_LINK_XML.count(old) == 1
    return TWO_LINK_XML.replace(old, f'<geom fromto="0 0 0 1 0 0"/>\n        {body}\n      </body>')


@pytest.mark.parametrize("case", ["hold", "coupling"])
def test_holds_and_joint_couplings_replay_as_stiff_equalities(tmp_path, case):
    """An undriven slide held by [hold] (qpos0 = ref = 0.02 m, held at 0.05 m; its
    frictionloss ignored), or a wrist coupled to the elbow by an MJCF joint equality (and a
    gear-2 shoulder motor, whose ctrl is u/gain, u the actuator force): the replay keeps the
    equality, tracks the plan as a plain tree does (measured 1.4e-6 and 8.4e-7 rad at 2 ms,
    order 4.1 and 4.4), and the verdict passes."""
    if case == "hold":
        xml = _third_joint(FINGER)
        extra, head = "\n[hold]\nfinger = 0.05\n", 'ignore = ["frictionloss"]\n'
    else:
        xml = _third_joint(WRIST).replace("</actuator>", f"</actuator>\n  {COUPLING}")
        xml = xml.replace('joint="shoulder" gear="1"', 'joint="shoulder" gear="2"')
        extra, head = "", ""
    path = _problem(tmp_path, case, xml)
    text = path.read_text().replace(f'mjcf = "{case}.xml"', f'mjcf = "{case}.xml"\n{head}')
    path.write_text(text + extra)
    built, x = _solve(path)
    if case == "coupling":
        assert built.model.actuators[0].gear == 2
    v = V.validate(built, x)
    assert v.verdict == "pass" and v.decided_by == "replay"
    assert v.replay.error <= 1e-5 and v.order >= 3.5
    assert v.replay.loop_residual <= 1e-6
    third = v.replay.q_sim[:, 2]
    if case == "hold":
        np.testing.assert_allclose(third, 0.05, atol=1e-6)
        assert any("frictionloss disabled" in line for line in v.lines())
        assert any("'finger' held at 0.05" in line for line in v.lines())
    else:
        np.testing.assert_allclose(third, 0.1 + 0.5 * v.replay.q_sim[:, 1], atol=1e-6)


def test_a_model_without_actuators_takes_u_as_applied_joint_torques(tmp_path):
    """No <actuator>: u are the joint torques, applied through qfrc_applied; the figures are
    the motor model's (same dynamics)."""
    start, end = TWO_LINK_XML.index("<actuator>"), TWO_LINK_XML.index("</actuator>")
    xml = TWO_LINK_XML[:start] + TWO_LINK_XML[end + len("</actuator>") :]
    built, x = _solve(_problem(tmp_path, "bare", xml))
    assert not built.model.actuators
    v = V.validate(built, x)
    assert v.verdict == "pass" and v.replay.error <= 1e-5 and v.plan_clamps == ()
    assert v.inverse_rel_error <= 1e-12 and v.cost_rel_diff <= 1e-8


def test_a_redundant_fixed_tendon_actuator(tmp_path):
    """Two joint motors and a gear-1.5 motor on a fixed tendon (3 forces for 2 joints):
    MuJoCo's J from the W-minimum-norm forces equals the optimiser's (measured 2.2e-12),
    and the replay applies all three forces (measured 3.9e-7 rad at 2 ms)."""
    tendon = (
        '<tendon><fixed name="t"><joint joint="shoulder" coef="1"/>'
        '<joint joint="elbow" coef="0.5"/></fixed></tendon>'
    )
    xml = TWO_LINK_XML.replace(
        "</actuator>", f'  <motor name="tendon" tendon="t" gear="1.5"/>\n  </actuator>\n{tendon}'
    )
    built, x = _solve(_problem(tmp_path, "tendon", xml))
    obj = built.objective
    assert len(built.model.actuators) == 3 and obj.torques(x, obj.quad.t).shape[1] == 3
    v = V.validate(built, x)
    assert v.verdict == "pass" and v.replay.error <= 1e-5
    assert v.cost_rel_diff <= 1e-10 and v.inverse_rel_error <= 1e-12


# -- non-finite figures fail every criterion ----------------------------------------------


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
@pytest.mark.parametrize("name", [n for n, _ in V.CRITERIA])
def test_a_non_finite_figure_fails_its_criterion_and_the_json_stays_valid(name, bad):
    """NaN, +inf and −inf each fail the criterion they are fed to (max(worst, nan) would have
    kept the old value; −inf ≤ threshold would have passed), the verdict fails, and the
    JSON writer gives null for the value with passed false."""
    built = build(load_problem("two_link"))
    x = solvers.minimize(built.objective, method="newton", tol=1e-8).x
    v = _two_link_validation(built, x)
    figures = {c.name: c.value for c in v.criteria}
    figures.update(windowed_defect=None, loop_residual=None)
    figures[name] = bad
    if name == "windowed_defect":  # judged only when the replay drifted (finitely)
        figures["replay_error"] = 1.0
    criteria, decided = V._criteria(figures, V.THRESHOLDS)
    judged = {c.name: c for c in criteria}
    assert name in judged and not judged[name].passed
    assert all(c.passed for c in criteria if c.name not in (name, "replay_error"))
    w = replace(v, criteria=criteria, verdict="fail", decided_by=decided)
    record = json.loads(json.dumps(w.to_json(), allow_nan=False))
    row = next(c for c in record["criteria"] if c["name"] == name)
    assert row["value"] is None and row["passed"] is False
    assert w.verdict_line().startswith("verdict: FAIL: ")
    assert "not a finite number" in w.verdict_line()


_CACHE: dict = {}


def _two_link_validation(built, x):
    if "v" not in _CACHE:
        _CACHE["v"] = V.validate(built, x)
    return _CACHE["v"]


def test_the_reductions_keep_a_non_finite_value():
    """_worst: NaN or inf anywhere gives NaN, as a plan with a NaN control point gives NaN
    (not 0) inverse-dynamics error and cost; ``validate`` itself refuses such a plan up
    front (tests/test_hostile_round4_api.py), rather than replaying it to a FAIL."""
    assert math.isnan(V._worst([0.1, float("nan"), 0.2]))
    assert math.isnan(V._worst([float("inf"), 0.0]))
    assert V._worst([0.1, 0.3]) == 0.3 and V._worst([]) == 0.0
    built = build(load_problem("two_link"))
    x = np.array(built.objective.x0, dtype=float)
    x[3] = np.nan
    assert math.isnan(V.inverse_dynamics_error(built, x))
    assert math.isnan(V._residual(built, x))
    with pytest.raises(ProblemError, match=r"^validate: x: not finite \(NaN or inf at index 3\)"):
        V.validate(built, x, 2e-2)


def test_validate_of_a_problem_whose_solve_does_not_converge_exits_1(tmp_path, capsys):
    """An infeasible problem (the two-link with ±1 N·m: gravity alone asks more) is not a
    user error: `validate` exits 1 as `solve` does, naming the status, and replays nothing."""
    toml = (ROOT / "models" / "two_link.toml").read_text()
    path = tmp_path / "weak.toml"
    model = ROOT / "models" / "two_link.xml"
    path.write_text(toml.replace('mjcf = "two_link.xml"', f'mjcf = "{model}"')
                    + "\n[limits.force]\nshoulder = 1.0\nelbow = 1.0\n")  # fmt: skip
    assert main(["validate", str(path)]) == 1
    out, err = capsys.readouterr()
    assert "lienewton: two_link: newton did not converge (infeasible); nothing to validate" in err
    assert "verdict" not in out
