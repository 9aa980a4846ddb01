"""The oracle: the paper's body-frame recursions, written plainly in numpy.

This is not a production path: nothing in the library calls it.  It is the
paper-literal transcription that the tests compare the compiled kernel
(:mod:`lienewton.dynamics.fast`) against, in tests/test_dynamics_identities.py.

This follows section III-B (eqs. 21–25) and section IV-A (eqs. 53–60) as
printed, with its misprints corrected where marked, generalised from a serial chain
to a tree (a frame's parent is ``model.parent[k]``; the backward pass sums
over children).  Derivatives are taken with respect to x = (q, q̇, q̈) by
forward-mode recursions: a tangent (first order) or a pair of tangents
(second order) is pushed through the same recursion.  Because the B-spline
q(t, P) is linear in the control points, the ∂²q/∂p² terms of eqs. 57–59
vanish and are left out.

It is written for clarity, batched over samples T and directions D.  Its cost
is O(n · D²) per sample for the tensor; solvers use the fast path.

Shapes: q, qd, qdd are (T, n); twists and wrenches are (T, ..., 6); X_k is
Ad_{f_{λ(k),k}^{-1}}, (T, 6, 6), taking a twist from frame λ(k) to frame k.
"""

from __future__ import annotations

import functools

import numpy as np

from lienewton.dynamics.lie import Ad, bracket, coadjoint, exp_se3, inv_se3
from lienewton.models.model import Model


def _mv(X: np.ndarray, y: np.ndarray) -> np.ndarray:
    """X (T, 6, 6) applied to y (T, ..., 6)."""
    return np.einsum("tij,t...j->t...i", X, y)


def _mtv(X: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Xᵀ (T, 6, 6) applied to y (T, ..., 6)."""
    return np.einsum("tji,t...j->t...i", X, y)


def joint_transforms(model: Model, q: np.ndarray) -> np.ndarray:
    """X_k = Ad_{f^{-1}}, f = M_k exp(S_k q_k) (eq. 21); (T, n) -> (T, n, 6, 6)."""
    f = model.home[None] @ exp_se3(model.screw[None], q)
    return Ad(inv_se3(f))


def _passive(model: Model, q, qd, qdd, tau_ext):
    tau = model.armature * qdd + model.damping * qd + model.stiffness * (q - model.springref)
    return tau if tau_ext is None else tau - tau_ext


def _forward(model: Model, X, qd, qdd):
    """Eqs. 22–23: body twists V and accelerations A, each (T, n, 6)."""
    T, n = qd.shape
    S = model.screw
    V = np.zeros((T, n, 6))
    A = np.zeros((T, n, 6))
    V0 = np.zeros((T, 6))
    A0 = np.zeros((T, 6))
    A0[:, 3:] = -model.gravity  # gravity as an upward base acceleration
    for k in range(n):
        p = model.parent[k]
        Vp, Ap = (V0, A0) if p < 0 else (V[:, p], A[:, p])
        V[:, k] = _mv(X[:, k], Vp) + S[k] * qd[:, k, None]  # eq. 22
        A[:, k] = (
            _mv(X[:, k], Ap) + S[k] * qdd[:, k, None] + bracket(V[:, k], S[k]) * qd[:, k, None]
        )  # eq. 23
    return V, A


def _backward(model: Model, X, V, A):
    """Eq. 24 (corrected from the print to the form below, f = J a − ad*_v J v): wrenches F,
    (T, n, 6)."""
    n = model.n
    F = np.zeros_like(V)
    Jm = model.inertia
    for k in range(n - 1, -1, -1):
        JV = np.einsum("ij,tj->ti", Jm[k], V[:, k])
        F[:, k] += np.einsum("ij,tj->ti", Jm[k], A[:, k]) - coadjoint(V[:, k], JV)
        p = model.parent[k]
        if p >= 0:
            F[:, p] += _mtv(X[:, k], F[:, k])  # Ad*_{f^{-1}} F_k carried to the parent
    return F


def inverse_dynamics(model: Model, q, qd, qdd, tau_ext=None) -> np.ndarray:
    """τ by eqs. 21–25 plus joint passive terms; all arrays (T, n) -> (T, n)."""
    X = joint_transforms(model, q)
    V, A = _forward(model, X, qd, qdd)
    F = _backward(model, X, V, A)
    tau = np.einsum("kj,tkj->tk", model.screw, F)  # eq. 25
    return tau + _passive(model, q, qd, qdd, tau_ext)


def _unit_tangents(T: int, n: int):
    """Directions e_d of x = (q, q̇, q̈): δq, δq̇, δq̈ each (T, 3n, n)."""
    eye = np.eye(3 * n)
    dq = np.broadcast_to(eye[:, :n], (T, 3 * n, n))
    dqd = np.broadcast_to(eye[:, n : 2 * n], (T, 3 * n, n))
    dqdd = np.broadcast_to(eye[:, 2 * n :], (T, 3 * n, n))
    return dq, dqd, dqdd


def _tangent(model: Model, X, qd, V, A, F, dq, dqd, dqdd):
    """First-order recursions, eqs. 53–56, along directions D.

    Args:
        dq, dqd, dqdd: (T, D, n) input tangents.
    Returns:
        dV, dA, dF, each (T, D, n, 6).
    """
    T, D, n = dq.shape
    S = model.screw
    Jm = model.inertia
    dV = np.zeros((T, D, n, 6))
    dA = np.zeros((T, D, n, 6))
    V0 = np.zeros((T, 6))
    A0 = np.zeros((T, 6))
    A0[:, 3:] = -model.gravity
    zero = np.zeros((T, D, 6))
    for k in range(n):
        p = model.parent[k]
        Vp, Ap, dVp, dAp = (
            (V0, A0, zero, zero) if p < 0 else (V[:, p], A[:, p], dV[:, :, p], dA[:, :, p])
        )
        XVp, XAp = _mv(X[:, k], Vp), _mv(X[:, k], Ap)
        # ∂X_k/∂q_k = −ad_{S_k} X_k (eq. 48 for f⁻¹)
        dV[:, :, k] = (
            _mv(X[:, k], dVp)
            - bracket(S[k], XVp)[:, None] * dq[:, :, k, None]
            + S[k] * dqd[:, :, k, None]
        )  # eq. 53
        dA[:, :, k] = (
            _mv(X[:, k], dAp)
            - bracket(S[k], XAp)[:, None] * dq[:, :, k, None]
            + S[k] * dqdd[:, :, k, None]
            + bracket(dV[:, :, k], S[k]) * qd[:, None, k, None]
            + bracket(V[:, k], S[k])[:, None] * dqd[:, :, k, None]
        )  # eq. 54
    dF = np.zeros((T, D, n, 6))
    for k in range(n - 1, -1, -1):
        JV = np.einsum("ij,tj->ti", Jm[k], V[:, k])
        JdV = np.einsum("ij,tdj->tdi", Jm[k], dV[:, :, k])
        dF[:, :, k] += (
            np.einsum("ij,tdj->tdi", Jm[k], dA[:, :, k])
            - coadjoint(dV[:, :, k], JV[:, None])
            - coadjoint(V[:, None, k], JdV)
        )  # eq. 55, own terms
        p = model.parent[k]
        if p >= 0:
            # eq. 55: Ad*(ad*_{−S} F ∂q + ∂F), carried to the parent
            dF[:, :, p] += _mtv(
                X[:, k],
                dF[:, :, k] - coadjoint(S[k], F[:, k])[:, None] * dq[:, :, k, None],
            )
    return dV, dA, dF


def inverse_dynamics_derivatives(model: Model, q, qd, qdd, tau_ext=None):
    """τ and its exact first derivatives (eqs. 53–56).

    Returns:
        tau (T, n) and dtau_dq, dtau_dqd, dtau_dqdd, each (T, n, n) with
        ``[t, k, j] = ∂τ_k/∂x_j``.
    """
    T, n = q.shape
    X = joint_transforms(model, q)
    V, A = _forward(model, X, qd, qdd)
    F = _backward(model, X, V, A)
    tau = np.einsum("kj,tkj->tk", model.screw, F) + _passive(model, q, qd, qdd, tau_ext)
    dq, dqd, dqdd = _unit_tangents(T, n)
    _, _, dF = _tangent(model, X, qd, V, A, F, dq, dqd, dqdd)
    dtau = np.einsum("kj,tdkj->tkd", model.screw, dF)  # eq. 56, (T, n, 3n)
    dtau[:, :, :n] += np.diag(model.stiffness)
    dtau[:, :, n : 2 * n] += np.diag(model.damping)
    dtau[:, :, 2 * n :] += np.diag(model.armature)
    return tau, dtau[:, :, :n], dtau[:, :, n : 2 * n], dtau[:, :, 2 * n :]


def inverse_dynamics_hessian(model: Model, q, qd, qdd) -> np.ndarray:
    """Full second-derivative tensor ∂²τ/∂x², x = (q, q̇, q̈) (eqs. 57–60).

    Returns:
        (T, n, 3n, 3n), ``[t, k, a, b] = ∂²τ_k/∂x_a∂x_b``.
    """
    T, n = q.shape
    D = 3 * n
    S = model.screw
    Jm = model.inertia
    X = joint_transforms(model, q)
    V, A = _forward(model, X, qd, qdd)
    F = _backward(model, X, V, A)
    dq, dqd, dqdd = _unit_tangents(T, n)
    dV, dA, dF = _tangent(model, X, qd, V, A, F, dq, dqd, dqdd)
    # pair (a, b): a on axis 1, b on axis 2
    qa, qb = dq[:, :, None, :], dq[:, None, :, :]
    qda, qdb = dqd[:, :, None, :], dqd[:, None, :, :]
    V0 = np.zeros((T, 6))
    A0 = np.zeros((T, 6))
    A0[:, 3:] = -model.gravity
    zero = np.zeros((T, D, 6))
    zero2 = np.zeros((T, D, D, 6))
    ddV = np.zeros((T, D, D, n, 6))
    ddA = np.zeros((T, D, D, n, 6))
    for k in range(n):
        p = model.parent[k]
        if p < 0:
            Vp, Ap, dVp, dAp, ddVp, ddAp = V0, A0, zero, zero, zero2, zero2
        else:
            Vp, Ap = V[:, p], A[:, p]
            dVp, dAp, ddVp, ddAp = dV[:, :, p], dA[:, :, p], ddV[:, :, :, p], ddA[:, :, :, p]
        Xk = X[:, k]
        sa, sb = qa[..., k, None], qb[..., k, None]
        XdVp, XdAp = _mv(Xk, dVp), _mv(Xk, dAp)
        adS = functools.partial(bracket, S[k])
        # eq. 57 (corrected to Ad_{f_{k-1,k}^{-1}}), ∂²q = 0
        ddV[:, :, :, k] = (
            _mv(Xk, ddVp)
            - adS(XdVp)[:, None, :] * sa
            - adS(XdVp)[:, :, None] * sb
            + adS(adS(_mv(Xk, Vp)))[:, None, None] * sa * sb
        )
        # eq. 58 (corrected: S_k ∂²q̈ = 0), ∂²q = ∂²q̇ = 0
        ddA[:, :, :, k] = (
            _mv(Xk, ddAp)
            - adS(XdAp)[:, None, :] * sa
            - adS(XdAp)[:, :, None] * sb
            + adS(adS(_mv(Xk, Ap)))[:, None, None] * sa * sb
            + bracket(ddV[:, :, :, k], S[k]) * qd[:, None, None, k, None]
            + bracket(dV[:, :, None, k], S[k]) * qdb[..., k, None]
            + bracket(dV[:, None, :, k], S[k]) * qda[..., k, None]
        )
    ddF = np.zeros((T, D, D, n, 6))
    for k in range(n - 1, -1, -1):
        J = Jm[k]
        Jv = functools.partial(np.einsum, "ij,t...j->t...i", J)
        dVa, dVb = dV[:, :, None, k], dV[:, None, :, k]
        # eq. 59, own terms
        ddF[:, :, :, k] += (
            Jv(ddA[:, :, :, k])
            - coadjoint(ddV[:, :, :, k], Jv(V[:, k])[:, None, None])
            - coadjoint(dVa, Jv(dVb))
            - coadjoint(dVb, Jv(dVa))
            - coadjoint(V[:, None, None, k], Jv(ddV[:, :, :, k]))
        )
        p = model.parent[k]
        if p >= 0:
            sa, sb = qa[..., k, None], qb[..., k, None]
            cS = functools.partial(coadjoint, S[k])
            # eq. 59, carried to the parent; ∂X_kᵀ/∂q_k = −X_kᵀ ad*_{S_k}
            ddF[:, :, :, p] += _mtv(
                X[:, k],
                ddF[:, :, :, k]
                - cS(dF[:, :, None, k]) * sb
                - cS(dF[:, None, :, k]) * sa
                + cS(cS(F[:, k]))[:, None, None] * sa * sb,
            )
    return np.einsum("kj,tabkj->tkab", S, ddF)  # eq. 60


def inverse_dynamics_contraction(model: Model, q, qd, qdd, lam) -> np.ndarray:
    """Σ_k λ_k ∂²τ_k/∂x², by contracting the full tensor; (T, 3n, 3n)."""
    return np.einsum("tk,tkab->tab", lam, inverse_dynamics_hessian(model, q, qd, qdd))
