"""Loop closures (dynamics/loops.py) against finite differences and MuJoCo's efc_J.

Hypothesis draws planar crank-rocker four-bars with Grashof link lengths; the loop is
closed at q = 0 by construction (circle intersection), so MuJoCo's compiled ``connect``
anchor on the rocker is exact there.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from loopmodels import fourbar_xml, grashof
from oracles import accelerations

from lienewton import models
from lienewton.dynamics.loops import LoopClosure
from lienewton.models.errors import LoopClosureError, ProblemError
from randmodels import assert_rel


def _fd_jacobian(lc, q, h=1e-6):
    n = q.shape[1]
    cols = [
        (lc._residual_all(q + h * np.eye(n)[k]) - lc._residual_all(q - h * np.eye(n)[k])) / (2 * h)
        for k in range(n)
    ]
    return np.stack(cols, axis=2)


@settings(max_examples=15, deadline=None)
@given(grashof(), st.booleans(), st.integers(0, 2**32 - 1))
def test_fourbar_jacobian_bias_and_solve(lengths, yaw, seed):
    g, a, b, c, theta = lengths
    model = models.load_mjcf(fourbar_xml(g, a, b, c, theta, yaw=yaw))
    crank = model.joint_index("crank")
    indep = [model.joint_index("yaw"), crank] if yaw else [crank]
    lc = LoopClosure(model, indep, model.qpos0)
    assert lc.dof == len(indep) and lc.rows.size == 2  # a planar loop: 2 of 3 rows
    rng = np.random.default_rng(seed)
    q = model.qpos0 + 0.05 * rng.standard_normal((4, model.n))
    assert_rel(lc._jacobian_all(q), _fd_jacobian(lc, q), 1e-6, atol=1e-9)
    qd = rng.standard_normal(q.shape)
    bias_fd = (
        np.einsum("trk,tk->tr", lc._jacobian_all(q + 1e-6 * qd), qd)
        - np.einsum("trk,tk->tr", lc._jacobian_all(q - 1e-6 * qd), qd)
    ) / 2e-6
    assert_rel(lc._bias_all(q, qd), bias_fd, 1e-6, atol=1e-9)
    # close the loop along a crank sweep that stays inside the crank-rocker's range
    T = 20
    y = np.zeros((T, len(indep)))
    y[:, -1] = np.linspace(0.0, 1.5, T)
    if yaw:
        y[:, 0] = np.linspace(0.0, 2.0, T)
    qs = lc.solve(y)
    assert np.abs(lc.residual(qs)).max() <= 1e-13
    assert_rel(qs[:, indep], y, 0)
    assert np.all(np.abs(np.diff(qs, axis=0)) < 0.5)  # one assembly mode, continuous
    _check_against_mujoco(model, lc, qs, rng)


def _check_against_mujoco(model, lc, q, rng):
    """The issue's kinematic test: ‖J q̇‖ and ‖J q̈ + J̇q̇‖ with MuJoCo's dense efc_J."""
    m = mujoco.MjModel.from_xml_string(model.xml)
    m.opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
    data = mujoco.MjData(m)

    def efc_J(qpos):
        data.qpos[:] = qpos
        mujoco.mj_forward(m, data)
        rows = data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
        return data.efc_J.reshape(data.nefc, m.nv)[rows].copy(), data.efc_pos[rows].copy()

    d = lc.independent.size
    yd, ydd = rng.standard_normal((2, q.shape[0], d))
    qd, G = lc.velocities(q, yd)
    qdd = accelerations(lc, q, qd, ydd, G)
    for t in range(q.shape[0]):
        J, pos = efc_J(q[t])
        assert np.abs(pos).max() <= 1e-10
        assert m.nv - np.linalg.matrix_rank(J, tol=1e-9) == lc.dof
        h = 1e-6
        Jdot_qd = (efc_J(q[t] + h * qd[t])[0] - efc_J(q[t] - h * qd[t])[0]) @ qd[t] / (2 * h)
        assert np.linalg.norm(J @ qd[t]) <= 1e-8
        assert np.linalg.norm(J @ qdd[t] + Jdot_qd) <= 1e-8 * max(1.0, np.linalg.norm(Jdot_qd))


def test_weld_closure_rows_and_derivatives():
    model = models.load_mjcf(fourbar_xml(1.0, 0.3, 1.0, 0.8, 0.7, kind="weld"))
    lc = LoopClosure(model, [], model.qpos0)
    assert lc.dof == 0 and lc.rows.size == 3  # planar weld: x, z and the rotation about y
    rng = np.random.default_rng(0)
    q = model.qpos0 + 0.05 * rng.standard_normal((3, model.n))
    assert_rel(lc._jacobian_all(q), _fd_jacobian(lc, q), 1e-6, atol=1e-9)


def test_bad_independent_sets_are_refused_by_name():
    model = models.load_mjcf(fourbar_xml(1.0, 0.3, 1.0, 0.8, 0.7))
    names = model.joint_names
    with pytest.raises(ProblemError, match="only 1 DOF"):
        LoopClosure(model, [0, 1], model.qpos0)
    with pytest.raises(ProblemError, match="name 1 joints"):
        LoopClosure(model, [], model.qpos0)
    with pytest.raises(ProblemError, match="not closed at the reference pose"):
        LoopClosure(model, [0], model.qpos0 + 0.3)
    assert names == ("crank", "elbow", "rocker")


def test_singular_dependent_jacobian_is_refused():
    """Driving the rocker while crank and coupler are collinear (the toggle position):
    the crank and elbow cannot move the coupler's tip along that line, so J_w is singular."""
    g, a, b, c = 1.0, 0.3, 1.0, 0.8
    theta = math.acos(((a + b) ** 2 + g**2 - c**2) / (2 * g * (a + b)))
    model = models.load_mjcf(fourbar_xml(g, a, b, c, theta))
    with pytest.raises(ProblemError, match="J_w"):
        LoopClosure(model, [model.joint_index("rocker")], model.qpos0)
    LoopClosure(model, [model.joint_index("crank")], model.qpos0)  # the crank is fine


def test_unreachable_pose_fails_with_the_sample_named():
    model = models.load_mjcf(fourbar_xml(1.0, 0.3, 0.6, 0.5, 0.7))
    lc = LoopClosure(model, [0], model.qpos0)
    y = np.linspace(0.0, 3.0, 12)[:, None]  # a non-Grashof chain cannot turn its crank fully
    with pytest.raises(LoopClosureError, match=r"sample \d+.*residual.*elbow"):
        lc.solve(y)


@pytest.mark.parametrize("name, dof", [("closed_chain", 3), ("rower", 5)])
def test_bundled_closed_chains_close_along_the_straight_line_motion(name, dof):
    """The problem files' independent sets: DOF, closure to 1e-13 and J_w conditioning."""
    from lienewton.models.problem import load_problem

    p = load_problem(name)
    model = models.load_mjcf(p.mjcf)
    indep = [model.joint_index(j) for j in p.independent]
    lc = LoopClosure(model, indep, dict(model.keyframes)[p.keyframe])
    assert lc.dof == dof == len(indep)

    def si(j, v):
        return math.radians(v) if model.joint_types[model.joint_index(j)] == "hinge" else v

    y0 = np.array([si(j, p.start[j]) for j in p.independent])
    y1 = np.array([si(j, p.end[j]) for j in p.independent])
    y = y0 + np.linspace(0, 1, 60)[:, None] * (y1 - y0)
    q = lc.solve(y)
    assert np.abs(lc.residual(q)).max() <= 1e-13
    assert lc.check_conditioning(q).min() > 0.1
    # warm-started all at once from the sequential solution: the same assembly mode
    q2 = lc.solve(y, w0=q[:, lc.dependent] + 1e-3)
    assert np.abs(q2 - q).max() < 1e-10
