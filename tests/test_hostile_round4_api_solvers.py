"""Round 4 of the hostile API audit, the solver API (/tmp/s36/api_audit/findings.md, items
3-10, 13, 23 and 24): a wrong argument is refused with one SolverError line naming it,
nothing is silently coerced, and ``Result.fun`` equals J(``Result.x``)."""

from __future__ import annotations

import io

import numpy as np
import pytest

from lienewton import solvers
from lienewton.solvers import SolverError, Status, minimize
from lienewton.solvers import tracker as tracker_module
from lienewton.solvers.banded import BandedHessian

N = 4


class Quadratic:
    """J(x) = Σ (x − 1)², with hooks to break its derivatives."""

    lower = upper = bandwidth = None

    def __init__(self, n=N, grad_shape=None, hess=None):
        self.n = n
        self.x0 = np.zeros(N)
        self.grad_shape = grad_shape
        self.bad_hess = hess
        self.grad_calls = 0
        self.fun_calls = 0

    def fun(self, x):
        self.fun_calls += 1
        return float(np.sum((np.asarray(x) - 1.0) ** 2))

    def grad(self, x):
        self.grad_calls += 1
        g = 2.0 * (np.asarray(x) - 1.0)
        return float(np.sum((np.asarray(x) - 1.0) ** 2)), (
            g if self.grad_shape is None else g[: self.grad_shape]
        )

    def hess(self, x, gauss_newton=False):
        f, g = self.grad(x)
        H = 2.0 * np.eye(N) if self.bad_hess is None else self.bad_hess
        return f, g, H


def one_line(excinfo) -> str:
    text = str(excinfo.value)
    assert "\n" not in text
    return text


# item 3: the callback gets a copy


@pytest.mark.parametrize("method", ["newton", "bfgs", "steepest_descent"])
def test_callback_mutating_x_does_not_change_the_result(method):
    problem = Quadratic()

    def cb(rec, x):
        x[:] = 123.0

    r = minimize(problem, method=method, callback=cb, max_iter=5)
    assert r.fun == pytest.approx(problem.fun(r.x), rel=0, abs=0)
    assert r.status is Status.CONVERGED
    assert np.allclose(r.x, 1.0, atol=1e-2)


# item 4: the shapes of grad and hess


@pytest.mark.parametrize("method", ["newton", "bfgs", "steepest_descent", "scipy_lbfgsb",
                                    "scipy_trust_exact", "ipopt"])  # fmt: skip
def test_grad_of_the_wrong_shape_is_refused(method):
    with pytest.raises(SolverError) as e:
        minimize(Quadratic(grad_shape=3), method=method)
    assert one_line(e) == "grad returned shape (3,), expected (4,)"


@pytest.mark.parametrize("method", ["newton", "scipy_trust_exact", "ipopt"])
def test_dense_hess_of_the_wrong_shape_is_refused(method):
    with pytest.raises(SolverError) as e:
        minimize(Quadratic(hess=2.0 * np.eye(3)), method=method)
    assert one_line(e) == "hess returned shape (3, 3), expected (4, 4)"


def test_banded_hess_of_the_wrong_size_is_refused():
    H = BandedHessian(np.full((1, 3), 2.0))
    with pytest.raises(SolverError) as e:
        minimize(Quadratic(hess=H), method="newton")
    assert one_line(e) == "hess returned a BandedHessian of size 3, expected 4"


def test_banded_hess_of_the_right_size_is_taken():
    r = minimize(Quadratic(hess=BandedHessian(np.full((1, N), 2.0))), method="newton")
    assert r.status is Status.CONVERGED


def test_nan_hess_with_trust_exact_ends_non_finite():
    problem = Quadratic(hess=np.full((N, N), np.nan))
    r = minimize(problem, method="scipy_trust_exact")
    assert r.status is Status.NON_FINITE
    assert not r.success
    assert r.fun == problem.fun(r.x)


# item 5: x0 is not coerced


@pytest.mark.parametrize("x0, expected", [
    (np.zeros((2, 2)), "x0 must have shape (4,), got (2, 2)"),
    (np.zeros((1, 4)), "x0 must have shape (4,), got (1, 4)"),
    (["0", "0", "0", "0"], "x0 must be an array of real numbers, got dtype <U1"),
    ([True] * 4, "x0 must be an array of real numbers, got dtype bool"),
    (np.zeros(4) + 1j, "x0 must be an array of real numbers, got dtype complex128"),
    ("abc", "x0 must be an array of real numbers, got 'abc'"),
    ({}, "x0 must be an array of real numbers, got dtype object"),
])  # fmt: skip
def test_x0_is_refused_not_coerced(x0, expected):
    with pytest.raises(SolverError) as e:
        minimize(Quadratic(), x0=x0)
    assert one_line(e) == expected


def test_integer_x0_is_converted():
    r = minimize(Quadratic(), x0=[0, 0, 0, 0])
    assert r.status is Status.CONVERGED


# item 6: max_time


@pytest.mark.parametrize("value", [float("nan"), True, -1, 0, "1", float("inf")])
@pytest.mark.parametrize("method", ["newton", "scipy_lbfgsb", "ipopt"])
def test_max_time_is_validated(method, value):
    problem = Quadratic()
    with pytest.raises(SolverError) as e:
        minimize(problem, method=method, max_time=value)
    assert one_line(e).startswith("max_time must be a positive real number or None, got ")
    assert problem.fun_calls == problem.grad_calls == 0


# item 7: fd_newton's Hessian at x0 is cut short by the budget


@pytest.mark.parametrize("method", ["fd_newton", "fd_newton_f"])
def test_fd_newton_budget_is_checked_inside_the_hessian_at_x0(monkeypatch, method):
    problem = Quadratic()
    # the budget is spent as soon as f and g at x0 are known (no wall clock involved)
    calls = {"fd_newton": 1, "fd_newton_f": 1 + 2 * N}[method]

    def elapsed(self):
        return 1e9 if problem.grad_calls + problem.fun_calls >= calls else 0.0

    monkeypatch.setattr(tracker_module.Tracker, "elapsed", elapsed)
    r = minimize(problem, method=method, max_time=1.0)
    assert r.status is Status.BUDGET_EXHAUSTED
    assert r.nit == 0 and len(r.history) == 1
    assert np.array_equal(r.x, problem.x0) and r.fun == problem.fun(r.x)
    # before the fix the whole Hessian (2N more grad calls, or N(N+1)/2 fun calls) ran
    assert problem.grad_calls + problem.fun_calls - 1 == calls  # (the -1: the fun above)


def test_fd_newton_unchanged_without_a_budget():
    a = minimize(Quadratic(), method="fd_newton")
    b = minimize(Quadratic(), method="fd_newton", max_time=1e6)
    assert a.status is b.status is Status.CONVERGED
    assert (a.nit, a.fun, a.ngev) == (b.nit, b.fun, b.ngev)


# item 8: the adapters' max_iter


@pytest.mark.parametrize("method", ["scipy_lbfgsb", "scipy_trust_exact", "ipopt"])
@pytest.mark.parametrize("value", [2.5, "3", True, -1])
def test_adapters_refuse_a_non_integer_max_iter(method, value):
    with pytest.raises(SolverError) as e:
        minimize(Quadratic(), method=method, max_iter=value)
    assert one_line(e).startswith("max_iter must be a non-negative integer, got ")


# item 9: tol


@pytest.mark.parametrize("method", ["newton", "scipy_lbfgsb"])
def test_infinite_tol_is_refused(method):
    with pytest.raises(SolverError) as e:
        minimize(Quadratic(), method=method, tol=float("inf"))
    assert one_line(e) == "tol must be a positive finite real number, got inf"


def test_huge_finite_tol_stays_legal():
    assert minimize(Quadratic(), tol=1e300).status is Status.CONVERGED


# item 10: check_derivatives


@pytest.mark.parametrize("value", [float("nan"), -1.0, 0, 0.0, "abc", float("inf")])
def test_check_derivatives_rtol_is_validated(value):
    problem = Quadratic()
    with pytest.raises(SolverError) as e:
        minimize(problem, check_derivatives=value)
    assert one_line(e).startswith("check_derivatives must be True, False or a positive rtol, got")
    assert problem.fun_calls == problem.grad_calls == 0


@pytest.mark.parametrize("value", [True, False, None, 1e-3, np.bool_(False)])
def test_check_derivatives_legal_values(value):
    assert minimize(Quadratic(), check_derivatives=value).status is Status.CONVERGED


# item 13: callback and output up front


@pytest.mark.parametrize("method", ["newton", "scipy_lbfgsb", "ipopt"])
def test_callback_and_output_are_checked_before_any_evaluation(method):
    problem = Quadratic()
    with pytest.raises(SolverError) as e:
        minimize(problem, method=method, callback=5)
    assert one_line(e) == "callback must be callable or None, got 5"
    with pytest.raises(SolverError) as e:
        minimize(problem, method=method, output="out.txt")
    assert one_line(e) == "output must be a text stream (with write()) or None, got 'out.txt'"
    assert problem.fun_calls == problem.grad_calls == 0


def test_output_stream_is_taken():
    out = io.StringIO()
    minimize(Quadratic(), output=out)
    assert "CONVERGED" in out.getvalue()


# item 23: truthy callback values stop, as now documented


def test_truthy_callback_stops_and_the_docs_say_so():
    assert minimize(Quadratic(), callback=lambda r, x: "no").status is Status.CALLBACK_STOP
    assert minimize(Quadratic(), callback=lambda r, x: 0).status is Status.CONVERGED
    assert "truthy" in solvers.minimize.__doc__
    assert "returning\n            True stops" not in solvers.minimize.__doc__


# item 24: n


@pytest.mark.parametrize("n, shown", [(2.5, "2.5"), (0, "0"), (True, "True"), ("4", "'4'")])
@pytest.mark.parametrize("method", ["newton", "bfgs", "scipy_lbfgsb"])
def test_objective_n_must_be_an_integer(method, n, shown):
    with pytest.raises(SolverError) as e:
        minimize(Quadratic(n=n), method=method)
    assert one_line(e) == f"objective n: got {shown}, expected an integer ≥ 1"


def test_numpy_integer_n_is_taken():
    assert minimize(Quadratic(n=np.int64(N))).status is Status.CONVERGED
