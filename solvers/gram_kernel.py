"""Compiled Jcᵀ diag(d) Jc in lower band storage, straight from a CSR Jacobian.

The one production path of :func:`lienewton.solvers.constraints.banded_gram`; the numpy
version it is tested against (:func:`~lienewton.solvers.constraints.banded_gram_reference`)
gathers each row into a dense window and sums every pair of a window with one
``bincount``, which costs O(m (b + 1)²) memory traffic whether or not a row fills its
window. This kernel loops over each row's stored entries only. Measured on the Panda
reach's step QP matrix (606 rows, 47 unknowns, b = 31), which the interior point forms at
every iteration: 0.53 ms a call against the numpy version's 1.78 ms (docs/solvers.md,
"Constrained problems"). It is made by :func:`lienewton.solvers.jit.kernel`, so it is
cached with the dynamics' kernels and compiled by the warm-up's ``assembly`` group.

Shapes: indptr (m + 1,), indices and data (nnz,), d (m,); ab (b + 1, N), added into.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from lienewton.solvers.jit import as_f64, as_i64, kernel


@kernel
def gram_band(indptr, indices, data, d, b, ab):
    """ab[k, j] += Σ_i d_i Jc[i, j + k] Jc[i, j] for 0 ≤ k ≤ b, over the rows with d_i ≠ 0;
    returns the first such row with two entries more than b columns apart, or −1 (their
    products are left out: the caller's rows must lie within b + 1 columns)."""
    outside = -1
    for i in range(d.size):
        di = d[i]
        if di == 0.0:
            continue
        # each unordered pair of the row's entries once (q ≤ p), indices in any order:
        # two entries of one column (a duplicate) stand for both orders, so count twice
        for p in range(indptr[i], indptr[i + 1]):
            cp = indices[p]
            vp = di * data[p]
            ab[0, cp] += vp * data[p]
            for q in range(indptr[i], p):
                cq = indices[q]
                k = cp - cq
                lo = cq
                if k < 0:
                    k, lo = -k, cp
                if k > b:
                    if outside < 0:
                        outside = i
                    continue
                ab[k, lo] += (2.0 if k == 0 else 1.0) * vp * data[q]
    return outside


def warm_signatures() -> list[tuple]:
    """(kernel, argument types) of the call :func:`lienewton.solvers.constraints.banded_gram`
    makes (:mod:`lienewton.dynamics.warmup`'s ``assembly`` group)."""
    f = lambda *shape: as_f64(np.zeros(shape))  # noqa: E731
    i = lambda *shape: as_i64(np.zeros(shape, np.int64))  # noqa: E731
    args = (i(2), i(1), f(1), f(1), 0, f(1, 1))
    return [(gram_band, tuple(nb.typeof(a) for a in args))]
