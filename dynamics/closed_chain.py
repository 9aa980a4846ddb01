"""Stage for a closed chain: z = (y, ẏ, ÿ) of the independent joints ↦ actuated torques u.

The objective (:mod:`lienewton.dynamics.objective`) is a chain of per-sample maps,
P ↦ z ↦ u ↦ ℓ; for a closed chain the stage z ↦ u is itself a chain of three maps, per
sample:

    z ──(loops, implicit)──> x = (q, q̇, q̈), G ──(tree ID)──> τ_r ──(split)──> u

each with its value, first derivative and second-order contraction, composed below by
the chain rule:

* loops (section III-C): h(q) = 0 is solved for the dependent joints; q̇ = G ẏ and
  q̈ = G ÿ + D²q[ẏ, ẏ].  Their derivatives with respect to z need D²q, D³q and
  D⁴q[·, ·, ẏ, ẏ] of the implicit map q(y), from :mod:`lienewton.dynamics.loop_taylor`;
* tree ID: τ_r = ID(q, q̇, q̈) − τ_ext, the reduced system (eqs. 29–31), with its exact
  first and contracted second derivatives from :mod:`lienewton.dynamics.fast`;
* split (eqs. 61, 64–73): the weighted minimum-norm u with G_aᵀ u = Gᵀ τ_r
  (:class:`lienewton.dynamics.actuation.Split`); exactly actuated chains are its square case.

With weights λ on u, s = λᵀu has ∂s/∂τ_r = ν = G φ⁻¹ G_aᵀ Ŵ⁻¹ λ, so the tree kernel is
run once with weights ν, and (the generic second-order chain rule)

    ∇²_z s = X_zᵀ (Σ ν_k ∇²τ_r,k) X_z + Σ μ ∂²(x, G)/∂z² + d²s_split[(∂G, ∂τ_r)(z), ·],

with μ = ((∂τ_r/∂x)ᵀν, ∂s/∂G).  These replace the paper's eqs. 62–63 and 74–78 (whose
eq. 75 is wrong for more than one redundant actuator); central differences
decide, in tests/test_closed_chain_derivatives.py.

The split minimises only Σ w_k u_k² with the cost's weights; a soft torque-limit penalty
added to the cost is not minimised by it (the penalty still acts through the spline).
"""

from __future__ import annotations

import numpy as np

from lienewton.dynamics import fast
from lienewton.dynamics.actuation import Split
from lienewton.dynamics.loop_taylor import LoopDerivatives
from lienewton.dynamics.loops import LoopClosure
from lienewton.models.model import Model


class ClosedChainTorques:
    """Stage u(z) for a closed chain.

    The twin of the tree's :class:`lienewton.dynamics.objective.TreeTorques`.

    Args:
        model: the tree with its loop-closing equalities.
        loop: the loop closures with the independent joints (the spline's joints).
        actuated: (na,) joint indices of the actuated joints, in u's order; ⊇ independent;
            or an (na, n) constant moment matrix A of actuator forces u (joint torques
            Aᵀu: gears, fixed-tendon transmissions), passed to the split as G_a = A G.
        weights: (na,) Ŵ of the split (the cost's weights).
        tau_ext: (n,) constant external joint torques, or None.
        ranges: optional (joints, lo, hi) of dependent joints kept in [lo, hi] softly: each
            adds an output q_j − (lo + hi)/2 after the torques, which the cost penalises
            beyond (hi − lo)/2 (control-point bounds cannot reach dependent joints).
        start: optional ((d,), (n − d,)) closed (y, w) where every continuation starts
            (``lienewton.dynamics.build`` passes the start pose's); default the reference
            pose's.
    Attributes:
        n_in: d; n_out: na + number of softly ranged joints; n_torques: na.
    """

    def __init__(self, model: Model, loop: LoopClosure, actuated, weights, tau_ext=None,
                 threads: int | None = None, ranges=None, start=None):  # fmt: skip
        self.model, self.loop = model, loop
        actuated = np.asarray(actuated)
        # an index array stays integer (the split's index path); a moment matrix is float
        self.actuated = (actuated.astype(float) if actuated.ndim == 2
                         else actuated.astype(np.int64))  # fmt: skip
        self.weights = np.asarray(weights, dtype=float)
        self.tau_ext = None if tau_ext is None else np.asarray(tau_ext, dtype=float)
        self.threads = threads
        # soft ranges of dependent joints: extra outputs v = q_j − mid_j after u
        idx, lo, hi = ranges if ranges is not None else ([], [], [])
        self.ranged = np.asarray(idx, dtype=np.int64)
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        self.range_mid, self.range_half = (lo + hi) / 2, (hi - lo) / 2
        if np.isin(self.ranged, loop.independent).any():
            raise ValueError("soft ranges are for dependent joints; bound independent ones")
        self.n_torques = len(self.actuated)
        self.n_in, self.n_out = loop.independent.size, self.n_torques + self.ranged.size
        loop.compiled().threads = threads
        self.derivs = LoopDerivatives(loop)
        # (y, w) where every continuation starts: the start pose, or the reference pose
        if start is None:
            start = (loop.q_ref[loop.independent], loop.q_ref[loop.dependent])
        self.start = (np.array(start[0], dtype=float), np.array(start[1], dtype=float))
        self._states = None
        self._mode = None  # sign of det J_w at the start, computed once

    # -- loops ------------------------------------------------------------------------

    def close(self, y):
        """q (Ns, n) with the loops closed at every sample, in the reference assembly mode,
        and the loop Jacobian J (Ns, r, n) there.

        The assembly mode is the one reached by continuation in time
        (:meth:`LoopClosure.solve`: sub-steps of at most MAX_CONTINUATION_STEP, each from
        the first-order prediction) from :attr:`start`, the closed (y, w) at the start pose
        set by ``lienewton.dynamics.build`` (default the reference pose).  Always the same
        start, so u is a function of y alone and runs are reproducible.  Raises
        LoopClosureError where Newton fails, J_w becomes singular, or det J_w has left the
        start's sign (a singular pose crossed between samples).
        """
        q, J = self.solve_loops(y)
        if self._mode is None:  # the start's assembly mode: det J_w keeps its sign there
            self._mode = self.loop.mode_sign(*self.start)
        self.loop.check_conditioning(q, J[:, :, self.loop.dependent], self._mode)
        return q, J

    def solve_loops(self, y):
        """q (Ns, n) closed from :attr:`start` by continuation and J (Ns, r, n), compiled
        (:meth:`LoopClosure.solve`)."""
        return self.loop.solve(y, start=self.start, return_jacobian=True)

    def gamma(self, q, qd, yd, G, Jw_inv) -> np.ndarray:
        """γ = D²q[ẏ, ẏ] (Ns, n), the part of q̈ that ÿ does not drive: 2 c₂ along ẏ from
        the compiled Taylor kernel (:mod:`lienewton.dynamics.loop_taylor`); it equals
        [0; −J_w⁻¹ J̇q̇] (eqs. 83–86)."""
        return 2 * self.derivs.taylor(q, G, Jw_inv, yd[:, None], 2)[2, :, 0]

    def states(self, y, yd, ydd):
        """q, q̇, q̈ (Ns, n) of all joints, G (Ns, n, d) and J_w⁻¹ (Ns, r, r).

        The last result is kept: the objective asks for u and then for its derivatives
        at the same nodes.
        """
        key = (y.tobytes(), yd.tobytes(), ydd.tobytes())
        if self._states is not None and self._states[0] == key:
            return self._states[1]
        q, J = self.close(y)
        G, Jw_inv = self.derivs.first(q, J)
        qd = np.einsum("tnd,td->tn", G, yd)
        qdd = np.einsum("tnd,td->tn", G, ydd) + self.gamma(q, qd, yd, G, Jw_inv)
        out = (q, qd, qdd, G, Jw_inv)
        self._states = (key, out)
        return out

    # -- the stage --------------------------------------------------------------------

    def torques(self, y, yd, ydd) -> np.ndarray:
        """The actuated torques u (Ns, na) alone."""
        q, qd, qdd, G, _ = self.states(y, yd, ydd)
        tau_r = fast.inverse_dynamics(self.model, q, qd, qdd, self.tau_ext, self.threads)
        return Split(G, tau_r, self.actuated, self.weights).u

    def _with_ranges(self, u, q):
        """[u, q_ranged − mid] (Ns, n_out): the soft ranges' outputs after the torques."""
        if not self.ranged.size:
            return u
        return np.concatenate([u, q[:, self.ranged] - self.range_mid], axis=1)

    def value(self, y, yd, ydd) -> np.ndarray:
        """The outputs (Ns, n_out): u, then q_j − mid_j of every softly ranged joint."""
        return self._with_ranges(self.torques(y, yd, ydd), self.states(y, yd, ydd)[0])

    def _range_jacobian(self, du, G):
        """Append ∂(q_j − mid_j)/∂z = [G_j, 0, 0] to du (Ns, na, 3d)."""
        if not self.ranged.size:
            return du
        dv = np.zeros((du.shape[0], self.ranged.size, du.shape[2]))
        dv[:, :, : self.n_in] = G[:, self.ranged]
        return np.concatenate([du, dv], axis=1)

    def _tangents(self, y, yd, ydd, level):
        """The loop map's Jacobian X_z (Ns, 3n, 3d), ∂G/∂z (Ns, 3d, n, d) and derivatives."""
        q, qd, qdd, G, Jw_inv = self.states(y, yd, ydd)
        T, n, d = q.shape[0], self.model.n, self.n_in
        if level == 1:
            D2, D3vv = self.derivs.derivatives(q, yd, G, Jw_inv, 1)
            D3 = D4vv = None
        else:
            D2, D3, D4vv = self.derivs.derivatives(q, yd, G, Jw_inv, 2)
            D3vv = np.einsum("tnabc,tb,tc->tna", D3, yd, yd)
        D2v = np.einsum("tnac,tc->tna", D2, yd)
        X = np.zeros((T, 3 * n, 3 * d))
        X[:, :n, :d] = G
        X[:, n : 2 * n, :d] = D2v
        X[:, n : 2 * n, d : 2 * d] = G
        X[:, 2 * n :, :d] = np.einsum("tnac,tc->tna", D2, ydd) + D3vv
        X[:, 2 * n :, d : 2 * d] = 2 * D2v
        X[:, 2 * n :, 2 * d :] = G
        dG = np.zeros((T, 3 * d, n, d))
        dG[:, :d] = np.transpose(D2, (0, 2, 1, 3))  # ∂G[:, c]/∂y_a = D²q[a, c]
        return (q, qd, qdd, G), X, dG, (D2, D3, D4vv)

    def jacobian(self, y, yd, ydd, states: bool = False):
        """u (Ns, na) and ∂u/∂z (Ns, na, 3d); with ``states`` also (x, X_z): x = (q, q̇, q̈)
        (Ns, 3n) and ∂x/∂z (Ns, 3n, 3d) (for :mod:`lienewton.dynamics.outputs`)."""
        (q, qd, qdd, G), X, dG, _ = self._tangents(y, yd, ydd, 1)
        tau_r, dtau, _ = fast.run_kernel(self.model, q, qd, qdd, None, 1, self.threads,
                                         self.tau_ext)  # fmt: skip
        split = Split(G, tau_r, self.actuated, self.weights)
        du, _ = split.variations(dG, np.swapaxes(dtau @ X, 1, 2))
        out = self._with_ranges(split.u, q), self._range_jacobian(np.swapaxes(du, 1, 2), G)
        return (*out, (np.concatenate([q, qd, qdd], 1), X)) if states else out

    def second(self, y, yd, ydd, lam, lam_x=None, states: bool = False):
        """Outputs, their Jacobian and Σ_k λ_k ∂²out_k/∂z² (Ns, 3d, 3d), λ (Ns, n_out).

        ``lam_x`` (Ns, 3n) adds Σ λ_x ∂²x/∂z² of the state x = (q, q̇, q̈) itself (it joins
        the reverse pass's μ); ``states`` also returns (x, X_z) as :meth:`jacobian` does.
        """
        (q, qd, qdd, G), X, dG, (D2, D3, D4vv) = self._tangents(y, yd, ydd, 2)
        n, d = self.model.n, self.n_in
        lam, lam_v = lam[:, : self.n_torques], lam[:, self.n_torques :]
        tau_r = fast.inverse_dynamics(self.model, q, qd, qdd, self.tau_ext, self.threads)
        split = Split(G, tau_r, self.actuated, self.weights)
        nu, dsdG, adj = split.adjoint(lam)
        _, dtau, Hnu = fast.second_order(
            self.model, q, qd, qdd, nu, self.tau_ext, self.threads
        )
        dtz = np.swapaxes(dtau @ X, 1, 2)  # (Ns, 3d, n)
        du, state = split.variations(dG, dtz)
        H = np.swapaxes(X, 1, 2) @ Hnu @ X + split.second(state, adj)
        # Σ μ ∂²x/∂z² + Σ μ_G ∂²G/∂z² (the loop map's curvature)
        mu = np.einsum("tn,tnk->tk", nu, dtau)
        if lam_x is not None:  # weights on x itself (dynamics.outputs)
            mu = mu + lam_x
        mq, mqd, mqdd = mu[:, :n], mu[:, n : 2 * n], mu[:, 2 * n :]
        D3v = np.einsum("tnabc,tc->tnab", D3, yd)
        yy = (
            np.einsum("tn,tnab->tab", mq, D2)
            + np.einsum("tn,tnab->tab", mqd, D3v)
            + np.einsum("tn,tnabc,tc->tab", mqdd, D3, ydd)
            + np.einsum("tn,tnab->tab", mqdd, D4vv)
            + np.einsum("tnc,tnabc->tab", dsdG, D3)
        )
        y_yd = np.einsum("tn,tnab->tab", mqd, D2) + 2 * np.einsum("tn,tnab->tab", mqdd, D3v)
        y_ydd = np.einsum("tn,tnab->tab", mqdd, D2)
        if self.ranged.size:  # Σ λ_j ∂²q_j/∂y² of the soft ranges
            yy = yy + np.einsum("tj,tjab->tab", lam_v, D2[:, self.ranged])
        H[:, :d, :d] += yy
        H[:, :d, d : 2 * d] += y_yd
        H[:, d : 2 * d, :d] += np.swapaxes(y_yd, 1, 2)
        H[:, :d, 2 * d :] += y_ydd
        H[:, 2 * d :, :d] += np.swapaxes(y_ydd, 1, 2)
        H[:, d : 2 * d, d : 2 * d] += 2 * y_ydd
        out = (self._with_ranges(split.u, q), self._range_jacobian(np.swapaxes(du, 1, 2), G),
               H)  # fmt: skip
        return (*out, (np.concatenate([q, qd, qdd], 1), X)) if states else out
