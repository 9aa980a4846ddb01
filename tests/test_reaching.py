"""Reaching a task-space pose, and the harness on problems whose ends a target frees.

* The 7-DOF Panda of ``models/robots/panda_reach.toml`` (example-robot-data's URDF, the
  arm's ends free) reaches its gripper pose: the target error is at most 1e-6 m and 1e-6 rad
  in the plan, by our kinematics and by MuJoCo's ``xpos``/``xquat``, and at most 1e-3 in the
  replay the verdict uses (here the open-loop replay, which stays within 1.8e-6 rad of the
  plan; the windowed one when an arm drifts open loop: ``replay_used`` and the verdict line
  say which), with the verdict PASS.  The run is the worked example
  of docs/limits.md, through the command line (``solve --json``, then ``validate`` on the
  record).
* An unreachable target is refused when the problem is built (beyond the chain's reach) or
  the solve ends ``infeasible`` with exit 1 (inside the reach ball but never reached).
* Free ends in the harness, on a two-link arm whose tip (a site added to a copy of
  ``two_link.xml``) must reach a point with both joints' ends free: the refinement's warm
  start reproduces the motion and keeps p_{m−1} = p_m, the multi-start's starting points
  have the free ends' parameters, a ``solve --json`` record validates, and the CasADi peer
  (``harness/bench/casadi_peer.py``) with the same target reaches the same J, to 1e-8
  relative, with the same multipliers.
* The replay's target error at a time between two replay steps (interpolated) equals the
  one of a replay whose grid holds that time.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from ci_require import require

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness import multistart, refine
from lienewton.harness.cli.app import main
from lienewton.harness.validation import constraint_checks as cc
from lienewton.harness.validation.record import RecordError, plan_from_record
from lienewton.harness.validation.replay_model import replay_model
from lienewton.harness.validation.rollout import replay
from lienewton.models.errors import ProblemError
from lienewton.models.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"
REACH = MODELS / "robots" / "panda_reach.toml"
TWO_LINK_XML = (MODELS / "two_link.xml").read_text()
CTOL = 1e-6


def _require_panda():
    pytest.importorskip("cmeel")  # example-robot-data's prefix package
    import importlib.metadata

    try:
        importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed (pip install -e '.[robots]')")


def _tip_problem(tmp_path: Path, *, target="position = [1.2, 0.0, 0.8]", time=None,
                 end="", m=9) -> Path:  # fmt: skip
    """two_link.xml with a site at the tip of link 2, and a problem whose [end] is ``end``
    (empty: both ends free) with one target on the tip."""
    i = TWO_LINK_XML.rindex('<geom fromto="0 0 0 1 0 0"/>')
    xml = TWO_LINK_XML[:i] + '<site name="tip" pos="1 0 0"/>\n        ' + TWO_LINK_XML[i:]
    (tmp_path / "tip.xml").write_text(xml)
    when = "" if time is None else f"time = {time}\n"
    path = tmp_path / "tip.toml"
    path.write_text(f'name = "two_link_tip"\nmjcf = "tip.xml"\nt_f = 1.0\n[start]\n'
                    f"shoulder = -90.0\nelbow = 0.0\n[end]\n{end}\n[spline]\n"
                    f'control_points = {m}\n[[target]]\nsite = "tip"\n'
                    f"{when}{target}\n")  # fmt: skip
    return path


def _solve(obj, **kw):
    kw = {"tol": 1e-8, "criterion": "relative", **kw}
    return solvers.minimize(obj, method="newton", **kw)


# -- the Panda reaches a gripper pose ------------------------------------------------------


def _doc_block(name: str) -> str:
    """The fenced block of docs/limits.md that follows the marker ``<!-- name -->``."""
    text = (ROOT / "docs" / "limits.md").read_text()
    m = re.search(rf"<!-- {name} -->\s*```[a-z]*\n(.*?)```", text, re.S)
    assert m, f"docs/limits.md has no block marked {name}"
    return m.group(1)


def test_docs_limits_shows_the_reach_problem_file():
    """The worked example's TOML in docs/limits.md is models/robots/panda_reach.toml."""
    assert _doc_block("panda_reach.toml") == REACH.read_text()


@pytest.mark.slow
def test_panda_reaches_its_gripper_pose_in_the_plan_and_the_replay(tmp_path, capsys):
    """docs/limits.md's worked example: ``solve --json`` then ``validate`` on the record."""
    _require_panda()
    record = tmp_path / "reach.json"
    # the doc's command: ctol 1e-7 per row, so that the distance (three rows) is below 1e-6
    code = main(["solve", str(REACH), "--option", "ctol=1e-7", "--json"])
    out = capsys.readouterr().out
    assert code == 0, out[-400:]
    rec = json.loads(out)
    record.write_text(out)
    assert rec["status"] == "converged" and rec["constraint_violation"] <= 1e-7
    built, x = plan_from_record(record)
    obj = built.objective
    assert obj.free_end.size == 7  # the arm's joints; the finger has its [end]
    (target, pos, ang), = obj.constraints.target_errors(x)
    assert pos <= 1e-6 and ang <= 1e-6
    code = main(["validate", str(record), "--json"])
    v = json.loads(capsys.readouterr().out)
    assert code == 0 and v["verdict"] == "pass", v["verdict_line"]
    (tg,) = v["targets"]
    # MuJoCo's own kinematics on the plan: xpos and xquat of panda_link7
    assert tg["plan"]["position_m"] <= 1e-6 and tg["plan"]["orientation_rad"] <= 1e-6
    # in the replay the verdict used
    assert tg["replay_used"] == v["decided_by"]
    assert tg["replay"]["position_m"] <= 1e-3 and tg["replay"]["orientation_rad"] <= 1e-3
    crit = {c["name"]: c for c in v["criteria"]}
    assert crit["target_error"]["passed"] and crit["constraint_violation"]["passed"]
    with capsys.disabled():
        print(f"panda_reach: {rec['iterations']} iterations, {rec['outer_iterations']} "
              f"outer, J = {rec['cost']:.10g}, violation {rec['constraint_violation']:.2e}; "
              f"plan {pos:.2e} m {ang:.2e} rad (ours), {tg['plan']['position_m']:.2e} m "
              f"{tg['plan']['orientation_rad']:.2e} rad (MuJoCo); the verdict's replay "
              f"({tg['replay_used']}) "
              f"{tg['replay']['position_m']:.2e} m {tg['replay']['orientation_rad']:.2e} rad; "
              f"{v['verdict_line']}")  # fmt: skip
    # the J docs/limits.md quotes is this run's (to its 10 digits, up to 1e-7 relative)
    quoted = _doc_block("panda_reach solve")
    assert "status:        converged" in quoted
    J = float(re.search(r"^J: +([0-9.]+)", quoted, re.M).group(1))
    assert rec["cost"] == pytest.approx(J, rel=1e-7)


def test_a_target_beyond_the_arms_reach_is_refused(capsys, tmp_path):
    _require_panda()
    text = REACH.read_text().replace("position = [0.5, 0.2, 0.5]", "position = [2.0, 0.2, 0.5]")
    path = tmp_path / "far.toml"  # its mjcf = "package:…" resolves from anywhere
    path.write_text(text)
    with pytest.raises(ProblemError, match=r"target\[0\] \(body 'panda_link7'\): position "
                                           r"\[2\.0, 0\.2, 0\.5\] m is .* farther than"):
        build(load_problem(path))
    assert main(["solve", str(path)]) == 2
    assert "farther than" in capsys.readouterr().err


def test_a_target_inside_the_reach_ball_that_no_pose_reaches_ends_infeasible(capsys, tmp_path):
    """The elbow (body link2's origin) is always 1 m from the shoulder: a point 0.5 m from it
    is inside the reach ball (1 m) but never reached.  The solve ends infeasible, exit 1."""
    path = _tip_problem(tmp_path, target='position = [0.5, 0.0, 0.0]')
    path.write_text(path.read_text().replace('site = "tip"', 'body = "link2"'))
    code = main(["solve", str(path), "--json"])
    rec = json.loads(capsys.readouterr().out)
    with capsys.disabled():
        print(rec["status"], rec["message"])
    assert code == 1 and rec["status"] == "infeasible" and rec["converged"] is False
    assert rec["constraint_violation"] > 0.4  # the 0.5 m no pose closes


# -- free ends in the harness ----------------------------------------------------------------


@pytest.fixture(scope="module")
def tip(tmp_path_factory):
    """The tip problem (both ends free), built and solved tightly."""
    path = _tip_problem(tmp_path_factory.mktemp("tip"))
    built = build(load_problem(path))
    result = _solve(built.objective, tol=1e-9, ctol=1e-10)
    assert result.status == solvers.Status.CONVERGED, result.message
    return path, built, result


def test_the_tip_problem_frees_both_ends_and_meets_its_target(tip):
    _, built, result = tip
    obj = built.objective
    assert list(obj.free_end) == [0, 1] and obj.n == (9 - 4) * 2 + 2  # 5 interior + 1 end each
    C = obj.control_points(result.x)
    np.testing.assert_array_equal(C[-1], C[-2])  # the motion ends at rest
    (_, pos, _), = obj.constraints.target_errors(result.x)
    assert pos <= 1e-9


def test_refinement_warm_start_reproduces_a_free_end_motion(tip):
    """halved_objective: the finer problem's warm start is the same curve (J equal to the
    quadrature error) with its free ends' last two points still equal; refine runs levels."""
    _, built, result = tip
    fine, xw = refine.halved_objective(built, result.x)
    fo, co = fine.objective, built.objective
    assert xw.shape == (fo.n,) and list(fo.free_end) == [0, 1]
    t = np.linspace(0, 1, 201)
    for a, b in zip(fo.trajectory(xw, t), co.trajectory(result.x, t), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    Cf = fo.control_points(xw)
    np.testing.assert_array_equal(Cf[-1], Cf[-2])
    assert fo.fun(xw) == pytest.approx(co.fun(result.x), rel=1e-8)
    ref = refine.refine(built, rtol=1e-6, tol=1e-8, criterion="relative", max_levels=3,
                        coarse=result)  # fmt: skip
    print("\n".join(ref.lines()))
    assert [lv.status for lv in ref.levels] == ["converged"] * 3
    # each level starts at the previous one's J (its motion) and can only go down
    for prev, lv in zip(ref.levels, ref.levels[1:], strict=False):
        assert lv.start_fun == pytest.approx(prev.fun, rel=1e-7) and lv.fun <= lv.start_fun


def test_multistart_starts_carry_the_free_ends(tip):
    _, built, _ = tip
    obj = built.objective
    starts = multistart.start_points(built, 4, seed=3)
    assert [s.x.shape for s in starts] == [(obj.n,)] * 4
    np.testing.assert_array_equal(starts[0].x, np.clip(obj.x0, obj.lower, obj.upper))
    for s in starts:
        C = obj.control_points(s.x)
        np.testing.assert_array_equal(C[:2], obj.template[:2])  # the fixed start
        assert np.all(s.x >= obj.lower) and np.all(s.x <= obj.upper)
    # a joint whose end the target decides holds its start pose in the minimum-jerk guess
    np.testing.assert_allclose(obj.control_points(starts[1].x), np.broadcast_to(obj.q0, (
        obj.spline.n_ctrl, obj.d)), atol=1e-12)  # fmt: skip
    # the bumps move the interior points, not the free end (the bump vanishes at t_f)
    bumped = obj.control_points(starts[2].x) - obj.control_points(starts[0].x)
    assert np.abs(bumped[2:-2]).max() > 1e-3 and np.abs(bumped[-1]).max() < 1e-12
    ms = multistart.multistart(built, count=4, seed=3, tol=1e-8, criterion="relative")
    assert all(r.result.success for r in ms.runs)
    assert ms.result.constraint_violation <= CTOL


def test_a_free_end_solve_record_validates(tip, tmp_path, capsys):
    """``solve --json`` writes the free ends' tied points; ``plan_from_record`` rebuilds x
    with ``obj.parameters`` and ``validate`` passes the plan; a record whose tied points
    differ is refused."""
    path, _, _ = tip
    assert main(["solve", str(path), "--tol", "1e-8", "--json"]) == 0
    out = capsys.readouterr().out
    rec = json.loads(out)
    (tmp_path / "r.json").write_text(out)
    built, x = plan_from_record(tmp_path / "r.json")
    obj = built.objective
    assert x.shape == (obj.n,)
    C = np.array(rec["control_points"], dtype=float).T
    np.testing.assert_allclose(obj.control_points(x), C, rtol=0, atol=1e-15)
    assert rec["fixed"][0][-1] is False and rec["fixed"][0][-2] is False
    assert main(["validate", str(tmp_path / "r.json")]) == 0
    assert capsys.readouterr().out.splitlines()[-1].startswith("verdict: PASS")
    rec["control_points"][1][-2] += 1e-3  # p_{m−1} no longer equals p_m
    (tmp_path / "bad.json").write_text(json.dumps(rec))
    with pytest.raises(RecordError, match=r"control_points\[1\]\[7\].*its free end: the last two"):
        plan_from_record(tmp_path / "bad.json")


def test_casadi_peer_with_a_free_end_and_a_target_reaches_our_optimum(tip):
    """The peer takes the same target rows (its own forward kinematics in SX) and the free
    ends as one variable each; from our optimum IPOPT stays there: J to 1e-8 relative, the
    rows and their multipliers equal."""
    require("casadi", "casadi")
    from lienewton.harness.bench import casadi_peer

    _, built, result = tip
    obj = built.objective
    peer = casadi_peer.solve(built, tol=1e-10, x0=result.x)
    assert peer.success, peer.status
    assert peer.cost == pytest.approx(result.fun, rel=1e-8)
    np.testing.assert_allclose(peer.constraint_values, obj.constraints.values(peer.x),
                               rtol=0, atol=1e-12)  # fmt: skip
    lam, ours = peer.multipliers, result.multipliers
    np.testing.assert_allclose(lam, ours, rtol=1e-4, atol=1e-6 * np.abs(ours).max())
    print(f"tip target: ours J = {result.fun!r}, IPOPT J = {peer.cost!r} ({peer.iterations} "
          f"iterations); λ ours {np.round(ours, 6).tolist()}, IPOPT "
          f"{np.round(lam, 6).tolist()}")  # fmt: skip


def test_casadi_peer_forms_agree_on_a_free_end_target_problem(tip):
    ca = require("casadi", "casadi")
    from lienewton.harness.bench import casadi_peer

    _, built, result = tip
    obj = built.objective
    for mapped in (False, True):
        nlp, *_ = casadi_peer.build_nlp(built, mapped=mapped)
        f = ca.Function("f", [nlp["x"]], [nlp["f"], nlp["g"]])
        fv, gv = (np.asarray(v).ravel() for v in f(result.x))
        assert fv[0] == pytest.approx(obj.fun(result.x), rel=1e-12)
        np.testing.assert_allclose(gv, obj.constraints.values(result.x), rtol=0, atol=1e-12)


# -- the replay's target error between steps ---------------------------------------------------


def test_replay_target_error_between_steps_is_interpolated(tmp_path):
    """A target at t* = 0.5005 s: a quarter of the way between two 2 ms steps, on the grid of
    a 0.5 ms replay.  The interpolated error of the 2 ms replay equals the 0.5 ms replay's
    to 1e-6 m; read at the nearest step instead it is off by the tip's travel in 0.5 ms."""
    import mujoco

    path = _tip_problem(tmp_path, time=0.5005, end="shoulder = 0.0\nelbow = 90.0")
    built = build(load_problem(path))
    result = _solve(built.objective, ctol=1e-10)
    assert result.status == solvers.Status.CONVERGED, result.message
    m, _ = replay_model(built, 2e-3)
    coarse, fine = replay(built, result.x, 2e-3), replay(built, result.x, 5e-4)
    (a,) = cc.replay_target_errors(built, result.x, m, coarse)
    (b,) = cc.replay_target_errors(built, result.x, m, fine)
    assert a[1] is None and b[1] is None  # a position target: no orientation part
    d = mujoco.MjData(m)
    d.qpos[:] = coarse.q_sim[250]  # t = 0.5 s, the step before t*
    mujoco.mj_kinematics(m, d)
    nearest = float(np.linalg.norm(d.site_xpos[0] - [1.2, 0.0, 0.8]))
    print(f"t* = 0.5005 s: 2 ms replay (interpolated) {a[0]:.3g} m, 0.5 ms replay {b[0]:.3g} "
          f"m, nearest 2 ms step {nearest:.3g} m")  # fmt: skip
    assert a[0] <= 1e-3 and abs(a[0] - b[0]) <= 1e-6
    assert nearest > 100 * max(abs(a[0] - b[0]), 1e-9)
