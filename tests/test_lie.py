"""lienewton.dynamics.lie against scipy's matrix exponential and the group identities."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given
from hypothesis import strategies as st

from lienewton.dynamics import lie
from randmodels import assert_rel


def _rng(seed):
    return np.random.default_rng(seed)


def _random_transform(rng, batch=()):
    w = rng.standard_normal(batch + (3,))
    R = np.array([scipy.linalg.expm(lie.skew(x)) for x in w.reshape(-1, 3)]).reshape(batch + (3, 3))
    return lie.transform(R, rng.standard_normal(batch + (3,)))


def _hat(S):
    out = np.zeros(S.shape[:-1] + (4, 4))
    out[..., :3, :3] = lie.skew(S[..., :3])
    out[..., :3, 3] = S[..., 3:]
    return out


@given(st.integers(0, 2**32 - 1), st.booleans())
def test_exp_matches_matrix_exponential(seed, slide):
    """Eqs. 12–14 against scipy.linalg.expm of the 4×4 twist matrix (eq. 11)."""
    rng = _rng(seed)
    w = np.zeros(3) if slide else rng.standard_normal(3)
    if not slide:
        w /= np.linalg.norm(w)
    v = rng.standard_normal(3)
    if not slide:
        v -= (v @ w) * w * rng.integers(0, 2)  # pure rotations and screws with pitch
    S = np.concatenate([w, v])
    theta = rng.uniform(-4, 4, size=5)
    G = lie.exp_se3(S, theta)
    expected = np.array([scipy.linalg.expm(_hat(S) * t) for t in theta])
    assert_rel(G, expected, 1e-12, what="exp")


def test_exp_small_angle_has_no_threshold_branch():
    """Near θ = 0 the closed form stays accurate (no magic small-angle switch)."""
    S = np.array([0.0, 0.0, 1.0, 0.3, -0.2, 0.0])
    for t in (1e-12, 1e-8, 1e-4):
        assert_rel(lie.exp_se3(S, t), scipy.linalg.expm(_hat(S) * t), 1e-14, what="exp")


@given(st.integers(0, 2**32 - 1))
def test_Ad_and_ad_are_the_matrix_conjugation_and_bracket(seed):
    """Eq. 15: Ad_G g = G g G⁻¹; eq. 16: ad_{g1} g2 = g1 g2 − g2 g1."""
    rng = _rng(seed)
    G = _random_transform(rng)
    V1, V2 = rng.standard_normal((2, 6))
    lhs = _hat(lie.Ad(G) @ V1)
    assert_rel(lhs, G @ _hat(V1) @ lie.inv_se3(G), 1e-12, batched=False, what="Ad")
    br = _hat(V1) @ _hat(V2) - _hat(V2) @ _hat(V1)
    assert_rel(_hat(lie.ad(V1) @ V2), br, 1e-12, batched=False, what="ad")
    assert_rel(lie.bracket(V1, V2), lie.ad(V1) @ V2, 1e-14, batched=False, what="bracket")


@given(st.integers(0, 2**32 - 1))
def test_group_identities_and_duals(seed):
    rng = _rng(seed)
    G1, G2 = _random_transform(rng), _random_transform(rng)
    V, F = rng.standard_normal((2, 6))
    assert_rel(lie.Ad(G1 @ G2), lie.Ad(G1) @ lie.Ad(G2), 1e-12, batched=False, what="Ad hom")
    assert_rel(lie.Ad(lie.inv_se3(G1)), np.linalg.inv(lie.Ad(G1)), 1e-12, batched=False)
    # Ad_G ad_V Ad_G⁻¹ = ad_{Ad_G V}
    assert_rel(
        lie.Ad(G1) @ lie.ad(V) @ lie.Ad(lie.inv_se3(G1)), lie.ad(lie.Ad(G1) @ V), 1e-12,
        batched=False,
    )
    # eqs. 17–18: duals are transposes, and pairings are preserved
    assert_rel(lie.coadjoint(V, F), lie.ad(V).T @ F, 1e-14, batched=False, what="ad*")
    assert_rel(lie.Ad_dual(G1), lie.Ad(G1).T, 0, batched=False)
    assert_rel(lie.ad_dual(V), lie.ad(V).T, 0, batched=False)
    Vt = lie.Ad(G1) @ V
    Ft = lie.Ad_dual(lie.inv_se3(G1)) @ F  # a wrench moved the same way
    assert abs(Vt @ Ft - V @ F) <= 1e-12 * (1 + abs(V @ F))


def test_batched_shapes_broadcast():
    rng = _rng(0)
    S = rng.standard_normal((4, 1, 6))
    S[..., :3] /= np.linalg.norm(S[..., :3], axis=-1, keepdims=True)
    theta = rng.standard_normal((4, 3))
    G = lie.exp_se3(S, theta)
    assert G.shape == (4, 3, 4, 4)
    assert_rel(G[2, 1], lie.exp_se3(S[2, 0], theta[2, 1]), 0, batched=False)
    assert lie.Ad(G).shape == (4, 3, 6, 6)
    V = rng.standard_normal((5, 2, 6))
    assert lie.ad(V).shape == (5, 2, 6, 6)
    assert_rel(lie.bracket(V, V[::-1]), np.einsum("...ij,...j->...i", lie.ad(V), V[::-1]), 1e-14)


def test_spatial_inertia_kinetic_energy():
    """Eq. 20: ½VᵀJV is the kinetic energy of a rigid body (rod of points)."""
    rng = _rng(1)
    pts = rng.standard_normal((50, 3))
    mi = rng.uniform(0.1, 1, 50)
    m = mi.sum()
    c = (mi[:, None] * pts).sum(0) / m
    d = pts - c
    Ic = np.einsum("i,ij,ik->jk", mi, d, d)
    Ic = np.trace(Ic) * np.eye(3) - Ic
    J = lie.spatial_inertia(m, c, Ic)
    V = rng.standard_normal(6)
    vel = V[3:] + np.cross(V[:3], pts)  # point velocities from the twist (ω, v)
    assert V @ J @ V / 2 == pytest.approx(0.5 * (mi * (vel**2).sum(1)).sum(), rel=1e-12)
