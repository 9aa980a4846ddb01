"""Hard constraints of the transcription: rows on the stage outputs at node sets, and targets.

The solver-side seam is ``lienewton.solvers.constraints.Constraints`` (the shared spec:
lower ≤ c(x) ≤ upper, a sparse Jacobian with every row inside one span's window, the
Hessian Σ mult_i ∇²c_i banded like ∇²J, one-line row labels).  This module implements it
for a :class:`~lienewton.dynamics.objective.TrajectoryObjective`:

* :class:`NodeRows`: rows linear in the stage outputs o = (u, τ, q, q̇, q̈)
  (:mod:`lienewton.dynamics.outputs`), c_{s,r} = K_r · o_s + k0_r, imposed at every node
  s of a node set (:mod:`lienewton.dynamics.nodes`) — by default the cost's Gauss–Legendre
  nodes, since that is where the plan's forces are computed and checked (the replay's
  ``plan_limits`` looks at the same nodes).  The actuator and joint limits
  (:mod:`lienewton.dynamics.limits`) are such rows, and so is issue 24's τ_p = Nτ = 0 at
  a node set of its own.
* :class:`~lienewton.dynamics.targets.Target`: three equality rows per position or
  orientation at one chosen time.

Row order: the node-row groups (one per node set, the cost's first), node-major (all rows
of node 0, then of node 1, …), then the targets in their order.  Each row is in its own
units (N·m or N for forces; the actuator's ctrl units for ctrl rows; rad or m; rad/s or
m/s; m and rad for targets).

Derivatives.  A row at node s depends on z_s = (y, ẏ, ÿ)(t_s) = Z_s P_s, P_s the degree + 1
active control points, so

    ∂c_{s,r}/∂P_s = K_r (∂o/∂z) Z_s,    Σ_{s,r} μ_{s,r} ∇²c_{s,r} = Σ_s B_sᵀ [Σλ_s ∂²o/∂z²] B_s,

λ_s = Σ_r μ_{s,r} K_r: one contraction of the outputs per node with the multipliers as
weights, assembled by the same compiled banded kernel as ∇²J with unit weights
(:mod:`lienewton.dynamics.assembly`).  Every row's nonzeros lie in the window of its
span's (k+1)·d parameters, so Jcᵀ D Jc keeps the objective's bandwidth.

:meth:`TrajectoryConstraints.lagrangian` gives J, ∇J, c, Jc and obj_factor·∇²J +
Σ mult_i ∇²c_i in one stage pass at the cost's nodes (the cost's weights λ_J = ∂ℓ/∂u and
the rows' λ_s/ω_s add up before the pass) instead of a pass for ∇²J, one for Jc and one
for the rows' Hessian.

Checks for the validation (:meth:`TrajectoryConstraints.rows_at`,
:meth:`~TrajectoryConstraints.between_nodes`, :meth:`~TrajectoryConstraints.target_errors`):
a limit imposed at the nodes may be exceeded between them; ``between_nodes`` evaluates the
node rows on a grid ``factor`` times as fine and reports the largest excess over the
*limits* (without the ``[limits] margin`` that tightens the rows the solver sees).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse

from lienewton.dynamics.assembly import assemble_banded
from lienewton.dynamics.nodes import NodeSet, SplineSampling
from lienewton.dynamics.outputs import stage_outputs
from lienewton.dynamics.targets import Target
from lienewton.models.errors import LoopClosureError, ProblemError
from lienewton.solvers.banded import BandedHessian

__all__ = [
    "BetweenNodes",
    "ConstraintSpec",
    "NodeRows",
    "TrajectoryConstraints",
    "check_fixed_rows",
]


@dataclass(frozen=True)
class NodeRows:
    """Rows lower ≤ K o_s + k0 ≤ upper at every node s of a node set.

    Attributes:
        K: (r, no) coefficients on the stage outputs (:class:`OutputLayout` order).
        k0: (r,) constants.
        lower, upper: (r,) the bounds the solver imposes (±inf for a missing side,
            lower == upper for an equality); a ``[limits] margin`` is already applied.
        labels: (r,) one line each, without the time, e.g. "actuator 'a4' ctrl in
            [-2.9, 2.9]".
        limit_lower, limit_upper: (r,) the limits themselves, before the margin (for the
            between-node report); None: the same as lower, upper.
        nodes: the node set; None is the cost's Gauss–Legendre nodes.
    """

    K: np.ndarray
    k0: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    labels: tuple[str, ...]
    limit_lower: np.ndarray | None = None
    limit_upper: np.ndarray | None = None
    nodes: NodeSet | None = None

    def __post_init__(self) -> None:
        K = np.atleast_2d(np.asarray(self.K, dtype=float))
        r = K.shape[0]
        object.__setattr__(self, "K", K)
        for key in ("k0", "lower", "upper", "limit_lower", "limit_upper"):
            v = getattr(self, key)
            if v is None:
                v = self.lower if key == "limit_lower" else self.upper
            v = np.asarray(v, dtype=float).reshape(-1)
            if v.shape != (r,):
                raise ValueError(f"NodeRows.{key} has shape {v.shape}, expected ({r},)")
            object.__setattr__(self, key, v)
        if len(self.labels) != r:
            raise ValueError(f"NodeRows: {len(self.labels)} labels for {r} rows")

    @property
    def rows(self) -> int:
        return self.K.shape[0]

    @classmethod
    def stack(cls, parts: Sequence[NodeRows]) -> NodeRows:
        """One family of the rows of ``parts`` (all on the same node set)."""
        nodes = parts[0].nodes
        cat = lambda key: np.concatenate([getattr(p, key) for p in parts])  # noqa: E731
        return cls(np.concatenate([p.K for p in parts]), cat("k0"), cat("lower"), cat("upper"),
                   tuple(lab for p in parts for lab in p.labels), cat("limit_lower"),
                   cat("limit_upper"), nodes)  # fmt: skip


@dataclass(frozen=True)
class ConstraintSpec:
    """The hard constraints of a problem, as data: node rows and targets.

    Attributes:
        rows: families of :class:`NodeRows` (several may share a node set).
        targets: task-space targets.
    """

    rows: tuple[NodeRows, ...] = ()
    targets: tuple[Target, ...] = ()

    @property
    def empty(self) -> bool:
        """No row at all."""
        return not self.targets and all(r.rows == 0 for r in self.rows)


@dataclass(frozen=True)
class BetweenNodes:
    """The node rows on a fine grid: how far the plan leaves its limits between nodes.

    Attributes:
        times: (T,) the grid, s.
        excess: (T, R) max(limit_lower − c, c − limit_upper, 0) per grid time and row
            template (the limits without the margin), in the rows' units.
        labels: (R,) the row templates' labels.
        worst: the largest excess (0.0 when the plan stays within every limit).
        worst_label: the row and time of the largest excess ("" if none).
    """

    times: np.ndarray
    excess: np.ndarray
    labels: tuple[str, ...]
    worst: float = 0.0
    worst_label: str = ""


@dataclass
class _Group:
    """Node rows on one node set, with the spline there."""

    rows: NodeRows
    nodes: NodeSet
    sampling: SplineSampling
    cols: np.ndarray  # (Ns, L) parameter of each active control point, −1 if fixed
    offset: int
    on_cost: bool

    @property
    def size(self) -> int:
        return self.nodes.t.size * self.rows.rows


@dataclass
class _TargetBlock:
    target: Target
    sampling: SplineSampling
    cols: np.ndarray
    offset: int
    labels: tuple[str, ...] = field(default=())

    @property
    def size(self) -> int:
        return self.target.rows


class TrajectoryConstraints:
    """The constraints of a trajectory objective (module docstring); implements
    ``lienewton.solvers.constraints.Constraints``.

    Built by :class:`~lienewton.dynamics.objective.TrajectoryObjective` from its
    ``constraints`` argument (never attached afterwards).

    Args:
        obj: the objective (its spline, parameters and stage).
        spec: the rows and targets.

    Attributes:
        m: rows; lower, upper: (m,) bounds.
        outputs: the stage's :class:`~lienewton.dynamics.outputs.StageOutputs`.
    """

    def __init__(self, obj, spec: ConstraintSpec):
        self.obj = obj
        self.outputs = stage_outputs(obj.stage)
        self.layout = self.outputs.layout
        no = self.layout.size
        cost_nodes = NodeSet.from_quadrature(obj.quad)
        # one group per node set: the cost's first (it joins the cost's pass)
        by_set: dict[int, list[NodeRows]] = {}
        sets: dict[int, NodeSet | None] = {}
        for r in spec.rows:
            if r.rows == 0:
                continue
            if r.K.shape[1] != no:
                raise ValueError(f"NodeRows.K has {r.K.shape[1]} columns, expected {no}")
            key = 0 if r.nodes is None else id(r.nodes)
            by_set.setdefault(key, []).append(r)
            sets[key] = r.nodes
        keys = sorted(by_set, key=lambda k: k != 0)
        self.groups: list[_Group] = []
        offset = 0
        for key in keys:
            nodes = cost_nodes if sets[key] is None else sets[key]
            sampling = obj.sampling if sets[key] is None else SplineSampling(obj.spline, obj.d,
                                                                            nodes)  # fmt: skip
            rows = NodeRows.stack(by_set[key])
            g = _Group(rows, nodes, sampling, obj.parameter_of[sampling.gidx], offset, key == 0)
            self.groups.append(g)
            offset += g.size
        self.targets: list[_TargetBlock] = []
        for tg in spec.targets:
            nodes = NodeSet.at(obj.spline, [tg.time], tg.label)
            sampling = SplineSampling(obj.spline, obj.d, nodes)
            block = _TargetBlock(tg, sampling, obj.parameter_of[sampling.gidx], offset,
                                 tg.row_labels())  # fmt: skip
            self.targets.append(block)
            offset += block.size
        self.m = offset
        self._csr_pattern = None  # the Jacobian's pattern, fixed once known (_pattern)
        lo, hi = [], []
        for g in self.groups:
            lo.append(np.tile(g.rows.lower, g.nodes.t.size))
            hi.append(np.tile(g.rows.upper, g.nodes.t.size))
        for b in self.targets:
            v = b.target.bounds()
            lo.append(v)
            hi.append(v)
        self.lower = np.concatenate(lo) if lo else np.zeros(0)
        self.upper = np.concatenate(hi) if hi else np.zeros(0)
        for a in (self.lower, self.upper):
            a.setflags(write=False)

    # -- the seam -------------------------------------------------------------------------

    def label(self, i: int) -> str:
        """One line naming row i: what it limits, its bounds, and its time."""
        i = int(i)
        for g in self.groups:
            if g.offset <= i < g.offset + g.size:
                s, r = divmod(i - g.offset, g.rows.rows)
                return f"{g.rows.labels[r]} at t = {g.nodes.t[s]:.4g} s"
        for b in self.targets:
            if b.offset <= i < b.offset + b.size:
                return f"{b.labels[i - b.offset]} at t = {b.target.time:.4g} s"
        raise IndexError(f"constraint row {i}: expected 0 <= i < {self.m}")

    def values(self, x) -> np.ndarray:
        """c(x) (m,); NaN where the loops cannot close (the objective's f is +inf there)."""
        try:
            return self._values(self.obj.control_points(x))
        except LoopClosureError as e:
            self.obj.infeasible = str(e)
            return np.full(self.m, np.nan)

    def cost_and_values(self, x) -> tuple[float, np.ndarray]:
        """(J(x), c(x)) with one pass of the stage at the cost's nodes, where the objective's
        ``fun`` and :meth:`values` would make one each: the outputs there give J's
        integrand (their first ``nu`` columns, the stage's u) and the rows on those nodes.
        (+inf, NaN) where the loops cannot close. The reference is ``(obj.fun(x),
        values(x))`` (tests/test_constraints.py, ``check_constraint_derivatives``)."""
        obj = self.obj
        if not (self.groups and self.groups[0].on_cost):
            return obj.fun(x), self.values(x)
        C = obj.control_points(x)
        try:
            o = self.outputs.value(*obj.sampling.states(C))
            c = self._values(C, o)
        except LoopClosureError as e:
            obj.infeasible = str(e)
            return np.inf, np.full(self.m, np.nan)
        return obj.cost_of(o[:, : self.layout.nu], x), c

    def _values(self, C, cost_outputs=None) -> np.ndarray:
        """c (m,) at control points C; ``cost_outputs`` the outputs at the cost's nodes, if
        known. Raises LoopClosureError."""
        out = []
        for g in self.groups:
            o = cost_outputs if g.on_cost and cost_outputs is not None else \
                self.outputs.value(*g.sampling.states(C))  # fmt: skip
            out.append(self._rows(g, o).ravel())
        for b in self.targets:
            q = self._q(self.outputs.value(*b.sampling.states(C)))
            out.append(b.target.value(self.obj.stage.model, q)[0])
        return np.concatenate(out) if out else np.zeros(0)

    def jacobian(self, x) -> tuple[np.ndarray, scipy.sparse.csr_array]:
        """(c (m,), ∂c/∂x (m, N) CSR, each row within one span's window)."""
        try:
            c, Jc, _ = self._first_order(self.obj.control_points(x))
        except LoopClosureError as e:
            self.obj.infeasible = str(e)
            return np.full(self.m, np.nan), scipy.sparse.csr_array((self.m, self.obj.n))
        return c, Jc

    def _first_order(self, C):
        """(c (m,), ∂c/∂x CSR, the cost group's outputs and their derivatives (o, do) or
        None) at control points C, one first-order pass per node set. Raises
        LoopClosureError."""
        vals, blocks, cost = [], [], None
        for g in self.groups:
            o, do = self.outputs.jacobian(*g.sampling.states(C))
            if g.on_cost:
                cost = (o, do)
            vals.append(self._rows(g, o).ravel())
            blocks.append((g, self._row_jacobian(g, do)))
        for b in self.targets:
            c, Jz = self._target_jacobian(b, C)
            vals.append(c)
            blocks.append((b, Jz))
        return np.concatenate(vals), self._csr(blocks), cost

    def cost_gradient_and_jacobian(self, x):
        """(J, ∇J (N,), c (m,), ∂c/∂x (m, N) CSR) with one first-order pass of the stage at
        the cost's nodes, where the objective's ``grad`` and :meth:`jacobian` would make one
        each (the IPOPT adapter's gradient and Jacobian at one x). (+inf, NaN, NaN, empty)
        where the loops cannot close. The reference is ``(*obj.grad(x), *jacobian(x))``
        (tests/test_constraints.py, ``check_constraint_derivatives``)."""
        obj = self.obj
        if not (self.groups and self.groups[0].on_cost):
            return (*obj.grad(x), *self.jacobian(x))
        try:
            c, Jc, (o, do) = self._first_order(obj.control_points(x))
        except LoopClosureError as e:
            obj.infeasible = str(e)
            return (np.inf, np.full(obj.n, np.nan), np.full(self.m, np.nan),
                    scipy.sparse.csr_array((self.m, obj.n)))  # fmt: skip
        nu = self.layout.nu
        return (*obj.grad_of(o[:, :nu], do[:, :nu], x), c, Jc)

    def hessian(self, x, mult) -> BandedHessian:
        """Σ_i mult_i ∇²c_i(x) as a BandedHessian of the objective's bandwidth."""
        obj = self.obj
        mult = np.asarray(mult, dtype=float)
        C = obj.control_points(x)
        ab = np.zeros(obj._L * obj.spline.n_ctrl * obj.d)
        try:
            for g in self.groups:
                z = g.sampling.states(C)
                H = self.outputs.second(*z, self._weights(g, mult))[2]
                ab += self._assemble(g.sampling, H)
            for b in self.targets:
                ab += self._assemble(b.sampling, self._target_second(b, C, mult)[2])
        except LoopClosureError as e:
            obj.infeasible = str(e)
            return BandedHessian(np.full((obj.bandwidth + 1, obj.n), np.nan))
        return BandedHessian(obj.free_band(ab.reshape(obj._L, -1)))

    def lagrangian(self, x, mult, obj_factor: float = 1.0):
        """(J, ∇J, c, Jc, H), H = obj_factor·∇²J + Σ mult_i ∇²c_i, one pass at the cost's
        nodes (module docstring); J = +inf and NaN elsewhere if the loops cannot close."""
        obj = self.obj
        mult = np.asarray(mult, dtype=float)
        lay = self.layout
        d, m = obj.d, obj.spline.n_ctrl
        C = obj.control_points(x)
        z = obj.sampling.states(C)
        w = obj.quad.w
        try:
            u = obj.stage.value(*z)
            val, lam_c, curv = obj.cost.derivatives(u)
            lam = np.zeros((len(w), lay.size))
            lam[:, : lay.nu] = obj_factor * lam_c
            cost_group = self.groups[0] if self.groups and self.groups[0].on_cost else None
            if cost_group is not None:  # the rows' weights, per unit quadrature weight
                lam += self._weights(cost_group, mult) / w[:, None]
            o, do, H = self.outputs.second(*z, lam)
            vals, blocks = [], []
            ab_rows = np.zeros(obj._L * m * d)
            for g in self.groups:
                if g is cost_group:
                    og, dog = o, do
                else:
                    og, dog, Hg = self.outputs.second(*g.sampling.states(C),
                                                      self._weights(g, mult))  # fmt: skip
                    ab_rows += self._assemble(g.sampling, Hg)
                vals.append(self._rows(g, og).ravel())
                blocks.append((g, self._row_jacobian(g, dog)))
            for b in self.targets:
                c, Jz, Hb = self._target_second(b, C, mult)
                vals.append(c)
                blocks.append((b, Jz))
                ab_rows += self._assemble(b.sampling, Hb)
        except LoopClosureError as e:
            obj.infeasible = str(e)
            nan = np.full(obj.n, np.nan)
            return (np.inf, nan, np.full(self.m, np.nan), scipy.sparse.csr_array((self.m, obj.n)),
                    BandedHessian(np.full((obj.bandwidth + 1, obj.n), np.nan)))  # fmt: skip
        phi, dphi = obj.terminal_penalty(x)
        du = np.ascontiguousarray(do[:, : lay.nu])
        G, ab = assemble_banded(du, obj._b, w, lam_c, obj_factor * curv, H, d, obj._gidx,
                                obj._hidx, m * d, obj._L * m * d)  # fmt: skip
        ab = obj.add_terminal_curvature((ab + ab_rows).reshape(obj._L, m * d), obj_factor)
        f = float(w @ val) + phi
        c = np.concatenate(vals) if vals else np.zeros(0)
        return (f, obj.free_gradient(G + dphi), c, self._csr(blocks),
                BandedHessian(obj.free_band(ab)))  # fmt: skip

    # -- checks for validation and reports -----------------------------------------------

    @property
    def node_rows(self) -> tuple[tuple[NodeRows, NodeSet], ...]:
        """The node-row families, one per node set (stacked), with their nodes."""
        return tuple((g.rows, g.nodes) for g in self.groups)

    @property
    def target_list(self) -> tuple[Target, ...]:
        """The targets, in row order."""
        return tuple(b.target for b in self.targets)

    def rows_at(self, x, nodes: NodeSet) -> list[tuple[NodeRows, np.ndarray]]:
        """Every node-row group's values at other times: [(rows, c (Ns, r))], e.g. on a
        grid between the nodes.  Raises LoopClosureError where the loops cannot close."""
        C = self.obj.control_points(x)
        z = SplineSampling(self.obj.spline, self.obj.d, nodes).states(C)
        o = self.outputs.value(*z)
        return [(g.rows, o @ g.rows.K.T + g.rows.k0) for g in self.groups]

    def between_nodes(self, x, factor: int = 10) -> BetweenNodes:
        """The node rows on an even grid of factor × (cost nodes) + 1 times over [0, t_f]:
        the excess over the limits (without the margin) between the nodes."""
        n_nodes = self.obj.quad.t.size
        grid = NodeSet.grid(self.obj.spline, int(factor) * n_nodes + 1, "grid")
        parts = self.rows_at(x, grid)
        if not parts:
            return BetweenNodes(grid.t, np.zeros((grid.t.size, 0)), ())
        excess = np.concatenate([
            np.maximum(np.maximum(r.limit_lower - c, c - r.limit_upper), 0.0) for r, c in parts
        ], axis=1)  # fmt: skip
        labels = tuple(lab for r, _ in parts for lab in r.labels)
        worst = float(excess.max(initial=0.0))
        label = ""
        if worst > 0:
            s, r = np.unravel_index(int(np.argmax(excess)), excess.shape)
            label = f"{labels[r]} at t = {grid.t[s]:.4g} s"
        return BetweenNodes(grid.t, excess, labels, worst, label)

    def target_errors(self, x) -> list[tuple[Target, float, float]]:
        """[(target, ‖p − p*‖ m, orientation angle rad)] at each target's time (NaN for a
        part the target does not give)."""
        C = self.obj.control_points(x)
        out = []
        for b in self.targets:
            q = self._q(self.outputs.value(*b.sampling.states(C)))[0]
            out.append((b.target, *b.target.errors(self.obj.stage.model, q)))
        return out

    # -- pieces ---------------------------------------------------------------------------

    def _q(self, o) -> np.ndarray:
        lay = self.layout
        return o[:, lay.q(0) : lay.q(0) + lay.n]

    @staticmethod
    def _rows(g: _Group, o) -> np.ndarray:
        return o @ g.rows.K.T + g.rows.k0  # (Ns, r)

    def _weights(self, g: _Group, mult) -> np.ndarray:
        """λ_s = Σ_r μ_{s,r} K_r (Ns, no) of the group's multipliers."""
        mu = mult[g.offset : g.offset + g.size].reshape(g.nodes.t.size, g.rows.rows)
        return mu @ g.rows.K

    @staticmethod
    def _row_jacobian(g: _Group, do) -> np.ndarray:
        """∂c/∂z (Ns, r, 3d) from ∂o/∂z (Ns, no, 3d)."""
        return np.einsum("rk,skz->srz", g.rows.K, do)

    def _state(self, sampling: SplineSampling, C):
        z = sampling.states(C)
        o, do = self.outputs.jacobian(*z)
        lay = self.layout
        qs = slice(lay.q(0), lay.q(0) + lay.n)
        return z, o[:, qs], do[:, qs]

    def _target_jacobian(self, b: _TargetBlock, C):
        _, q, Xq = self._state(b.sampling, C)
        c, Jq = b.target.jacobian(self.obj.stage.model, q)
        return c[0], Jq @ Xq

    def _target_second(self, b: _TargetBlock, C, mult):
        """c (r,), ∂c/∂z (1, r, 3d) and Σ μ ∇²_z c (1, 3d, 3d)."""
        model = self.obj.stage.model
        z, q, Xq = self._state(b.sampling, C)
        mu = mult[b.offset : b.offset + b.size][None]
        c, Jq = b.target.jacobian(model, q)
        Hq = b.target.contraction(model, q, mu)
        H = np.swapaxes(Xq, 1, 2) @ Hq @ Xq
        if not getattr(self.outputs, "linear_states", False):  # the loop map's curvature
            lam = np.zeros((1, self.layout.size))
            lay = self.layout
            lam[:, lay.q(0) : lay.q(0) + lay.n] = np.einsum("trn,tr->tn", Jq, mu)
            H = H + self.outputs.second(*z, lam)[2]
        return c[0], Jq @ Xq, 0.5 * (H + np.swapaxes(H, 1, 2))

    def _assemble(self, sampling: SplineSampling, H) -> np.ndarray:
        """Σ_s B_sᵀ H_s B_s (unit weights) into flat (L·m·d,) band storage."""
        obj = self.obj
        Ns = H.shape[0]
        d, m = obj.d, obj.spline.n_ctrl
        zero = np.zeros((Ns, 1))
        _, ab = assemble_banded(np.zeros((Ns, 1, 3 * d)), sampling.b, np.ones(Ns), zero, zero,
                                H, d, sampling.gidx, sampling.hidx, m * d,
                                obj._L * m * d)  # fmt: skip
        return ab

    def _csr(self, blocks) -> scipy.sparse.csr_array:
        """The rows' ∂c/∂z (Ns, r, 3d) of each block, through Z_s, into one CSR (m, N).

        The pattern (each row's active parameters) does not depend on x: it is computed once
        (:meth:`_pattern`), and each call only sums the entries into its slots (a free end's
        two control points share one)."""
        if not blocks:
            return scipy.sparse.csr_array((self.m, self.obj.n))
        slot, indices, indptr, kept = self._pattern(blocks)
        data = np.concatenate([blk.sampling.to_control_points(Jz).reshape(-1)[keep]
                               for (blk, Jz), keep in zip(blocks, kept, strict=True)])  # fmt: skip
        values = np.bincount(slot, weights=data, minlength=indices.size)
        return scipy.sparse.csr_array((values, indices, indptr), shape=(self.m, self.obj.n))

    def _pattern(self, blocks):
        """(slot of every kept entry, CSR indices, CSR indptr, each block's kept entries as
        flat indices into its (Ns, r, L) derivative) of the Jacobian's pattern."""
        if self._csr_pattern is None:
            rows, cols, kept = [], [], []
            for blk, Jz in blocks:
                Ns, r, L = Jz.shape[0], Jz.shape[1], blk.cols.shape[1]
                ri = np.broadcast_to((blk.offset + np.arange(Ns * r)).reshape(Ns, r, 1),
                                     (Ns, r, L))  # fmt: skip
                ci = np.broadcast_to(blk.cols[:, None, :], (Ns, r, L))
                keep = ci >= 0
                rows.append(ri[keep])
                cols.append(ci[keep])
                kept.append(np.flatnonzero(keep))
            r, c = np.concatenate(rows), np.concatenate(cols)
            key, slot = np.unique(r * self.obj.n + c, return_inverse=True)
            indices = (key % self.obj.n).astype(np.int64)
            indptr = np.searchsorted(key // self.obj.n, np.arange(self.m + 1)).astype(np.int64)
            self._csr_pattern = (slot.ravel(), indices, indptr, tuple(kept))
        return self._csr_pattern


def check_fixed_rows(cons: TrajectoryConstraints, x0, where: str, ctol: float = 1e-6,
                     probes: int = 3, seed: int = 0) -> None:
    """Refuse a row that no free parameter moves and that it misses, naming the row.

    Such a row's derivative vanishes: a target at t = 0 (the start pose decides it), or at
    t_f with every joint of its chain in ``[end]``, or a coordinate its chain never changes
    (a planar arm's out-of-plane position).  A derivative can also vanish at one
    singular pose only, so a row counts as fixed when its Jacobian is zero at x0 and at
    ``probes`` random points around it (normal, 0.1 rad or m per parameter, seeded).

    Raises:
        ProblemError: ``"<where>: <row label>: <value> whatever the free control points ..."``.
    """
    c, J = cons.jacobian(x0)
    if not np.isfinite(c).all():
        return
    missed = (c < cons.lower - ctol) | (c > cons.upper + ctol)
    if not missed.any():
        return
    fixed = missed & (np.asarray(abs(J).max(axis=1).todense()).ravel() == 0)
    rng = np.random.default_rng(seed)
    for _ in range(probes):
        if not fixed.any():
            return
        _, Jp = cons.jacobian(x0 + 0.1 * rng.standard_normal(np.size(x0)))
        fixed &= np.asarray(abs(Jp).max(axis=1).todense()).ravel() == 0
    if fixed.any():
        i = int(np.flatnonzero(fixed)[0])
        raise ProblemError(
            f"{where}: {cons.label(i)}: the plan gives {c[i]:.6g} whatever its free control "
            "points (no free joint moves it: the start or end pose decides it, or its chain "
            "never changes it); expected a target the free joints can reach (leave the "
            "joints that should reach it out of [end])"
        )
