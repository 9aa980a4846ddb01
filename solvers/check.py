"""Compare an objective's analytic derivatives with central finite differences.

Used by ``minimize(..., check_derivatives=True)`` at the projected x0, as MuJoCo's
``minimize.least_squares`` checks a user Jacobian before iterating. The gradient is compared
with the central-difference gradient of ``fun`` (h = ε^{1/3} max(1, |x_i|)), the Hessian
with central differences of the analytic gradient (same steps, dense: 2N ``grad`` calls),
and the f and g that ``fun``, ``grad`` and ``hess`` return with each other. Each error is

    ‖a − b‖∞ / max(1, ‖b‖∞)     (b the finite-difference reference),

relative for entries above 1 and absolute below, so that a near-stationary x0 does not turn
rounding noise into a large "relative" error.
"""

from __future__ import annotations

import dataclasses
from typing import TextIO

import numpy as np

from lienewton.solvers.banded import BandedHessian
from lienewton.solvers.errors import DerivativeCheckError
from lienewton.solvers.finite_difference import GRAD_STEP, fd_gradient
from lienewton.solvers.objective import Objective

DEFAULT_RTOL = 1e-4


@dataclasses.dataclass(frozen=True)
class DerivativeCheck:
    """Relative errors of the analytic derivatives at x.

    Attributes:
        consistency_error: Largest disagreement between the f of ``fun``, ``grad`` and
            ``hess``, and between the g of ``grad`` and ``hess``.
        grad_error: Gradient against central differences of ``fun``.
        hess_error: Hessian against central differences of ``grad``.
        rtol: The threshold they were held to.
    """

    consistency_error: float
    grad_error: float
    hess_error: float
    rtol: float

    @property
    def passed(self) -> bool:
        """True if every error is within ``rtol``."""
        return max(self.consistency_error, self.grad_error, self.hess_error) <= self.rtol


def _error(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b), initial=0.0) / max(1.0, np.max(np.abs(b), initial=0.0)))


def check_derivatives(
    problem: Objective,
    x: np.ndarray,
    rtol: float = DEFAULT_RTOL,
    *,
    raise_on_failure: bool = True,
    output: TextIO | None = None,
) -> DerivativeCheck:
    """Measure (and by default enforce) the agreement of fun, grad and hess at x.

    Args:
        problem: The objective.
        x: Point, shape (N,).
        rtol: Largest acceptable error.
        raise_on_failure: Raise instead of returning a failed check.
        output: Text stream for a one-line report.

    Raises:
        DerivativeCheckError: An error exceeds ``rtol`` (the check is attached).
    """
    x = np.asarray(x, dtype=float)
    f = float(problem.fun(x))
    fg, g = problem.grad(x)
    fh, gh, H = problem.hess(x)
    H = H.to_dense() if isinstance(H, BandedHessian) else np.asarray(H, dtype=float)
    consistency_error = max(_error(fg, f), _error(fh, f), _error(gh, g))
    grad_error = _error(g, fd_gradient(problem.fun, x))
    # Central differences of the analytic gradient, one column per parameter.
    h = (x + GRAD_STEP * np.maximum(1.0, np.abs(x))) - x
    H_fd = np.empty_like(H)
    for j in range(x.size):
        xp, xm = x.copy(), x.copy()
        xp[j] += h[j]
        xm[j] -= h[j]
        H_fd[:, j] = (problem.grad(xp)[1] - problem.grad(xm)[1]) / (xp[j] - xm[j])
    hess_error = _error(H, 0.5 * (H_fd + H_fd.T))
    check = DerivativeCheck(consistency_error, grad_error, hess_error, rtol)
    summary = (
        f"consistency {check.consistency_error:.2e}, grad {check.grad_error:.2e}, "
        f"hess {check.hess_error:.2e}"
    )
    if output is not None:
        print(f"derivative check: {summary} (rtol {rtol:.0e})", file=output)
    if raise_on_failure and not check.passed:
        what, worst = max(
            ("fun, grad and hess disagree on f or g", check.consistency_error),
            ("analytic gradient differs from central differences of fun", check.grad_error),
            ("analytic Hessian differs from central differences of grad", check.hess_error),
            key=lambda item: item[1],
        )
        raise DerivativeCheckError(
            f"{what}: error {worst:.3e} > rtol {rtol:.1e} ({summary})", check
        )
    return check
