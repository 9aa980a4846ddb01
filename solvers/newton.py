"""Modified Newton's method with banded Cholesky and Bertsekas' projected-Newton bounds.

Making H positive definite (Nocedal & Wright, Alg. 3.3, "Cholesky with added multiple of
the identity"), with the shift measured in H's own scale so that scaling J by any constant
scales every μ by the same constant and leaves the iterates unchanged:

* β = ``beta``·max_i |H_ii| (``beta`` = 1e-8; an absolute β would be far too small for
  J ~ 1e4 and far too large for J ~ 1e-4);
* try μ = 0 if every diagonal entry of H is positive;
* otherwise, or when that fails, start at max(β − min_i H_ii, μ_last / ``mu_decay``), where
  μ_last is the shift the previous iteration needed: consecutive Hessians are close, so
  their shifts are too, and restarting from β cost up to 22 factorisations per iteration
  on the rower; dividing by ``mu_decay`` (4) lets the shift shrink again as H becomes
  positive definite;
* on failure set μ ← max(``mu_growth``·μ, β) (doubling, as N&W Alg. 3.3) and retry.

Only the diagonal changes, so the shifted matrix keeps H's band and every attempt is a
banded Cholesky, O(N b²); the Newton system is then solved in O(N b). A dense H is used as
is when the problem declares no bandwidth, and is cut to its band when it does. The
factorisations tried are counted in ``Result.nfact``.

Bounds (Bertsekas 1982, two-metric projection): on the ε-active set A (see
:mod:`lienewton.solvers.bounds`) the direction is the diagonally scaled gradient d_i = −g_i / H_ii
(−g_i where H_ii ≤ 0); on the free variables F it is the modified-Newton direction of the
principal block, d_F = −(H_FF + μI)⁻¹ g_F, where H_FF is still banded. The step is
accepted by Armijo backtracking along the projection arc P(x + α d), trying the full step
α = 1 first.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from lienewton.solvers.banded import BandedCholesky, BandedHessian
from lienewton.solvers.bounds import EPS_ACTIVE_RULES, Box
from lienewton.solvers.errors import SolverError
from lienewton.solvers.line_search import ARMIJO_RULES, armijo_step
from lienewton.solvers.method import make_method
from lienewton.solvers.objective import Hessian
from lienewton.solvers.options_check import Flag, Real
from lienewton.solvers.result import Result, Status
from lienewton.solvers.tracker import Tracker, all_finite


class DenseCholesky:
    """Cholesky factor of a dense SPD matrix (LAPACK ``potrf`` via scipy)."""

    def __init__(self, A: np.ndarray) -> None:
        self.factor = scipy.linalg.cho_factor(A, lower=True, check_finite=False)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Solve A x = rhs."""
        return scipy.linalg.cho_solve(self.factor, rhs, check_finite=False)


def modified_cholesky(
    H: Hessian,
    beta: float = 1e-8,
    mu_growth: float = 2.0,
    mu_start: float = 0.0,
    max_tries: int = 100,
) -> tuple[BandedCholesky | DenseCholesky | None, float, int]:
    """Factorise H + μI with a shift μ of the sequence in the module docstring (N&W Alg. 3.3).

    Args:
        H: Symmetric matrix, dense (m, m) or banded.
        beta: Relative β: the smallest non-zero shift is beta·max_i |H_ii|.
        mu_growth: Factor by which μ grows after a failed factorisation.
        mu_start: Lower limit for the first non-zero shift (the caller's memory of the
            previous iteration's shift, already decayed); 0 for none.
        max_tries: Give up after this many factorisations.

    Returns:
        (factor, μ, tries): factor is None if no tried μ made H + μI numerically positive
        definite; tries is the number of factorisations attempted.
    """
    diag = H.diagonal() if isinstance(H, BandedHessian) else np.diag(H)
    scale = float(np.abs(diag).max()) if diag.size else 0.0
    if not (math.isfinite(scale) and scale > 0):
        scale = 1.0  # a zero diagonal has no scale of its own: fall back to β = beta
    b = beta * scale
    dmin = float(diag.min()) if diag.size else 1.0
    first = max(b - dmin, mu_start, b)
    mu = 0.0 if dmin > 0 else first
    for tries in range(1, max_tries + 1):
        try:
            if isinstance(H, BandedHessian):
                return H.cholesky(mu), mu, tries
            return DenseCholesky(H + mu * np.eye(H.shape[0]) if mu else H), mu, tries
        except np.linalg.LinAlgError:
            mu = first if mu == 0.0 else max(mu_growth * mu, b)
    return None, mu, max_tries


def structured(H: Hessian, n: int, bandwidth: int | None) -> Hessian:
    """Check H's shape, and cut a dense H to the problem's declared band.

    Raises:
        SolverError: H is neither an (N, N) array nor an N × N ``BandedHessian``.
    """
    if isinstance(H, BandedHessian):
        if H.n != n:
            raise SolverError(f"hess returned a BandedHessian of size {H.n}, expected {n}")
        return H
    H = np.asarray(H, dtype=float)
    if H.shape != (n, n):
        raise SolverError(f"hess returned shape {H.shape}, expected ({n}, {n})")
    if bandwidth is not None and bandwidth < n - 1:
        return BandedHessian.from_dense(H, bandwidth)
    return H


def newton_direction(
    H: Hessian,
    g: np.ndarray,
    active: np.ndarray,
    beta: float,
    mu_growth: float,
    mu_start: float = 0.0,
) -> tuple[np.ndarray | None, float, int]:
    """Projected modified-Newton direction (module docstring).

    Args:
        H: Hessian, dense (N, N) or banded.
        g: Gradient, shape (N,).
        active: ε-active set, shape (N,) bool.
        beta, mu_growth, mu_start: As for :func:`modified_cholesky`.

    Returns:
        (d, μ, tries): d of shape (N,), or None if no positive-definite shift was found; μ the
        shift used on the free block; tries the factorisations attempted.
    """
    d = np.empty_like(g)
    free = ~active
    if active.any():
        diag = (H.diagonal() if isinstance(H, BandedHessian) else np.diag(H))[active]
        positive = diag > 0
        d[active] = -g[active] / np.where(positive, diag, 1.0)
        if free.any():
            H = H.free_block(free) if isinstance(H, BandedHessian) else H[np.ix_(free, free)]
    if not free.any():
        return d, 0.0, 0
    factor, mu, tries = modified_cholesky(H, beta, mu_growth, mu_start)
    if factor is None:
        return None, mu, tries
    d[free] = -factor.solve(g[free])
    return d, mu, tries


def run_newton(
    tracker: Tracker,
    *,
    gauss_newton: bool = False,
    eps_active: float = 1e-3,
    c1: float = 1e-4,
    shrink: float = 0.5,
    max_backtracks: int = 60,
    beta: float = 1e-8,
    mu_growth: float = 2.0,
    mu_decay: float = 4.0,
) -> Result:
    """The projected modified-Newton iteration on a prepared :class:`Tracker`.

    Its keyword arguments are the method's options (:data:`SPEC`, :func:`newton`), checked
    against :data:`RULES` by the method's function before the run.
    """
    box: Box = tracker.box
    n, bandwidth = int(tracker.problem.n), tracker.problem.bandwidth
    x = tracker.x0
    f, g, H = tracker.hess(x, gauss_newton)
    step = 0.0
    mu_last = 0.0  # the shift the previous iteration needed (module docstring)
    while True:
        H = structured(H, n, bandwidth)
        status = tracker.record(x, f, g, step, finite=all_finite(f, g, H))
        if status is not None:
            return tracker.finish(x, f, g, status)
        eps = min(eps_active, tracker.history[-1].grad_norm)
        active = box.active(x, g, eps)
        d, mu_last, tries = newton_direction(H, g, active, beta, mu_growth, mu_last / mu_decay)
        tracker.nfact += tries
        if d is None:
            return tracker.finish(x, f, g, Status.INDEFINITE)
        taken = armijo_step(
            tracker,
            lambda z: tracker.hess(z, gauss_newton),
            x,
            f,
            g,
            d,
            active,
            c1=c1,
            shrink=shrink,
            max_backtracks=max_backtracks,
        )
        if taken.status is not None:
            return tracker.finish(x, f, g, taken.status)
        step = float(np.linalg.norm(taken.x - x))
        x = taken.x
        f, g, H = taken.values


# The options' valid values (lienewton.solvers.options_check), shared by the fd_newton
# foils. beta is relative to H's scale: at 1 the smallest shift would already be H's
# largest diagonal entry (a replacement of H, not a modification); the shift must grow
# after a failure (mu_growth > 1); mu_decay divides the last shift, so 1 keeps it (no
# decay) and anything larger lets it shrink.
RULES = {
    **EPS_ACTIVE_RULES,
    **ARMIJO_RULES,
    "gauss_newton": Flag(),
    "beta": Real(0, 1),
    "mu_growth": Real(1),
    "mu_decay": Real(1, closed_low=True),
}

SPEC = make_method(
    "newton",
    run_newton,
    rules=RULES,
    max_iter=200,
    supports={
        "bounds",
        "constraints",
        "banded_hessian",
        "dense_hessian",
        "gauss_newton",
        "gradient",
    },
    needs={"fun", "grad", "hess"},
    module=__name__,
    doc="""Minimise with the projected modified Newton method (module docstring).

One ``hess`` call per iteration, ``fun`` calls only in the line search. Default
``max_iter`` 200.

Options:
    gauss_newton: Ask ``problem.hess`` for its Gauss–Newton approximation (set through
        ``minimize(..., gauss_newton=True)``).
    eps_active: ε0 of Bertsekas' ε-active set (1e-3).
    c1: Armijo sufficient-decrease constant (1e-4).
    shrink: Backtracking factor (0.5).
    max_backtracks: Step reductions before the line search fails (60).
    beta: Relative β of N&W Alg. 3.3: the smallest shift is beta·max_i |H_ii| (1e-8).
    mu_growth: Growth factor of the identity shift after a failed factorisation (2).
    mu_decay: The first shift tried is at least the previous iteration's over this (4).
""",
)
newton = SPEC.fn
