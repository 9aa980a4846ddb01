"""What ``lienewton.models.load_mjcf`` reads of real robot files, checked against MuJoCo itself.

Actuators (joint and fixed-tendon transmissions, motor/position/velocity/general affine
laws): moment arms = MuJoCo's ``actuator_moment``, forces = ``actuator_force``.  Fixed
tendons: coef · q = ``ten_length``.  Joint and tendon equalities: the Coupling residual
= MuJoCo's ``efc_pos``.  Site-based connect and weld (hypothesis-generated linkages): the
LoopClosure residual vanishes where MuJoCo's equality residual does, and its Jacobian
spans MuJoCo's equality rows.  frictionloss with and without ``ignore``; ``diagnose``;
URDF; the real models shipped by installed packages (skipped when absent).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis import strategies as st

from lienewton import models
from lienewton.models.errors import ModelError
from lienewton.models.mjcf import IGNORABLE, Finding, compile_source, diagnose, load_mjcf

_IN = '<inertial pos="0.1 0 0" mass="1" diaginertia="0.01 0.02 0.03"/>'


def _mj(xml: str) -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = mujoco.MjModel.from_xml_string(xml)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    m.opt.jacobian = int(mujoco.mjtJacobian.mjJAC_DENSE)
    return m, mujoco.MjData(m)


def _eq_rows(m, d) -> dict[int, np.ndarray]:
    """Indices of the efc rows of each equality (after mj_forward)."""
    rows: dict[int, list[int]] = {}
    for r in range(d.nefc):
        if d.efc_type[r] == mujoco.mjtConstraint.mjCNSTR_EQUALITY:
            rows.setdefault(int(d.efc_id[r]), []).append(r)
    return {k: np.array(v) for k, v in rows.items()}


def _efc_J(m, d) -> np.ndarray:
    return np.asarray(d.efc_J[: d.nefc * m.nv]).reshape(d.nefc, m.nv)


# ---------------------------------------------------------------------------------------
# actuators and fixed tendons

ACTUATED = f"""
<mujoco>
  <worldbody>
    <body name="a">{_IN}<joint name="j0" axis="0 1 0" ref="10"/>
      <body name="b" pos="0.3 0 0">{_IN}<joint name="j1" axis="0 1 0"/>
        <body name="c" pos="0.3 0 0">{_IN}<joint name="j2" type="slide" axis="1 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <fixed name="t01"><joint joint="j0" coef="0.5"/><joint joint="j1" coef="-1.5"/></fixed>
    <fixed name="t2" limited="true" range="-1 1"><joint joint="j2" coef="2"/></fixed>
  </tendon>
  <actuator>
    <motor name="m0" joint="j0" gear="3" ctrlrange="-2 2" forcerange="-4 5"/>
    <position name="p1" joint="j1" kp="7" gear="0.5"/>
    <velocity name="v2" joint="j2" kv="4"/>
    <general name="g01" tendon="t01" gear="2" gainprm="3" biastype="affine"
             biasprm="0.5 -1 -0.25"/>
    <motor name="mt2" tendon="t2" gear="-1.5"/>
  </actuator>
</mujoco>
"""


def test_actuators_read_gain_bias_kind_and_moment():
    model = load_mjcf(ACTUATED)
    kinds = {a.name: (a.kind, a.gear, a.gain, a.joint, a.tendon) for a in model.actuators}
    assert kinds == {
        "m0": ("motor", 3.0, 1.0, 0, ""),
        "p1": ("position", 0.5, 7.0, 1, ""),
        "v2": ("velocity", 1.0, 4.0, 2, ""),
        "g01": ("general", 2.0, 3.0, -1, "t01"),
        "mt2": ("motor", -1.5, 1.0, -1, "t2"),
    }
    m0 = model.actuators[0]
    assert m0.ctrlrange.tolist() == [-2, 2] and m0.forcerange.tolist() == [-4, 5]
    assert np.all(np.isinf(model.actuators[1].forcerange))
    np.testing.assert_array_equal(model.actuators[3].bias, [0.5, -1, -0.25])
    assert [t.name for t in model.tendons] == ["t01", "t2"]
    np.testing.assert_array_equal(model.tendons[0].coef, [0.5, -1.5, 0])
    assert any("'t2'" in line and "range" in line for line in model.ignored)


def test_actuator_moments_and_forces_match_mujoco():
    model = load_mjcf(ACTUATED)
    m, d = _mj(ACTUATED)
    rng = np.random.default_rng(3)
    A = model.actuator_moments
    for _ in range(5):
        d.qpos[:] = rng.uniform(-1, 1, m.nq)
        d.qvel[:] = rng.uniform(-1, 1, m.nv)
        d.ctrl[:] = rng.uniform(-1, 1, m.nu)
        mujoco.mj_forward(m, d)
        moment = np.zeros((m.nu, m.nv))
        mujoco.mju_sparse2dense(
            moment, d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind
        )
        np.testing.assert_allclose(A, moment, atol=1e-14)
        np.testing.assert_allclose(A @ d.qpos, d.actuator_length, atol=1e-14)
        L, Ld = A @ d.qpos, A @ d.qvel
        f = np.array(
            [
                a.gain * d.ctrl[i] + a.bias[0] + a.bias[1] * L[i] + a.bias[2] * Ld[i]
                for i, a in enumerate(model.actuators)
            ]
        )
        lo, hi = np.array([a.forcerange for a in model.actuators]).T
        np.testing.assert_allclose(np.clip(f, lo, hi), d.actuator_force, atol=1e-13)
        for t in model.tendons:
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, t.name)
            assert t.coef @ d.qpos == pytest.approx(d.ten_length[i], abs=1e-14)
            assert t.length0 == pytest.approx(t.coef @ m.qpos0, abs=1e-14)


def test_joint_actuatorfrcrange_is_folded_into_the_force_range():
    xml = ACTUATED.replace('name="j0" axis', 'name="j0" actuatorfrcrange="-6 9" axis')
    (m0,) = [a for a in load_mjcf(xml).actuators if a.name == "m0"]
    np.testing.assert_allclose(m0.forcerange, [-2, 3])  # (−6, 9) / gear 3 ∩ (−4, 5)


@pytest.mark.parametrize(
    "actuator, needle",
    [
        ('<position joint="j1" kp="5" timeconst="0.1" name="slow"/>', "activation dynamics"),
        ('<muscle joint="j1" name="mus" lengthrange="-1 1"/>', "activation dynamics"),
        ('<general joint="j1" gaintype="affine" gainprm="1 2" name="aff"/>', "gaintype"),
        ('<motor site="s" name="sitemotor"/>', "site transmissions"),
        ('<motor joint="j1" gear="1 1 0 0 0 0" name="g6"/>', "beyond the first"),
        ('<motor joint="j1" gear="0" name="nogear"/>', "gear × gain"),
        ('<motor joint="j1" name="damped" damping="1"/>', "actuator damping"),
    ],
)
def test_unsupported_actuators_are_named(actuator, needle):
    xml = ACTUATED.replace("<actuator>", f"<actuator>{actuator}").replace(
        '<body name="c"', '<site name="s"/><body name="c"'
    )
    with pytest.raises(ModelError, match=needle) as info:
        load_mjcf(xml)
    assert "<actuator> '" in str(info.value) and str(info.value).count("\n") == 0


def test_spatial_tendon_is_refused_by_name():
    xml = ACTUATED.replace(
        "</tendon>",
        '<spatial name="string"><site site="s1"/><site site="s2"/></spatial></tendon>',
    ).replace('<body name="c"', '<site name="s1"/><body name="c"><site name="s2"/></body><body')
    (finding,) = diagnose(xml)
    assert finding.element == "<tendon> 'string'"
    assert "spatial tendons are not supported; only <fixed> tendons" in finding.reason
    assert "fixed tendon" in finding.fix


@pytest.mark.parametrize("attr", ["stiffness", "damping", "armature"])
def test_tendon_passive_terms_are_refused(attr):
    xml = ACTUATED.replace('<fixed name="t01">', f'<fixed name="t01" {attr}="2">')
    with pytest.raises(ModelError, match=rf"<tendon> 't01': {attr}=2"):
        load_mjcf(xml)


# ---------------------------------------------------------------------------------------
# joint and tendon equalities


def _coupling_residual(c: models.Coupling, q: np.ndarray) -> float:
    x = c.b @ q - c.b0
    return float(c.a @ q - c.a0 - sum(p * x**i for i, p in enumerate(c.poly)))


COUPLED = ACTUATED.replace(
    "<actuator>",
    """<equality>
    <joint name="mimic" joint1="j1" joint2="j0" polycoef="0.1 -0.7 0.3 0.2 -0.05"/>
    <joint name="lock" joint1="j2" polycoef="0.05 0 0 0 0"/>
    <tendon name="tt" tendon1="t2" tendon2="t01" polycoef="0.2 1.5 -0.5 0 0.1"/>
    <joint name="off" joint1="j0" joint2="j2" active="false"/>
  </equality>
  <actuator>""",
)


def test_joint_and_tendon_couplings_match_mujoco_efc_pos():
    model = load_mjcf(COUPLED)
    assert [(c.name, c.type, c.element1, c.element2) for c in model.couplings] == [
        ("mimic", "joint", "j1", "j0"),
        ("lock", "joint", "j2", ""),
        ("tt", "tendon", "t2", "t01"),
    ]
    assert "<equality> 'off' (joint) is inactive (active=\"false\"): skipped" in model.ignored
    m, d = _mj(COUPLED)
    rng = np.random.default_rng(7)
    for _ in range(10):
        d.qpos[:] = rng.uniform(-2, 2, m.nq)
        mujoco.mj_forward(m, d)
        rows = _eq_rows(m, d)
        for c in model.couplings:
            e = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, c.name)
            (r,) = rows[e]
            assert _coupling_residual(c, d.qpos) == pytest.approx(d.efc_pos[r], abs=1e-12)
        assert 3 not in rows  # the inactive one


def test_tendon_equality_on_spatial_tendon_is_refused():
    xml = COUPLED.replace(
        "</tendon>",
        '<spatial name="string"><site site="s1"/><site site="s2"/></spatial></tendon>',
    ).replace('<body name="c"', '<site name="s1"/><body name="c"><site name="s2"/></body><body')
    xml = xml.replace('tendon2="t01"', 'tendon2="string"')
    elements = [f.element for f in diagnose(xml)]
    assert elements == ["<tendon> 'string'", "<equality> 'tt'"]


# ---------------------------------------------------------------------------------------
# site-based connect and weld


def _quat(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _linkage(lengths, site_pos, site_quat, base, kind, ref) -> str:
    """Chain j0–j1–j2 (tip body welded to link 2) and rocker j3; the loop closes at qpos0.

    Site ``sA`` sits on the jointless tip body at (site_pos, site_quat); ``sB`` on the
    rocker is placed where ``sA`` is at qpos0 (same frame), so the loop closes there.
    """
    l0, l1, l2 = lengths
    f = lambda v: " ".join(repr(float(x)) for x in v)  # noqa: E731

    def xml(site_b: str, eq: str) -> str:
        return f"""
<mujoco><option gravity="0 0 -9.81"/><worldbody>
  <body name="A0">{_IN}<joint name="j0" axis="0 1 0" ref="{ref[0]}"/>
    <body name="A1" pos="{l0} 0 0">{_IN}<joint name="j1" axis="0 1 0" ref="{ref[1]}"/>
      <body name="A2" pos="{l1} 0 0">{_IN}<joint name="j2" axis="0 1 0" ref="{ref[2]}"/>
        <body name="tip" pos="{l2} 0 0" quat="0.9 0.1 -0.2 0.3">
          <inertial pos="0 0 0" mass="0.2" diaginertia="1e-3 1e-3 1e-3"/>
          <site name="sA" pos="{f(site_pos)}" quat="{f(site_quat)}"/>
        </body>
      </body>
    </body>
  </body>
  <body name="B" pos="{f(base)}">{_IN}<joint name="j3" axis="0 1 0"/>{site_b}</body>
</worldbody>{eq}</mujoco>"""

    m = mujoco.MjModel.from_xml_string(xml("", ""))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    s, b = m.site("sA").id, m.body("B").id
    Rb = d.xmat[b].reshape(3, 3)
    pos = Rb.T @ (d.site_xpos[s] - d.xpos[b])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, (Rb.T @ d.site_xmat[s].reshape(3, 3)).ravel())
    site_b = f'<site name="sB" pos="{f(pos)}" quat="{f(quat)}"/>'
    return xml(site_b, f'<equality><{kind} name="loop" site1="sA" site2="sB"/></equality>')


def _row_space(J: np.ndarray) -> np.ndarray:
    """Orthogonal projector onto the row space of J."""
    U, s, Vt = np.linalg.svd(J)
    r = int(np.sum(s > 1e-9 * max(1.0, s.max(initial=0.0))))
    return Vt[:r].T @ Vt[:r]


def _close_with_mujoco(m, d, q) -> np.ndarray:
    """Gauss–Newton on MuJoCo's own equality residual (efc_pos, efc_J) from q."""
    q = q.copy()
    for _ in range(50):
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        rows = _eq_rows(m, d)[0]
        h, J = d.efc_pos[rows], _efc_J(m, d)[rows]
        if np.linalg.norm(h) < 1e-14:
            break
        q -= np.linalg.lstsq(J, h, rcond=None)[0]
    return q


unit = st.floats(-1, 1, allow_nan=False)


@settings(
    max_examples=12,
    deadline=None,
    derandomize=True,
    phases=[Phase.explicit, Phase.generate],  # no shrinking: each example compiles a model
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    kind=st.sampled_from(["connect", "weld"]),
    lengths=st.tuples(*[st.floats(0.2, 0.6)] * 3),
    site_pos=st.tuples(unit, unit, unit),
    site_quat=st.tuples(st.floats(0.3, 1), unit, unit, unit),
    base=st.tuples(st.floats(0.3, 1), st.floats(-0.2, 0.2), st.floats(-0.5, 0.5)),
    ref=st.tuples(*[st.floats(-60, 60)] * 3),
)
def test_site_equalities_close_where_mujoco_does(kind, lengths, site_pos, site_quat, base, ref):
    from lienewton.dynamics.loops import LoopClosure

    xml = _linkage(lengths, np.array(site_pos), _quat(np.array(site_quat)), base, kind, ref)
    model = load_mjcf(xml)
    (eq,) = model.equalities
    assert eq.type == kind and model.bodies[eq.body1].name == "tip"
    m, d = _mj(xml)
    # a straight (singular) reference pose would select too few rows for the whole motion
    mujoco.mj_forward(m, d)
    full = 3 if kind == "weld" else 2  # a planar loop: 2 or 3 independent rows
    assume(np.linalg.svd(_efc_J(m, d)[_eq_rows(m, d)[0]], compute_uv=False)[full - 1] > 0.05)
    loops = LoopClosure(model, None, model.qpos0)
    assert loops.rows.size == full
    assert np.abs(loops.residual(model.qpos0[None])).max() < 1e-12
    # simulate the closed chain (soft constraints: near the manifold), then close it
    # exactly with MuJoCo's own residual and compare there
    d.qpos[:] = m.qpos0
    d.qvel[:] = np.random.default_rng(0).uniform(-1, 1, m.nv)
    states = []
    for step in range(300):
        mujoco.mj_step(m, d)
        if step % 60 == 59:
            states.append(d.qpos.copy())
    d2 = mujoco.MjData(m)
    for q in states:
        d2.qpos[:] = q
        mujoco.mj_forward(m, d2)
        rows = _eq_rows(m, d2)[0]
        ours = loops._residual_all(q[None])[0]
        # position rows: the same vector, turned into body1's frame
        assert np.linalg.norm(ours[:3]) == pytest.approx(
            np.linalg.norm(d2.efc_pos[rows[:3]]), rel=1e-9, abs=1e-14
        )
        qc = _close_with_mujoco(m, d2, q)
        assert np.abs(loops._residual_all(qc[None])[0]).max() < 1e-10
        d2.qpos[:] = qc
        mujoco.mj_forward(m, d2)
        J_mj = _efc_J(m, d2)[_eq_rows(m, d2)[0]]
        J_ours = loops._jacobian_all(qc[None])[0]
        np.testing.assert_allclose(_row_space(J_ours), _row_space(J_mj), atol=1e-8)
        np.testing.assert_allclose(
            _row_space(loops.jacobian(qc[None])[0]), _row_space(J_mj), atol=1e-8
        )


def test_site_weld_rotation_error_vanishes_only_with_mujoco():
    """Off the manifold both residuals are non-zero; the loop's rows measure the same twist."""
    xml = _linkage(
        (0.4, 0.3, 0.3),
        np.array([0.1, 0.2, -0.1]),
        _quat(np.array([1, 0.3, -0.2, 0.5])),
        (0.6, 0.1, 0.2),
        "weld",
        (10, -20, 30),
    )
    from lienewton.dynamics.loops import LoopClosure

    model = load_mjcf(xml)
    loops = LoopClosure(model, None, model.qpos0)
    m, d = _mj(xml)
    d.qpos[:] = m.qpos0 + np.array([0.0, 0.0, 0.0, 0.2])  # only the rocker turns
    mujoco.mj_forward(m, d)
    rows = _eq_rows(m, d)[0]
    ours = loops._residual_all(d.qpos[None])[0]
    assert np.linalg.norm(ours[3:]) > 0.1 and np.linalg.norm(d.efc_pos[rows[3:]]) > 0.05


# ---------------------------------------------------------------------------------------
# frictionloss, ignore, diagnose

FRICTION = ACTUATED.replace('name="j1" axis', 'name="j1" frictionloss="0.4" axis').replace(
    '<fixed name="t01">', '<fixed name="t01" frictionloss="0.2">'
)


def test_frictionloss_is_refused_with_both_fixes():
    with pytest.raises(ModelError) as info:
        load_mjcf(FRICTION)
    msg = str(info.value)
    assert msg.startswith("<MJCF string>: <joint> 'j1': frictionloss=0.4")
    assert 'frictionloss="disable"' in msg and 'ignore = ["frictionloss"]' in msg


def test_frictionloss_ignored_is_recorded_and_disabled_in_the_replay_model():
    assert IGNORABLE == ("frictionloss",)
    model = load_mjcf(FRICTION, ignore=("frictionloss",))
    (line,) = [s for s in model.ignored if "frictionloss" in s]
    assert "j1=0.4" in line and "t01=0.2" in line
    m = compile_source(FRICTION, ignore=["frictionloss"])
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS
    assert not compile_source(FRICTION).opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS
    flagged = FRICTION.replace(
        "<mujoco>", '<mujoco><option><flag frictionloss="disable"/></option>'
    )
    assert load_mjcf(flagged).ignored == load_mjcf(ACTUATED).ignored


def test_unknown_ignore_value_names_the_allowed_ones():
    with pytest.raises(ModelError, match=r"cannot ignore \['contacts'\].*'frictionloss'"):
        load_mjcf(ACTUATED, ignore=["contacts"])


def test_diagnose_lists_every_finding_and_load_reports_the_first():
    xml = f"""<mujoco><option density="1.2"/><worldbody>
      <body name="a" gravcomp="1">{_IN}<joint name="ball" type="ball"/>
        <body name="b" pos="0.3 0 0">{_IN}<joint name="h" axis="0 1 0" frictionloss="1"/>
        </body></body></worldbody>
      <actuator><general name="filt" joint="h" dyntype="filter" dynprm="0.1"/></actuator>
    </mujoco>"""
    found = diagnose(xml)
    assert all(isinstance(f, Finding) and f.reason and f.fix for f in found)
    assert [f.element for f in found] == [
        "<joint> 'ball'",
        "<joint> 'h'",
        "<body> 'a'",
        "<option>",
        "<actuator> 'filt'",
    ]
    assert found[0].fix == "model it as three hinges with intersecting axes"
    assert "the plan optimises the force directly" in found[-1].reason
    with pytest.raises(ModelError) as info:
        load_mjcf(xml)
    assert str(info.value) == found[0].message("<MJCF string>")
    assert [f.element for f in diagnose(xml, ignore=["frictionloss"])] == [
        "<joint> 'ball'",
        "<body> 'a'",
        "<option>",
        "<actuator> 'filt'",
    ]
    assert diagnose(ACTUATED) == []


def test_keyframe_names_are_kept():
    xml = ACTUATED.replace(
        "<actuator>",
        '<keyframe><key name="home" qpos="0.1 0.2 0.3"/><key qpos="0 0 0"/></keyframe><actuator>',
    )
    keys = load_mjcf(xml).keyframes
    assert [k for k, _ in keys] == ["home", "key1"]
    np.testing.assert_array_equal(keys[0][1], [0.1, 0.2, 0.3])


# ---------------------------------------------------------------------------------------
# URDF and real models from installed packages


def _site_packages(pkg: str) -> Path | None:
    try:
        spec = importlib.util.find_spec(pkg)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(list(spec.submodule_search_locations)[0])


URDF = """<robot name="two">
  <link name="base"><visual><geometry><mesh filename="package://nowhere/base.dae"/></geometry>
    </visual><collision><geometry><mesh filename="package://nowhere/base.stl"/></geometry>
    </collision></link>
  <link name="l1"><inertial><origin xyz="0.1 0 0"/><mass value="1"/>
    <inertia ixx="0.01" iyy="0.02" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><mesh filename="package://nowhere/l1.stl"/></geometry></collision>
  </link>
  <joint name="q1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
</robot>"""


def test_urdf_with_missing_meshes_loads(tmp_path):
    path = tmp_path / "two.urdf"
    path.write_text(URDF)
    model = load_mjcf(path)
    assert model.joint_names == ("q1",) and model.actuators == ()
    assert model.ignored and "mesh" in model.ignored[0]
    m = compile_source(path)
    assert m.ngeom == 0 and m.nmesh == 0 and m.njnt == 1
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_HINGE  # no free joint at the root
    assert load_mjcf(URDF).joint_names == ("q1",)


def test_urdf_link_whose_inertia_came_from_a_missing_mesh_is_refused(tmp_path):
    path = tmp_path / "bad.urdf"
    path.write_text(
        URDF.replace('<inertial><origin xyz="0.1 0 0"/><mass value="1"/>', "<x>")
        .replace("</inertial>", "</x>")
        .replace("<x>", "")
        .replace("</x>", "")
        .replace('<inertia ixx="0.01" iyy="0.02" izz="0.03" ixy="0" ixz="0" iyz="0"/>', "")
    )
    with pytest.raises(ModelError, match=r"<link> 'l1'.*give the link an <inertial>"):
        load_mjcf(path)


def _erd(rel: str) -> Path:
    root = _site_packages("cmeel")
    if root is None:
        pytest.skip("example-robot-data is not installed")
    path = root.parent / "cmeel.prefix/share/example-robot-data/robots" / rel
    if not path.is_file():
        pytest.skip(f"{rel} is not installed")
    return path


@pytest.mark.parametrize(
    "rel, n, couplings",
    [("ur_description/urdf/ur5_robot.urdf", 6, 0), ("panda_description/urdf/panda.urdf", 9, 1)],
)
def test_example_robot_data_urdfs_load(rel, n, couplings):
    model = load_mjcf(_erd(rel))
    assert model.n == n and len(model.couplings) == couplings and model.actuators == ()
    assert any("mesh" in line for line in model.ignored)


REAL = [
    ("robosuite_models", "assets/robots/arx5/robot.xml", ("frictionloss",)),
    ("robosuite_models", "assets/robots/vx300s/robot.xml", ("frictionloss",)),
    ("robosuite_models", "assets/robots/z1/robot.xml", ("frictionloss",)),
    ("robosuite_models", "assets/robots/yumi/robot.xml", ("frictionloss",)),
    ("robosuite_models", "assets/robots/aloha/robot.xml", ("frictionloss",)),
    ("robosuite_models", "assets/robots/pr2/robot.xml", ("frictionloss",)),
    ("gymnasium", "envs/mujoco/assets/pusher.xml", ()),
    ("gymnasium", "envs/mujoco/assets/reacher.xml", ()),
    ("dm_control", "suite/manipulator.xml", ()),
    ("dm_control", "suite/acrobot.xml", ()),
    ("dm_control", "third_party/kinova/jaco_arm.xml", ("frictionloss",)),
]


@pytest.mark.parametrize("pkg, rel, ignore", REAL, ids=[f"{p}:{r}" for p, r, _ in REAL])
def test_real_models_load(pkg, rel, ignore):
    root = _site_packages(pkg)
    if root is None or not (root / rel).is_file():
        pytest.skip(f"{pkg} is not installed")
    path = root / rel
    if ignore:
        with pytest.raises(ModelError, match="frictionloss"):
            load_mjcf(path)
    model = load_mjcf(path, ignore=ignore)
    m = compile_source(path, ignore=ignore)
    assert model.n == m.njnt == m.nv and len(model.actuators) == m.nu
    d = mujoco.MjData(m)
    d.qpos[:] = np.random.default_rng(1).uniform(-0.3, 0.3, m.nq)
    mujoco.mj_forward(m, d)
    moment = np.zeros((m.nu, m.nv))
    mujoco.mju_sparse2dense(
        moment, d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind
    )
    np.testing.assert_allclose(model.actuator_moments, moment, atol=1e-12)


def test_manipulator_tendon_parts():
    root = _site_packages("dm_control")
    if root is None:
        pytest.skip("dm_control is not installed")
    model = load_mjcf(root / "suite/manipulator.xml")
    assert len(model.tendons) == 2 and [c.type for c in model.couplings] == ["tendon"]
    assert any(a.tendon for a in model.actuators)
