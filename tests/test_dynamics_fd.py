"""Exact derivatives against central finite differences.

x = (q, q̇, q̈) ∈ R^{3n}.  First derivatives of τ are checked against
    (τ(x + h e_j) − τ(x − h e_j)) / 2h,   h = 1e-6;
the second-derivative tensor and the contraction against central
differences of the *exact first derivatives*,
    (J(x + h e_b) − J(x − h e_b)) / 2h,   J = [∂τ/∂q, ∂τ/∂q̇, ∂τ/∂q̈], h = 1e-5.

Tolerance: per sample ‖A − B_fd‖_F ≤ 1e-6·‖B_fd‖_F + atol with
atol = 1e-8·(1 + ‖f‖_F), f the differenced quantity (τ or J).  Rationale:
the truncation error is h²/6·|f'''| (≤ 1e-11 relative here) and the
round-off error is ~ε‖f‖/h per direction, ≤ 2.2e-10·‖f‖ for h = 1e-6 and
times √(3n) ≤ 11 over the directions; atol covers round-off where the exact
derivative is (near) zero, e.g. ∂τ/∂q of a slide joint under zero gravity.
All perturbed states are evaluated in one batched call.

Also: the contraction equals einsum('tk,tkab->tab', λ, tensor) to 1e-10.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lienewton import dynamics, models
from randmodels import assert_rel, chain_xml, frob, model_and_states, random_states

SLOW = settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
TENSOR = SLOW  # tensor tests: smaller models (SMALL), same example count
SMALL = dict(max_bodies=6, max_T=3)

RTOL = 1e-6
H1 = 1e-6  # step for first derivatives of τ
H2 = 1e-5  # step for second derivatives, differencing the exact first derivatives
RTOL_CONTRACT = 1e-10


def _perturbed(q, qd, qdd, h):
    """All 2·3n central-difference states: arrays (T, 3n, 2, n) flattened to (T·3n·2, n)."""
    T, n = q.shape
    x = np.concatenate([q, qd, qdd], axis=1)  # (T, 3n)
    E = np.eye(3 * n) * h  # (3n, 3n)
    X = x[:, None, None, :] + np.stack([E, -E], axis=1)[None]  # (T, 3n, 2, 3n)
    X = X.reshape(-1, 3 * n)
    return X[:, :n], X[:, n : 2 * n], X[:, 2 * n :]


def _central(values, T, n3, h):
    """values (T·3n·2, ...) -> central difference (T, 3n, ...) along the perturbed axis."""
    v = values.reshape(T, n3, 2, *values.shape[1:])
    return (v[:, :, 0] - v[:, :, 1]) / (2 * h)


def _jacobian(derivs):
    """(tau, dq, dqd, dqdd) -> J (T, n, 3n)."""
    return np.concatenate(derivs[1:], axis=2)


def _check_first(model, q, qd, qdd):
    T, n = q.shape
    derivs = dynamics.inverse_dynamics_derivatives(model, q, qd, qdd)
    J = _jacobian(derivs)
    tau_p = dynamics.inverse_dynamics(model, *_perturbed(q, qd, qdd, H1))  # (T·3n·2, n)
    fd = _central(tau_p, T, 3 * n, H1)  # (T, 3n, n): [t, j, k] = ∂τ_k/∂x_j
    fd = fd.swapaxes(1, 2)  # (T, n, 3n)
    atol = 1e-8 * (1 + frob(derivs[0]))
    for name, sl in (
        ("dtau_dq", slice(0, n)),
        ("dtau_dqd", slice(n, 2 * n)),
        ("dtau_dqdd", slice(2 * n, 3 * n)),
    ):
        assert_rel(J[:, :, sl], fd[:, :, sl], RTOL, atol, what=f"{name} vs central differences")


def _fd_tensor(model, q, qd, qdd):
    """Central differences of the exact Jacobian: (T, n, 3n, 3n), [t, k, a, b]."""
    T, n = q.shape
    Jp = _jacobian(dynamics.inverse_dynamics_derivatives(model, *_perturbed(q, qd, qdd, H2)))
    fd = _central(Jp, T, 3 * n, H2)  # (T, 3n_b, n, 3n_a)
    return fd.transpose(0, 2, 3, 1)


@SLOW
@given(model_and_states())
def test_first_derivatives_match_central_differences(case):
    xml, n, (q, qd, qdd) = case
    _check_first(models.load_mjcf(xml), q, qd, qdd)


def test_first_derivatives_chain7():
    model = models.load_mjcf(chain_xml(7))
    _check_first(model, *random_states(np.random.default_rng(7), 7, 5))


@TENSOR
@given(model_and_states(**SMALL))
def test_hessian_matches_central_differences(case):
    xml, n, (q, qd, qdd) = case
    model = models.load_mjcf(xml)
    H = dynamics.inverse_dynamics_hessian(model, q, qd, qdd)
    J = _jacobian(dynamics.inverse_dynamics_derivatives(model, q, qd, qdd))
    assert_rel(
        H,
        _fd_tensor(model, q, qd, qdd),
        RTOL,
        1e-8 * (1 + frob(J)),
        what="hessian vs central differences of the Jacobian",
    )


@TENSOR
@given(model_and_states(**SMALL), st.integers(0, 2**32 - 1))
def test_contraction_matches_central_differences_and_tensor(case, seed):
    xml, n, (q, qd, qdd) = case
    model = models.load_mjcf(xml)
    lam = np.random.default_rng(seed).normal(size=q.shape)
    C = dynamics.inverse_dynamics_contraction(model, q, qd, qdd, lam)
    J = _jacobian(dynamics.inverse_dynamics_derivatives(model, q, qd, qdd))
    fd = np.einsum("tk,tkab->tab", lam, _fd_tensor(model, q, qd, qdd))
    assert_rel(
        C, fd, RTOL, 1e-8 * (1 + frob(lam) * frob(J)), what="contraction vs central differences"
    )
    H = dynamics.inverse_dynamics_hessian(model, q, qd, qdd)
    assert_rel(
        C,
        np.einsum("tk,tkab->tab", lam, H),
        RTOL_CONTRACT,
        1e-12,
        what="contraction vs einsum(lam, hessian)",
    )


def test_hessian_chain7():
    model = models.load_mjcf(chain_xml(7))
    q, qd, qdd = random_states(np.random.default_rng(77), 7, 2)
    H = dynamics.inverse_dynamics_hessian(model, q, qd, qdd)
    J = _jacobian(dynamics.inverse_dynamics_derivatives(model, q, qd, qdd))
    assert_rel(H, _fd_tensor(model, q, qd, qdd), RTOL, 1e-8 * (1 + frob(J)), what="chain7 hessian")
