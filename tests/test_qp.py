"""The SQP step's quadratic program (lienewton.solvers.qp) against what we did not write.

* Random banded QPs (Hypothesis: size, band, rows, equalities, box, seed) against qpOASES
  (CasADi's ``conic``, an active-set method): the same minimiser and objective; then the
  relations a solution must satisfy whoever computed it: KKT stationarity with our
  multipliers, feasibility, each multiplier's sign on its side and complementarity. The
  dense path equals the banded one.
* An indefinite H that is positive definite on the null space of the equalities (the
  swing-ups' Lagrangian Hessian), against the equality KKT system solved by numpy.
* Infeasible and unbounded QPs end ``converged=False``.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse
from ci_require import require
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from lienewton.solvers.banded import BandedHessian
from lienewton.solvers.qp import solve_qp

ca = require("casadi", "casadi")


def banded_qp(rng, n, b, m, me, box, indefinite_shift=None):
    """(H dense, g, A dense, lo, hi, d_lo, d_hi): a feasible QP with band b (rows within
    b + 1 columns), me equalities, two-sided and one-sided rows, and a box if asked."""
    H = np.zeros((n, n))
    for i in range(n):
        for j in range(max(0, i - b), i + 1):
            H[i, j] = H[j, i] = rng.standard_normal()
    w = np.linalg.eigvalsh(H)
    H += (-w.min() + 0.1) * np.eye(n) if indefinite_shift is None else indefinite_shift * np.eye(n)
    A = np.zeros((m, n))
    for i in range(m):
        s = rng.integers(0, n - b)
        A[i, s : s + b + 1] = rng.standard_normal(b + 1)
    feasible = rng.standard_normal(n)
    c = A @ feasible
    lo, hi = c - rng.uniform(0.0, 1.0, m), c + rng.uniform(0.0, 1.0, m)
    lo[rng.uniform(size=m) < 0.2] = -np.inf
    hi[rng.uniform(size=m) < 0.2] = np.inf
    eq = rng.choice(m, me, replace=False)
    lo[eq] = hi[eq] = c[eq]
    g = 5.0 * rng.standard_normal(n)
    d_lo = feasible - rng.uniform(0.1, 2.0, n) if box else None
    d_hi = feasible + rng.uniform(0.1, 2.0, n) if box else None
    return H, g, A, lo, hi, d_lo, d_hi


def with_a_dependent_equality(A, lo, hi):
    """(A, lo, hi) with the first equality row appended again, doubled: a dependent row."""
    i = np.flatnonzero(lo == hi)[0]
    return np.vstack([A, 2.0 * A[i]]), np.r_[lo, 2.0 * lo[i]], np.r_[hi, 2.0 * hi[i]]


def qpoases(H, g, A, lo, hi, d_lo, d_hi):
    n = g.size
    S = ca.conic("S", "qpoases", {"h": ca.DM(H).sparsity(), "a": ca.DM(A).sparsity()},
                 {"printLevel": "none", "verbose": False})  # fmt: skip
    sol = S(h=H, g=g, a=A, lba=lo, uba=hi,
            lbx=np.full(n, -np.inf) if d_lo is None else d_lo,
            ubx=np.full(n, np.inf) if d_hi is None else d_hi)  # fmt: skip
    return np.array(sol["x"]).ravel()


def check_kkt(r, H, g, A, lo, hi, d_lo, d_hi, tol=1e-6):
    """The relations every solution meets: stationarity, feasibility, signs, complementarity
    (relative to the data's size)."""
    n = g.size
    d, lam, w = r.d, r.multipliers, r.box
    scale = 1.0 + np.abs(g).max()
    stat = H @ d + g + A.T @ lam + w
    assert np.abs(stat).max() <= tol * scale, "stationarity"
    Ad = A @ d
    assert (Ad >= lo - tol).all() and (Ad <= hi + tol).all(), "rows"
    d_lo = np.full(n, -np.inf) if d_lo is None else d_lo
    d_hi = np.full(n, np.inf) if d_hi is None else d_hi
    assert (d >= d_lo - tol).all() and (d <= d_hi + tol).all(), "box"
    eq = lo == hi
    # an inequality's multiplier: ≥ 0 only where its upper side is (nearly) active, ≤ 0 lower
    for v, a, l_, h_ in ((lam[~eq], Ad[~eq], lo[~eq], hi[~eq]), (w, d, d_lo, d_hi)):
        assert np.all(np.minimum(np.maximum(v, 0.0), h_ - a) <= tol * scale), "upper sides"
        assert np.all(np.minimum(np.maximum(-v, 0.0), a - l_) <= tol * scale), "lower sides"


@settings(max_examples=40, deadline=None)
@given(st.integers(8, 40), st.integers(1, 5), st.integers(0, 60), st.integers(0, 4),
       st.booleans(), st.integers(0, 2**32 - 1))  # fmt: skip
def test_random_banded_qps_meet_qpoases(n, b, m, me, box, seed):
    b = min(b, n - 2)
    me = min(me, m)
    rng = np.random.default_rng(seed)
    H, g, A, lo, hi, d_lo, d_hi = banded_qp(rng, n, b, m, me, box)
    As = scipy.sparse.csr_array(A)
    r = solve_qp(BandedHessian.from_dense(H, b), g, As, lo, hi, d_lo, d_hi, bandwidth=b)
    assert r.converged, r.note
    check_kkt(r, H, g, A, lo, hi, d_lo, d_hi)
    x = qpoases(H, g, A, lo, hi, d_lo, d_hi)
    f = 0.5 * r.d @ H @ r.d + g @ r.d
    f_ref = 0.5 * x @ H @ x + g @ x
    assert f == pytest.approx(f_ref, rel=1e-7, abs=1e-7)
    np.testing.assert_allclose(r.d, x, rtol=0, atol=1e-4 * (1 + np.abs(x).max()))
    dense = solve_qp(H, g, As, lo, hi, d_lo, d_hi)
    assert dense.converged
    np.testing.assert_allclose(dense.d, r.d, rtol=0, atol=1e-6 * (1 + np.abs(x).max()))


# (n, b, m, me, box, dependent, seed) of banded_qp draws that ended unsolved ("M could not
# be made positive definite") on both paths before qp.WEIGHT_CAP
UNSOLVED_BEFORE_THE_CAP = [
    (24, 3, 75, 23, True, False, 2632829129), (99, 3, 96, 12, False, False, 1933663199),
    (46, 6, 46, 16, False, False, 601774460), (66, 4, 16, 7, True, False, 493871272),
    (36, 5, 34, 20, True, True, 3592334502), (87, 4, 114, 38, False, True, 3267034049),
]


@pytest.mark.parametrize("case", UNSOLVED_BEFORE_THE_CAP)
@pytest.mark.parametrize("most", ["schur", "lu"])
def test_capped_barrier_weights_solve_qps_whose_m_lost_positivity(case, most):
    """Feasible convex QPs (H positive definite) whose active rows' weights z/t grew until
    M's Cholesky failed: with the weights capped they are solved, KKT holding, by the
    complement and by the LU."""
    from lienewton.solvers import qp

    n, b, m, me, box, dependent, seed = case
    H, g, A, lo, hi, d_lo, d_hi = banded_qp(np.random.default_rng(seed), n, b, m, me, box)
    if dependent:
        A, lo, hi = with_a_dependent_equality(A, lo, hi)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(qp, "SCHUR_MAX_EQ", qp.SCHUR_MAX_EQ if most == "schur" else 0)
        r = solve_qp(BandedHessian.from_dense(H, b), g, scipy.sparse.csr_array(A), lo, hi,
                     d_lo, d_hi, bandwidth=b)  # fmt: skip
    assert r.converged, r.note
    check_kkt(r, H, g, A, lo, hi, d_lo, d_hi)


@settings(max_examples=30, deadline=None)
@given(st.integers(8, 40), st.integers(1, 5), st.integers(1, 40), st.integers(1, 12),
       st.booleans(), st.integers(0, 2**32 - 1))  # fmt: skip
@example(29, 1, 29, 8, False, 29)  # without qp.SCHUR_REFINE: 35 iterations, M lost positivity
def test_the_schur_complement_and_the_sparse_lu_give_one_answer(n, b, m, me, dependent, seed):
    """The banded system with equalities by A_E M⁻¹ A_Eᵀ (≤ SCHUR_MAX_EQ rows, its solves
    refined) and by the sparse LU of the whole matrix: the same minimiser, also with an
    equality row repeated (dependent rows, which δ regularises)."""
    from lienewton.solvers import qp

    b = min(b, n - 2)
    me = min(me, m)
    rng = np.random.default_rng(seed)
    H, g, A, lo, hi, d_lo, d_hi = banded_qp(rng, n, b, m, me, False)
    if dependent:
        A, lo, hi = with_a_dependent_equality(A, lo, hi)
    args = (BandedHessian.from_dense(H, b), g, scipy.sparse.csr_array(A), lo, hi)
    answers = []
    for most in (qp.SCHUR_MAX_EQ, 0):
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(qp, "SCHUR_MAX_EQ", most)
            answers.append(solve_qp(*args, bandwidth=b))
    assert all(r.converged for r in answers), [r.note for r in answers]
    check_kkt(answers[0], H, g, A, lo, hi, None, None)
    np.testing.assert_allclose(answers[0].d, answers[1].d, rtol=0,
                               atol=1e-7 * (1 + np.abs(answers[1].d).max()))  # fmt: skip


@settings(max_examples=20, deadline=None)
@given(st.integers(10, 30), st.integers(0, 2**32 - 1))
def test_an_indefinite_hessian_positive_on_the_equalities_null_space(n, seed):
    """H with negative eigenvalues and enough equalities that Zᵀ H Z > 0: the QP's minimiser
    is the equality KKT system's solution (numpy), which the term ρ A_EᵀA_E lets a
    Cholesky of M reach."""
    rng = np.random.default_rng(seed)
    b = 3
    H, g, A, lo, hi, _, _ = banded_qp(rng, n, b, n // 2, n // 2, False, indefinite_shift=0.0)
    A_E = A[lo == hi]
    assume(np.linalg.matrix_rank(A_E) == A_E.shape[0])  # else the multipliers are not unique
    Z = np.linalg.svd(A_E)[2][A_E.shape[0]:].T
    shift = max(0.0, 0.1 - np.linalg.eigvalsh(Z.T @ H @ Z).min())
    H = H + shift * (Z @ Z.T)  # positive on null(A_E), keeps its negative directions
    H = BandedHessian.from_dense(0.5 * (H + H.T), n - 1).to_dense()
    assert np.linalg.eigvalsh(H).min() < 0 or shift == 0.0
    keep = lo == hi  # the equalities alone
    A, lo, hi = A[keep], lo[keep], hi[keep]
    r = solve_qp(H, g, scipy.sparse.csr_array(A), lo, hi)
    assert r.converged, r.note
    k = A.shape[0]
    K = np.block([[H, A.T], [A, np.zeros((k, k))]])
    sol = np.linalg.solve(K, np.r_[-g, lo])
    np.testing.assert_allclose(r.d, sol[:n], rtol=0, atol=1e-7 * (1 + np.abs(sol).max()))
    np.testing.assert_allclose(r.multipliers, sol[n:], rtol=0,
                               atol=1e-6 * (1 + np.abs(sol).max()))  # fmt: skip


def test_an_infeasible_qp_is_not_converged():
    """x₀ ≥ 1 and x₀ ≤ −1 as two rows: no solution, and none is claimed."""
    H = np.eye(2)
    A = scipy.sparse.csr_array(np.array([[1.0, 0.0], [1.0, 0.0]]))
    r = solve_qp(H, np.zeros(2), A, np.array([1.0, -np.inf]), np.array([np.inf, -1.0]))
    assert not r.converged and r.note


def test_an_unbounded_qp_is_not_converged():
    """H = diag(1, −1) with nothing holding x₁: unbounded below."""
    H = np.diag([1.0, -1.0])
    A = scipy.sparse.csr_array(np.array([[1.0, 0.0]]))
    r = solve_qp(H, np.array([0.0, 1.0]), A, np.array([-1.0]), np.array([1.0]))
    assert not r.converged and r.note


@settings(max_examples=25, deadline=None)
@given(st.integers(8, 30), st.integers(1, 4), st.integers(5, 40), st.integers(0, 2**32 - 1))
def test_hold_active_is_exact_on_the_true_set_and_never_wrong_from_none(n, b, m, seed):
    """The active-set method from qpOASES's own active set returns qpOASES's minimiser; from
    no active side at all it returns that minimiser too, or gives up (None): it never
    returns another point."""
    from lienewton.solvers.equality_qp import hold_active

    b = min(b, n - 2)
    rng = np.random.default_rng(seed)
    H, g, A, lo, hi, d_lo, d_hi = banded_qp(rng, n, b, m, 0, True)
    x = qpoases(H, g, A, lo, hi, d_lo, d_hi)
    Ax = A @ x
    ra = np.where(np.abs(Ax - hi) <= 1e-9, 1.0, np.where(np.abs(Ax - lo) <= 1e-9, -1.0, 0.0))
    ba = np.where(np.abs(x - d_hi) <= 1e-9, 1.0, np.where(np.abs(x - d_lo) <= 1e-9, -1.0, 0.0))
    As = scipy.sparse.csr_array(A)
    for guess in ((ra, ba), (np.zeros(m), np.zeros(n))):
        held = hold_active(H, g, As, lo, hi, d_lo, d_hi, np.zeros(n), *guess, 1e-9)
        if held is None:
            assert guess[0] is not ra, "gave up from the true active set"
            continue
        np.testing.assert_allclose(held[0], x, rtol=0, atol=1e-6 * (1 + np.abs(x).max()))
