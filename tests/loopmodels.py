"""Closed-chain models and MuJoCo reference terms shared by the loop tests.

* :func:`fourbar_xml` / :func:`grashof`: planar crank-rocker four-bars closed at q = 0 by
  construction (circle intersection), optionally on a yawing base;
* :func:`fivebar_xml`: a planar five-bar, 2 DOF, driven by both cranks and one distal
  joint: redundantly actuated by one, written only for the tests;
* :func:`closed_problem`: a problem file around such a model, built by the project;
* :func:`mujoco_terms` / :func:`check_against_mujoco`: the issue's consistency checks
  against MuJoCo's dense equality Jacobian, ``mj_rne`` and ``actuator_moment``.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from hypothesis import strategies as st

from lienewton.dynamics.build import build
from lienewton.models.problem import parse_problem


def _quat_y(angle):
    # rotation about +y by ``angle``: x is carried towards −z
    return f"{math.cos(angle / 2)!r} 0 {math.sin(angle / 2)!r} 0"


def _meet(A, P, b, c):
    """The point X of the x–z plane with |X − A| = b and |X − P| = c and the larger z
    (relative to the line AP): where two links from A and P join."""
    d = np.linalg.norm(P - A)
    ex = (P - A) / d
    ez = np.array([-ex[2], 0, ex[0]])
    x = (d * d + b * b - c * c) / (2 * d)
    z = math.sqrt(max(b * b - x * x, 0.0))
    return A + x * ex + z * ez


def fourbar_xml(g, a, b, c, theta, yaw=False, kind="connect"):
    """Ground g, crank a at the origin, coupler b, rocker c pivoting at (g, 0, 0); the
    crank starts at angle theta in the x–z plane, the elbow-up assembly."""
    A = np.array([a * math.cos(theta), 0, a * math.sin(theta)])
    P = np.array([g, 0, 0.0])
    X = _meet(A, P, b, c)
    phi_coupler = math.atan2(X[2] - A[2], X[0] - A[0])
    phi_rocker = math.atan2(X[2] - P[2], X[0] - P[0])
    # MJCF hinge about −y: positive angle turns +x towards +z
    crank_q = _quat_y(-theta)
    coupler_q = _quat_y(-(phi_coupler - theta))
    rocker_q = _quat_y(-phi_rocker)
    base_open = (
        '<body name="base"><joint name="yaw" axis="0 0 1"/>'
        '<inertial pos="0.1 0 0" mass="2" diaginertia="0.1 0.1 0.1"/>'
        if yaw
        else ""
    )  # noqa: E501
    base_close = "</body>" if yaw else ""
    return f"""<mujoco><option gravity="0 0 -9.81"><flag contact="disable"/></option><worldbody>
    {base_open}
    <body name="crank" quat="{crank_q}"><joint name="crank" axis="0 -1 0"/>
      <inertial pos="{a / 2!r} 0 0" mass="1" diaginertia="0.001 0.01 0.01"/>
      <body name="coupler" pos="{a!r} 0 0" quat="{coupler_q}"><joint name="elbow" axis="0 -1 0"/>
        <inertial pos="{b / 2!r} 0 0" mass="1" diaginertia="0.001 0.05 0.05"/></body></body>
    <body name="rocker" pos="{g!r} 0 0" quat="{rocker_q}"><joint name="rocker" axis="0 -1 0"/>
      <inertial pos="{c / 2!r} 0 0" mass="1" diaginertia="0.001 0.03 0.03"/></body>
    {base_close}
    </worldbody><equality><{kind} body1="coupler" body2="rocker" anchor="{b!r} 0 0"/></equality>
    <actuator><motor joint="crank"/></actuator></mujoco>"""


@st.composite
def grashof(draw):
    """Crank-rocker lengths: crank a shortest, a + longest < sum of the other two."""
    a = draw(st.floats(0.1, 0.3))
    g, b, c = (draw(st.floats(0.6, 1.2)) for _ in range(3))
    lengths = sorted([a, g, b, c])
    if lengths[0] + lengths[3] >= lengths[1] + lengths[2] - 0.05:
        c = g + b - a - 0.1  # repair to a Grashof chain
        if not 0.4 < c < 2.0:
            c, b = 0.9, 1.0
    return g, a, b, c, draw(st.floats(0.3, 1.2))


def fivebar_xml(g, a1, b1, a2, b2, th1, th2, motors=("c1", "c2", "k1")):
    """Cranks a1 at the origin and a2 at (g, 0, 0), distal links b1, b2 meeting at their
    tips (the upper intersection); cranks at angles th1, th2 in the x–z plane."""
    A1 = np.array([a1 * math.cos(th1), 0, a1 * math.sin(th1)])
    A2 = np.array([g + a2 * math.cos(th2), 0, a2 * math.sin(th2)])
    X = _meet(A1, A2, b1, b2)
    p1 = math.atan2(X[2] - A1[2], X[0] - A1[0])
    p2 = math.atan2(X[2] - A2[2], X[0] - A2[0])
    act = "".join(f'<motor joint="{j}"/>' for j in motors)
    return f"""<mujoco><option gravity="0 0 -9.81"><flag contact="disable"/></option><worldbody>
    <body name="crank1" quat="{_quat_y(-th1)}"><joint name="c1" axis="0 -1 0"/>
      <inertial pos="{a1 / 2!r} 0 0" mass="1" diaginertia="0.001 0.01 0.01"/>
      <body name="link1" pos="{a1!r} 0 0" quat="{_quat_y(-(p1 - th1))}">
        <joint name="k1" axis="0 -1 0"/>
        <inertial pos="{b1 / 2!r} 0 0" mass="0.8" diaginertia="0.001 0.04 0.04"/></body></body>
    <body name="crank2" pos="{g!r} 0 0" quat="{_quat_y(-th2)}"><joint name="c2" axis="0 -1 0"/>
      <inertial pos="{a2 / 2!r} 0 0" mass="1" diaginertia="0.001 0.01 0.01"/>
      <body name="link2" pos="{a2!r} 0 0" quat="{_quat_y(-(p2 - th2))}">
        <joint name="k2" axis="0 -1 0"/>
        <inertial pos="{b2 / 2!r} 0 0" mass="0.7" diaginertia="0.001 0.03 0.03"/></body></body>
    </worldbody><equality><connect body1="link1" body2="link2" anchor="{b1!r} 0 0"/></equality>
    <actuator>{act}</actuator></mujoco>"""


def closed_problem(tmp_path, xml, independent, start, end, *, t_f=1.0, control_points=6,
                   name="loop", **extra):  # fmt: skip
    """Build a problem (degrees) around an MJCF string written to ``tmp_path``."""
    path = tmp_path / f"{name}.xml"
    path.write_text(xml)
    data = {
        "name": name, "mjcf": str(path), "t_f": t_f, "start": start, "end": end,
        "spline": {"control_points": control_points, "degree": 3},
        "quadrature": {"points_per_span": 6},
    }  # fmt: skip
    if independent is not None:
        data["independent"] = list(independent)
    data.update(extra)
    return build(parse_problem(data, str(path), base=tmp_path))


def _mjmodel(model):
    """The MuJoCo model a project model was loaded from, with the dense Jacobian."""
    if model.xml is not None:
        m = mujoco.MjModel.from_xml_string(model.xml)
    else:
        m = mujoco.MjModel.from_xml_path(model.source)
    m.opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
    return m


def mujoco_terms(model, q, qd, qdd):
    """Per sample: MuJoCo's dense equality Jacobian J, actuator moments B (gear included),
    M q̈ + qfrc_bias from ``mj_rne``, and qfrc_passive."""
    m = _mjmodel(model)
    d = mujoco.MjData(m)
    out = []
    for t in range(q.shape[0]):
        d.qpos[:], d.qvel[:], d.qacc[:] = q[t], qd[t], qdd[t]
        mujoco.mj_forward(m, d)
        rows = d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
        J = d.efc_J.reshape(d.nefc, m.nv)[rows].copy()
        B = np.zeros((m.nu, m.nv))
        mujoco.mju_sparse2dense(B, d.actuator_moment, d.moment_rownnz, d.moment_rowadr,
                                d.moment_colind)  # fmt: skip
        rne = np.zeros(m.nv)
        d.qacc[:] = qdd[t]
        mujoco.mj_rne(m, d, 1, rne)  # M q̈ + qfrc_bias
        out.append((J, B, rne, d.qfrc_passive.copy()))
    return out


def efc_jacobian(m, data, qpos):
    """MuJoCo's dense equality rows of efc_J and efc_pos at qpos."""
    data.qpos[:] = qpos
    mujoco.mj_forward(m, data)
    rows = data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    return data.efc_J.reshape(data.nefc, m.nv)[rows].copy(), data.efc_pos[rows].copy()


def check_kinematics(model, dof, q, qd, qdd):
    """‖J q̇‖, ‖J q̈ + J̇q̇‖ ≤ 1e-8 with J̇q̇ from central differences of efc_J along q̇, and
    nv − rank(J) = dof, at every sample."""
    m = _mjmodel(model)
    data = mujoco.MjData(m)
    for t in range(q.shape[0]):
        J, _ = efc_jacobian(m, data, q[t])
        assert m.nv - np.linalg.matrix_rank(J, tol=1e-9) == dof, t
        h = 1e-6
        Jp, _ = efc_jacobian(m, data, q[t] + h * qd[t])
        Jm, _ = efc_jacobian(m, data, q[t] - h * qd[t])
        Jdot_qd = (Jp - Jm) @ qd[t] / (2 * h)
        assert np.linalg.norm(J @ qd[t]) <= 1e-8, t
        assert np.linalg.norm(J @ qdd[t] + Jdot_qd) <= 1e-8 * max(1.0, np.linalg.norm(Jdot_qd)), t


def check_forces(model, q, qd, qdd, ext, u, actuated, weights, exact):
    """Bᵀu + τ_ext + Jᵀλ = M q̈ + bias − passive for some λ (least-squares residual ≤
    1e-8·max(‖M q̈ + bias‖, 1)); exactly actuated: u is the unique solution; redundant:
    ‖(I − AA⁺)Ŵu‖ ≤ 1e-9‖Ŵu‖ with A = B·null(J) (weighted minimum norm)."""
    gear = np.array([a.gear for a in model.actuators])
    w = np.asarray(weights, dtype=float)
    for t, (J, B, rne, passive) in enumerate(mujoco_terms(model, q, qd, qdd)):
        rhs = rne - passive - ext - B.T @ (u[t] / gear)
        lam, *_ = np.linalg.lstsq(J.T, rhs, rcond=None)
        resid = np.linalg.norm(J.T @ lam - rhs)
        assert resid <= 1e-8 * max(np.linalg.norm(rne), 1.0), (t, resid)
        if exact:
            K = np.concatenate([B.T / gear, J.T], axis=1)
            sol, *_ = np.linalg.lstsq(K, rne - passive - ext, rcond=None)
            np.testing.assert_allclose(
                u[t], sol[: u.shape[1]], rtol=0, atol=1e-8 * (1 + np.abs(sol).max())
            )
        else:
            N = np.linalg.svd(J)[2][np.linalg.matrix_rank(J, tol=1e-9) :].T
            A = (B / gear[:, None]) @ N
            Wu = w * u[t]
            P = A @ np.linalg.pinv(A)
            assert np.linalg.norm(Wu - P @ Wu) <= 1e-9 * np.linalg.norm(Wu), t
