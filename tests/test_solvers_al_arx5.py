"""The ARX5's J = 61.2 (issue 19): a genuine local minimum, not an artefact of the augmented
Lagrangian.

models/robots/arx5.toml has hard ctrl limits ±50 N·m by default; newton and bfgs stop at
J = 61.22 where IPOPT from the same guess finds 19.25 (33.43 with mu_strategy=adaptive).
At 61.22 no limit row is near its bound (the largest |u| is 10.5 N·m) and the multipliers
are zero, so the PHR terms vanish there and L_A = J: the point is a stationary point of J
over the control-point box (12 control points on their upper bounds, pushed outwards).
Checked against what we did not write: IPOPT started there stays there, IPOPT without the
limit rows reaches the same point from the guess (so 19.25 is IPOPT's path through another
basin with the rows, not a better answer we missed), and the reduced Hessian on the free
control points is positive definite.
"""

from __future__ import annotations

import numpy as np
import pytest
from ci_require import require
from regression import ARX5

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.models.problem import load_problem
from lienewton.solvers import BandedHessian, Status

ARX5_J = float(ARX5.value[1])  # what `lienewton solve` prints (tests/regression.py)


@pytest.fixture(scope="module")
def arx5():
    require("robosuite-models")  # the test extra: CI fails without it
    problem = load_problem("arx5")
    return problem, build(problem).objective


def test_the_al_point_is_a_local_minimum_of_the_box_constrained_cost(arx5):
    require("cyipopt-wheels", "cyipopt")
    problem, obj = arx5
    cons = obj.constraints
    ours = solvers.minimize(obj, "newton", tol=1e-6, criterion="relative")
    assert ours.status is Status.CONVERGED, ours.message
    assert ours.fun == pytest.approx(ARX5_J, rel=1e-7), ARX5.explain(ours.fun)
    c = cons.values(ours.x)
    assert np.minimum(cons.upper - c, c - cons.lower).min() > 30.0  # no row near a bound
    assert np.abs(ours.multipliers).max() == 0.0
    # IPOPT from our point stays; without the rows, IPOPT from the guess comes here too
    stay = solvers.minimize(obj, "ipopt", x0=ours.x, tol=1e-8)
    assert stay.status is Status.CONVERGED
    assert stay.fun == pytest.approx(ours.fun, rel=1e-8)
    np.testing.assert_allclose(stay.x, ours.x, atol=1e-5)
    free_obj = build(problem.replace(limits_actuators="off")).objective
    assert getattr(free_obj, "constraints", None) is None
    plain = solvers.minimize(free_obj, "ipopt", tol=1e-8)
    assert plain.fun == pytest.approx(ours.fun, rel=1e-7)
    np.testing.assert_allclose(plain.x, ours.x, atol=1e-4)
    # second order: the box's active bounds pushed outwards, the reduced Hessian positive
    f, g, H = obj.hess(ours.x)
    H = H.to_dense() if isinstance(H, BandedHessian) else np.asarray(H)
    at_lo, at_hi = ours.x <= obj.lower + 1e-9, ours.x >= obj.upper - 1e-9
    assert at_hi.any()
    assert np.all(g[at_hi] < 0) and np.all(g[at_lo] > 0)
    free = ~(at_lo | at_hi)
    assert np.linalg.norm(g[free]) <= 1e-6 * max(1.0, abs(f))
    assert np.linalg.eigvalsh(H[np.ix_(free, free)]).min() > 0


@pytest.mark.parametrize("options", [{}, {"mu_strategy": "adaptive"}], ids=["monotone", "adaptive"])
def test_ipopts_other_points_are_kkt_points_for_us_too(arx5, options):
    """IPOPT's answers depend on its barrier strategy (measured: 19.25 with the monotone
    default, 33.43 with ``mu_strategy=adaptive``, with cyipopt-wheels 1.7's IPOPT and MUMPS;
    another build may find others, so no J is pinned): other local minima than ours from the
    guess, each a KKT point where our augmented Lagrangian, started there, stays."""
    require("cyipopt-wheels", "cyipopt")
    _, obj = arx5
    theirs = solvers.minimize(obj, "ipopt", tol=1e-6, criterion="relative", **options)
    assert theirs.status is Status.CONVERGED
    assert abs(theirs.fun - ARX5_J) > 1e-3 * ARX5_J  # not the point ours reach from the guess
    ours = solvers.minimize(obj, "newton", x0=theirs.x, tol=1e-6, criterion="relative")
    assert ours.status is Status.CONVERGED and ours.nit <= 2
    assert ours.fun == pytest.approx(theirs.fun, rel=1e-7)
