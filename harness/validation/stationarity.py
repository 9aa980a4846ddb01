"""The harness's own stationarity measure at a returned point: one yardstick for every method.

Methods stop by their own tests (ours on the 2-norm of the projected gradient, IPOPT on its
scaled NLP error, L-BFGS-B on an ∞-norm or on the relative reduction of J, Newton-CG on
the step length), so their "converged" means different things. The harness therefore
evaluates the objective itself at the point a run returned and measures, the same way for
every method:

* without constraints, the projected-gradient norm ‖x − P(x − ∇J(x))‖₂ (P the projection
  onto the box; ∇J from ``objective.grad``, not the solver's ``result.grad``);
* with constraints (``objective.constraints``, m > 0), the KKT residual
  ‖x − P(x − (∇J + Jcᵀλ))‖₂ and the violation max_i max(lower_i − c_i, c_i − upper_i, 0)
  (each row in its units), with λ the multipliers the method returned, each clipped to
  its sign (≥ 0 on a row with only an upper side, ≤ 0 with only a lower side), so that a
  wrong-signed multiplier shows as a residual; when the method returned none, λ is a
  least-squares estimate (:func:`least_squares_multipliers`). Complementarity,
  max |min(multiplier of a side, slack of that side)|, is measured with the same λ.

A run is *stationary* when the residual is ≤ tol (× max(1, |J|) for the relative
criterion) and, with constraints, the violation and the complementarity are ≤ ctol
(:data:`DEFAULT_CTOL`, the constraint spec's default, in each row's units, or the run's
own ``ctol`` option: :func:`ctol_of`): one tolerance for all methods. This is computed
here, with numpy and scipy only, independently of the solvers' own helpers, so that a
method's claim is checked and not repeated. The measure costs one ``grad`` evaluation
(and one ``constraints.jacobian``), not counted in the run's evaluations.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse

DEFAULT_CTOL = 1e-6  # per constraint row, in its units (the constraint spec's default)


def verdict(residual: float, violation: float, complementarity: float, threshold: float,
            ctol: float) -> bool:  # fmt: skip
    """The rule of *stationary* (module docstring): residual ≤ threshold, violation and
    complementarity ≤ ctol (both 0 without constraints); a NaN fails it."""
    return bool(residual <= threshold and violation <= ctol and complementarity <= ctol)


def ctol_of(options: Any) -> float:
    """The feasibility tolerance a run was given: its ``ctol`` option (a mapping of the
    method's options, or (key, value) pairs), else :data:`DEFAULT_CTOL`; the harness
    judges the run at the tolerance it was asked to meet (``--option ctol=1e-7``)."""
    given = dict(options or {}).get("ctol")
    return DEFAULT_CTOL if given is None else float(given)


@dataclasses.dataclass(frozen=True)
class Stationarity:
    """The measure at one returned point (module docstring).

    Attributes:
        residual: The projected-gradient norm (of J, or of the Lagrangian with
            constraints); NaN where J or its gradient is not finite.
        violation: Max constraint violation (0.0 without constraints).
        complementarity: Max |min(multiplier, slack)| over the inequality sides (0.0
            without constraints).
        multipliers: Where λ came from: "" (no constraints), "method" or
            "least_squares".
        threshold: The residual's tolerance applied: tol, or tol·max(1, |J|).
        ctol: The violation and complementarity tolerance applied.
        stationary: The verdict: residual ≤ threshold (and violation, complementarity
            ≤ ctol).
    """

    residual: float
    violation: float
    complementarity: float
    multipliers: str
    threshold: float
    ctol: float
    stationary: bool

    def to_json(self) -> dict[str, Any]:
        """The ``stationarity`` block of a solve record."""
        return dataclasses.asdict(self)

    def line(self, claimed: bool | None = None) -> str:
        """One line for a report: the measure, the verdict, and a method's claim of
        convergence that the measure does not bear out."""
        text = f"{self.residual:.3e} (tol {self.threshold:.3g})"
        if self.multipliers:
            text += (f", violation {self.violation:.2e}, complementarity "
                     f"{self.complementarity:.2e} (ctol {self.ctol:g}; λ from "
                     f"{self.multipliers.replace('_', ' ')})")  # fmt: skip
        verdict = "stationary" if self.stationary else "NOT stationary"
        if claimed and not self.stationary:
            verdict += ": the method claims converged above the tolerance"
        return f"{text}: {verdict}"


def _box(objective, n: int) -> tuple[np.ndarray, np.ndarray]:
    lo = getattr(objective, "lower", None)
    hi = getattr(objective, "upper", None)
    lo = np.full(n, -np.inf) if lo is None else np.asarray(lo, dtype=float)
    hi = np.full(n, np.inf) if hi is None else np.asarray(hi, dtype=float)
    return lo, hi


def _constraints(objective):
    cons = getattr(objective, "constraints", None)
    if cons is None or int(getattr(cons, "m", 0)) <= 0:
        return None
    return cons


def projected_residual(x: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """‖x − clip(x − g, lo, hi)‖₂, by BLAS's scaled nrm2 (no overflow in the squares of a
    finite gradient of 1e301 entries, which numpy's norm turns into inf)."""
    r = np.ascontiguousarray(x - np.clip(x - g, lo, hi), dtype=float)
    return float(scipy.linalg.blas.dnrm2(r)) if r.size else 0.0


def least_squares_multipliers(
    x: np.ndarray, g: np.ndarray, c: np.ndarray, Jc, lower: np.ndarray, upper: np.ndarray,
    lo: np.ndarray, hi: np.ndarray, ctol: float,
) -> np.ndarray:  # fmt: skip
    """A multiplier estimate for a method that returned none, shape (m,).

    The rows taken as active are the equalities and every row within ``ctol`` of a finite
    side (or beyond it); the others get λ_i = 0. On the variables farther than ``ctol``
    from their bounds (those on or next to a bound have their own box multipliers: an
    interior-point method stops a little inside), λ_A solves the bounded linear least
    squares min ‖∇J_F + Jc_{A,F}ᵀ λ_A‖₂ with λ_i ≥ 0 for rows active at their upper side,
    ≤ 0 at their lower side, free for equalities (``scipy.optimize.lsq_linear``).
    """
    m = c.size
    lam = np.zeros(m)
    eq = lower == upper
    at_up = ~eq & np.isfinite(upper) & (c >= upper - ctol)
    at_lo = ~eq & np.isfinite(lower) & (c <= lower + ctol)
    active = eq | at_up | at_lo
    free = (x > lo + ctol) & (x < hi - ctol)
    if not active.any() or not free.any():
        return lam
    import scipy.optimize  # here: 0.3 s of a warm solve's imports, for constrained runs only

    A = scipy.sparse.csr_array(Jc)[np.flatnonzero(active)][:, np.flatnonzero(free)].T
    lb = np.where(at_up[active] & ~at_lo[active], 0.0, -np.inf)
    ub = np.where(at_lo[active] & ~at_up[active], 0.0, np.inf)
    sol = scipy.optimize.lsq_linear(A.toarray() if A.shape[1] < 200 else A, -g[free],
                                    bounds=(lb, ub), lsmr_tol="auto")  # fmt: skip
    lam[active] = sol.x
    return lam


def measure(
    objective,
    x: np.ndarray,
    multipliers: np.ndarray | None = None,
    *,
    tol: float,
    criterion: str = "absolute",
    ctol: float = DEFAULT_CTOL,
) -> Stationarity:
    """The harness's stationarity measure of ``objective`` at ``x`` (module docstring).

    Args:
        objective: The problem (an :class:`~lienewton.solvers.objective.Objective`,
            optionally with ``constraints``).
        x: The returned point, shape (N,).
        multipliers: The method's multipliers, shape (m,); None or empty for an estimate.
        tol: The stopping tolerance the verdict applies.
        criterion: "absolute" or "relative" (tol × max(1, |J|)).
        ctol: Violation and complementarity tolerance.
    """
    x = np.asarray(x, dtype=float)
    lo, hi = _box(objective, x.size)
    f, g = math.nan, np.full(x.size, math.nan)
    if np.isfinite(x).all():
        f, g = objective.grad(x)
        f, g = float(f), np.asarray(g, dtype=float)
    scale = max(1.0, abs(f)) if criterion == "relative" and math.isfinite(f) else 1.0
    threshold = float(tol) * scale
    nan = Stationarity(math.nan, math.nan, math.nan, "", threshold, ctol, False)
    if not (math.isfinite(f) and np.isfinite(g).all()):
        return dataclasses.replace(nan, multipliers="" if _constraints(objective) is None
                                   else "method")  # fmt: skip
    cons = _constraints(objective)
    if cons is None:
        r = projected_residual(x, g, lo, hi)
        return Stationarity(r, 0.0, 0.0, "", threshold, ctol,
                            verdict(r, 0.0, 0.0, threshold, ctol))  # fmt: skip
    c, Jc = cons.jacobian(x)
    c = np.asarray(c, dtype=float)
    Jc = scipy.sparse.csr_array(Jc)
    lower = np.asarray(cons.lower, dtype=float)
    upper = np.asarray(cons.upper, dtype=float)
    if not np.isfinite(c).all():
        return dataclasses.replace(nan, multipliers="method")
    given = multipliers is not None and np.asarray(multipliers).size == c.size
    if given and np.isfinite(np.asarray(multipliers, dtype=float)).all():
        lam, source = np.asarray(multipliers, dtype=float), "method"
    else:
        lam = least_squares_multipliers(x, g, c, Jc, lower, upper, lo, hi, ctol)
        source = "least_squares"
    eq = lower == upper
    has_up, has_lo = np.isfinite(upper) & ~eq, np.isfinite(lower) & ~eq
    lam = np.where(has_up & ~has_lo, np.maximum(lam, 0.0), lam)  # sign of each side
    lam = np.where(has_lo & ~has_up, np.minimum(lam, 0.0), lam)
    lam = np.where(eq | has_up | has_lo, lam, 0.0)
    r = projected_residual(x, g + Jc.T @ lam, lo, hi)
    with np.errstate(invalid="ignore"):
        v = np.maximum(np.maximum(lower - c, c - upper), 0.0)
    violation = float(v.max(initial=0.0))
    slack_up = np.where(has_up, upper - c, 0.0)
    slack_lo = np.where(has_lo, c - lower, 0.0)
    comp = max(
        float(np.abs(np.minimum(np.where(has_up, np.maximum(lam, 0.0), 0.0), slack_up)).max()),
        float(np.abs(np.minimum(np.where(has_lo, np.maximum(-lam, 0.0), 0.0), slack_lo)).max()),
    )
    return Stationarity(r, violation, comp, source, threshold, ctol,
                        verdict(r, violation, comp, threshold, ctol))  # fmt: skip


def measure_result(objective, result, *, tol: float, criterion: str = "absolute",
                   ctol: float = DEFAULT_CTOL) -> Stationarity:  # fmt: skip
    """:func:`measure` at ``result.x`` with ``result.multipliers``."""
    mult = getattr(result, "multipliers", None)
    return measure(objective, result.x, mult, tol=tol, criterion=criterion, ctol=ctol)
