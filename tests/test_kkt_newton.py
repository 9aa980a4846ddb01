"""Newton's method on the active set's KKT system (solvers/kkt_newton.py), the augmented
Lagrangian's acceleration, by relations and against code we did not write.

* Accelerated and plain (``accelerate=False``) ``newton`` end at the same point: on
  Hypothesis' strictly convex banded QPs (``random_qps`` of tests/test_solvers_al.py) both
  are within a bound derived from tol, ctol and the QP's conditioning of the exact minimiser
  (numpy's solve of the KKT system on the active set, certified by its signs and its
  feasibility), and on HS71 (nonconvex rows) they have the same J.
* The second-order check: on an ellipsoid, where −‖x‖² has minima, saddles and maxima
  among its KKT points, ``second_order_ok`` accepts only the minima, as the reduced Hessian
  Zᵀ∇²L Z (Z from scipy.linalg.null_space) says; on random matrices (Hypothesis) it never
  accepts an indefinite reduced Hessian and accepts a definite one at Debreu's penalty;
  the acceleration started next to a saddle or a maximum converges to it and refuses it;
  full runs from generic starts end where the reduced Hessian is positive semidefinite.
* ``independent_rows`` against numpy's matrix_rank, ``kkt_step`` against numpy's dense
  solve of the KKT matrix (both of its paths).
* Book-keeping of an accelerated run (the torque-limited two-link, HS71; and a callback
  that stops inside the acceleration), the refusal of ``accelerate=True`` for the
  first-order methods, and the two-link's accelerated J and active rows against CasADi +
  IPOPT on the same transcription.
* The warm start: refused without the acceleration, converging at a solution without a
  subproblem, and passed by ``refine`` to ``newton`` on its knot-inserted levels only.
"""

from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse
from ci_require import require
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from test_solvers_al import HS71, assert_kkt, random_qps

from lienewton import solvers
from lienewton.solvers import BandedHessian, SolverError, Status, equality_qp, kkt_newton
from lienewton.solvers.bounds import Box
from lienewton.solvers.constraints import RowSides

ACCELERATED = "Newton's method on the active set's KKT system"
EPS = np.finfo(float).eps


# -- 1. Accelerated and plain runs end at the same point --------------------------------------


def _dense(problem):
    """(H, c, A, lower, upper) of a ``random_qps`` problem ½xᵀHx − cᵀx, lower ≤ Ax ≤ upper."""
    cons = problem.constraints
    return (problem.objective.A.to_dense(), problem.objective.c, cons.A.toarray(),
            np.asarray(cons.lower, dtype=float), np.asarray(cons.upper, dtype=float))  # fmt: skip


def exact_minimiser(problem, lam):
    """The QP's minimiser by numpy: the KKT system with the rows where ``lam`` ≠ 0 (and the
    equalities) held at the side of lam's sign, solved dense; None unless the solution is
    feasible (1e-12) and its multipliers have their sides' signs, which for a strictly
    convex QP makes it the unique minimiser. Returns (x*, λ* (m,), active rows)."""
    H, c, A, lower, upper = _dense(problem)
    eq = lower == upper
    S = np.flatnonzero(eq | (lam != 0))
    bound = np.where(lam[S] > 0, upper[S], lower[S])
    if not np.isfinite(bound).all():
        return None
    n, a = H.shape[0], S.size
    K = np.block([[H, A[S].T], [A[S], np.zeros((a, a))]])
    z = np.linalg.solve(K, np.concatenate([c, bound]))
    x, lam_star = z[:n], np.zeros(lam.size)
    lam_star[S] = z[n:]
    v = A @ x
    scale = 1.0 + np.abs(v).max()
    feasible = np.all(v <= upper + 1e-12 * scale) and np.all(v >= lower - 1e-12 * scale)
    on_up = np.isclose(bound, upper[S])
    signs = np.all(eq[S] | np.where(on_up, lam_star[S] >= 0, lam_star[S] <= 0))
    return (x, lam_star, S) if feasible and signs else None


def distance_bound(problem, result, x_star, lam_star, S, tol, ctol):
    """An upper bound on ‖result.x − x*‖₂ from the result's KKT test (stationarity ≤ tol,
    violation and complementarity ≤ ctol, which assert_kkt checks) and the QP's
    conditioning, in two stages.

    1. A priori (any active sets): with d = x − x*, r = Hx − c + Aᵀλ (‖r‖ ≤ tol),
       dᵀHd = dᵀr − (λ − λ*)ᵀA d, and each row's share of −(λ − λ*)ᵀA d is at most
       ctol·|λ*_i| (x violates λ*'s side by ≤ ctol) plus (λ_i s_i)⁺ (s_i the slack of the
       side of λ_i's sign): μ‖d‖² ≤ tol‖d‖ + E, μ = λ_min(H).
    2. If that bound identifies the active set S (every row off S keeps a slack above ctol,
       so complementarity gives |λ_i| ≤ ctol; every inequality in S keeps |λ_i| above ctol
       by the multipliers' bound (tol + ‖H‖δ + ‖A_S̄‖√|S̄|ctol)/σ_min(A_S), so its slack is
       within ctol): the KKT system on S gives ‖d‖ ≤ ‖K_S⁻¹‖(tol + ‖A_S̄‖√|S̄|ctol + √|S|ctol),
       linear in tol and ctol.
    """
    H, c, A, lower, upper = _dense(problem)
    x, lam = result.x, result.multipliers
    v = A @ x
    slack = np.where(lam > 0, upper - v, np.where(lam < 0, v - lower, 0.0))
    E = ctol * np.abs(lam_star).sum() + np.maximum(lam * slack, 0.0).sum()
    mu = np.linalg.eigvalsh(H)[0]
    delta = (tol + np.sqrt(tol**2 + 4.0 * mu * E)) / (2.0 * mu)
    off = np.setdiff1d(np.arange(lam.size), S)
    v_star = A @ x_star
    slack_off = np.minimum(upper[off] - v_star[off], v_star[off] - lower[off])
    norms = np.linalg.norm(A[off], axis=1)
    if not np.all(slack_off - norms * delta > ctol):
        return delta
    A_off = np.linalg.norm(A[off], 2) if off.size else 0.0
    off_term = A_off * np.sqrt(off.size) * ctol
    if S.size:
        sigma_S = np.linalg.svd(A[S], compute_uv=False)[-1]
        dlam = (tol + np.linalg.norm(H, 2) * delta + off_term) / sigma_S
        ineq = lower[S] != upper[S]
        if not np.all(np.abs(lam_star[S][ineq]) - dlam > ctol):
            return delta
    a = S.size
    K = np.block([[H, A[S].T], [A[S], np.zeros((a, a))]])
    K_inv = np.linalg.norm(np.linalg.inv(K), 2)
    return min(delta, K_inv * (tol + off_term + np.sqrt(a) * ctol))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_qps())
def test_accelerated_and_plain_newton_reach_the_same_minimiser_of_random_qps(problem):
    """Both CONVERGED at KKT points, each within :func:`distance_bound` of the minimiser
    numpy certifies, so within the sum of each other (measured: the bound's median 2.4e-6,
    distances up to half of it)."""
    tol, ctol = 1e-8, 1e-6
    fast = solvers.minimize(problem, "newton", tol=tol, ctol=ctol, accelerate=True)
    plain = solvers.minimize(problem, "newton", tol=tol, ctol=ctol, accelerate=False)
    assert fast.status is Status.CONVERGED, fast.message
    assert plain.status is Status.CONVERGED, plain.message
    assert ACCELERATED not in plain.detail
    event(f"accelerated: {ACCELERATED in fast.detail}")
    _, _, _, lower, upper = _dense(problem)
    for r in (fast, plain):
        assert_kkt(problem, r, tol=tol, ctol=ctol)
        # the sign convention strictly (the bound's derivation uses it): λ > 0 only on a
        # finite upper side, λ < 0 only on a finite lower side
        assert np.all(np.isfinite(upper[r.multipliers > 0]))
        assert np.all(np.isfinite(lower[r.multipliers < 0]))
    exact = exact_minimiser(problem, fast.multipliers) or exact_minimiser(problem,
                                                                          plain.multipliers)
    assert exact is not None, "neither run's multipliers give a certified minimiser"
    x_star, lam_star, S = exact
    bounds = [distance_bound(problem, r, x_star, lam_star, S, tol, ctol) for r in (fast, plain)]
    assert np.linalg.norm(fast.x - x_star) <= bounds[0]
    assert np.linalg.norm(plain.x - x_star) <= bounds[1]
    assert np.linalg.norm(fast.x - plain.x) <= sum(bounds)


def test_accelerated_and_plain_newton_give_hs71_the_same_j():
    """HS71's rows are nonconvex (x0 x1 x2 x3 ≥ 25, ‖x‖² = 40). At the default ctol 1e-6 the
    plain loop ends 5.5e-7 outside, where J is lower by Σλ·violation (3.3e-7, 2e-8
    relative, measured), so both run at ctol 1e-9: then J agrees to 1.2e-11 (measured)."""
    ctol = 1e-9
    fast = solvers.minimize(HS71(), "newton", tol=1e-8, ctol=ctol, accelerate=True)
    plain = solvers.minimize(HS71(), "newton", tol=1e-8, ctol=ctol, accelerate=False)
    assert fast.success and plain.success
    assert ACCELERATED in fast.detail and ACCELERATED not in plain.detail
    for r in (fast, plain):
        assert_kkt(HS71(), r, tol=1e-8, ctol=ctol)
    assert fast.fun == pytest.approx(plain.fun, rel=1e-8)
    assert fast.fun == pytest.approx(HS71.F_STAR, abs=1e-7)  # the known optimum, 8 digits
    np.testing.assert_allclose(fast.x, plain.x, atol=1e-7)
    assert fast.outer_iterations < plain.outer_iterations


# -- 2. The second-order check ----------------------------------------------------------------


class Ellipsoid:
    """min −‖x‖² subject to Σ x_i²/a_i² = 1: a concave objective on a nonconvex equality.
    Its KKT points are ±a_k e_k with λ = a_k²; the reduced Hessian of the Lagrangian there
    is diag(2a_k²/a_i² − 2) over i ≠ k: positive definite at the longest axis (the minima),
    indefinite at a middle one (saddles), negative definite at the shortest (the maxima).
    Dense (bandwidth None), no box."""

    bandwidth = None
    lower = upper = None

    def __init__(self, axes, x0) -> None:
        self.axes = np.asarray(axes, dtype=float)
        self.n = self.axes.size
        self.x0 = np.asarray(x0, dtype=float)
        self.constraints = EllipsoidRow(self.axes)

    def fun(self, x):
        return float(-(x @ x))

    def grad(self, x):
        return self.fun(x), -2.0 * x

    def hess(self, x, gauss_newton=False):
        return (*self.grad(x), -2.0 * np.eye(self.n))


class EllipsoidRow:
    m = 1
    lower = upper = np.array([1.0])

    def __init__(self, axes) -> None:
        self.w = 1.0 / np.asarray(axes, dtype=float) ** 2

    def values(self, x):
        return np.array([self.w @ x**2])

    def jacobian(self, x):
        return self.values(x), scipy.sparse.csr_array((2.0 * self.w * x)[None, :])

    def hessian(self, x, mult):
        return mult[0] * np.diag(2.0 * self.w)

    def label(self, i):
        return "on the ellipsoid"


def reduced_hessian(problem, x, lam, active):
    """Zᵀ(∇²J + Σλ_i∇²c_i)Z, Z an orthonormal basis of the null space of the active rows'
    Jacobian (scipy.linalg.null_space), from the problem's own functions (no box)."""
    cons = problem.constraints
    H = problem.hess(x)[2]
    Hc = cons.hessian(x, lam)
    H = (H.to_dense() if isinstance(H, BandedHessian) else np.asarray(H)) + (
        Hc.to_dense() if isinstance(Hc, BandedHessian) else np.asarray(Hc))  # fmt: skip
    J = cons.jacobian(x)[1].toarray()[active]
    Z = scipy.linalg.null_space(J)
    return Z.T @ H @ Z


@st.composite
def ellipsoids(draw, n=3):
    """Distinct axes (each 1.2 to 2 times the next), in a random order."""
    shortest = draw(st.floats(0.3, 2.0))
    ratios = draw(st.lists(st.floats(1.2, 2.0), min_size=n - 1, max_size=n - 1))
    axes = shortest * np.cumprod([1.0, *ratios])
    order = draw(st.permutations(range(n)))
    return axes[list(order)]


def test_the_ellipsoids_derivatives_match_central_differences():
    problem = Ellipsoid([1.3, 0.6, 2.1], [0.4, -0.3, 0.9])
    x = problem.x0
    assert solvers.check_derivatives(problem, x).passed
    cons, h = problem.constraints, 1e-6
    J_fd = np.column_stack([(cons.values(x + h * e) - cons.values(x - h * e)) / (2 * h)
                            for e in np.eye(3)])  # fmt: skip
    np.testing.assert_allclose(cons.jacobian(x)[1].toarray(), J_fd, rtol=1e-8)
    H_fd = np.column_stack([(cons.jacobian(x + h * e)[1].toarray()[0]
                             - cons.jacobian(x - h * e)[1].toarray()[0]) / (2 * h)
                            for e in np.eye(3)])  # fmt: skip
    np.testing.assert_allclose(cons.hessian(x, [1.0]), H_fd, rtol=1e-6)


@settings(max_examples=25, deadline=None)
@given(ellipsoids(), st.sampled_from([-1.0, 1.0]), st.floats(1e-3, 1e3))
def test_second_order_ok_accepts_only_the_minima_of_the_ellipsoid(axes, sign, rho):
    longest = int(np.argmax(axes))
    for k in range(axes.size):
        x = sign * axes[k] * np.eye(axes.size)[k]
        problem = Ellipsoid(axes, x)
        lam = np.array([axes[k] ** 2])
        cons = problem.constraints
        f, g, c, Jc, H = kkt_newton.lagrangian(problem, cons, x, lam)
        # a KKT point: ∇J + Jcᵀλ = 0 on the ellipsoid
        np.testing.assert_allclose(g + Jc.T @ lam, 0.0, atol=1e-12 * axes.max())
        assert c[0] == pytest.approx(1.0, rel=1e-14)
        eig = np.linalg.eigvalsh(reduced_hessian(problem, x, lam, [True]))
        ok = kkt_newton.second_order_ok(problem, H, Jc, np.array([True]), np.array([rho]),
                                        np.ones(axes.size, dtype=bool))  # fmt: skip
        assert ok is (k == longest)
        assert bool(eig.min() > 0) is (k == longest)  # the reduced Hessian agrees


def _random_symmetric(rng, n, b):
    H = np.zeros((n, n))
    for k in range(b + 1):
        off = rng.normal(size=n - k)
        H[np.arange(k, n), np.arange(n - k)] = off
        H[np.arange(n - k), np.arange(k, n)] = off
    return H


@dataclasses.dataclass(frozen=True)
class Shape:
    """What second_order_ok reads of an objective: its size and half-bandwidth."""

    n: int
    bandwidth: int | None


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 12), st.sampled_from([None, 1, 2]), st.integers(0, 2**32 - 1))
def test_second_order_ok_is_the_reduced_hessians_test(n, b, seed):
    """True implies Zᵀ H_FF Z ≻ 0 (zᵀ(H + JᵀDJ)z = zᵀHz on the null space Z of the rows on
    the free variables F), so an indefinite reduced Hessian is always refused; and a
    definite one is accepted, at the latest once ρ σ_min(J_F)² exceeds ‖H‖ + ‖H‖²/λ_min(ZᵀHZ)
    (Debreu's lemma through the Schur complement in the basis (Y, Z)), which the ρ given
    reaches at 100ρ. Dense (b None) and banded objectives, random rows (all held, as
    independent rows: the check's contract) and free variables."""
    rng = np.random.default_rng(seed)
    width = n - 1 if b is None else min(b, n - 1)
    H = _random_symmetric(rng, n, width)
    H += np.diag(rng.uniform(-1.0, 3.0, n))
    free = rng.uniform(size=n) < 0.8
    F = np.flatnonzero(free)
    m = int(rng.integers(0, max(F.size, 1)))  # fewer rows than free variables: a null space
    Jd = np.zeros((m, n))
    for i in range(m):
        start = int(rng.integers(0, n - width))
        Jd[i, start:start + width + 1] = rng.normal(size=width + 1)
    JF = Jd[:, F]
    assume(F.size > m)
    if m:
        sigma = np.linalg.svd(JF, compute_uv=False)
        assume(sigma[-1] > 1e-3 * sigma[0])  # LICQ, not to rounding
        Z = scipy.linalg.null_space(JF)
    else:
        sigma, Z = np.array([np.inf]), np.eye(F.size)
    HF = H[np.ix_(F, F)]
    lam_min = np.linalg.eigvalsh(Z.T @ HF @ Z).min()
    norm_H = np.linalg.norm(HF, 2)
    assume(abs(lam_min) > 1e-4 * norm_H)  # definite or indefinite beyond rounding
    if lam_min > 0:
        rho = 1.01 * (norm_H + norm_H**2 / lam_min) / sigma[-1] ** 2 / 100.0
    else:
        rho = float(10.0 ** rng.uniform(-2, 6))
    H_arg = H if b is None else BandedHessian.from_dense(H, width)
    ok = kkt_newton.second_order_ok(Shape(n, b if b is None else width), H_arg,
                                    scipy.sparse.csr_array(Jd), np.ones(m, dtype=bool),
                                    np.full(m, rho), free)  # fmt: skip
    assert ok is bool(lam_min > 0)


def _accelerate_from(problem, x, lam, rho=10.0, **options):
    cons = problem.constraints
    sides = RowSides.of(cons)
    box = Box.from_bounds(problem.n, None, None)
    none = np.zeros(cons.m, dtype=bool)
    return kkt_newton.accelerate(problem, cons, sides, box, x, lam, none, none,
                                 np.full(cons.m, rho), tol=1e-8, ctol=1e-6,
                                 **options)  # fmt: skip


@settings(max_examples=25, deadline=None)
@given(ellipsoids(), st.integers(0, 2**32 - 1))
def test_the_acceleration_refuses_the_saddles_and_maxima_it_converges_to(axes, seed):
    """Started 1e-4 away from each KKT point ±a_k e_k (x and λ): at the minimum the SQP
    steps converge to it and the acceleration succeeds; at a saddle or maximum the reduced
    Hessian there is indefinite, so the step's QP has no minimiser (it is unbounded on the
    tangent plane), and the acceleration fails without claiming anything."""
    rng = np.random.default_rng(seed)
    longest = int(np.argmax(axes))
    for k in range(axes.size):
        kkt_x = rng.choice([-1.0, 1.0]) * axes[k] * np.eye(axes.size)[k]
        x = kkt_x + 1e-4 * axes.min() * rng.uniform(-1, 1, axes.size)
        problem = Ellipsoid(axes, x)
        lam = np.array([axes[k] ** 2 * (1 + 1e-4)])
        acc = _accelerate_from(problem, x, lam)
        assert acc.success is (k == longest), acc.note
        if k == longest:  # the KKT test passed (to tol, ctol) at that point
            assert acc.stationarity <= 1e-8 and acc.violation <= 1e-6
            # the KKT test's ctol 1e-6 pins x radially to ~ctol·a/2 ≤ 2e-6·axes.min() (the
            # axes span at most 4x); measured ≤ 2.9e-8·axes.min() over 400 examples, and the
            # start was up to 1e-4·axes.min() away, so this bound also says the steps moved in
            np.testing.assert_allclose(acc.x, kkt_x, rtol=0, atol=1e-5 * axes.min())
        else:
            assert np.linalg.eigvalsh(reduced_hessian(problem, kkt_x, lam, [True])).min() < 0
            assert acc.note in ("the step's quadratic program has no solution",
                                "a KKT point that fails the second-order check"), acc.note


@settings(max_examples=25, deadline=None)
@given(ellipsoids(), st.lists(st.floats(0.05, 1.5), min_size=3, max_size=3),
       st.lists(st.sampled_from([-1.0, 1.0]), min_size=3, max_size=3))  # fmt: skip
def test_newton_converges_only_where_the_reduced_hessian_is_semidefinite(axes, size, signs):
    """From generic starts (no coordinate 0: the coordinate planes are invariant, see the
    next test), inside and outside the ellipsoid, newton (accelerated by default) ends
    CONVERGED, and where the reduced Hessian of the Lagrangian (null_space) is positive
    semidefinite: at a minimum ±a_max e."""
    x0 = np.array(signs) * np.array(size) * axes
    problem = Ellipsoid(axes, x0)
    result = solvers.minimize(problem, "newton", tol=1e-8)
    event(f"accelerated: {ACCELERATED in result.detail}")
    assert result.status is Status.CONVERGED, result.message
    eig = np.linalg.eigvalsh(reduced_hessian(problem, result.x, result.multipliers, [True]))
    # at a KKT point the reduced eigenvalues are 2a_k²/a_i² − 2, ≥ 0.88 or ≤ −0.61 with the
    # drawn axes; the run's point is within tol and ctol of one
    assert eig.min() >= -1e-6
    assert np.abs(result.x).max() == pytest.approx(axes.max(), rel=1e-5)


def test_a_run_held_on_a_symmetry_line_is_not_certified_by_the_acceleration():
    """On the ellipse x² + 4y² = 4 from (0, 2), x = 0 holds at every iterate (∇L_A has no
    x-component there, and the modified Newton step none either), so the run approaches the
    constrained maximum (0, 1). The acceleration, tried there, converges to it and refuses
    it on the second-order check; if the run still ends CONVERGED where the reduced Hessian
    is indefinite (measured: it does, at (0, 1), by the plain loop's first-order test,
    docs/solvers.md "What converged means"), the acceleration is not what certified it."""
    problem = Ellipsoid([2.0, 1.0], [0.0, 2.0])
    out = io.StringIO()
    result = solvers.minimize(problem, "newton", tol=1e-8, output=out)
    tried = [line for line in out.getvalue().splitlines() if "acceleration after outer" in line]
    assert tried and all("a KKT point that fails the second-order check" in t for t in tried)
    eig = np.linalg.eigvalsh(reduced_hessian(problem, result.x, result.multipliers, [True]))
    if result.status is Status.CONVERGED and eig.min() < 0:
        assert ACCELERATED not in result.detail


# -- 3. independent_rows ------------------------------------------------------------------------


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 10), st.integers(1, 14), st.integers(0, 2**32 - 1))
def test_independent_rows_is_a_maximal_independent_subset(n, m, seed):
    """Rows made from r ≤ n independent ones: copies, scaled copies, integer combinations,
    zero rows; a random subset of them, on random free columns. The returned rows are a
    sorted subset, independent (matrix_rank equals their count), and as many as the rank
    of the whole subset (so it is maximal)."""
    rng = np.random.default_rng(seed)
    r = int(rng.integers(1, n + 1))
    base = rng.normal(size=(r, n))
    J = np.zeros((m, n))
    for i in range(m):
        kind = rng.integers(0, 4)
        if kind == 0:
            J[i] = base[rng.integers(0, r)]
        elif kind == 1:
            J[i] = rng.choice([-1e3, -1.0, 1e-3, 2.0]) * base[rng.integers(0, r)]
        elif kind == 2:
            J[i] = rng.integers(-2, 3, size=r) @ base
    rows = np.flatnonzero(rng.uniform(size=m) < 0.8)
    free = rng.uniform(size=n) < 0.8
    def unit(block):
        # rank is invariant to row scaling; the unit rows keep matrix_rank's default
        # tolerance (relative to the largest singular value) away from the scaled copies
        block = block[np.linalg.norm(block, axis=1) > 0]
        return block / np.linalg.norm(block, axis=1)[:, None]

    sub = unit(J[rows][:, free])
    if sub.size:
        s = np.linalg.svd(sub, compute_uv=False)
        # a clear numerical rank: no singular value between rounding and RANK_RTOL's scale
        assume(not np.any((s > 1e-12 * s[0]) & (s < 1e-6 * s[0])))
    out = kkt_newton.independent_rows(scipy.sparse.csr_array(J), rows, free)
    assert np.all(np.diff(out) > 0) and np.isin(out, rows).all()
    assert out.size == (np.linalg.matrix_rank(sub) if sub.size else 0)
    if out.size:
        assert np.linalg.matrix_rank(unit(J[out][:, free])) == out.size


# -- 4. kkt_step ------------------------------------------------------------------------------


def _equality_qp(rng, n, a, b, indefinite):
    """(H (N, N) with half-bandwidth b, q, A (a, N), b_vec): ½xᵀHx + qᵀx with A x = b_vec.
    H is diagonally dominant, or (``indefinite``) has a random-signed diagonal."""
    H = _random_symmetric(rng, n, b)
    np.fill_diagonal(H, 0.0)
    dom = np.abs(H).sum(axis=1) + rng.uniform(0.5, 2.0, n)
    H += np.diag(dom * (rng.choice([-1.0, 1.0], n) if indefinite else 1.0))
    A = np.zeros((a, n))
    for i in range(a):
        start = int(rng.integers(0, n - b))
        A[i, start:start + b + 1] = rng.normal(size=b + 1)
    return H, rng.normal(size=n), A, rng.normal(size=a)


def _check_step(n, a, b, free_fraction, indefinite, banded, seed):
    rng = np.random.default_rng(seed)
    H, q, A, b_vec = _equality_qp(rng, n, a, b, indefinite)
    free = rng.uniform(size=n) < free_fraction
    F, X = np.flatnonzero(free), np.flatnonzero(~free)
    assume(np.linalg.matrix_rank(A[:, F]) == a < F.size)
    x0 = rng.normal(size=n) * 3
    # the reference: the QP in x_F with x held at x0 off F, by numpy on its KKT matrix
    K = np.block([[H[np.ix_(F, F)], A[:, F].T], [A[:, F], np.zeros((a, a))]])
    cond = np.linalg.cond(K)
    assume(cond < 1e8)
    rhs = np.concatenate([-(q[F] + H[np.ix_(F, X)] @ x0[X]), b_vec - A[:, X] @ x0[X]])
    z = np.linalg.solve(K, rhs)
    x_ref = x0.copy()
    x_ref[F] = z[:F.size]
    # one step from x0: g = ∇J(x0), rA = A x0 − b
    H_arg = BandedHessian.from_dense(H, b) if banded else H
    step = equality_qp.kkt_step(H_arg, H @ x0 + q, scipy.sparse.csr_array(A), A @ x0 - b_vec,
                               free)  # fmt: skip
    assert step is not None
    dx, lam = step
    assert np.all(dx[X] == 0.0)
    # both solves are backward stable: forward errors of at most a few cond(K)·ε each
    atol = 10 * K.shape[0] * cond * EPS * (1.0 + np.abs(z).max())
    np.testing.assert_allclose(x0 + dx, x_ref, rtol=0, atol=atol)
    np.testing.assert_allclose(lam, z[F.size:], rtol=0, atol=atol)
    return F.size + a


@settings(max_examples=30, deadline=None)
@given(st.integers(3, 60), st.integers(1, 3), st.booleans(), st.booleans(),
       st.integers(0, 2**32 - 1))  # fmt: skip
def test_kkt_step_reaches_the_equality_qps_solution_dense(n, b, indefinite, banded, seed):
    """Newton's method on the KKT system of a QP is exact in one step, from any point, on
    the free variables (the others held), for a convex or an indefinite H; the dense path
    (N_F + a ≤ DENSE_SIZE), with a dense or a banded H."""
    b = min(b, n - 1)
    a = max(1, n // 4)
    size = _check_step(n, a, b, 0.8, indefinite, banded, seed)
    assert size <= equality_qp.DENSE_SIZE


@settings(max_examples=8, deadline=None)
@given(st.integers(equality_qp.DENSE_SIZE + 20, equality_qp.DENSE_SIZE + 80), st.integers(1, 3),
       st.booleans(), st.integers(0, 2**32 - 1))  # fmt: skip
def test_kkt_step_reaches_the_equality_qps_solution_sparse(n, b, indefinite, seed):
    """The same on the sparse path (SuperLU, N_F + a > DENSE_SIZE), banded H."""
    size = _check_step(n, 12, b, 0.97, indefinite, True, seed)
    assert size > equality_qp.DENSE_SIZE


@pytest.mark.parametrize("n", [20, equality_qp.DENSE_SIZE + 20])
def test_kkt_step_is_none_for_a_singular_system(n):
    """Two copies of one row make the KKT matrix singular, on both paths."""
    rng = np.random.default_rng(0)
    H, q, A, _ = _equality_qp(rng, n, 3, 2, False)
    A[1] = A[0]
    step = equality_qp.kkt_step(BandedHessian.from_dense(H, 2), q, scipy.sparse.csr_array(A),
                               np.array([0.1, 0.1, 0.0]), np.ones(n, dtype=bool))  # fmt: skip
    assert step is None


# -- 5. Book-keeping --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def two_link():
    """The two-link with |u| ≤ 9.7 N·m on both joints (the bench's limits case), its
    accelerated run at the bench's settings, and the records its callback saw."""
    from lienewton.dynamics.build import build
    from lienewton.harness.bench.limits_rows import OURS_CTOL, OURS_TOL, two_link_problem

    built = build(two_link_problem())
    seen = []
    result = solvers.minimize(built.objective, "newton", tol=OURS_TOL, criterion="relative",
                              ctol=OURS_CTOL, callback=lambda rec, x: seen.append((rec, x.copy())))
    return built, result, seen


def _check_history(result, seen):
    history = result.history
    assert len(history) == result.nit + 1
    assert [r.iteration for r in history] == list(range(result.nit + 1))
    assert [r.outer for r in history] == sorted(r.outer for r in history)
    assert {r.outer for r in history} == set(range(1, result.outer_iterations + 1))
    # every record but the final converged one reached the callback, once, in order
    assert [rec for rec, _ in seen] == list(history[:-1])
    for key in ("nfev", "ngev", "nhev", "elapsed"):
        assert np.all(np.diff([getattr(r, key) for r in history]) >= 0), key
    assert history[-1].fun == result.fun
    assert history[-1].violation == result.constraint_violation
    assert history[-1].nhev == result.nhev


def test_an_accelerated_run_keeps_its_history(two_link):
    _, result, seen = two_link
    assert result.status is Status.CONVERGED, result.message
    assert ACCELERATED in result.detail, result.detail
    _check_history(result, seen)
    # the acceleration's steps are the last records, of the last outer iteration
    steps = int(result.detail.rsplit("(", 1)[1].split()[0])
    assert 1 <= steps <= kkt_newton.MAX_ITER
    assert all(r.outer == result.outer_iterations for r in result.history[-steps - 1:])


def test_an_accelerated_hs71_run_keeps_its_history():
    seen = []
    result = solvers.minimize(HS71(), "newton", tol=1e-8,
                              callback=lambda rec, x: seen.append((rec, x.copy())))  # fmt: skip
    assert result.success and ACCELERATED in result.detail
    _check_history(result, seen)


def test_an_accelerated_runs_multipliers_have_their_sides_signs(two_link):
    """≥ 0 on the rows at their upper side, ≤ 0 at their lower side, exactly 0 on the others
    (the acceleration's multipliers live on its active set); and KKT recomputed from the
    objective's own functions."""
    built, result, _ = two_link
    obj = built.objective
    cons = obj.constraints
    c = cons.values(result.x)
    lam = result.multipliers
    on_up, on_lo = c >= cons.upper - 1e-6, c <= cons.lower + 1e-6
    assert on_up.any() or on_lo.any()
    assert np.all(lam[on_up] >= 0) and np.all(lam[on_lo] <= 0)
    assert np.all(lam[~(on_up | on_lo)] == 0)
    assert np.abs(lam).max() > 0
    from lienewton.harness.bench.limits_rows import OURS_CTOL, OURS_TOL

    assert_kkt(obj, result, tol=OURS_TOL * max(1.0, abs(result.fun)), ctol=OURS_CTOL)


def test_a_callback_stop_during_the_acceleration_keeps_the_history_consistent():
    """HS71 converges after outer 2 by 2 accelerated steps (iterations 14 and 15 of 15); a
    callback that asks to stop at iteration 14 asks inside the acceleration: the run stops
    there (CALLBACK_STOP, as the unconstrained methods do, with the KKT measures at that
    step), its history has nit + 1 records numbered 0..nit ending at the stop, and the
    callback saw all of them, in order. (At bb809b9 the run ended CONVERGED with nit 15 and
    15 records: the records after the stop were left out but counted.)"""
    full = solvers.minimize(HS71(), "newton", tol=1e-8)
    assert ACCELERATED in full.detail
    first = full.nit - int(full.detail.rsplit("(", 1)[1].split()[0]) + 1
    calls = []

    def stop(rec, x):
        calls.append(rec)
        return rec.iteration == first

    result = solvers.minimize(HS71(), "newton", tol=1e-8, callback=stop)
    assert result.status is Status.CALLBACK_STOP and result.nit == first
    assert len(result.history) == result.nit + 1
    assert [r.iteration for r in result.history] == list(range(result.nit + 1))
    assert calls == list(result.history)
    # the reported measures are those at the step where it stopped
    assert result.fun == pytest.approx(result.history[-1].fun, rel=1e-12)
    assert result.grad_norm == pytest.approx(result.history[-1].grad_norm, rel=1e-9)


@pytest.mark.parametrize("method", ["bfgs", "steepest_descent"])
def test_accelerate_is_refused_for_the_first_order_methods(method):
    with pytest.raises(SolverError, match=f"accelerate=True: method '{method}'"):
        solvers.minimize(HS71(), method, tol=1e-6, accelerate=True)
    # off by default for them, and accelerate=False is accepted
    for accelerate in (None, False):
        out = io.StringIO()
        result = solvers.minimize(HS71(), method, tol=1e-4, max_outer=2, output=out,
                                  **({} if accelerate is None else {"accelerate": False}))
        assert "acceleration" not in out.getvalue() and ACCELERATED not in result.detail


# -- 6. Against CasADi + IPOPT ----------------------------------------------------------------


def test_the_accelerated_two_link_meets_casadi_ipopt(two_link):
    """The torque-limited two-link: the accelerated run's J is IPOPT's (CasADi SX, exact
    Hessian, the same transcription and rows, tol 1e-10) to 1e-8 relative, with the same
    rows within 1e-6 of a bound."""
    require("casadi", "casadi")
    from lienewton.harness.bench import casadi_peer
    from lienewton.harness.bench.limits_rows import _same_active

    built, result, _ = two_link
    assert ACCELERATED in result.detail
    peer = casadi_peer.solve(built, tol=1e-10)
    assert peer.success, peer.status
    assert result.fun == pytest.approx(peer.cost, rel=1e-8)
    assert _same_active(built.objective.constraints, result.x, peer.constraint_values) == "yes"


# -- 7. The warm start -----------------------------------------------------------------------


@pytest.mark.parametrize("method", ["bfgs", "steepest_descent"])
def test_warm_start_is_refused_without_the_acceleration(method):
    with pytest.raises(SolverError, match=f"warm_start=True: method '{method}'"):
        solvers.minimize(HS71(), method, tol=1e-6, warm_start=True)
    with pytest.raises(SolverError, match="warm_start=True: method 'newton'"):
        solvers.minimize(HS71(), "newton", tol=1e-6, warm_start=True, accelerate=False)


def test_a_warm_start_at_a_solution_converges_there_without_a_subproblem():
    """From the torque-limited two-link's own solution (ctol 1e-9) with ``warm_start=True``
    the acceleration converges at once: no subproblem (outer_iterations 0), the same J and
    the same multipliers, and the history is the start and its steps."""
    from lienewton.dynamics.build import build
    from lienewton.harness.bench.limits_rows import two_link_problem

    obj = build(two_link_problem()).objective
    ref = solvers.minimize(obj, "newton", tol=1e-8, ctol=1e-9)
    assert ref.success
    seen = []
    warm = solvers.minimize(obj, "newton", x0=ref.x, tol=1e-8, ctol=1e-9, warm_start=True,
                            callback=lambda rec, x: seen.append(rec))  # fmt: skip
    assert warm.success and warm.outer_iterations == 0, warm.message
    assert "from the start" in warm.detail
    assert warm.fun == pytest.approx(ref.fun, rel=1e-10)
    np.testing.assert_allclose(warm.multipliers, ref.multipliers, rtol=1e-5,
                               atol=1e-6 * np.abs(ref.multipliers).max())  # fmt: skip
    assert len(warm.history) == warm.nit + 1 and {r.outer for r in warm.history} == {0}
    assert seen == list(warm.history[:-1])
    # without warm_start the same start goes through the subproblems
    cold = solvers.minimize(obj, "newton", x0=ref.x, tol=1e-8, ctol=1e-9)
    assert cold.success and cold.outer_iterations >= 1


def test_refine_passes_warm_start_to_newton_on_its_inserted_levels(monkeypatch):
    """``refine`` runs level 0 from the problem's guess and its knot-inserted levels of a
    constrained problem with ``warm_start=True`` for ``newton``, and passes nothing to a
    first-order method (which would refuse it) or to IPOPT (whose own ``warm_start``
    option it is not); each refines the torque-limited two-link."""
    from lienewton.dynamics.build import build
    from lienewton.harness.bench.limits_rows import two_link_problem
    from lienewton.harness.refine import refine

    calls = []
    real = solvers.minimize

    def spy(*args, **kwargs):
        calls.append(kwargs.get("warm_start"))
        return real(*args, **kwargs)

    monkeypatch.setattr(solvers, "minimize", spy)
    built = build(two_link_problem(12))
    ref = refine(built, rtol=1e-3, method="newton", tol=1e-6, max_levels=2, ctol=1e-8)
    assert len(ref.levels) == 2 and ref.levels[1].status == "converged"
    assert calls == [None, True]
    for method, tol in (("bfgs", 1e-4), ("ipopt", 1e-6)):
        calls.clear()
        ref_b = refine(built, rtol=1e-3, method=method, tol=tol, max_levels=2)
        assert len(ref_b.levels) == 2 and calls == [None, None], method


def test_an_acceleration_whose_budget_is_spent_before_it_starts_changes_nothing():
    """check_time true before the first evaluation: a failed attempt with no start and no
    evaluation, at the given point (it raised an AssertionError: the README acrobot's
    `report` exited 1 in CI when a start's budget ran out just before an acceleration)."""
    problem = HS71()
    x = np.array([1.0, 5.0, 5.0, 1.0])
    acc = _accelerate_from(problem, x, np.zeros(problem.constraints.m), check_time=lambda: True)
    assert not acc.success and acc.start is None and acc.steps == ()
    assert (acc.evaluations, acc.factorizations) == (0, 0)
    assert np.array_equal(acc.x, x) and acc.note == "time budget spent"


def test_the_budget_running_out_as_an_acceleration_begins_ends_the_run_budget_exhausted(
    two_link, monkeypatch
):
    """The AL run whose clock passes its budget at the moment an acceleration is called ends
    BUDGET_EXHAUSTED, without an exception, at a point of its own history."""
    from lienewton.solvers import augmented_lagrangian as al

    built, _, _ = two_link
    real_accelerate, real_clock = al.kkt_newton, al.time.perf_counter
    late = [0.0]

    def clock():
        return real_clock() + late[0]

    def accelerate(*args, **kwargs):
        late[0] = 1e9  # the budget is spent from here on
        return real_accelerate(*args, **kwargs)

    monkeypatch.setattr(al, "kkt_newton", accelerate)
    monkeypatch.setattr(al.time, "perf_counter", clock)
    from lienewton.harness.bench.limits_rows import OURS_CTOL, OURS_TOL

    r = solvers.minimize(built.objective, "newton", tol=OURS_TOL, criterion="relative",
                         ctol=OURS_CTOL, max_time=1e6)  # fmt: skip
    assert late[0] == 1e9, "no acceleration was tried"
    assert r.status == Status.BUDGET_EXHAUSTED, r.message
    assert np.all(np.isfinite(r.x)) and np.isfinite(r.fun)


def test_a_degenerate_active_set_is_accelerated_by_the_steps_qp():
    """The Crocoddyl ladder's rung (the two-link with |u| ≤ 9.7 N·m at 51 control points
    and 4 nodes per span): the first attempt's 36 active rows are nearly dependent (29 pass
    the rank test; their KKT matrix is singular to rounding), which ended every attempt of
    the active-set step; the step's interior-point QP finds the vertex. Relations: the same
    J as IPOPT on our derivatives, and fewer Hessians than the plain PHR loop."""
    from lienewton.harness.bench import limits_rows, peer_cases

    require("cyipopt-wheels", "cyipopt")
    nodes = peer_cases.LADDER_NODES
    obj9 = limits_rows._ladder_objective(9, nodes)
    obj, x0 = limits_rows._inserted(obj9, obj9.x0, 51, nodes)
    tol = limits_rows.LADDER_TOL
    log = io.StringIO()
    fast = solvers.minimize(obj, "newton", x0=x0, tol=tol, output=log)
    plain = solvers.minimize(obj, "newton", x0=x0, tol=tol, accelerate=False)
    ref = solvers.minimize(obj, "ipopt", x0=x0, tol=1e-8)
    assert fast.success and plain.success and ref.success
    # the first attempt succeeds (the active-set step alone failed twice, at outers 3 and 7)
    attempts = [line for line in log.getvalue().splitlines() if "acceleration after" in line]
    assert len(attempts) == 1 and "KKT after" in attempts[0], attempts
    assert "KKT by Newton's method" in fast.detail
    assert fast.fun == pytest.approx(ref.fun, rel=1e-8)
    assert fast.nhev < plain.nhev
