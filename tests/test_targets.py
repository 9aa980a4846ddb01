"""Task-space targets and free ends (dynamics/targets.py, the [[target]] keys, free ends).

* The target rows of a random plan equal MuJoCo's ``site_xpos`` / ``xpos`` and the
  rotation vector of R*ᵀ ``site_xmat`` (scipy's log) at the target time, on Hypothesis trees
  with random sites, plain and coupled; their derivatives (with the free-end parameters)
  against central differences.
* A joint that ``[end]`` leaves out (one the target's site moves with) ends at rest with
  p_{m−1} = p_m, and ∇J and ∇²J stay exact and banded with the tied parameter.
* An unreachable target is refused (farther than the chain's length; fixed by the start or
  the end pose) naming it, or the solve ends ``infeasible`` (a planar arm asked to leave
  its plane), never ``converged``.
* A 7-DOF arm (example-robot-data's Panda URDF) reaches a hand position and orientation to
  1e-6 m and rad in the plan, checked against MuJoCo's ``xpos`` / ``xquat``.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from test_constraints import check_constraint_derivatives, random_actuators, random_problem
from test_objective import _check_derivatives

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.models.errors import ProblemError
from lienewton.models.problem import load_problem, parse_problem, robot_problems
from randmodels import tree_spec


def _quat_wxyz(R) -> list[float]:
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return [float(w), float(x), float(y), float(z)]


def _site_problem(tmp_path, spec, seed, actuated, free):
    """A random tree with sites; a target on a random moving site at a random time, its
    pose at another random state (so it is reachable); ``free`` joints left out of [end]."""
    rng = np.random.default_rng(seed)
    xml = spec.xml()
    m = mujoco.MjModel.from_xml_string(xml)
    from lienewton.models.mjcf import load_mjcf

    moving = [i for i, site in enumerate(load_mjcf(xml).sites) if site.frame >= 0]
    if not moving:
        return None
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
    hinge = {n: int(m.jnt_type[j]) == 3 for j, n in enumerate(names)}
    if actuated:
        types = ["hinge" if hinge[n] else "slide" for n in names]
        xml = xml.replace("</mujoco>", random_actuators(rng, names, types) + "</mujoco>")
    d = mujoco.MjData(m)
    d.qpos[:] = rng.uniform(-1, 1, m.nq)
    mujoco.mj_kinematics(m, d)
    s = int(rng.choice(moving))  # MuJoCo's site order is the loader's
    site = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, s)
    target = {"site": site, "time": float(rng.uniform(0.2, 1.0)),
              "position": d.site_xpos[s].tolist(),
              "orientation": _quat_wxyz(d.site_xmat[s].reshape(3, 3))}  # fmt: skip
    if rng.uniform() < 0.3:
        del target["orientation"]
    elif rng.uniform() < 0.3:
        del target["position"]
    built = random_problem(tmp_path, xml, rng, hinge, extra={"target": [target]})
    # the joints the site moves with, from MuJoCo's tree: those [end] may leave out
    b, chain = int(m.site_bodyid[s]), set()
    while b > 0:
        chain |= {names[j] for j in range(m.njnt) if int(m.jnt_bodyid[j]) == b}
        b = int(m.body_parentid[b])
    on = sorted(k for k in built.problem.end if k in chain)
    if free and on:
        p = built.problem
        left = on[: max(1, len(on) // 2)]
        built = build(p.replace(end={k: v for k, v in p.end.items() if k not in left}))
    return built, rng, target


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow,
          HealthCheck.function_scoped_fixture])  # fmt: skip
@given(tree_spec(min_bodies=1, max_bodies=4, max_joints_per_body=2, sites=True),
       st.integers(0, 2**32 - 1), st.booleans(), st.booleans())  # fmt: skip
def test_target_rows_equal_mujocos_site_pose(tmp_path, spec, seed, actuated, free):
    case = _site_problem(tmp_path, spec, seed, actuated, free)
    if case is None:
        return  # no site drawn: nothing to target
    built, rng, target = case
    obj = built.objective
    cons = obj.constraints
    x = obj.x0 + 0.1 * rng.standard_normal(obj.n)
    t = target["time"]
    tb = next(b for b in cons.target_list)
    rows = cons.values(x)[-tb.rows :]
    m = mujoco.MjModel.from_xml_string(built.model.xml or open(built.model.source).read())
    d = mujoco.MjData(m)
    d.qpos[:] = obj.joint_states(x, np.array([t]))[0][0]
    mujoco.mj_kinematics(m, d)
    s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, target["site"])
    want = []
    if "position" in target:
        want.append(d.site_xpos[s])
    if "orientation" in target:
        w, xq, yq, zq = target["orientation"]
        R_star = Rotation.from_quat([xq, yq, zq, w]).as_matrix()
        want.append(Rotation.from_matrix(R_star.T @ d.site_xmat[s].reshape(3, 3)).as_rotvec())
    np.testing.assert_allclose(rows, np.concatenate(want), rtol=0, atol=1e-12)
    check_constraint_derivatives(obj, x, rng)


def test_free_end_ends_at_rest_with_exact_banded_derivatives(tmp_path):
    """Two-link, elbow free (link2's orientation at t_f decides it: q1 + q2 = 60°):
    p_{m−1} = p_m for the elbow, q̇ = 0 at t_f for both joints, ∇J and ∇²J against central
    differences, banded."""
    p = load_problem("two_link")
    half = np.deg2rad(60.0) / 2  # a rotation about −y
    quat = (float(np.cos(half)), 0.0, -float(np.sin(half)), 0.0)
    built = build(p.replace(end={"shoulder": 0.0},
                            targets=_two_link_target(p, None, orientation=quat)))  # fmt: skip
    obj = built.objective
    assert obj.n == 5 * 2 + 1 and obj.free_end.tolist() == [1]
    rng = np.random.default_rng(7)
    x = obj.x0 + 0.3 * rng.standard_normal(obj.n)
    C = obj.control_points(x)
    assert C[-1, 1] == C[-2, 1] == x[-1] and C[-1, 0] == C[-2, 0] == 0.0
    np.testing.assert_array_equal(obj.parameters(C), x)
    _, qd, _ = obj.trajectory(x, np.array([1.0]))
    assert np.abs(qd).max() <= 1e-12
    _check_derivatives(obj, x)
    check_constraint_derivatives(obj, x, rng)


def _two_link_target(p, position, time=None, orientation=None):
    from lienewton.models.problem import TargetSpec

    return (TargetSpec("target[0]", body="link2", time=time,
                       position=None if position is None else tuple(position),
                       orientation=orientation),)  # fmt: skip


def test_an_obviously_unreachable_target_is_refused():
    p = load_problem("two_link")
    with pytest.raises(ProblemError, match=r"target\[0\] \(body 'link2'\): position \[3.0, 0.0, "
                                           r"0.0\] m is 3 m from \[0.0, 0.0, 0.0\], farther "
                                           r"than the 1 m its chain can reach"):  # fmt: skip
        build(p.replace(end={"shoulder": 0.0}, targets=_two_link_target(p, [3.0, 0.0, 0.0])))


def test_a_target_no_free_joint_moves_is_refused():
    p = load_problem("two_link")
    # at t = 0 the start pose decides it (link2's origin is at (0, 0, -1) there)
    with pytest.raises(ProblemError, match=r"target\[0\] \(body 'link2'\) position x = 0.5 m at "
                                           r"t = 0 s: the plan gives [-0-9.e]+ whatever its free"):
        build(p.replace(targets=_two_link_target(p, [0.5, 0.0, 0.0], time=0.0)))
    # at t_f with every joint in [end]: the end pose decides it
    with pytest.raises(ProblemError, match="position x = 0 m at t = 1 s: the plan gives 1"):
        build(p.replace(targets=_two_link_target(p, [0.0, 0.0, 1.0])))
    # off the plane the arm moves in: no joint ever changes y
    with pytest.raises(ProblemError, match="position y = 0.5 m at t = 0.5 s: the plan gives 0"):
        build(p.replace(targets=_two_link_target(p, [0.0, 0.5, 0.5], time=0.5)))
    # ... and a target the fixed end pose meets is fine (the elbow is at (1, 0, 0) at t_f)
    assert build(p.replace(targets=_two_link_target(p, [1.0, 0.0, 0.0]))).objective.constraints


def test_an_unreachable_target_within_the_reach_bound_ends_infeasible():
    """link2's origin (the elbow) is always 1 m from the shoulder: a point 0.5 m away passes
    the reach bound, no plan meets it, and the solve says so."""
    p = load_problem("two_link")
    built = build(p.replace(targets=_two_link_target(p, [0.5, 0.0, 0.0], time=0.5)))
    result = solvers.minimize(built.objective, method="newton", tol=1e-6, criterion="relative")
    print(f"unreachable: {result.status.name}, {result.outer_iterations} outer, violation "
          f"{result.constraint_violation:.3g} ({result.worst_constraint})")  # fmt: skip
    assert result.status == solvers.Status.INFEASIBLE, result.message
    # the elbow is ≥ 0.5 m from the point, so the worse of the x and z rows is ≥ 0.5/√2
    assert not result.success and result.constraint_violation >= 0.5 / np.sqrt(2) - 1e-9
    assert "target[0] (body 'link2') position" in result.worst_constraint


@pytest.mark.parametrize("target, message", [
    ({"position": [0, 0, 1]}, r"key 'target\[0\]': names no frame; expected exactly one of"),
    ({"site": "a", "body": "b", "position": [0, 0, 1]}, r"names \['site', 'body'\]"),
    ({"body": "link2"}, r"key 'target\[0\]': no 'position' or 'orientation'"),
    ({"body": "link2", "position": [0, 1]}, r"key 'target\[0\].position': got \[0, 1\], "
                                            "expected a list of 3 numbers"),
    ({"body": "link2", "orientation": [0, 0, 0, 0]}, r"key 'target\[0\].orientation': got "
                                                     r"\[0, 0, 0, 0\], expected a nonzero"),
    ({"body": "link2", "position": [0, 0, 1], "time": 2.0}, r"key 'target\[0\].time': got 2.0, "
                                                             r"expected a time in \[0, t_f = 1\]"),
    ({"body": "link2", "position": [0, 0, 1], "frame": "world"}, r"unknown key 'frame' in "
                                                                  r"\[target\[0\]\]"),
    ({"body": "hand", "position": [0, 0, 1]}, r"key 'target\[0\].body': no body 'hand' in"),
])  # fmt: skip
def test_target_keys_are_checked(tmp_path, target, message):
    p = load_problem("two_link")
    data = {"mjcf": p.mjcf, "t_f": 1.0, "start": p.start, "end": {"shoulder": 0.0},
            "spline": {"control_points": 7}, "target": [target]}  # fmt: skip
    with pytest.raises(ProblemError, match=message) as info:
        build(parse_problem(data, str(tmp_path / "reach.toml"), base=tmp_path))
    assert "reach.toml" in str(info.value) and "\n" not in str(info.value)


def test_a_missing_end_needs_a_target(tmp_path):
    p = load_problem("two_link")
    with pytest.raises(ProblemError, match=r"missing key 'end.elbow' .*, unless a \[\[target\]\] "
                                           "decides the end"):
        build(p.replace(end={"shoulder": 0.0}))


# -- a 7-DOF arm reaching a hand pose ---------------------------------------------------------


def _panda():
    path = next(p for p in robot_problems() if p.stem == "panda_urdf")
    try:
        return load_problem(path)
    except ProblemError:
        pytest.skip("example-robot-data is not installed (pip install -e '.[robots]')")


def test_panda_reaches_a_hand_pose():
    """The arm's end is free; the hand (MuJoCo fuses panda_hand into panda_link7) must reach
    the pose it has at a chosen arm configuration, 10 cm higher."""
    p = _panda()
    m = mujoco.MjModel.from_xml_path(p.mjcf) if p.mjcf.endswith(".xml") else None
    from lienewton.models.mjcf import compile_source

    m = compile_source(p.mjcf)
    d = mujoco.MjData(m)
    goal = {"panda_joint1": 40.0, "panda_joint2": -10.0, "panda_joint3": 10.0,
            "panda_joint4": -110.0, "panda_joint5": 10.0, "panda_joint6": 110.0,
            "panda_joint7": 50.0}  # fmt: skip
    for name, deg in goal.items():
        d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)]] = \
            np.deg2rad(deg)
    mujoco.mj_kinematics(m, d)
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "panda_link7")
    position = (d.xpos[b] + [0.0, 0.0, 0.1]).tolist()
    orientation = d.xquat[b].tolist()  # (w, x, y, z)
    from lienewton.models.problem import TargetSpec

    problem = p.replace(end={"panda_finger_joint1": p.end["panda_finger_joint1"]},
                        targets=(TargetSpec("target[0]", body="panda_link7",
                                            position=tuple(position),
                                            orientation=tuple(orientation)),))  # fmt: skip
    built = build(problem)
    obj = built.objective
    assert obj.free_end.size == 7
    result = solvers.minimize(obj, method="newton", tol=1e-6, criterion="relative")
    print(f"panda reach: {result.status.name}, {result.nit} iterations, "
          f"{result.outer_iterations} outer, J = {result.fun:.8g}, violation "
          f"{result.constraint_violation:.2e}")  # fmt: skip
    assert result.status == solvers.Status.CONVERGED, result.message
    (_, pos_err, ang_err), = obj.constraints.target_errors(result.x)
    assert pos_err <= 1e-6 and ang_err <= 1e-6
    # MuJoCo's own pose of the plan's end state
    d.qpos[:] = obj.joint_states(result.x, np.array([obj.spline.t_f]))[0][0]
    mujoco.mj_kinematics(m, d)
    assert np.linalg.norm(d.xpos[b] - position) <= 1e-6
    dq = np.zeros(3)
    mujoco.mju_subQuat(dq, d.xquat[b], np.array(orientation))
    assert np.linalg.norm(dq) <= 1e-6
