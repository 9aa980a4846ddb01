"""The closed-chain case-study models (Lee et al. 2005, sections VI-B and VI-C).

Checked with MuJoCo alone (plus numpy/scipy): the project's dynamics and
solvers are not imported.  ``lienewton.models.load_mjcf`` is used only to show that
the loader accepts the files and reads their loops and motors.

For both models: the loops close at the ``start`` keyframe; the number of
kinematic DOF (nv minus the rank of the equality-constraint Jacobian) at the
keyframe and along the straight-line motion of the independent joints; the
loops can be closed at the end pose and continuously along that motion,
with the passive Jacobian (the loop residual's Jacobian with respect to the
non-independent joints) well conditioned; the motors; and, for the rower,
the segment inertias of Table II and the 7 DOF of the same tree closed by
``connect`` instead of ``weld``.
"""

from __future__ import annotations

import re
import tomllib
from functools import cache
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.optimize import least_squares

from lienewton.models import load_mjcf

MODELS = Path(__file__).resolve().parent.parent / "models"
SAMPLES = 50  # points along the straight-line motion (start and end included)

# Per model: expected DOF and motors, and the smallest singular value of the
# passive Jacobian allowed along the motion (rows in metres and radians,
# columns per radian or metre).  Measured minima, both at the start pose:
# 0.1284 for closed_chain (about the crank length 0.15 m times sin(joint3),
# joint3 = 120 deg) and 0.1767 for the rower (at the catch; 0.4367 at the
# finish); the thresholds leave a margin.
SPEC = {
    "closed_chain": dict(dof=3, motors=3, sigma_min=0.1),
    "rower": dict(dof=5, motors=7, sigma_min=0.15),
}

# Rower segments: body -> (mass, (I_x, I_y, I_z)) from Table II; limbs x2.
# Table II's triple (a, b, c) is read as (mediolateral, anteroposterior,
# longitudinal), so diaginertia = (b, a, c) with y mediolateral.
TABLE_II = {
    "pelvis": (16.61, (0.23, 0.18, 0.16), 1),
    "trunk": (29.27, (0.73, 0.63, 0.32), 1),
    "arm": (2.97, (0.025, 0.025, 0.005), 2),
    "forearm": (1.21, (0.005, 0.0054, 0.0012), 2),
    "thigh": (8.35, (0.15, 0.16, 0.025), 2),
    "shank": (4.16, (0.055, 0.056, 0.007), 2),
}

# The rower's finish pose: independent joints from rower.toml, and the passive
# values documented in models/README.md (degrees; seat and grip in metres).
ROWER_FINISH_PASSIVE = {
    "seat": 0.0515,
    "pelvis_tilt": -20.04,
    "ankle": -40.04,
    "wrist": -17.48,
    "oar": 154.60,
    "grip": 1.6262,
}


@cache
def _model(name: str, xml: str | None = None) -> mujoco.MjModel:
    if xml is not None:
        m = mujoco.MjModel.from_xml_string(xml)
    else:
        m = mujoco.MjModel.from_xml_path(str(MODELS / f"{name}.xml"))
    m.opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
    return m


@cache
def _problem(name: str) -> dict:
    return tomllib.loads((MODELS / f"{name}.toml").read_text())


def _to_qpos(m: mujoco.MjModel, joint: str, value: float) -> float:
    """File units (degrees for hinges, metres for slides) -> qpos."""
    hinge = m.jnt_type[m.joint(joint).id] == mujoco.mjtJoint.mjJNT_HINGE
    return float(np.deg2rad(value)) if hinge else float(value)


def _residual_and_jacobian(m: mujoco.MjModel, d: mujoco.MjData):
    """Loop-closure residual and its Jacobian d r / d qpos, from the body poses.

    connect: anchor on body1 minus anchor on body2 (3 rows).  weld: the
    target of body2's anchor in body1 minus that anchor (3 rows), then the
    rotation vector of body2's orientation relative to its target (3 rows,
    radians).  Kinematics must be current.  All joints are hinges or slides,
    so nq == nv.
    """
    res, jac = [], []
    jp1, jp2 = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    jr1, jr2 = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for e in range(m.neq):
        b1, b2 = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
        R1, R2 = d.xmat[b1].reshape(3, 3), d.xmat[b2].reshape(3, 3)
        data = m.eq_data[e]
        if m.eq_type[e] == mujoco.mjtEq.mjEQ_CONNECT:
            p1 = d.xpos[b1] + R1 @ data[0:3]
            p2 = d.xpos[b2] + R2 @ data[3:6]
        else:
            Rrel = np.zeros(9)
            mujoco.mju_quat2Mat(Rrel, data[6:10])
            Rrel = Rrel.reshape(3, 3)
            p1 = d.xpos[b1] + R1 @ (data[3:6] + Rrel @ data[0:3])
            p2 = d.xpos[b2] + R2 @ data[0:3]
        mujoco.mj_jac(m, d, jp1, jr1, p1, b1)
        mujoco.mj_jac(m, d, jp2, jr2, p2, b2)
        res.append(p1 - p2)
        jac.append(jp1 - jp2)
        if m.eq_type[e] == mujoco.mjtEq.mjEQ_WELD:
            Rerr = (R1 @ Rrel).T @ R2
            angle = np.arccos(np.clip((np.trace(Rerr) - 1) / 2, -1.0, 1.0))
            axis = np.array([Rerr[2, 1] - Rerr[1, 2], Rerr[0, 2] - Rerr[2, 0],
                             Rerr[1, 0] - Rerr[0, 1]])  # fmt: skip
            scale = 0.5 if angle < 1e-8 else angle / (2 * np.sin(angle))
            res.append(scale * axis)
            jac.append(jr2 - jr1)  # exact at closure, up to a rotation of the rows
    return np.concatenate(res), np.vstack(jac)


def _independent(name: str, m: mujoco.MjModel):
    names = _problem(name)["independent"]
    ind = np.array([m.joint(j).qposadr[0] for j in names])
    dep = np.setdiff1d(np.arange(m.nq), ind)
    return names, ind, dep


def _close(m, d, q_ind, ind, dep, guess):
    """Solve the loops for the non-independent joints; return qpos."""

    def fun(x):
        d.qpos[ind], d.qpos[dep] = q_ind, x
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        return _residual_and_jacobian(m, d)[0]

    def jac(x):
        fun(x)
        return _residual_and_jacobian(m, d)[1][:, dep]

    sol = least_squares(fun, guess, jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    q = np.zeros(m.nq)
    q[ind], q[dep] = q_ind, sol.x
    return q


def _forward(m, q):
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    return d


def _equality_rows(m, d):
    eq = d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    return d.efc_pos[eq], d.efc_J.reshape(d.nefc, m.nv)[eq]


def _dof(m, q) -> int:
    _, J = _equality_rows(m, _forward(m, q))
    s = np.linalg.svd(J, compute_uv=False)
    return m.nv - int(np.sum(s > 1e-9 * s[0]))


@cache
def _path(name: str):
    """Close the loops along the straight line from start to end (warm-started).

    Returns (qpos per sample, max |residual| per sample, min singular value
    of the passive Jacobian per sample).
    """
    m = _model(name)
    d = mujoco.MjData(m)
    names, ind, dep = _independent(name, m)
    prob = _problem(name)
    q0 = np.array([_to_qpos(m, j, prob["start"][j]) for j in names])
    qf = np.array([_to_qpos(m, j, prob["end"][j]) for j in names])
    guess = m.key_qpos[m.key("start").id][dep].copy()
    qs, err, smin = [], [], []
    for t in np.linspace(0.0, 1.0, SAMPLES):
        q = _close(m, d, (1 - t) * q0 + t * qf, ind, dep, guess)
        guess = q[dep]
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        r, J = _residual_and_jacobian(m, d)
        qs.append(q)
        err.append(np.abs(r).max())
        smin.append(np.linalg.svd(J[:, dep], compute_uv=False).min())
    return np.array(qs), np.array(err), np.array(smin)


NAMES = sorted(SPEC)


@pytest.mark.parametrize("name", NAMES)
def test_start_keyframe_closes_the_loops(name):
    m = _model(name)
    key = m.key("start").id
    np.testing.assert_array_equal(m.key_qpos[key], m.qpos0)  # drawn at the start pose
    d = _forward(m, m.key_qpos[key])
    pos, _ = _equality_rows(m, d)
    assert pos.size == sum(3 if t == mujoco.mjtEq.mjEQ_CONNECT else 6 for t in m.eq_type)
    assert np.abs(pos).max() <= 1e-10
    mujoco.mj_comPos(m, d)
    assert np.abs(_residual_and_jacobian(m, d)[0]).max() <= 1e-10


@pytest.mark.parametrize("name", NAMES)
def test_problem_start_is_the_keyframe(name):
    m = _model(name)
    prob = _problem(name)
    assert prob["keyframe"] == "start"
    names, ind, _ = _independent(name, m)
    assert sorted(prob["start"]) == sorted(names) == sorted(prob["end"])
    q = m.key_qpos[m.key("start").id]
    for j, i in zip(names, ind, strict=True):
        assert q[i] == pytest.approx(_to_qpos(m, j, prob["start"][j]), abs=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_dof_at_start_and_along_the_motion(name):
    m = _model(name)
    assert _dof(m, m.key_qpos[m.key("start").id]) == SPEC[name]["dof"]
    qs, _, _ = _path(name)
    for q in qs[:: SAMPLES // 7]:
        assert _dof(m, q) == SPEC[name]["dof"]
    assert _dof(m, qs[-1]) == SPEC[name]["dof"]


@pytest.mark.parametrize("name", NAMES)
def test_loops_close_along_the_motion_and_at_the_end(name):
    qs, err, smin = _path(name)
    assert err.max() <= 1e-10
    assert smin.min() > SPEC[name]["sigma_min"]
    # MuJoCo agrees: its equality residuals vanish at the end pose
    pos, _ = _equality_rows(_model(name), _forward(_model(name), qs[-1]))
    assert np.abs(pos).max() <= 1e-9
    # continuity: neighbouring samples differ by little (no branch switch)
    assert np.abs(np.diff(qs, axis=0)).max() < 0.1


@pytest.mark.parametrize("name", NAMES)
def test_motors_and_loader(name):
    m = _model(name)
    assert m.nu == SPEC[name]["motors"]
    assert np.all(m.actuator_trntype == mujoco.mjtTrn.mjTRN_JOINT)
    assert np.all(m.actuator_gear[:, 0] == 1.0)
    driven = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in m.actuator_trnid[:, 0]}
    model = load_mjcf(MODELS / f"{name}.xml")
    assert {model.joint_names[a.joint] for a in model.actuators} == driven
    assert len(model.equalities) == m.neq
    assert [k for k, _ in model.keyframes] == ["start"]
    names = _problem(name)["independent"]
    assert set(names) <= driven
    assert len(names) == SPEC[name]["dof"]


def test_closed_chain_parallelogram():
    m = _model("closed_chain")
    assert (m.nv, m.njnt, m.neq) == (5, 5, 1)
    assert m.eq_type[0] == mujoco.mjtEq.mjEQ_CONNECT
    # the forearm anchor MuJoCo computed at qpos0 is the designed rear point
    np.testing.assert_allclose(m.eq_data[0, 3:6], [-0.15, 0.0, 0.0], atol=1e-12)
    assert set(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(5)) == {
        "joint1", "joint2", "joint3", "coupler", "elbow"
    }  # fmt: skip
    # parallelogram: elbow = joint3 and coupler = -joint3 along the whole motion
    qs, _, _ = _path("closed_chain")
    j3, cp, el = (m.joint(j).qposadr[0] for j in ("joint3", "coupler", "elbow"))
    np.testing.assert_allclose(qs[:, el], qs[:, j3], atol=1e-10)
    np.testing.assert_allclose(qs[:, cp], -qs[:, j3], atol=1e-10)
    np.testing.assert_allclose(np.rad2deg(qs[-1, [0, 1, 2]]), [30.0, 10.0, 70.0], atol=1e-12)
    masses = m.body_mass[1:]
    assert masses.min() >= 0.5 and masses.max() <= 3.0


def test_rower_segments_are_table_ii():
    m = _model("rower")
    for body, (mass, (ml, ap, lon), limbs) in TABLE_II.items():
        b = m.body(body).id
        assert m.body_mass[b] == pytest.approx(limbs * mass, abs=1e-12)
        np.testing.assert_allclose(m.body_inertia[b], limbs * np.array([ap, ml, lon]), atol=1e-12)
        np.testing.assert_allclose(m.body_iquat[b], [1, 0, 0, 0], atol=1e-12)
    # every hinge turns about +-y and every slide runs along x: planar in x-z
    for j in range(m.njnt):
        axis = m.jnt_axis[j]
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
            np.testing.assert_allclose(np.abs(axis), [0, 1, 0], atol=1e-15)
        else:
            np.testing.assert_allclose(axis, [1, 0, 0], atol=1e-15)
    # the hands hold the grip at MET3: the weld's relative position, computed
    # by MuJoCo at qpos0, is the hand length 0.0866 m along the hand
    hands = m.equality("hands").id
    np.testing.assert_allclose(m.eq_data[hands, 3:6], [0, 0, -0.0866], atol=1e-12)
    assert np.all(m.eq_type == mujoco.mjtEq.mjEQ_WELD)


def test_rower_finish_pose_is_documented():
    m = _model("rower")
    qs, _, _ = _path("rower")
    q = qs[-1]
    for j, v in ROWER_FINISH_PASSIVE.items():
        got = q[m.joint(j).qposadr[0]]
        if m.jnt_type[m.joint(j).id] == mujoco.mjtJoint.mjJNT_HINGE:
            assert np.rad2deg(got) == pytest.approx(v, abs=0.006)
        else:
            assert got == pytest.approx(v, abs=6e-5)
    # the drive turns the oar counterclockwise; the -40 N m load resists it
    oar = m.joint("oar").qposadr[0]
    load = _problem("rower")["external_torques"]["oar"]
    assert abs(load) == 40.0
    work = load * (qs[-1, oar] - qs[0, oar])
    assert work == pytest.approx(-33.2, abs=0.1)


def test_rower_with_connect_has_seven_dof():
    xml = (MODELS / "rower.xml").read_text()
    feet = '<weld name="feet" body1="foot" body2="footrest" relpose="0 0 0 1 0 0 0"/>'
    hands = '<weld name="hands" body1="hand" body2="grip"/>'
    assert xml.count(feet) == 1 and xml.count(hands) == 1
    # connect anchors (in body1): the ankle, and the hands' grip point MET3
    xml = xml.replace(feet, '<connect name="feet" body1="foot" body2="footrest" anchor="0 0 0"/>')
    xml = xml.replace(hands, '<connect name="hands" body1="hand" body2="grip" '
                      'anchor="0 0 -0.0866"/>')  # fmt: skip
    assert not re.search(r"<weld\s+name=", xml)
    m = _model("rower_connect", xml)
    assert np.all(m.eq_type == mujoco.mjtEq.mjEQ_CONNECT)
    q0 = m.key_qpos[m.key("start").id]
    pos, _ = _equality_rows(m, _forward(m, q0))
    assert np.abs(pos).max() <= 1e-10
    assert _dof(m, q0) == 7
    qs, _, _ = _path("rower")  # the weld-closed motion also satisfies the connects
    assert _dof(m, qs[SAMPLES // 2]) == 7
