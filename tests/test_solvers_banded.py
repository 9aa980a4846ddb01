"""BandedHessian against dense numpy, and the modified Cholesky of N&W Alg. 3.3."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from lienewton.solvers import BandedHessian, SolverError, modified_cholesky


@st.composite
def banded_matrices(draw, spd: bool = False):
    """A random symmetric banded matrix (diagonally dominant, hence SPD, if ``spd``)."""
    n = draw(st.integers(1, 30))
    b = draw(st.integers(0, min(n - 1, 5)))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    H = rng.standard_normal((n, n))
    H = H + H.T
    H[np.abs(np.subtract.outer(np.arange(n), np.arange(n))) > b] = 0.0
    if spd:
        H += np.diag(np.abs(H).sum(axis=1) + 1.0)
    return H, b, rng


@given(banded_matrices())
def test_dense_round_trip_matvec_diagonal(case):
    H, b, rng = case
    band = BandedHessian.from_dense(H, b)
    assert band.bandwidth == b and band.n == H.shape[0] and band.shape == H.shape
    np.testing.assert_array_equal(band.to_dense(), H)
    v = rng.standard_normal(H.shape[0])
    np.testing.assert_allclose(band.matvec(v), H @ v, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(band @ v, H @ v, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(band.diagonal(), np.diag(H))
    np.testing.assert_array_equal(band.add_identity(2.5).to_dense(), H + 2.5 * np.eye(len(H)))


@given(banded_matrices())
def test_free_block_is_the_dense_principal_submatrix(case):
    H, b, rng = case
    mask = rng.random(H.shape[0]) < 0.6
    block = BandedHessian.from_dense(H, b).free_block(mask)
    assert block.bandwidth <= b
    np.testing.assert_array_equal(block.to_dense(), H[np.ix_(mask, mask)])


@given(banded_matrices(spd=True))
def test_banded_solve_equals_dense_solve(case):
    H, b, rng = case
    rhs = rng.standard_normal(H.shape[0])
    band = BandedHessian.from_dense(H, b)
    np.testing.assert_allclose(band.solve(rhs), np.linalg.solve(H, rhs), rtol=1e-10, atol=1e-12)
    shifted = band.cholesky(0.75).solve(rhs)
    np.testing.assert_allclose(
        shifted, np.linalg.solve(H + 0.75 * np.eye(len(H)), rhs), rtol=1e-10, atol=1e-12
    )


def test_cholesky_rejects_an_indefinite_matrix():
    band = BandedHessian.from_dense(np.array([[1.0, 2.0], [2.0, 1.0]]), 1)
    with pytest.raises(np.linalg.LinAlgError):
        band.cholesky()


def test_bad_shapes_are_rejected():
    with pytest.raises(SolverError):
        BandedHessian(np.zeros(3))
    with pytest.raises(SolverError):
        BandedHessian.from_dense(np.zeros((2, 3)), 1)


def test_modified_cholesky_keeps_a_positive_definite_matrix():
    H = np.array([[4.0, -1.0], [-1.0, 3.0]])
    for A in (H, BandedHessian.from_dense(H, 1)):
        factor, mu, tries = modified_cholesky(A)
        assert mu == 0.0 and tries == 1
        np.testing.assert_allclose(factor.solve(np.ones(2)), np.linalg.solve(H, np.ones(2)))


@given(banded_matrices(), st.sampled_from([0.0, 1e-3, 0.7]))
def test_modified_cholesky_shift_follows_alg_3_3(case, start):
    """μ is the first member of 0 (if min H_ii > 0), μ1 = max(β − min H_ii, start, β),
    max(2μ1, β), ... that makes H + μI positive definite, with β = 1e-8·max|H_ii| (relative,
    issue 13); banded and dense agree, and ``tries`` counts the factorisations."""
    H, b, _ = case
    beta = 1e-8 * np.abs(np.diag(H)).max()
    lam = np.linalg.eigvalsh(H).min()
    _, mu_dense, tries = modified_cholesky(H, 1e-8, mu_start=start)
    _, mu_band, tries_band = modified_cholesky(BandedHessian.from_dense(H, b), 1e-8, mu_start=start)
    assert mu_dense == mu_band and tries == tries_band
    dmin = np.diag(H).min()
    first = max(beta - dmin, start, beta)
    sequence = [0.0, first] if dmin > 0 else [first]
    while len(sequence) < 100:
        sequence.append(max(2 * sequence[-1], beta))
    k = sequence.index(mu_dense)  # exactly a member of the sequence
    assert tries == k + 1
    assert lam + mu_dense > 0  # the factorised matrix is positive definite
    if k > 0:  # and the previous shift was not (to rounding)
        assert lam + sequence[k - 1] <= 1e-10 * max(1.0, np.abs(H).max())


@given(banded_matrices(), st.sampled_from([2.0**-20, 1.0, 2.0**20]))
def test_modified_cholesky_shift_scales_with_the_matrix(case, c):
    """Relative β: scaling H by c scales μ by c and keeps the number of factorisations
    (powers of two, so that the scaling is exact in floating point)."""
    H, b, _ = case
    _, mu, tries = modified_cholesky(BandedHessian.from_dense(H, b))
    _, mu_c, tries_c = modified_cholesky(BandedHessian.from_dense(c * H, b))
    assert tries_c == tries
    assert mu_c == c * mu
