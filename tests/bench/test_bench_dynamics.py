"""Dynamics-core benchmarks: a 7-DOF spatial chain, T = 256 samples.

Run with ``python -m pytest tests/bench --benchmark-only``; the ratios to
each baseline, measured in the same run, are printed after the table.
CI runs them with ``--benchmark-disable`` (each body once, as a smoke test).

Baselines:
* ``pin_loop``: Pinocchio's ``computeRNEADerivatives`` called per sample
  from Python, copying dtau_dq, dtau_dv and M out, which is what a Python
  user of Pinocchio gets.  Its per-call floor is ``pin_floor``: ``rnea`` on
  a 1-DOF model, looped the same way.
* ``fd_first``: central differences of our own ``inverse_dynamics``, all 6n
  perturbed copies batched into one call (the most favourable form for FD).

Ours run single-threaded (``threads=1``) for a like-for-like comparison
with the single-threaded Pinocchio loop; ``*_2threads`` shows the batch
split over the machine's two cores.
"""

from __future__ import annotations

import numpy as np
import pytest
from ci_require import require

from lienewton import dynamics, models
from lienewton.harness.bench.pinocchio_rows import pinocchio_derivatives
from randmodels import chain_xml

pin = require("pin", "pinocchio")

T = 256
N = 7
H_FD = 1e-6


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    # No passive terms: Pinocchio's RNEA has no damping or springs.
    xml = chain_xml(N, passive=False)
    path = tmp_path_factory.mktemp("bench") / "chain7.xml"
    path.write_text(xml)
    rng = np.random.default_rng(0)
    q, qd, qdd, lam = (rng.uniform(-1, 1, (T, N)) for _ in range(4))
    return models.load_mjcf(xml), pin.buildModelFromMJCF(str(path)), (q, qd, qdd, lam)


@pytest.fixture(scope="module")
def pin_floor_model(tmp_path_factory):
    path = tmp_path_factory.mktemp("bench") / "chain1.xml"
    path.write_text(chain_xml(1, passive=False))
    return pin.buildModelFromMJCF(str(path))


def _fd_first(model, q, qd, qdd):
    """(T, n, 3n) by central differences, one batched call."""
    T_, n = q.shape
    x = np.concatenate([q, qd, qdd], axis=1)  # (T, 3n)
    E = np.eye(3 * n) * H_FD
    xs = np.concatenate([x[:, None] + E, x[:, None] - E], axis=1).reshape(-1, 3 * n)
    tau = dynamics.inverse_dynamics(model, xs[:, :n], xs[:, n : 2 * n], xs[:, 2 * n :], threads=1)
    tau = tau.reshape(T_, 2, 3 * n, n)
    return np.swapaxes((tau[:, 0] - tau[:, 1]) / (2 * H_FD), 1, 2)


GROUP = "dynamics 7-DOF T=256"


@pytest.mark.benchmark(group=GROUP)
def test_pin_loop(benchmark, chain):
    _, pm, (q, qd, qdd, _) = chain
    pd = pm.createData()
    out = benchmark(pinocchio_derivatives, pm, pd, q, qd, qdd)
    ours = dynamics.inverse_dynamics_derivatives(chain[0], q, qd, qdd)
    # the two engines agree on what is being timed
    assert np.abs(out[:, 2] - ours[3]).max() < 1e-9 * np.abs(ours[3]).max()


@pytest.mark.benchmark(group=GROUP)
def test_pin_floor(benchmark, pin_floor_model, chain):
    q = chain[2][0][:, :1].copy()
    pd = pin_floor_model.createData()
    tau = np.empty_like(q)

    def loop():
        for t in range(q.shape[0]):  # copying τ out, as test_pin_loop copies its matrices
            tau[t] = pin.rnea(pin_floor_model, pd, q[t], q[t], q[t])
        return tau

    benchmark.extra_info["baseline"] = "test_pin_loop"
    out = benchmark(loop)
    # what was timed is the 1-DOF chain's inverse dynamics: ours agree (7e-16 relative)
    ours = dynamics.inverse_dynamics(models.load_mjcf(chain_xml(1, passive=False)), q, q, q)
    assert np.abs(out - ours).max() <= 1e-12 * np.abs(ours).max()


@pytest.mark.benchmark(group=GROUP)
def test_ours_inverse_dynamics(benchmark, chain):
    model, _, (q, qd, qdd, _) = chain
    benchmark.extra_info["baseline"] = "test_pin_loop"
    tau = benchmark(dynamics.inverse_dynamics, model, q, qd, qdd, threads=1)
    assert tau.shape == (T, N)


@pytest.mark.benchmark(group=GROUP)
def test_ours_first_derivatives(benchmark, chain):
    model, _, (q, qd, qdd, _) = chain
    benchmark.extra_info["baseline"] = "test_pin_loop"
    out = benchmark(dynamics.inverse_dynamics_derivatives, model, q, qd, qdd, threads=1)
    assert out[1].shape == (T, N, N)


@pytest.mark.benchmark(group=GROUP)
def test_ours_first_derivatives_2threads(benchmark, chain):
    model, _, (q, qd, qdd, _) = chain
    benchmark.extra_info["baseline"] = "test_pin_loop"
    out = benchmark(dynamics.inverse_dynamics_derivatives, model, q, qd, qdd, threads=2)
    # the samples split over two threads, each computed as with one: bit for bit the same
    one = dynamics.inverse_dynamics_derivatives(model, q, qd, qdd, threads=1)
    assert all(np.array_equal(a, b) for a, b in zip(out, one, strict=True))


@pytest.mark.benchmark(group=GROUP)
def test_ours_second_order(benchmark, chain):
    """τ, ∂τ/∂x and the λ-contraction together: one Newton evaluation's worth."""
    model, _, (q, qd, qdd, lam) = chain
    benchmark.extra_info["baseline"] = "test_pin_loop"
    out = benchmark(dynamics.inverse_dynamics_second_order, model, q, qd, qdd, lam, threads=1)
    assert out[2].shape == (T, 3 * N, 3 * N)


@pytest.mark.benchmark(group=GROUP)
def test_ours_second_order_2threads(benchmark, chain):
    model, _, (q, qd, qdd, lam) = chain
    benchmark.extra_info["baseline"] = "test_pin_loop"
    out = benchmark(dynamics.inverse_dynamics_second_order, model, q, qd, qdd, lam, threads=2)
    one = dynamics.inverse_dynamics_second_order(model, q, qd, qdd, lam, threads=1)
    assert all(np.array_equal(a, b) for a, b in zip(out, one, strict=True))


@pytest.mark.benchmark(group=GROUP)
def test_fd_first(benchmark, chain):
    model, _, (q, qd, qdd, _) = chain
    benchmark.extra_info["baseline"] = "test_ours_first_derivatives"
    J = benchmark(_fd_first, model, q, qd, qdd)
    _, dq, dqd, dqdd = dynamics.inverse_dynamics_derivatives(model, q, qd, qdd)
    exact = np.concatenate([dq, dqd, dqdd], axis=2)
    assert np.linalg.norm(J - exact) <= 1e-6 * np.linalg.norm(exact)


@pytest.mark.benchmark(group=GROUP)
def test_reference_first_derivatives(benchmark, chain):
    """The plain numpy reference path, for scale."""
    model, _, (q, qd, qdd, _) = chain
    benchmark.extra_info["baseline"] = "test_ours_first_derivatives"
    out = benchmark.pedantic(
        dynamics.reference.inverse_dynamics_derivatives, (model, q, qd, qdd), rounds=5
    )
    # the same τ, ∂τ/∂q, ∂τ/∂q̇, M as the compiled path (measured ≤ 9e-16 relative)
    compiled = dynamics.inverse_dynamics_derivatives(model, q, qd, qdd, threads=1)
    for a, b in zip(out, compiled, strict=True):
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
