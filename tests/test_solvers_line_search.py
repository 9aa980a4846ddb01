"""Line searches, box helpers and the BFGS building blocks, checked against their definitions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from lienewton.solvers import Status
from lienewton.solvers.bfgs import bfgs_direction, bfgs_update
from lienewton.solvers.bounds import Box
from lienewton.solvers.line_search import armijo_arc, strong_wolfe
from lienewton.solvers.problems import Rosenbrock

ROSEN = Rosenbrock(2)
X0 = ROSEN.x0
F0, G0 = ROSEN.grad(X0)
UNBOUNDED = Box.from_bounds(2, None, None)
NONE_ACTIVE = np.zeros(2, dtype=bool)


@pytest.mark.parametrize("c2", [0.9, 0.1])
def test_strong_wolfe_conditions_hold(c2):
    d = -G0
    ls = strong_wolfe(ROSEN.grad, X0, F0, G0, d, alpha0=1.0, c2=c2)
    assert ls.status is None and ls.curvature
    f, g = ROSEN.grad(ls.x)
    assert ls.f == f
    assert f <= F0 + 1e-4 * ls.alpha * (G0 @ d)
    assert abs(g @ d) <= c2 * abs(G0 @ d)


def test_strong_wolfe_extrapolates_a_short_first_step():
    d = -G0 / np.linalg.norm(G0)
    ls = strong_wolfe(ROSEN.grad, X0, F0, G0, d, alpha0=1e-6)
    assert ls.status is None and ls.alpha > 1e-5


def test_strong_wolfe_shortens_infeasible_steps():
    def fg(x):
        return (np.inf, np.full(2, np.nan)) if np.abs(x - X0).max() > 0.01 else ROSEN.grad(x)

    ls = strong_wolfe(fg, X0, F0, G0, -G0, alpha0=1.0)
    assert ls.status is None and np.abs(ls.x - X0).max() <= 0.01 and ls.f < F0


def test_strong_wolfe_reports_nan():
    ls = strong_wolfe(lambda x: (np.nan, G0), X0, F0, G0, -G0)
    assert ls.status is Status.NON_FINITE


def test_strong_wolfe_fails_on_an_ascent_direction():
    ls = strong_wolfe(ROSEN.grad, X0, F0, G0, G0)
    assert ls.status is Status.LINE_SEARCH_FAILED
    np.testing.assert_array_equal(ls.x, X0)


def test_strong_wolfe_stops_at_alpha_max():
    """Along a direction of steady descent, the search ends at the cap with decrease."""

    def fg(x):
        return float(-x.sum()), -np.ones(2)

    ls = strong_wolfe(fg, np.zeros(2), 0.0, -np.ones(2), np.ones(2), alpha0=1.0, alpha_max=3.0)
    assert ls.status is None and ls.alpha == 3.0 and not ls.curvature


def test_armijo_takes_the_full_newton_step_when_it_decreases_enough():
    q = lambda x: float(x @ x)
    x, g = np.array([1.0, -2.0]), np.array([2.0, -4.0])
    ls = armijo_arc(q, x, q(x), g, -x, UNBOUNDED, NONE_ACTIVE)
    assert ls.status is None and ls.alpha == 1.0 and ls.f == 0.0


def test_armijo_backtracks_past_infeasible_points():
    calls = []

    def fun(x):
        calls.append(x.copy())
        return np.inf if np.abs(x).max() > 0.5 else float(x @ x)

    x = np.array([0.4, 0.0])
    ls = armijo_arc(fun, x, fun(x), 2 * x, np.array([-10.0, 0.0]), UNBOUNDED, NONE_ACTIVE)
    assert ls.status is None and ls.alpha == 0.0625  # 1, 1/2, 1/4, 1/8 land at |x| > 0.5
    assert ls.f < 0.16


def test_armijo_reports_nan_and_failure():
    x = np.array([1.0, 1.0])
    nan = armijo_arc(lambda z: np.nan, x, 2.0, 2 * x, -x, UNBOUNDED, NONE_ACTIVE)
    assert nan.status is Status.NON_FINITE
    ascent = armijo_arc(lambda z: float(z @ z), x, 2.0, 2 * x, x, UNBOUNDED, NONE_ACTIVE)
    assert ascent.status is Status.LINE_SEARCH_FAILED and ascent.alpha == 0.0


def test_armijo_arc_projects_onto_the_box():
    box = Box.from_bounds(2, np.array([0.0, -np.inf]), np.array([np.inf, np.inf]))
    fun = lambda x: float(((x - np.array([-1.0, 1.0])) ** 2).sum())
    x = np.array([0.0, 0.0])
    g = 2 * (x - np.array([-1.0, 1.0]))  # (2, -2): pushes x_0 below its bound
    active = box.active(x, g, 1e-3)
    np.testing.assert_array_equal(active, [True, False])
    ls = armijo_arc(fun, x, fun(x), g, -g / 2, box, active)
    assert ls.status is None
    np.testing.assert_array_equal(ls.x, [0.0, 1.0])


def test_box_helpers():
    box = Box.from_bounds(3, np.array([0.0, 0.0, -np.inf]), np.array([1.0, np.inf, np.inf]))
    x = np.array([0.0, 0.5, 3.0])
    g = np.array([1.0, -2.0, 4.0])
    np.testing.assert_array_equal(box.projected_gradient(x, g), [0.0, -2.0, 4.0])
    assert box.step_to_boundary(x, np.array([0.0, -1.0, 1.0])) == 0.5
    assert box.step_to_boundary(x, np.array([1.0, 1.0, 1.0])) == 1.0
    lower, upper = box.at_bounds(np.array([0.0, 1e-20, 5.0]))
    np.testing.assert_array_equal(lower, [True, True, False])
    np.testing.assert_array_equal(upper, [False, False, False])
    assert not Box.from_bounds(3, None, None).bounded


@st.composite
def spd(draw):
    n = draw(st.integers(2, 12))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    A = rng.standard_normal((n, n))
    return A @ A.T + n * np.eye(n), rng


@given(spd())
def test_bfgs_update_satisfies_the_secant_condition(case):
    M, rng = case
    s = rng.standard_normal(len(M))
    y = s + 0.1 * rng.standard_normal(len(M))
    if s @ y <= 0:
        y = -y
    M1 = bfgs_update(M, s, y)
    np.testing.assert_allclose(M1 @ y, s, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(M1, M1.T, rtol=1e-12, atol=1e-12)
    assert np.linalg.eigvalsh(M1).min() > 0


@given(spd())
def test_bfgs_free_direction_uses_the_inverse_of_the_free_block(case):
    M, rng = case
    n = len(M)
    g = rng.standard_normal(n)
    active = rng.random(n) < 0.4
    active[0], active[-1] = True, False
    d = bfgs_direction(M, g, active)
    free = ~active
    B = np.linalg.inv(M)
    np.testing.assert_allclose(
        d[free], -np.linalg.solve(B[np.ix_(free, free)], g[free]), rtol=1e-8, atol=1e-10
    )
    np.testing.assert_allclose(d[active], -np.diag(M)[active] * g[active])
