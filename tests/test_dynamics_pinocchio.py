"""τ and its first derivatives against Pinocchio's RNEA and RNEA derivatives.

Pinocchio (``pin`` 4.1.0) is an independent implementation (Featherstone
spatial algebra, analytic derivatives of Carpentier & Mansard 2018) and
parses the MJCF itself, so it checks our loader as well as our recursions.
The same model goes to all three engines; our code and MuJoCo read
``spec.xml()``, Pinocchio reads ``spec.pinocchio_xml()`` (see below).

How Pinocchio 4.1.0's MJCF parser treats the model (established by the
``test_oracle_*`` tests below, which use no code of ours, against MuJoCo):

* Joint coordinates: Pinocchio's q *is* MuJoCo's qpos for hinge and slide
  joints.  A joint ``ref`` is folded into the joint placement and also
  reported as ``model.referenceConfigurations["qpos0"]`` (= MuJoCo's qpos0);
  ``<compiler angle="degree">`` is honoured for ``ref``.
* Multi-joint bodies become one ``JointModelComposite`` named
  ``"Composite_<first joint>"`` whose DOFs are the body's joints in order.
  Its RNEA τ and mass matrix agree with MuJoCo, but
  - a ``ref`` on the *first* joint of a composite is ignored by the
    kinematics (Pinocchio then behaves like MuJoCo with that ref = 0, though
    qpos0 still reports it) — a parser bug;
  - ``computeRNEADerivatives`` is wrong for composite joints (O(1) relative
    errors in ∂τ/∂q and ∂τ/∂q̇ against finite differences of mj_inverse).
  So for the derivative comparison every k-joint body is written as k
  nested bodies at the same frame (massless but for the last), one joint
  each — MuJoCo applies a body's joints in sequence about anchors in the
  body frame as moved by the previous joints, which is exactly that nesting.
  The rewrite is checked: the split model's Pinocchio τ and M equal
  MuJoCo's on the original to 1e-9 (test_oracle_split_matches_mujoco), and
  it also avoids the first-ref bug.
* Only the first body under ``<worldbody>`` is parsed; later root bodies
  are silently dropped.  ``pinocchio_xml`` wraps all root bodies in one
  massless, jointless body at the world origin.
* ``<option gravity>`` is ignored: ``model.gravity`` stays (0, 0, −9.81).
  We set it from MuJoCo's compiled ``opt.gravity`` (the MJCF value).
* ``armature`` is parsed into ``model.armature`` and included in ``rnea``
  and in the mass matrix ``data.M`` of ``computeRNEADerivatives``.
* ``damping`` is parsed into ``model.damping`` but not used by ``rnea``;
  ``stiffness``/``springref`` are not parsed at all.  Both are added
  analytically: τ += damping·q̇ (damping from Pinocchio's own parse) +
  stiffness·(q − springref) (from MuJoCo's compiled jnt_stiffness and
  qpos_spring), ∂τ/∂q̇ += diag(damping), ∂τ/∂q += diag(stiffness).
* ``data.M`` after ``computeRNEADerivatives`` holds the upper triangle only
  (the strict lower triangle is stale); we symmetrise from the upper part.
* A ``<body>`` with no attributes at all makes the parser fail ("no body
  found in parsed tree"); our generator names every body.

Joint order: mapped by joint name through ``model.names`` / ``idx_vs``
(after splitting every joint is a Pinocchio joint of its own name).

Tolerance: ‖A − B‖_F ≤ 1e-9·‖B‖_F + 1e-12 per sample (``assert_rel``).
"""

from __future__ import annotations

import os
import tempfile

import mujoco
import numpy as np
import pinocchio as pin  # in the [test] extra: a missing oracle must fail, not skip
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lienewton import dynamics, models
from randmodels import (
    TreeSpec,
    assert_rel,
    chain_xml,
    mj_inverse,
    mj_load,
    mj_mass,
    random_states,
    tree_spec,
)

RTOL = 1e-9
ATOL = 1e-12

SLOW = settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


class PinOracle:
    """Pinocchio on an MJCF text, in MuJoCo's joint order, passive terms added."""

    def __init__(self, pin_xml: str, mj_model, composites: bool = False):
        """``composites``: the XML keeps multi-joint bodies (Pinocchio composite
        joints); MuJoCo joint j is then DOF (j − first joint of its body) of
        the composite named after the body's first joint."""
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "model.xml")
            with open(path, "w") as f:
                f.write(pin_xml)
            self.model = pin.buildModelFromMJCF(path)
        m = mj_model
        self.n = m.nv
        idx = []
        for j in range(m.njnt):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
            if self.model.existJointName(name):
                jid, offset = self.model.getJointId(name), 0
                assert self.model.nvs[jid] == 1
            else:
                assert composites, f"Pinocchio has no joint {name!r}"
                first = int(m.body_jntadr[m.jnt_bodyid[j]])
                fname = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, first)
                assert self.model.existJointName("Composite_" + fname), name
                jid, offset = self.model.getJointId("Composite_" + fname), j - first
            idx.append(self.model.idx_vs[jid] + offset)
        assert self.model.nv == self.n == self.model.nq
        self.idx = np.array(idx)
        self.names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
        # <option gravity> is not parsed by Pinocchio: set it from the MJCF.
        self.model.gravity.linear = np.array(m.opt.gravity, dtype=float)
        self.data = self.model.createData()
        self.damping = np.array(self.model.damping)[self.idx]
        self.armature = np.array(self.model.armature)[self.idx]
        self.stiffness = np.array(m.jnt_stiffness, dtype=float)
        self.springref = np.array(m.qpos_spring, dtype=float)

    def _to_pin(self, x):
        out = np.zeros(self.n)
        out[self.idx] = x
        return out

    def _passive(self, q, qd):
        return self.damping * qd + self.stiffness * (q - self.springref)

    def rnea(self, q, qd, qdd):
        out = np.empty_like(q)
        for t in range(q.shape[0]):
            tau = pin.rnea(
                self.model, self.data, self._to_pin(q[t]), self._to_pin(qd[t]), self._to_pin(qdd[t])
            )
            out[t] = np.asarray(tau)[self.idx] + self._passive(q[t], qd[t])
        return out

    def derivatives(self, q, qd, qdd):
        T, n = q.shape
        tau = np.empty((T, n))
        dq, dv, M = (np.empty((T, n, n)) for _ in range(3))
        ix = np.ix_(self.idx, self.idx)
        for t in range(T):
            args = (self._to_pin(q[t]), self._to_pin(qd[t]), self._to_pin(qdd[t]))
            pin.computeRNEADerivatives(self.model, self.data, *args)
            Mu = np.triu(np.asarray(self.data.M))
            M[t] = (Mu + np.triu(Mu, 1).T)[ix]
            dq[t] = np.asarray(self.data.dtau_dq)[ix] + np.diag(self.stiffness)
            dv[t] = np.asarray(self.data.dtau_dv)[ix] + np.diag(self.damping)
            tau[t] = pin.rnea(self.model, self.data, *args)[self.idx] + self._passive(q[t], qd[t])
        return tau, dq, dv, M


def _case(spec: TreeSpec, seed: int, T: int):
    xml = spec.xml()
    m = mj_load(xml)
    states = random_states(np.random.default_rng(seed), m.nv, T)
    return xml, m, states


SPECS = tree_spec()
SEEDS = st.integers(0, 2**32 - 1)
TS = st.integers(1, 4)


# --------------------------------------------------------------------------
# the oracle itself (no code of ours): Pinocchio conventions vs MuJoCo


@SLOW
@given(SPECS, SEEDS, TS)
def test_oracle_split_matches_mujoco(spec, seed, T):
    xml, m, (q, qd, qdd) = _case(spec, seed, T)
    oracle = PinOracle(spec.pinocchio_xml(), m)
    assert_rel(oracle.damping, m.dof_damping, 1e-15, 0, batched=False, what="pin damping")
    assert_rel(oracle.armature, m.dof_armature, 1e-15, 0, batched=False, what="pin armature")
    tau, _, _, M = oracle.derivatives(q, qd, qdd)
    assert_rel(tau, mj_inverse(m, q, qd, qdd), RTOL, ATOL, what="pin tau vs mj_inverse")
    assert_rel(M, mj_mass(m, q), RTOL, ATOL, what="pin M vs mj_fullM")


@SLOW
@given(tree_spec(multi_first_ref=False, max_joints_per_body=3), SEEDS, TS)
def test_oracle_composite_tau_matches_mujoco(spec, seed, T):
    """Unsplit multi-joint bodies (Pinocchio composites): τ and M are right."""
    xml, m, (q, qd, qdd) = _case(spec, seed, T)
    oracle = PinOracle(spec.xml(wrap=True), m, composites=True)
    assert_rel(oracle.rnea(q, qd, qdd), mj_inverse(m, q, qd, qdd), RTOL, ATOL, what="composite tau")
    _, _, _, M = oracle.derivatives(q, qd, qdd)
    assert_rel(M, mj_mass(m, q), RTOL, ATOL, what="composite M")


@SLOW
@given(tree_spec(max_bodies=6, passive=False), SEEDS)
def test_oracle_pinocchio_derivatives_match_finite_differences(spec, seed):
    """Pinocchio's ∂τ/∂q, ∂τ/∂q̇ on split models vs central differences of mj_inverse."""
    xml, m, (q, qd, qdd) = _case(spec, seed, 1)
    oracle = PinOracle(spec.pinocchio_xml(), m)
    tau, dq, dv, _ = oracle.derivatives(q, qd, qdd)
    h, n = 1e-6, m.nv
    E = np.eye(n) * h
    fq = (
        mj_inverse(m, q + E, np.repeat(qd, n, 0), np.repeat(qdd, n, 0))
        - mj_inverse(m, q - E, np.repeat(qd, n, 0), np.repeat(qdd, n, 0))
    ) / (2 * h)
    fv = (
        mj_inverse(m, np.repeat(q, n, 0), qd + E, np.repeat(qdd, n, 0))
        - mj_inverse(m, np.repeat(q, n, 0), qd - E, np.repeat(qdd, n, 0))
    ) / (2 * h)
    # rows of fq are perturbation directions j: fq[j, k] = ∂τ_k/∂q_j
    atol = 1e-8 * (1 + np.linalg.norm(tau))  # round-off of the difference: ~eps·|τ|/h
    assert_rel(dq[0], fq.T, 1e-6, atol, batched=False, what="pin dtau_dq vs FD")
    assert_rel(dv[0], fv.T, 1e-6, atol, batched=False, what="pin dtau_dv vs FD")


# --------------------------------------------------------------------------
# our code against Pinocchio


@SLOW
@given(SPECS, SEEDS, TS)
def test_tau_matches_pinocchio(spec, seed, T):
    xml, m, (q, qd, qdd) = _case(spec, seed, T)
    oracle = PinOracle(spec.pinocchio_xml(), m)
    model = models.load_mjcf(xml)
    assert list(model.joint_names) == oracle.names  # oracle columns are in this order
    tau = dynamics.inverse_dynamics(model, q, qd, qdd)
    assert_rel(tau, oracle.rnea(q, qd, qdd), RTOL, ATOL, what="tau vs pinocchio")


@SLOW
@given(SPECS, SEEDS, TS)
def test_derivatives_match_pinocchio(spec, seed, T):
    xml, m, (q, qd, qdd) = _case(spec, seed, T)
    oracle = PinOracle(spec.pinocchio_xml(), m)
    p_tau, p_dq, p_dv, p_M = oracle.derivatives(q, qd, qdd)
    model = models.load_mjcf(xml)
    assert list(model.joint_names) == oracle.names
    tau, dq, dqd, dqdd = dynamics.inverse_dynamics_derivatives(model, q, qd, qdd)
    assert_rel(tau, p_tau, RTOL, ATOL, what="tau")
    assert_rel(dq, p_dq, RTOL, ATOL, what="dtau_dq vs pinocchio")
    assert_rel(dqd, p_dv, RTOL, ATOL, what="dtau_dqd vs pinocchio")
    assert_rel(dqdd, p_M, RTOL, ATOL, what="dtau_dqdd vs pinocchio M")


@pytest.mark.parametrize("n", [1, 3, 7, 12])
def test_chain_derivatives_match_pinocchio(n):
    xml = chain_xml(n)
    m = mj_load(xml)
    oracle = PinOracle(xml, m)  # a chain has single-joint bodies and one root
    q, qd, qdd = random_states(np.random.default_rng(100 + n), n, 6)
    p_tau, p_dq, p_dv, p_M = oracle.derivatives(q, qd, qdd)
    tau, dq, dqd, dqdd = dynamics.inverse_dynamics_derivatives(models.load_mjcf(xml), q, qd, qdd)
    assert_rel(tau, p_tau, RTOL, ATOL, what="chain tau")
    assert_rel(dq, p_dq, RTOL, ATOL, what="chain dtau_dq")
    assert_rel(dqd, p_dv, RTOL, ATOL, what="chain dtau_dqd")
    assert_rel(dqdd, p_M, RTOL, ATOL, what="chain M")
