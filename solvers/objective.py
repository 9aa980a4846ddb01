"""The interface every objective J(P) offers to the solvers.

A problem is any object with the attributes and methods of :class:`Objective` (structural
typing: no base class to inherit). N is the number of free parameters (for the paper, the
B-spline control points of all joints, flattened).

Conventions:
    * x, g: shape (N,) float arrays.
    * H: either a dense (N, N) ndarray or a :class:`lienewton.solvers.banded.BandedHessian`.
    * ``fun`` may return ``+inf`` where the point is infeasible (e.g. a closed-chain loop
      fails to close); line searches then shorten the step. NaN (or ``-inf``) is treated as
      an error and ends the run with ``Status.NON_FINITE``.
    * ``lower``/``upper`` may be None (unbounded) or contain ±inf entries.
    * An objective may carry general constraints lower ≤ c(x) ≤ upper as a field
      ``constraints`` (:class:`lienewton.solvers.constraints.Constraints`, set at
      construction); with m > 0 rows it is *constrained*, and steepest_descent, newton and
      bfgs solve it by the augmented Lagrangian (docs/solvers.md). It may then also offer
      ``lagrangian_hess(x, mult, obj_factor=1.0) -> (f, g, c, Jc, H)``,
      ``fun_and_values(x) -> (f, c)`` and ``grad_and_jacobian(x) -> (f, g, c, Jc)``
      (the IPOPT adapter's), each one pass where J and c share their work (c may be
      anything where f is not finite). Unconstrained objectives omit them all.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from lienewton.solvers.banded import BandedHessian

Hessian = np.ndarray | BandedHessian


@runtime_checkable
class Objective(Protocol):
    """A smooth objective f: ℝᴺ → ℝ ∪ {+inf} with box bounds and banded Hessian structure.

    Attributes:
        n: Number of free parameters N.
        x0: Default starting point, shape (N,).
        lower: Lower bounds, shape (N,), entries may be -inf; None means unbounded below.
        upper: Upper bounds, shape (N,), entries may be +inf; None means unbounded above.
        bandwidth: Half-bandwidth b of the Hessian (H[i, j] = 0 for |i − j| > b), or None
            for a dense Hessian.
    """

    n: int
    x0: np.ndarray
    lower: np.ndarray | None
    upper: np.ndarray | None
    bandwidth: int | None

    def fun(self, x: np.ndarray) -> float:
        """Objective value f(x) (``+inf`` if x is infeasible).

        Args:
            x: Parameters, shape (N,).
        """
        ...

    def grad(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """Value and gradient.

        Args:
            x: Parameters, shape (N,).

        Returns:
            (f, g) with g of shape (N,).
        """
        ...

    def hess(self, x: np.ndarray, gauss_newton: bool = False) -> tuple[float, np.ndarray, Hessian]:
        """Value, gradient and Hessian.

        Args:
            x: Parameters, shape (N,).
            gauss_newton: If True, the objective may return the Gauss–Newton approximation
                (for J = ∫τᵀWτ dt: 2∫∇τᵀW∇τ dt, dropping the second-derivative term).

        Returns:
            (f, g, H) with g of shape (N,) and H dense (N, N) or a ``BandedHessian``.
        """
        ...
