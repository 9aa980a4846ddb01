"""The minimum-torque objective J(P) (eq. 6), its gradient and exact Hessian (eqs. 8–9).

J(P) = ∫₀^{t_f} ℓ(u(t, P)) dt ≈ Σ_s ω_s ℓ(u_s), with ℓ(u) = Σ_k w_k u_k²
(+ an optional soft torque-limit penalty), where u are the actuated torques.

The objective is a chain of per-sample maps, each giving its value and derivatives to
the next by the chain rule:

    P ──(spline, linear)──> z_s = (y, ẏ, ÿ)(t_s) ──(stage)──> u_s ──(cost)──> ℓ_s

The spline map (:mod:`lienewton.dynamics.bspline`) is linear in the control points P;
the cost (:class:`TorqueCost`) is ℓ(u) with its gradient λ and curvature; the stage is
the one map that depends on the mechanism (a tree here, a closed chain in
:mod:`lienewton.dynamics.closed_chain`, a coupled tree in :mod:`lienewton.dynamics.coupled`).

The *stage* maps the independent coordinates to torques and gives its value,
Jacobian ∂u/∂z and the contraction Σ_k λ_k ∂²u_k/∂z²; for a tree it is the
inverse dynamics itself (:class:`TreeTorques`).  With λ = ∂ℓ/∂u the chain rule
gives (the printed eqs. 8–9 drop the 2 and W)

    ∇J   = Σ_s ω_s B_sᵀ (∂u/∂z)ᵀ λ_s,
    ∇²J  = Σ_s ω_s B_sᵀ [(∂u/∂z)ᵀ ℓ''(u) (∂u/∂z) + Σ_k λ_k ∂²u_k/∂z²] B_s,

and, because only degree + 1 basis functions are non-zero at t_s, each sample
touches a (k+1)d × (k+1)d block: ∇²J is banded with half-bandwidth (k+1)d − 1
in control-point-major order x = P[free].ravel(), and a Newton step costs O(N).

Boundary conditions (eqs. 3–4) hold exactly: p₁ = p₂ = q0, p_{m−1} = p_m = q_f,
and optionally a third control point per end fixes the end accelerations.  A joint
whose end a task-space target decides (not in ``[end]``) keeps p_{m−1} = p_m as one
free parameter, so it still ends at rest.

The cost is a :class:`~lienewton.dynamics.terms.TorqueCost` term on the stage's outputs;
hard constraints (actuator and joint limits at the nodes, targets) are a
:class:`~lienewton.dynamics.constraints.TrajectoryConstraints`, the objective's
``constraints`` field, built from the same stage outputs (:mod:`lienewton.dynamics.outputs`)
and assembled by the same banded kernel; without them ``constraints`` is None and nothing
here changes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from lienewton.dynamics import fast
from lienewton.dynamics.assembly import assemble_banded
from lienewton.dynamics.bspline import ClampedBSpline, Quadrature
from lienewton.dynamics.nodes import SplineSampling
from lienewton.dynamics.terms import DEFAULT_LIMIT_WEIGHT, TorqueCost
from lienewton.models.arrays import real_array
from lienewton.models.errors import InputError, LoopClosureError, ProblemError
from lienewton.models.model import Model
from lienewton.solvers.banded import BandedHessian

if TYPE_CHECKING:
    from lienewton.dynamics.constraints import ConstraintSpec, TrajectoryConstraints

__all__ = ["DEFAULT_LIMIT_WEIGHT", "TorqueCost", "TrajectoryObjective", "TreeTorques"]


class Stage(Protocol):
    """What :class:`TrajectoryObjective` needs of a stage, the map from the independent
    joints' (y, ẏ, ÿ) at the nodes to the outputs the cost weighs: :class:`TreeTorques`,
    ``dynamics.coupled.CoupledTreeTorques`` and ``dynamics.closed_chain.ClosedChainTorques``
    implement it (eqs. 21–25 and 53–60 for a tree; the reduced system for a closed chain).

    Attributes:
        n_in: d, the independent joints.
        n_out: nu, the outputs per node (the torques, then any soft-range outputs).
    """

    n_in: int
    n_out: int

    def value(self, q, qd, qdd) -> np.ndarray:
        """u (Ns, nu) for (Ns, d) arrays."""
        ...

    def jacobian(self, q, qd, qdd) -> tuple[np.ndarray, np.ndarray]:
        """u (Ns, nu) and ∂u/∂z (Ns, nu, 3d)."""
        ...

    def second(self, q, qd, qdd, lam) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """u, ∂u/∂z and Σ_k λ_k ∂²u_k/∂z² (Ns, 3d, 3d) for λ (Ns, nu)."""
        ...


@runtime_checkable
class WeightedStage(Protocol):
    """A stage that also computes :meth:`Stage.second` with λ = 2Wu in one pass (the
    quadratic effort's Hessian without u beforehand): a tree's."""

    def second_weighted(self, q, qd, qdd, weights) -> tuple[np.ndarray, np.ndarray,
                                                             np.ndarray]:  # fmt: skip
        """u, ∂u/∂z and Σ_k 2 w_k u_k ∂²u_k/∂z²."""
        ...


class TreeTorques:
    """Stage for a kinematic tree: u = τ = ID(q, q̇, q̈) − τ_ext (eqs. 21–25, 53–60).

    Attributes:
        model: the tree; every joint is independent and actuated.
        tau_ext: (n,) constant external joint torques, N·m or N.
    """

    def __init__(self, model: Model, tau_ext=None, threads: int | None = None):
        self.model = model
        self.n_in = self.n_out = model.n
        self.tau_ext = None if tau_ext is None else np.asarray(tau_ext, dtype=float)
        self.threads = threads

    def value(self, q, qd, qdd) -> np.ndarray:
        """u (Ns, n)."""
        return fast.inverse_dynamics(self.model, q, qd, qdd, self.tau_ext, self.threads)

    def jacobian(self, q, qd, qdd):
        """u (Ns, n) and ∂u/∂z (Ns, n, 3n)."""
        tau, dtau, _ = fast.run_kernel(self.model, q, qd, qdd, None, 1, self.threads, self.tau_ext)
        return tau, dtau

    def second(self, q, qd, qdd, lam):
        """u, ∂u/∂z and Σ_k λ_k ∂²u_k/∂z² (Ns, 3n, 3n)."""
        return fast.second_order(self.model, q, qd, qdd, lam, self.tau_ext, self.threads)

    def second_weighted(self, q, qd, qdd, weights):
        """As :meth:`second` with λ = 2Wu, in one pass (no u needed beforehand)."""
        return fast.second_order_weighted(
            self.model, q, qd, qdd, weights, self.tau_ext, self.threads
        )


def fixed_ends(fix_acceleration: bool, terminal: bool) -> tuple[int, int]:
    """(control points fixed at the start, at the end): p₁ = p₂ = q0 and p_{m−1} = p_m = q_f
    (eq. 5: the motion starts and ends at rest), the third ones too with
    ``fix_acceleration``; a terminal penalty (``terminal``) frees the end."""
    nfix = 3 if fix_acceleration else 2
    return nfix, 0 if terminal else nfix


class TrajectoryObjective:
    """J over the free B-spline control points; implements ``lienewton.solvers.Objective``.

    Args:
        stage: a :class:`Stage`: maps (y, ẏ, ÿ) of the d independent joints to nu torques
            (:class:`TreeTorques` for a tree).
        spline: the clamped basis, shared by all joints.
        quad: quadrature nodes on the spline's spans.
        q0, qf: (d,) start and end poses, rad or m.
        cost: the per-sample cost ℓ(u).
        fix_acceleration: also fix the end accelerations (a third control
            point at each end), to ``a0`` and ``af`` (default 0).
        terminal: optional (ρ_q, ρ_v) of a terminal penalty (eq. 2's Φ)
            Φ = Σ_j ρ_q (q_j(t_f) − q_f,j)² + ρ_v q̇_j(t_f)²; the end control
            points are then free instead of fixed, so the end pose is reached
            only approximately.
        lower, upper: (d,) control-point bounds (eq. 7); ±inf for none.
        x0: (N,) initial guess; default spaces the free control points of
            each joint evenly between q0 and q_f.
        joint_names: names of the d independent joints, for messages.
        free_end: optional (d,) bool, the joints whose end pose is free (a target decides
            it): their last two control points are one free parameter, p_{m−1} = p_m, so
            the motion still ends at rest (q̇(t_f) = 0) wherever it ends; their q_f is
            not used.  x is then (P[n_fixed_start : m − 2].ravel(), e) with e the free
            ends, still banded (e_j is within (k+1)d − 1 of every parameter it couples
            to).  Not with ``terminal`` or ``fix_acceleration``.
        constraints: optional :class:`~lienewton.dynamics.constraints.ConstraintSpec`,
            the hard constraints (node rows on the stage outputs, targets); the objective
            then has :attr:`constraints` (the ``lienewton.solvers.constraints`` seam) and
            :meth:`lagrangian_hess`.  None: unconstrained, ``constraints`` is None and the
            solvers take the unconstrained path.
    """

    constraints: TrajectoryConstraints | None

    def __init__(
        self,
        stage: Stage,
        spline: ClampedBSpline,
        quad: Quadrature,
        q0,
        qf,
        cost: TorqueCost,
        *,
        fix_acceleration: bool = False,
        terminal: tuple[float, float] | None = None,
        a0=None,
        af=None,
        lower=None,
        upper=None,
        x0=None,
        joint_names: tuple[str, ...] | None = None,
        free_end=None,
        constraints: ConstraintSpec | None = None,
    ):
        d = stage.n_in
        k, m = spline.degree, spline.n_ctrl
        self.stage, self.spline, self.quad, self.cost = stage, spline, quad, cost
        self.d = d
        self.joint_names = joint_names or tuple(f"joint{j}" for j in range(d))
        q0 = np.asarray(q0, dtype=float).reshape(d)
        free = np.zeros(d, bool) if free_end is None else np.asarray(free_end, bool).reshape(d)
        # a free end's q_f is not used: q0 keeps every array finite (templates, reports)
        qf = np.where(free, q0, np.asarray(qf, dtype=float).reshape(d))
        self.q0, self.qf = q0, qf
        self.free_end = np.flatnonzero(free)
        if self.free_end.size and (terminal is not None or fix_acceleration):
            raise ProblemError(
                f"joints {[self.joint_names[j] for j in self.free_end]} have a free end "
                "(not in [end]); expected no [terminal] penalty and no fix_acceleration with "
                "free ends (give every joint an end pose)"
            )
        nfix, nend = fixed_ends(fix_acceleration, terminal is not None)
        if fix_acceleration and k < 2:
            raise ProblemError("fix_acceleration needs a spline degree >= 2")
        if terminal is not None and fix_acceleration:
            raise ProblemError(
                "a terminal penalty frees the end, so fix_acceleration cannot fix it"
            )
        if m < nfix + nend + 1:
            raise ProblemError(
                f"spline control points: got {m}, expected at least {nfix + nend + 1} "
                f"({nfix} fixed at the start, {nend} at the end, and one free)"
            )
        self.n_fixed_start, self.n_fixed_end = nfix, nend
        # fixed control points: velocities vanish at the ends; accelerations as given
        template = np.zeros((m, d))
        template[:2], template[-2:] = q0, qf
        if fix_acceleration:
            B2 = spline.basis(np.array([0.0, spline.t_f]), 2)
            a0 = np.zeros(d) if a0 is None else np.asarray(a0, dtype=float)
            af = np.zeros(d) if af is None else np.asarray(af, dtype=float)
            template[2] = (a0 - (B2[0, 0] + B2[0, 1]) * q0) / B2[0, 2]
            template[-3] = (af - (B2[1, -1] + B2[1, -2]) * qf) / B2[1, -3]
        self.template = template
        # Φ on the end state: rows e = B(t_f), b = Ḃ(t_f); P = 2ρ_q eeᵀ + 2ρ_v bbᵀ
        self.terminal = None
        if terminal is not None:
            rq, rv = (float(r) for r in terminal)
            if not (rq > 0 and rv >= 0 and np.isfinite(rq) and np.isfinite(rv)):
                raise ProblemError(
                    f"terminal penalty weights: got {terminal}, expected ρ_q > 0 and ρ_v >= 0"
                )
            e = spline.basis(np.array([spline.t_f]), 0)[0]
            b = spline.basis(np.array([spline.t_f]), 1)[0]
            with np.errstate(over="ignore"):
                P = 2 * rq * np.outer(e, e) + 2 * rv * np.outer(b, b)
            if not np.isfinite(P).all():  # fuzzed ρ = 1e308: ∇²J would be inf at every x
                raise ProblemError(
                    f"terminal penalty weights: got {terminal}, expected weights whose "
                    "curvature 2ρ(basis at t_f)² is finite"
                )
            self.terminal = (rq, rv, e, b, P)
        nfree = m - nfix - nend
        nF = self.free_end.size
        self.n_regular = nfree * d
        self.n = nfree * d + nF
        self._x_shape = (self.n,)  # control_points' check of x
        self.bandwidth = min((k + 1) * d - 1, self.n - 1)
        lo = np.full(d, -np.inf) if lower is None else np.asarray(lower, dtype=float)
        hi = np.full(d, np.inf) if upper is None else np.asarray(upper, dtype=float)
        self.lower, self.upper = np.tile(lo, nfree), np.tile(hi, nfree)
        if nF:  # a free end stays within the joint's bounds, as every control point
            self.lower = np.concatenate([self.lower, lo[self.free_end]])
            self.upper = np.concatenate([self.upper, hi[self.free_end]])
        if x0 is None:
            s = np.arange(1, nfree + 1)[:, None] / (nfree + (1 if nend else 0))
            x0 = (q0 + s * (qf - q0)).ravel()
            if nF:  # a free-end joint starts held at q0, its end there too
                x0 = np.concatenate([x0, q0[self.free_end]])
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.n,):
            raise ProblemError(f"initial guess: shape {x0.shape}, expected ({self.n},)")
        self.x0 = x0

        # Z_s maps the (k+1)·d active control points to z_s = (y, ẏ, ÿ)(t_s):
        # Z[s, a·d + j, l·d + j] = B^(a)_{first_s + l}(t_s), a = 0, 1, 2 (dynamics.nodes).
        self.sampling = SplineSampling(spline, d, quad)
        self._Z, self._b, self._cols = self.sampling.Z, self.sampling.b, self.sampling.cols
        self._gidx, self._hidx, self._L = self.sampling.gidx, self.sampling.hidx, self.sampling.L
        # the free parameter of every control point (m·d,), −1 where it is fixed
        var = np.full(m * d, -1, dtype=np.int64)
        var[nfix * d : (m - nend) * d] = np.arange(nfree * d)
        for i, j in enumerate(self.free_end):
            var[(m - 2) * d + j] = var[(m - 1) * d + j] = nfree * d + i
        self.parameter_of = var
        self.parameter_of.setflags(write=False)
        if constraints is None:
            self.constraints = None
        else:
            from lienewton.dynamics.constraints import TrajectoryConstraints

            self.constraints = TrajectoryConstraints(self, constraints)

    # -- spline -------------------------------------------------------------------------

    def control_points(self, x) -> np.ndarray:
        """All control points (m, d), fixed ones included, from the free x (N,): a float
        array, or ints, lists and tuples of real numbers; another shape or dtype raises
        InputError (every evaluation enters here: one type, shape and dtype test)."""
        if x.__class__ is not np.ndarray or x.shape != self._x_shape or x.dtype.kind != "f":
            x = self._checked(x)
        C = self.template.copy()
        m = self.spline.n_ctrl
        if not self.free_end.size:
            C[self.n_fixed_start : m - self.n_fixed_end] = np.reshape(x, (-1, self.d))
            return C
        x = np.asarray(x)
        C[self.n_fixed_start : m - self.n_fixed_end] = np.reshape(x[: self.n_regular],
                                                                  (-1, self.d))  # fmt: skip
        C[m - 2, self.free_end] = C[m - 1, self.free_end] = x[self.n_regular :]
        return C

    def _checked(self, x) -> np.ndarray:
        """x as a float (N,) array, or InputError naming x (nothing flattened, no strings,
        no bool)."""
        a = real_array(x, "x", f"({self.n},) real numbers", InputError)
        if a.shape != self._x_shape:
            raise InputError(f"x: got shape {a.shape}, expected ({self.n},)")
        return a

    def parameters(self, C) -> np.ndarray:
        """The free x (N,) of all control points C (m, d): :meth:`control_points`' inverse
        (the fixed ones are not read)."""
        C = np.asarray(C, dtype=float)
        m = self.spline.n_ctrl
        x = C[self.n_fixed_start : m - self.n_fixed_end].ravel()
        return np.concatenate([x, C[m - 1, self.free_end]]) if self.free_end.size else x

    def fixed_mask(self) -> np.ndarray:
        """(m, d) bool: the control points that are not free parameters (a free end's
        last two points are one parameter, so they count as free)."""
        return (self.parameter_of < 0).reshape(self.spline.n_ctrl, self.d)

    def free_gradient(self, G) -> np.ndarray:
        """∂/∂x (N,) from a gradient over all control points G (m·d,)."""
        d, m = self.d, self.spline.n_ctrl
        g = G[self.n_fixed_start * d : (m - self.n_fixed_end) * d]
        if not self.free_end.size:
            return g
        F = self.free_end
        return np.concatenate([g, G[(m - 2) * d + F] + G[(m - 1) * d + F]])

    def free_band(self, ab) -> np.ndarray:
        """The lower band (bandwidth + 1, N) over x of a Hessian over all control points,
        given as its lower band ab (L, m·d) (ab[r, c] = H[c + r, c]).

        With free ends x = T p: the band of Tᵀ H T, whose rows and columns of a free end e_j
        add those of its two control points."""
        d, m = self.d, self.spline.n_ctrl
        lo, hi = self.n_fixed_start * d, (m - self.n_fixed_end) * d
        out = ab[: self.bandwidth + 1, lo:hi].copy()
        nreg = hi - lo
        for r in range(1, self.bandwidth + 1):
            out[r, nreg - r :] = 0.0  # couplings to fixed control points
        if not self.free_end.size:
            return out
        L, bw, F = ab.shape[0], self.bandwidth, self.free_end

        def H(rows, cols):  # full-Hessian entries H[rows, cols], rows ≥ cols, from the band
            off = rows - cols
            ok = (off >= 0) & (off < L)
            return np.where(ok, ab[np.where(ok, off, 0), cols], 0.0)

        band = np.zeros((bw + 1, self.n))
        band[:, :nreg] = out
        ends = np.stack([(m - 2) * d + F, (m - 1) * d + F])  # (2, nF) rows of each e_i
        for i in range(F.size):
            col = nreg + i
            # e_i against the regular parameters c within the band
            c = np.arange(max(0, col - bw), nreg)
            band[col - c, c] = H(ends[0, i], lo + c) + H(ends[1, i], lo + c)
            # e_i against e_l, l ≤ i: the four blocks of the two tied points
            for l_ in range(i + 1):
                a, b = ends[:, i][:, None], ends[:, l_][None, :]
                hi_, lo_ = np.maximum(a, b), np.minimum(a, b)
                band[i - l_, nreg + l_] = H(hi_, lo_).sum()
        return band

    def states(self, x):
        """y, ẏ, ÿ at the quadrature nodes, each (Ns, d)."""
        local = self.control_points(x)[self._cols].reshape(len(self._cols), -1, 1)
        z = (self._Z @ local).reshape(-1, 3, self.d)
        return z[:, 0], z[:, 1], z[:, 2]

    def trajectory(self, x, t):
        """y, ẏ, ÿ at times t (T,), each (T, d)."""
        C = self.control_points(x)
        return tuple(self.spline.basis(t, nu) @ C for nu in range(3))

    def joint_states(self, x, t):
        """q, q̇, q̈ of every joint of the model at times t, each (T, n): the spline itself
        for a tree, the loops solved for a closed chain (its stage's ``states``)."""
        z = self.trajectory(x, t)
        states = getattr(self.stage, "states", None)
        return z if states is None else states(*z)[:3]

    def torques(self, x, t) -> np.ndarray:
        """Actuated torques u at times t, (T, nu) (a stage's other outputs left out)."""
        return getattr(self.stage, "torques", self.stage.value)(*self.trajectory(x, t))

    # -- objective ----------------------------------------------------------------------

    # the last loop-closure failure met (a reason for a run that ends non-finite)
    infeasible: str = ""

    def fun(self, x) -> float:
        """J(x); +inf where a loop closure fails (the line search then backtracks; the
        failure's message is kept in :attr:`infeasible`)."""
        try:
            u = self.stage.value(*self.states(x))
        except LoopClosureError as e:
            self.infeasible = str(e)
            return np.inf
        return self.cost_of(u, x)

    def cost_of(self, u, x) -> float:
        """J from the stage outputs u (Ns, nu) at the cost's nodes: the quadrature of the
        cost's integrand plus the terminal penalty at x."""
        return float(self.quad.w @ self.cost.value(u)) + self.terminal_penalty(x)[0]

    def terminal_penalty(self, x):
        """Φ and its gradient over all control points, (m·d,); zero without a penalty."""
        if self.terminal is None:
            return 0.0, 0.0
        rq, rv, e, b, _ = self.terminal
        C = self.control_points(x)
        pos, vel = e @ C - self.qf, b @ C
        phi = rq * float(pos @ pos) + rv * float(vel @ vel)
        return phi, (2 * rq * np.outer(e, pos) + 2 * rv * np.outer(b, vel)).ravel()

    def _gradient(self, Ju, lam, extra=0.0):
        """∇J from per-sample ∂u/∂(active control points) Ju (Ns, nu, L) and λ (Ns, nu)."""
        contrib = self.quad.w[:, None] * (lam[:, None, :] @ Ju)[:, 0]  # (Ns, L)
        m, d = self.spline.n_ctrl, self.d
        G = np.bincount(self._gidx.ravel(), contrib.ravel(), minlength=m * d) + extra
        return self.free_gradient(G)

    def grad(self, x):
        """(J, ∇J)."""
        try:
            u, du = self.stage.jacobian(*self.states(x))
        except LoopClosureError as e:
            self.infeasible = str(e)
            return np.inf, np.full(self.n, np.nan)
        return self.grad_of(u, du, x)

    def grad_of(self, u, du, x):
        """(J, ∇J) from the stage outputs u (Ns, nu) at the cost's nodes and their
        derivatives du (Ns, nu, 3d), and the terminal penalty at x."""
        val, lam, _ = self.cost.derivatives(u)
        phi, dphi = self.terminal_penalty(x)
        return float(self.quad.w @ val) + phi, self._gradient(du @ self._Z, lam, dphi)

    def assemble(self, du, lam, curv, Hc, dphi):
        """∇J over the free control points (N,) and the lower band of ∇²J over all of them,
        flat (L·m·d,), from the per-sample stage derivatives: du (Ns, nu, 3d), λ and ℓ''
        (Ns, nu), Hc (Ns, 3d, 3d) or None (Gauss–Newton), dphi the penalty's gradient.

        Compiled (:mod:`lienewton.dynamics.assembly`); tests/oracles.py holds the plain
        numpy sums it is tested against.
        """
        d, m = self.d, self.spline.n_ctrl
        G, ab = assemble_banded(du, self._b, self.quad.w, lam, curv, Hc, d, self._gidx,
                                self._hidx, m * d, self._L * m * d)  # fmt: skip
        return self.free_gradient(G + dphi), ab

    def hess(self, x, gauss_newton: bool = False):
        """(J, ∇J, ∇²J) with ∇²J a :class:`BandedHessian`.

        With ``gauss_newton`` the Σ λ_k ∂²u_k term is dropped, leaving
        2∫(∂u)ᵀW(∂u) dt (plus the penalty's curvature).
        """
        if gauss_newton is not False and gauss_newton is not True:
            if not isinstance(gauss_newton, np.bool_):
                raise InputError(f"gauss_newton: got {gauss_newton!r}, expected True or False")
            gauss_newton = bool(gauss_newton)
        d, m = self.d, self.spline.n_ctrl
        z = self.states(x)
        try:
            if gauss_newton:
                u, du = self.stage.jacobian(*z)
                val, lam, curv = self.cost.derivatives(u)
            elif self.cost.quadratic and isinstance(self.stage, WeightedStage):
                # λ = 2Wu depends on u: the stage computes both in one pass
                u, du, Hc = self.stage.second_weighted(*z, self.cost.weights)
                val, lam, curv = self.cost.derivatives(u)
            else:
                val, lam, curv = self.cost.derivatives(self.stage.value(*z))
                u, du, Hc = self.stage.second(*z, lam)
        except LoopClosureError as e:
            self.infeasible = str(e)
            nan = np.full(self.n, np.nan)
            return np.inf, nan, BandedHessian(np.full((self.bandwidth + 1, self.n), np.nan))
        phi, dphi = self.terminal_penalty(x)
        g, ab = self.assemble(du, lam, curv, None if gauss_newton else Hc, dphi)
        ab = self.add_terminal_curvature(ab.reshape(self._L, m * d))
        return float(self.quad.w @ val) + phi, g, BandedHessian(self.free_band(ab))

    def add_terminal_curvature(self, ab, factor: float = 1.0) -> np.ndarray:
        """ab (L, m·d) with factor · ∇²Φ added (∇²Φ = P ⊗ I_d on the last two control
        points); unchanged without a terminal penalty."""
        if self.terminal is None:
            return ab
        d, m = self.d, self.spline.n_ctrl
        P = self.terminal[4] if factor == 1.0 else factor * self.terminal[4]
        for i in (m - 2, m - 1):
            for i2 in range(m - 2, i + 1):
                ab[(i - i2) * d, i2 * d : (i2 + 1) * d] += P[i, i2]
        return ab

    def fun_and_values(self, x) -> tuple[float, np.ndarray]:
        """(J(x), c(x)) in one pass of the stage at the cost's nodes (the
        ``lienewton.solvers.constraints`` fast path for a line search's trial points; the
        constraints' :meth:`~lienewton.dynamics.constraints.TrajectoryConstraints.cost_and_values`).
        Unconstrained: (J(x), an empty c)."""
        if self.constraints is None:
            return self.fun(x), np.zeros(0)
        return self.constraints.cost_and_values(x)

    def grad_and_jacobian(self, x):
        """(J, ∇J, c, Jc) in one first-order pass of the stage at the cost's nodes (the
        IPOPT adapter's fast path; the constraints'
        :meth:`~lienewton.dynamics.constraints.TrajectoryConstraints.cost_gradient_and_jacobian`).
        Unconstrained: (J, ∇J, an empty c, an empty (0, N) Jc)."""
        if self.constraints is None:
            import scipy.sparse

            return (*self.grad(x), np.zeros(0), scipy.sparse.csr_array((0, self.n)))
        return self.constraints.cost_gradient_and_jacobian(x)

    def lagrangian_hess(self, x, mult, obj_factor: float = 1.0):
        """(J, ∇J, c, Jc, H) with H = obj_factor·∇²J + Σ_i mult_i ∇²c_i in one pass of the
        stage (the ``lienewton.solvers.constraints`` fast path; the constraints'
        :meth:`~lienewton.dynamics.constraints.TrajectoryConstraints.lagrangian`).

        Args:
            x: (N,) parameters.
            mult: (m,) multipliers, L = J + multᵀc.
            obj_factor: the weight of ∇²J in H.
        """
        if self.constraints is None:  # no rows: H is obj_factor ∇²J
            import scipy.sparse

            f, g, H = self.hess(x)
            H = H if obj_factor == 1.0 else BandedHessian(obj_factor * H.ab)
            return f, g, np.zeros(0), scipy.sparse.csr_array((0, self.n)), H
        return self.constraints.lagrangian(x, mult, obj_factor)
