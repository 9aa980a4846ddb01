"""Plain-numpy transcriptions that the tests compare compiled production paths against.

The library has one production path per kernel.  The numpy versions of those paths that
only tests used live here, next to the tests:

* :func:`assemble_numpy`: ∇J and the band of ∇²J by batched products and ``bincount``,
  against :meth:`lienewton.dynamics.objective.TrajectoryObjective.assemble`
  (:mod:`lienewton.dynamics.assembly`); :func:`use_numpy_assembly` swaps it into one
  objective, :func:`use_compiled_assembly` swaps it back;
* :func:`solve_loops`: the continuation and Newton solve of the loops, against
  :meth:`lienewton.dynamics.loops.LoopClosure.solve` (:mod:`lienewton.dynamics.loop_kernel`);
* :func:`accelerations`: q̈ = G ÿ + γ with γ = [0; −J_w⁻¹ J̇q̇] from the numpy J̇q̇, against
  the compiled γ = D²q[ẏ, ẏ] of :meth:`lienewton.dynamics.closed_chain.ClosedChainTorques.gamma`;
* :class:`ReferenceLoopDerivatives` and :class:`ReferenceClosedChain`: the loop map's
  derivatives and the closed-chain stage with every compiled loop kernel replaced by its
  numpy counterpart (:mod:`lienewton.dynamics.loop_reference`, :func:`solve_loops`, and
  γ = [0; −J_w⁻¹ J̇q̇] from the numpy J̇q̇).

The tree's oracle is :mod:`lienewton.dynamics.reference`, the paper-literal recursions.
"""

from __future__ import annotations

import functools

import numpy as np

from lienewton.dynamics.closed_chain import ClosedChainTorques
from lienewton.dynamics.loop_reference import implicit_taylor
from lienewton.dynamics.loop_taylor import LoopDerivatives
from lienewton.dynamics.loops import MAX_CONTINUATION_STEP, NEWTON_MAX_ITER, NEWTON_TOL
from lienewton.dynamics.objective import TrajectoryObjective
from lienewton.models.errors import LoopClosureError

# -- the objective's assembly ------------------------------------------------------------


def assemble_numpy(obj: TrajectoryObjective, du, lam, curv, Hc, dphi):
    """As :meth:`TrajectoryObjective.assemble`, by the plain sums.

    Local (k+1)d blocks, weighted: Juᵀ ℓ'' Ju + Zᵀ (Σ λ_k ∂²u_k) Z (eq. 9), scattered into
    the lower band with ``bincount``.
    """
    m, d = obj.spline.n_ctrl, obj.d
    Z, w = obj._Z, obj.quad.w
    Ju = du @ Z  # (Ns, nu, L)
    g = obj._gradient(Ju, lam, dphi)
    local = np.swapaxes(Ju, 1, 2) @ (curv[:, :, None] * Ju) * w[:, None, None]
    if Hc is not None:
        local += np.swapaxes(w[:, None, None] * Z, 1, 2) @ Hc @ Z
    alpha, beta = np.tril_indices(obj._L)
    local = local[:, alpha, beta]
    return g, np.bincount(obj._hidx.ravel(), local.ravel(), minlength=obj._L * m * d)


def use_numpy_assembly(obj: TrajectoryObjective) -> None:
    """Make ``obj.hess`` assemble by :func:`assemble_numpy`."""
    obj.assemble = functools.partial(assemble_numpy, obj)


def use_compiled_assembly(obj: TrajectoryObjective) -> None:
    """Undo :func:`use_numpy_assembly`: ``obj.hess`` runs the compiled assembly again."""
    obj.__dict__.pop("assemble", None)


# -- the loop solve ----------------------------------------------------------------------


def _newton(loop, y, w, t0):
    """Newton on h(y, w) = 0 for all samples at once, one more step after ‖h‖ < tol."""
    q = np.empty((y.shape[0], loop.model.n))
    q[:, loop.independent] = y
    q[:, loop.dependent] = w
    names = [loop.model.joint_names[i] for i in loop.dependent]
    extra = 1
    for _ in range(NEWTON_MAX_ITER):
        h = loop.residual(q)
        err = np.linalg.norm(h, axis=1)
        if np.all(err < NEWTON_TOL):
            if extra == 0:
                return q
            extra -= 1
        Jw = loop.jacobian(q)[:, :, loop.dependent]
        try:
            step = np.linalg.solve(Jw, -h[..., None])[..., 0]
        except np.linalg.LinAlgError:
            t = t0 + int(np.argmax([np.linalg.cond(a) for a in Jw]))
            raise LoopClosureError(
                f"loop closure: J_w singular at sample {t} (residual {err.max():.3g}); "
                f"dependent joints {names}"
            ) from None
        q[:, loop.dependent] += step
        if not np.all(np.isfinite(q)):
            break
    h = loop.residual(q)
    err = np.linalg.norm(h, axis=1)
    bad = int(np.argmax(np.where(np.isfinite(err), err, np.inf)))
    raise LoopClosureError(
        f"loop closure did not converge at sample {t0 + bad} (residual {err[bad]:.3g} "
        f"after {NEWTON_MAX_ITER} Newton steps); dependent joints {names}"
    )


def solve_loops(loop, y, w0=None, start=None, return_jacobian: bool = False):
    """As :meth:`LoopClosure.solve` (same arguments and continuation), in numpy."""
    y = np.asarray(y, dtype=float)
    T = y.shape[0]
    if start is None:
        y_first, first = loop.q_ref[loop.independent], loop.q_ref[loop.dependent]
    else:
        y_first, first = (np.asarray(a, dtype=float) for a in start)
    if w0 is None:
        out = np.empty((T, loop.model.n))
        w, y_prev = first[None], y_first
        for t in range(T):
            nsub = max(1, int(np.ceil(np.abs(y[t] - y_prev).max() / MAX_CONTINUATION_STEP)))
            for s in range(1, nsub + 1):
                ys = (y_prev + (y[t] - y_prev) * s / nsub)[None]
                if nsub > 1:  # predictor w + G_w Δy from the last point
                    qp = np.empty((1, loop.model.n))
                    qp[:, loop.independent] = ys - (y[t] - y_prev) / nsub
                    qp[:, loop.dependent] = w
                    J = loop.jacobian(qp)[0]
                    w = w + np.linalg.solve(
                        J[:, loop.dependent], -J[:, loop.independent] @ (y[t] - y_prev) / nsub
                    )
                qs = _newton(loop, ys, w, t0=t)
                w = qs[:, loop.dependent]
            out[t] = qs[0]
            y_prev = y[t]
    else:
        out = _newton(loop, y, np.asarray(w0, dtype=float), t0=0)
    return (out, loop.jacobian(out)) if return_jacobian else out


def accelerations(loop, q, qd, ydd, G=None) -> np.ndarray:
    """q̈ = G ÿ + γ, γ = [0; −J_w⁻¹ J̇q̇], (T, n), at closed poses q with velocities qd."""
    if G is None:
        G = loop.velocities(q, qd[:, loop.independent])[1]
    Jw = loop.jacobian(q)[:, :, loop.dependent]
    gamma = np.zeros_like(qd)
    gamma[:, loop.dependent] = -np.linalg.solve(Jw, loop.bias(q, qd)[..., None])[..., 0]
    return np.einsum("tnd,td->tn", G, ydd) + gamma


# -- the loop map's derivatives and the closed-chain stage --------------------------------


class ReferenceLoopDerivatives(LoopDerivatives):
    """:class:`LoopDerivatives` on the numpy Taylor coefficients
    (:func:`lienewton.dynamics.loop_reference.implicit_taylor`)."""

    def taylor(self, q, G, Jw_inv, dirs, order: int) -> np.ndarray:
        return implicit_taylor(self.loop, q, G, Jw_inv, dirs, order)


class ReferenceClosedChain(ClosedChainTorques):
    """:class:`ClosedChainTorques` with no compiled loop kernel: the numpy loop solve,
    the numpy Taylor coefficients and γ = [0; −J_w⁻¹ J̇q̇] from the numpy J̇q̇ (the tree's
    inverse dynamics stays compiled; it has its own oracle)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.derivs = ReferenceLoopDerivatives(self.loop)

    def solve_loops(self, y):
        return solve_loops(self.loop, y, start=self.start, return_jacobian=True)

    def gamma(self, q, qd, yd, G, Jw_inv) -> np.ndarray:
        gamma = np.zeros_like(qd)
        gamma[:, self.loop.dependent] = -np.einsum("trs,ts->tr", Jw_inv, self.loop.bias(q, qd))
        return gamma  # the γ of accelerations(), with J_w⁻¹ already known
