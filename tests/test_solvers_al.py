"""The augmented-Lagrangian outer loop (solvers/augmented_lagrangian.py) against scipy.

Each problem is solved by steepest_descent, newton and bfgs (the AL with each as its inner
method) and compared with scipy's SLSQP (which we did not write) on the same data: x, J,
the active set, the multipliers and their signs, and the KKT residuals. The three inner
methods must agree with each other. An infeasible problem must end INFEASIBLE at its
smallest violation, a problem whose constraints are inactive must give the unconstrained
answer, and Hypothesis-generated strictly convex banded QPs must end at a KKT point.
"""

from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest
import scipy.sparse
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize as scipy_minimize

from lienewton import solvers
from lienewton.solvers import BandedHessian, SolverError, Status
from lienewton.solvers import augmented_lagrangian as al
from lienewton.solvers.augmented_lagrangian import initial_penalty
from lienewton.solvers.constraints import (
    RowSides,
    banded_gram,
    banded_gram_reference,
    check_jacobian,
)
from lienewton.solvers.problems import BandedQuadratic, LinearConstraints, WithConstraints

INNER = ["steepest_descent", "newton", "bfgs"]
# Steepest descent converges linearly with the condition number of L_A: its inner solves
# get a larger budget (the KKT point is the same, reached more slowly).
MAX_ITER = {"steepest_descent": 100_000, "newton": None, "bfgs": None}
# The stationarity each method can reach on L_A in double precision: a line search must
# measure the decrease of a step, about ‖pg‖²/(2λ_max) for a gradient step, against the
# rounding of f (32ε|f|, solvers/line_search.py). Measured: bfgs stops at 4e-8 … 2e-7 on
# the QPs (its Wolfe search fails below), steepest descent at 1.6e-5 on HS71 (λ_max of
# L_A ≈ 2.5e3, |f| = 17: ‖pg‖ ≈ √(2·32ε·17·2.5e3) ≈ 2e-5) and below 1e-6 on the others.
TOL = {"steepest_descent": 1e-6, "newton": 1e-8, "bfgs": 1e-7}
TOL_HS71 = {**TOL, "steepest_descent": 1e-4}


def run(problem, method, tol=None, **options):
    tol = TOL[method] if tol is None else tol
    return solvers.minimize(problem, method, tol=tol, max_iter=MAX_ITER[method], **options)


# Problems.


class HS71:
    """Hock & Schittkowski problem 71: min x0 x3 (x0 + x1 + x2) + x2 subject to
    x0 x1 x2 x3 ≥ 25, Σ x_i² = 40, 1 ≤ x ≤ 5, from x0 = (1, 5, 5, 1). f* = 17.0140173.
    Dense Hessian (bandwidth None)."""

    n, bandwidth = 4, None
    X_STAR = np.array([1.0, 4.74299963, 3.82114998, 1.37940829])
    F_STAR = 17.0140173

    def __init__(self) -> None:
        self.x0 = np.array([1.0, 5.0, 5.0, 1.0])
        self.lower, self.upper = np.ones(4), np.full(4, 5.0)
        self.constraints = HS71Constraints()

    def fun(self, x):
        return float(x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2])

    def grad(self, x):
        s = x[0] + x[1] + x[2]
        g = np.array([x[3] * (x[0] + s), x[0] * x[3], x[0] * x[3] + 1.0, x[0] * s])
        return self.fun(x), g

    def hess(self, x, gauss_newton=False):
        s = x[0] + x[1] + x[2]
        H = np.array(
            [
                [2 * x[3], x[3], x[3], x[0] + s],
                [x[3], 0.0, 0.0, x[0]],
                [x[3], 0.0, 0.0, x[0]],
                [x[0] + s, x[0], x[0], 0.0],
            ]
        )
        return (*self.grad(x), H)


class HS71Constraints:
    m = 2
    lower = np.array([25.0, 40.0])
    upper = np.array([np.inf, 40.0])

    def values(self, x):
        return np.array([np.prod(x), x @ x])

    def jacobian(self, x):
        p = [np.prod(np.delete(x, i)) for i in range(4)]
        return self.values(x), scipy.sparse.csr_array(np.array([p, 2 * x]))

    def hessian(self, x, mult):
        H = np.zeros((4, 4))
        for i in range(4):
            for j in range(4):
                if i != j:
                    H[i, j] = np.prod(np.delete(x, [i, j]))
        return mult[0] * H + 2.0 * mult[1] * np.eye(4)

    def label(self, i):
        return ("x0 x1 x2 x3 >= 25", "x0² + x1² + x2² + x3² = 40")[i]


def banded_qp(seed: int, n: int = 40, b: int = 2):
    """A strictly convex banded QP ½xᵀAx − cᵀx with linear rows inside the band: rows that
    cut off the unconstrained minimiser from above and from below, loose two-sided rows,
    two equalities, and a few box bounds."""
    rng = np.random.default_rng(seed)
    H = np.zeros((n, n))
    for k in range(1, b + 1):
        off = rng.uniform(-1, 1, n - k)
        H[np.arange(k, n), np.arange(n - k)] = off
        H[np.arange(n - k), np.arange(k, n)] = off
    H += np.diag(np.abs(H).sum(axis=1) + rng.uniform(0.5, 2.0, n))
    c = rng.uniform(-1, 1, n)
    A_band = BandedHessian.from_dense(H, b)
    x_u = np.linalg.solve(H, c)
    rows, lower, upper = [], [], []
    for j, start in enumerate(range(0, n - b, 3)):
        a = np.zeros(n)
        a[start : start + b + 1] = rng.uniform(0.5, 1.5, b + 1) * rng.choice([-1, 1], b + 1)
        v = a @ x_u
        kind = j % 4
        if kind == 0:  # cuts x_u off from above: active upper side
            lo, hi = -np.inf, v - 0.3
        elif kind == 1:  # from below: active lower side
            lo, hi = v + 0.3, np.inf
        elif kind == 2:  # loose two-sided row
            lo, hi = v - 5.0, v + 5.0
        else:  # equality
            lo = hi = v + 0.2
        rows.append(a)
        lower.append(lo)
        upper.append(hi)
    box_lo, box_hi = np.full(n, -np.inf), np.full(n, np.inf)
    box_hi[[5, 17]] = x_u[[5, 17]] - 0.1  # box bounds cutting x_u off too
    box_lo[[11]] = x_u[[11]] + 0.1
    objective = BandedQuadratic(A_band, c, lower=box_lo, upper=box_hi)
    cons = LinearConstraints(np.array(rows), np.array(lower), np.array(upper), bandwidth=b)
    return WithConstraints(objective, cons), H, c


class Chain:
    """A hanging chain of K links of length ℓ between (0, 0) and (1, 0) over a tilted
    floor: min Σ_links ℓ (y_i + y_{i+1})/2 (potential energy) subject to the endpoint
    equalities, |p_{i+1} − p_i| ≤ ℓ (nonlinear, in metres: a link cannot stretch) and
    y_i − 0.2 x_i ≥ −0.3 (the floor). x = (x_0, y_0, x_1, y_1, ...): each link row spans 4
    consecutive variables, so bandwidth 3. Convex (a linear objective, convex rows), so the
    minimiser is unique."""

    def __init__(self, links: int = 20, length: float = 1.4) -> None:
        self.k = links
        self.ell = length / links
        self.n = 2 * (links + 1)
        self.bandwidth = 3
        self.lower = self.upper = None
        t = np.linspace(0.0, 1.0, links + 1)
        self.x0 = np.column_stack([t, np.zeros_like(t)]).ravel()
        w = np.full(links + 1, self.ell)
        w[[0, -1]] = 0.5 * self.ell
        self.g = np.zeros(self.n)
        self.g[1::2] = w
        self.constraints = ChainConstraints(self)

    def fun(self, x):
        return float(self.g @ x)

    def grad(self, x):
        return self.fun(x), self.g.copy()

    def hess(self, x, gauss_newton=False):
        return self.fun(x), self.g.copy(), BandedHessian(np.zeros((4, self.n)))


class ChainConstraints:
    """Rows: 4 endpoint equalities, K link lengths, K − 1 floor rows."""

    def __init__(self, chain: Chain) -> None:
        k, self.n, self.k = chain.k, chain.n, chain.k
        self.m = 4 + k + (k - 1)
        ends = [0.0, 0.0, 1.0, 0.0]
        self.lower = np.concatenate([ends, np.full(k, -np.inf), np.full(k - 1, -0.3)])
        self.upper = np.concatenate([ends, np.full(k, chain.ell), np.full(k - 1, np.inf)])

    def _links(self, x):
        p = x.reshape(-1, 2)
        d = np.diff(p, axis=0)
        return p, d, np.hypot(d[:, 0], d[:, 1])

    def values(self, x):
        p, d, length = self._links(x)
        ends = [p[0, 0], p[0, 1], p[-1, 0], p[-1, 1]]
        floor = p[1:-1, 1] - 0.2 * p[1:-1, 0]
        return np.concatenate([ends, length, floor])

    def jacobian(self, x):
        _, d, length = self._links(x)
        u = d / length[:, None]
        k, n = self.k, self.n
        rows, cols, vals = [0, 1, 2, 3], [0, 1, n - 2, n - 1], [1.0, 1.0, 1.0, 1.0]
        for i in range(k):
            rows += [4 + i] * 4
            cols += [2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3]
            vals += [-u[i, 0], -u[i, 1], u[i, 0], u[i, 1]]
        for i in range(1, k):
            rows += [4 + k + i - 1] * 2
            cols += [2 * i, 2 * i + 1]
            vals += [-0.2, 1.0]
        Jc = scipy.sparse.csr_array((vals, (rows, cols)), shape=(self.m, n))
        return self.values(x), Jc

    def hessian(self, x, mult):
        # |p_{i+1} − p_i| has Hessian [[M, −M], [−M, M]], M = (I − uuᵀ)/|d|, on its 4
        # variables; lower band storage ab[k, j] = H[j + k, j].
        _, d, length = self._links(x)
        u = d / length[:, None]
        ab = np.zeros((4, self.n))
        for i, w in enumerate(mult[4 : 4 + self.k]):
            j = 2 * i
            m00, m11, m01 = (1 - u[i, 0] ** 2, 1 - u[i, 1] ** 2, -u[i, 0] * u[i, 1])
            m00, m11, m01 = w * m00 / length[i], w * m11 / length[i], w * m01 / length[i]
            ab[0, j : j + 4] += [m00, m11, m00, m11]
            ab[1, j : j + 3] += [m01, -m01, m01]
            ab[2, j : j + 2] += [-m00, -m11]
            ab[3, j] += -m01
        return BandedHessian(ab)

    def label(self, i):
        if i < 4:
            return ("x_0 = 0", "y_0 = 0", "x_K = 1", "y_K = 0")[i]
        if i < 4 + self.k:
            return f"link {i - 4} length <= ell"
        return f"point {i - 4 - self.k + 1} above the floor"


def infeasible_problem() -> WithConstraints:
    """c₁ = x0 + x1 ≥ 2 and c₂ = x0 + x1 ≤ 1 on ½‖x − (0.5, 0.25)‖²: no point satisfies
    both; the smallest max-violation is 0.5 (x0 + x1 = 1.5)."""
    A = BandedHessian(np.array([[1.0, 1.0], [0.0, 0.0]]))
    objective = BandedQuadratic(A, np.array([0.5, 0.25]))
    cons = LinearConstraints(np.array([[1.0, 1.0], [1.0, 1.0]]), [2.0, -np.inf], [np.inf, 1.0], 1)
    return WithConstraints(objective, cons)


# scipy's answer on the same data.


def scipy_reference(problem, ftol=1e-15):
    """SLSQP on the same objective, rows and box; multipliers decoded to our convention
    (L = J + λᵀc): scipy's SLSQP stationarity is ∇f = Σ μ_i ∇c̃_i for its constraints c̃,
    equalities first, so an upper side c̃ = u − c gives λ = μ, a lower side c̃ = c − l
    gives λ = −μ and an equality c̃ = c − v gives λ = −μ."""
    cons = problem.constraints
    sides = RowSides.of(cons)
    eq, up, lo = (np.flatnonzero(s) for s in (sides.eq, sides.up, sides.lo))

    def jac(x):
        return cons.jacobian(x)[1].toarray()

    scipy_cons = [
        {"type": "eq", "fun": lambda x: cons.values(x)[eq] - sides.upper[eq],
         "jac": lambda x: jac(x)[eq]},
        {"type": "ineq",
         "fun": lambda x: np.concatenate([sides.upper[up] - cons.values(x)[up],
                                          cons.values(x)[lo] - sides.lower[lo]]),
         "jac": lambda x: np.vstack([-jac(x)[up], jac(x)[lo]])},
    ]  # fmt: skip
    n = problem.n
    lower = np.full(n, -np.inf) if problem.lower is None else problem.lower
    upper = np.full(n, np.inf) if problem.upper is None else problem.upper
    ref = scipy_minimize(
        problem.fun,
        problem.x0,
        jac=lambda x: problem.grad(x)[1],
        method="SLSQP",
        bounds=list(zip(lower, upper, strict=True)),
        constraints=scipy_cons,
        options={"ftol": ftol, "maxiter": 1000},
    )
    assert ref.success, ref.message
    mu = np.asarray(ref.multipliers, dtype=float)
    lam = np.zeros(cons.m)
    lam[eq] = -mu[: eq.size]
    lam[up] += mu[eq.size : eq.size + up.size]
    lam[lo] -= mu[eq.size + up.size :]
    return ref.x, ref.fun, lam


def kkt_residuals(problem, result):
    """(stationarity, violation, complementarity) recomputed from the problem's own
    functions at result.x with result.multipliers, by definition."""
    cons = problem.constraints
    x, lam = result.x, result.multipliers
    c, Jc = cons.jacobian(x)
    g = problem.grad(x)[1] + Jc.T @ lam
    n = problem.n
    lower = np.full(n, -np.inf) if problem.lower is None else problem.lower
    upper = np.full(n, np.inf) if problem.upper is None else problem.upper
    stationarity = np.linalg.norm(x - np.clip(x - g, lower, upper))
    violation = np.maximum(np.maximum(cons.lower - c, c - cons.upper), 0).max()
    sides = RowSides.of(cons)
    comp_up = np.abs(np.minimum(np.maximum(lam, 0), cons.upper - c))[sides.up]
    comp_lo = np.abs(np.minimum(np.maximum(-lam, 0), c - cons.lower))[sides.lo]
    comp = max(comp_up.max(initial=0.0), comp_lo.max(initial=0.0))
    return stationarity, violation, comp


def assert_kkt(problem, result, tol, ctol=1e-6, sign_tol=1e-7):
    """KKT holds at the result: stationarity, feasibility, complementarity, and the signs
    of the multipliers (≥ 0 at an upper bound, ≤ 0 at a lower bound, 0 strictly inside)."""
    stationarity, violation, comp = kkt_residuals(problem, result)
    assert stationarity <= tol * (1 + 1e-9)
    assert violation <= ctol
    assert comp <= ctol
    cons = problem.constraints
    c = cons.values(result.x)
    lam = result.multipliers
    sides = RowSides.of(cons)
    near_up = sides.up & (c >= cons.upper - 1e-5)
    near_lo = sides.lo & (c <= cons.lower + 1e-5)
    inside = ~sides.eq & ~near_up & ~near_lo
    assert np.all(lam[sides.up & ~sides.lo & ~near_up] <= sign_tol)
    assert np.all(lam[near_up] >= -sign_tol)
    assert np.all(lam[near_lo] <= sign_tol)
    assert np.all(np.abs(lam[inside]) <= sign_tol)


# HS71.


@pytest.fixture(scope="module")
def hs71_runs():
    return {m: run(HS71(), m, tol=TOL_HS71[m]) for m in INNER}


def f_tolerance(result, ctol=1e-6):
    """|J − J_ref| allowed: the AL ends up to ctol outside the feasible set, where J is
    lower by about Σ|λ_i|·violation_i (first order); twice that, plus rounding."""
    return 2.0 * np.abs(result.multipliers).sum() * ctol + 1e-10


@pytest.mark.parametrize("method", INNER)
def test_hs71_reaches_the_known_optimum(hs71_runs, method):
    result = hs71_runs[method]
    assert result.status is Status.CONVERGED and result.success, result.message
    # x to about ‖pg‖/λ_min: steepest descent's looser tol (TOL_HS71) gives 6e-5 (measured)
    atol = 1e-4 if method == "steepest_descent" else 1e-7
    assert result.fun == pytest.approx(HS71.F_STAR, abs=1e-6)
    np.testing.assert_allclose(result.x, HS71.X_STAR, atol=atol)
    # SLSQP fails its line search ("positive directional derivative") below ftol 1e-10 here
    x_ref, f_ref, lam_ref = scipy_reference(HS71(), ftol=1e-10)
    np.testing.assert_allclose(result.x, x_ref, atol=atol)
    assert result.fun == pytest.approx(f_ref, abs=f_tolerance(result))
    np.testing.assert_allclose(result.multipliers, lam_ref, atol=1e-5)
    # x0 on its lower bound (the box stays with the inner method), the product on its
    # lower bound (λ ≤ 0), the sphere an equality.
    assert result.active_lower[0] and not result.active_lower[1:].any()
    assert result.multipliers[0] < 0
    assert_kkt(HS71(), result, tol=TOL_HS71[method])
    assert result.constraint_violation <= 1e-6 and result.complementarity <= 1e-6
    assert result.outer_iterations >= 1
    assert result.multiplier_norm == np.abs(result.multipliers).max()


def test_hs71_inner_methods_agree(hs71_runs):
    newton = hs71_runs["newton"]
    for method, atol in (("bfgs", 1e-7), ("steepest_descent", 1e-4)):
        np.testing.assert_allclose(hs71_runs[method].x, newton.x, atol=atol)
        np.testing.assert_allclose(hs71_runs[method].multipliers, newton.multipliers, atol=1e-5)


# Banded QP.


@pytest.fixture(scope="module", params=[0, 1])
def qp_runs(request):
    problem, H, c = banded_qp(request.param)
    return problem, {m: run(problem, m) for m in INNER}


@pytest.mark.parametrize("method", INNER)
def test_banded_qp_against_slsqp(qp_runs, method):
    problem, runs = qp_runs
    result = runs[method]
    assert result.success, result.message
    x_ref, f_ref, lam_ref = scipy_reference(problem)
    np.testing.assert_allclose(result.x, x_ref, atol=1e-5)
    assert result.fun == pytest.approx(f_ref, abs=f_tolerance(result))
    np.testing.assert_allclose(result.multipliers, lam_ref, atol=1e-5)
    cons = problem.constraints
    c_ours, c_ref = cons.values(result.x), cons.values(x_ref)
    sides = RowSides.of(cons)
    # The same active set: rows at their bounds in scipy's answer are in ours.
    for side, bound in ((sides.up, cons.upper), (sides.lo, cons.lower)):
        active_ref = side & (np.abs(c_ref - bound) <= 1e-7)
        active_ours = side & (np.abs(c_ours - bound) <= 1e-6)
        np.testing.assert_array_equal(active_ours, active_ref)
        assert active_ref.any()
    assert np.all(result.multipliers[sides.up & (np.abs(c_ref - cons.upper) <= 1e-7)] > 0)
    assert np.all(result.multipliers[sides.lo & (np.abs(c_ref - cons.lower) <= 1e-7)] < 0)
    assert_kkt(problem, result, tol=TOL[method])


def test_banded_qp_inner_methods_agree(qp_runs):
    _, runs = qp_runs
    for method in ("bfgs", "steepest_descent"):
        np.testing.assert_allclose(runs[method].x, runs["newton"].x, atol=1e-5)
        np.testing.assert_allclose(runs[method].multipliers, runs["newton"].multipliers, atol=1e-5)


# Hanging chain (nonlinear rows, banded).


@pytest.fixture(scope="module")
def chain_runs():
    return {m: run(Chain(), m) for m in INNER}


@pytest.mark.parametrize("method", INNER)
def test_chain_against_slsqp(chain_runs, method):
    problem = Chain()
    result = chain_runs[method]
    assert result.success, result.message
    x_ref, f_ref, lam_ref = scipy_reference(problem)
    np.testing.assert_allclose(result.x, x_ref, atol=1e-5)
    assert result.fun == pytest.approx(f_ref, abs=f_tolerance(result))
    np.testing.assert_allclose(result.multipliers, lam_ref, atol=1e-5)
    cons = problem.constraints
    c = cons.values(result.x)
    floor = slice(4 + problem.k, None)
    on_floor = np.abs(c[floor] - cons.lower[floor]) <= 1e-6
    assert on_floor.any() and not on_floor.all()  # the obstacle is active somewhere
    assert np.all(result.multipliers[floor][on_floor] < 0)  # lower bound: λ ≤ 0
    links = slice(4, 4 + problem.k)
    assert np.all(result.multipliers[links] >= 0)  # upper bounds: λ ≥ 0
    assert (result.multipliers[links] > 0.01).sum() >= problem.k - 2  # taut but on the floor
    assert_kkt(problem, result, tol=TOL[method])


def test_chain_inner_methods_agree(chain_runs):
    for method in ("bfgs", "steepest_descent"):
        np.testing.assert_allclose(chain_runs[method].x, chain_runs["newton"].x, atol=1e-5)
        np.testing.assert_allclose(
            chain_runs[method].multipliers, chain_runs["newton"].multipliers, atol=1e-5
        )


# Infeasible; inactive constraints.


@pytest.mark.parametrize("method", INNER)
def test_infeasible_problem_ends_infeasible_at_the_smallest_violation(method):
    result = run(infeasible_problem(), method)
    assert result.status is Status.INFEASIBLE and not result.success
    # measured: 1.1e-9 relative from 0.5 and 5.7e-10 from 1.5 for all three methods
    assert result.constraint_violation == pytest.approx(0.5, rel=1e-6)
    assert result.x.sum() == pytest.approx(1.5, abs=1e-6)
    smallest = min(r.violation for r in result.history)
    assert result.constraint_violation <= smallest + 1e-12
    assert "linear row" in result.detail and result.worst_constraint.startswith("linear row")
    assert "constraints could not be satisfied" in result.message
    assert "minimising the violation alone" in result.detail
    assert result.outer_iterations <= 6  # measured: 4 for each inner method


@pytest.mark.parametrize("method", INNER)
def test_the_restorations_evaluations_are_in_the_counts(method, monkeypatch):
    """The infeasibility check's run on the violation alone costs evaluations as a
    subproblem does: the totals are larger by exactly its counts (the same run with the
    restoration's counts zeroed is the reference), and the history's last record agrees."""
    real = al.restore
    seen = []

    def recorded(*args, **kwargs):
        seen.append(real(*args, **kwargs))
        return seen[-1]

    def zeroed(*args, **kwargs):
        return dataclasses.replace(real(*args, **kwargs), nfev=0, ngev=0, nhev=0, nfact=0)

    monkeypatch.setattr(al, "restore", recorded)
    counted = run(infeasible_problem(), method)
    monkeypatch.setattr(al, "restore", zeroed)
    reference = run(infeasible_problem(), method)
    # here x^k is already the violation's minimiser: the run on φ stops after its gradient
    assert len(seen) == 1 and seen[0].nfev > 0 and seen[0].ngev + seen[0].nhev > 0
    assert counted.status is reference.status is Status.INFEASIBLE
    np.testing.assert_array_equal(counted.x, reference.x)  # the same iterates
    r = seen[0]
    assert (counted.nit, counted.nfev, counted.ngev, counted.nhev, counted.nfact) == (
        reference.nit, reference.nfev + r.nfev, reference.ngev + r.ngev,
        reference.nhev + r.nhev, reference.nfact + r.nfact)  # fmt: skip
    last = counted.history[-1]
    assert last.nfev <= counted.nfev and last.ngev <= counted.ngev and last.nhev <= counted.nhev


def inactive_problem() -> WithConstraints:
    """The tridiagonal quadratic (N = 20) with 6 two-sided rows 1 away from their values at
    the unconstrained minimiser (inside the band: 2 consecutive variables each)."""
    objective = BandedQuadratic.tridiagonal(20)
    x_u = objective.minimizer()
    rng = np.random.default_rng(3)
    A = np.zeros((6, 20))
    for i, j in enumerate(range(0, 18, 3)):
        A[i, j : j + 2] = rng.normal(size=2)
    v = A @ x_u
    return WithConstraints(objective, LinearConstraints(A, v - 1.0, v + 1.0, bandwidth=1))


@pytest.mark.parametrize("method", INNER)
def test_inactive_constraints_give_the_unconstrained_answer(method):
    problem = inactive_problem()
    objective = problem.objective
    x_u = objective.minimizer()
    result = run(problem, method)
    plain = run(objective, method)
    assert result.success and plain.success
    # λ_min(A) ≥ 2: ‖x − x_u‖ ≤ ‖pg‖/2 ≤ tol/2 for both
    np.testing.assert_allclose(result.x, x_u, atol=TOL[method])
    np.testing.assert_allclose(result.x, plain.x, atol=TOL[method])
    np.testing.assert_array_equal(result.multipliers, np.zeros(6))
    assert result.constraint_violation == 0.0 and result.worst_constraint == ""


# Newton's outer and inner iterations on each problem, measured (identical with OpenBLAS's
# default and Haswell kernels on an AMD EPYC). As for the unconstrained pins in
# test_solvers.py: don't allow them to increase.
# Re-measured with ALGENCAN's scaling and ρ recomputed at x¹ (solvers/augmented_lagrangian.py):
# HS71 takes one more outer iteration (5, was 4) and one Newton step fewer (18, was 19),
# 47 evaluations in all (was 58); the others fewer of both (were (8, 12), (8, 9), (11, 50)).
PINNED_NEWTON = {
    # problem: (outer iterations, inner iterations)
    "hs71": (5, 18),
    "qp0": (7, 11),
    "qp1": (7, 8),
    "chain": (6, 48),
    "infeasible": (4, 5),
    "inactive": (1, 1),
}
PROBLEMS = {
    "hs71": HS71,
    "qp0": lambda: banded_qp(0)[0],
    "qp1": lambda: banded_qp(1)[0],
    "chain": Chain,
    "infeasible": infeasible_problem,
    "inactive": inactive_problem,
}


@pytest.mark.parametrize("name", list(PINNED_NEWTON))
def test_newton_outer_and_inner_iterations_do_not_increase(name):
    result = run(PROBLEMS[name](), "newton")
    outer, inner = PINNED_NEWTON[name]
    assert result.outer_iterations <= outer and result.nit <= inner


# Hypothesis: random strictly convex banded QPs with random bounds on c.


@st.composite
def random_qps(draw):
    """½xᵀHx − cᵀx, H banded and diagonally dominant, m < N rows inside the band with random
    sides around a random feasible point. The rows are kept well conditioned
    (σ_min(A) ≥ 0.05 σ_max(A)), so that every set of active rows is linearly independent
    (LICQ, the assumption under which the KKT multipliers are unique and the augmented
    Lagrangian converges at its usual rate); degenerate problems are not this test's."""
    n = draw(st.integers(4, 25))
    b = draw(st.integers(1, min(3, n - 1)))
    m = draw(st.integers(1, n - 1))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    H = np.zeros((n, n))
    for k in range(1, b + 1):
        off = rng.uniform(-1, 1, n - k)
        H[np.arange(k, n), np.arange(n - k)] = off
        H[np.arange(n - k), np.arange(k, n)] = off
    H += np.diag(np.abs(H).sum(axis=1) + rng.uniform(0.1, 3.0, n))
    c = rng.normal(size=n) * 3
    x_f = rng.normal(size=n)  # a feasible point, so that the problem is feasible
    A = np.zeros((m, n))
    lower, upper = np.full(m, -np.inf), np.full(m, np.inf)
    for i in range(m):
        start = rng.integers(0, n - b)
        A[i, start : start + b + 1] = rng.normal(size=b + 1)
        v = A[i] @ x_f
        kind = rng.integers(0, 4)
        if kind == 0:
            lower[i] = upper[i] = v  # equalities through x_f
        if kind in (1, 3):
            lower[i] = v - rng.uniform(0, 1)
        if kind in (2, 3):
            upper[i] = v + rng.uniform(0, 1)
    sigma = np.linalg.svd(A, compute_uv=False)
    assume(sigma[-1] >= 0.05 * sigma[0])
    objective = BandedQuadratic(BandedHessian.from_dense(H, b), c)
    return WithConstraints(objective, LinearConstraints(A, lower, upper, bandwidth=b))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_qps())
def test_random_banded_qps_end_at_a_kkt_point(problem):
    result = solvers.minimize(problem, "newton", tol=1e-8)
    assert result.success, result.message
    assert_kkt(problem, result, tol=1e-8)
    # the reported measures are the ones recomputed from the problem
    stationarity, violation, comp = kkt_residuals(problem, result)
    assert result.grad_norm == pytest.approx(stationarity, rel=1e-6, abs=1e-12)
    assert result.constraint_violation == pytest.approx(violation, rel=1e-9, abs=1e-15)


# Book-keeping, options, errors.


def test_history_counts_and_callback():
    seen = []
    problem = HS71()
    result = solvers.minimize(problem, "newton", tol=1e-8, callback=lambda rec, x: seen.append(rec))
    history = result.history
    assert len(history) == result.nit + 1
    assert [r.iteration for r in history] == list(range(result.nit + 1))
    assert {r.outer for r in history} == set(range(1, result.outer_iterations + 1))
    assert all(r.violation is not None and r.merit is not None for r in history)
    for r in history:  # fun is J at the logged iterate
        assert np.isfinite(r.fun)
    assert history[0].fun == problem.fun(problem.x0)
    assert np.all(np.diff([r.nfev for r in history]) >= 0)
    assert np.all(np.diff([r.elapsed for r in history]) >= 0)
    assert history[-1].fun == pytest.approx(result.fun, rel=1e-12)
    # every iterate but the final converged one reaches the callback, once, in order
    assert seen == list(history[:-1])
    assert result.nfev >= history[-1].nfev and result.nhev >= history[-1].nhev


def test_callback_stops_a_constrained_run():
    result = solvers.minimize(HS71(), "bfgs", tol=1e-8, callback=lambda rec, x: rec.iteration == 7)
    assert result.status is Status.CALLBACK_STOP and result.nit == 7


def test_budget_is_shared_by_the_outer_iterations(monkeypatch):
    """A fake clock that advances 1 s per call of fun, grad or hess makes the budget
    deterministic: it is checked before every evaluation, across the subproblems."""
    clock = {"now": 0.0}
    inner = HS71()

    class Slow(WithConstraints):
        def fun(self, x):
            clock["now"] += 1.0
            return inner.fun(x)

        def grad(self, x):
            clock["now"] += 1.0
            return inner.grad(x)

        def hess(self, x, gauss_newton=False):
            clock["now"] += 1.0
            return inner.hess(x)

    monkeypatch.setattr(solvers.tracker.time, "perf_counter", lambda: clock["now"])
    # without the acceleration, which ends HS71 after outer 1: the budget across subproblems
    plain = solvers.minimize(HS71(), "newton", tol=1e-12, accelerate=False)
    end_1 = [r for r in plain.history if r.outer == 1][-1]
    budget = end_1.nfev + end_1.ngev + end_1.nhev + 3.5  # a few evaluations into outer 2
    result = solvers.minimize(Slow(inner, inner.constraints), "newton", tol=1e-12, max_time=budget,
                              accelerate=False)  # fmt: skip
    assert result.status is Status.BUDGET_EXHAUSTED and not result.success
    assert budget <= result.wall_time <= budget + 1.0, (budget, result.wall_time)
    assert result.outer_iterations == 2
    assert result.history[-1].elapsed <= result.wall_time


def test_output_lines(capsys):
    out = io.StringIO()
    result = solvers.minimize(HS71(), "newton", tol=1e-8, output=out)
    lines = out.getvalue().splitlines()
    outer = [line for line in lines if "newton outer " in line]
    assert len(outer) == result.outer_iterations
    assert lines[-1].startswith("newton: CONVERGED") and "outer" in lines[-1]
    assert capsys.readouterr() == ("", "")


def test_options_for_the_augmented_lagrangian():
    fixed = solvers.minimize(HS71(), "newton", tol=1e-8, rho0=100.0)
    assert fixed.success and fixed.fun == pytest.approx(HS71.F_STAR, abs=1e-6)
    loose = solvers.minimize(HS71(), "newton", tol=1e-8, options={"ctol": 1e-3})
    assert loose.constraint_violation <= 1e-3
    # (without the acceleration, which converges after outer 1)
    capped = solvers.minimize(HS71(), "newton", tol=1e-8, max_outer=1, accelerate=False)
    assert capped.status is Status.MAX_ITER and capped.outer_iterations == 1
    assert "max_outer" in capped.message
    # warm start from the multipliers of a solution: few outer iterations
    warm = solvers.minimize(HS71(), "newton", x0=fixed.x, tol=1e-8, multipliers0=fixed.multipliers)
    assert warm.success and warm.outer_iterations <= 2
    # harmless without constraints (a sweep may pass one set of options everywhere)
    plain = solvers.minimize(BandedQuadratic.tridiagonal(8), "newton", tol=1e-8, ctol=1e-3)
    assert plain.success and plain.outer_iterations == 0 and plain.multipliers.size == 0
    for bad, match in (
        ({"ctol": 0.0}, "ctol"),
        ({"rho_ratio": 1.5}, "rho_ratio"),
        ({"max_outer": 0}, "max_outer"),
        ({"multipliers0": np.ones(3)}, "shape"),
    ):
        with pytest.raises(SolverError, match=match):
            solvers.minimize(HS71(), "newton", **bad)  # fmt: skip


def test_methods_without_constraint_support_refuse_a_constrained_problem():
    for method in ("fd_newton", "fd_newton_f", "fd_bfgs"):
        with pytest.raises(SolverError, match="methods that can: steepest_descent, newton, bfgs"):
            solvers.minimize(HS71(), method)
    from lienewton.solvers.fd_bfgs import fd_bfgs

    with pytest.raises(SolverError, match="does not support constraints"):
        fd_bfgs(HS71())


def test_bad_constraint_data_is_refused_naming_the_row():
    problem = Chain()
    crossed = LinearConstraints(np.eye(problem.n), np.zeros(problem.n), -np.ones(problem.n))
    with pytest.raises(SolverError, match=r"lower > upper at row 0 \(linear row 0"):
        solvers.minimize(WithConstraints(problem, crossed), "newton")
    wide = LinearConstraints(np.ones((1, problem.n)), [-1.0], [1.0], bandwidth=3)
    with pytest.raises(SolverError, match="row 0 .* wider than bandwidth"):
        solvers.minimize(WithConstraints(problem, wide), "newton")
    at_infinity = LinearConstraints(np.eye(problem.n)[:1], [np.inf], [np.inf], bandwidth=3)
    with pytest.raises(SolverError, match="equality at inf"):
        solvers.minimize(WithConstraints(problem, at_infinity), "bfgs")


def test_banded_gram_equals_the_dense_product():
    problem = Chain()
    x = problem.x0 + np.random.default_rng(0).normal(scale=0.01, size=problem.n)
    c, Jc = problem.constraints.jacobian(x)
    Jc = check_jacobian(c, Jc, problem.constraints.m, problem.n, 3, problem.constraints.label)
    d = np.random.default_rng(1).uniform(0, 2, problem.constraints.m)
    d[::3] = 0.0
    dense = Jc.toarray().T @ np.diag(d) @ Jc.toarray()
    np.testing.assert_allclose(banded_gram(Jc, d, 3).to_dense(), dense, rtol=1e-14, atol=1e-14)


@st.composite
def banded_rows(draw):
    """(Jc CSR with int32 indices, duplicates and empty rows, d with zeros, b): every row
    within b + 1 columns."""
    n = draw(st.integers(1, 30))
    b = draw(st.integers(0, 12))
    m = draw(st.integers(0, 25))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    rows, cols = [], []
    for i in range(m):
        s = rng.integers(0, n)
        width = min(b + 1, n - s)
        k = rng.integers(0, 2 * width + 1)
        rows += [i] * k
        cols += list(s + rng.integers(0, width, k))
    indptr = np.searchsorted(np.array(rows, dtype=np.int64), np.arange(m + 1))
    Jc = scipy.sparse.csr_array((rng.normal(size=len(rows)), np.array(cols, dtype=np.int32),
                                 indptr.astype(np.int32)), shape=(m, n))  # fmt: skip
    d = rng.uniform(-1, 2, m) * (rng.uniform(size=m) < 0.7)
    return Jc, d, b


@settings(max_examples=60, deadline=None)
@given(banded_rows())
def test_the_gram_kernel_equals_its_numpy_reference_and_the_dense_product(case):
    Jc, d, b = case
    dense = Jc.toarray().T @ (d[:, None] * Jc.toarray())
    fast, ref = banded_gram(Jc, d, b), banded_gram_reference(Jc, d, b)
    scale = max(1.0, float(np.abs(dense).max(initial=0.0)))
    np.testing.assert_allclose(fast.ab, ref.ab, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(fast.to_dense(), dense, rtol=0, atol=1e-13 * scale)


def test_the_gram_kernel_refuses_a_row_wider_than_the_band():
    Jc = scipy.sparse.csr_array(np.array([[1.0, 0.0, 0.0, 2.0], [0.0, 1.0, 1.0, 0.0]]))
    with pytest.raises(ValueError, match="row 0 has entries more than the bandwidth 2 columns"):
        banded_gram(Jc, np.array([1.0, 1.0]), 2)
    banded_gram(Jc, np.array([0.0, 1.0]), 2)  # the wide row's weight is 0: not used


def test_initial_penalty_is_the_scaled_formula():
    problem = HS71()
    sides = RowSides.of(problem.constraints)
    c = problem.constraints.values(problem.x0)  # (25, 52): only the sphere is violated
    expected = 10 * max(1, abs(problem.fun(problem.x0))) / max(1, 0.5 * (52 - 40) ** 2)
    assert initial_penalty(problem.fun(problem.x0), c, sides) == pytest.approx(expected)


@pytest.mark.parametrize("make", [HS71, Chain])
def test_the_test_problems_derivatives_match_central_differences(make):
    """The rows' Jacobians and Hessians of the test problems, against central differences
    (so that the comparisons with scipy test the solver, not a wrong derivative)."""
    problem = make()
    cons = problem.constraints
    rng = np.random.default_rng(0)
    x = problem.x0 + rng.uniform(0.01, 0.1, problem.n)
    h = 1e-6
    c, Jc = cons.jacobian(x)
    np.testing.assert_array_equal(c, cons.values(x))
    J_fd = np.column_stack(
        [(cons.values(x + h * e) - cons.values(x - h * e)) / (2 * h) for e in np.eye(problem.n)]
    )
    np.testing.assert_allclose(Jc.toarray(), J_fd, rtol=1e-6, atol=1e-8)
    mult = rng.normal(size=cons.m)
    H = cons.hessian(x, mult)
    H = H.to_dense() if isinstance(H, BandedHessian) else H
    H_fd = np.column_stack(
        [
            (cons.jacobian(x + h * e)[1].T @ mult - cons.jacobian(x - h * e)[1].T @ mult) / (2 * h)
            for e in np.eye(problem.n)
        ]
    )
    np.testing.assert_allclose(H, H_fd, rtol=1e-5, atol=1e-6)
    check = solvers.check_derivatives(problem, x)
    assert check.passed


class ChainWithLagrangianHessian(Chain):
    """The chain offering the fused ``lagrangian_hess`` of the spec (counted)."""

    def __init__(self) -> None:
        super().__init__()
        self.fused = 0

    def lagrangian_hess(self, x, mult, obj_factor=1.0):
        self.fused += 1
        f, g, H = self.hess(x)
        c, Jc = self.constraints.jacobian(x)
        H_c = self.constraints.hessian(x, mult)
        return f, g, c, Jc, BandedHessian(obj_factor * H.ab + H_c.ab)


def test_lagrangian_hess_is_used_and_gives_the_same_run():
    fused_problem = ChainWithLagrangianHessian()
    fused = solvers.minimize(fused_problem, "newton", tol=1e-8)
    plain = solvers.minimize(Chain(), "newton", tol=1e-8)
    assert fused_problem.fused == fused.nhev > 0
    assert fused.success and plain.success
    assert fused.nit == plain.nit and fused.outer_iterations == plain.outer_iterations
    np.testing.assert_allclose(fused.x, plain.x, rtol=0, atol=1e-12)


def test_subproblems_cut_at_max_iter_end_max_iter_not_infeasible(tmp_path):
    """A feasible problem whose subproblems are cut at one Newton step lets ρ climb to
    rho_max while the violation stays: that shows no infeasibility (the run ends MAX_ITER,
    saying so), where the same problem with its subproblems solved converges."""
    from lienewton.dynamics.build import build
    from lienewton.models.problem import load_problem

    obj = build(load_problem("cartpole").replace(spans=8, control_points=None)).objective
    assert solvers.minimize(obj, method="newton", tol=1e-6, criterion="relative").success
    cut = solvers.minimize(obj, method="newton", tol=1e-6, criterion="relative", max_iter=1)
    assert cut.status is Status.MAX_ITER and not cut.success, (cut.status, cut.detail)
    assert "rho_max" in cut.detail and "not shown infeasible; raise max_iter" in cut.detail
