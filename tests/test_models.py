"""The frozen model and the MJCF loader: parameters read as documented."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from lienewton import dynamics, models
from lienewton.models import ModelError
from randmodels import assert_rel


def test_two_link_parameters_as_documented():
    m = models.load_mjcf(models.bundled_path("two_link"))
    assert m.joint_names == ("shoulder", "elbow")
    assert m.joint_types == ("hinge", "hinge")
    assert list(m.parent) == [-1, 0]
    assert_rel(m.gravity, np.array([0, 0, -9.81]), 1e-15)
    # hinge axes normal to the plane, with q1 positive towards +z
    assert_rel(m.screw, np.array([[0, -1, 0, 0, 0, 0]] * 2, dtype=float), 1e-15, batched=False)
    # link 2 hangs 1 m along link 1's x axis
    assert_rel(m.home[1], models.load_mjcf(models.bundled_path("two_link")).home[1], 0)
    assert_rel(m.home[1][:3, 3], np.array([1.0, 0, 0]), 1e-15)
    for J in m.inertia:
        assert J[3, 3] == pytest.approx(1.0)  # 1 kg
        assert_rel(J[:3, 3:], np.array([[0, 0, 0], [0, 0, -0.5], [0, 0.5, 0]]), 1e-15)  # m[r]
        # about the frame origin: mL²/12 + m (L/2)² = 1/3
        assert J[1, 1] == pytest.approx(1 / 3) and J[2, 2] == pytest.approx(1 / 3)
    assert [(a.name, a.joint, a.gear) for a in m.actuators] == [
        ("shoulder", 0, 1.0),
        ("elbow", 1, 1.0),
    ]
    # q1 = 0 is horizontal, q1 = 90 deg is straight up: static torques m g r
    tau = dynamics.inverse_dynamics(m, np.zeros(2), np.zeros(2), np.zeros(2))
    assert_rel(tau, np.array([9.81 * (0.5 + 1.5), 9.81 * 0.5]), 1e-12)
    tau = dynamics.inverse_dynamics(m, np.array([np.pi / 2, 0]), np.zeros(2), np.zeros(2))
    assert np.abs(tau).max() < 1e-12


def test_model_is_frozen():
    m = models.load_mjcf(models.bundled_path("two_link"))
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.gravity = np.zeros(3)
    with pytest.raises(ValueError):
        m.inertia[0, 0, 0] = 5.0


def test_joint_ref_is_folded_into_the_home_transform():
    """With ref, MuJoCo's rest pose is q = ref: τ(q) equals the ref-free model's τ(q − ref)."""
    base = """<mujoco><option><flag contact="disable"/></option><worldbody>
      <body pos="0.1 0.2 0" quat="0.9 0.1 0.3 0.2">
        <joint name="a" axis="0.2 1 0.1" pos="0.1 0 0" {r0}/>
        <inertial pos="0.2 0.1 0" mass="1" diaginertia="0.1 0.2 0.3"/>
        <body pos="0.5 0 0"><joint name="b" type="slide" axis="1 0.3 0" {r1}/>
          <inertial pos="0.1 0 0.2" mass="0.5" diaginertia="0.01 0.02 0.02"/></body>
      </body></worldbody></mujoco>"""
    with_ref = models.load_mjcf(base.format(r0='ref="0.7"', r1='ref="0.2"'))
    plain = models.load_mjcf(base.format(r0="", r1=""))
    # the loader's MJCF angle unit is degrees: ref 0.7 deg
    ref = np.array([np.deg2rad(0.7), 0.2])
    assert_rel(with_ref.qpos0, ref, 1e-15)
    rng = np.random.default_rng(0)
    q, qd, qdd = rng.standard_normal((3, 4, 2))
    assert_rel(
        dynamics.inverse_dynamics(with_ref, q, qd, qdd),
        dynamics.inverse_dynamics(plain, q - ref, qd, qdd),
        1e-12,
    )


def test_bodies_without_joints_are_welded_into_their_frame():
    xml = """<mujoco><worldbody><body name="a"><joint name="j" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>
      <body name="tool" pos="0.5 0 0">
        <inertial pos="0 0 0" mass="2" diaginertia="0.01 0.01 0.01"/>
      </body></body></worldbody></mujoco>"""
    m = models.load_mjcf(xml)
    assert m.n == 1
    tool = m.bodies[m.body_index("tool")]
    assert tool.frame == 0
    assert_rel(tool.offset[:3, 3], np.array([0.5, 0, 0]), 1e-15)
    # the welded tool's 2 kg at 0.5 m adds m r² = 0.5 about the z axis
    assert m.inertia[0, 2, 2] == pytest.approx(0.1 + 0.01 + 2 * 0.25)


def test_equalities_and_keyframes_are_kept():
    xml = """<mujoco><worldbody>
      <body name="a"><joint name="j1" axis="0 1 0"/>
        <geom type="capsule" size="0.1" fromto="0 0 0 1 0 0"/>
        <body name="b" pos="1 0 0"><joint name="j2" axis="0 1 0"/>
          <geom type="capsule" size="0.1" fromto="0 0 0 1 0 0"/>
        </body></body>
      <body name="c" pos="2 0 0"><joint name="j3" axis="0 1 0"/>
        <geom type="capsule" size="0.1" fromto="0 0 0 -1 0 0"/></body>
      </worldbody>
      <equality><connect name="loop" body1="b" body2="c" anchor="1 0 0"/></equality>
      <keyframe><key name="home" qpos="0.1 0.2 0.3"/></keyframe></mujoco>"""
    m = models.load_mjcf(xml)
    (eq,) = m.equalities
    assert (eq.name, eq.type) == ("loop", "connect")
    assert m.bodies[eq.body1].name == "b" and m.bodies[eq.body2].name == "c"
    assert_rel(eq.anchor1, np.array([1.0, 0, 0]), 1e-15)
    assert_rel(eq.anchor2, np.array([0.0, 0, 0]), 1e-15)
    assert m.keyframes[0][0] == "home"
    assert_rel(m.keyframes[0][1], np.array([0.1, 0.2, 0.3]), 1e-15)


def test_from_mjmodel_accepts_an_mjspec_built_in_python():
    spec = mujoco.MjSpec()
    body = spec.worldbody.add_body(name="arm", pos=[0, 0, 0.1])
    body.add_joint(name="hinge", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])
    body.add_geom(size=[0.05, 0, 0], pos=[0.3, 0, 0], mass=2.0)
    m = models.from_mjmodel(spec.compile())
    assert m.joint_names == ("hinge",)
    assert m.inertia[0, 3, 3] == pytest.approx(2.0)


def _args(n=1, **over):
    kw = dict(
        joint_names=("j",) * n,
        joint_types=("hinge",) * n,
        parent=[-1] * n,
        screw=[[0, 0, 1, 0, 0, 0]] * n,
        home=[np.eye(4)] * n,
        inertia=[np.diag([1, 1, 1, 2, 2, 2.0])] * n,
        armature=[0] * n,
        damping=[0] * n,
        stiffness=[0] * n,
        springref=[0] * n,
        gravity=[0, 0, -9.81],
        qpos0=[0] * n,
        range=[[0, 0]] * n,
        limited=[False] * n,
    )
    kw.update(over)
    return kw


@pytest.mark.parametrize(
    "over, needle",
    [
        (dict(parent=[1]), "parent"),
        (dict(screw=[[0, 0, 2, 0, 0, 0]]), "unit hinge screw"),
        (dict(joint_types=("ball",)), "type 'ball'"),
        (dict(inertia=[np.diag([1, 1, -1, 2, 2, 2.0])]), "positive semidefinite"),
        (dict(gravity=[0, 0, np.nan]), "gravity contains NaN"),
        (dict(home=[np.eye(3)]), "home has shape"),
    ],
)
def test_builder_validates_with_a_named_error(over, needle):
    with pytest.raises(ModelError, match=needle):
        models.Model(**_args(**over))


def test_unknown_joint_name_lists_the_joints():
    m = models.load_mjcf(models.bundled_path("two_link"))
    with pytest.raises(ModelError, match=r"no joint named 'wrist'.*shoulder"):
        m.joint_index("wrist")
