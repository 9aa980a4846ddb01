"""Hard constraints of the transcription (dynamics/constraints.py, outputs.py, limits.py).

Every row family's values, Jacobian, ``hessian(x, mult)`` and the one-pass
``lagrangian_hess`` are compared with central differences (values → Jacobian, Jᵀμ →
Σμ∇²c), on

* Hypothesis trees with random actuators (motors, position, velocity and general servos
  with random gains, gears, ctrlrange and forcerange, some sides unlimited), with and
  without joint couplings (MJCF joint equalities: the followers' MJCF ranges become rows),
  with velocity limits on every joint and ``[limits.force]`` rows;
* the bundled closed chains (closed_chain, rower): force rows on the split's forces, the
  loop-closed q and q̇ of dependent joints (a range on the parallelogram's elbow, velocity
  limits on the passive joints), through the loop map's curvature.

Structure: every row's nonzeros lie in one window of bandwidth + 1 parameters (the
solvers' check), the Hessians are banded with the objective's bandwidth, and
``lagrangian_hess`` equals ∇²J + Σ mult ∇²c from the two separate passes.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from lienewton.dynamics.build import build
from lienewton.models.problem import load_problem, parse_problem
from lienewton.solvers.constraints import check_jacobian
from randmodels import assert_rel, chain_xml, tree_spec

H_VALUES = 1e-6  # central-difference step for Jc from c
# row kinds, by their labels (dynamics/limits.py, dynamics/targets.py)
FAMILIES = (" ctrl in ", " force in ", "torque in ", " position in ", " velocity in ",
            " position x", " orientation error")
H_JAC = 1e-5  # central-difference step for Σμ∇²c from Jcᵀμ


# -- random actuated models ------------------------------------------------------------


def _fmt(v) -> str:
    return " ".join(repr(float(x)) for x in np.atleast_1d(v))


def random_actuators(rng, joints, types, kinds=("motor", "position", "velocity", "general")):
    """One joint-transmission actuator per joint, of a random kind, with random gear, gains,
    bias, and limits (each of ctrlrange / forcerange present or not).

    Returns the <actuator> block of MJCF text.
    """
    lines = []
    for j, (name, jt) in enumerate(zip(joints, types, strict=True)):
        kind = str(rng.choice(kinds))
        gear = float(rng.choice([-1, 1]) * rng.uniform(0.5, 2.0))
        attrs = [f'name="a{j}"', f'joint="{name}"', f'gear="{gear!r}"']
        scale = 1.0 if jt == "hinge" else 0.3
        lo = float(rng.uniform(-2.0, -0.1) * scale)
        hi = float(rng.uniform(0.1, 2.0) * scale)
        if rng.uniform() < 0.8:
            attrs.append(f'ctrlrange="{lo!r} {hi!r}"')
            if rng.uniform() < 0.15:  # given but switched off: MuJoCo ignores it
                attrs.append('ctrllimited="false"')
        if rng.uniform() < 0.6:
            flo, fhi = float(rng.uniform(-40, -5)), float(rng.uniform(5, 40))
            attrs.append(f'forcerange="{flo!r} {fhi!r}"')
        if kind == "motor":
            tag = "motor"
        elif kind == "position":
            tag = "position"
            attrs.append(f'kp="{float(rng.uniform(1, 20))!r}"')
            if rng.uniform() < 0.5:
                attrs.append(f'kv="{float(rng.uniform(0.1, 3))!r}"')
        elif kind == "velocity":
            tag = "velocity"
            attrs.append(f'kv="{float(rng.uniform(0.5, 10))!r}"')
        else:
            tag = "general"
            g = float(rng.choice([-1, 1]) * rng.uniform(0.5, 5))
            b = rng.uniform(-3, 3, 3)
            attrs += [f'gainprm="{g!r}"', 'biastype="affine"', f'biasprm="{_fmt(b)}"']
        lines.append(f"    <{tag} " + " ".join(attrs) + "/>")
    return "  <actuator>\n" + "\n".join(lines) + "\n  </actuator>\n"


def actuated_xml(spec, rng, couplings: int = 0):
    """The random tree of ``spec`` with random actuators on every joint and ``couplings``
    joint equalities (follower = c0 + c1 · leader), each follower with an MJCF range that
    contains its qpos0."""
    xml = spec.xml()
    import mujoco

    m = mujoco.MjModel.from_xml_string(xml)
    n = m.njnt
    names = [f"j{j}" for j in range(n)]
    types = ["hinge" if int(m.jnt_type[j]) == 3 else "slide" for j in range(n)]
    extra = random_actuators(rng, names, types)
    perm = rng.permutation(n)
    followers, leaders = perm[:couplings], perm[couplings:]
    eq = []
    for f in followers:
        lead = int(rng.choice(leaders))
        c1 = float(rng.choice([-1, 1]) * rng.uniform(0.3, 1.5))
        eq.append(f'    <joint joint1="j{f}" joint2="j{lead}" polycoef="0 {c1!r} 0 0 0"/>')
        # a range around the follower's qpos0 (its value where the leader is at its qpos0)
        half = float(rng.uniform(0.5, 1.5))
        q0 = float(m.qpos0[m.jnt_qposadr[f]])
        to_deg = 180 / np.pi if 'angle="degree"' in xml and types[f] == "hinge" else 1.0
        rng_attr = f'range="{(q0 - half) * to_deg!r} {(q0 + half) * to_deg!r}"'
        xml = xml.replace(f'name="j{f}" ', f'name="j{f}" {rng_attr} ', 1)
    if eq:
        extra += "  <equality>\n" + "\n".join(eq) + "\n  </equality>\n"
    return xml.replace("</mujoco>", extra + "</mujoco>"), followers, leaders


def random_problem(tmp_path, xml, rng, joints, *, extra=None, control_points=6,
                   points=3, t_f=1.0):  # fmt: skip
    """A problem around ``xml`` moving ``joints`` (names -> hinge?) by small random amounts."""
    path = tmp_path / "model.xml"
    path.write_text(xml)
    deg = 'angle="degree"' in xml
    start, end = {}, {}
    for name, hinge in joints.items():
        a, b = rng.uniform(-0.4, 0.4, 2)
        s = 180 / np.pi if hinge and deg else 1.0
        scale = 1.0 if hinge else 0.3
        start[name], end[name] = float(a * s * scale), float(b * s * scale)
    data = {
        "name": "random", "mjcf": str(path), "t_f": t_f, "start": start, "end": end,
        "spline": {"control_points": control_points, "degree": 3},
        "quadrature": {"points_per_span": points},
    }  # fmt: skip
    data.update(extra or {})
    return build(parse_problem(data, str(path), base=tmp_path))


# -- the checks ---------------------------------------------------------------------------


def check_constraint_derivatives(obj, x, rng, rtol=1e-6):
    """values / jacobian / hessian / lagrangian_hess of obj.constraints at x, against
    central differences and each other."""
    cons = obj.constraints
    assert cons is not None and cons.m > 0
    c = cons.values(x)
    c2, J = cons.jacobian(x)
    assert np.isfinite(c).all()
    assert_rel(c2, c, 1e-13, batched=False, what="c from jacobian")
    # the solvers' structure check: shapes, each row within bandwidth + 1 columns
    J = check_jacobian(c2, J, cons.m, obj.n, obj.bandwidth, cons.label)
    Jd = J.toarray()
    E = np.eye(obj.n)
    J_fd = np.stack([(cons.values(x + H_VALUES * e) - cons.values(x - H_VALUES * e))
                     / (2 * H_VALUES) for e in E], axis=1)  # fmt: skip
    scale = 1e-9 * (1 + np.abs(c).max())
    assert_rel(Jd, J_fd, rtol, atol=scale, batched=False, what="∂c/∂x")
    mult = rng.standard_normal(cons.m)
    # each kind of row alone too, so that a small family is not lost in a large one's norm
    labels = [cons.label(i) for i in range(cons.m)]
    kinds = [k for k in FAMILIES if any(k in lab for lab in labels)]
    # central differences of Jc carry rounding of about ε‖Jc‖/h: the floor of every check
    floor = 1e-8 * (1 + np.abs(Jd).max())
    for kind in [None, *kinds]:
        mu = mult if kind is None else np.where([kind in lab for lab in labels], mult, 0.0)
        H = cons.hessian(x, mu)
        assert H.bandwidth == obj.bandwidth
        Hk = H.to_dense()

        def jtm(z, mu=mu):
            return cons.jacobian(z)[1].T @ mu

        H_fd = np.stack([(jtm(x + H_JAC * e) - jtm(x - H_JAC * e)) / (2 * H_JAC) for e in E])
        H_fd = (H_fd + H_fd.T) / 2
        assert_rel(Hk, H_fd, rtol, atol=max(floor, 1e-8 * (1 + np.abs(Hk).max())),
                   batched=False, what=f"Σμ∇²c ({kind or 'all rows'})")  # fmt: skip
        assert_rel(Hk, Hk.T, 1e-14, batched=False, what="symmetry")
        if kind is None:
            Hd = Hk
    # the one-pass Lagrangian equals the objective's and the constraints' separate passes
    f, g, cl, Jl, Hl = obj.lagrangian_hess(x, mult, 0.7)
    f0, g0, H0 = obj.hess(x)
    assert f == pytest.approx(f0, rel=1e-13)
    assert_rel(g, g0, 1e-12, batched=False, what="∇J (one pass)")
    assert_rel(cl, c, 1e-13, batched=False, what="c (one pass)")
    assert_rel(Jl.toarray(), Jd, 1e-12, atol=1e-14, batched=False, what="Jc (one pass)")
    want = 0.7 * H0.to_dense() + Hd
    assert_rel(Hl.to_dense(), want, 1e-10, atol=1e-12 * np.abs(want).max(), batched=False,
               what="obj_factor ∇²J + Σμ∇²c (one pass)")  # fmt: skip
    # the line search's one pass for J and c equals the two separate passes
    f1, c1 = obj.fun_and_values(x)
    assert f1 == pytest.approx(obj.fun(x), rel=1e-14)
    assert_rel(c1, c, 1e-14, atol=1e-300, batched=False, what="c (J's pass)")
    # and the IPOPT adapter's one first-order pass for ∇J and Jc
    f2, g2, c2, J2 = obj.grad_and_jacobian(x)
    fr, gr = obj.grad(x)
    assert f2 == pytest.approx(fr, rel=1e-14)
    assert_rel(g2, gr, 1e-13, atol=1e-300, batched=False, what="∇J (∇J's and Jc's pass)")
    assert_rel(c2, c, 1e-14, atol=1e-300, batched=False, what="c (∇J's and Jc's pass)")
    assert_rel(J2.toarray(), Jd, 1e-14, atol=1e-300, batched=False, what="Jc (one pass)")
    return c, Jd


def _x(obj, rng, scale=0.05):
    return obj.x0 + scale * rng.standard_normal(obj.n)


# -- random trees ------------------------------------------------------------------------


@st.composite
def actuated_trees(draw, couplings=False):
    spec = draw(tree_spec(min_bodies=1, max_bodies=4, max_joints_per_body=2))
    seed = draw(st.integers(0, 2**32 - 1))
    r = 0
    if couplings:
        n = sum(spec.njoints)
        assume(n >= 2)
        r = draw(st.integers(1, min(n - 1, 2)))
    return spec, seed, r


def _tree_problem(tmp_path, spec, seed, r):
    rng = np.random.default_rng(seed)
    xml, followers, leaders = actuated_xml(spec, rng, couplings=r)
    import mujoco

    m = mujoco.MjModel.from_xml_string(xml)
    hinge = {f"j{j}": int(m.jnt_type[j]) == 3 for j in range(m.njnt)}
    moving = {name: h for name, h in hinge.items()
              if int(name[1:]) not in set(int(f) for f in followers)}  # fmt: skip
    velocity = {name: (200.0 if h else 2.0) for name, h in hinge.items()}
    force = {"a0": [-30.0, 25.0]}
    if moving:
        force[next(iter(moving))] = 50.0  # a joint name: the torque the actuators apply
    extra = {"limits": {"velocity": velocity, "force": force, "margin": 0.05}}
    return random_problem(tmp_path, xml, rng, moving, extra=extra), rng


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow,
          HealthCheck.function_scoped_fixture])  # fmt: skip
@given(actuated_trees())
def test_tree_rows_against_central_differences(tmp_path, case):
    spec, seed, r = case
    built, rng = _tree_problem(tmp_path, spec, seed, r)
    obj = built.objective
    assert built.structure == "coupled_tree"  # a moment matrix of gears: the matrix path
    check_constraint_derivatives(obj, _x(obj, rng), rng)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow,
          HealthCheck.function_scoped_fixture])  # fmt: skip
@given(actuated_trees(couplings=True))
def test_coupled_tree_rows_against_central_differences(tmp_path, case):
    spec, seed, r = case
    built, rng = _tree_problem(tmp_path, spec, seed, r)
    obj = built.objective
    labels = [obj.constraints.label(i) for i in range(obj.constraints.m)]
    # every follower's MJCF range is a row (a dependent joint the bounds cannot reach)
    followers = set(built.model.joint_names) - set(built.joint_names)
    assert len(followers) == r
    for name in followers:
        assert any(f"joint {name!r} position" in lab for lab in labels)
    check_constraint_derivatives(obj, _x(obj, rng), rng)


def test_plain_tree_rows_against_central_differences(tmp_path):
    """A tree without actuators (every joint driven directly, the plain TreeTorques stage):
    [limits.force] on joints and [limits.velocity]."""
    xml = chain_xml(3)
    rng = np.random.default_rng(5)
    import mujoco

    m = mujoco.MjModel.from_xml_string(xml)
    hinge = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j): int(m.jnt_type[j]) == 3
             for j in range(m.njnt)}  # fmt: skip
    extra = {"limits": {"force": {n: 20.0 for n in hinge},
                        "velocity": {n: [-150.0, 100.0] for n in hinge}}}  # fmt: skip
    built = random_problem(tmp_path, xml, rng, hinge, extra=extra)
    assert built.structure == "tree"
    check_constraint_derivatives(built.objective, _x(built.objective, rng), rng)


# -- closed chains -----------------------------------------------------------------------


def _bundled_with_rows(tmp_path, name, extra_limits, xml_edit=None):
    p = load_problem(name)
    if xml_edit is not None:
        path = tmp_path / f"{name}.xml"
        path.write_text(xml_edit(open(p.mjcf).read()))
        p = p.replace(mjcf=str(path))
    lim = {"force": {}, "velocity": {}}
    lim.update(extra_limits)
    return build(p.replace(force_limits=lim["force"], velocity_limits=lim["velocity"]))


def test_closed_chain_rows_against_central_differences(tmp_path):
    """The parallelogram: an MJCF range on the passive elbow (a loop-closed q row), velocity
    limits on both passive joints (q̇ through G and its derivatives), force rows on the
    split's forces."""
    built = _bundled_with_rows(
        tmp_path, "closed_chain",
        {"force": {"joint1": (-40.0, 40.0), "joint3": (-25.0, 30.0)},
         "velocity": {"elbow": (-200.0, 200.0), "coupler": (-150.0, 150.0)}},
        lambda s: s.replace('name="elbow"', 'name="elbow" range="10 170"'),
    )  # fmt: skip
    obj = built.objective
    labels = [obj.constraints.label(i) for i in range(obj.constraints.m)]
    assert any("joint 'elbow' position in" in lab for lab in labels)
    rng = np.random.default_rng(3)
    check_constraint_derivatives(obj, _x(obj, rng, 0.02), rng)


def test_rower_rows_against_central_differences(tmp_path):
    """The redundantly actuated rower: force limits on the split's seven forces (weighted
    minimum norm), velocity limits on the passive seat and oar."""
    built = _bundled_with_rows(
        tmp_path, "rower",
        {"force": {k: (-300.0, 300.0) for k in ("hip", "knee", "ankle", "wrist")},
         "velocity": {"seat": (-2.0, 2.0), "oar": (-300.0, 300.0)}},
    )  # fmt: skip
    rng = np.random.default_rng(4)
    obj = built.objective
    check_constraint_derivatives(obj, _x(obj, rng, 0.01), rng)


def test_rows_are_labelled_by_what_time_and_bound(tmp_path):
    built = _bundled_with_rows(tmp_path, "two_link", {"force": {"elbow": (-9.7, 9.7)}})
    cons = built.objective.constraints
    t = built.objective.quad.t
    assert cons.m == t.size
    assert cons.label(0) == (f"actuator 'elbow' force in [-9.7, 9.7] ([limits.force]) at "
                             f"t = {t[0]:.4g} s")  # fmt: skip
    with pytest.raises(IndexError):
        cons.label(cons.m)


# -- node sets of their own, targets on closed chains --------------------------------------


def test_rows_on_joint_torques_at_a_node_set_of_their_own():
    """Issue 24's seam: rows Nτ = 0 (N constant) at the 2 Gauss–Legendre points of every span,
    beside force rows at the cost's nodes: the values are N times the inverse dynamics at
    those times, and the derivatives (also of the one-pass Lagrangian, which then adds a
    second node set) are exact."""
    from lienewton.dynamics import fast
    from lienewton.dynamics.constraints import ConstraintSpec, NodeRows
    from lienewton.dynamics.nodes import NodeSet
    from lienewton.dynamics.objective import TrajectoryObjective
    from lienewton.dynamics.outputs import stage_outputs

    p = load_problem("two_link").replace(control_points=7)
    base = build(p.replace(force_limits={"elbow": (-9.7, 9.7)})).objective
    lay = stage_outputs(base.stage).layout
    rng = np.random.default_rng(11)
    N = rng.standard_normal((1, lay.n))
    K = np.zeros((1, lay.size))
    K[:, lay.tau(0) : lay.tau(0) + lay.n] = N
    nodes = NodeSet.gauss(base.spline, 2, "passive")
    passive = NodeRows(K, np.zeros(1), np.zeros(1), np.zeros(1), ("passive torque N·τ = 0",),
                       nodes=nodes)  # fmt: skip
    force, _ = base.constraints.node_rows[0]
    obj = TrajectoryObjective(base.stage, base.spline, base.quad, base.q0, base.qf, base.cost,
                              constraints=ConstraintSpec((force, passive)))  # fmt: skip
    assert obj.constraints.m == base.constraints.m + nodes.t.size
    x = obj.x0 + 0.2 * rng.standard_normal(obj.n)
    c = obj.constraints.values(x)[base.constraints.m :]
    q, qd, qdd = obj.trajectory(x, nodes.t)
    np.testing.assert_allclose(c, fast.inverse_dynamics(base.stage.model, q, qd, qdd) @ N[0],
                               rtol=1e-13, atol=1e-12)  # fmt: skip
    assert obj.constraints.label(base.constraints.m) == (
        f"passive torque N·τ = 0 at t = {nodes.t[0]:.4g} s")
    check_constraint_derivatives(obj, x, rng)


def test_closed_chain_target_rows_against_central_differences():
    """A target on the parallelogram's forearm at t = 0.5 s: q(t*) from the loop closure, the
    pose's derivatives through the loop map (and its curvature)."""
    from lienewton.dynamics.kinematics import frame_pose
    from lienewton.models.problem import TargetSpec

    p = load_problem("closed_chain")
    base = build(p)
    model = base.model
    q = base.objective.joint_states(base.objective.x0, np.array([0.5]))[0][0]
    pos, R = frame_pose(model, q, model.bodies[model.body_index("forearm")])
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    target = TargetSpec("target[0]", body="forearm", time=0.5, position=tuple(pos + 0.01),
                        orientation=(w, x, y, z))  # fmt: skip
    built = build(p.replace(targets=(target,), force_limits={"joint2": (-50.0, 50.0)}))
    rng = np.random.default_rng(12)
    obj = built.objective
    check_constraint_derivatives(obj, _x(obj, rng, 0.02), rng)


def test_one_pass_of_cost_and_rows_where_the_loop_cannot_close(tmp_path):
    """fun_and_values, the line search's one pass for J and c, agrees with the separate
    passes where they are +inf and NaN too (a closed chain pulled beyond closing), and on
    rows that are not on the cost's nodes (the cart-pole's collocation points)."""
    built = _bundled_with_rows(tmp_path, "closed_chain", {"force": {"joint1": (-40.0, 40.0)}})
    obj = built.objective
    rng = np.random.default_rng(0)
    far = obj.x0 + 3.0 * rng.standard_normal(obj.n)
    assert obj.fun(far) == np.inf and np.isnan(obj.constraints.values(far)).all()
    f, c = obj.fun_and_values(far)
    assert f == np.inf and c.shape == (obj.constraints.m,) and np.isnan(c).all()
    assert "loop" in obj.infeasible
    f, g, c, Jc = obj.grad_and_jacobian(far)
    assert f == np.inf and np.isnan(g).all() and np.isnan(c).all() and Jc.nnz == 0
    cart = build(load_problem("cartpole")).objective
    x = _x(cart, rng)
    f, c = cart.fun_and_values(x)
    assert f == pytest.approx(cart.fun(x), rel=1e-14)
    assert_rel(c, cart.constraints.values(x), 1e-14, atol=1e-300, batched=False, what="c")
    # ∇J and Jc in one pass: the cart-pole's force rows share the cost's nodes; the
    # acrobot's only rows (its limits off) are at the collocation points, a second pass
    for o in (cart, build(load_problem("acrobot")).objective):
        assert o.constraints.groups[0].on_cost is (o is cart)
        x = _x(o, rng)
        f, g, c, Jc = o.grad_and_jacobian(x)
        fr, gr = o.grad(x)
        cr, Jr = o.constraints.jacobian(x)
        assert f == pytest.approx(fr, rel=1e-14)
        assert_rel(g, gr, 1e-13, atol=1e-300, batched=False, what="∇J")
        assert_rel(c, cr, 1e-14, atol=1e-300, batched=False, what="c")
        assert_rel(Jc.toarray(), Jr.toarray(), 1e-14, atol=1e-300, batched=False, what="Jc")
