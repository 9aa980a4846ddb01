"""The adapters of external optimisers (solvers/plugins/): IPOPT through cyipopt and
scipy.optimize's methods on our exact derivatives.

What they are held against: Newton's J on the paper's problems (the two agree at every
KKT point), scipy's SLSQP on a constrained problem (Hock–Schittkowski 71), the augmented
Lagrangian on random banded QPs (Hypothesis), the harness's own stationarity measure
(harness/validation/stationarity.py), dense matrices for the sparse formats, and a
counting proxy for the evaluation counts.
"""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.optimize
import scipy.sparse
from ci_require import require
from hypothesis import given, settings
from hypothesis import strategies as st

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness.validation.stationarity import measure, measure_result
from lienewton.models.problem import load_problem
from lienewton.solvers import BandedHessian, SolverError, Status
from lienewton.solvers.plugins import evaluations
from lienewton.solvers.problems import (
    BandedQuadratic,
    LinearConstraints,
    Rosenbrock,
    WithConstraints,
)

ROOT = Path(__file__).resolve().parents[1]
SAME_J = 1e-8  # relative agreement of two methods' J at one minimum (issue 20)
TIGHT = 1e-8  # ‖pg‖ both sides stop at for that comparison

cyipopt = require("cyipopt-wheels", "cyipopt")


@pytest.fixture(scope="module")
def paper():
    return {name: build(load_problem(name)).objective
            for name in ("two_link", "closed_chain", "rower")}  # fmt: skip


@pytest.fixture(scope="module")
def newton_runs(paper):
    return {name: solvers.minimize(obj, "newton", tol=TIGHT) for name, obj in paper.items()}


def rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


# --------------------------------------------------------------------------- ipopt


@pytest.mark.parametrize("name", ["two_link", "rower"])
def test_ipopt_reaches_newtons_minimum(paper, newton_runs, name):
    ref = newton_runs[name]
    r = solvers.minimize(paper[name], "ipopt", tol=TIGHT)
    assert r.success and ref.success
    assert rel(r.fun, ref.fun) <= SAME_J, (r.fun, ref.fun)
    # the harness's own measure agrees that the point is stationary (not IPOPT's word)
    assert measure_result(paper[name], r, tol=TIGHT).stationary
    assert len(r.history) == r.nit + 1 and r.history[0].iteration == 0
    assert r.history[0].fun == pytest.approx(paper[name].fun(paper[name].x0), rel=1e-12)


def test_ipopt_on_the_closed_chain(paper, newton_runs):
    """From x0 IPOPT reaches the closed chain's lower minimum, the one BFGS finds
    (J ≈ 80.12, Newton's ≈ 92.43: two basins of the same start); from Newton's minimum it
    stays there, at Newton's J: the two agree on that KKT point, bounds active."""
    obj = paper["closed_chain"]
    ref = newton_runs["closed_chain"]
    bfgs = solvers.minimize(obj, "bfgs", tol=TIGHT)
    r = solvers.minimize(obj, "ipopt", tol=TIGHT)
    assert r.success and bfgs.success
    assert rel(r.fun, bfgs.fun) <= SAME_J, (r.fun, bfgs.fun)
    assert r.fun < ref.fun
    again = solvers.minimize(obj, "ipopt", x0=ref.x, tol=TIGHT)
    assert rel(again.fun, ref.fun) <= SAME_J, (again.fun, ref.fun)
    assert measure_result(obj, again, tol=1e-6).stationary


class Counting:
    """An objective that counts the calls of ``fun``, ``grad``, ``hess``."""

    def __init__(self, obj):
        self.obj = obj
        self.n, self.x0, self.lower, self.upper = obj.n, obj.x0, obj.lower, obj.upper
        self.bandwidth = obj.bandwidth
        self.calls = {"fun": 0, "grad": 0, "hess": 0}

    def fun(self, x):
        self.calls["fun"] += 1
        return self.obj.fun(x)

    def grad(self, x):
        self.calls["grad"] += 1
        return self.obj.grad(x)

    def hess(self, x, gauss_newton=False):
        self.calls["hess"] += 1
        return self.obj.hess(x)


@pytest.mark.parametrize("method", ["ipopt", "scipy_trust_exact", "scipy_trust_krylov",
                                    "scipy_newton_cg", "scipy_trust_constr", "scipy_lbfgsb"])
def test_counts_are_the_objectives_calls(method):
    obj = Counting(Rosenbrock(12))
    r = solvers.minimize(obj, method, tol=1e-6, max_iter=400)
    assert (r.nfev, r.ngev, r.nhev) == (obj.calls["fun"], obj.calls["grad"], obj.calls["hess"])
    assert r.nit > 0 and len(r.history) == r.nit + 1
    assert [h.iteration for h in r.history] == list(range(r.nit + 1))


def test_lower_triangle_and_sparse_formats_equal_the_dense_matrix():
    @settings(max_examples=25, deadline=None)
    @given(st.integers(1, 9), st.integers(0, 4), st.integers(0, 2**32 - 1))
    def check(n, b, seed):
        rng = np.random.default_rng(seed)
        H = BandedHessian.from_dense(rng.normal(size=(n, n)) + rng.normal(size=(n, n)).T, b)
        D = H.to_dense()
        rows, cols = evaluations.lower_structure(n, b)
        values = evaluations.lower_values(H, n, b)
        L = np.zeros((n, n))
        L[rows, cols] = values
        np.testing.assert_array_equal(np.tril(D), L)
        np.testing.assert_array_equal(evaluations.to_sparse(H).toarray(), D)
        assert (rows >= cols).all() and len(set(zip(rows, cols, strict=True))) == rows.size

    check()


def test_ipopt_statuses_and_refusals(paper):
    obj = paper["two_link"]
    assert solvers.minimize(obj, "ipopt", tol=1e-12, max_iter=3).status is Status.MAX_ITER
    # a budget spent at once ends at x0 after its evaluation, whatever the machine's speed
    spent = solvers.minimize(obj, "ipopt", max_time=1e-12)
    assert spent.status is Status.BUDGET_EXHAUSTED and spent.nit == 0
    # refused by our check against IPOPT's option list, before IPOPT sees (and prints) it
    with pytest.raises(SolverError, match="no_such_option is not an option of the installed"):
        solvers.minimize(obj, "ipopt", no_such_option=1)
    # IPOPT's own tolerance, passed through: it stops by its own test, and says so
    loose = solvers.minimize(obj, "ipopt", tol=1e-14, ipopt_tol=1e-3, dual_inf_tol=10.0)
    assert loose.status is Status.CONVERGED and loose.detail.startswith("IPOPT Solve_Succeeded")


# --------------------------------------------------------------------------- constrained


class HS71:
    """Hock & Schittkowski 71 (IPOPT's own example): min x0 x3 (x0 + x1 + x2) + x2 s.t.
    x0 x1 x2 x3 ≥ 25, Σ x_i² = 40, 1 ≤ x ≤ 5, from (1, 5, 5, 1). Dense Hessian."""

    n, bandwidth = 4, None

    def __init__(self):
        self.x0 = np.array([1.0, 5.0, 5.0, 1.0])
        self.lower, self.upper = np.ones(4), np.full(4, 5.0)
        self.constraints = HS71Rows()

    def fun(self, x):
        return float(x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2])

    def grad(self, x):
        s = x[0] + x[1] + x[2]
        return self.fun(x), np.array([x[3] * (x[0] + s), x[0] * x[3], x[0] * x[3] + 1.0,
                                      x[0] * s])  # fmt: skip

    def hess(self, x, gauss_newton=False):
        s = x[0] + x[1] + x[2]
        H = np.array([[2 * x[3], x[3], x[3], x[0] + s], [x[3], 0, 0, x[0]],
                      [x[3], 0, 0, x[0]], [x[0] + s, x[0], x[0], 0]], dtype=float)  # fmt: skip
        return (*self.grad(x), H)


class HS71Rows:
    m = 2
    lower = np.array([25.0, 40.0])
    upper = np.array([np.inf, 40.0])

    def values(self, x):
        return np.array([np.prod(x), x @ x])

    def jacobian(self, x):
        p = [np.prod(np.delete(x, i)) for i in range(4)]
        return self.values(x), scipy.sparse.csr_array(np.array([p, 2 * x]))

    def hessian(self, x, mult):
        H = np.array([[0 if i == j else np.prod(np.delete(x, [i, j])) for j in range(4)]
                      for i in range(4)])  # fmt: skip
        return mult[0] * H + 2.0 * mult[1] * np.eye(4)

    def label(self, i):
        return ("x0 x1 x2 x3 >= 25", "sum of squares = 40")[i]


def slsqp_hs71():
    p = HS71()
    cons = [{"type": "ineq", "fun": lambda x: np.prod(x) - 25.0},
            {"type": "eq", "fun": lambda x: x @ x - 40.0}]  # fmt: skip
    r = scipy.optimize.minimize(p.fun, p.x0, jac=lambda x: p.grad(x)[1], method="SLSQP",
                                bounds=list(zip(p.lower, p.upper, strict=True)),
                                constraints=cons, options={"ftol": 1e-12, "maxiter": 500})
    assert r.success
    return r


@pytest.mark.parametrize(("method", "options"), [
    ("ipopt", {}),
    # trust-constr at its own defaults claims its gtol with a complementarity of 2.4e-5
    # by the harness's measure (below); at 1e-12 it is stationary
    ("scipy_trust_constr", {"gtol": 1e-12, "barrier_tol": 1e-12}),
])  # fmt: skip
def test_hs71_against_slsqp_with_kkt_by_the_harness(method, options):
    ref = slsqp_hs71()
    r = solvers.minimize(HS71(), method, tol=1e-7, options=options)
    assert r.success, r.message
    np.testing.assert_allclose(r.x, ref.x, atol=2e-5)
    assert r.fun == pytest.approx(ref.fun, rel=1e-6)
    # λ in our convention: the inequality's (lower side) ≤ 0, the equality's any sign;
    # the Lagrangian's projected gradient is small with them, by the harness's own measure
    assert r.multipliers[0] < 0
    m = measure_result(HS71(), r, tol=1e-4)
    assert m.multipliers == "method" and m.stationary, m
    newton = solvers.minimize(HS71(), "newton", tol=1e-8)
    np.testing.assert_allclose(r.multipliers, newton.multipliers, rtol=1e-4)


def test_trust_constr_claims_convergence_short_of_complementarity():
    r = solvers.minimize(HS71(), "scipy_trust_constr", tol=1e-7)
    m = measure_result(HS71(), r, tol=1e-4)
    assert r.success and "gtol" in r.detail
    assert m.complementarity > m.ctol and not m.stationary


def banded_qp(seed: int, n: int, b: int) -> WithConstraints:
    """A strictly convex banded QP with rows inside the band that cut the unconstrained
    minimiser off (above, below, equalities) and a loose two-sided row."""
    rng = np.random.default_rng(seed)
    H = np.zeros((n, n))
    for k in range(1, b + 1):
        off = rng.uniform(-1, 1, n - k)
        H[np.arange(k, n), np.arange(n - k)] = off
        H[np.arange(n - k), np.arange(k, n)] = off
    H += np.diag(np.abs(H).sum(axis=1) + rng.uniform(0.5, 2.0, n))
    c = rng.uniform(-1, 1, n)
    xu = np.linalg.solve(H, c)
    rows, lo, hi = [], [], []
    for j, start in enumerate(range(0, n - b, 3)):
        a = np.zeros(n)
        a[start : start + b + 1] = rng.uniform(0.5, 1.5, b + 1) * rng.choice([-1, 1], b + 1)
        v = a @ xu
        kind = j % 4
        bounds = [(-np.inf, v - 0.3), (v + 0.3, np.inf), (v - 5.0, v + 5.0), (v + 0.2, v + 0.2)]
        rows.append(a)
        lo.append(bounds[kind][0])
        hi.append(bounds[kind][1])
    objective = BandedQuadratic(BandedHessian.from_dense(H, b), c)
    return WithConstraints(objective, LinearConstraints(np.array(rows), lo, hi, bandwidth=b))


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(8, 24), st.integers(1, 3))
def test_ipopt_and_the_augmented_lagrangian_agree_on_banded_qps(seed, n, b):
    p = banded_qp(seed, n, b)
    r = solvers.minimize(p, "ipopt", tol=1e-8)
    al = solvers.minimize(banded_qp(seed, n, b), "newton", tol=1e-8)
    assert r.success and al.success
    # each point is feasible to ctol = 1e-6 per row, so J may differ by Σ|λ_i|·ctol
    slack = 1e-6 * (np.abs(r.multipliers).sum() + np.abs(al.multipliers).sum())
    assert abs(r.fun - al.fun) <= slack + 1e-9 * abs(al.fun), (r.fun, al.fun, slack)
    m = measure_result(p, r, tol=1e-6)
    assert m.stationary and m.violation <= 1e-6, m


def test_ipopt_reports_an_infeasible_problem():
    objective = BandedQuadratic(BandedHessian(np.array([[1.0, 1.0], [0.0, 0.0]])),
                                np.array([0.5, 0.25]))  # fmt: skip
    rows = LinearConstraints(np.array([[1.0, 1.0], [1.0, 1.0]]), [2.0, -np.inf], [np.inf, 1.0], 1)
    r = solvers.minimize(WithConstraints(objective, rows), "ipopt")
    assert r.status is Status.INFEASIBLE and not r.success
    assert r.constraint_violation > 0.4 and r.worst_constraint


def test_ipopt_jacobian_structure_is_each_rows_window():
    from lienewton.solvers.plugins.ipopt import _Jacobian

    p = banded_qp(3, 15, 2)
    jac = _Jacobian(p.constraints, p.x0, p.n, p.bandwidth)
    J = np.zeros((p.constraints.m, p.n))
    np.add.at(J, (jac.rows, jac.cols), jac.values(p.constraints.jacobian(p.x0)[1]))
    np.testing.assert_array_equal(J, p.constraints.A.toarray())
    assert jac.rows.size == p.constraints.m * (p.bandwidth + 1)


# --------------------------------------------------------------------------- scipy


@pytest.mark.parametrize("method", ["scipy_trust_exact", "scipy_newton_cg",
                                    "scipy_trust_krylov"])  # fmt: skip
# the unbounded paper problems; the rower's 3 s solves in the slow tier (the fast tier
# keeps the two-link's, docs/layout.md "Tests")
@pytest.mark.parametrize("name", ["two_link", pytest.param("rower", marks=pytest.mark.slow)])
def test_scipy_second_order_methods_reach_newtons_minimum(paper, newton_runs, method, name):
    """At scipy's own tolerances (gtol 1e-4 of the trust regions, Newton-CG's step test
    xtol 1e-5) and our tol 1e-8: whichever stops them, J is Newton's to 1e-8."""
    ref = newton_runs[name]
    r = solvers.minimize(paper[name], method, tol=TIGHT)
    assert r.status in (Status.CONVERGED, Status.LINE_SEARCH_FAILED), r.message
    assert rel(r.fun, ref.fun) <= SAME_J, (r.fun, ref.fun)
    assert measure_result(paper[name], r, tol=1e-3).stationary


@pytest.mark.parametrize("method", ["scipy_trust_exact", "scipy_trust_krylov",
                                    "scipy_newton_cg"])  # fmt: skip
def test_a_method_without_bounds_is_refused_by_name_on_a_bounded_problem(paper, method):
    obj = paper["closed_chain"]
    with pytest.raises(SolverError) as info:
        solvers.minimize(obj, method)
    text = str(info.value)
    assert f"method {method!r} cannot take this problem" in text
    assert "does not support bounds" in text and "newton" in text and "ipopt" in text
    with pytest.raises(SolverError, match="does not support bounds"):  # called directly too
        solvers.registry.get(method).fn(obj)


def test_lbfgsb_and_trust_constr_take_the_bounds(paper, newton_runs):
    obj = paper["closed_chain"]
    ref = newton_runs["closed_chain"]
    for method, opts in (("scipy_lbfgsb", {"ftol": 1e-15, "gtol": 1e-12}),
                         ("scipy_trust_constr", {"gtol": 1e-12, "xtol": 1e-14})):
        r = solvers.minimize(obj, method, tol=1e-6, options=opts, max_iter=2000)
        assert np.all(r.x >= obj.lower - 1e-9) and np.all(r.x <= obj.upper + 1e-9)
        assert rel(r.fun, ref.fun) <= 1e-6, (method, r.fun, ref.fun)


def test_a_claim_of_convergence_the_harness_does_not_bear_out():
    """L-BFGS-B stops by its own tests (the ∞-norm of the projected gradient ≤ its gtol, or
    the relative reduction of J ≤ ftol) and calls that success; the harness's measure at
    its point says it is not stationary at the tolerance asked for."""
    obj = Rosenbrock(30)
    r = solvers.minimize(obj, "scipy_lbfgsb", tol=1e-12, ftol=1e-6)
    assert r.success and r.detail.startswith("scipy L-BFGS-B: CONVERGENCE")
    m = measure(obj, r.x, tol=1e-12)
    assert not m.stationary and m.residual > 1e-12
    assert "claims converged above the tolerance" in m.line(claimed=r.success)


# --------------------------------------------------------------------------- the package


def test_the_plugins_import_nothing_of_ours_but_the_solvers():
    for path in sorted((ROOT / "solvers" / "plugins").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                if name.startswith("lienewton"):
                    assert name == "lienewton.solvers" or name.startswith(
                        "lienewton.solvers."
                    ), f"{path.name} imports {name}"


def test_every_adapter_is_registered_with_its_capabilities():
    entries = {e.name: e for e in solvers.list_methods()}
    for name in ("ipopt", "scipy_trust_exact", "scipy_trust_krylov", "scipy_newton_cg",
                 "scipy_trust_constr", "scipy_lbfgsb"):  # fmt: skip
        assert entries[name].working, entries[name].error
        assert entries[name].origin.split()[0] == "lienewton"
    assert "constraints" in entries["ipopt"].supports and entries["ipopt"].options is None
    assert "bounds" not in entries["scipy_trust_krylov"].supports
    assert {"bounds", "constraints"} <= set(entries["scipy_trust_constr"].supports)
    assert "ftol" in entries["scipy_lbfgsb"].options
    assert "xtol" in entries["scipy_newton_cg"].options


def test_the_bench_section_pairs_ipopt_with_newton_and_casadi():
    """``lienewton bench --section ipopt --quick``: the rows it reports (the figures are
    timings, so only their presence and the J agreements are checked)."""
    require("casadi", "casadi")
    from lienewton.harness.bench import sections

    rows = sections.run(sections.QUICK, ("ipopt",), progress=lambda m: None).rows
    got = {(r.case, r.method, r.quantity): r for r in rows}
    assert got[("two_link", "ours ipopt / ours newton", "same_cost")].ratio <= SAME_J
    assert got[("two_link", "ours ipopt / casadi ipopt sx", "same_cost")].ratio <= SAME_J
    for pair in ("ours ipopt / ours newton", "ours ipopt / casadi ipopt sx"):
        for q in ("ratio solve", "ratio iterations"):
            ratio = got[("two_link", pair, q)].ratio
            assert math.isfinite(ratio) and ratio > 0
    ours = got[("two_link", "ours ipopt", "solve (paired with casadi ipopt sx)")]
    assert ours.iterations == got[("two_link", "casadi ipopt sx",
                                   "solve (paired with ours ipopt)")].iterations  # fmt: skip


@pytest.mark.parametrize("method", ["ipopt", "scipy_trust_constr", "scipy_lbfgsb",
                                    "example_powell"])  # fmt: skip
def test_an_infeasible_start_ends_non_finite_and_says_why(tmp_path, method):
    """As for the built-ins (tests/reliability/test_closed_chain_edges.py): a four-bar whose
    crank cannot reach 120° has J = +∞ at x0; every adapter that takes the problem stops
    there with NON_FINITE and the objective's reason."""
    from loopmodels import closed_problem, fourbar_xml

    if method not in solvers.METHODS:
        pytest.skip(f"{method} is not installed")
    xml = fourbar_xml(1.0, 0.6, 0.5, 0.5, 0.7)
    obj = closed_problem(tmp_path, xml, ["crank"], {"crank": 0.0}, {"crank": 10.0},
                         initial_guess={"crank": [0.0, 120.0]}).objective  # fmt: skip
    res = solvers.minimize(obj, method)
    assert res.status is Status.NON_FINITE and not res.success and res.nit == 0
    assert "loop closure did not converge at sample" in res.message


class WithoutLagrangianHess:
    """A constrained objective with its ``lagrangian_hess`` hidden (everything else as is)."""

    def __init__(self, obj):
        self.obj = obj
        self.n, self.x0, self.lower, self.upper = obj.n, obj.x0, obj.lower, obj.upper
        self.bandwidth, self.constraints = obj.bandwidth, obj.constraints

    def fun(self, x):
        return self.obj.fun(x)

    def grad(self, x):
        return self.obj.grad(x)

    def hess(self, x, gauss_newton=False):
        return self.obj.hess(x)


def test_ipopt_takes_the_one_pass_lagrangian_hessian_when_offered():
    """A robot with actuator-limit rows (models/robots/arx5.toml): IPOPT through
    ``lagrangian_hess`` (one kernel pass) and through ``hess`` + ``constraints.hessian``
    (two) takes the same iterates."""
    obj = build(load_problem(str(ROOT / "models" / "robots" / "arx5.toml"))).objective
    assert hasattr(obj, "lagrangian_hess") and obj.constraints.m > 0
    fast = solvers.minimize(obj, "ipopt", tol=1e-6, max_iter=8)
    slow = solvers.minimize(WithoutLagrangianHess(obj), "ipopt", tol=1e-6, max_iter=8)
    assert fast.nit == slow.nit == 8
    np.testing.assert_allclose([h.fun for h in fast.history], [h.fun for h in slow.history],
                               rtol=1e-9)  # fmt: skip
    assert all(h.violation is not None for h in fast.history)
    assert fast.nhev == slow.nhev  # one Hessian of the Lagrangian per iteration either way


class CountingFused(WithoutLagrangianHess):
    """The objective with all its one-pass methods, each call counted by name."""

    def __init__(self, obj):
        super().__init__(obj)
        self.calls: dict[str, int] = {}

    def _count(self, name):
        self.calls[name] = self.calls.get(name, 0) + 1
        return getattr(self.obj, name)

    def fun(self, x):
        return self._count("fun")(x)

    def grad(self, x):
        return self._count("grad")(x)

    def hess(self, x, gauss_newton=False):
        return self._count("hess")(x)

    def fun_and_values(self, x):
        return self._count("fun_and_values")(x)

    def grad_and_jacobian(self, x):
        return self._count("grad_and_jacobian")(x)

    def lagrangian_hess(self, x, mult, obj_factor=1.0):
        return self._count("lagrangian_hess")(x, mult, obj_factor)


class OnlyLagrangianHess(WithoutLagrangianHess):
    """The objective with ``lagrangian_hess`` but neither of the first-order one passes."""

    def lagrangian_hess(self, x, mult, obj_factor=1.0):
        return self.obj.lagrangian_hess(x, mult, obj_factor)


def test_ipopt_takes_j_with_c_and_its_gradient_with_jc_in_one_pass_each():
    """The cart-pole (force rows on the cost's nodes, passive rows at the collocation
    points): IPOPT's objective and constraints at a point come from one
    ``fun_and_values`` pass, its gradient and Jacobian from one ``grad_and_jacobian``
    pass, and the run is the one of the separate passes, bit for bit, with the same
    counts."""
    obj = build(load_problem("cartpole")).objective
    fused = CountingFused(obj)
    fast = solvers.minimize(fused, "ipopt", tol=1e-8, max_iter=8)
    slow = solvers.minimize(OnlyLagrangianHess(obj), "ipopt", tol=1e-8, max_iter=8)
    assert fast.nit == slow.nit == 8
    np.testing.assert_array_equal(fast.x, slow.x)
    assert [h.fun for h in fast.history] == [h.fun for h in slow.history]
    assert (fast.nfev, fast.ngev, fast.nhev) == (slow.nfev, slow.ngev, slow.nhev)
    calls = fused.calls
    assert not {"fun", "grad", "hess"} & set(calls), calls
    assert calls["fun_and_values"] == fast.nfev and calls["grad_and_jacobian"] == fast.ngev
    assert calls["lagrangian_hess"] == fast.nhev
