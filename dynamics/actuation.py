"""Actuated torques of a closed chain from the reduced system (sections III-C, III-D).

D'Alembert's principle (eqs. 26–31, 44–46): the actuators and the reduced system (the
tree with every joint driven) do the same power along every admissible velocity
q̇ = G ẏ, so the actuated torques u satisfy

    G_aᵀ u = Gᵀ τ_r =: τ_e,

with G_a the rows of G for the actuated joints and τ_r the reduced system's torques.
Exactly actuated (as many actuators as DOF), G_a is square and u = G_a⁻ᵀ τ_e; with the
actuated joints as independent ones G_a = I and u = τ_ra − (J_p⁻¹J_a)ᵀ τ_rp, eq. 61.
Redundantly actuated, u is the weighted minimum-norm solution (eqs. 64–73)

    u = Ŵ⁻¹ G_a (G_aᵀ Ŵ⁻¹ G_a)⁻¹ τ_e,    Ŵ = diag(w),

which is the paper's τ_u, τ_v split when the independent joints are actuated
(G_a = [I; φ]).  The exactly actuated case is the same formula with G_a square.
The split minimises only Σ w_k u_k²: a soft-limit penalty added to the cost is not
minimised by it.

The actuation is either an index array of the actuated joints (u are joint torques, the
rows of G picked) or a constant (na, n) moment matrix A of actuator forces u, with joint
torques Aᵀu (gears, fixed-tendon transmissions): then G_a = A G, dG_a = A dG, and the
adjoint's ∂s/∂G gets Aᵀ(·) where the index path scatters into the actuated rows.  An index
array j is the moment matrix with rows e_j; it keeps its own code path, so that results
for it stay bit-for-bit what they were.

Shapes: G (T, n, d), tau_r (T, n); u (T, na).
"""

from __future__ import annotations

import numpy as np


def distribute(G, tau_r, actuated, weights) -> np.ndarray:
    """Weighted minimum-norm actuated torques u with G_aᵀ u = Gᵀ τ_r.

    Args:
        G: (T, n, d) velocity map q̇ = G ẏ.
        tau_r: (T, n) reduced-system torques (external torques already subtracted).
        actuated: (na,) indices of the actuated joints, or an (na, n) moment matrix A;
            na ≥ d.
        weights: (na,) positive weights w of Σ w_k u_k².
    Returns:
        u (T, na).
    """
    return Split(G, tau_r, actuated, weights).u


class Split:
    """The split u = Ŵ⁻¹ M φ⁻¹ τ_e at every sample, with its first and second variations.

    M = G_a (= A G for a moment matrix A), φ = Mᵀ Ŵ⁻¹ M, τ_e = Gᵀ τ_r; b = φ⁻¹ τ_e, so
    u = Ŵ⁻¹ M b (eqs. 64–73; the printed eq. 75 is wrong for more than one redundant
    actuator, so the derivatives here are taken of this closed form, not of the print).

    Args:
        G: (T, n, d); tau_r: (T, n); actuated: (na,) joint indices or (na, n) moment
            matrix A; weights: (na,).
    Attributes:
        moments: A (na, n), or None for an index array.
    """

    def __init__(self, G, tau_r, actuated, weights):
        self.G, self.tau_r, self.actuated = G, tau_r, np.asarray(actuated)
        self.winv = 1.0 / np.asarray(weights, dtype=float)
        if self.actuated.ndim == 2:
            if self.actuated.shape[1] != G.shape[1]:
                raise ValueError(
                    f"moment matrix of shape {self.actuated.shape}: expected (na, "
                    f"{G.shape[1]}), one column per joint"
                )
            self.moments = np.asarray(self.actuated, dtype=float)
            self.M = self.moments @ G  # (na, n) @ (T, n, d) -> (T, na, d)
        else:
            self.moments = None
            self.M = G[:, self.actuated]
        self.WM = self.winv[:, None] * self.M  # Ŵ⁻¹M (T, na, d)
        self.tau_e = np.einsum("tnd,tn->td", G, tau_r)
        self.phi_inv = np.linalg.inv(np.einsum("tad,a,tae->tde", self.M, self.winv, self.M))
        self.b = np.einsum("tde,te->td", self.phi_inv, self.tau_e)
        self.u = self.winv * np.einsum("tad,td->ta", self.M, self.b)

    def variations(self, dG, dtau):
        """First variations along K tangents (dG, dτ_r): du and the pieces for :meth:`second`.

        Args:
            dG: (T, K, n, d); dtau: (T, K, n).
        Returns:
            du (T, K, na) and a state tuple for :meth:`second`.
        """
        dM = dG[:, :, self.actuated] if self.moments is None else self.moments @ dG
        dte = np.einsum("tknd,tn->tkd", dG, self.tau_r) + np.einsum("tnd,tkn->tkd", self.G, dtau)
        dphi = np.einsum("tkad,tae->tkde", dM, self.WM)
        dphi = dphi + np.swapaxes(dphi, -1, -2)
        db = np.einsum(
            "tde,tke->tkd", self.phi_inv, dte - np.einsum("tkde,te->tkd", dphi, self.b)
        )
        du = self.winv * (
            np.einsum("tkad,td->tka", dM, self.b) + np.einsum("tad,tkd->tka", self.M, db)
        )
        return du, (dG, dtau, dM, dte, dphi, db, du)

    def adjoint(self, lam):
        """For s = Σ λ_k u_k: c = φ⁻¹MᵀŴ⁻¹λ, ∂s/∂τ_r = G c (T, n) and ∂s/∂G (T, n, d).

        ds = (a − r)ᵀ dM b − uᵀ dM c + cᵀ dτ_e with a = Ŵ⁻¹λ and r = Ŵ⁻¹M c.
        """
        a = self.winv * lam
        c = np.einsum("tde,tae,ta->td", self.phi_inv, self.M, a)
        r = self.winv * np.einsum("tad,td->ta", self.M, c)
        dsdG = np.einsum("tn,td->tnd", self.tau_r, c)
        if self.moments is None:
            dsdG[:, self.actuated] += np.einsum("ta,td->tad", a - r, self.b)
            dsdG[:, self.actuated] -= np.einsum("ta,td->tad", self.u, c)
        else:  # ∂s/∂M = (a − r) bᵀ − u cᵀ, and M = A G: ∂s/∂G gets Aᵀ ∂s/∂M
            dsdM = np.einsum("ta,td->tad", a - r, self.b) - np.einsum("ta,td->tad", self.u, c)
            dsdG += self.moments.T @ dsdM
        return np.einsum("tnd,td->tn", self.G, c), dsdG, (a, c, r)

    def second(self, state, adj):
        """Σ_k λ_k d²u_k over every pair of the tangents of ``state``, (T, K, K)."""
        dG, dtau, dM, dte, dphi, db, du = state
        a, c, r = adj
        dc = np.einsum(
            "tde,tke->tkd",
            self.phi_inv,
            np.einsum("tkad,ta->tkd", dM, a) - np.einsum("tkde,te->tkd", dphi, c),
        )
        dr = self.winv * np.einsum("tkad,td->tka", dM, c) + np.einsum("tad,tkd->tka", self.WM, dc)
        Mb = np.einsum("tiad,td->tia", dM, self.b)
        Mc = np.einsum("tiad,td->tia", dM, c)
        H = -np.einsum("tja,tia->tij", dr, Mb) - np.einsum("tja,tia->tij", du, Mc)
        H += np.einsum("ta,tiad,tjd->tij", a - r, dM, db)
        H -= np.einsum("ta,tiad,tjd->tij", self.u, dM, dc)
        H += np.einsum("tjd,tid->tij", dc, dte)
        cross = np.einsum("td,tind,tjn->tij", c, dG, dtau)
        H += cross + np.swapaxes(cross, 1, 2)
        return 0.5 * (H + np.swapaxes(H, 1, 2))
