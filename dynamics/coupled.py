"""Linear joint couplings of a tree, and the stage that maps them to actuator forces.

A *coupling* (``lienewton.models.model.Coupling``) is a scalar holonomic constraint
aᵀq − a0 = Σ_i poly[i] (bᵀq − b0)^i: MuJoCo's joint and fixed-tendon equalities, and a
problem's ``[hold]`` locks.  When every one is linear (poly[2:] = 0) they are the rows

    R q = s,    R_i = a_i − poly1_i b_i,    s_i = a0_i + poly0_i − poly1_i b0_i      (r × n)

and the tree keeps d = n − r degrees of freedom.  Splitting the joints into independent
ones y = q[independent] and dependent ones w = q[dependent] with R_w = R[:, dependent]
invertible, q = E y + c exactly (E (n, d), c (n,)), so q̇ = E ẏ and q̈ = E ÿ: the
constraint is a constant linear map, the closed-chain machinery's G (section III-C) with
no curvature (∂G/∂y = 0, γ = 0).

The actuators drive the joints through a constant moment matrix A (na, n): τ_act = Aᵀu,
u the actuator forces (MuJoCo's ``actuator_force``; A = ``Model.actuator_moments``,
gear·e_j for a joint motor, gear·coef for a fixed-tendon actuator).  D'Alembert's
principle on the reduced coordinates (eqs. 26–31, 44–46): actuators and the reduced
system (the tree with every joint driven, τ = ID(q, q̇, q̈) − τ_ext) do the same power
along every admissible velocity q̇ = E ẏ, so

    Mᵀ u = Eᵀ τ,    M = A E   (na × d).

Exactly actuated (M square and invertible) u = M⁻ᵀ Eᵀ τ (eq. 61); redundantly actuated
(na > d) u is the weighted minimum-norm solution (eqs. 64–73)

    u = Ŵ⁻¹ M (Mᵀ Ŵ⁻¹ M)⁻¹ Eᵀ τ,    Ŵ = diag(w).

Either way u = C τ with the constant (na, n) matrix C, computed once; the map z ↦ u is
the tree's inverse dynamics followed by constant linear maps, so its derivatives are the
tree kernel's (eqs. 53–60) pushed through X = blockdiag(E, E, E) and C, with no
curvature term of the constraint (the paper's eqs. 62–63, 74–78 vanish here).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

# (lienewton.dynamics.fast, and numba with it, is imported by the methods that run the
# kernels: `lienewton info` uses LinearCouplings and should not load numba)
from lienewton.models.errors import ProblemError
from lienewton.models.model import Coupling, Model

# a pivot below this, relative to the row's largest coefficient, is taken as zero: the row
# is then a combination of the earlier ones (coefficients are O(1) gears and tendon arms)
PIVOT_TOL = 1e-10
# keep the preferred follower as pivot unless it is this much smaller than the row's best
PREFERENCE = 1e-3


def _label(k: int, c: Coupling) -> str:
    """A coupling's name for messages: its MJCF name, else its type, index and elements."""
    if c.name:
        return f"{c.type} coupling {c.name!r}"
    elems = ", ".join(e for e in (c.element1, c.element2) if e)
    return f"{c.type} coupling #{k}" + (f" ({elems})" if elems else "")


class LinearCouplings:
    """The linear couplings R q = s of a tree, solved as q = E y + c.

    Args:
        model: the tree (n joints).
        couplings: the couplings (e.g. ``model.couplings`` plus the problem's holds);
            inactive ones (``active`` false, MuJoCo's ``eq_active0``) are left out.
        independent: optional (d,) joint indices to spline; default: the joints left
            over after choosing one dependent joint per row by Gaussian elimination with
            partial pivoting over the rows in order, preferring for a joint coupling its
            joint1 (the follower, MuJoCo's convention) and for a hold its joint.
    Raises:
        ProblemError: a coupling beyond linear; a row that is a combination of earlier
            ones (redundant) or contradicts them (inconsistent), naming the couplings; an
            explicit ``independent`` of the wrong size or leaving R_w singular.
    Attributes:
        couplings: the active couplings, in row order.
        R: (r, n) constraint rows; s: (r,) right-hand sides.
        independent: (d,) sorted joint indices of y; dependent: (r,) joint indices of w,
            row i's pivot first.
        dof: d = n − r.
        E: (n, d), c: (n,), with q = E y + c for every y (E[independent] = I, c = 0 there).
    """

    def __init__(self, model: Model, couplings: Sequence[Coupling] = (), independent=None):
        self.model = model
        n = model.n
        where = model.source or f"model {model.name!r}"  # the file, when there is one
        self.couplings = tuple(c for c in couplings if c.active)
        labels = [_label(k, c) for k, c in enumerate(self.couplings)]
        for lab, c in zip(labels, self.couplings, strict=True):
            if not c.linear:
                poly = [float(v) for v in np.asarray(c.poly, float)]  # no np.float64 reprs
                raise ProblemError(
                    f"{where}: {lab} has polycoef {poly}: "
                    "polynomial couplings beyond linear are not supported (expected "
                    "polycoef[2:] = 0)"
                )
        r = len(self.couplings)
        R = np.zeros((r, n))
        s = np.zeros(r)
        for i, c in enumerate(self.couplings):
            a, b = np.asarray(c.a, dtype=float), np.asarray(c.b, dtype=float)
            if a.shape != (n,) or b.shape != (n,):
                raise ProblemError(
                    f"{where}: {labels[i]} has forms of shapes {a.shape}, {b.shape}; "
                    f"expected ({n},) each"
                )
            p0, p1 = float(c.poly[0]), float(c.poly[1])
            R[i] = a - p1 * b
            s[i] = c.a0 + p0 - p1 * c.b0
        self.R, self.s = R, s
        self.R.setflags(write=False)
        self.s.setflags(write=False)
        pivots = self._eliminate(labels, where)
        if independent is None:
            dep = np.array(pivots, dtype=np.int64)
        else:
            indep = np.asarray(independent, dtype=np.int64).reshape(-1)
            if (indep.size != n - r or np.unique(indep).size != indep.size
                    or indep.min(initial=0) < 0 or indep.max(initial=0) >= n):  # fmt: skip
                raise ProblemError(
                    f"{where}: independent joints {indep.tolist()}: expected {n - r} "
                    f"distinct joint indices in [0, {n - 1}] ({n} joints, {r} couplings)"
                )
            dep = np.setdiff1d(np.arange(n), indep)
            sv = np.linalg.svd(R[:, dep], compute_uv=False) if r else np.ones(1)
            if sv.min() <= PIVOT_TOL * max(1.0, sv.max()):
                names = [model.joint_names[j] for j in dep]
                raise ProblemError(
                    f"{where}: with independent joints "
                    f"{[model.joint_names[j] for j in np.sort(indep)]} the dependent joints "
                    f"{names} are not determined by the couplings {labels} (their "
                    "coefficient matrix R_w is singular); choose other independent joints"
                )
        self.dependent = dep
        self.independent = np.setdiff1d(np.arange(n), dep)
        self.dof = n - r
        # w = R_w⁻¹ (s − R_y y): the dependent joints as affine functions of y
        E = np.zeros((n, self.dof))
        c = np.zeros(n)
        E[self.independent, np.arange(self.dof)] = 1.0
        if r:
            Rw = R[:, dep]
            E[dep] = -np.linalg.solve(Rw, R[:, self.independent])
            c[dep] = np.linalg.solve(Rw, s)
        self.E, self.c = E, c
        for arr in (self.E, self.c, self.independent, self.dependent):
            arr.setflags(write=False)

    def _eliminate(self, labels, where) -> list[int]:
        """Pivot joints, one per row, by Gaussian elimination with partial pivoting."""
        R, s = self.R.copy(), self.s.copy()
        r, n = R.shape
        free = np.ones(n, dtype=bool)
        pivots: list[int] = []
        for i in range(r):
            row = R[i]
            scale = max(np.abs(self.R[i]).max(), np.abs(self.R[: i + 1]).max(initial=0.0))
            cand = np.where(free, np.abs(row), 0.0)
            best = int(np.argmax(cand))
            if cand[best] <= PIVOT_TOL * max(scale, 1e-300):
                # row i is a combination of the earlier rows: which ones, and does s agree?
                x = (np.linalg.lstsq(self.R[:i].T, self.R[i], rcond=None)[0] if i
                     else np.zeros(0))  # fmt: skip
                used = [labels[k] for k in range(i) if abs(x[k]) > 1e-9]
                gap = abs(self.s[i] - x @ self.s[:i])
                sscale = max(1.0, abs(self.s[i]), np.abs(self.s[:i]).max(initial=0.0))
                kind = "redundant" if gap <= 1e-9 * sscale else "inconsistent"
                why = ("repeats what they already impose; remove it" if kind == "redundant"
                       else f"contradicts them (off by {gap:.3g}); the couplings cannot "
                       "all hold")  # fmt: skip
                if not used:  # a zero row, e.g. a joint equality of a joint with itself
                    raise ProblemError(
                        f"{where}: {labels[i]} is {kind}: it constrains no joint (a − "
                        f"polycoef[1]·b = 0), expected a coupling that moves some joint"
                    )
                raise ProblemError(
                    f"{where}: {labels[i]} is {kind} with {used}: its row is a linear "
                    f"combination of theirs and {why}"
                )
            c = self.couplings[i]
            if c.type in ("joint", "hold"):  # the follower (joint1) or the held joint
                pref = int(np.argmax(np.abs(np.asarray(c.a, dtype=float))))
                if free[pref] and abs(row[pref]) >= PREFERENCE * cand[best]:
                    best = pref
            pivots.append(best)
            free[best] = False
            f = R[i + 1 :, best] / row[best]
            R[i + 1 :] -= f[:, None] * row
            s[i + 1 :] -= f * s[i]
        return pivots

    def residual(self, q) -> np.ndarray:
        """R q − s, (..., r) for q (..., n): zero where the couplings hold."""
        return np.asarray(q, dtype=float) @ self.R.T - self.s

    def joints(self, y) -> np.ndarray:
        """q = E y + c (..., n) for y (..., d)."""
        return np.asarray(y, dtype=float) @ self.E.T + self.c

    # -- which joint to name (``info`` lists it; ``build`` refuses a dependent one) --------

    def coupled_joints(self) -> np.ndarray:
        """Sorted indices of the joints some coupling row involves (R's nonzero columns)."""
        return np.flatnonzero(np.any(self.R != 0.0, axis=0))

    def source(self, j: int) -> tuple[list[str], list[int], str]:
        """What sets the dependent joint ``j``: (labels of the couplings whose rows involve
        it, the independent joints it follows (E[j]'s nonzero columns, as joint indices),
        its formula ``"panda_finger_joint2 = panda_finger_joint1"``; ``"= 0.5"`` for a held
        joint, which follows none)."""
        names = self.model.joint_names
        labels = [_label(k, c) for k, c in enumerate(self.couplings) if self.R[k, j] != 0.0]
        cols = np.flatnonzero(np.abs(self.E[j]) > PIVOT_TOL)
        terms = [names[self.independent[k]] if abs(self.E[j, k] - 1.0) <= PIVOT_TOL
                 else f"{self.E[j, k]:.6g}·{names[self.independent[k]]}" for k in cols]  # fmt: skip
        if abs(self.c[j]) > PIVOT_TOL or not terms:
            terms.append(f"{self.c[j]:.6g}")
        formula = f"{names[j]} = " + " + ".join(terms).replace("+ -", "- ")
        return labels, [int(self.independent[k]) for k in cols], formula

    def check_named(self, where: str, tables: dict[str, Sequence[str]]) -> None:
        """ProblemError if a table names a dependent joint (its value is set by the
        couplings): the message names the independent joint(s) to give instead.

        Args:
            where: the problem file, for the message.
            tables: key -> the joint names it gives, e.g. ``{"start": problem.start}``.
        """
        names = self.model.joint_names
        dependent = {names[j]: int(j) for j in self.dependent}
        for key, given in tables.items():
            for name in given:
                if name not in dependent:
                    continue
                labels, follows, formula = self.source(dependent[name])
                if not follows:  # fixed by a [hold] (or by couplings to held joints)
                    raise ProblemError(f"{where}: key '{key}.{name}': {name!r} is held still "
                                       f"({formula}, by {', '.join(labels)}); leave it out "
                                       f"of [{key}]")  # fmt: skip
                instead = " and ".join(repr(names[k]) for k in follows)
                raise ProblemError(
                    f"{where}: key '{key}.{name}': {name!r} is a dependent joint ({formula} by "
                    f"{', '.join(labels)}); give {instead} in [{key}] instead (or choose the "
                    "independent joints with the key 'independent'); `lienewton info` lists "
                    "each coupling's independent and dependent joints"
                )


class CoupledTreeTorques:
    """Stage u(z) for a tree with linear couplings and a constant moment matrix.

    z = (y, ẏ, ÿ) of the d independent joints; (q, q̇, q̈) = (E y + c, E ẏ, E ÿ);
    τ = ID(q, q̇, q̈) − τ_ext (n,); u = C τ (na,) the actuator forces with Mᵀu = Eᵀτ,
    M = A E (see the module docstring).  Without couplings and with A = I this is
    :class:`lienewton.dynamics.objective.TreeTorques`.

    Args:
        model: the tree.
        couplings: a :class:`LinearCouplings`, or the couplings to build one from
            (default none: every joint independent).
        moments: (na, n) moment matrix A (joint torques τ = Aᵀu); default
            ``model.actuator_moments``, or the identity when the model has no actuators.
        weights: (na,) positive Ŵ of the redundant split (the cost's weights); default 1.
        tau_ext: (n,) constant external joint torques, or None.
        threads: threads of the compiled kernels (None: numba's default).
        reach: (d, r) orthonormal basis Q of the motions the actuators reach, range(Mᵀ),
            for an under-actuated tree (issue 24; ``lienewton.dynamics.build.actuation``):
            the rank check is skipped and u is the Ŵ-minimum-norm force with
            (MQ)ᵀu = Qᵀ Eᵀ τ, u = Ŵ⁻¹MQ (QᵀMᵀŴ⁻¹MQ)⁻¹ Qᵀ Eᵀ τ; the rest of Eᵀτ, the
            passive part Nᵀ Eᵀ τ (N ⊥ Q), is not delivered by any actuator and must vanish
            by the problem's constraints.  None: rank M = d is required.
    Raises:
        ProblemError: M has rank < d (under-actuated) without ``reach``, naming the joints
            no actuator reaches; bad shapes or non-positive weights.
    Attributes:
        couplings: the :class:`LinearCouplings`; E (n, d), c (n,) its map.
        moments: A (na, n); M: (na, d) = A E; C: (na, n) with u = C τ.
        n_in: d; n_out = n_torques: na.
    """

    def __init__(self, model: Model, couplings=None, moments=None, weights=None,
                 tau_ext=None, threads: int | None = None, reach=None):  # fmt: skip
        self.model = model
        n = model.n
        where = f"model {model.name!r}"
        if not isinstance(couplings, LinearCouplings):
            couplings = LinearCouplings(model, () if couplings is None else couplings)
        self.couplings = couplings
        self.E, self.c = couplings.E, couplings.c
        d = couplings.dof
        if moments is None:
            moments = model.actuator_moments if model.actuators else np.eye(n)
        A = np.array(moments, dtype=float, ndmin=2)
        if A.ndim != 2 or A.shape[1] != n or not np.all(np.isfinite(A)):
            raise ProblemError(
                f"{where}: actuator moment matrix of shape {A.shape}: expected finite "
                f"(na, {n}), one row per actuator"
            )
        na = A.shape[0]
        w = np.ones(na) if weights is None else np.asarray(weights, dtype=float)
        if w.shape != (na,) or not np.all(w > 0) or not np.all(np.isfinite(w)):
            raise ProblemError(
                f"{where}: split weights {np.asarray(weights).tolist()}: expected {na} "
                "finite positive numbers, one per actuator"
            )
        self.moments, self.weights = A, w
        M = A @ self.E
        self.M = M
        if reach is not None:  # under-actuated (issue 24): the reached part of Eᵀτ only
            Q = np.asarray(reach, dtype=float).reshape(d, -1)
            WM = (M @ Q) / w[:, None]
            C = WM @ np.linalg.solve((M @ Q).T @ WM, Q.T @ self.E.T)
        elif na == d:  # exactly actuated: the unique u = M⁻ᵀ Eᵀ τ (eq. 61)
            self._check_actuated(M, where)
            C = np.linalg.solve(M.T, self.E.T)
        else:  # redundant: Ŵ⁻¹M (MᵀŴ⁻¹M)⁻¹ Eᵀ (eqs. 64–73)
            self._check_actuated(M, where)
            WM = M / w[:, None]
            C = WM @ np.linalg.solve(M.T @ WM, self.E.T)
        self.C = C
        for arr in (self.moments, self.weights, self.M, self.C):
            arr.setflags(write=False)
        self.n_in, self.n_out = d, na
        self.n_torques = na
        self.tau_ext = None if tau_ext is None else np.asarray(tau_ext, dtype=float)
        self.threads = threads

    def _check_actuated(self, M, where) -> None:
        """ProblemError unless rank M = d: every reduced coordinate needs an actuator."""
        d = M.shape[1]
        if d == 0:
            return
        _, sv, Vt = np.linalg.svd(M)
        tol = PIVOT_TOL * max(1.0, sv.max(initial=0.0))
        rank = int(np.sum(sv > tol))
        if rank == d:
            return
        # joint motions that no actuator does work on: E times M's null space
        motion = self.E @ Vt[rank:].T
        big = np.abs(motion).max()
        joints = [self.model.joint_names[j] for j in np.flatnonzero(
            np.abs(motion).max(axis=1) > 1e-6 * big)]  # fmt: skip
        raise ProblemError(
            f"{where}: under-actuated: {M.shape[0]} actuators reach only {rank} of the "
            f"{d} coupled degrees of freedom; no actuator reaches the motion of joints "
            f"{joints}. Add actuators, or hold such joints fixed with [hold]"
        )

    def states(self, y, yd, ydd):
        """q, q̇, q̈ (Ns, n) of every joint from y, ẏ, ÿ (Ns, d)."""
        E = self.E
        return y @ E.T + self.c, yd @ E.T, ydd @ E.T

    def _reduce(self, dtau) -> np.ndarray:
        """(Ns, k, 3n) ↦ (Ns, k, 3d): right-multiplication by X = blockdiag(E, E, E)."""
        T, k, three_n = dtau.shape
        n = three_n // 3
        return (dtau.reshape(T, k, 3, n) @ self.E).reshape(T, k, 3 * self.n_in)

    def torques(self, y, yd, ydd) -> np.ndarray:
        """Actuator forces u (Ns, na)."""
        from lienewton.dynamics import fast

        tau = fast.inverse_dynamics(self.model, *self.states(y, yd, ydd), self.tau_ext,
                                    self.threads)  # fmt: skip
        return tau @ self.C.T

    value = torques

    def jacobian(self, y, yd, ydd):
        """u (Ns, na) and ∂u/∂z = C (∂τ/∂x) X (Ns, na, 3d), z = (y, ẏ, ÿ)."""
        from lienewton.dynamics import fast

        q, qd, qdd = self.states(y, yd, ydd)
        tau, dtau, _ = fast.run_kernel(self.model, q, qd, qdd, None, 1, self.threads, self.tau_ext)
        return tau @ self.C.T, self.C @ self._reduce(dtau)

    def second(self, y, yd, ydd, lam):
        """u, ∂u/∂z and Σ_k λ_k ∂²u_k/∂z² = Xᵀ (Σ_j λ̃_j ∂²τ_j/∂x²) X (Ns, 3d, 3d).

        λ (Ns, na); λ̃ = Cᵀλ (Ns, n) weighs the tree's torques, since u is linear in τ and
        x = (q, q̇, q̈) is affine in z: no other second-order term exists.
        """
        from lienewton.dynamics import fast

        q, qd, qdd = self.states(y, yd, ydd)
        lam_t = np.asarray(lam, dtype=float) @ self.C
        tau, dtau, H = fast.second_order(self.model, q, qd, qdd, lam_t, self.tau_ext,
                                         self.threads)  # fmt: skip
        Hz = self._reduce(np.swapaxes(self._reduce(H), 1, 2))
        Hz = 0.5 * (Hz + np.swapaxes(Hz, 1, 2))  # exact symmetry for the banded assembly
        return tau @ self.C.T, self.C @ self._reduce(dtau), Hz
