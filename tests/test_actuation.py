"""Actuated torques of the bundled closed chains against MuJoCo, on a hand-set motion.

At samples of a motion that closes the loops, the project's u must satisfy MuJoCo's
equations of motion with some constraint force:
    Bᵀu + τ_ext + Jᵀλ = M q̈ + qfrc_bias − qfrc_passive,
with B from ``actuator_moment`` (gear included), M q̈ + qfrc_bias from ``mj_rne`` and J
MuJoCo's dense equality Jacobian; for the exactly actuated chain u is the unique solution,
and for the redundant rower Ŵu lies in the range of A = B·null(J) (weighted minimum norm).
"""

from __future__ import annotations

import numpy as np
import pytest
from loopmodels import check_forces
from oracles import accelerations

from lienewton import models
from lienewton.dynamics import fast
from lienewton.dynamics.actuation import distribute
from lienewton.dynamics.loops import LoopClosure
from lienewton.models.problem import load_problem


def _setup(name, T=12, seed=0):
    p = load_problem(name)
    model = models.load_mjcf(p.mjcf)
    key = dict(model.keyframes)[p.keyframe] if p.keyframe else model.qpos0
    indep = [model.joint_index(j) for j in p.independent]
    lc = LoopClosure(model, indep, key)

    def si(j, v):
        return np.deg2rad(v) if model.joint_types[model.joint_index(j)] == "hinge" else v

    y0 = np.array([si(j, p.start[j]) for j in p.independent])
    y1 = np.array([si(j, p.end[j]) for j in p.independent])
    s = np.linspace(0, 1, T)[:, None]
    rng = np.random.default_rng(seed)
    y = y0 + s * (y1 - y0)
    yd, ydd = rng.uniform(-1, 1, (2, T, len(indep)))
    q = lc.solve(y)
    qd, G = lc.velocities(q, yd)
    qdd = accelerations(lc, q, qd, ydd, G)
    ext = np.zeros(model.n)
    for j, v in p.external_torques.items():
        ext[model.joint_index(j)] = v
    actuated = np.array([a.joint for a in model.actuators])
    gear = np.array([a.gear for a in model.actuators])
    w = np.ones(actuated.size)
    tau_r = fast.inverse_dynamics(model, q, qd, qdd, ext)
    u = distribute(G, tau_r, actuated, w)
    return model, q, qd, qdd, ext, u, gear, w


@pytest.mark.parametrize("name", ["closed_chain", "rower"])
def test_torques_satisfy_mujoco_equations_of_motion(name):
    model, q, qd, qdd, ext, u, gear, w = _setup(name)
    actuated = [a.joint for a in model.actuators]
    check_forces(model, q, qd, qdd, ext, u, actuated, w, exact=(name == "closed_chain"))
