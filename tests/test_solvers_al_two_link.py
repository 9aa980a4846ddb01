"""The augmented Lagrangian on the torque-limited two-link from a cold start (issue 19).

The reproducer of the false ``infeasible``: the two-link arm (models/two_link.toml) with
hard |u| ≤ 9.7 N·m ([limits.force]) at m = 48 control points, started from the problem's
default guess (731 N·m over the limit near the ends), ended INFEASIBLE with the violation
stalled at 8.73 N·m, although IPOPT solves it and a warm start converges. Three causes, in
solvers/augmented_lagrangian.py's docstring: the inner and the restoration tests took the
user's "relative" criterion against |L_A| and |φ| (a subproblem "converged" with
‖∇L_A‖ = 1e20 once ρ was large, the restoration after 0 iterations with ‖∇φ‖ = 117), and,
without ALGENCAN's scaling, one ρ on rows whose gradients differ by 10⁴ sent the first
Newton step 13 rad away, to a true stationary point of the violation (the elbow swinging
an extra revolution; scipy's least_squares from there stays at 8.73 N·m).

Here, from the default guess, Newton's augmented Lagrangian converges at m = 12, 24, 48 to
IPOPT's J (cyipopt, IPOPT's own algorithm on the same objective, run to its tol 1e-12), and a
problem that is infeasible at the nodes by a proof (a damped rotor asked to move too far
too fast) still ends INFEASIBLE at every m. Degenerate vertices (more active rows than
variables) end at a KKT point with the multipliers returned (Hypothesis-generated).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from ci_require import require
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.models.problem import load_problem
from lienewton.solvers import BandedHessian, Status
from lienewton.solvers.constraints import RowSides
from lienewton.solvers.problems import BandedQuadratic, LinearConstraints, WithConstraints

LIMIT = 9.7
CTOL = 1e-6


def _two_link(m: int):
    p = load_problem("two_link").replace(control_points=m)
    return p.replace(force_limits={"shoulder": (-LIMIT, LIMIT), "elbow": (-LIMIT, LIMIT)})


@pytest.mark.parametrize("m", [12, 24, 48])
def test_cold_start_converges_to_ipopts_answer(m):
    require("cyipopt-wheels", "cyipopt")
    obj = build(_two_link(m)).objective
    cons = obj.constraints
    x0 = obj.x0
    assert np.abs(obj.torques(x0, obj.quad.t)).max() > LIMIT + 100  # far outside at the start
    ours = solvers.minimize(obj, "newton", tol=1e-6, criterion="relative")
    print(f"m = {m}: {ours.status.name}, J = {ours.fun!r}, {ours.outer_iterations} outer, "
          f"{ours.nit} inner, violation {ours.constraint_violation:.2e}")  # fmt: skip
    assert ours.status is Status.CONVERGED, ours.message
    c = cons.values(ours.x)
    assert np.maximum(np.maximum(cons.lower - c, c - cons.upper), 0).max() <= CTOL
    # IPOPT from the same guess, to IPOPT's own tol 1e-12 (at its default 1e-8 it stops
    # 1.2e-6 above the optimum at m = 48, measured)
    ref = solvers.minimize(obj, "ipopt", tol=1e-9, ipopt_tol=1e-12)
    assert ref.status is Status.CONVERGED, ref.message
    assert ours.fun == pytest.approx(ref.fun, rel=1e-8)
    np.testing.assert_allclose(ours.x, ref.x, atol=1e-6)
    # the same active set, and multipliers of the convention's signs on it
    lam = ours.multipliers
    on_hi, on_lo = c >= cons.upper - 1e-5, c <= cons.lower + 1e-5
    c_ref = cons.values(ref.x)
    np.testing.assert_array_equal(on_hi | on_lo, (c_ref >= cons.upper - 1e-5)
                                  | (c_ref <= cons.lower + 1e-5))  # fmt: skip
    assert (on_hi | on_lo).any()
    scale = np.abs(lam).max()
    assert np.all(lam[on_hi] >= -1e-6 * scale) and np.all(lam[on_lo] <= 1e-6 * scale)
    assert np.all(np.abs(lam[~(on_hi | on_lo)]) <= 1e-6 * scale)


@pytest.mark.slow
def test_the_cold_start_needs_the_scaling():
    """Without ALGENCAN's scaling (``scaling=False``, one ρ on all rows) the same cold start
    at m = 48 ends at a stationary point of the violation, which the infeasibility test
    reports as such; scipy's least_squares, from that point, cannot lower the violation
    either (so the verdict is true of the point), but from the guess it reaches zero."""
    scipy_optimize = require("scipy", "scipy.optimize")
    obj = build(_two_link(48)).objective
    cons = obj.constraints
    unscaled = solvers.minimize(obj, "newton", tol=1e-6, criterion="relative", scaling=False)
    assert unscaled.status is Status.INFEASIBLE and unscaled.constraint_violation > 1.0

    def residual(x):
        c = cons.values(x)
        return c - np.clip(c, cons.lower, cons.upper)

    def jacobian(x):
        c, Jc = cons.jacobian(x)
        violated = (c - np.clip(c, cons.lower, cons.upper)) != 0
        return Jc.toarray() * violated[:, None]

    phi = 0.5 * float(residual(unscaled.x) @ residual(unscaled.x))
    there = scipy_optimize.least_squares(residual, unscaled.x, jac=jacobian, method="trf",
                                         xtol=1e-15, ftol=1e-15, gtol=1e-15)  # fmt: skip
    # measured: ½‖v‖² from 4838.97 to 4838.93, the largest violation 8.73 N·m stays
    assert 0.5 * float(there.fun @ there.fun) >= phi * (1 - 1e-4)
    assert np.abs(there.fun).max() >= 0.99 * unscaled.constraint_violation
    start = scipy_optimize.least_squares(residual, obj.x0, jac=jacobian, method="trf",
                                         xtol=1e-15, ftol=1e-15, gtol=1e-15)  # fmt: skip
    assert np.abs(start.fun).max() <= 1e-6


DAMPED_XML = """<mujoco model="damped">
  <option gravity="0 0 0"/>
  <worldbody>
    <body name="rotor">
      <joint name="hinge" type="hinge" axis="0 0 1" damping="{b}"/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="drive" joint="hinge" gear="1" forcerange="-{f} {f}" forcelimited="true"/>
  </actuator>
</mujoco>
"""


@pytest.mark.parametrize("m", [12, 24, 48])
def test_a_truly_infeasible_problem_still_ends_infeasible(tmp_path: Path, m: int):
    """A rotor behind damping b = 20 N·m·s/rad moving Δq = 90° in t_f = 0.5 s, rest to
    rest: u = I q̈ + b q̇, and the Gauss–Legendre nodes integrate the spline's u exactly
    (q̇ is quadratic and q̈ linear on a cubic's span), so Σ_k w_k u(t_k) = ∫u dt = b Δq with
    Σ w_k = t_f: some node needs u ≥ b Δq / t_f = 62.8 N·m. A forcerange of 0.8 × that is
    infeasible at the nodes whatever the plan; it must end INFEASIBLE, with either
    criterion."""
    b, dq, t_f = 20.0, np.deg2rad(90.0), 0.5
    need = b * dq / t_f
    (tmp_path / "damped.xml").write_text(DAMPED_XML.format(b=b, f=0.8 * need))
    toml = tmp_path / "damped.toml"
    toml.write_text(f'name = "damped"\nmjcf = "damped.xml"\nt_f = {t_f}\n[start]\nhinge = 0.0\n'
                    f"[end]\nhinge = 90.0\n[spline]\ncontrol_points = {m}\n")  # fmt: skip
    obj = build(load_problem(toml)).objective
    for criterion, tol in (("relative", 1e-6), ("absolute", 1e-8)):
        result = solvers.minimize(obj, "newton", tol=tol, criterion=criterion)
        assert result.status is Status.INFEASIBLE and not result.success, result.message
        # the smallest violation is at least the bound's gap, 0.2 × need, at the nodes
        assert result.constraint_violation >= 0.2 * need * (1 - 1e-9)
        assert "minimising the violation alone" in result.detail or "rho_max" in result.detail


@st.composite
def degenerate_qps(draw):
    """½xᵀHx − cᵀx (H banded, diagonally dominant) with m > N rows a_i·x ≤ a_i·x_f that all
    pass through one point x_f, and c = H x_f + Σ_{i∈P} λ_i a_i with λ_i > 0 on a random
    nonempty subset P: x_f is the unique minimiser, a vertex where more rows are active than
    there are variables (LICQ fails; the multipliers are not unique)."""
    n = draw(st.integers(2, 12))
    b = draw(st.integers(1, min(3, n - 1)))
    m = draw(st.integers(n + 1, 2 * n + 2))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    H = np.zeros((n, n))
    for k in range(1, b + 1):
        off = rng.uniform(-1, 1, n - k)
        H[np.arange(k, n), np.arange(n - k)] = off
        H[np.arange(n - k), np.arange(k, n)] = off
    H += np.diag(np.abs(H).sum(axis=1) + rng.uniform(0.5, 2.0, n))
    A = np.zeros((m, n))
    for i in range(m):
        start = rng.integers(0, n - b)
        A[i, start : start + b + 1] = rng.normal(size=b + 1)
    x_f = rng.normal(size=n)
    weights = np.where(rng.uniform(size=m) < 0.7, rng.uniform(0.1, 2.0, m), 0.0)
    weights[rng.integers(0, m)] = 1.0  # at least one row with a positive multiplier
    c = H @ x_f + A.T @ weights
    objective = BandedQuadratic(BandedHessian.from_dense(H, b), c)
    cons = LinearConstraints(A, np.full(m, -np.inf), A @ x_f, bandwidth=b)
    return WithConstraints(objective, cons), x_f, weights


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(degenerate_qps())
def test_degenerate_vertices_end_at_a_kkt_point(case):
    """Converged only by the KKT test: at the returned x with the returned multipliers,
    stationarity ≤ tol, violation and complementarity ≤ ctol, and each multiplier of its
    side's sign; x is the known vertex."""
    problem, x_f, lam_star = case
    result = solvers.minimize(problem, "newton", tol=1e-8)
    assert result.status is Status.CONVERGED, result.message
    cons = problem.constraints
    c, Jc = cons.jacobian(result.x)
    lam = result.multipliers
    g = problem.grad(result.x)[1] + Jc.T @ lam
    assert np.linalg.norm(g) <= 1e-8 * (1 + 1e-9)
    assert np.maximum(c - cons.upper, 0).max() <= CTOL
    sides = RowSides.of(cons)
    assert np.all(lam[sides.up] >= 0)
    assert np.abs(np.minimum(lam, cons.upper - c)).max() <= CTOL
    # x is the vertex up to the tolerances: with d = x − x_f, the two stationarity
    # conditions Hx − c + Aᵀλ = r (‖r‖ ≤ tol) and H x_f − c + Aᵀλ* = 0 give
    # dᵀHd = dᵀr − λᵀ(A d) + λ*ᵀ(A d), with A d = c(x) − upper ≤ ctol, λ* ≥ 0 and
    # λ_i (upper_i − c_i) ≤ ctol·max(λ_i, upper_i − c_i) by complementarity
    # (measured ‖d‖ up to 2.2e-6: the AL ends up to ctol outside the vertex)
    d = result.x - x_f
    H = problem.objective.A.to_dense()
    slack = cons.upper - c
    bound = (np.linalg.norm(d) * 1e-8 + CTOL * np.abs(lam_star).sum()
             + CTOL * np.maximum(np.abs(lam), np.abs(slack)).sum())  # fmt: skip
    assert d @ H @ d <= bound * (1 + 1e-9) + 1e-15
