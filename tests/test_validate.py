"""MuJoCo validation of the two-link optimum: replay order, inverse dynamics, cost."""

from __future__ import annotations

import math

import numpy as np
import pytest

import solvers
from harness.validate import replay, validate
from models.problem import build, load_problem


@pytest.fixture(scope="module")
def plan():
    obj = build(load_problem("two_link"))
    return obj, solvers.minimize(obj, method="newton", tol=1e-8).x


def test_replay_tracks_the_plan_and_is_second_order(plan):
    obj, x = plan
    v = validate(obj, x)
    e1, e2 = v.replay.max_error.max(), v.replay_half.max_error.max()
    assert v.replay.timestep == 2e-3 and v.replay_half.timestep == 1e-3
    assert e1 <= 1e-3  # the target at the default 2 ms
    assert e2 < e1 / 3  # halving dt shrinks the error ...
    assert v.order >= 1.8  # ... at second order
    assert not v.replay.clamped
    assert v.inverse_rel_error <= 1e-9
    assert v.cost_rel_diff <= 1e-8
    assert len(v.lines()) == 6


def test_torques_at_step_starts_are_only_first_order(plan):
    """The control: MuJoCo holds ctrl over the RK4 stages, so u(t_k) loses an order."""
    obj, x = plan
    e1 = replay(obj, x, 2e-3, torque_time="start").max_error.max()
    e2 = replay(obj, x, 1e-3, torque_time="start").max_error.max()
    order = math.log2(e1 / e2)
    assert order < 1.3
    assert e1 > 10 * replay(obj, x, 2e-3).max_error.max()


def test_mujoco_calls_the_control_callback_at_every_rk4_stage_time():
    """The premise of torque_time="stage": one RK4 step of h calls mjcb_control at t, at
    t + h/2 twice and at t + h (MuJoCo 4.0.1)."""
    import mujoco

    m = mujoco.MjModel.from_xml_string(
        '<mujoco><option integrator="RK4" timestep="0.01"/><worldbody><body>'
        '<joint name="j" type="hinge"/><geom size=".1" mass="1"/></body></worldbody>'
        '<actuator><motor joint="j"/></actuator></mujoco>'
    )
    d = mujoco.MjData(m)
    times = []
    previous = mujoco.get_mjcb_control()
    mujoco.set_mjcb_control(lambda _m, dd: times.append(dd.time))
    try:
        mujoco.mj_step(m, d)
    finally:
        mujoco.set_mjcb_control(previous)
    assert times == pytest.approx([0.0, 0.005, 0.005, 0.01], abs=1e-15)


def test_torques_at_every_stage_leave_only_rk4s_own_error(plan):
    """With u set at each RK4 stage's own time the hold error is gone: the two-link's replay
    error drops by more than 100x and shrinks at third order or better (the spline's third
    derivative jumps at the knots), and the callback is removed afterwards."""
    import mujoco

    obj, x = plan
    e1 = replay(obj, x, 2e-3, torque_time="stage").max_error.max()
    e2 = replay(obj, x, 1e-3, torque_time="stage").max_error.max()
    assert e1 < replay(obj, x, 2e-3).max_error.max() / 100
    assert math.log2(e1 / e2) >= 2.8
    assert mujoco.get_mjcb_control() is None


def test_replay_starts_at_rest_at_q0(plan):
    obj, x = plan
    r = replay(obj, x)
    np.testing.assert_allclose(r.q_sim[0], obj.q0, atol=1e-15)
    np.testing.assert_allclose(r.t[-1], obj.spline.t_f, rtol=1e-12)


def test_cli_validate_from_a_solve_json(tmp_path, capsys):
    """`solve --json` then `validate RESULT`: the figures come back from the record alone."""
    import json

    from harness.cli import main

    assert main(["solve", "two_link", "--solver", "newton", "--json"]) == 0
    record = capsys.readouterr().out
    path = tmp_path / "result.json"
    path.write_text(record)
    assert main(["validate", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    order = float(next(line for line in out if line.startswith("observed order")).split()[-1])
    assert order >= 1.8
    rel = float(out[-1].split()[-1])
    assert rel <= 1e-8
    assert json.loads(record)["converged"] is True


def test_cli_validate_rejects_a_file_that_is_not_a_result(tmp_path, capsys):
    from harness.cli import main

    bad = tmp_path / "x.json"
    bad.write_text('{"problem": "two_link"}')
    assert main(["validate", str(bad)]) == 2
    assert "missing key 'problem_file'" in capsys.readouterr().err


# -- closed chains: stiff equality loops in the replay ---------------------------------


@pytest.fixture(scope="module", params=["closed_chain", "rower"])
def closed_plan(request):
    from models.problem import build, load_problem
    from solvers import minimize

    obj = build(load_problem(request.param))
    res = minimize(obj, method="newton")
    assert res.success
    return request.param, obj, res.x


def test_closed_chain_replay_is_second_order_and_keeps_the_loops_closed(closed_plan):
    """Open-loop replay with solref (2 dt, 1): the error shrinks as dt², the loops stay
    closed to the constraints' softness, and the plan satisfies MuJoCo's equations."""
    from harness import validate

    name, obj, x = closed_plan
    v = validate.validate(obj, x)
    assert v.order >= 1.8
    assert v.replay.solref == (4e-3, 1.0) and v.replay_half.solref == (2e-3, 1.0)
    assert v.replay.loop_residual < 1e-4 and v.replay_half.loop_residual < 1e-4
    assert v.replay_half.loop_residual < v.replay.loop_residual / 3
    # the target for loops, ≤ 1e-2 rad; the rower meets it at dt/2 only
    # (1.04e-2 rad at dt = 2 ms, measured: its open-loop drift, README)
    assert (v.replay if name == "closed_chain" else v.replay_half).max_error.max() <= 1e-2
    assert v.inverse_rel_error <= 1e-8
    assert v.cost_rel_diff <= 1e-7
    assert len(v.replay_joint_names) == obj.model.n
    text = "\n".join(v.lines())
    assert "loop residual" in text and "solref (0.004, 1)" in text
    # with u set at every RK4 stage the hold error goes: the rower meets 1e-2 at 2 ms
    assert v.replay_stage.max_error.max() <= 1e-2
    assert v.replay_stage.max_error.max() < v.replay.max_error.max() / 5
    assert "every RK4 stage" in text
    np.testing.assert_allclose(v.replay.q_sim[0], v.replay.q_plan[0], atol=1e-12)
