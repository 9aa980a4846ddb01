"""Box constraints l ≤ x ≤ u: projection, projected gradient and the ε-active set.

Follows Bertsekas, "Projected Newton methods for optimization problems with simple
constraints", SIAM J. Control Optim. 20(2), 1982 (the two-metric projection method):

    P(x)      = min(max(x, l), u)                      (projection onto the box)
    pg(x, g)  = x − P(x − g)                           (projected gradient; = g unbounded)
    ε         = min(ε0, ‖pg‖₂)
    A(x)      = {i: x_i ≤ l_i + ε and g_i > 0} ∪ {i: x_i ≥ u_i − ε and g_i < 0}

Variables in A are held against their bound by a diagonally scaled gradient step; the
others (the free set) take a Newton, quasi-Newton or gradient step.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from lienewton.solvers.errors import SolverError
from lienewton.solvers.options_check import Real

# A variable within this relative distance of a bound at the end of a run is reported as
# active. The projection puts variables exactly on their bounds; the slack only absorbs the
# rounding of steps that stop at a bound without being projected (a capped Wolfe step).
_ACTIVE_RTOL = 1e-12

# The methods' option ε0 (lienewton.solvers.options_check): Bertsekas' convergence proof
# needs ε0 > 0; a negative one would empty A of variables sitting on their bounds.
EPS_ACTIVE_RULES = {"eps_active": Real(0)}


@dataclasses.dataclass(frozen=True)
class Box:
    """Bounds l ≤ x ≤ u.

    Attributes:
        lower: Shape (N,), entries may be -inf.
        upper: Shape (N,), entries may be +inf.
        bounded: False if every bound is infinite (then every operation is the identity).
    """

    lower: np.ndarray
    upper: np.ndarray
    bounded: bool

    @classmethod
    def from_bounds(cls, n: int, lower: np.ndarray | None, upper: np.ndarray | None) -> Box:
        """Validate and broadcast bounds (None means unbounded on that side).

        Raises:
            SolverError: Wrong shape, NaN entries, or lower > upper somewhere.
        """
        lo = np.full(n, -np.inf) if lower is None else np.asarray(lower, dtype=float)
        hi = np.full(n, np.inf) if upper is None else np.asarray(upper, dtype=float)
        for name, v in (("lower", lo), ("upper", hi)):
            if v.shape != (n,):
                raise SolverError(f"{name} bounds must have shape ({n},), got {v.shape}")
            if np.isnan(v).any():
                raise SolverError(f"{name} bounds contain NaN")
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            i = bad[0]
            raise SolverError(f"lower > upper at index {i}: {lo[i]} > {hi[i]}")
        bounded = bool(np.isfinite(lo).any() or np.isfinite(hi).any())
        return cls(lo, hi, bounded)

    def project(self, x: np.ndarray) -> np.ndarray:
        """P(x), shape (N,)."""
        return np.clip(x, self.lower, self.upper) if self.bounded else x

    def projected_gradient(self, x: np.ndarray, g: np.ndarray) -> np.ndarray:
        """x − P(x − g), shape (N,); zero exactly at a first-order (KKT) point."""
        return x - self.project(x - g) if self.bounded else g

    def active(self, x: np.ndarray, g: np.ndarray, eps: float) -> np.ndarray:
        """Bertsekas' ε-active set A (shape (N,) bool); see the module docstring."""
        if not self.bounded:
            return np.zeros(x.shape, dtype=bool)
        return ((x <= self.lower + eps) & (g > 0)) | ((x >= self.upper - eps) & (g < 0))

    def step_to_boundary(self, x: np.ndarray, d: np.ndarray) -> float:
        """Largest α ≥ 0 with x + α d inside the box (inf if the ray never leaves it)."""
        if not self.bounded:
            return np.inf
        with np.errstate(divide="ignore", invalid="ignore"):
            to_lo = np.where(d < 0, (self.lower - x) / d, np.inf)
            to_hi = np.where(d > 0, (self.upper - x) / d, np.inf)
        return float(max(0.0, min(to_lo.min(initial=np.inf), to_hi.min(initial=np.inf))))

    def at_bounds(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(at_lower, at_upper) masks, shape (N,) bool each."""
        if not self.bounded:
            none = np.zeros(x.shape, dtype=bool)
            return none, none.copy()
        # Only finite bounds get slack (inf · rtol would turn -inf into NaN).
        slack_lo = np.where(np.isfinite(self.lower), np.abs(self.lower), 0.0)
        slack_hi = np.where(np.isfinite(self.upper), np.abs(self.upper), 0.0)
        slack_lo = _ACTIVE_RTOL * np.maximum(1.0, slack_lo)
        slack_hi = _ACTIVE_RTOL * np.maximum(1.0, slack_hi)
        return x <= self.lower + slack_lo, x >= self.upper - slack_hi
