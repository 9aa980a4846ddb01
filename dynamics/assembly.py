"""Compiled assembly of ∇J and the banded ∇²J from the per-sample stage derivatives (eq. 9).

The one production path of :meth:`lienewton.dynamics.objective.TrajectoryObjective.assemble`.
The plain numpy sums it is tested against (tests/oracles.py) form each sample's
(k+1)d × (k+1)d block with batched products and scatter it with ``bincount``; this
kernel does the same in one pass over the samples, using the structure of the
spline map instead of its dense matrix: z = (y, ẏ, ÿ) at sample s is
z[a·d + j] = Σ_l b[s, a, l] p[first_s + l, j], so with ∂u/∂z = D,

    ∂u_k/∂p_{l,j} = Σ_a D[k, a·d + j] b[s, a, l],
    (Zᵀ H Z)[(l, j), (l', j')] = Σ_{a, a'} b[s, a, l] H[a·d + j, a'·d + j'] b[s, a', l'].

For the two-link (60 samples, 2 joints) the numpy assembly was 59.5 µs of a 208 µs
Hessian and this kernel 37.7 µs in a first dense version (measured); the structured one
here is tested equal to the plain sums in tests/test_objective.py.

Shapes: du (Ns, nu, 3d); b (Ns, 3, k+1); w, lam, curv (Ns,) / (Ns, nu); Hc (Ns, 3d, 3d).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from lienewton.solvers.jit import as_f64, as_i64, helper, kernel

# Plain ``@kernel`` helpers, not ``inline="always"``: numba's IR inlining only slowed
# compilation (see dynamics/fast_kernel.py).


@helper
def _times_b(X, b, d, out):
    """out = X Z_s for one sample: out[r, l·d + j] = Σ_a X[r, a·d + j] b[a, l]."""
    nl = b.shape[1]
    for r in range(X.shape[0]):
        for l in range(nl):
            for j in range(d):
                acc = 0.0
                for a in range(3):
                    acc += X[r, a * d + j] * b[a, l]
                out[r, l * d + j] = acc


@kernel
def assemble(du, b, w, lam, curv, Hc, use_hc, d, gidx, hidx, g, ab):
    """Add every sample's weighted gradient into g (m·d,) and its lower-band Hessian block
    into ab (flat (L·m·d,) band storage), at the scatter indices of the objective.

    ``use_hc`` False leaves out Σλ∂²u (the Gauss–Newton matrix).
    """
    Ns, nu, K = du.shape
    nl = b.shape[2]
    L = nl * d
    Ju = np.zeros((nu, L))
    HZ = np.zeros((K, L))
    for s in range(Ns):
        ws = w[s]
        _times_b(du[s], b[s], d, Ju)  # Ju = ∂u/∂p: du Z
        for c in range(L):
            acc = 0.0
            for k in range(nu):
                acc += lam[s, k] * Ju[k, c]
            g[gidx[s, c]] += ws * acc
        if use_hc:
            _times_b(Hc[s], b[s], d, HZ)  # HZ = Hc Z
        c = 0
        for i in range(L):
            li, ji = i // d, i % d
            for jj in range(i + 1):
                acc = 0.0
                for k in range(nu):
                    acc += Ju[k, i] * curv[s, k] * Ju[k, jj]
                if use_hc:
                    for a in range(3):
                        acc += b[s, a, li] * HZ[a * d + ji, jj]
                ab[hidx[s, c]] += ws * acc
                c += 1


def assemble_banded(du, b, w, lam, curv, Hc, d: int, gidx, hidx, size_g: int, size_ab: int):
    """(g (size_g,), ab (size_ab,)): :func:`assemble` into fresh zero arrays.

    Every array is normalised (:func:`lienewton.solvers.jit.as_f64`), so :func:`assemble` has
    the one specialisation :func:`warm_signatures` lists.
    """
    g = np.zeros(size_g)
    ab = np.zeros(size_ab)
    use_hc = Hc is not None
    H = as_f64(Hc) if use_hc else np.zeros((1, 1, 1))
    assemble(as_f64(du), as_f64(b), as_f64(w), as_f64(lam), as_f64(curv), H, bool(use_hc),
             int(d), as_i64(gidx), as_i64(hidx), g, ab)  # fmt: skip
    return g, ab


def warm_signatures() -> list[tuple]:
    """(kernel, argument types) of the call :func:`assemble_banded` makes."""
    f = lambda *shape: as_f64(np.zeros(shape))  # noqa: E731
    i = lambda *shape: as_i64(np.zeros(shape, np.int64))  # noqa: E731
    args = (f(1, 1, 3), f(1, 3, 2), f(1), f(1, 1), f(1, 1), f(1, 3, 3), True, 1, i(1, 2),
            i(1, 3), f(2), f(3))  # fmt: skip
    return [(assemble, tuple(nb.typeof(a) for a in args))]
