"""The equality-constrained quadratic program of an active set: the KKT system

    [ H_FF   A_AFᵀ ] [ d_F ]     [ g_F ]
    [ A_AF   0     ] [ λ_A ]  = −[ r_A ]

on the free variables F, solved dense (LAPACK) up to :data:`DENSE_SIZE` unknowns and by
SuperLU beyond (:func:`kkt_step`), on a maximal independent subset of the active rows
(:func:`independent_rows`), and :func:`hold_active`, a small primal active-set method
from a guessed active set (an interior point's), which ends at the vertex exactly.

Used by the augmented Lagrangian's acceleration (:mod:`lienewton.solvers.kkt_newton`) and
by the SQP step's QP (:mod:`lienewton.solvers.qp`).
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg

from lienewton.solvers.banded import BandedHessian
from lienewton.solvers.constraints import rmatvec
from lienewton.solvers.objective import Hessian

Matrix = scipy.sparse.csr_array | np.ndarray  # the rows' Jacobian, sparse or (small) dense

# Systems up to this size are solved dense (LAPACK), larger ones by scipy's SuperLU.
DENSE_SIZE = 300
# Relative pivot below which an active row counts as dependent (independent_rows).
RANK_RTOL = 1e-9
# Below this many entries hold_active works on A as a dense array: scipy.sparse's row
# selection and constructors were most of its time on the two-link (120 rows, 10 unknowns).
DENSE_ENTRIES = 40_000
# hold_active's changes of the active set (sides leave or enter at each); beyond, or on a
# set seen before, it gives up (measured on the two-link after outer 1: a cycle of 20).
ACTIVE_SET_ITER = 8


def sparse_hessian(H: Hessian) -> scipy.sparse.csc_array:
    if isinstance(H, BandedHessian):
        n, b = H.n, H.bandwidth
        lower = scipy.sparse.dia_array((H.ab, -np.arange(b + 1)), shape=(n, n))
        strict = scipy.sparse.dia_array((H.ab[1:], -np.arange(1, b + 1)), shape=(n, n))
        return scipy.sparse.csc_array(lower + strict.T)
    return scipy.sparse.csc_array(np.asarray(H))


def dense_kkt(H: Hessian, JAF: Matrix, idx: np.ndarray) -> np.ndarray:
    """[H_FF J_AFᵀ; J_AF 0] dense, shape (n_F + a, n_F + a), F = ``idx``."""
    nf, a = idx.size, JAF.shape[0]
    Hd = H.to_dense() if isinstance(H, BandedHessian) else np.asarray(H)
    K = np.zeros((nf + a, nf + a))
    K[:nf, :nf] = Hd[np.ix_(idx, idx)]
    Jd = JAF.toarray() if scipy.sparse.issparse(JAF) else np.asarray(JAF)
    K[nf:, :nf] = Jd
    K[:nf, nf:] = Jd.T
    return K


def kkt_step(H: Hessian, g: np.ndarray, JA: Matrix, rA: np.ndarray,
             free: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:  # fmt: skip
    """(dx (N,), λ_A (a,)) of the module docstring's system (r_A = ``rA``), dx = 0 off
    ``free``; None if the system is singular or its solution not finite."""
    n, a = g.size, rA.size
    idx = np.flatnonzero(free)
    nf = idx.size
    rhs = -np.concatenate([g[idx], rA])
    JAF = JA[:, idx]
    if not scipy.sparse.issparse(JAF) and nf + a > DENSE_SIZE:
        JAF = scipy.sparse.csr_array(JAF)
    try:
        if nf + a <= DENSE_SIZE:
            K = dense_kkt(H, JAF, idx)
            with warnings.catch_warnings():
                # an ill-conditioned system is a singular one here: the step fails
                warnings.simplefilter("error", scipy.linalg.LinAlgWarning)
                sol = scipy.linalg.solve(K, rhs, assume_a="sym", check_finite=False)
        else:
            HF = sparse_hessian(H)[idx][:, idx]
            K = scipy.sparse.bmat([[HF, JAF.T], [JAF, None]], format="csc")
            sol = scipy.sparse.linalg.splu(K).solve(rhs)
    except (np.linalg.LinAlgError, scipy.linalg.LinAlgWarning, RuntimeError, ValueError):
        return None
    if not np.isfinite(sol).all():
        return None
    dx = np.zeros(n)
    dx[idx] = sol[:nf]
    return dx, sol[nf:]


def independent_rows(Jc: Matrix, rows: np.ndarray, free: np.ndarray
                     ) -> np.ndarray:  # fmt: skip
    """The rows of a maximal linearly independent subset of ``rows`` of Jc on the free
    columns (QR with column pivoting of the row-normalised J_AFᵀ, rank at
    :data:`RANK_RTOL` of the largest pivot), in ascending order.

    A limit held at consecutive nodes can have more active rows than the spline has
    directions there (the cart-pole's force limit at 10 nodes per span against 2 control
    points per joint); the KKT matrix of all of them is singular, while that of an
    independent subset is not, and at a solution the others hold with it to first order
    (the final test checks every row)."""
    if rows.size == 0:
        return rows
    J = Jc[rows][:, np.flatnonzero(free)]
    J = J.toarray() if scipy.sparse.issparse(J) else np.asarray(J)
    norms = np.linalg.norm(J, axis=1)
    keep = norms > 0
    rows, J = rows[keep], J[keep] / norms[keep, None]
    if rows.size == 0:
        return rows
    _, R, piv = scipy.linalg.qr(J.T, mode="economic", pivoting=True, check_finite=False)
    diag = np.abs(np.diag(R))
    rank = int(np.sum(diag > RANK_RTOL * diag[0]))
    return np.sort(rows[piv[:rank]])


def hold_active(H: Hessian, g: np.ndarray, A: Matrix, lo: np.ndarray,
                hi: np.ndarray, d_lo: np.ndarray, d_hi: np.ndarray, d0: np.ndarray,
                row_active: np.ndarray, box_active: np.ndarray, tol: float
                ) -> tuple[np.ndarray, ...] | None:  # fmt: skip
    """The QP min ½dᵀHd + gᵀd s.t. lo ≤ A d ≤ hi, d_lo ≤ d ≤ d_hi solved exactly on a
    guessed active set: (d, row multipliers (m,), box multipliers (N,), row_active,
    box_active), or None.

    ``row_active``/``box_active`` (+1 upper side, −1 lower, 0 none; equalities always
    held) start from the guess; then, as a primal active-set method would, a side whose
    multiplier has the wrong sign leaves, and else every side the solution breaks (by more
    than ``tol``) enters, at most :data:`ACTIVE_SET_ITER` times and never back to a set
    already tried. Multipliers: positive on an active upper side, the augmented
    Lagrangian's convention. None if a system is
    singular or the set does not settle.
    """
    eq = lo == hi
    if A.shape[0] * A.shape[1] <= DENSE_ENTRIES:
        A = A.toarray()
        H = H.to_dense() if isinstance(H, BandedHessian) else np.asarray(H)
    ra, ba = row_active.copy(), box_active.copy()
    seen: set[bytes] = set()
    for _ in range(ACTIVE_SET_ITER + 1):
        key = ra.tobytes() + ba.tobytes()
        if key in seen:  # cycling between sets (degenerate rows): the interior point's job
            return None
        seen.add(key)
        fixed = ba != 0
        d_base = np.where(ba > 0, d_hi, np.where(ba < 0, d_lo, d0))
        target = np.where(ra < 0, lo, hi)
        rows = independent_rows(A, np.flatnonzero(eq | (ra != 0)), ~fixed)
        Hv = H @ d_base  # BandedHessian or ndarray
        solved = kkt_step(H, Hv + g, A[rows], A[rows] @ d_base - target[rows], ~fixed)
        if solved is None:
            return None
        step, lam_A = solved
        d = d_base + step
        lam = np.zeros(A.shape[0])
        lam[rows] = lam_A
        Hd = H @ d
        Atl = A.T @ lam if isinstance(A, np.ndarray) else rmatvec(A, lam)
        w = np.where(fixed, -(Hd + g + Atl), 0.0)
        bad_rows = ~eq & (((ra > 0) & (lam < 0)) | ((ra < 0) & (lam > 0)))
        bad_box = ((ba > 0) & (w < 0)) | ((ba < 0) & (w > 0))
        if bad_rows.any() or bad_box.any():
            ra[bad_rows], ba[bad_box] = 0, 0
            continue
        Ad = A @ d
        with np.errstate(invalid="ignore"):  # inf − inf of a missing side: NaN, not over
            over = np.concatenate([Ad - hi, lo - Ad, d - d_hi, d_lo - d])
        over[np.isnan(over)] = -np.inf
        held = np.concatenate([eq | (ra != 0), eq | (ra != 0), ba != 0, ba != 0])
        if (over[held] > tol).any():  # a held side dependent on the others and broken
            return None
        over[held] = -np.inf
        broken = over > tol
        if broken.any():  # every broken side enters at once: one solve, not one each
            m, n = A.shape
            b_up, b_lo, x_up, x_lo = broken[:m], broken[m : 2 * m], broken[2 * m : 2 * m + n], \
                broken[2 * m + n :]  # fmt: skip
            ra[b_up], ra[b_lo & ~b_up] = 1, -1
            ba[x_up], ba[x_lo & ~x_up] = 1, -1
            continue
        return d, lam, w, ra, ba
    return None
