"""The loop data of a LoopClosure in the compiled kernels' layout, and the calls into them.

:class:`CompiledLoops` packs a :class:`lienewton.dynamics.loops.LoopClosure` into the
plain arrays of :mod:`lienewton.dynamics.loop_kernel` once, normalised so that every
kernel has one specialisation, and runs the kernels: the loop-closing Newton solve and
the implicit Taylor coefficients, serial or on sample blocks in threads.  It reads the
loop's attributes and imports nothing of :mod:`lienewton.dynamics.loops`, which builds it
on first use (so the dependency goes one way: loops → loop_compiled → loop_kernel).

Shapes: y (T, d); q (T, n); Taylor coefficients (order + 1, T, D, n).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from lienewton.dynamics import loop_kernel
from lienewton.dynamics.compiled import resolve_threads
from lienewton.solvers.jit import as_f64, as_i64


class CompiledLoops:
    """The loop data of a :class:`~lienewton.dynamics.loops.LoopClosure` in the compiled
    kernels' layout, and the calls into them.

    Every array is C-contiguous and writable (:func:`lienewton.solvers.jit.as_f64`),
    so each kernel has the one specialisation :func:`loop_kernel.warm_signatures` lists.

    Args:
        loop: the loop closures (its model, equalities, row selection and joint split).
    """

    def __init__(self, loop):
        model = loop.model
        ne = len(loop.eqs)
        self.kinds = as_i64([0 if e.type == "connect" else 1 for e in loop.eqs])
        self.frames = as_i64(np.array(
            [[model.bodies[e.body1].frame, model.bodies[e.body2].frame] for e in loop.eqs],
            np.int64,
        ).reshape(ne, 2))  # fmt: skip
        self.offsets = as_f64(np.array(
            [[model.bodies[e.body1].offset, model.bodies[e.body2].offset] for e in loop.eqs]
        ).reshape(ne, 2, 4, 4))  # fmt: skip
        self.locals_ = as_f64(np.array(
            [
                [e.anchor1 if e.type == "connect" else e.relpose[:3, 3], e.anchor2]
                for e in loop.eqs
            ],
            dtype=float,
        ).reshape(ne, 2, 3))  # fmt: skip
        self.relrot = as_f64(np.array([e.relpose[:3, :3] for e in loop.eqs]).reshape(ne, 3, 3))
        self.masks = as_f64(np.array([[c1, c2] for c1, c2 in loop._moves]).reshape(ne, 2, model.n))
        self.nrow = int(sum(3 if k == 0 else 6 for k in self.kinds))
        self.model_arrays = (as_i64(model.parent), as_f64(model.screw), as_f64(model.home))
        self.rows = as_i64(loop.rows)
        self.indep = as_i64(loop.independent)
        self.dep = as_i64(loop.dependent)
        self.threads: int | None = None  # None: dynamics.compiled.default_threads()

    def newton(self, y, w0, sequential: bool, tol: float, max_iter: int, y_start=None,
               max_step: float = np.inf):  # fmt: skip
        """(q (T, n), err (T,), first failing sample or −1, J (T, r, n)); see
        :func:`lienewton.dynamics.loop_kernel._newton_samples`."""
        y = as_f64(y)
        T = y.shape[0]
        q = np.zeros((T, self.model_arrays[0].shape[0]))
        err = np.zeros(T)
        J = np.zeros((T, self.rows.size, q.shape[1]))
        w0 = as_f64(np.atleast_2d(w0))
        bad = loop_kernel._newton_samples(
            *self.model_arrays, self.kinds, self.frames, self.offsets, self.locals_,
            self.relrot, self.masks, self.nrow, self.rows, self.indep, self.dep, y, w0,
            bool(sequential), as_f64(y[0] if y_start is None else y_start),
            float(max_step), float(tol), int(max_iter), q, err, J,
        )  # fmt: skip
        return q, err, int(bad), J

    def taylor(self, q, G, Jw_inv, dirs, order: int) -> np.ndarray:
        """Implicit Taylor coefficients (order + 1, T, D, n), poses computed here too."""
        T, D, _ = dirs.shape
        n = q.shape[1]
        ne = self.kinds.size
        q = as_f64(q)
        S = np.empty((T, n, 6))
        P0 = np.empty((T, ne, 2, 3))
        R0 = np.empty((T, ne, 2, 3, 3))
        loop_kernel._zero_order(*self.model_arrays, self.frames, self.offsets, self.locals_, q,
                                S, P0, R0)  # fmt: skip
        out = np.zeros((order + 1, T, D, n))
        out[0] = q[:, None]
        out[1] = np.einsum("tnd,tkd->tkn", G, dirs)
        args = (self.model_arrays[0], S, as_f64(out[1]), as_f64(Jw_inv), self.dep, self.kinds,
                self.frames, P0, R0, self.relrot, self.rows, int(order), out)  # fmt: skip
        nthreads = resolve_threads(self.threads)
        nchunks = min(T, (T * D) // loop_kernel.MIN_PAIRS_PER_THREAD, nthreads)
        if nchunks > 1:  # only then ask numba, which starts its thread pool on first use
            nchunks = min(nchunks, nb.config.NUMBA_NUM_THREADS)
        if nchunks > 1:
            loop_kernel._taylor_chunks(*args, nchunks)
        else:
            loop_kernel._taylor(*args)
        return out
