"""What an external optimiser calls: our objective through a Tracker, cached per point, and
our Hessian in the formats scipy and IPOPT take.

External optimisers ask for f, ∇f and ∇²f at the same point in separate calls (IPOPT:
``objective``, ``gradient``, ``hessian``; scipy: ``fun``, ``jac``, ``hess``/``hessp``),
and ask again at points they evaluated before (scipy's callback hands back the iterate,
trust-krylov calls ``hessp`` many times per iterate). :class:`PointCache` answers each
from the last evaluation at exactly that x (bit for bit) when it holds what is asked
for, and otherwise evaluates through the :class:`~lienewton.solvers.tracker.Tracker`, so
nfev/ngev/nhev count the objective's real calls and the budget is checked before each.
A ``hess`` evaluation also gives f and ∇f, a ``grad`` evaluation f: a later ``fun`` or
``grad`` at that point is answered from it.

Hessian formats (our Hessian is a :class:`~lienewton.solvers.banded.BandedHessian` of
half-bandwidth b, or a dense (N, N) array): :func:`lower_structure` and
:func:`lower_values` are its lower triangle as coordinate lists (IPOPT's
``hessianstructure``/``hessian``), :func:`to_sparse` a CSR matrix (trust-constr),
:func:`to_dense` the full matrix (trust-exact), and ``H @ v`` the product (``hessp``).
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict

import numpy as np
import scipy.sparse

from lienewton.solvers import BandedHessian, SolverError, Tracker
from lienewton.solvers.objective import Hessian

CACHE_POINTS = 4  # points remembered; an optimiser revisits at most its last few


@dataclasses.dataclass
class _Point:
    f: float
    g: np.ndarray | None = None
    H: Hessian | None = None


class PointCache:
    """The objective through ``tracker``, each value remembered for the last few points.

    Args:
        tracker: The run's Tracker (counts and budget).
        gauss_newton: Ask ``hess`` for the Gauss–Newton approximation.
    """

    def __init__(self, tracker: Tracker, gauss_newton: bool = False) -> None:
        self.tracker = tracker
        self.gauss_newton = gauss_newton
        self._points: OrderedDict[bytes, _Point] = OrderedDict()

    def _get(self, x: np.ndarray) -> tuple[bytes, _Point | None]:
        key = np.ascontiguousarray(x, dtype=float).tobytes()
        point = self._points.get(key)
        if point is not None:
            self._points.move_to_end(key)
        return key, point

    def _put(self, key: bytes, point: _Point) -> _Point:
        self._points[key] = point
        self._points.move_to_end(key)
        while len(self._points) > CACHE_POINTS:
            self._points.popitem(last=False)
        return point

    def fun(self, x: np.ndarray) -> float:
        """f(x)."""
        key, point = self._get(x)
        if point is None:
            point = self._put(key, _Point(self.tracker.fun(np.array(x, dtype=float))))
        return point.f

    def grad(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """(f, ∇f) at x."""
        key, point = self._get(x)
        if point is None or point.g is None:
            f, g = self.tracker.grad(np.array(x, dtype=float))
            point = self._put(key, _Point(f, g, None if point is None else point.H))
        return point.f, point.g

    def knows(self, x: np.ndarray, what: str = "f") -> bool:
        """True if the cache holds ``what`` ("f", "g" or "H") at exactly x."""
        point = self._points.get(np.ascontiguousarray(x, dtype=float).tobytes())
        return point is not None and (what == "f" or getattr(point, what) is not None)

    def put(self, x: np.ndarray, f: float, g: np.ndarray | None = None) -> None:
        """Remember f (and ∇f) at x, evaluated elsewhere (an objective's fused pass)."""
        key, point = self._get(x)
        H = None if point is None else point.H
        if g is None and point is not None:
            g = point.g
        self._put(key, _Point(float(f), g, H))

    def hess(self, x: np.ndarray) -> tuple[float, np.ndarray, Hessian]:
        """(f, ∇f, ∇²f) at x."""
        key, point = self._get(x)
        if point is None or point.H is None:
            f, g, H = self.tracker.hess(np.array(x, dtype=float), self.gauss_newton)
            point = self._put(key, _Point(f, g, H))
        assert point.g is not None and point.H is not None
        return point.f, point.g, point.H


def lower_structure(n: int, bandwidth: int | None) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the lower triangle of an (N, N) matrix of half-bandwidth b (the full
    lower triangle for None), in the order of :func:`lower_values`: diagonal first, then
    each subdiagonal k = 1..b (entry (j + k, j), j = 0..N − k − 1)."""
    b = n - 1 if bandwidth is None else max(0, min(int(bandwidth), n - 1))
    rows = np.concatenate([np.arange(k, n) for k in range(b + 1)])
    cols = np.concatenate([np.arange(0, n - k) for k in range(b + 1)])
    return rows, cols


def lower_values(H: Hessian, n: int, bandwidth: int | None) -> np.ndarray:
    """The entries of :func:`lower_structure` of H, shape (nnz,).

    Raises:
        SolverError: a BandedHessian wider than ``bandwidth`` (the structure is fixed when
            the run starts), or of the wrong size.
    """
    b = n - 1 if bandwidth is None else max(0, min(int(bandwidth), n - 1))
    if isinstance(H, BandedHessian):
        if H.n != n:
            raise SolverError(f"Hessian of size {H.n}, expected {n}")
        if H.bandwidth > b:
            raise SolverError(
                f"Hessian of half-bandwidth {H.bandwidth} from an objective declaring {b}"
            )
        ab = np.zeros((b + 1, n))
        ab[: H.bandwidth + 1] = H.ab
        return np.concatenate([ab[k, : n - k] for k in range(b + 1)])
    D = np.asarray(H, dtype=float)
    if D.shape != (n, n):
        raise SolverError(f"Hessian of shape {D.shape}, expected ({n}, {n})")
    return np.concatenate([np.diagonal(D, -k) for k in range(b + 1)])


def to_dense(H: Hessian) -> np.ndarray:
    """The full symmetric (N, N) matrix."""
    return H.to_dense() if isinstance(H, BandedHessian) else np.asarray(H, dtype=float)


def to_sparse(H: Hessian) -> scipy.sparse.csr_array:
    """H as a symmetric CSR matrix (both triangles), O(N b) entries for a BandedHessian."""
    if not isinstance(H, BandedHessian):
        return scipy.sparse.csr_array(np.asarray(H, dtype=float))
    n, b = H.n, H.bandwidth
    diags = [H.ab[0]]
    offsets = [0]
    for k in range(1, b + 1):
        band = H.ab[k, : n - k]
        diags += [band, band]
        offsets += [-k, k]
    return scipy.sparse.csr_array(scipy.sparse.diags_array(diags, offsets=offsets, shape=(n, n)))

