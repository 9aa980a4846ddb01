"""Fast path: inverse dynamics, first derivatives and the second-order contraction.

The Python side of the compiled kernel :mod:`lienewton.dynamics.fast_kernel` (the
space-frame recursion and its derivatives, documented there): the model packed in the
kernel's layout, every input normalised so each kernel has one specialisation, the
choice between the serial and the multithreaded batch, and the outputs split by
derivative.  Same quantities as :mod:`lienewton.dynamics.reference`, the plain-numpy
oracle it is tested against.

Shapes: inputs (T, n); outputs as documented on each function.
"""

from __future__ import annotations

import weakref

import numba as nb
import numpy as np

from lienewton.dynamics.compiled import as_bool, as_f64, as_i64, resolve_threads
from lienewton.dynamics.fast_kernel import _batch_parallel, _batch_serial
from lienewton.models.model import Model

# Below this many samples per thread, starting threads costs more than it saves.
MIN_SAMPLES_PER_THREAD = 128


# Every array reaches the kernels C-contiguous, writable and of one dtype, so each kernel
# has exactly one specialisation: :func:`lienewton.dynamics.warmup.warm_up` compiles it
# before any timer starts and no call compiles another (a strided or read-only input used
# to add one each, up to 8 of ``_batch_serial``, about a minute apiece).


_f, _i, _b = as_f64, as_i64, as_bool


def _pack_model(parent, screw, home_R, home_p, mass, mcb, Io, gravity, passive, insub) -> tuple:
    """The kernel's model tuple ``mdl`` (see :func:`lienewton.dynamics.fast_kernel._sample`),
    every array normalised."""
    return (_i(parent), _f(screw), _f(home_R), _f(home_p), _f(mass), _f(mcb), _f(Io),
            _f(gravity), _f(passive), _b(insub))  # fmt: skip


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _model_arrays(model: Model) -> tuple:
    """Model data in the kernel's layout (cached per model)."""
    arrays = _CACHE.get(model)
    if arrays is None:
        J = model.inertia
        X = J[:, :3, 3:]  # m [c]
        mcb = np.stack([X[:, 2, 1], X[:, 0, 2], X[:, 1, 0]], axis=1)
        arrays = _pack_model(
            model.parent, model.screw, model.home[:, :3, :3], model.home[:, :3, 3],
            J[:, 3, 3], mcb, J[:, :3, :3], model.gravity,
            np.stack([model.armature, model.damping, model.stiffness, model.springref]),
            model.subtree_mask(),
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


def _run(model: Model, q, qd, qdd, lam, want: int, threads: int | None, tau_ext=None,
         lam_mode: int = 0):  # fmt: skip
    q, qd, qdd = _f(q), _f(qd), _f(qdd)
    T, n = q.shape
    tau = np.empty((T, n))
    dtau = np.zeros((T, n, 3 * n)) if want >= 1 else np.zeros((T, 1, 1))
    H = np.empty((T, 3 * n, 3 * n)) if want >= 2 else np.zeros((T, 1, 1))
    text = _rows(tau_ext, T, n)
    lam = _rows(lam, T, n)
    nchunks = _chunks(T, threads)
    args = (q, qd, qdd, text, lam, int(lam_mode), int(want), _model_arrays(model), tau, dtau, H)
    if nchunks <= 1:
        _batch_serial(*args)
    else:
        _batch_parallel(*args, nchunks)
    return tau, dtau, H


def warm_signatures(parallel: bool) -> list[tuple]:
    """(kernel, argument types) of every call :func:`_run` makes; with ``parallel`` the
    multithreaded kernel too.  Types of tiny stand-ins built by the same normalisers."""
    n, T = 1, 1
    z = np.zeros
    mdl = _pack_model(z(n, np.int64), z((n, 6)), z((n, 3, 3)), z((n, 3)), z(n), z((n, 3)),
                      z((n, 3, 3)), z(3), z((4, n)), z((n, n), np.bool_))  # fmt: skip
    args = (z((T, n)), z((T, n)), z((T, n)), z((T, n)), z((T, n)), 0, 0, mdl, z((T, n)),
            z((T, n, 3 * n)), z((T, 3 * n, 3 * n)))  # fmt: skip
    out = [(_batch_serial, tuple(nb.typeof(a) for a in args))]
    if parallel:
        out.append((_batch_parallel, tuple(nb.typeof(a) for a in (*args, 1))))
    return out


def inverse_dynamics(model: Model, q, qd, qdd, tau_ext=None, threads=None) -> np.ndarray:
    """τ (T, n) from (T, n) arrays; see :func:`lienewton.dynamics.inverse_dynamics`."""
    return _run(model, q, qd, qdd, None, 0, threads, tau_ext)[0]


def inverse_dynamics_derivatives(model: Model, q, qd, qdd, tau_ext=None, threads=None):
    """τ and (T, n, n) ∂τ/∂q, ∂τ/∂q̇, ∂τ/∂q̈."""
    n = model.n
    tau, dtau, _ = _run(model, q, qd, qdd, None, 1, threads, tau_ext)
    return tau, dtau[:, :, :n], dtau[:, :, n : 2 * n], dtau[:, :, 2 * n :]


def second_order(model: Model, q, qd, qdd, lam, tau_ext=None, threads=None):
    """τ (T, n), ∂τ/∂x (T, n, 3n) and Σ_k λ_k ∂²τ_k/∂x² (T, 3n, 3n) in one pass."""
    return _run(model, q, qd, qdd, lam, 2, threads, tau_ext)


def second_order_weighted(model: Model, q, qd, qdd, weights, tau_ext=None, threads=None):
    """As :func:`second_order` with λ = 2 W τ, the weights of Σ_k w_k τ_k².

    One pass instead of an inverse-dynamics pass for τ and then one for the
    contraction.  ``weights`` is (n,) or (T, n).
    """
    return _run(model, q, qd, qdd, weights, 2, threads, tau_ext, lam_mode=1)


def inverse_dynamics_hessian(model: Model, q, qd, qdd, threads=None) -> np.ndarray:
    """Full tensor (T, n, 3n, 3n), as n contractions with unit weights."""
    T, n = q.shape
    rep = lambda a: np.repeat(a, n, axis=0)  # noqa: E731
    lam = np.tile(np.eye(n), (T, 1))
    H = _run(model, rep(q), rep(qd), rep(qdd), lam, 2, threads)[2]
    return H.reshape(T, n, 3 * n, 3 * n)
