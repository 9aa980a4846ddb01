"""Finite-difference derivatives from function values only: the paper's foil.

Lee et al. (2005) argue that approximated gradients and Hessians "lead to ill-conditioning,
instability, and poor convergence behavior". To test that claim fairly the approximations
here are the careful textbook ones (Nocedal & Wright, section 8.1):

* Gradient: central differences, g_i ≈ [f(x + h_i e_i) − f(x − h_i e_i)] / (2 h_i) with
  h_i = ε^{1/3} max(1, |x_i|), ε = machine epsilon (balances the O(h²) truncation against
  the O(ε/h) rounding error). 2N calls of f.
* Hessian: central differences of that FD gradient, column j from FD gradients at
  x ± k_j e_j with k_j = ε^{1/4} max(1, |x_j|). The outer step is larger than the inner one
  because the rounding error of the nested difference grows like ε/(h k); with ε^{1/4} it
  is ~3e-7·|f| (for |x| ≤ 1) while the truncation error stays ~ε^{1/2}·|f⁗|.
  Symmetrised.
  - dense: every column, 2N FD gradients = 4N² calls of f;
  - grouped (Curtis, Powell & Reid 1974): for half-bandwidth b, columns i and j are
    perturbed together when i ≡ j (mod 2b + 1), i.e. |i − j| > 2b, so their band rows never
    overlap; 2(2b + 1) FD gradients = 4N(2b + 1) calls of f, independent of N per column.

Steps are made exactly representable ((x + h) − x) and the actual difference of the two
abscissae is the divisor. The stencils may evaluate f up to k + h outside the box; where f
is +inf there (an infeasible neighbour) the derivative comes out non-finite and the run ends
with ``Status.NON_FINITE`` rather than silently using a one-sided difference.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from solvers.banded import BandedHessian
from solvers.errors import SolverError
from solvers.objective import Hessian, Objective

EPS = float(np.finfo(float).eps)
GRAD_STEP = EPS ** (1.0 / 3.0)
HESS_STEP = EPS**0.25
HESSIAN_MODES = ("dense", "grouped")

Fun = Callable[[np.ndarray], float]


def _steps(x: np.ndarray, rel: float) -> np.ndarray:
    h = rel * np.maximum(1.0, np.abs(x))
    return (x + h) - x  # representable, so that x ± h is exact


def fd_gradient(fun: Fun, x: np.ndarray, rel_step: float = GRAD_STEP) -> np.ndarray:
    """Central-difference gradient, 2N calls of ``fun``.

    Args:
        fun: f(x).
        x: Point, shape (N,).
        rel_step: h_i = rel_step · max(1, |x_i|).

    Returns:
        g, shape (N,).
    """
    h = _steps(x, rel_step)
    g = np.empty_like(x, dtype=float)
    xt = np.array(x, dtype=float)
    for i in range(x.size):  # one f call per perturbation: there is nothing to vectorise
        xi = xt[i]
        xp = xt[i] = xi + h[i]
        fp = fun(xt)
        xm = xt[i] = xi - h[i]
        fm = fun(xt)
        xt[i] = xi
        g[i] = (fp - fm) / (xp - xm)
    return g


def _gradient_difference(fun: Fun, x: np.ndarray, cols: np.ndarray, k: np.ndarray):
    xp = np.array(x, dtype=float)
    xm = np.array(x, dtype=float)
    xp[cols] += k[cols]
    xm[cols] -= k[cols]
    return fd_gradient(fun, xp) - fd_gradient(fun, xm), xp[cols] - xm[cols]


def fd_hessian(fun: Fun, x: np.ndarray, bandwidth: int | None = None) -> Hessian:
    """Hessian by central differences of the central-difference gradient.

    Args:
        fun: f(x).
        x: Point, shape (N,).
        bandwidth: None for the dense approximation (4N² calls, dense (N, N) result);
            a half-bandwidth b for Curtis–Powell–Reid grouping (4N(2b + 1) calls when
            2b + 1 < N, a ``BandedHessian`` result).

    Returns:
        Symmetric H, dense (N, N) or ``BandedHessian``.
    """
    n = x.size
    k = _steps(x, HESS_STEP)
    if bandwidth is None or 2 * bandwidth + 1 >= n:
        H = np.empty((n, n))
        for j in range(n):
            dg, width = _gradient_difference(fun, x, np.array([j]), k)
            H[:, j] = dg / width
        H = 0.5 * (H + H.T)
        return H if bandwidth is None else BandedHessian.from_dense(H, bandwidth)
    m = 2 * bandwidth + 1
    D = np.empty((m, n))  # D[r] = g(x + k_G) − g(x − k_G) for group G = {j: j ≡ r mod m}
    width = np.empty(n)
    for r in range(m):
        cols = np.arange(r, n, m)
        D[r], width[cols] = _gradient_difference(fun, x, cols, k)
    # Row i meets exactly one column of each group inside its band, so D[j % m, i] / width[j]
    # estimates H[i, j]; average it with the estimate from column i (symmetrisation).
    ab = np.zeros((bandwidth + 1, n))
    for off in range(bandwidth + 1):
        j = np.arange(n - off)
        i = j + off
        ab[off, : n - off] = 0.5 * (D[j % m, i] / width[j] + D[i % m, j] / width[i])
    return BandedHessian(ab)


class FiniteDifferenceObjective:
    """Wraps an objective so that ``grad`` and ``hess`` come from ``fun`` alone.

    Args:
        problem: Any :class:`~solvers.objective.Objective` (only ``fun``, ``n``, ``x0``,
            bounds and ``bandwidth`` are used).
        hessian: "dense" (the paper's foil: all N² entries, and ``bandwidth`` is reported as
            None so that Newton also solves densely) or "grouped" (banded CPR grouping; needs
            ``problem.bandwidth``).

    Attributes:
        fun_calls: Every call of ``problem.fun`` made through this wrapper.
    """

    def __init__(self, problem: Objective, hessian: str = "dense") -> None:
        if hessian not in HESSIAN_MODES:
            raise SolverError(f"hessian must be one of {HESSIAN_MODES}, got {hessian!r}")
        if hessian == "grouped" and problem.bandwidth is None:
            raise SolverError('hessian="grouped" needs a problem with a bandwidth')
        self.problem = problem
        self.hessian = hessian
        self.n = problem.n
        self.x0 = problem.x0
        self.lower = problem.lower
        self.upper = problem.upper
        self.bandwidth = problem.bandwidth if hessian == "grouped" else None
        self.fun_calls = 0

    @property
    def infeasible(self) -> str:
        """The wrapped objective's reason for its last +∞, if it gives one."""
        return str(getattr(self.problem, "infeasible", "") or "")

    def fun(self, x: np.ndarray) -> float:
        """f(x), counted."""
        self.fun_calls += 1
        return float(self.problem.fun(x))

    def grad(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """(f, FD gradient); 1 + 2N calls (1 if f(x) is not finite: g is then NaN)."""
        f = self.fun(x)
        if not math.isfinite(f):
            return f, np.full(self.n, np.nan)
        return f, fd_gradient(self.fun, x)

    def hess(self, x: np.ndarray, gauss_newton: bool = False) -> tuple[float, np.ndarray, Hessian]:
        """(f, FD gradient, FD Hessian); 1 + 2N + 4N·(number of columns or groups) calls.

        ``gauss_newton`` is accepted for interface compatibility and ignored.
        """
        f, g = self.grad(x)
        if not math.isfinite(f):
            return f, g, np.full((self.n, self.n), np.nan)
        return f, g, fd_hessian(self.fun, x, self.bandwidth)
