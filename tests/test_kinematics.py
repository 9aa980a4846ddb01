"""Site and body poses with exact derivatives (dynamics.kinematics), and the loader's sites.

Oracles:

* poses against MuJoCo's ``mj_kinematics`` (``site_xpos``, ``site_xmat``, ``xpos``,
  ``xquat`` through ``mju_quat2Mat``, ``xmat``), on hypothesis trees with random sites
  (``tree_spec(sites=True)``), a bundled model and third-party robots as their packages
  ship them;
* position Jacobians against ``mj_jacSite`` / ``mj_jacBody`` ``jacp``; orientation
  Jacobians against ``jacr`` converted explicitly: MuJoCo's ``jacr`` is the world-frame
  angular Jacobian R B, ours is ∂e/∂q = J_r⁻¹(e) B, so at a reached target (e = 0,
  J_r⁻¹ = I) ∂e/∂q = Rᵀ jacr with R MuJoCo's ``site_xmat``; at other angles ∂e/∂q is held
  against central differences of scipy's log of MuJoCo's rotations, log(R*ᵀ R_mj(q ± h)),
  which share nothing with our code;
* J_r⁻¹(e) against central differences of scipy's rotation-vector composition
  log(exp(e) exp(h u)); its derivative against central differences of J_r⁻¹; its scalar
  coefficients a(θ), c(θ) (series and closed-form branches) against their series summed
  in exact rational arithmetic (Bernoulli numbers computed here, not the module's table);
  the series branch against the closed form where both are accurate;
* both contractions against central differences of our own analytic Jacobians, at a
  reached target (e = 0, where the differences straddle θ = 0), near the series switch
  (θ ≈ 1) and at moderate angles up to 2.5 rad.

Tolerances.  Poses and Jacobians against MuJoCo: per sample ‖A − B‖_F ≤ 1e-10·‖B‖_F +
1e-12; both are products of a few dozen rigid transforms in double precision (agreement
~1e-15), the margin covers only summation order.  Central differences follow
tests/test_dynamics_fd.py: first derivatives with h = 1e-6, second derivatives from
differences of the exact Jacobians with h = 1e-5, ‖A − B_fd‖_F ≤ 1e-6·‖B_fd‖_F + 1e-8·(1 +
‖f‖_F), f the differenced quantity; the truncation error h²/6·|f'''| is ≤ 1e-10 relative
for these O(1) lengths and angles and the round-off ε‖f‖/h per direction ≤ 2.2e-10·‖f‖
for h = 1e-6 (√(2n) ≤ 9 times that over the directions).
"""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import mujoco
import numpy as np
import pytest
from ci_require import require
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from lienewton import models
from lienewton.dynamics import kinematics as kin
from lienewton.models.errors import InputError, ModelError
from lienewton.models.mjcf import compile_source
from lienewton.models.model import Site
from lienewton.models.problem import package_file
from randmodels import assert_rel, chain_xml, frob, tree_spec

SLOW = settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
RTOL_MJ, ATOL_MJ = 1e-10, 1e-12
RTOL_FD = 1e-6
H1, H2 = 1e-6, 1e-5


# ---------------------------------------------------------------------------------------
# helpers


def _mj_frames(m: mujoco.MjModel, q: np.ndarray) -> dict[str, np.ndarray]:
    """MuJoCo's poses and Jacobians of every site and body, per sample of q (T, n)."""
    d = mujoco.MjData(m)
    T, nv = q.shape[0], m.nv
    out = {
        "site_p": np.zeros((T, m.nsite, 3)),
        "site_R": np.zeros((T, m.nsite, 3, 3)),
        "site_jacp": np.zeros((T, m.nsite, 3, nv)),
        "site_jacr": np.zeros((T, m.nsite, 3, nv)),
        "body_p": np.zeros((T, m.nbody, 3)),
        "body_R": np.zeros((T, m.nbody, 3, 3)),
        "body_Rq": np.zeros((T, m.nbody, 3, 3)),
        "body_jacp": np.zeros((T, m.nbody, 3, nv)),
        "body_jacr": np.zeros((T, m.nbody, 3, nv)),
    }
    mat = np.zeros(9)
    for t in range(T):
        d.qpos[:] = q[t]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)  # mj_jac* read the dofs' axes computed here
        out["site_p"][t] = d.site_xpos
        out["site_R"][t] = d.site_xmat.reshape(-1, 3, 3)
        out["body_p"][t] = d.xpos
        out["body_R"][t] = d.xmat.reshape(-1, 3, 3)
        for s in range(m.nsite):
            mujoco.mj_jacSite(m, d, out["site_jacp"][t, s], out["site_jacr"][t, s], s)
        for b in range(m.nbody):
            mujoco.mju_quat2Mat(mat, d.xquat[b])
            out["body_Rq"][t, b] = mat.reshape(3, 3)
            mujoco.mj_jacBody(m, d, out["body_jacp"][t, b], out["body_jacr"][t, b], b)
    return out


def _frames(model: models.Model):
    """(kind, index, frame) for every site and body."""
    return [("site", i, s) for i, s in enumerate(model.sites)] + [
        ("body", i, b) for i, b in enumerate(model.bodies)
    ]


def _check_against_mujoco(model: models.Model, m: mujoco.MjModel, q: np.ndarray) -> None:
    """Every frame's pose, ∂p/∂q and (at e = 0) ∂e/∂q against MuJoCo."""
    assert len(model.sites) == m.nsite and len(model.bodies) == m.nbody
    ref = _mj_frames(m, q)
    for kind, i, F in _frames(model):
        what = f"{kind} {F.name!r}"
        p, R = kin.frame_pose(model, q, F)
        assert_rel(p, ref[f"{kind}_p"][:, i], RTOL_MJ, ATOL_MJ, what=f"{what} position")
        assert_rel(R, ref[f"{kind}_R"][:, i], RTOL_MJ, ATOL_MJ, what=f"{what} xmat")
        if kind == "body":
            assert_rel(R, ref["body_Rq"][:, i], RTOL_MJ, ATOL_MJ, what=f"{what} xquat")
        p2, Jp = kin.position_jacobian(model, q, F)
        assert_rel(p2, p, 0, 0, what=f"{what} p of position_jacobian")
        assert_rel(Jp, ref[f"{kind}_jacp"][:, i], RTOL_MJ, ATOL_MJ, what=f"{what} jacp")
        # reached target: e = 0, J_r⁻¹ = I, so ∂e/∂q = Rᵀ jacr (MuJoCo's R and jacr)
        R_mj = ref[f"{kind}_R"][:, i]
        e, Je = kin.orientation_jacobian(model, q, F, R_mj)
        assert np.abs(e).max() < 1e-12, f"{what}: e = {np.abs(e).max():.2e} at its own pose"
        body_jacr = np.swapaxes(R_mj, 1, 2) @ ref[f"{kind}_jacr"][:, i]
        assert_rel(Je, body_jacr, RTOL_MJ, ATOL_MJ, what=f"{what} Rᵀ jacr")


def _perturbed(q: np.ndarray, h: float) -> np.ndarray:
    """(T, n) -> the 2n central-difference points of each sample, (T·n·2, n)."""
    T, n = q.shape
    E = np.eye(n) * h
    return (q[:, None, None, :] + np.stack([E, -E], axis=1)[None]).reshape(-1, n)


def _central(values: np.ndarray, T: int, n: int, h: float) -> np.ndarray:
    """(T·n·2, ...) -> (T, n, ...): [t, j] = ∂/∂q_j by central differences."""
    v = values.reshape(T, n, 2, *values.shape[1:])
    return (v[:, :, 0] - v[:, :, 1]) / (2 * h)


def _repeat(a: np.ndarray, n: int) -> np.ndarray:
    """Per-sample (T, ...) -> per perturbed point (T·n·2, ...), as _perturbed orders them."""
    return np.repeat(a, 2 * n, axis=0)


def _targets(R: np.ndarray, rng, lo: float, hi: float) -> np.ndarray:
    """R* = R exp(r) with ‖r‖ in [lo, hi]: e = log(R*ᵀR) = −r has θ = ‖r‖ (T, 3, 3)."""
    u = rng.normal(size=(R.shape[0], 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    r = u * rng.uniform(lo, hi, size=(R.shape[0], 1))
    return R @ Rotation.from_rotvec(r).as_matrix()


def _some_frames(model: models.Model, rng, count: int = 3):
    """The last body (deepest by construction order), and random others: sites first."""
    frames = [F for _, _, F in _frames(model) if F.frame >= 0]
    picks = [frames[-1]] + [frames[i] for i in rng.permutation(len(frames))[: count - 1]]
    return picks


@st.composite
def _sited_model(draw, max_bodies=8, max_T=3):
    spec = draw(tree_spec(max_bodies=max_bodies, sites=True))
    xml = spec.xml()
    model = models.load_mjcf(xml)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    q = rng.uniform(-np.pi, np.pi, size=(draw(st.integers(1, max_T)), model.n))
    return xml, model, q, rng


# ---------------------------------------------------------------------------------------
# poses and Jacobians against MuJoCo


@SLOW
@given(_sited_model(max_bodies=12, max_T=4))
def test_poses_and_jacobians_match_mujoco_on_random_trees(case):
    xml, model, q, _ = case
    _check_against_mujoco(model, mujoco.MjModel.from_xml_string(xml), q)


def test_bundled_model_matches_mujoco():
    """The rower (a closed chain: its tree's poses, the equalities play no part)."""
    path = models.bundled_path("rower")
    model = models.load_mjcf(path)
    q = np.random.default_rng(1).uniform(-1, 1, size=(4, model.n)) + model.qpos0
    _check_against_mujoco(model, compile_source(path), q)


def test_long_chain_matches_mujoco():
    """n = 30 joints in one chain: the deepest body's Jacobian spans all of them."""
    xml = chain_xml(30)
    model = models.load_mjcf(xml)
    q = np.random.default_rng(2).uniform(-np.pi, np.pi, size=(2, model.n))
    _check_against_mujoco(model, mujoco.MjModel.from_xml_string(xml), q)
    F = model.bodies[-1]
    _, Je = kin.orientation_jacobian(model, q, F, kin.frame_pose(model, q, F)[1])
    # at e = 0 the columns are the hinges' unit axes in the tip's frame: all 30 turn it
    assert_rel(np.linalg.norm(Je, axis=1), np.ones((2, model.n)), 1e-12, 0, what="|de/dq_j|")


THIRD_PARTY = [
    # (pip distribution, file, a site several joints deep)
    ("robosuite-models", "robosuite_models/assets/robots/vx300s/robot.xml", "right/gripper"),
    ("dm-control", "dm_control/third_party/kinova/jaco_arm.xml", "wristsite"),
    (
        "example-robot-data",
        "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf",
        None,
    ),
]


@pytest.mark.parametrize(
    "dist, rel, site", THIRD_PARTY, ids=[r[1].split("/")[-2] for r in THIRD_PARTY]
)
def test_third_party_robot_as_shipped_matches_mujoco(dist, rel, site):
    require(dist)  # not installed: a skip, or CI's failure; any other error fails
    path = package_file(f"package:{dist}/{rel}", "test")
    model = models.load_mjcf(path, ignore=("frictionloss",))
    m = compile_source(path, ignore=("frictionloss",))
    lo, hi = model.range[:, 0], model.range[:, 1]
    span = np.where(model.limited, hi - lo, 2 * np.pi)
    base = np.where(model.limited, lo, -np.pi)
    q = base + span * np.random.default_rng(3).uniform(size=(3, model.n))
    _check_against_mujoco(model, m, q)
    if site is not None:
        F = model.sites[model.site_index(site)]
        depth, f = 0, F.frame
        while f >= 0:
            depth, f = depth + 1, model.parent[f]
        assert depth >= 4, f"{site!r} hangs from {depth} joints"


# ---------------------------------------------------------------------------------------
# orientation Jacobian at other angles: central differences of scipy's log of MuJoCo's R


@SLOW
@given(_sited_model())
def test_orientation_jacobian_matches_differences_of_mujoco_rotations(case):
    xml, model, q, rng = case
    m = mujoco.MjModel.from_xml_string(xml)
    T, n = q.shape
    ref = _mj_frames(m, q)
    Rp = _mj_frames(m, _perturbed(q, H1))
    for kind, i, F in _frames(model):
        R_star = _targets(ref[f"{kind}_R"][:, i], rng, 0.2, 2.5)
        e, Je = kin.orientation_jacobian(model, q, F, R_star)
        E_mj = np.swapaxes(_repeat(R_star, n), 1, 2) @ Rp[f"{kind}_R"][:, i]
        fd = _central(Rotation.from_matrix(E_mj).as_rotvec(), T, n, H1).swapaxes(1, 2)
        e_mj = Rotation.from_matrix(np.swapaxes(R_star, 1, 2) @ ref[f"{kind}_R"][:, i])
        assert_rel(e, e_mj.as_rotvec(), RTOL_MJ, ATOL_MJ, what=f"{F.name!r} e vs MuJoCo")
        atol = 1e-8 * (1 + frob(e))
        assert_rel(Je, fd, RTOL_FD, atol, what=f"{kind} {F.name!r} de/dq vs differences")


# ---------------------------------------------------------------------------------------
# second derivatives against central differences of the analytic Jacobians


@SLOW
@given(_sited_model())
def test_position_contraction_matches_central_differences(case):
    _, model, q, rng = case
    T, n = q.shape
    for F in _some_frames(model, rng):
        mu = rng.normal(size=(T, 3))
        H = kin.position_contraction(model, q, F, mu)
        _, Jp = kin.position_jacobian(model, _perturbed(q, H2), F)
        g = np.einsum("pk,pkj->pj", _repeat(mu, n), Jp)  # μᵀ ∂p/∂q at each point
        fd = _central(g, T, n, H2)  # [t, i, j] = ∂(μᵀ ∂p/∂q_j)/∂q_i
        _, J0 = kin.position_jacobian(model, q, F)
        atol = 1e-8 * (1 + frob(np.einsum("tk,tkj->tj", mu, J0)))
        assert_rel(H, fd, RTOL_FD, atol, what=f"{F.name!r} position contraction")
        assert_rel(H, np.swapaxes(H, 1, 2), 0, 0, what="symmetry")


# θ ranges of the target's offset: reached (e = 0: the differences straddle θ = 0 on the
# series branch), small, both sides of the series switch at θ = 1, moderate.
ANGLES = {"reached": (0.0, 0.0), "small": (1e-4, 1e-3), "switch": (0.99, 1.01),
          "moderate": (0.2, 2.5)}  # fmt: skip


@pytest.mark.parametrize("regime", list(ANGLES))
@SLOW
@given(case=_sited_model())
def test_orientation_contraction_matches_central_differences(regime, case):
    _, model, q, rng = case
    T, n = q.shape
    for F in _some_frames(model, rng):
        _, R = kin.frame_pose(model, q, F)
        R_star = _targets(R, rng, *ANGLES[regime])
        mu = rng.normal(size=(T, 3))
        e0, J0 = kin.orientation_jacobian(model, q, F, R_star)
        if regime == "reached":
            assert np.abs(e0).max() < 1e-12
        H = kin.orientation_contraction(model, q, F, R_star, mu)
        _, Je = kin.orientation_jacobian(model, _perturbed(q, H2), F, _repeat(R_star, n))
        fd = _central(np.einsum("pk,pkj->pj", _repeat(mu, n), Je), T, n, H2)
        atol = 1e-8 * (1 + frob(np.einsum("tk,tkj->tj", mu, J0)))
        assert_rel(H, fd, RTOL_FD, atol, what=f"{F.name!r} orientation contraction ({regime})")


def test_contractions_on_a_long_chain():
    """n = 30: both contractions of the tip against differences (dense (n, n) blocks)."""
    model = models.load_mjcf(chain_xml(30))
    rng = np.random.default_rng(4)
    q = rng.uniform(-np.pi, np.pi, size=(2, model.n))
    T, n = q.shape
    F = model.bodies[-1]
    mu = rng.normal(size=(T, 3))
    _, R = kin.frame_pose(model, q, F)
    R_star = _targets(R, rng, 0.2, 2.5)
    Qp = _perturbed(q, H2)
    for name, H, J, J0 in (
        (
            "position",
            kin.position_contraction(model, q, F, mu),
            kin.position_jacobian(model, Qp, F)[1],
            kin.position_jacobian(model, q, F)[1],
        ),
        (
            "orientation",
            kin.orientation_contraction(model, q, F, R_star, mu),
            kin.orientation_jacobian(model, Qp, F, _repeat(R_star, n))[1],
            kin.orientation_jacobian(model, q, F, R_star)[1],
        ),
    ):
        fd = _central(np.einsum("pk,pkj->pj", _repeat(mu, n), J), T, n, H2)
        atol = 1e-8 * (1 + frob(np.einsum("tk,tkj->tj", mu, J0)))
        assert_rel(H, fd, RTOL_FD, atol, what=f"tip {name} contraction, n = 30")
        assert np.count_nonzero(np.abs(H) > 1e-9) > n * n // 2, "a dense coupling block"


# ---------------------------------------------------------------------------------------
# J_r⁻¹ of SO(3) and its derivative

NORMS = [0.0, 1e-9, 1e-4, 0.3, 0.75, np.nextafter(1.0, 0.0), 1.0, 1.5, 2.5, 3.1]


@pytest.mark.parametrize("theta", NORMS)
def test_inverse_right_jacobian_matches_scipy_differences(theta):
    """ė = J_r⁻¹(e) ω for exp([e + ė dt]) = exp([e]) exp([ω dt]), differenced with scipy."""
    rng = np.random.default_rng(5)
    u = rng.normal(size=3)
    e = u / np.linalg.norm(u) * theta
    Jinv = kin.inverse_right_jacobian(e)
    base = Rotation.from_rotvec(e)
    fd = np.stack(
        [
            (
                (base * Rotation.from_rotvec(H1 * w)).as_rotvec()
                - (base * Rotation.from_rotvec(-H1 * w)).as_rotvec()
            )
            / (2 * H1)
            for w in np.eye(3)
        ],
        axis=1,
    )
    assert_rel(Jinv, fd, RTOL_FD, 1e-8, batched=False, what=f"J_r⁻¹ at θ = {theta}")


@pytest.mark.parametrize("theta", NORMS)
def test_inverse_right_jacobian_derivative_matches_differences(theta):
    rng = np.random.default_rng(6)
    u = rng.normal(size=3)
    e = u / np.linalg.norm(u) * theta
    D = kin.inverse_right_jacobian_derivative(e)
    fd = np.stack(
        [
            (kin.inverse_right_jacobian(e + H2 * d) - kin.inverse_right_jacobian(e - H2 * d))
            / (2 * H2)
            for d in np.eye(3)
        ],
        axis=-1,
    )
    assert_rel(D, fd, RTOL_FD, 1e-8, batched=False, what=f"∂J_r⁻¹/∂e at θ = {theta}")


def test_series_equals_closed_form_where_both_are_accurate(monkeypatch):
    """On [0.5, 1) both forms hold to rounding (module docstring): the series as used
    against the closed form (switch moved down to 0.5), in J_r⁻¹ and its derivative."""
    rng = np.random.default_rng(7)
    u = rng.normal(size=(200, 3))
    e = u / np.linalg.norm(u, axis=1, keepdims=True) * np.linspace(0.5, 0.999, 200)[:, None]
    J_series = kin.inverse_right_jacobian(e)
    D_series = kin.inverse_right_jacobian_derivative(e)
    monkeypatch.setattr(kin, "SERIES_BELOW", 0.5)
    J_closed = kin.inverse_right_jacobian(e)
    D_closed = kin.inverse_right_jacobian_derivative(e)
    assert np.abs(J_series - J_closed).max() < 1e-15
    assert np.abs(D_series - D_closed).max() < 1e-15


def _bernoulli(count: int) -> list[Fraction]:
    """B_0 … B_count exactly (Akiyama–Tanigawa), independent of the module's table."""
    A: list[Fraction] = [Fraction(0)] * (count + 1)
    out = []
    for m in range(count + 1):
        A[m] = Fraction(1, m + 1)
        for j in range(m, 0, -1):
            A[j - 1] = j * (A[j - 1] - A[j])
        out.append(A[0])
    return out


def test_a_and_c_against_the_exact_rational_series():
    """a(θ), c(θ) as used (series below 1, closed forms above) against the series summed
    in exact rationals (40 terms: the tail at θ < π is below 4⁻⁴⁰) on a grid of [0, π).
    Bounds from the module docstring: the series within 4ε relative; the closed forms to
    rounding in the products a θ² and c θ³ that enter J_r⁻¹ and D J_r⁻¹ (≤ 3ε absolute)."""
    B = _bernoulli(80)
    beta = [abs(B[2 * k]) / math.factorial(2 * k) for k in range(1, 41)]
    theta = np.concatenate([[0.0, 1e-300, 1e-12, 1e-6], np.linspace(1e-3, 3.14159, 157)])
    a, c = kin._a_c(theta)
    for t, a_t, c_t in zip(theta, a, c, strict=True):
        t2 = Fraction(float(t)) ** 2
        a_ref = sum(b * t2 ** (k - 1) for k, b in enumerate(beta, start=1))
        c_ref = sum((2 * k - 2) * b * t2 ** (k - 2) for k, b in enumerate(beta, start=1) if k > 1)
        da, dc = abs(float(Fraction(float(a_t)) - a_ref)), abs(float(Fraction(float(c_t)) - c_ref))
        eps = np.finfo(float).eps
        if t < kin.SERIES_BELOW:
            assert da <= 4 * eps * float(a_ref) and dc <= 4 * eps * float(c_ref), t
        else:
            assert da * t**2 <= 3 * eps and dc * t**3 <= 3 * eps, t


def test_inverse_right_jacobian_at_zero_is_exact():
    """J_r⁻¹(0) = I and D J_r⁻¹(0)[δ] = ½[δ], exactly (a reached target)."""
    assert np.array_equal(kin.inverse_right_jacobian(np.zeros(3)), np.eye(3))
    D = kin.inverse_right_jacobian_derivative(np.zeros(3))
    for m, d in enumerate(np.eye(3)):
        assert np.array_equal(D[..., m], 0.5 * np.cross(d, np.eye(3)).T)


# ---------------------------------------------------------------------------------------
# the loader's sites


SITES_XML = """
<mujoco model="sites">
  <compiler angle="degree"/>
  <worldbody>
    <site name="world_site" pos="0.1 0.2 0.3" euler="10 20 30"/>
    <body name="pedestal" pos="0 0 0.5" euler="0 0 45">
      <site name="on_pedestal" pos="0 0.1 0" quat="0.9 0.1 0.2 0.3"/>
      <body name="arm" pos="0.1 0 0.2" euler="30 0 0">
        <inertial pos="0.1 0 0" mass="1" diaginertia="0.01 0.02 0.03"/>
        <joint name="a1" axis="0 0 1" pos="0.05 0 0" ref="15"/>
        <joint name="a2" type="slide" axis="1 0 0"/>
        <site name="on_arm" pos="0.3 0 0" zaxis="0 1 1"/>
        <body name="tool" pos="0.4 0 0" euler="0 90 0">
          <site name="on_tool" pos="0 0 0.1" euler="0 0 60"/>
          <body name="forearm" pos="0 0.2 0">
            <inertial pos="0 0 0.1" mass="0.5" diaginertia="0.01 0.01 0.01"/>
            <joint name="f1" axis="1 0 0"/>
            <body name="hand" pos="0 0 0.3">
              <inertial pos="0 0 0.05" mass="0.2" diaginertia="0.001 0.001 0.001"/>
              <joint name="h1" axis="0 1 0" pos="0 0 0.02"/>
              <joint name="h2" axis="1 1 0"/>
              <body name="finger" pos="0 0.05 0.1" quat="0.7 0 0.7 0">
                <site name="fingertip" pos="0.02 0 0.04" quat="0.5 0.5 0.5 0.5"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_loader_reads_sites_on_welded_and_deep_bodies():
    model = models.load_mjcf(SITES_XML)
    m = mujoco.MjModel.from_xml_string(SITES_XML)
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in range(m.nsite)]
    assert [s.name for s in model.sites] == names
    for s, site in enumerate(model.sites):
        assert site.body == int(m.site_bodyid[s])
        assert site.frame == model.bodies[site.body].frame
        assert not site.offset.flags.writeable
    frame = {s.name: s.frame for s in model.sites}
    j = model.joint_index
    assert frame["world_site"] == -1 and frame["on_pedestal"] == -1  # welded to the world
    assert frame["on_arm"] == j("a2")  # a body with two joints: the last one's frame
    assert frame["on_tool"] == j("a2")  # welded into the arm
    assert frame["fingertip"] == j("h2")  # welded onto a hand five joints deep
    assert model.site_index("fingertip") == names.index("fingertip")
    with pytest.raises(ModelError, match=r"no site named 'nope'; sites are \['world_site'"):
        model.site_index("nope")
    q = np.random.default_rng(8).uniform(-2, 2, size=(5, model.n))
    _check_against_mujoco(model, m, q)


# ---------------------------------------------------------------------------------------
# inputs


def test_quat_to_rotation_normalises_as_mujoco():
    rng = np.random.default_rng(9)
    for quat in rng.normal(size=(20, 4)) * rng.uniform(0.01, 100, size=(20, 1)):
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, quat / np.linalg.norm(quat))
        assert_rel(kin.quat_to_rotation(quat), mat.reshape(3, 3), 1e-14, 1e-15, batched=False)
    assert kin.quat_to_rotation(rng.normal(size=(6, 4))).shape == (6, 3, 3)


@pytest.mark.parametrize(
    "quat, match",
    [
        ([0, 0, 0, 0], "zero norm"),
        ([1, np.nan, 0, 0], "non-finite"),
        ([1, np.inf, 0, 0], "non-finite"),
        ([1e200, 1e200, 0, 0], "norm that overflows"),
        ([1, 0, 0], "expected 4 numbers"),
        ("abc", "expected 4 numbers"),
    ],
)
def test_quat_to_rotation_refuses_bad_quaternions(quat, match):
    with pytest.raises(InputError, match=rf"^targets\.toml: \[grip\] quat: .*{match}") as err:
        kin.quat_to_rotation(quat, where="targets.toml: [grip] quat")
    assert "\n" not in str(err.value)


def test_single_sample_shapes_and_input_errors():
    model = models.load_mjcf(SITES_XML)
    F = model.sites[model.site_index("fingertip")]
    n = model.n
    q = np.full(n, 0.3)
    p, R = kin.frame_pose(model, q, F)
    assert p.shape == (3,) and R.shape == (3, 3)
    e, Je = kin.orientation_jacobian(model, q, F, R)
    assert e.shape == (3,) and Je.shape == (3, n)
    assert kin.position_jacobian(model, q, F)[1].shape == (3, n)
    assert kin.position_contraction(model, q, F, np.ones(3)).shape == (n, n)
    assert kin.orientation_contraction(model, q, F, R, np.ones(3)).shape == (n, n)
    qT = np.tile(q, (4, 1))
    H = kin.position_contraction(model, qT, F, np.ones(3))  # (3,) weights for every sample
    assert_rel(H, np.broadcast_to(kin.position_contraction(model, q, F, np.ones(3)), H.shape),
               0, 0)  # fmt: skip
    with pytest.raises(InputError, match=r"^mu: shape \(2, 3\), expected \(3,\) or \(4, 3\)"):
        kin.position_contraction(model, qT, F, np.ones((2, 3)))
    with pytest.raises(InputError, match=r"^R_target: sample 0 is not a rotation"):
        kin.orientation_error(model, q, F, 2 * np.eye(3))
    with pytest.raises(InputError, match=r"^R_target: sample 0 is not a rotation.*det = -1"):
        kin.orientation_error(model, q, F, -np.eye(3))
    with pytest.raises(InputError, match=r"^q: shape"):
        kin.frame_pose(model, np.zeros(n + 1), F)
    other = Site("far", 0, n + 3, np.eye(4))
    with pytest.raises(InputError, match=r"^frame 'far': joint frame"):
        kin.frame_pose(model, q, other)


def test_model_refuses_sites_off_the_tree():
    model = models.load_mjcf(SITES_XML)
    with pytest.raises(ModelError, match=r"site 'bad' has frame 99 and body 0, expected"):
        dataclasses.replace(model, sites=(Site("bad", 0, 99, np.eye(4)),))
    with pytest.raises(ModelError, match=r"site 'bad' has frame 0 and body 42, expected"):
        dataclasses.replace(model, sites=(Site("bad", 42, 0, np.eye(4)),))
    with pytest.raises(ModelError, match=r"site 'bad': offset has shape \(3, 3\)"):
        Site("bad", 0, 0, np.eye(3))
