"""Loop closures (section III-C): constraint residuals, row selection, passive-joint solve.

The tree without its equality constraints is the paper's *reduced system*; each MJCF
``connect`` or ``weld`` closes a loop.  Residuals are expressed in body1's frame, so that
the directions a planar loop cannot move in stay fixed as the mechanism turns (a base yaw
would turn world-frame rows):

* connect: h = R₁ᵀ(a₂ − a₁), a₁, a₂ the world anchors on body1 and body2 (3 rows);
* weld: the same with a₂ the anchor on body2 and a₁ = p₁ + R₁ p_rel its target (MuJoCo's
  ``relpose`` position is that target in body1's frame), plus h_rot = ½ vee(E − Eᵀ),
  E = R₁ᵀR₂R_relᵀ (3 + 3 rows), as MuJoCo's weld.

Planar loops written as 3-D constraints give dependent rows; the independent ones are
picked once, at the reference pose, by QR with column pivoting of Jᵀ (never assumed).

With q split into independent joints y and dependent joints w (everything else, passive
or not), h(y, w) = 0 is solved for w by Newton's method, J_w = ∂h/∂w square and
nonsingular; then q̇ = G ẏ with G = [I; −J_w⁻¹ J_y] and q̈ = G ÿ + γ with
γ = [0; −J_w⁻¹ (J̇ q̇)] (the J̇q̇ of eqs. 83–86, computed here from the bodies' relative
acceleration at q̈ = 0).

The numpy residuals, Jacobians and J̇q̇ here fix the row selection and the joint split
at set-up and serve the checks (conditioning, assembly mode); the per-sample solve runs
compiled (:mod:`lienewton.dynamics.loop_kernel`, same formulas), and the numpy Taylor
coefficients are the oracle :mod:`lienewton.dynamics.loop_reference`.

Shapes: q (T, n); residuals (T, r); Jacobians (T, r, n).
"""

from __future__ import annotations

import itertools

import numpy as np
import scipy.linalg

from lienewton.dynamics.lie import Ad, bracket, exp_se3, skew
from lienewton.models.errors import LoopClosureError, ProblemError
from lienewton.models.model import Model

# Solve the loops to machine precision: derivative tests divide residuals by FD steps.
NEWTON_TOL = 1e-13
NEWTON_MAX_ITER = 50
# A selected-row Jacobian whose smallest singular value falls below this is singular.
SINGULAR_TOL = 1e-9
# Continuation sub-step: at most this change of any independent joint (rad or m) between
# two Newton solves, each started from the first-order prediction, so that coarse samples
# (a plot's few frames) stay in the assembly mode (measured: 7 samples over the rower's
# drive jumped to another branch without it).
MAX_CONTINUATION_STEP = 0.05


def _vee_skew_part(E):
    """½ vee(E − Eᵀ) for (..., 3, 3)."""
    return 0.5 * np.stack(
        [E[..., 2, 1] - E[..., 1, 2], E[..., 0, 2] - E[..., 2, 0], E[..., 1, 0] - E[..., 0, 1]],
        axis=-1,
    )


def kinematics(model: Model, q, qd=None):
    """World poses and space-frame screws of the joint frames, and optionally their twists.

    Args:
        q: (T, n); qd: optional (T, n).
    Returns:
        Tw (T, n, 4, 4) frame poses; S (T, n, 6) space screws (eq. 80's J_i = Ad S_i);
        and with qd: V (T, n, 6) space twists and A0 (T, n, 6) their time derivatives at
        q̈ = 0 (the velocity-product terms Σ ad_{V} S q̇ of eq. 83).
    """
    T, n = q.shape
    f = model.home[None] @ exp_se3(model.screw[None], q)
    Tw = np.empty((T, n, 4, 4))
    S = np.empty((T, n, 6))
    V = np.zeros((T, n, 6)) if qd is not None else None
    A0 = np.zeros((T, n, 6)) if qd is not None else None
    for k in range(n):
        p = model.parent[k]
        Tw[:, k] = f[:, k] if p < 0 else Tw[:, p] @ f[:, k]
        S[:, k] = np.einsum("tij,j->ti", Ad(Tw[:, k]), model.screw[k])
        if qd is not None:
            Vp = 0.0 if p < 0 else V[:, p]
            Ap = 0.0 if p < 0 else A0[:, p]
            V[:, k] = Vp + S[:, k] * qd[:, k, None]
            A0[:, k] = Ap + bracket(V[:, k], S[:, k]) * qd[:, k, None]
    return (Tw, S) if qd is None else (Tw, S, V, A0)


class LoopClosure:
    """The loop constraints of a model and the split into independent and dependent joints.

    Args:
        model: a model with equality ``connect``/``weld`` constraints (active ones are used).
        independent: indices of the d independent joints, in spline order; None picks
            the DOF-sized subset of ``candidates`` whose J_w is best conditioned at q_ref
            (the paper's note after eq. 46).
        q_ref: (n,) a pose where the loops are closed (the reference pose or a keyframe);
            it fixes the row selection and the assembly mode.
        candidates: joint indices to pick from when ``independent`` is None (the
            actuated joints); default all.
    Raises:
        ProblemError: the loops are not closed at q_ref, more independent joints are named
            than the mechanism has DOF, or they leave J_w singular.
    """

    def __init__(self, model: Model, independent, q_ref, candidates=None):
        self.model = model
        self.eqs = tuple(e for e in model.equalities if e.active)
        if not self.eqs:
            raise ProblemError(f"model {model.name!r}: no active loop closure")
        n = model.n
        # per loop: which joints move body1 and body2 (their chains to the root)
        self._moves = [
            (
                self._chain_mask(model.bodies[e.body1].frame),
                self._chain_mask(model.bodies[e.body2].frame),
            )
            for e in self.eqs
        ]
        names = model.joint_names
        q_ref = np.asarray(q_ref, dtype=float).reshape(1, n)
        h = self._residual_all(q_ref)[0]
        if np.linalg.norm(h) > 1e-8:
            raise ProblemError(
                f"model {model.name!r}: the loops are not closed at the reference pose "
                f"(residual {np.linalg.norm(h):.3g}); give a keyframe where they are"
            )
        J = self._jacobian_all(q_ref)[0]
        _, R, piv = scipy.linalg.qr(J.T, pivoting=True)
        diag = np.abs(np.diag(R)) if R.size else np.zeros(0)
        rank = int(np.sum(diag > 1e-9 * max(1.0, diag.max(initial=0.0))))
        self.rows = np.sort(piv[:rank])
        self.dof = n - rank
        if independent is None:
            independent = self._choose(J[self.rows], candidates)
        self.independent = np.asarray(independent, dtype=np.int64)
        mask = np.zeros(n, dtype=bool)
        mask[self.independent] = True
        self.dependent = np.flatnonzero(~mask)
        d = self.independent.size
        if d > self.dof:
            raise ProblemError(
                f"model {model.name!r}: {d} independent joints named "
                f"{[names[i] for i in self.independent]}, but the mechanism has only "
                f"{self.dof} DOF"
            )
        if d < self.dof:
            raise ProblemError(
                f"model {model.name!r}: {d} independent joints named, the mechanism has "
                f"{self.dof} DOF; name {self.dof} joints"
            )
        sv = np.linalg.svd(J[np.ix_(self.rows, self.dependent)], compute_uv=False)
        if sv.size and sv.min() < SINGULAR_TOL * max(1.0, sv.max()):
            raise ProblemError(
                f"model {model.name!r}: with independent joints "
                f"{[names[i] for i in self.independent]} the dependent joints' Jacobian J_w "
                f"is singular at the reference pose (σ_min = {sv.min():.3g}); choose another set"
            )
        self.q_ref = q_ref[0]
        self._compiled = None  # dynamics.loop_compiled.CompiledLoops, built on first solve

    def _choose(self, J, candidates):
        """The DOF-sized subset of ``candidates`` with the best-conditioned J_w at q_ref.

        Ties go to the first subset in the candidates' order; the set is fixed once, since
        splines over different independent sets are different trajectory families.
        """
        n, names = self.model.n, self.model.joint_names
        candidates = list(range(n) if candidates is None else candidates)
        best, best_s = None, 0.0
        for subset in itertools.combinations(candidates, self.dof):
            w = np.setdiff1d(np.arange(n), subset)
            s = np.linalg.svd(J[:, w], compute_uv=False)
            smin = s.min() / max(1.0, s.max()) if s.size else 1.0
            if smin > best_s + 1e-12:
                best, best_s = subset, smin
        if best is None or best_s < SINGULAR_TOL:
            raise ProblemError(
                f"model {self.model.name!r}: no {self.dof} of the actuated joints "
                f"{[names[i] for i in candidates]} leave a nonsingular J_w at the reference "
                "pose; the mechanism cannot be driven by them"
            )
        return list(best)

    # -- residuals and Jacobians over all rows ------------------------------------------

    def _bodies(self, Tw):
        """Body poses (T, nb, 4, 4) from frame poses."""
        out = []
        for b in self.model.bodies:
            out.append(
                np.broadcast_to(b.offset, Tw.shape[:1] + (4, 4))
                if b.frame < 0
                else Tw[:, b.frame] @ b.offset
            )
        return out

    def _residual_all(self, q):
        Tw, _ = kinematics(self.model, q)
        bodies = self._bodies(Tw)
        rows = []
        for e in self.eqs:
            T1, T2 = bodies[e.body1], bodies[e.body2]
            R1, a1, a2 = self._anchors(e, T1, T2)
            rows.append(np.einsum("tji,tj->ti", R1, a2 - a1))
            if e.type == "weld":
                rows.append(_vee_skew_part(self._weld_error(e, R1, T2)))
        return np.concatenate(rows, axis=1)

    def _chain_mask(self, frame) -> np.ndarray:
        """(n,) 1.0 on the joint frames from the root to ``frame`` (inclusive)."""
        c = np.zeros(self.model.n)
        while frame >= 0:
            c[frame] = 1.0
            frame = self.model.parent[frame]
        return c

    @staticmethod
    def _anchors(e, T1, T2):
        """R₁ and the world anchors a₁ (on body1, or the weld target) and a₂ (on body2)."""
        R1 = T1[:, :3, :3]
        local = e.anchor1 if e.type == "connect" else e.relpose[:3, 3]  # MuJoCo's relpose
        a1 = T1[:, :3, 3] + np.einsum("tij,j->ti", R1, local)
        a2 = T2[:, :3, 3] + np.einsum("tij,j->ti", T2[:, :3, :3], e.anchor2)
        return R1, a1, a2

    @staticmethod
    def _weld_error(e, R1, T2):
        """E = R₁ᵀR₂R_relᵀ, identity when the weld holds, (T, 3, 3)."""
        return np.swapaxes(R1, -1, -2) @ T2[:, :3, :3] @ e.relpose[:3, :3].T

    def _jacobian_all(self, q):
        """∂h/∂q (T, rows, n), from the space screws: a point p moves by ω_k × p + v_k."""
        Tw, S = kinematics(self.model, q)
        bodies = self._bodies(Tw)
        blocks = []
        for e, (c1, c2) in zip(self.eqs, self._moves, strict=True):
            T1, T2 = bodies[e.body1], bodies[e.body2]
            R1, a1, a2 = self._anchors(e, T1, T2)
            delta = a2 - a1
            w, v = S[..., :3], S[..., 3:]
            # point velocities per joint: ω × a + v, for the joints each anchor hangs from
            va1 = (np.cross(w, a1[:, None]) + v) * c1[:, None]
            va2 = (np.cross(w, a2[:, None]) + v) * c2[:, None]
            # d/dq_k of R₁ᵀΔ: R₁ᵀ(va2 − va1 − c1 ω × Δ)
            dpos = va2 - va1 - np.cross(w * c1[:, None], delta[:, None])
            blocks.append(np.einsum("tji,tkj->tik", R1, dpos))
            if e.type == "weld":
                E = self._weld_error(e, R1, T2)
                u = np.einsum("tji,tkj->tki", R1, w * (c2 - c1)[:, None])  # (T, n, 3)
                dE = skew(u) @ E[:, None]  # (T, n, 3, 3)
                blocks.append(np.swapaxes(_vee_skew_part(dE), 1, 2))
        return np.concatenate(blocks, axis=1)

    def _bias_all(self, q, qd):
        """J̇ q̇ (T, rows): ḧ at q̈ = 0, from relative accelerations in body1's frame."""
        Tw, S, V, A0 = kinematics(self.model, q, qd)
        bodies = self._bodies(Tw)
        out = []

        def motion(frame, point):
            if frame < 0:
                z = np.zeros_like(point)
                return z, z, z, z
            w, v = V[:, frame, :3], V[:, frame, 3:]
            al, a = A0[:, frame, :3], A0[:, frame, 3:]
            pdot = v + np.cross(w, point)
            return w, al, pdot, a + np.cross(al, point) + np.cross(w, pdot)

        for e in self.eqs:
            b1, b2 = self.model.bodies[e.body1], self.model.bodies[e.body2]
            T1, T2 = bodies[e.body1], bodies[e.body2]
            R1, a1, a2 = self._anchors(e, T1, T2)
            w1, al1, a1d, a1dd = motion(b1.frame, a1)
            w2, al2, a2d, a2dd = motion(b2.frame, a2)
            D, Dd, Ddd = a2 - a1, a2d - a1d, a2dd - a1dd
            # ḧ = R₁ᵀ(Δ̈ − α₁×Δ − 2ω₁×Δ̇ + ω₁×(ω₁×Δ))
            acc = Ddd - np.cross(al1, D) - 2 * np.cross(w1, Dd) + np.cross(w1, np.cross(w1, D))
            out.append(np.einsum("tji,tj->ti", R1, acc))
            if e.type == "weld":
                E = self._weld_error(e, R1, T2)
                u = np.einsum("tji,tj->ti", R1, w2 - w1)
                ud = np.einsum("tji,tj->ti", R1, al2 - al1 - np.cross(w1, w2 - w1))
                Ku = skew(u)
                Edd = skew(ud) @ E + Ku @ Ku @ E
                out.append(_vee_skew_part(Edd))
        return np.concatenate(out, axis=1)

    # -- the selected rows ---------------------------------------------------------------

    def residual(self, q) -> np.ndarray:
        """h(q), the independent rows, (T, r)."""
        return self._residual_all(q)[:, self.rows]

    def jacobian(self, q) -> np.ndarray:
        """∂h/∂q, (T, r, n)."""
        return self._jacobian_all(q)[:, self.rows]

    def bias(self, q, qd) -> np.ndarray:
        """J̇ q̇, (T, r)."""
        return self._bias_all(q, qd)[:, self.rows]

    def solve(self, y, w0=None, start=None, return_jacobian: bool = False):
        """Close the loops at every sample: q with q[:, independent] = y.

        Newton's method on h(y, w) = 0, one more step after ‖h‖ < NEWTON_TOL.  Without
        ``w0`` the samples are solved in time order (continuation): the straight path from
        ``start`` (default: the reference pose, hence its assembly mode) to the first
        sample and on from sample to sample is cut into sub-steps of at most
        MAX_CONTINUATION_STEP, each solved from the first-order prediction.  With ``w0``
        (T, n − d), all samples start from it at once.  Compiled
        (:mod:`lienewton.dynamics.loop_kernel`); tests/oracles.py holds the plain numpy
        transcription it is tested against.

        Args:
            y: (T, d) independent joint positions.
            w0: optional (T, n − d) starting guess for the dependent joints.
            start: optional (y, w) pair, (d,) and (n − d,), a closed pose where the
                continuation starts (default: the reference pose).
            return_jacobian: also return ∂h/∂q (T, r, n) at the solution.
        Returns:
            q (T, n), and J with ``return_jacobian``.
        Raises:
            LoopClosureError: naming the sample, the residual and the joints, when Newton
                does not converge or J_w is singular.
        """
        y = np.asarray(y, dtype=float)
        if start is None:
            y_first, first = self.q_ref[self.independent], self.q_ref[self.dependent]
        else:
            y_first, first = (np.asarray(a, dtype=float) for a in start)
        seq = w0 is None
        q, err, bad, J = self.compiled().newton(
            y, first[None] if seq else w0, seq, NEWTON_TOL, NEWTON_MAX_ITER,
            y_start=y_first, max_step=MAX_CONTINUATION_STEP,
        )  # fmt: skip
        if bad >= 0:
            names = [self.model.joint_names[i] for i in self.dependent]
            raise LoopClosureError(
                f"loop closure did not converge at sample {bad} (residual "
                f"{-1.0 - err[bad]:.3g} after at most {NEWTON_MAX_ITER} Newton steps, or "
                f"J_w singular); dependent joints {names}"
            )
        return (q, J) if return_jacobian else q

    def compiled(self):
        """The loop data in the compiled kernels' layout
        (:class:`lienewton.dynamics.loop_compiled.CompiledLoops`), built on first use."""
        if self._compiled is None:
            from lienewton.dynamics.loop_compiled import CompiledLoops

            self._compiled = CompiledLoops(self)
        return self._compiled

    def check_conditioning(self, q, Jw=None, mode_sign: float | None = None) -> np.ndarray:
        """σ_min of J_w at every sample, (T,); LoopClosureError where it collapses.

        ``Jw`` (T, r, r), if given, is J_w at q (saves recomputing it).  With ``mode_sign``
        (the sign of det J_w in the assembly mode, e.g. at the continuation's start), a
        sample where det J_w has the other sign is refused too: det J_w is continuous
        along the continuation path, so the path crossed a singular pose (det = 0) before
        that sample, even if no sample lies near it (a parallelogram passing its flat
        pose between two nodes; found by tests/reliability/test_numerical_edges.py).  A
        path that touches a singular pose and turns back between two samples keeps the
        sign and is not seen.
        """
        Jw = self.jacobian(q)[:, :, self.dependent] if Jw is None else Jw
        sv = np.linalg.svd(Jw, compute_uv=False)
        smin = sv.min(axis=1)
        names = [self.model.joint_names[i] for i in self.dependent]
        bad = np.flatnonzero(smin < SINGULAR_TOL * np.maximum(1.0, sv.max(axis=1)))
        if bad.size:
            raise LoopClosureError(
                f"loop closure: J_w singular at sample {bad[0]} (σ_min = {smin[bad[0]]:.3g}); "
                f"dependent joints {names}"
            )
        if mode_sign is not None:
            flipped = np.flatnonzero(np.sign(np.linalg.det(Jw)) != mode_sign)
            if flipped.size:
                raise LoopClosureError(
                    f"loop closure: det J_w changed sign before sample {flipped[0]}: the motion "
                    f"passes a singular pose of the loops there and leaves the start's "
                    f"assembly mode; dependent joints {names}"
                )
        return smin

    def mode_sign(self, y, w) -> float:
        """Sign of det J_w at the closed pose with independent joints y and dependent w."""
        q = np.empty((1, self.model.n))
        q[0, self.independent], q[0, self.dependent] = y, w
        return float(np.sign(np.linalg.det(self.jacobian(q)[0][:, self.dependent])))

    def velocity_map(self, q, J=None):
        """G = [I; −J_w⁻¹ J_y] (T, n, d), so that q̇ = G ẏ, and J_w⁻¹ (T, r, r), at closed
        poses q (J (T, r, n) if already known)."""
        J = self.jacobian(q) if J is None else J
        Jw_inv = np.linalg.inv(J[:, :, self.dependent])
        d = self.independent.size
        G = np.zeros((q.shape[0], self.model.n, d))
        G[:, self.independent] = np.eye(d)
        G[:, self.dependent] = -Jw_inv @ J[:, :, self.independent]
        return G, Jw_inv

    def velocities(self, q, yd):
        """q̇ = G ẏ, (T, n), and G (T, n, d)."""
        G = self.velocity_map(q)[0]
        return np.einsum("tnd,td->tn", G, yd), G
