"""The built-in methods' option values (solvers/options_check.py) and huge finite bounds.

Every keyword option of steepest_descent, newton, bfgs, fd_newton, fd_newton_f and fd_bfgs
(and the augmented Lagrangian's, for the methods that take constraints) is checked before
the run: a value of the wrong type (a str for a number, 1 for a bool) or out of its range
is refused with one line naming the method, the option and the value, on an
unconstrained problem (two_link) and a constrained one (cartpole); values at the edges of
the ranges still run. A constraint bound near the float limit (1e300, 1.7e308) gives no
RuntimeWarning: the PHR penalty does not form ρ·slack² on inactive sides
(solvers/augmented_lagrangian.py, ``penalty``), with every other value unchanged.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from lienewton.dynamics.build import build
from lienewton.models.problem import load_problem
from lienewton.solvers import Result, SolverError, method_options, minimize
from lienewton.solvers import augmented_lagrangian as al
from lienewton.solvers.constraints import RowSides
from lienewton.solvers.newton import newton

ROOT = Path(__file__).resolve().parents[1]
CONSTRAINED = ("steepest_descent", "newton", "bfgs")
BUILTINS = CONSTRAINED + ("fd_newton", "fd_newton_f", "fd_bfgs")
NAN, INF = math.nan, math.inf

# option -> values each refused (a str, a bool for a number, a number for a bool, and the
# ends of the range just outside it)
BAD: dict[str, list] = {
    "eps_active": [-1, 0, INF, NAN, "abc", True],
    "c1": [0, 1, 2, -1e-4, NAN, "abc", True],
    "shrink": [0, 1, 1.5, -0.5, "abc", True],
    "max_backtracks": [0, -1, 2.5, 3.0, "abc", True],
    "beta": [0, 1, 2, -1e-8, INF, "abc", False],
    "mu_growth": [1, 0.5, INF, "abc", True],
    "mu_decay": [0.5, 0, INF, NAN, "abc"],
    "c2": [1e-4, 1e-5, 1, 0.0, "abc", True],
    "max_wolfe_evals": [0, 1.5, "abc", True],
    "initial_step": ["big", 1, None],
    "hessian": ["sparse", 1, None],
    "ctol": ["abc", 0, -1e-6, INF, NAN, True],
    "max_outer": [0, -1, 2.5, 50.0, "abc", True],
    "rho0": [0, -1, INF, NAN, 1e30, "abc", True],
    "rho_growth": [1, 0.5, INF, "abc", True],
    "rho_ratio": [0, 1, 1.5, "abc", True],
    "rho_max": [0, -1, INF, "abc", True],
    "multiplier_bound": [0, -1, INF, "abc", True],
    "multipliers0": ["abc", [NAN], [True, False], [[1.0], [1.0, 2.0]], 1j],
    "scaling": ["maybe", 1, 0, None, "true"],
    "accelerate": ["maybe", 1, "false"],
    "warm_start": [1, "yes", None],
}
# the common keyword that a method takes as an option (minimize passes it as a bool)
BAD_GAUSS_NEWTON = ["maybe", 1, None]

CASES = [
    pytest.param(method, option, bad, id=f"{method}-{option}={bad!r}")
    for method in BUILTINS
    for option in sorted(method_options(method))
    for bad in BAD[option]
]
AL_OPTIONS = sorted(method_options("newton") - method_options("fd_newton"))


@pytest.fixture(scope="module")
def two_link():
    return build(load_problem("two_link")).objective


@pytest.fixture(scope="module")
def cartpole():
    return build(load_problem("cartpole")).objective


def refused(problem, method: str, option: str, bad, **kw) -> str:
    with pytest.raises(SolverError) as err:
        minimize(problem, method=method, **{option: bad}, **kw)
    message = str(err.value)
    assert "\n" not in message
    assert f"method '{method}': {option} must be " in message
    assert message.endswith(f"got {bad!r}")
    return message


def test_every_option_of_every_builtin_has_bad_values():
    assert {o for m in BUILTINS for o in method_options(m)} == set(BAD)


@pytest.mark.parametrize(("method", "option", "bad"), CASES)
def test_bad_value_is_refused_naming_the_option(two_link, method, option, bad):
    refused(two_link, method, option, bad)


@pytest.mark.parametrize("method", CONSTRAINED)
@pytest.mark.parametrize("option", AL_OPTIONS)
def test_bad_value_on_a_constrained_problem_is_refused(cartpole, method, option):
    for bad in BAD[option]:
        refused(cartpole, method, option, bad)


@pytest.mark.parametrize("method", CONSTRAINED)
def test_ctol_as_a_string_is_an_error_not_a_type_error(cartpole, method):
    # the audit's traceback: '>' not supported between 'str' and 'int'
    message = refused(cartpole, method, "ctol", "abc")
    assert "positive finite real number" in message


def test_messages_give_the_valid_range(two_link):
    assert refused(two_link, "newton", "beta", 2).startswith(
        "method 'newton': beta must be a real number in (0, 1)")
    assert "a positive integer" in refused(two_link, "newton", "max_backtracks", 0)
    assert "True or False" in refused(two_link, "newton", "scaling", "maybe")
    # Wolfe's c1 < c2: against the other option's value, under the option given
    assert "in (c1 = 0.0001, 1)" in refused(two_link, "bfgs", "c2", 1e-5)
    assert "in (0, c2 = 0.9)" in refused(two_link, "bfgs", "c1", 0.95)
    assert "in (0, rho_max = 1e+20]" in refused(two_link, "newton", "rho0", 1e30)
    assert "one of ('dense', 'grouped')" in refused(two_link, "fd_newton", "hessian", "x")


def test_c1_and_c2_inconsistent_together(two_link):
    with pytest.raises(SolverError, match=r"method 'bfgs': c1 must be .*c2 = 0.3"):
        minimize(two_link, method="bfgs", c1=0.5, c2=0.3)


@pytest.mark.parametrize("bad", BAD_GAUSS_NEWTON)
def test_gauss_newton_must_be_a_bool(two_link, bad):
    with pytest.raises(SolverError, match=f"method 'newton': gauss_newton must be True or "
                                          f"False, got {bad!r}"):  # fmt: skip
        newton(two_link, gauss_newton=bad)


def test_multipliers0_of_the_wrong_length_names_the_method(cartpole):
    with pytest.raises(SolverError, match=r"method 'newton': multipliers0 must be finite "
                                          r"with shape \(384,\)"):  # fmt: skip
        minimize(cartpole, method="newton", multipliers0=[0.0, 1.0])


# option -> values at the edges of its range (or the audit's, where valid), each of which
# must run; with max_iter 2 a run is milliseconds
GOOD: dict[str, list] = {
    "eps_active": [1e-300, 1e10],
    "c1": [1e-12, 0.5],
    "shrink": [1e-3, 0.1, 0.999],
    "max_backtracks": [1, np.int64(5)],
    "beta": [1e-300, 0.999],
    "mu_growth": [1.001, 1e3],
    "mu_decay": [1, 5, 4.0],  # 5 divides the last shift by 5: valid (the default is 4)
    "c2": [2e-4, 0.999],
    "max_wolfe_evals": [1],
    "initial_step": ["unit", "interpolate"],
    "hessian": ["dense", "grouped"],
}
GOOD_CASES = [
    pytest.param(method, option, value, id=f"{method}-{option}={value!r}")
    for method in BUILTINS
    for option in sorted(method_options(method) & set(GOOD))
    for value in GOOD[option]
]


@pytest.mark.parametrize(("method", "option", "value"), GOOD_CASES)
def test_valid_edge_values_run(two_link, method, option, value):
    assert isinstance(minimize(two_link, method=method, max_iter=2, **{option: value}), Result)


GOOD_AL: list[dict] = [
    {"ctol": 1e-12}, {"ctol": 1e3}, {"max_outer": 1}, {"max_outer": np.int64(2)},
    {"rho0": 1e-8}, {"rho0": 1e20}, {"rho0": None}, {"rho_growth": 1.01},
    {"rho_ratio": 1e-6}, {"rho_ratio": 0.999}, {"rho_max": 1e-3},
    {"multiplier_bound": 1.0}, {"multipliers0": None}, {"scaling": False},
    {"scaling": np.bool_(True)}, {"accelerate": None}, {"accelerate": False},
]


@pytest.mark.parametrize("method", CONSTRAINED)
def test_valid_edge_al_values_run(cartpole, two_link, method):
    m = cartpole.constraints.m
    for options in [*GOOD_AL, {"multipliers0": np.zeros(m)}, {"multipliers0": [0] * m}]:
        for problem in (cartpole, two_link):  # unconstrained: checked, then unused
            kw = {"max_outer": 2, **options}
            assert isinstance(minimize(problem, method=method, max_iter=2, **kw), Result)
    if method == "newton":
        r = minimize(cartpole, method="newton", max_iter=2, max_outer=1, accelerate=True,
                     warm_start=True)  # fmt: skip
        assert isinstance(r, Result)


def test_default_runs_are_unchanged_by_the_checks(two_link):
    # the defaults given explicitly are the defaults
    a = minimize(two_link, method="newton")
    b = minimize(two_link, method="newton", beta=1e-8, mu_growth=2.0, mu_decay=4.0, c1=1e-4,
                 shrink=0.5, max_backtracks=60, eps_active=1e-3)  # fmt: skip
    assert a.nit == b.nit and np.array_equal(a.x, b.x)


# Huge finite bounds.


@pytest.fixture(scope="module")
def cartpole_huge_limits(tmp_path_factory):
    """cartpole with a force limit of 1.7e308 N on the cart and a velocity limit of 1e300
    degrees/s on the pole: finite rows that can never be active."""
    path = tmp_path_factory.mktemp("huge") / "cartpole_huge.toml"
    text = (ROOT / "models" / "robots" / "cartpole.toml").read_text()
    path.write_text(text + "\n[limits.force]\nslider = 1.7e308\n\n"
                    "[limits.velocity]\nhinge_1 = 1e300\n")  # fmt: skip
    return build(load_problem(path)).objective


@pytest.mark.parametrize(
    ("method", "options"),
    [("newton", {}), ("newton", {"scaling": False, "rho0": 1e12, "max_outer": 3}),
     ("bfgs", {"max_iter": 30, "max_outer": 3}),
     ("steepest_descent", {"max_iter": 30, "max_outer": 2})],
)  # fmt: skip
def test_huge_finite_bounds_raise_no_runtime_warning(cartpole_huge_limits, cartpole, method,
                                                     options):  # fmt: skip
    obj = cartpole_huge_limits
    assert np.nanmax(np.abs(np.where(np.isfinite(obj.constraints.upper),
                                     obj.constraints.upper, np.nan))) >= 1e300  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = minimize(obj, method=method, **options)
    assert np.isfinite(r.fun) and np.isfinite(r.x).all()
    if method == "newton" and not options:
        # the far rows never act: the optimum is cartpole's
        assert r.success
        assert r.fun == pytest.approx(minimize(cartpole, method="newton").fun, rel=1e-7)


def _penalty_reference(c, sides, rho, lam, mu_up, mu_lo):
    """The PHR terms as computed before the overflow fix (both branches formed)."""
    h = np.where(sides.eq, c - sides.upper0, 0.0)
    g_up = np.where(sides.up, c - sides.upper0, 0.0)
    g_lo = np.where(sides.lo, sides.lower0 - c, 0.0)
    t_up = np.where(sides.up, mu_up + rho * g_up, 0.0)
    t_lo = np.where(sides.lo, mu_lo + rho * g_lo, 0.0)
    on_up, on_lo = t_up > 0, t_lo > 0
    value = float(
        np.sum(h * (lam + 0.5 * rho * h))
        + np.sum(np.where(on_up, g_up * (mu_up + 0.5 * rho * g_up), -(mu_up**2) / (2 * rho)))
        + np.sum(np.where(on_lo, g_lo * (mu_lo + 0.5 * rho * g_lo), -(mu_lo**2) / (2 * rho)))
    )
    new_up, new_lo = np.maximum(t_up, 0.0), np.maximum(t_lo, 0.0)
    psi = np.where(sides.eq, lam + rho * h, 0.0) + new_up - new_lo
    return value, psi, rho * (sides.eq.astype(float) + on_up + on_lo), new_up, new_lo


class _Rows:
    """Just the bounds of some rows (what RowSides reads)."""

    def __init__(self, lower, upper):
        self.m, self.lower, self.upper = len(lower), np.asarray(lower), np.asarray(upper)

    def label(self, i: int) -> str:
        return f"row {i}"


@pytest.mark.parametrize("seed", range(20))
def test_penalty_is_unchanged_for_normal_bounds(seed):
    rng = np.random.default_rng(seed)
    m = 40
    mid, half = rng.normal(size=m), rng.exponential(size=m)
    lower = np.where(rng.random(m) < 0.7, mid - half, -np.inf)
    upper = np.where(rng.random(m) < 0.7, mid + half, np.inf)
    eq = rng.random(m) < 0.2
    lower[eq] = upper[eq] = mid[eq]
    sides = RowSides.of(_Rows(lower, upper))
    c = 2 * rng.normal(size=m)
    rho = float(10.0 ** rng.uniform(-8, 12)) * (rng.random(m) + 0.5)
    lam, mu_up, mu_lo = rng.normal(size=m), rng.exponential(size=m), rng.exponential(size=m)
    mu_up[rng.random(m) < 0.3] = 0.0
    new = al.penalty(c, sides, rho, lam, mu_up, mu_lo)
    value, psi, d, up, lo = _penalty_reference(c, sides, rho, lam, mu_up, mu_lo)
    assert new.value == value  # bit for bit
    for a, b in ((new.psi, psi), (new.d, d), (new.mu_up, up), (new.mu_lo, lo)):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("bound", [1e300, 1e307, 1.7e308])
@pytest.mark.parametrize("rho", [1e-8, 1.0, 1e20])
def test_penalty_at_huge_bounds_is_finite_without_warning(bound, rho):
    sides = RowSides.of(_Rows([-bound, -bound, -1.0], [bound, 2.0, bound]))
    c = np.array([0.5, 1.0, 3.0])
    mu = np.array([0.0, 1.0, 2.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p = al.penalty(c, sides, rho, np.zeros(3), mu, mu[::-1].copy())
    assert math.isfinite(p.value) and np.isfinite(p.psi).all()
    # the far sides are inactive; row 1's upper side (c = 1 ≤ 2) as ρ decides
    assert p.mu_lo[0] == 0 and p.mu_up[0] == 0 and p.mu_up[2] == 0 and p.mu_lo[1] == 0


@pytest.mark.parametrize("kwargs, message", [
    ({"tol": "abc"}, "tol must be a positive finite real number, got 'abc'"),
    ({"tol": True}, "tol must be a positive finite real number, got True"),
    ({"max_iter": 2.5}, "max_iter must be a non-negative integer, got 2.5"),
    ({"max_iter": True}, "max_iter must be a non-negative integer, got True"),
    ({"gauss_newton": "maybe"}, "gauss_newton must be True or False, got 'maybe'"),
])  # fmt: skip
def test_minimizes_common_settings_are_checked_by_type(kwargs, message):
    """minimize's own keywords: the type before the comparison (no TypeError, no bool as 1)."""
    obj = build(load_problem("two_link")).objective
    with pytest.raises(SolverError) as e:
        minimize(obj, method="newton", **kwargs)
    assert message in str(e.value)


@pytest.mark.parametrize("ctol", ["abc", True, 0.0, -1.0, math.inf, math.nan])
def test_ipopts_ctol_is_checked_by_type_and_range(ctol):
    obj = build(load_problem("cartpole")).objective
    with pytest.raises(SolverError, match="method 'ipopt': ctol must be a positive finite real"):
        minimize(obj, method="ipopt", ctol=ctol)


def test_tightening_a_limit_near_the_largest_float_does_not_overflow():
    from lienewton.dynamics.limits import tighten

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lo, hi = tighten(np.array([-1.7e308]), np.array([1.7e308]), 0.5)
    np.testing.assert_array_equal(lo, [-0.85e308])
    np.testing.assert_array_equal(hi, [0.85e308])
