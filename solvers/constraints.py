"""General constraints lower ≤ c(x) ≤ upper: the seam between a transcription and the solvers.

The :class:`Constraints` protocol is the shared spec (/work/notes/constraints_spec.md), in
the spirit of scipy's ``NonlinearConstraint(fun, lb, ub, jac, hess)``: constraints are
data, a field of the objective (``objective.constraints``), never attached afterwards. An
objective is *constrained* when it has a ``constraints`` attribute that is not None and
has m > 0 rows (:func:`constraints_of`).

Conventions:
    * c, lower, upper: shape (m,), each row in its own units (N·m, N, rad, m, m/s);
      ``lower[i] == upper[i]`` marks an equality, ±inf a missing side.
    * Jc = ∂c/∂x: a ``scipy.sparse.csr_array`` of shape (m, N).
    * Multipliers λ: L(x, λ) = J(x) + λᵀc(x); at a KKT point λ_i ≥ 0 where c_i sits on its
      upper bound, λ_i ≤ 0 on its lower bound, 0 strictly inside, any sign for an equality.
    * Structure: every row of Jc has its nonzeros in one window of (b + 1) consecutive
      variables, b the objective's half-bandwidth (each row belongs to one time node,
      which touches only the degree + 1 control points of its span), so Jcᵀ D Jc has the
      objective's bandwidth. :func:`check_jacobian` verifies this once per run.

Helpers: :class:`RowSides` (which rows are equalities and which finite sides are
inequalities), :func:`violation` (per-row infeasibility), :func:`banded_gram` (Jcᵀ D Jc
as a :class:`~lienewton.solvers.banded.BandedHessian` in O(m b²)), :func:`add_hessians`.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np
import scipy.sparse

from lienewton.solvers.banded import BandedHessian
from lienewton.solvers.errors import SolverError
from lienewton.solvers.jit import as_f64, as_i64
from lienewton.solvers.objective import Hessian


@runtime_checkable
class Constraints(Protocol):
    """Constraints lower ≤ c(x) ≤ upper with a sparse, banded Jacobian.

    Attributes:
        m: Number of rows.
        lower: Shape (m,), -inf where a row has no lower bound.
        upper: Shape (m,), +inf where a row has no upper bound; lower[i] == upper[i] marks
            an equality.
    """

    m: int
    lower: np.ndarray
    upper: np.ndarray

    def values(self, x: np.ndarray) -> np.ndarray:
        """c(x), shape (m,). May be +inf/NaN where the objective's f is +inf.

        Args:
            x: Parameters, shape (N,).
        """
        ...

    def jacobian(self, x: np.ndarray) -> tuple[np.ndarray, scipy.sparse.csr_array]:
        """(c, Jc): c of shape (m,) and Jc = ∂c/∂x, CSR of shape (m, N).

        Args:
            x: Parameters, shape (N,).
        """
        ...

    def hessian(self, x: np.ndarray, mult: np.ndarray) -> Hessian:
        """Σ_i mult_i ∇²c_i(x), (N, N): a BandedHessian of the objective's bandwidth, or dense.

        Args:
            x: Parameters, shape (N,).
            mult: Weights, shape (m,).
        """
        ...

    def label(self, i: int) -> str:
        """One line naming row i, e.g. "actuator 'a4' ctrl <= 2.8973 at t = 0.391 s"."""
        ...


def constraints_of(problem: object) -> Constraints | None:
    """``problem.constraints`` if the problem is constrained (present, not None, m > 0)."""
    cons = getattr(problem, "constraints", None)
    if cons is None or int(getattr(cons, "m", 0)) <= 0:
        return None
    return cons


def is_constrained(problem: object) -> bool:
    """True if ``problem`` carries constraints with at least one row."""
    return constraints_of(problem) is not None


def row_label(cons: Constraints, i: int) -> str:
    """``cons.label(i)``, or a stand-in naming the row if the label itself fails (a label
    is for messages only: it must never hide the message)."""
    try:
        return str(cons.label(int(i)))
    except Exception as err:
        return f"row {i} (label failed: {err})"


@dataclasses.dataclass(frozen=True)
class RowSides:
    """Which rows are equalities and which finite sides are inequalities.

    Each finite side of a two-sided row lower ≤ c ≤ upper is its own inequality (only one
    can be active at a time); rows with lower == upper are equalities.

    Attributes:
        m: Number of rows.
        lower, upper: The validated bounds, shape (m,).
        eq: Shape (m,) bool, equality rows.
        up: Shape (m,) bool, rows whose finite upper side is an inequality c ≤ upper.
        lo: Shape (m,) bool, rows whose finite lower side is an inequality c ≥ lower.
        upper0, lower0: The bounds with 0.0 where the side does not exist (no inf − inf).
    """

    m: int
    lower: np.ndarray
    upper: np.ndarray
    eq: np.ndarray
    up: np.ndarray
    lo: np.ndarray
    upper0: np.ndarray
    lower0: np.ndarray

    @classmethod
    def of(cls, cons: Constraints) -> RowSides:
        """Validate ``cons.lower``/``cons.upper`` and classify the rows.

        Raises:
            SolverError: wrong shapes, NaN, lower > upper, or an equality at ±inf; the
                message names the first bad row by its label.
        """
        m = int(cons.m)
        lower = np.asarray(cons.lower, dtype=float)
        upper = np.asarray(cons.upper, dtype=float)
        for name, v in (("lower", lower), ("upper", upper)):
            if v.shape != (m,):
                raise SolverError(f"constraints.{name} must have shape ({m},), got {v.shape}")
            bad = np.flatnonzero(np.isnan(v))
            if bad.size:
                raise SolverError(
                    f"constraints.{name} is NaN at row {bad[0]} ({row_label(cons, bad[0])})"
                )
        bad = np.flatnonzero(lower > upper)
        if bad.size:
            i = bad[0]
            raise SolverError(
                f"constraints.lower > upper at row {i} ({row_label(cons, i)}): "
                f"{lower[i]} > {upper[i]}"
            )
        eq = lower == upper
        bad = np.flatnonzero(eq & ~np.isfinite(lower))
        if bad.size:
            i = bad[0]
            raise SolverError(
                f"constraint row {i} ({row_label(cons, i)}) is an equality at {lower[i]}; "
                "expected a finite value"
            )
        up = np.isfinite(upper) & ~eq
        lo = np.isfinite(lower) & ~eq
        upper0 = np.where(np.isfinite(upper), upper, 0.0)
        lower0 = np.where(np.isfinite(lower), lower, 0.0)
        return cls(m, lower, upper, eq, up, lo, upper0, lower0)


def violation(c: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Per-row violation max(lower − c, c − upper, 0), shape (m,) (NaN where c is NaN).

    Args:
        c: Constraint values, shape (m,).
        lower, upper: Bounds, shape (m,), ±inf allowed.
    """
    with np.errstate(invalid="ignore"):  # inf − inf where c is infinite on an open side
        v = np.maximum(np.maximum(lower - c, c - upper), 0.0)
    return np.where(np.isnan(c), np.nan, v)


def max_violation(c: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """max_i violation(c)_i (0.0 for m = 0; NaN if any c_i is NaN, inf if any is inf)."""
    v = violation(c, lower, upper)
    if v.size == 0:
        return 0.0
    if np.isnan(v).any():
        return float("nan")
    return float(v.max())


def signed_violation(c: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """c − P(c), P the projection onto [lower, upper]: the gradient of ½‖violation‖² with
    respect to c, shape (m,) (positive above upper, negative below lower, 0 inside)."""
    return c - np.clip(c, lower, upper)


def check_jacobian(
    c: np.ndarray,
    Jc: scipy.sparse.sparray | scipy.sparse.spmatrix,
    m: int,
    n: int,
    bandwidth: int | None,
    label: Callable[[int], str],
) -> scipy.sparse.csr_array:
    """Check c and Jc once: shapes, and every row's nonzeros within b + 1 consecutive columns.

    Args:
        c: Values, shape (m,).
        Jc: Jacobian, sparse (m, N) (converted to CSR).
        m, n: Expected sizes.
        bandwidth: The objective's half-bandwidth b, or None (dense: no structure needed).
        label: ``constraints.label``.

    Returns:
        Jc as a ``csr_array``.

    Raises:
        SolverError: a wrong shape, or a row spanning more than b + 1 columns (named by its
            label).
    """
    c = np.asarray(c)
    if c.shape != (m,):
        raise SolverError(f"constraints.jacobian returned c of shape {c.shape}, expected ({m},)")
    if not scipy.sparse.issparse(Jc):
        raise SolverError(
            f"constraints.jacobian must return a scipy.sparse CSR array, got {type(Jc).__name__}"
        )
    Jc = scipy.sparse.csr_array(Jc)
    if Jc.shape != (m, n):
        raise SolverError(
            f"constraints.jacobian returned Jc of shape {Jc.shape}, expected ({m}, {n})"
        )
    if bandwidth is None or Jc.nnz == 0:
        return Jc
    first, last = row_extents(Jc)
    span = last - first
    bad = np.flatnonzero(span > bandwidth)
    if bad.size:
        i = int(bad[0])
        raise SolverError(
            f"constraint row {i} ({label(i)}) has nonzeros in columns {first[i]}..{last[i]}, "
            f"wider than bandwidth + 1 = {bandwidth + 1} consecutive variables"
        )
    return Jc


def row_extents(Jc: scipy.sparse.csr_array) -> tuple[np.ndarray, np.ndarray]:
    """(first, last) column of each row's stored entries, shape (m,) each (0, 0 for an
    empty row)."""
    m = Jc.shape[0]
    counts = np.diff(Jc.indptr)
    first = np.zeros(m, dtype=np.int64)
    last = np.zeros(m, dtype=np.int64)
    nonempty = counts > 0
    if nonempty.any():
        starts = Jc.indptr[:-1][nonempty]
        first[nonempty] = np.minimum.reduceat(Jc.indices, starts)
        last[nonempty] = np.maximum.reduceat(Jc.indices, starts)
    return first, last


def as_csr(Jc) -> scipy.sparse.csr_array:
    """``Jc`` as a ``csr_array``, without a copy when it already is one."""
    return Jc if isinstance(Jc, scipy.sparse.csr_array) else scipy.sparse.csr_array(Jc)


def rmatvec(Jc: scipy.sparse.csr_array, v: np.ndarray) -> np.ndarray:
    """Jcᵀ v, shape (N,), from the CSR arrays directly: ``Jc.T @ v`` builds a transposed
    matrix first (a scipy constructor, ~30 µs, on every gradient of the augmented
    Lagrangian; measured 2 ms of the two-link's 13 ms solve)."""
    v = np.asarray(v, dtype=float)
    n = Jc.shape[1]
    if Jc.nnz == 0:
        return np.zeros(n)
    weights = Jc.data * np.repeat(v, np.diff(Jc.indptr))
    return np.bincount(Jc.indices, weights=weights, minlength=n)


@functools.lru_cache(maxsize=64)
def _window_pairs(b: int) -> tuple[np.ndarray, np.ndarray]:
    """Every pair (t, t + k) of a window of b + 1 entries (np.triu_indices, cached)."""
    return np.triu_indices(b + 1)


def banded_gram(Jc: scipy.sparse.csr_array, d: np.ndarray, bandwidth: int) -> BandedHessian:
    """Jcᵀ diag(d) Jc in lower band storage, O(Σ_i nnz_i²), for rows within b + 1 columns.

    Only rows with d_i ≠ 0 are used (in the augmented Lagrangian, the active ones). The
    compiled kernel :func:`lienewton.solvers.gram_kernel.gram_band` loops over each row's
    stored entries; :func:`banded_gram_reference` is the numpy version it is tested
    against.

    Args:
        Jc: Shape (m, N), CSR, each row within b + 1 consecutive columns
            (:func:`check_jacobian`).
        d: Diagonal weights, shape (m,).
        bandwidth: Half-bandwidth b of the result (clipped to N − 1).

    Returns:
        The (N, N) product as a BandedHessian of bandwidth min(b, N − 1).

    Raises:
        ValueError: A row with d_i ≠ 0 spans more than b + 1 columns.
    """
    from lienewton.solvers.gram_kernel import gram_band  # numba: imported where used

    m, n = Jc.shape
    b = max(0, min(int(bandwidth), n - 1))
    ab = np.zeros((b + 1, n))
    if Jc.nnz == 0:
        return BandedHessian(ab)
    outside = gram_band(as_i64(Jc.indptr), as_i64(Jc.indices), as_f64(Jc.data),
                        as_f64(d), b, ab)  # fmt: skip
    if outside >= 0:
        raise ValueError(f"banded_gram: row {outside} has entries more than the bandwidth {b} "
                         "columns apart")  # fmt: skip
    return BandedHessian(ab)


def banded_gram_reference(
    Jc: scipy.sparse.csr_array, d: np.ndarray, bandwidth: int
) -> BandedHessian:
    """:func:`banded_gram` in numpy, the reference its kernel is tested against.

    Each row is gathered into a dense window W_i of b + 1 entries starting at column s_i;
    then for every band offset k, H[s_i + t + k, s_i + t] += d_i W_i[t] W_i[t + k], summed
    over rows and offsets by one ``bincount``. Shapes as :func:`banded_gram`'s.
    """
    m, n = Jc.shape
    b = max(0, min(int(bandwidth), n - 1))
    ab = np.zeros((b + 1, n))
    d = np.asarray(d, dtype=float)
    rows = np.flatnonzero(d)
    if rows.size == 0 or Jc.nnz == 0:
        return BandedHessian(ab)
    first, _ = row_extents(Jc)
    start = np.minimum(first, n - 1 - b)
    entry_row = np.repeat(np.arange(m), np.diff(Jc.indptr))
    slot = entry_row * (b + 1) + (Jc.indices - start[entry_row])
    W = np.bincount(slot, weights=Jc.data, minlength=m * (b + 1)).reshape(m, b + 1)
    W = W[rows]
    start = start[rows]
    # every pair (t, t + k) of a window in one bincount: ab[k, s + t] += d W[t] W[t + k]
    t, t2 = _window_pairs(b)
    vals = d[rows, None] * W[:, t] * W[:, t2]
    where = (t2 - t) * n + start[:, None] + t
    ab += np.bincount(where.ravel(), weights=vals.ravel(), minlength=(b + 1) * n).reshape(b + 1, n)
    return BandedHessian(ab)


def dense_gram(Jc: scipy.sparse.csr_array, d: np.ndarray) -> np.ndarray:
    """Jcᵀ diag(d) Jc as a dense (N, N) array (for objectives without a bandwidth)."""
    weighted = scipy.sparse.csr_array(Jc.multiply(np.asarray(d, dtype=float)[:, None]))
    return np.asarray((Jc.T @ weighted).toarray())


def add_hessians(parts: Sequence[Hessian], n: int, bandwidth: int | None) -> Hessian:
    """Sum of symmetric (N, N) matrices, banded (the widest band among ``bandwidth`` and the
    banded parts; dense parts are cut to it) or dense when ``bandwidth`` is None.

    Raises:
        SolverError: a part of the wrong size.
    """
    for H in parts:
        if H.shape != (n, n):
            raise SolverError(f"Hessian of shape {H.shape} in a sum of ({n}, {n}) Hessians")
    if bandwidth is None:
        total = np.zeros((n, n))
        for H in parts:
            total += H.to_dense() if isinstance(H, BandedHessian) else np.asarray(H, dtype=float)
        return total
    widths = [H.bandwidth for H in parts if isinstance(H, BandedHessian)]
    b = max([min(int(bandwidth), n - 1), *widths])
    ab = np.zeros((b + 1, n))
    for H in parts:
        if not isinstance(H, BandedHessian):
            H = BandedHessian.from_dense(np.asarray(H, dtype=float), b)
        ab[: H.bandwidth + 1] += H.ab
    return BandedHessian(ab)


def least_squares_multipliers(
    g: np.ndarray,
    Jc: scipy.sparse.csr_array,
    c: np.ndarray,
    sides: RowSides,
    free: np.ndarray,
    ctol: float,
) -> np.ndarray:
    """Sign-constrained least-squares multipliers at a point, shape (m,).

    The rows taken as active are the equalities and every inequality side within ``ctol``
    of its bound (or beyond it); the others get λ_i = 0. On the ``free`` variables, λ_A
    solves min ‖g_F + Jc_{A,F}ᵀ λ_A‖₂ with λ_i ≥ 0 on an active upper side, ≤ 0 on an active
    lower side and free on an equality (bounded-variable least squares,
    ``scipy.optimize.lsq_linear``). When more rows are active than there are free
    directions (a degenerate vertex), the multipliers are not unique and this picks one of
    the least-squares solutions; the caller's KKT test decides whether it is good enough.

    Args:
        g: ∇J, shape (N,).
        Jc: ∂c/∂x, CSR (m, N).
        c: Constraint values, shape (m,).
        sides: The row classification.
        free: Shape (N,) bool, the variables off their box bounds.
        ctol: Distance to a bound that counts as active, in each row's units.
    """
    import scipy.optimize  # only the multiplier estimate needs it

    m = sides.m
    lam = np.zeros(m)
    at_up = sides.up & (c >= sides.upper0 - ctol)
    at_lo = sides.lo & (c <= sides.lower0 + ctol)
    active = sides.eq | at_up | at_lo
    if not active.any() or not free.any():
        return lam
    rows = np.flatnonzero(active)
    A = scipy.sparse.csr_array(Jc)[rows][:, np.flatnonzero(free)].T.toarray()
    lb = np.where(at_up[rows] & ~at_lo[rows], 0.0, -np.inf)
    ub = np.where(at_lo[rows] & ~at_up[rows], 0.0, np.inf)
    sol = scipy.optimize.lsq_linear(A, -np.asarray(g, dtype=float)[free], bounds=(lb, ub),
                                    method="bvls", tol=1e-14)  # fmt: skip
    lam[rows] = sol.x
    return lam
