"""Fast path: inverse dynamics, first derivatives and the second-order contraction.

The Python side of the compiled kernels :mod:`lienewton.dynamics.fast_kernel` (the
space-frame recursion and its derivatives, documented there): the model packed in the
kernels' layout, every input normalised so each kernel has one specialisation, the
choice between the serial and the multithreaded batch, and the outputs split by
derivative.  Same quantities as :mod:`lienewton.dynamics.reference`, the plain-numpy
oracle it is tested against.

:func:`run_kernel` calls the kernel of the level asked for (τ; τ and ∂τ/∂x; τ, ∂τ/∂x and
the λ-contraction), so a caller that never asks for second derivatives never compiles
them; :func:`warm_signatures` lists them all for the warm-up.

Shapes: inputs (T, n); outputs as documented on each function.
"""

from __future__ import annotations

import weakref

import numba as nb
import numpy as np

from lienewton.dynamics import fast_kernel as fk
from lienewton.dynamics.compiled import resolve_threads
from lienewton.models.model import Model
from lienewton.solvers.jit import as_f64, as_i64

# Below this many samples per thread, starting threads costs more than it saves.
MIN_SAMPLES_PER_THREAD = 128


# Every array reaches the kernels C-contiguous, writable and of one dtype, so each kernel
# has exactly one specialisation: :func:`lienewton.dynamics.warmup.warm_up` compiles it
# before any timer starts and no call compiles another (a strided or read-only input used
# to add one each, about a minute apiece).


_f, _i = as_f64, as_i64


def _pack_model(parent, screw, home_R, home_p, mass, mcb, Io, gravity, passive) -> tuple:
    """The kernels' model tuple ``mdl`` (see :func:`lienewton.dynamics.fast_kernel._forward`),
    every array normalised."""
    return (_i(parent), _f(screw), _f(home_R), _f(home_p), _f(mass), _f(mcb), _f(Io),
            _f(gravity), _f(passive))  # fmt: skip


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _model_arrays(model: Model) -> tuple:
    """Model data in the kernels' layout (cached per model)."""
    arrays = _CACHE.get(model)
    if arrays is None:
        J = model.inertia
        X = J[:, :3, 3:]  # m [c]
        mcb = np.stack([X[:, 2, 1], X[:, 0, 2], X[:, 1, 0]], axis=1)
        arrays = _pack_model(
            model.parent, model.screw, model.home[:, :3, :3], model.home[:, :3, 3],
            J[:, 3, 3], mcb, J[:, :3, :3], model.gravity,
            np.stack([model.armature, model.damping, model.stiffness, model.springref]),
        )  # fmt: skip
        _CACHE[model] = arrays
    return arrays


def _rows(a, T: int, n: int) -> np.ndarray:
    """(T, n) float copy or broadcast of a per-sample or constant (n,) array; zeros for None."""
    if a is None:
        return np.zeros((T, n))
    a = np.asarray(a, dtype=float)
    return _f(np.broadcast_to(a, (T, n)))


def _chunks(T: int, threads: int | None) -> int:
    """How many sample blocks to run in parallel: 1 (the serial kernel) unless more than
    one thread is asked for and there are enough samples to share."""
    nthreads = resolve_threads(threads)
    nchunks = T // MIN_SAMPLES_PER_THREAD
    if nthreads <= 1 or nchunks <= 1:
        return 1
    return min(nchunks, nthreads, nb.config.NUMBA_NUM_THREADS)


def run_kernel(model: Model, q, qd, qdd, lam, want: int, threads: int | None, tau_ext=None,
               lam_mode: int = 0):  # fmt: skip
    """The tree kernels on (T, n) states: (τ (T, n), ∂τ/∂x (T, n, 3n), H (T, 3n, 3n)).

    Args:
        model: the tree.
        q, qd, qdd: (T, n) joint positions, velocities, accelerations.
        lam: (T, n) or (n,) weights λ of the contraction (``want`` 2), else ignored.
        want: 0 τ only, 1 also ∂τ/∂x = [∂τ/∂q, ∂τ/∂q̇, ∂τ/∂q̈], 2 also
            H = Σ_k λ_k ∂²τ_k/∂x²; the arrays not asked for are (T, 1, 1) zeros.
        threads: as for :func:`lienewton.dynamics.compiled.resolve_threads`.
        tau_ext: optional (T, n) or (n,) external joint torques, subtracted from τ.
        lam_mode: 1 for λ_k = 2 lam_k τ_k (the weights of Σ_k lam_k τ_k²).
    """
    q, qd, qdd = _f(q), _f(qd), _f(qdd)
    T, n = q.shape
    tau = np.empty((T, n))
    dtau = np.empty((T, n, 3 * n)) if want >= 1 else np.zeros((T, 1, 1))
    H = np.empty((T, 3 * n, 3 * n)) if want >= 2 else np.zeros((T, 1, 1))
    text = _rows(tau_ext, T, n)
    mdl = _model_arrays(model)
    nchunks = _chunks(T, threads)
    extra = () if nchunks <= 1 else (nchunks,)
    if want <= 0:
        (fk.tau_serial if nchunks <= 1 else fk.tau_parallel)(q, qd, qdd, text, mdl, tau, *extra)
    elif want == 1:
        (fk.first_serial if nchunks <= 1 else fk.first_parallel)(q, qd, qdd, text, mdl, tau,
                                                                  dtau, *extra)  # fmt: skip
    else:
        lam = _rows(lam, T, n)
        (fk.second_serial if nchunks <= 1 else fk.second_parallel)(
            q, qd, qdd, text, lam, int(lam_mode), mdl, tau, dtau, H, *extra
        )
    return tau, dtau, H


def warm_signatures(parallel: bool, levels=(0, 1, 2)) -> list[tuple]:
    """(kernel, argument types) of the calls :func:`run_kernel` makes for ``want`` in
    ``levels`` (0 τ, 1 first derivatives, 2 the contraction); with ``parallel`` the
    multithreaded kernels too.  Types of tiny stand-ins built by the same normalisers."""
    n, T = 1, 1
    z = np.zeros
    mdl = _pack_model(z(n, np.int64), z((n, 6)), z((n, 3, 3)), z((n, 3)), z(n), z((n, 3)),
                      z((n, 3, 3)), z(3), z((4, n)))  # fmt: skip
    x = (z((T, n)), z((T, n)), z((T, n)), z((T, n)))  # q, q̇, q̈, τ_ext
    calls = [
        (fk.tau_serial, fk.tau_parallel, (*x, mdl, z((T, n)))),
        (fk.first_serial, fk.first_parallel, (*x, mdl, z((T, n)), z((T, n, 3 * n)))),
        (fk.second_serial, fk.second_parallel,
         (*x, z((T, n)), 0, mdl, z((T, n)), z((T, n, 3 * n)), z((T, 3 * n, 3 * n)))),
    ]  # fmt: skip
    calls = [calls[level] for level in levels]
    types = lambda args: tuple(nb.typeof(a) for a in args)  # noqa: E731
    out = [(serial, types(args)) for serial, _, args in calls]
    if parallel:
        out += [(par, types((*args, 1))) for _, par, args in calls]
    return out


def inverse_dynamics(model: Model, q, qd, qdd, tau_ext=None, threads=None) -> np.ndarray:
    """τ (T, n) from (T, n) arrays; see :func:`lienewton.dynamics.inverse_dynamics`."""
    return run_kernel(model, q, qd, qdd, None, 0, threads, tau_ext)[0]


def inverse_dynamics_derivatives(model: Model, q, qd, qdd, tau_ext=None, threads=None):
    """τ and (T, n, n) ∂τ/∂q, ∂τ/∂q̇, ∂τ/∂q̈."""
    n = model.n
    tau, dtau, _ = run_kernel(model, q, qd, qdd, None, 1, threads, tau_ext)
    return tau, dtau[:, :, :n], dtau[:, :, n : 2 * n], dtau[:, :, 2 * n :]


def second_order(model: Model, q, qd, qdd, lam, tau_ext=None, threads=None):
    """τ (T, n), ∂τ/∂x (T, n, 3n) and Σ_k λ_k ∂²τ_k/∂x² (T, 3n, 3n) in one pass."""
    return run_kernel(model, q, qd, qdd, lam, 2, threads, tau_ext)


def second_order_weighted(model: Model, q, qd, qdd, weights, tau_ext=None, threads=None):
    """As :func:`second_order` with λ = 2 W τ, the weights of Σ_k w_k τ_k².

    One pass instead of an inverse-dynamics pass for τ and then one for the
    contraction.  ``weights`` is (n,) or (T, n).
    """
    return run_kernel(model, q, qd, qdd, weights, 2, threads, tau_ext, lam_mode=1)


def inverse_dynamics_hessian(model: Model, q, qd, qdd, threads=None) -> np.ndarray:
    """Full tensor (T, n, 3n, 3n), as n contractions with unit weights."""
    T, n = q.shape
    rep = lambda a: np.repeat(a, n, axis=0)  # noqa: E731
    lam = np.tile(np.eye(n), (T, 1))
    H = run_kernel(model, rep(q), rep(qd), rep(qdd), lam, 2, threads)[2]
    return H.reshape(T, n, 3 * n, 3 * n)
