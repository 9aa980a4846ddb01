"""Under-actuated trees (issue 24): the C1 spline, the passive rows τ_p = 0, the counts.

Against things we did not write:

* the C1 spline: scipy's ``BSpline`` (its knots are the independent transcription's,
  tests/swingup_peer.py) — q̇ continuous at every interior knot, q̈ jumping there, and knot
  insertion (refinement) keeping both the curve and the continuity;
* the passive rows: MuJoCo's ``mj_inverse`` (``qfrc_inverse`` of the passive joints, or of
  the unactuated motions when a tendon actuator couples joints) at the collocation points
  of Hypothesis trees with random passive joints and of the dm-control acrobot and
  cart-pole, and central differences of their values and Jacobians;
* the problem checks: each refusal names its key and gives the arithmetic.
"""

from __future__ import annotations

import importlib.metadata

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.interpolate import BSpline
from swingup_peer import c1_knots
from test_constraints import check_constraint_derivatives

from lienewton.dynamics.bspline import ClampedBSpline, control_points_for
from lienewton.dynamics.build import PASSIVE_NODES, build
from lienewton.models.errors import ProblemError
from lienewton.models.problem import load_problem, parse_problem
from randmodels import tree_spec

SUITE = "package:dm-control/dm_control/suite/"


def _require_dm_control() -> None:
    try:
        importlib.metadata.distribution("dm-control")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("dm-control is not installed (pip install -e '.[robots]')")


def _swingup(tmp_path, name="cartpole", **spline) -> dict:
    """A swing-up problem table on a dm-control model (its own file's keys)."""
    _require_dm_control()
    if name == "cartpole":
        start, end = {"slider": 0.0, "hinge_1": 180.0}, {"slider": 0.0, "hinge_1": 0.0}
    else:
        start, end = {"shoulder": 180.0, "elbow": 0.0}, {"shoulder": 0.0, "elbow": 0.0}
    return {"name": name, "mjcf": f"{SUITE}{name}.xml", "t_f": 2.5, "start": start,
            "end": end, "spline": spline or {"spans": 6}}  # fmt: skip


def _parse(tmp_path, data):
    return parse_problem(data, str(tmp_path / "p.toml"), base=tmp_path)


# -- the C1 spline -------------------------------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 12), st.integers(2, 5), st.data())
def test_splines_of_lower_continuity_against_scipy(spans, degree, data):
    """Every interior knot repeated k − c times: the knots, the curve and its derivatives
    are scipy's, q^(c) is continuous at the knots and q^(c+1) jumps; halving the spans keeps
    the curve and the continuity."""
    c = data.draw(st.integers(1, degree - 1))
    t_f = data.draw(st.floats(0.5, 5.0))
    s = ClampedBSpline.from_spans(spans, degree, t_f, c)
    m = (spans - 1) * (degree - c) + degree + 1
    assert s.n_ctrl == control_points_for(spans, degree, c) == m
    assert s.continuity == (c if spans > 1 else degree - 1)
    assert len(s.spans) == spans
    if degree == 3 and c == 1:  # the independent transcription's knots
        np.testing.assert_array_equal(s.knots, c1_knots(spans, t_f))
    rng = np.random.default_rng(spans * 10 + degree)
    C = rng.standard_normal((s.n_ctrl, 2))
    ref = BSpline(s.knots, C, degree)
    t = np.linspace(0.0, t_f, 57)
    for nu in range(3):
        np.testing.assert_allclose(s.basis(t, nu) @ C, ref.derivative(nu)(t) if nu else ref(t),
                                   rtol=1e-11, atol=1e-9 * max(1.0, np.abs(C).max()))  # fmt: skip
    knots = np.unique(s.knots)[1:-1]
    eps = 1e-8 * t_f
    if knots.size:
        left, right = knots - eps, knots + eps
        nxt = ref.derivative(c + 1)
        # q^(c) moves by at most 2 eps max|q^(c+1)| across a knot where it is continuous
        drift = 2 * eps * np.maximum(np.abs(nxt(left)), np.abs(nxt(right))).max()
        jump_c = np.abs(ref.derivative(c)(right) - ref.derivative(c)(left)).max()
        assert jump_c <= 2 * drift + 1e-9 * (1 + np.abs(ref.derivative(c)(knots)).max())
        # generic control points: q^(c+1) jumps at the knots, by far more than that drift
        assert np.abs(nxt(right) - nxt(left)).max() >= 1e3 * drift / t_f
    fine, Q = s.halve_spans(C)
    assert fine.continuity == s.continuity and len(fine.spans) == 2 * spans
    np.testing.assert_allclose(fine.knots, ClampedBSpline.from_spans(2 * spans, degree, t_f,
                                                                     s.continuity).knots,
                               rtol=0, atol=1e-14 * t_f)  # fmt: skip
    for nu in range(3):
        np.testing.assert_allclose(fine.basis(t, nu) @ Q, s.basis(t, nu) @ C, rtol=1e-9,
                                   atol=1e-8 * max(1.0, np.abs(C).max()) * t_f ** -nu)  # fmt: skip


def test_a_control_point_count_that_no_c1_spline_has_is_refused_with_the_arithmetic(tmp_path):
    _require_dm_control()
    data = _swingup(tmp_path, control_points=9)
    with pytest.raises(ProblemError, match=r"key 'spline.control_points': got 9, but the "
                       r"spline is C1 \(the default for a tree with passive joints; "
                       r"continuity = 1\).*9 − 4 = 5 is not a multiple of 2; expected e.g. "
                       r"8 or 10"):
        build(_parse(tmp_path, data))
    assert build(_parse(tmp_path, _swingup(tmp_path, control_points=10))).objective.spline \
        .continuity == 1  # fmt: skip
    # C2 is an option (with 1 point per span by default): 9 control points = 6 spans
    obj = build(_parse(tmp_path, _swingup(tmp_path, control_points=9, continuity=2))).objective
    assert obj.spline.continuity == 2 and len(obj.spline.spans) == 6
    assert obj.constraints.node_rows[-1][1].t.size == 6


@pytest.mark.parametrize(
    ("spline", "colloc", "match"),
    [
        # C2 at the 10 cost nodes: 10 S rows against 2 (S − 1) free parameters
        ({"spans": 6, "continuity": 2}, 10,
         r"key 'collocation.points_per_span': 1 passive row\(s\) × 10 collocation points per "
         r"span × 6 spans = 60 equalities τ_p = 0 against N = 2 joints × 5 free control "
         r"points = 10 free parameters of the C2 spline \(1 new control points"),
        # C2 with 2 Gauss points: 2S rows against 2S − 2
        ({"spans": 6, "continuity": 2}, 2, r"= 12 equalities τ_p = 0 against N = 2 joints × 5"),
        # C1 at 3 points per span with two spans: 6 rows against 4
        ({"spans": 2}, 3, r"1 passive row\(s\) × 3 collocation points per span × 2 spans = 6"),
    ],
)  # fmt: skip
def test_counts_that_over_determine_the_motion_are_refused(tmp_path, spline, colloc, match):
    data = _swingup(tmp_path, **spline) | {"collocation": {"points_per_span": colloc}}
    with pytest.raises(ProblemError, match=match):
        build(_parse(tmp_path, data))


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d["spline"].update(control_points=10),
         r"key 'spline': gives both 'control_points' and 'spans'"),
        (lambda d: d.update(spline={}),
         r"missing key 'spline.control_points' \(or 'spline.spans'\)"),
        (lambda d: d["spline"].update(continuity=3), r"key 'spline.continuity': got 3, expected "
                                                     r"an integer in \[1, degree − 1 = 2\]"),
        (lambda d: d["spline"].update(spans=0), r"key 'spline.spans'"),
        # one C1 span has 4 control points, the fixed ends need 5
        (lambda d: d["spline"].update(spans=1), r"key 'spline.spans': got 1, which gives 4 "
                                                r"control points at degree 3, continuity 1; "
                                                r"expected at least 2 \(5 "
                                                r"control points: 2 fixed at the start, 2 at "
                                                r"the end, and one free\)$"),
        (lambda d: d.update(collocation={"points": 2}), r"unknown key 'points' in \[collocation\]"),
        (lambda d: d["start"].pop("hinge_1"), r"missing key 'start.hinge_1': 'hinge_1' is a "
                                              r"passive joint .*cannot be posed"),
        (lambda d: d["end"].pop("slider"), r"missing key 'end.slider' \(every actuated joint "
                                           r"needs one; only the passive joints \['hinge_1'\]"),
    ],
)  # fmt: skip
def test_problem_keys_are_checked(tmp_path, edit, match):
    data = _swingup(tmp_path)
    edit(data)
    with pytest.raises(ProblemError, match=match):
        build(_parse(tmp_path, data))


def test_collocation_on_a_fully_actuated_problem_is_refused():
    p = load_problem("two_link").replace(collocation_points=2)
    with pytest.raises(ProblemError, match=r"key 'collocation.points_per_span': every joint "
                       r"of .* is actuated"):
        build(p)


def test_a_passive_joint_may_leave_its_end_free(tmp_path):
    data = _swingup(tmp_path)
    data["end"].pop("hinge_1")
    obj = build(_parse(tmp_path, data)).objective
    assert obj.free_end.tolist() == [1] and obj.n == 2 * (obj.spline.n_ctrl - 4) + 1


def test_the_underactuated_closed_chain_and_the_free_base_stay_refused(tmp_path):
    p = load_problem("closed_chain")
    xml = open(p.mjcf).read()  # drop the joint3 motor: 2 actuators for 3 DOF
    path = tmp_path / "chain.xml"
    path.write_text(xml.replace('<motor name="joint3" joint="joint3" gear="1"/>', ""))
    # the loop closure finds no DOF-sized set of driven joints (its own refusal)
    with pytest.raises(ProblemError, match=r"no 3 of the actuated joints \['joint1', "
                       r"'joint2'\] .*cannot be driven by them"):
        build(p.replace(mjcf=str(path), independent=()))
    free = tmp_path / "free.xml"
    free.write_text('<mujoco><worldbody><body name="b"><freejoint name="base"/>'
                    '<geom size="0.1" mass="1"/><body><joint name="j" axis="0 1 0"/>'
                    '<geom size="0.1" mass="1"/></body></body></worldbody>'
                    '<actuator><motor joint="j"/></actuator></mujoco>')  # fmt: skip
    data = {"name": "free", "mjcf": str(free), "t_f": 1.0, "start": {"j": 0.0},
            "end": {"j": 10.0}, "spline": {"spans": 4}}  # fmt: skip
    with pytest.raises(ProblemError, match=r"free"):
        build(_parse(tmp_path, data))


def test_no_actuator_on_a_moving_joint_cannot_be_posed(tmp_path):
    """The motor drives only a held joint: nothing could move the others."""
    xml = ('<mujoco><worldbody><body><joint name="a" axis="0 1 0"/><geom type="capsule" '
           'size="0.1" fromto="0 0 0 0 0 1" mass="1"/><body pos="0 0 1"><joint name="b" '
           'axis="0 1 0"/><geom type="capsule" size="0.1" fromto="0 0 0 0 0 1" mass="1"/>'
           '</body></body></worldbody>'
           '<actuator><motor joint="b"/></actuator></mujoco>')  # fmt: skip
    path = tmp_path / "m.xml"
    path.write_text(xml)
    data = {"name": "m", "mjcf": str(path), "t_f": 1.0, "start": {"a": 0.0},
            "end": {"a": 10.0}, "spline": {"spans": 4}, "hold": {"b": 0.0}}  # fmt: skip
    with pytest.raises(ProblemError, match=r"no actuator of .* moves any of the joints \['a'\]"):
        build(_parse(tmp_path, data))


# -- the passive rows against MuJoCo --------------------------------------------------------


def _mujoco_passive(built, x, t) -> np.ndarray:
    """τ_p (T, p) = Nᵀ Eᵀ qfrc_inverse at t, from MuJoCo's own model of the file (limits
    and contacts off: the plan's equations)."""
    m = mujoco.MjModel.from_xml_path(built.problem.mjcf)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    d = mujoco.MjData(m)
    q, qd, qdd = built.objective.joint_states(x, t)
    K = built.actuation.passive @ built.objective.stage.E.T
    out = []
    for s in range(len(t)):
        d.qpos[:], d.qvel[:], d.qacc[:] = q[s], qd[s], qdd[s]
        mujoco.mj_inverse(m, d)
        out.append(K @ d.qfrc_inverse)
    return np.array(out)


def _passive_rows(built, x):
    cons = built.objective.constraints
    for i, (rows, nodes) in enumerate(cons.node_rows):
        if nodes.name == PASSIVE_NODES:
            offset = sum(r.rows * n.t.size for r, n in cons.node_rows[:i])
            c = cons.values(x)[offset : offset + rows.rows * nodes.t.size]
            return c.reshape(nodes.t.size, rows.rows), nodes.t
    raise AssertionError("no passive rows")


@pytest.mark.parametrize("name", ["cartpole", "acrobot"])
def test_dm_control_swingups_passive_rows_are_mujocos(tmp_path, name):
    built = build(_parse(tmp_path, _swingup(tmp_path, name, spans=5)))
    assert built.underactuated and built.structure == "coupled_tree"
    passive = {"cartpole": "hinge_1", "acrobot": "shoulder"}[name]
    assert built.actuation.passive_joints == (passive,)
    obj = built.objective
    rng = np.random.default_rng(7)
    x = obj.x0 + 0.3 * rng.standard_normal(obj.n)
    c, t = _passive_rows(built, x)
    assert t.size == 2 * 5  # two Gauss–Legendre points per span
    gl = np.polynomial.legendre.leggauss(2)[0]
    spans = obj.spline.spans
    np.testing.assert_allclose(t, ((spans[:, [0]] + spans[:, [1]]) / 2
                                   + (spans[:, [1]] - spans[:, [0]]) / 2 * gl).ravel())  # fmt: skip
    ref = _mujoco_passive(built, x, t)
    np.testing.assert_allclose(c, ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())
    first = obj.constraints.m - t.size  # the passive rows come after the actuator's
    assert obj.constraints.label(first) == (f"passive joint {passive!r} torque = 0 N·m at "
                                            f"t = {t[0]:.4g} s")  # fmt: skip
    check_constraint_derivatives(obj, x, rng)


def _passive_tree_xml(spec, rng, tendon: bool) -> tuple[str, list[str]]:
    """The random tree with motors (random gears) on a random nonempty proper subset of its
    joints; with ``tendon``, one more fixed tendon of two passive joints driven by a motor
    (so that the unactuated motions are not single joints)."""
    xml = spec.xml()
    m = mujoco.MjModel.from_xml_string(xml)
    n = m.njnt
    assume(n >= 2)
    perm = rng.permutation(n)
    k = int(rng.integers(1, n))  # driven joints: at least one, not all
    driven, passive = sorted(perm[:k]), sorted(perm[k:])
    lines = [f'    <motor name="m{j}" joint="j{j}" gear="{float(rng.uniform(0.5, 3.0))!r}"/>'
             for j in driven]  # fmt: skip
    extra = ""
    if tendon and len(passive) >= 2:
        a, b = passive[:2]
        c1, c2 = (float(v) for v in rng.uniform(0.5, 1.5, 2) * rng.choice([-1, 1], 2))
        extra = (f'  <tendon><fixed name="t"><joint joint="j{a}" coef="{c1!r}"/>'
                 f'<joint joint="j{b}" coef="{c2!r}"/></fixed></tendon>\n')  # fmt: skip
        lines.append('    <motor name="mt" tendon="t" gear="1.3"/>')
    block = extra + "  <actuator>\n" + "\n".join(lines) + "\n  </actuator>\n"
    return xml.replace("</mujoco>", block + "</mujoco>"), [f"j{j}" for j in range(n)]


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow,
          HealthCheck.function_scoped_fixture])  # fmt: skip
@given(tree_spec(min_bodies=2, max_bodies=4, max_joints_per_body=2), st.booleans(),
       st.integers(0, 2**32 - 1))  # fmt: skip
def test_random_passive_trees_rows_are_mujocos(tmp_path, spec, tendon, seed):
    """Random trees, random passive joints (and a tendon motor coupling two of them): the
    rows are Nᵀ qfrc_inverse at the collocation points, N an orthonormal basis of the
    motions no actuator reaches (M N = 0), and their derivatives are exact."""
    rng = np.random.default_rng(seed)
    xml, names = _passive_tree_xml(spec, rng, tendon)
    path = tmp_path / "tree.xml"
    path.write_text(xml)
    m = mujoco.MjModel.from_xml_string(xml)
    deg = 'angle="degree"' in xml
    start, end = {}, {}
    for j, name in enumerate(names):
        hinge = int(m.jnt_type[j]) == 3
        s = 180 / np.pi if hinge and deg else 1.0
        a, b = rng.uniform(-0.4, 0.4, 2) * (1.0 if hinge else 0.3)
        start[name], end[name] = float(a * s), float(b * s)
    d = len(names)
    data = {"name": "tree", "mjcf": str(path), "t_f": 1.0, "start": start, "end": end,
            "spline": {"spans": d + 2}, "quadrature": {"points_per_span": 3}}  # fmt: skip
    built = build(parse_problem(data, str(path), base=tmp_path))
    act = built.actuation
    assert act.underactuated
    N = act.passive
    np.testing.assert_allclose(N @ N.T, np.eye(N.shape[0]), atol=1e-12)  # orthonormal rows
    np.testing.assert_allclose(act.M @ N.T, 0.0, atol=1e-10 * max(1, np.abs(act.M).max()))
    assert N.shape[0] + act.rank == d
    obj = built.objective
    x = obj.x0 + 0.1 * rng.standard_normal(obj.n)
    c, t = _passive_rows(built, x)
    ref = _mujoco_passive(built, x, t)
    np.testing.assert_allclose(c, ref, rtol=1e-9, atol=1e-9 * (1 + np.abs(ref).max()))
    check_constraint_derivatives(obj, x, rng)


def test_the_forces_are_the_actuated_part_of_mujocos_inverse_dynamics(tmp_path):
    """u = τ_elbow / gear for the acrobot: MuJoCo's qfrc_inverse on the elbow over its gear
    at the cost's nodes (where the passive torque is not imposed)."""
    built = build(_parse(tmp_path, _swingup(tmp_path, "acrobot", spans=4)))
    obj = built.objective
    x = obj.x0 + 0.2 * np.random.default_rng(3).standard_normal(obj.n)
    t = obj.quad.t
    m = mujoco.MjModel.from_xml_path(built.problem.mjcf)
    d = mujoco.MjData(m)
    q, qd, qdd = obj.joint_states(x, t)
    ref = []
    for s in range(len(t)):
        d.qpos[:], d.qvel[:], d.qacc[:] = q[s], qd[s], qdd[s]
        mujoco.mj_inverse(m, d)
        ref.append(d.qfrc_inverse[1] / m.actuator_gear[0, 0])
    np.testing.assert_allclose(obj.torques(x, t)[:, 0], ref, rtol=1e-10, atol=1e-12)
