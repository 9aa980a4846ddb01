"""Symmetric banded matrices in LAPACK lower band storage, and their Cholesky factors.

The objective's Hessian is banded because each B-spline control point influences only a
few neighbouring knot spans (paper, section II). Storing only the band makes Newton's linear
solve O(N b²) instead of O(N³).

Storage (scipy's ``lower=True`` convention for ``cholesky_banded``/``solveh_banded``):
``ab`` has shape (b + 1, N) and ``ab[k, j] = H[j + k, j]`` for ``j + k < N``; the unused
tail ``ab[k, N - k:]`` is kept at zero.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dpbtrf as _dpbtrf
from scipy.linalg.lapack import dpbtrs as _dpbtrs

from lienewton.solvers.errors import SolverError


class BandedCholesky:
    """Cholesky factor L (H = L Lᵀ) of a banded SPD matrix, in lower band storage.

    Attributes:
        cb: Factor in lower band storage, shape (b + 1, N).
    """

    def __init__(self, cb: np.ndarray) -> None:
        self.cb = cb

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Solve H x = rhs in O(N b).

        Args:
            rhs: Right-hand side, shape (N,) or (N, k).

        Returns:
            x with the shape of ``rhs``.
        """
        rhs = np.asarray(rhs, dtype=float)
        x, info = _dpbtrs(self.cb, rhs.reshape(rhs.shape[0], -1), lower=1)
        if info != 0:
            raise SolverError(f"dpbtrs: illegal argument {-info}")
        return x.reshape(rhs.shape)


class BandedHessian:
    """Symmetric banded matrix H with half-bandwidth b, lower band storage.

    Attributes:
        ab: Band storage, shape (b + 1, N): ``ab[k, j] = H[j + k, j]``.
    """

    def __init__(self, ab: np.ndarray) -> None:
        ab = np.asarray(ab, dtype=float)
        if ab.ndim != 2 or ab.shape[0] < 1:
            raise SolverError(f"band storage must have shape (b + 1, N), got {ab.shape}")
        self.ab = ab

    @property
    def n(self) -> int:
        """Matrix size N."""
        return self.ab.shape[1]

    @property
    def bandwidth(self) -> int:
        """Half-bandwidth b."""
        return self.ab.shape[0] - 1

    @property
    def shape(self) -> tuple[int, int]:
        """(N, N), so that code written for dense arrays can ask for the size."""
        return (self.n, self.n)

    @classmethod
    def from_dense(cls, H: np.ndarray, b: int) -> BandedHessian:
        """Take the lower band of a dense symmetric matrix (entries beyond b are dropped).

        Args:
            H: Dense matrix, shape (N, N).
            b: Half-bandwidth to keep; clipped to N - 1.
        """
        H = np.asarray(H, dtype=float)
        if H.ndim != 2 or H.shape[0] != H.shape[1]:
            raise SolverError(f"H must be square, got shape {H.shape}")
        n = H.shape[0]
        b = max(0, min(int(b), n - 1))
        ab = np.zeros((b + 1, n))
        for k in range(b + 1):
            ab[k, : n - k] = np.diagonal(H, -k)
        return cls(ab)

    def to_dense(self) -> np.ndarray:
        """The full symmetric matrix, shape (N, N)."""
        n = self.n
        H = np.zeros((n, n))
        idx = np.arange(n)
        for k in range(self.bandwidth + 1):
            j = idx[: n - k]
            H[j + k, j] = self.ab[k, : n - k]
            H[j, j + k] = self.ab[k, : n - k]
        return H

    def diagonal(self) -> np.ndarray:
        """Main diagonal, shape (N,)."""
        return self.ab[0].copy()

    def matvec(self, v: np.ndarray) -> np.ndarray:
        """H v in O(N b).

        Args:
            v: Vector, shape (N,).

        Returns:
            H v, shape (N,).
        """
        n = self.n
        y = self.ab[0] * v
        for k in range(1, self.bandwidth + 1):
            band = self.ab[k, : n - k]
            y[k:] += band * v[: n - k]  # H[j + k, j] v[j]
            y[: n - k] += band * v[k:]  # H[j, j + k] v[j + k], by symmetry
        return y

    def __matmul__(self, v: np.ndarray) -> np.ndarray:
        return self.matvec(v)

    def add_identity(self, mu: float) -> BandedHessian:
        """H + mu I as a new matrix."""
        ab = self.ab.copy()
        ab[0] += mu
        return BandedHessian(ab)

    def free_block(self, mask: np.ndarray) -> BandedHessian:
        """Principal submatrix H[mask][:, mask], still banded with half-bandwidth ≤ b.

        Deleting rows and columns can only bring entries closer to the diagonal in position,
        and an entry with index gap > b is zero, so the band survives. O(N b).

        Args:
            mask: Shape (N,) bool, True for the rows/columns to keep.
        """
        free = np.flatnonzero(mask)
        m = free.size
        b = min(self.bandwidth, max(m - 1, 0))
        ab = np.zeros((b + 1, m))
        for k in range(b + 1):
            rows, cols = free[k:], free[: m - k]
            gap = rows - cols
            inside = gap <= self.bandwidth
            ab[k, : m - k] = np.where(inside, self.ab[np.minimum(gap, self.bandwidth), cols], 0.0)
        return BandedHessian(ab)

    def cholesky(self, shift: float = 0.0) -> BandedCholesky:
        """Cholesky factor of H + shift·I in O(N b²).

        Args:
            shift: Multiple of the identity to add before factorising.

        Raises:
            numpy.linalg.LinAlgError: H + shift·I is not (numerically) positive definite.
        """
        ab = self.ab.copy()
        if shift:
            ab[0] += shift
        # LAPACK directly: scipy.linalg.cholesky_banded's checks cost ~10 µs a call, and
        # the modified Newton method may factorise several shifts per iteration.
        cb, info = _dpbtrf(ab, lower=1, overwrite_ab=1)
        if info > 0:
            raise np.linalg.LinAlgError(f"leading minor {info} is not positive definite")
        if info < 0:
            raise SolverError(f"dpbtrf: illegal argument {-info}")
        return BandedCholesky(cb)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Solve H x = rhs (H must be positive definite), O(N b²)."""
        return self.cholesky().solve(rhs)

    def is_finite(self) -> bool:
        """True if every stored entry is finite."""
        return bool(np.isfinite(self.ab).all())
