"""Linear couplings and actuator moment matrices (dynamics/coupled.py, the split's matrix path).

* :class:`LinearCouplings`: q = E y + c satisfies R q = s; the errors name the couplings;
* :class:`CoupledTreeTorques` on hypothesis trees with random mimics, locks and tendon-like
  couplings and random moment matrices (gears, tendon rows, redundant actuators): ∂u/∂z
  and Σλ∂²u/∂z² against central differences, Eᵀ Aᵀ u = Eᵀ τ, uniqueness (exact) and the
  weighted minimum norm (redundant) against a least-norm solve;
* against MuJoCo: a gripper-like arm with a joint equality (mimic), a tendon equality, a
  fixed-tendon actuator and geared motors; the forces satisfy MuJoCo's equations of
  motion with its equality constraint forces, and MuJoCo's own efc_pos / actuator_moment
  confirm the hand-built couplings and moments;
* the closed-chain stage with a moment matrix: equal to the index path for the index
  selection (bundled closed_chain, rower), central differences with gears and tendons.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from test_closed_chain_derivatives import _bundled, _check_stage, _near_ref

from lienewton import models
from lienewton.dynamics import fast
from lienewton.dynamics.build import build
from lienewton.dynamics.closed_chain import ClosedChainTorques
from lienewton.dynamics.coupled import CoupledTreeTorques, LinearCouplings
from lienewton.dynamics.objective import TreeTorques
from lienewton.models.chains import chain_xml
from lienewton.models.errors import ProblemError
from lienewton.models.model import Coupling
from lienewton.models.problem import load_problem
from randmodels import assert_rel, tree_spec

# -- random couplings and moment matrices ---------------------------------------------


def _unit(n, j):
    e = np.zeros(n)
    e[j] = 1.0
    return e


def _random_couplings(model, rng, kinds):
    """One coupling per kind, each with its own follower joint; leaders are never
    followers, so R_w is well conditioned (a diagonal with entries ≥ 0.5 in magnitude)."""
    n, names = model.n, model.joint_names
    perm = rng.permutation(n)
    followers, free = perm[: len(kinds)], perm[len(kinds) :]
    out = []
    for j1, kind in zip(followers, kinds, strict=True):
        poly = np.zeros(5)
        if kind == "mimic":  # q_j1 − q0_j1 = c0 + c1 (q_j2 − q0_j2)
            j2 = int(rng.choice(free))
            poly[:2] = rng.uniform(-0.5, 0.5), rng.choice([-1, 1]) * rng.uniform(0.3, 2)
            out.append(Coupling(
                f"mimic_{names[j1]}", "joint", _unit(n, j1), model.qpos0[j1], _unit(n, j2),
                model.qpos0[j2], poly, names[j1], names[j2],
            ))  # fmt: skip
        elif kind == "hold":
            out.append(Coupling(names[j1], "hold", _unit(n, j1), rng.uniform(-1, 1),
                                np.zeros(n), 0.0, poly, names[j1]))  # fmt: skip
        else:  # tendon-like: a over the follower and some free joints, b over free ones
            a = np.zeros(n)
            a[j1] = rng.choice([-1, 1]) * rng.uniform(0.5, 2)
            b = np.zeros(n)
            if free.size:
                pick = rng.choice(free, size=min(free.size, 2), replace=False)
                a[pick] = rng.uniform(-1, 1, pick.size)
                pick = rng.choice(free, size=min(free.size, 2), replace=False)
                b[pick] = rng.uniform(-1, 1, pick.size)
            poly[:2] = rng.uniform(-0.5, 0.5, 2)
            out.append(Coupling(f"tendon_{names[j1]}", "tendon", a, rng.uniform(-1, 1), b,
                                rng.uniform(-1, 1), poly, "t1", "t2"))  # fmt: skip
    return out


def _tendon_row(rng, n, size):
    row = np.zeros(n)
    pick = rng.choice(n, size=min(n, size), replace=False)
    row[pick] = rng.choice([-1, 1], pick.size) * rng.uniform(0.3, 2, pick.size)
    return row


def _random_moments(rng, n, indep, extra, tendon_prob):
    """Geared motors on the independent joints, some replaced by tendon rows, and
    ``extra`` redundant rows (motors or tendons)."""
    rows = []
    for j in indep:
        if rng.uniform() < tendon_prob:
            rows.append(rng.uniform(0.5, 3) * _tendon_row(rng, n, 3))
        else:
            rows.append(rng.choice([-1, 1]) * rng.uniform(0.5, 3) * _unit(n, j))
    for _ in range(extra):
        if rng.uniform() < 0.5:
            rows.append(_tendon_row(rng, n, 3))
        else:
            rows.append(rng.uniform(0.5, 3) * _unit(n, int(rng.integers(n))))
    return np.array(rows).reshape(-1, n)


@st.composite
def coupled_stages(draw):
    """(stage, rng) on a random tree with 1..n−1 random couplings and random moments."""
    spec = draw(tree_spec(min_bodies=2, max_bodies=5, max_joints_per_body=2))
    model = models.load_mjcf(spec.xml())
    n = model.n
    assume(n >= 2)
    r = draw(st.integers(1, min(n - 1, 4)))
    kinds = draw(st.lists(st.sampled_from(["mimic", "hold", "tendon"]), min_size=r,
                          max_size=r))  # fmt: skip
    extra = draw(st.integers(0, 2))
    tendon_prob = draw(st.sampled_from([0.0, 0.5]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    lc = LinearCouplings(model, _random_couplings(model, rng, kinds))
    A = _random_moments(rng, n, lc.independent, extra, tendon_prob)
    sv = np.linalg.svd(A @ lc.E, compute_uv=False)
    assume(sv.min() > 1e-3 * sv.max())  # random tendon rows can leave M ill-conditioned
    w = rng.uniform(0.5, 2, A.shape[0])
    return CoupledTreeTorques(model, lc, A, w, tau_ext=rng.standard_normal(n)), rng


def _samples(stage, rng, T=3):
    d = stage.n_in
    return (rng.uniform(-1, 1, (T, d)), rng.uniform(-2, 2, (T, d)), rng.uniform(-5, 5, (T, d)))


# -- the stage on random trees ----------------------------------------------------------


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(coupled_stages())
def test_coupled_stage_against_central_differences(case):
    stage, rng = case
    _check_stage_fd(stage, *_samples(stage, rng), rng)


def _check_stage_fd(stage, y, yd, ydd, rng, rtol=1e-6):
    """∂u/∂z against central differences of value (h = 1e-6), Σλ∂²u/∂z² against those of
    λᵀ jacobian (h = 1e-5), relative Frobenius error ≤ rtol per sample.

    As test_closed_chain_derivatives._check_stage, except for the Hessian's absolute floor:
    a reduced system of slides, or of one hinge about a fixed axis in zero gravity, has
    Σλ∂²u ≡ 0, where the differences are round-off alone, ≈ ε‖λ‖‖∂u‖/h ≈ 2e-11‖λ‖‖∂u‖;
    the floor 1e-8‖λ‖‖∂u‖ (max norms) sits above that, not a fraction of a zero H.
    """
    d = y.shape[1]
    lam = rng.standard_normal((y.shape[0], stage.n_out))
    u, du = stage.jacobian(y, yd, ydd)
    u2, du2, H = stage.second(y, yd, ydd, lam)
    assert_rel(u, stage.value(y, yd, ydd), 1e-13)
    assert_rel(u2, u, 1e-13)
    assert_rel(du2, du, 1e-13)
    z = np.concatenate([y, yd, ydd], 1)

    def parts(zz):
        return zz[:, :d], zz[:, d : 2 * d], zz[:, 2 * d :]

    dfd, Hfd = np.zeros_like(du), np.zeros_like(H)
    for i in range(3 * d):
        e = np.zeros(3 * d)
        e[i] = 1e-6
        dfd[:, :, i] = (stage.value(*parts(z + e)) - stage.value(*parts(z - e))) / 2e-6
        e[i] = 1e-5
        dJ = stage.jacobian(*parts(z + e))[1] - stage.jacobian(*parts(z - e))[1]
        Hfd[:, :, i] = np.einsum("ta,tak->tk", lam, dJ / 2e-5)
    scale = np.abs(du).max()
    assert_rel(du, dfd, rtol, atol=1e-9 * scale, what="∂u/∂z")
    floor = 1e-8 * max(np.abs(H).max(), np.abs(lam).max() * scale)
    assert_rel(H, Hfd, rtol, atol=floor, what="Σλ∂²u/∂z²")
    assert_rel(H, np.swapaxes(H, 1, 2), 0, atol=0, what="symmetry")


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(coupled_stages())
def test_coupled_forces_balance_and_are_minimal(case):
    """Eᵀ Aᵀ u = Eᵀ τ; exactly actuated u is the unique solution, redundant u the least
    Σ w u² one (a least-norm solve in √w-scaled forces as the reference)."""
    stage, rng = case
    lc, A, w = stage.couplings, stage.moments, stage.weights
    y, yd, ydd = _samples(stage, rng)
    q, qd, qdd = stage.states(y, yd, ydd)
    scale = 1 + np.abs(stage.E).max() * np.abs(y).max() + np.abs(lc.c).max()
    assert_rel(lc.residual(q), np.zeros((3, len(lc.couplings))), 0, atol=1e-13 * scale)
    assert_rel(qd @ lc.R.T, np.zeros((3, len(lc.couplings))), 0, atol=1e-12 * scale)
    assert_rel(qdd @ lc.R.T, np.zeros((3, len(lc.couplings))), 0, atol=1e-11 * scale)
    assert_rel(q[:, lc.independent], y, 0, atol=0)
    tau = fast.inverse_dynamics(stage.model, q, qd, qdd, stage.tau_ext)
    u = stage.value(y, yd, ydd)
    E = stage.E
    assert_rel(u @ A @ E, tau @ E, 1e-10, what="Eᵀ Aᵀ u = Eᵀ τ")
    M = A @ E
    sw = np.sqrt(w)
    for t in range(u.shape[0]):
        # min ‖√w u‖ s.t. Mᵀ u = Eᵀ τ: v = √w u, (M/√w)ᵀ v = Eᵀ τ; the least-norm v
        v = np.linalg.lstsq((M / sw[:, None]).T, E.T @ tau[t], rcond=None)[0]
        assert_rel(u[t], v / sw, 1e-10, batched=False, what="weighted minimum norm")
        if A.shape[0] == stage.n_in:  # unique: another solve of the square system
            assert_rel(u[t], np.linalg.solve(M.T, E.T @ tau[t]), 1e-10, batched=False)
        else:  # no solution of Mᵀu = Eᵀτ has a smaller Σ w u²
            null = np.linalg.svd(M.T)[2][stage.n_in :].T
            other = u[t] + null @ rng.standard_normal(null.shape[1])
            assert w @ other**2 > w @ u[t] ** 2


def test_plain_tree_with_identity_moments_is_tree_torques():
    model = models.load_mjcf(chain_xml(4))
    rng = np.random.default_rng(0)
    ext = rng.standard_normal(model.n)
    a, b = CoupledTreeTorques(model, tau_ext=ext, moments=np.eye(4)), TreeTorques(model, ext)
    z = tuple(rng.uniform(-1, 1, (4, 4)) for _ in range(3))
    lam = rng.standard_normal((4, 4))
    assert a.n_in == a.n_out == a.n_torques == 4
    for x, y in zip(a.second(*z, lam), b.second(*z, lam), strict=True):
        assert_rel(x, y, 1e-14)
    for x, y in zip(a.jacobian(*z), b.jacobian(*z), strict=True):
        assert_rel(x, y, 1e-14)


# -- LinearCouplings: choices and errors ------------------------------------------------


def _chain():
    return models.load_mjcf(chain_xml(4))


def _mimic(model, j1, j2, c0=0.0, c1=1.0, name="mimic", poly=None):
    n = model.n
    p = np.zeros(5) if poly is None else np.asarray(poly, float)
    if poly is None:
        p[:2] = c0, c1
    return Coupling(name, "joint", _unit(n, j1), model.qpos0[j1], _unit(n, j2),
                    model.qpos0[j2], p, model.joint_names[j1], model.joint_names[j2])  # fmt: skip


def _hold(model, j, value):
    n = model.n
    return Coupling(model.joint_names[j], "hold", _unit(n, j), value, np.zeros(n), 0.0,
                    np.zeros(5), model.joint_names[j])  # fmt: skip


def test_followers_and_held_joints_are_dependent():
    model = _chain()
    lc = LinearCouplings(model, [_mimic(model, 1, 3, 0.2, -0.5), _hold(model, 2, 0.3)])
    assert lc.dependent.tolist() == [1, 2] and lc.independent.tolist() == [0, 3]
    assert lc.dof == 2
    y = np.array([[0.4, -0.7]])
    q = lc.joints(y)
    assert_rel(q[0], [0.4, 0.2 - 0.5 * -0.7, 0.3, -0.7], 1e-15, batched=False)
    # an explicit choice: the leader dependent instead
    lc2 = LinearCouplings(model, lc.couplings, independent=[0, 1])
    assert lc2.dependent.tolist() == [2, 3]
    assert_rel(lc2.joints(q[:, [0, 1]]), q, 1e-15)


def test_coupling_errors_name_what_is_wrong():
    model = _chain()
    with pytest.raises(ProblemError, match="'cubic'.*beyond linear"):
        LinearCouplings(model, [_mimic(model, 0, 1, name="cubic", poly=[0, 1, 0, 0.1, 0])])
    with pytest.raises(ProblemError, match="'m2' is redundant with .*'m1'"):
        LinearCouplings(model, [_mimic(model, 1, 0, name="m1"),
                                _mimic(model, 0, 1, name="m2")])  # fmt: skip
    with pytest.raises(ProblemError, match="'m2' is inconsistent with .*'m1'"):
        LinearCouplings(model, [_mimic(model, 1, 0, name="m1"),
                                _mimic(model, 0, 1, 0.3, name="m2")])  # fmt: skip
    with pytest.raises(ProblemError, match=r"dependent joints \['joint1'\] are not determined"):
        LinearCouplings(model, [_hold(model, 1, 0.0)], independent=[1, 2, 3])
    with pytest.raises(ProblemError, match="expected 3 distinct"):
        LinearCouplings(model, [_hold(model, 1, 0.0)], independent=[0, 2])


def test_underactuated_names_the_unreached_joints():
    model = _chain()
    lc = LinearCouplings(model, [_mimic(model, 1, 3, 0.0, 2.0)])
    A = np.stack([_unit(4, 0), _unit(4, 2)])  # nothing drives joints 1 and 3
    with pytest.raises(ProblemError, match=r"joints \['joint2', 'joint4'\].*\[hold\]"):
        CoupledTreeTorques(model, lc, A)
    CoupledTreeTorques(model, lc, np.stack([_unit(4, 0), _unit(4, 2), _unit(4, 1)]))


# -- against MuJoCo ---------------------------------------------------------------------

_ARM = """
<mujoco model="gripper_arm">
  <option gravity="0.3 -0.5 -9.81"><flag contact="disable" limit="disable"/></option>
  <worldbody>
    <body name="upper" pos="0 0 0.1">
      <joint name="shoulder" type="hinge" axis="0 0.3 1" ref="0.2" armature="0.05"
             damping="0.3"/>
      <inertial pos="0.15 0.02 0" mass="1.2" fullinertia="0.01 0.03 0.03 0.001 0 0.002"/>
      <body name="fore" pos="0.3 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0.2" pos="0.01 0 0" stiffness="2"
               springref="0.1"/>
        <inertial pos="0.12 0 0.01" mass="0.8" fullinertia="0.004 0.02 0.02 0 0.001 0"/>
        <body name="hand" pos="0.25 0 0">
          <joint name="wrist" type="hinge" axis="1 0 0.1" armature="0.02"/>
          <inertial pos="0.05 0 0" mass="0.4" diaginertia="0.001 0.002 0.002"/>
          <body name="finger1" pos="0.08 0.02 0">
            <joint name="f1" type="slide" axis="0 1 0" ref="0.01" damping="1"/>
            <inertial pos="0.02 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
          </body>
          <body name="finger2" pos="0.08 -0.02 0">
            <joint name="f2" type="slide" axis="0 1 0" armature="0.01"/>
            <inertial pos="0.02 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  {tendons}
  {equality}
  <actuator>
    <motor name="shoulder" joint="shoulder" gear="3"/>
    <motor name="fingers" joint="f1" gear="0.5"/>
    {actuators}
  </actuator>
</mujoco>
"""
_TENDONS = """<tendon>
    <fixed name="drive"><joint joint="elbow" coef="1"/><joint joint="wrist" coef="0.5"/></fixed>
    <fixed name="ta"><joint joint="wrist" coef="1"/><joint joint="elbow" coef="-0.4"/></fixed>
    <fixed name="tb"><joint joint="shoulder" coef="0.7"/></fixed>
  </tendon>"""
_EQUALITY = """<equality>
    <joint name="mimic" joint1="f2" joint2="f1" polycoef="0.005 -1 0 0 0"/>
    <tendon name="couple" tendon1="ta" tendon2="tb" polycoef="0.05 0.8 0 0 0"/>
  </equality>"""


def _arm(redundant):
    """(the project's Model without tendons/equalities, MuJoCo's full model, couplings,
    moment matrix), the couplings and moments written by hand from the XML above."""
    extra = '<motor name="elbow" joint="elbow" gear="1.5"/>' if redundant else ""
    base = _ARM.format(tendons="", equality="", actuators=extra)
    full = _ARM.format(tendons=_TENDONS, equality=_EQUALITY,
                       actuators='<motor name="drive" tendon="drive" gear="2"/>' + extra)
    model = models.load_mjcf(base)
    n, q0, jx = model.n, model.qpos0, model.joint_index
    f1, f2, sh, el, wr = (jx(j) for j in ("f1", "f2", "shoulder", "elbow", "wrist"))
    ta, tb = -0.4 * _unit(n, el) + _unit(n, wr), 0.7 * _unit(n, sh)
    couplings = [
        Coupling("mimic", "joint", _unit(n, f2), q0[f2], _unit(n, f1), q0[f1],
                 np.array([0.005, -1, 0, 0, 0]), "f2", "f1"),
        Coupling("couple", "tendon", ta, ta @ q0, tb, tb @ q0, np.array([0.05, 0.8, 0, 0, 0]),
                 "ta", "tb"),
    ]  # fmt: skip
    rows = [3 * _unit(n, sh), 0.5 * _unit(n, f1), 2 * (_unit(n, el) + 0.5 * _unit(n, wr))]
    if redundant:
        rows.append(1.5 * _unit(n, el))  # the XML's order: after the tendon actuator
    m = mujoco.MjModel.from_xml_string(full)
    m.opt.jacobian = int(mujoco.mjtJacobian.mjJAC_DENSE)
    return model, m, couplings, np.array(rows)


@pytest.mark.parametrize("redundant", [False, True])
def test_forces_satisfy_mujoco_equations_of_motion_with_equalities(redundant):
    model, m, couplings, A = _arm(redundant)
    assert [m.joint(k).name for k in range(m.njnt)] == list(model.joint_names)
    rng = np.random.default_rng(11)
    ext = rng.standard_normal(model.n)
    w = rng.uniform(0.5, 2, A.shape[0])
    stage = CoupledTreeTorques(model, couplings, A, w, tau_ext=ext)
    dependent = [model.joint_index("f2"), model.joint_index("wrist")]
    assert stage.n_in == 3 and stage.couplings.dependent.tolist() == dependent
    T = 6
    y, yd, ydd = rng.uniform(-1, 1, (T, 3)), rng.uniform(-2, 2, (T, 3)), rng.uniform(-4, 4, (T, 3))
    q, qd, qdd = stage.states(y, yd, ydd)
    u = stage.torques(y, yd, ydd)
    d = mujoco.MjData(m)
    arm = m.dof_armature.copy()
    for t in range(T):
        d.qpos[:], d.qvel[:] = q[t], qd[t]
        mujoco.mj_forward(m, d)
        rows = d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
        assert rows.sum() == 2
        # MuJoCo's own constraint violation: the hand-built couplings are its equalities
        assert np.abs(d.efc_pos[rows]).max() < 1e-14
        J = d.efc_J.reshape(d.nefc, m.nv)[rows]
        B = np.zeros((m.nu, m.nv))
        mujoco.mju_sparse2dense(B, d.actuator_moment, d.moment_rownnz, d.moment_rowadr,
                                d.moment_colind)  # fmt: skip
        assert_rel(B, A, 1e-15, batched=False, what="actuator_moment")
        rne = np.zeros(m.nv)
        d.qacc[:] = qdd[t]
        mujoco.mj_rne(m, d, 1, rne)
        rhs_full = rne + arm * qdd[t] - d.qfrc_passive - ext  # mj_rne leaves armature out
        rhs = rhs_full - B.T @ u[t]
        lam, *_ = np.linalg.lstsq(J.T, rhs, rcond=None)
        resid = np.linalg.norm(J.T @ lam - rhs)
        assert resid <= 1e-10 * max(np.linalg.norm(rhs_full), 1.0), (t, resid)
        K = np.concatenate([B.T, J.T], axis=1)
        if not redundant:  # [Bᵀ Jᵀ] square and invertible: u is the unique solution
            sol = np.linalg.solve(K, rhs_full)
            assert_rel(u[t], sol[: m.nu], 1e-10, batched=False, what="unique u")
        else:  # Ŵu in the range of B·null(J): no force in null((B N)ᵀ) lowers Σ w u²
            N = np.linalg.svd(J)[2][2:].T
            An = B @ N
            Wu = w * u[t]
            assert np.linalg.norm(Wu - An @ np.linalg.pinv(An) @ Wu) <= 1e-10 * np.linalg.norm(
                Wu
            )


# -- the closed-chain stage with a moment matrix -------------------------------------


def _with_moments(stage, A):
    ranges = None
    if stage.ranged.size:
        ranges = (stage.ranged, stage.range_mid - stage.range_half,
                  stage.range_mid + stage.range_half)  # fmt: skip
    return ClosedChainTorques(stage.model, stage.loop, A, stage.weights, stage.tau_ext,
                              threads=stage.threads, ranges=ranges, start=stage.start)  # fmt: skip


@pytest.mark.parametrize("name", ["closed_chain", "rower", "rower_ranges"])
def test_closed_chain_moment_matrix_of_the_index_selection_is_the_index_path(name):
    built = build(load_problem(name))
    obj = built.objective
    st_idx = obj.stage
    A = np.eye(built.model.n)[st_idx.actuated]
    st_mat = _with_moments(st_idx, A)
    rng = np.random.default_rng(12)
    y, yd, ydd = obj.states(obj.x0 + 0.05 * rng.standard_normal(obj.n))
    lam = rng.standard_normal((y.shape[0], st_idx.n_out))
    assert_rel(st_mat.value(y, yd, ydd), st_idx.value(y, yd, ydd), 1e-15)
    for a, b in zip(st_mat.jacobian(y, yd, ydd), st_idx.jacobian(y, yd, ydd), strict=True):
        assert_rel(a, b, 1e-15)
    for a, b in zip(st_mat.second(y, yd, ydd, lam), st_idx.second(y, yd, ydd, lam),
                    strict=True):  # fmt: skip
        assert_rel(a, b, 1e-14)


@pytest.mark.parametrize("redundant", [False, True])
def test_closed_chain_gears_and_tendons_against_central_differences(redundant):
    """The rower (5 DOF) with geared motors and tendon rows: 5 actuators (exact) or 7."""
    model, lc, ext = _bundled("rower")
    rng = np.random.default_rng(13)
    n = model.n
    joints = [a.joint for a in model.actuators]
    if not redundant:
        joints = list(lc.independent)
    A = np.stack([rng.uniform(0.5, 3) * _unit(n, j) for j in joints])
    A[1] = _tendon_row(rng, n, 3) + A[1]  # tendon transmissions over several joints
    A[3] = 2 * _tendon_row(rng, n, 2) + A[3]
    stage = ClosedChainTorques(model, lc, A, rng.uniform(0.5, 2, len(joints)), ext)
    q, yd = _near_ref(lc, 4, rng)
    y, ydd = q[:, lc.independent], rng.uniform(-1, 1, yd.shape)
    _check_stage(stage, y, yd, ydd, rng)
    # the split's balance Mᵀu = Gᵀτ_r with M = A G (D'Alembert, eqs. 26–31)
    qq, qd, qdd, G, _ = stage.states(y, yd, ydd)
    tau = fast.inverse_dynamics(model, qq, qd, qdd, ext)
    u = stage.torques(y, yd, ydd)
    assert_rel(np.einsum("ta,an,tnd->td", u, A, G), np.einsum("tn,tnd->td", tau, G), 1e-10)
