"""Peers under pytest-benchmark: CasADi + IPOPT on the two-link, Pinocchio on 2–30 DOF chains.

``python -m pytest tests/bench/test_bench_peers.py --benchmark-only`` prints the ratios of
medians after the table (tests/bench/conftest.py).  ``lienewton bench`` measures the same
and more (set-up times, the closed chain, scaling, memory) into reports/bench/.
"""

from __future__ import annotations

import numpy as np
import pytest
from ci_require import require

from lienewton import dynamics, models, solvers
from lienewton.dynamics.build import build
from lienewton.harness.bench import casadi_peer
from lienewton.harness.bench.casadi_rows import OURS_TOL
from lienewton.harness.bench.pinocchio_rows import pinocchio_derivatives
from lienewton.models.chains import chain_xml
from lienewton.models.problem import load_problem

ca = require("casadi", "casadi")
pin = require("pin", "pinocchio")

T = 256


@pytest.fixture(scope="module")
def two_link():
    built = build(load_problem("two_link"), threads=1)
    obj = built.objective
    # both sides at the tolerances of `lienewton bench`, where their J agree to 1e-8
    ref = solvers.minimize(obj, method="newton", tol=OURS_TOL)
    peer = casadi_peer.solve(built)
    assert peer.cost == pytest.approx(ref.fun, rel=1e-6)
    return obj, ref, peer


GROUP_CASADI = "two-link: ours vs CasADi+IPOPT (SX)"


@pytest.mark.benchmark(group=GROUP_CASADI)
def test_casadi_solve(benchmark, two_link):
    _, _, peer = two_link
    sol = benchmark(lambda: peer.solver(**peer.args))
    assert float(sol["f"]) == pytest.approx(peer.cost, rel=1e-9)


@pytest.mark.benchmark(group=GROUP_CASADI)
def test_ours_newton_solve(benchmark, two_link):
    obj, ref, _ = two_link
    benchmark.extra_info["baseline"] = "test_casadi_solve"
    res = benchmark(solvers.minimize, obj, method="newton", tol=OURS_TOL)
    assert res.success and res.fun == pytest.approx(ref.fun, rel=1e-12)


@pytest.mark.benchmark(group=GROUP_CASADI)
def test_casadi_grad_hess(benchmark, two_link):
    obj, ref, peer = two_link
    grad_f = peer.solver.get_function("nlp_grad_f")
    hess_l = peer.solver.get_function("nlp_hess_l")
    (f, g), H = benchmark(lambda: (grad_f(ref.x, []), hess_l(ref.x, [], 1.0, [])))
    # CasADi's AD derivatives at ref.x are ours: J to 5e-16 relative, the gradient to 3e-13
    # (1e-16 of its size at x0; near the optimum it is ~1e-2), the Hessian (its upper
    # triangle) to 5e-16 relative
    J, g_ours = obj.grad(ref.x)
    assert float(f) == pytest.approx(J, rel=1e-12)
    scale = np.abs(obj.grad(obj.x0)[1]).max()
    np.testing.assert_allclose(np.asarray(g).ravel(), g_ours, rtol=0, atol=1e-12 * scale)
    H_ours = obj.hess(ref.x)[2].to_dense()
    H = np.asarray(H.full())
    np.testing.assert_array_equal(H, np.triu(H))
    H = H + np.triu(H, 1).T
    np.testing.assert_allclose(H, H_ours, rtol=0, atol=1e-12 * np.abs(H_ours).max())


@pytest.mark.benchmark(group=GROUP_CASADI)
def test_ours_grad_hess(benchmark, two_link):
    obj, ref, peer = two_link
    benchmark.extra_info["baseline"] = "test_casadi_grad_hess"
    benchmark(obj.hess, ref.x)
    # the same derivatives: CasADi's AD gradient at x0 (at the optimum both are rounding)
    _, g = obj.grad(obj.x0)
    g_peer = np.asarray(peer.solver.get_function("nlp_grad_f")(obj.x0, [])[1]).ravel()
    np.testing.assert_allclose(g, g_peer, rtol=1e-8, atol=1e-8 * np.abs(g_peer).max())


GROUP_PIN = "chains T=256: ours vs Pinocchio loop"


@pytest.fixture(scope="module", params=[2, 7, 12, 30])
def chain(request, tmp_path_factory):
    n = request.param
    xml = chain_xml(n, passive=False)  # Pinocchio's RNEA has no damping or springs
    path = tmp_path_factory.mktemp("bench") / f"chain{n}.xml"
    path.write_text(xml)
    rng = np.random.default_rng(0)
    states = tuple(rng.uniform(-1, 1, (T, n)) for _ in range(4))
    return models.load_mjcf(xml), pin.buildModelFromMJCF(str(path)), states


@pytest.mark.benchmark(group=GROUP_PIN)
def test_pin_chain(benchmark, chain):
    model, pm, (q, qd, qdd, _) = chain
    out = benchmark(pinocchio_derivatives, pm, pm.createData(), q, qd, qdd)
    _, dq, dqd, M = dynamics.inverse_dynamics_derivatives(model, q, qd, qdd)
    scale = np.abs(M).max()
    assert np.abs(out[:, 2] - M).max() < 1e-9 * scale
    assert np.abs(out[:, 1] - dqd).max() < 1e-9 * max(1.0, np.abs(dqd).max())


def _baseline(benchmark, request):
    n = request.node.callspec.id
    benchmark.extra_info["baseline"] = f"test_pin_chain[{n}]"


@pytest.mark.benchmark(group=GROUP_PIN)
def test_ours_first_chain(benchmark, chain, request):
    model, pm, (q, qd, qdd, _) = chain
    _baseline(benchmark, request)
    _, dq, dqd, M = benchmark(dynamics.inverse_dynamics_derivatives, model, q, qd, qdd, threads=1)
    # Pinocchio's ∂τ/∂q, ∂τ/∂q̇ and M (measured ≤ 2e-15 relative on the four chains)
    pin_out = pinocchio_derivatives(pm, pm.createData(), q, qd, qdd)
    for k, ours in enumerate((dq, dqd, M)):
        assert np.abs(ours - pin_out[:, k]).max() <= 1e-12 * max(1.0, np.abs(ours).max())


@pytest.mark.benchmark(group=GROUP_PIN)
def test_ours_second_order_chain(benchmark, chain, request):
    model, pm, (q, qd, qdd, lam) = chain
    _baseline(benchmark, request)
    tau, J, H = benchmark(dynamics.inverse_dynamics_second_order, model, q, qd, qdd, lam,
                          threads=1)  # fmt: skip
    n = q.shape[1]
    # τ and ∂τ/∂x = [∂τ/∂q, ∂τ/∂q̇, M] are Pinocchio's (measured ≤ 2e-15 relative)
    pd = pm.createData()
    pin_tau = np.array([pin.rnea(pm, pd, q[t], qd[t], qdd[t]) for t in range(T)])
    pin_J = np.concatenate(list(np.moveaxis(pinocchio_derivatives(pm, pd, q, qd, qdd), 1, 0)),
                           axis=2)  # fmt: skip
    assert np.abs(tau - pin_tau).max() <= 1e-12 * max(1.0, np.abs(pin_tau).max())
    assert np.abs(J - pin_J).max() <= 1e-12 * max(1.0, np.abs(pin_J).max())
    # Pinocchio's Python bindings have no second-order RNEA derivatives: H = Σλ∂²τ/∂x² is
    # checked against central differences (h = 1e-5) of λᵀ∂τ/∂x from the first-derivative
    # kernel, all 6n perturbed copies in one call (measured ≤ 1.1e-10 relative: h²
    # truncation and rounding/h)
    h = 1e-5
    x = np.concatenate([q, qd, qdd], axis=1)
    E = np.eye(3 * n) * h
    xs = np.concatenate([x[:, None] + E, x[:, None] - E], axis=1).reshape(-1, 3 * n)
    _, a, b, c = dynamics.inverse_dynamics_derivatives(
        model, xs[:, :n], xs[:, n : 2 * n], xs[:, 2 * n :], threads=1
    )
    lam_J = np.einsum("ti,tsjik->tsjk", lam, np.concatenate([a, b, c], axis=2)
                      .reshape(T, 2, 3 * n, n, 3 * n))  # fmt: skip
    H_fd = (lam_J[:, 0] - lam_J[:, 1]) / (2 * h)
    assert np.abs(H - H_fd).max() <= 1e-8 * np.abs(H).max()
