"""Finite-difference derivatives: the foils for the paper's exact derivatives.

Lee et al. (2005) argue that approximated gradients and Hessians "lead to ill-conditioning,
instability, and poor convergence behavior". To test that claim fairly the approximations
here are the careful textbook ones (Nocedal & Wright, section 8.1), at the price a
practitioner would pay:

* Gradient from f: central differences (N&W eq. 8.7),
  g_i ≈ [f(x + h_i e_i) − f(x − h_i e_i)] / (2 h_i), h_i = ε^{1/3} max(1, |x_i|), ε = machine
  epsilon (balances the O(h²) truncation against the O(ε/h) rounding error). 2N calls of f.
* Hessian from an analytic gradient (``fd_newton``, the practical rival): central
  differences of ∇f, column j = [∇f(x + k_j e_j) − ∇f(x − k_j e_j)] / (2 k_j) with
  k_j = ε^{1/3} max(1, |x_j|) (same balance as above, now on ∇f), symmetrised. 2N gradient
  calls (``dense``), or 2(2b + 1) with Curtis–Powell–Reid grouping (``grouped``, for
  half-bandwidth b: columns i and j are perturbed together when i ≡ j (mod 2b + 1), so
  their band rows never overlap). Grouping saves N/(2b + 1) and needs 2b + 1 < N: on the
  bundled problems (b = 19 for N = 30 on the rower) it falls back to single columns; the
  rower keeps b = 19 at any spline size, so 64 control points per joint (N = 300) save
  7.7×, 128 (N = 620) 15.9×.
* Hessian from f only (``fd_newton_f``): Nocedal & Wright eq. 8.9,
  H_ij ≈ [f(x + h_i e_i + h_j e_j) − f(x + h_i e_i) − f(x + h_j e_j) + f(x)] / (h_i h_j),
  with h_i = ε^{1/3} max(1, |x_i|) (O(h) truncation against O(ε/h²) rounding). Given f(x),
  N(N + 1)/2 + N calls; the N values f(x + h_i e_i) are the ones the central-difference
  gradient uses, so gradient and Hessian together cost 2N + N(N + 1)/2 calls.
  (The earlier foil, central differences of a central-difference gradient, cost 4N² calls:
  3600 against 495 on the rower.)

Steps are made exactly representable ((x + h) − x) and the actual difference of the
abscissae is the divisor. The stencils may evaluate f up to 2h outside the box; where f is
+inf there (an infeasible neighbour) the derivative comes out non-finite and the run ends
with ``Status.NON_FINITE`` rather than silently using a one-sided difference.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from lienewton.solvers.banded import BandedHessian
from lienewton.solvers.errors import SolverError
from lienewton.solvers.objective import Hessian, Objective

EPS = float(np.finfo(float).eps)
GRAD_STEP = EPS ** (1.0 / 3.0)
HESS_STEP = EPS ** (1.0 / 3.0)
HESSIAN_MODES = ("dense", "grouped")
DERIVATIVES = ("grad", "fun")

Fun = Callable[[np.ndarray], float]
Grad = Callable[[np.ndarray], np.ndarray]


def _steps(x: np.ndarray, rel: float) -> np.ndarray:
    h = rel * np.maximum(1.0, np.abs(x))
    return (x + h) - x  # representable, so that x ± h is exact


def fd_gradient(
    fun: Fun, x: np.ndarray, rel_step: float = GRAD_STEP, plus: np.ndarray | None = None
) -> np.ndarray:
    """Central-difference gradient (N&W eq. 8.7), 2N calls of ``fun``.

    Args:
        fun: f(x).
        x: Point, shape (N,).
        rel_step: h_i = rel_step · max(1, |x_i|).
        plus: If given, shape (N,): filled with f(x + h_i e_i), for reuse by
            :func:`fd_hessian_f` (which uses the same steps).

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
        if plus is not None:
            plus[i] = fp
    return g


def fd_hessian_f(fun: Fun, x: np.ndarray, f0: float, plus: np.ndarray | None = None) -> np.ndarray:
    """Hessian from function values only, Nocedal & Wright eq. 8.9 (module docstring).

    Args:
        fun: f(x).
        x: Point, shape (N,).
        f0: f(x).
        plus: f(x + h_i e_i), shape (N,), if already known (from :func:`fd_gradient` with
            the same steps); else computed here (N calls).

    Returns:
        Symmetric H, shape (N, N); N(N + 1)/2 calls of ``fun`` (+ N without ``plus``).
    """
    n = x.size
    h = _steps(x, HESS_STEP)
    xt = np.array(x, dtype=float)
    if plus is None:
        plus = np.empty(n)
        for i in range(n):
            xt[i] = x[i] + h[i]
            plus[i] = fun(xt)
            xt[i] = x[i]
    H = np.empty((n, n))
    for i in range(n):
        xt[i] = x[i] + h[i]
        for j in range(i, n):
            xt[j] += h[j]  # for j = i this is x + 2 h_i e_i
            H[i, j] = H[j, i] = (fun(xt) - plus[i] - plus[j] + f0) / (h[i] * h[j])
            xt[j] = x[j] + (h[j] if j == i else 0.0)
        xt[i] = x[i]
    return H


def fd_hessian(grad: Grad, x: np.ndarray, bandwidth: int | None = None) -> Hessian:
    """Hessian by central differences of an (analytic) gradient (module docstring).

    Args:
        grad: ∇f(x), shape (N,).
        x: Point, shape (N,).
        bandwidth: None for all N columns (2N gradient calls, dense (N, N) result); a
            half-bandwidth b for Curtis–Powell–Reid grouping (2(2b + 1) calls when
            2b + 1 < N, else 2N; a ``BandedHessian`` result).

    Returns:
        Symmetric H, dense (N, N) or ``BandedHessian``.
    """
    n = x.size
    k = _steps(x, HESS_STEP)

    def difference(cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xp = np.array(x, dtype=float)
        xm = np.array(x, dtype=float)
        xp[cols] += k[cols]
        xm[cols] -= k[cols]
        return np.asarray(grad(xp)) - np.asarray(grad(xm)), xp[cols] - xm[cols]

    if bandwidth is None or 2 * bandwidth + 1 >= n:
        H = np.empty((n, n))
        for j in range(n):
            dg, width = difference(np.array([j]))
            H[:, j] = dg / width
        H = 0.5 * (H + H.T)
        return H if bandwidth is None else BandedHessian.from_dense(H, bandwidth)
    m = 2 * bandwidth + 1
    D = np.empty((m, n))  # D[r] = g(x + k_G) − g(x − k_G) for group G = {j: j ≡ r mod m}
    width = np.empty(n)
    for r in range(m):
        cols = np.arange(r, n, m)
        D[r], width[cols] = difference(cols)
    # Row i meets exactly one column of each group inside its band, so D[j % m, i] / width[j]
    # estimates H[i, j]; average it with the estimate from column i (symmetrisation).
    ab = np.zeros((bandwidth + 1, n))
    for off in range(bandwidth + 1):
        j = np.arange(n - off)
        i = j + off
        ab[off, : n - off] = 0.5 * (D[j % m, i] / width[j] + D[i % m, j] / width[i])
    return BandedHessian(ab)


class FiniteDifferenceObjective:
    """Wraps an objective so that ``grad`` and ``hess`` are finite-difference approximations.

    Args:
        problem: Any :class:`~lienewton.solvers.objective.Objective`; ``grad`` is used only with
            ``derivatives="grad"``, ``hess`` never.
        hessian: "dense" (all N columns; ``bandwidth`` is reported as None so that Newton
            also solves densely) or "grouped" (banded CPR grouping; needs
            ``problem.bandwidth`` and ``derivatives="grad"``).
        derivatives: "grad": the gradient is the problem's own and the Hessian comes from
            central differences of it (``fd_newton``); "fun": the gradient comes from
            central differences of f and the Hessian from N&W eq. 8.9 (``fd_newton_f``,
            ``fd_bfgs``).

    Attributes:
        fun_calls: Every call of ``problem.fun`` made through this wrapper.
        grad_calls: Every call of ``problem.grad`` made through this wrapper.
        before_call: Called before every call of the problem (the tracker's budget check).
    """

    def __init__(
        self, problem: Objective, hessian: str = "dense", derivatives: str = "fun"
    ) -> None:
        if hessian not in HESSIAN_MODES:
            raise SolverError(f"hessian must be one of {HESSIAN_MODES}, got {hessian!r}")
        if derivatives not in DERIVATIVES:
            raise SolverError(f"derivatives must be one of {DERIVATIVES}, got {derivatives!r}")
        if hessian == "grouped" and problem.bandwidth is None:
            raise SolverError('hessian="grouped" needs a problem with a bandwidth')
        if hessian == "grouped" and derivatives == "fun":
            raise SolverError('hessian="grouped" applies to gradient differences (fd_newton)')
        self.problem = problem
        self.hessian = hessian
        self.derivatives = derivatives
        self.n = problem.n
        self.x0 = problem.x0
        self.lower = problem.lower
        self.upper = problem.upper
        self.bandwidth = problem.bandwidth if hessian == "grouped" else None
        self.fun_calls = 0
        self.grad_calls = 0
        self.before_call: Callable[[], None] | None = None
        self.before_hessian: Callable[[np.ndarray, float, np.ndarray], None] | None = None

    def bind_budget(self, check: Callable[[], None]) -> None:
        """Call ``check`` (a tracker's budget check) before every call of the problem."""
        self.before_call = check

    def bind_start(self, provisional: Callable[[np.ndarray, float, np.ndarray], None]) -> None:
        """Call ``provisional(x, f, g)`` (:meth:`Tracker.provisional`) once f and g at x are
        known, before the Hessian's differences: a budget spent inside them at x0 then ends
        the run at x0 instead of after the whole Hessian."""
        self.before_hessian = provisional

    @property
    def infeasible(self) -> str:
        """The wrapped objective's reason for its last +∞, if it gives one."""
        return str(getattr(self.problem, "infeasible", "") or "")

    def fun(self, x: np.ndarray) -> float:
        """f(x), counted."""
        if self.before_call is not None:
            self.before_call()
        self.fun_calls += 1
        return float(self.problem.fun(x))

    def _analytic(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        if self.before_call is not None:
            self.before_call()
        self.grad_calls += 1
        f, g = self.problem.grad(x)
        return float(f), np.asarray(g, dtype=float)

    def grad(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """(f, g): the problem's gradient (1 grad call), or f and its central-difference
        gradient (1 + 2N calls; 1 if f(x) is not finite: g is then NaN)."""
        if self.derivatives == "grad":
            return self._analytic(x)
        f = self.fun(x)
        if not math.isfinite(f):
            return f, np.full(self.n, np.nan)
        return f, fd_gradient(self.fun, x)

    def hess(self, x: np.ndarray, gauss_newton: bool = False) -> tuple[float, np.ndarray, Hessian]:
        """(f, g, H). With analytic gradients: 1 + 2N grad calls (2N → 2(2b + 1) grouped).
        From f only: 1 + 2N + N(N + 1)/2 calls of f (eq. 8.9 reuses f(x + h_i e_i)).

        ``gauss_newton`` is accepted for interface compatibility and ignored.
        """
        if self.derivatives == "grad":
            f, g = self._analytic(x)
            if not (math.isfinite(f) and np.isfinite(g).all()):
                return f, g, np.full((self.n, self.n), np.nan)
            if self.before_hessian is not None:
                self.before_hessian(x, f, g)
            return f, g, fd_hessian(lambda z: self._analytic(z)[1], x, self.bandwidth)
        f = self.fun(x)
        if not math.isfinite(f):
            return f, np.full(self.n, np.nan), np.full((self.n, self.n), np.nan)
        plus = np.empty(self.n)
        g = fd_gradient(self.fun, x, plus=plus)
        if self.before_hessian is not None and np.isfinite(g).all():
            self.before_hessian(x, f, g)
        return f, g, fd_hessian_f(self.fun, x, f, plus)
