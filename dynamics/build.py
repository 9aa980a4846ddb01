"""Problem -> objective: the one composition step from a problem file to what a solver runs.

:func:`build` turns a :class:`lienewton.models.problem.Problem` (plain data, file units)
into a :class:`lienewton.dynamics.objective.TrajectoryObjective`, in named steps:

1. the model (:func:`_load_model`), the ``[hold]`` couplings (:func:`_holds`) and the
   actuation, the moment matrix A of the cost's forces (:func:`_actuation`);
2. the structure: a closed chain (:func:`_closed_chain`), a tree with couplings
   (:func:`_couplings`) or a plain tree, and its independent joints (:func:`_structure`);
3. the end poses (:func:`_end_poses`: ``[end]`` may leave out a passive joint or one a
   target's frame moves with, :func:`_target_joints`), the keys that would name a joint
   ``[hold]`` keeps still refused (:func:`_check_still`), the force weights and soft limits
   (:func:`_force_terms`), the external torques (:func:`_external_torques`), the
   control-point bounds (:func:`_bounds`);
4. the spline and its quadrature (:func:`_spline`), the initial guess
   (:func:`_initial_guess`);
5. the stage (what maps a trajectory to the outputs u the cost weighs) and the cost
   (:func:`_stage_and_cost`);
6. the hard constraints (:func:`_constraints`): the limits of ``[limits]`` as rows on the
   stage outputs at the cost's nodes (:mod:`lienewton.dynamics.limits`), the passive
   joints' τ_p = 0 at their collocation points (:func:`_passive_rows`) and the
   ``[[target]]`` rows (:func:`_targets`); then the objective itself (:func:`_objective`),
   refused if J is not finite at x0 (:func:`_check_finite`), if a row that no free
   parameter moves is violated (:func:`_check_constraints`), or if the equalities
   over-determine it (:func:`_check_determined`).  What the problem's modes leave out of
   the model's limits, and how hard limits on redundant actuators act, are recorded as
   :attr:`BuiltProblem.notes` and :attr:`BuiltProblem.infeasible_notes` for the CLI.

Under-actuated trees (issue 24).  A tree whose actuators reach fewer motions than it has
independent joints (:func:`actuation`: rank M < d, M = A E) has *passive* directions N
(d, p), M N = 0: the joints no actuator drives (a zero column of M), or, when the
actuators couple joints, an orthonormal basis of null(M).  No actuator force can deliver
their generalized force Nᵀ Eᵀ τ, so the plan must make it vanish: the equality rows
τ_p = Nᵀ Eᵀ τ = 0 (N·m on a hinge, N on a slide) at ``[collocation] points_per_span``
Gauss–Legendre points of every span, while the cost weighs the actuator forces u, the
weighted minimum-norm forces for the reached part (``CoupledTreeTorques(reach=...)``).
The default transcription is a C1 spline (``[spline] continuity = 1``: every interior knot
repeated degree − 1 times) with degree − 1 collocation points per span: 2 points against 2
new control points per joint and span for the cubic, de Boor–Swartz orthogonal spline
collocation for second-order equations.  Why, measured (docs/underactuated.md): at the 10
cost nodes of a C2 spline the rows outnumber the control points (IPOPT:
Not_Enough_Degrees_Of_Freedom); at one midpoint per span the optimiser exploits the gaps
(the acrobot's passive torque between the points 44–127 N·m); the C1 cubic with 2 points
converges (the cart-pole's J 0.588, 0.614, 0.6143 at 8, 16, 32 spans).  A count whose rows
are at least the free parameters is refused with the arithmetic
(:func:`_check_determined`).  Passive joints need a start pose; their ``[end]`` may be left
out (a free end, at rest).  Floating bases (free joints) stay refused by the loader.

Every step raises :class:`~lienewton.models.errors.ProblemError` naming the file and the
key at fault.  The stage modules (objective, closed_chain, coupled) import numba, so they
are imported inside the steps: importing this module stays cheap (``lienewton --help``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from lienewton.dynamics import warmup
from lienewton.dynamics.bspline import (
    ClampedBSpline,
    Quadrature,
    control_points_for,
    gauss_legendre,
    spans_for,
)
from lienewton.dynamics.loops import LoopClosure
from lienewton.models.errors import LieNewtonError, LoopClosureError, ProblemError
from lienewton.models.mjcf import load_binary, load_mjcf
from lienewton.models.model import Coupling, Model
from lienewton.models.problem import (
    MAX_CONTROL_POINTS,
    MAX_POSE,
    MIN_T_F,
    Problem,
    in_memory_wording,
    to_si,
)

if TYPE_CHECKING:
    from lienewton.dynamics.coupled import LinearCouplings
    from lienewton.dynamics.objective import TrajectoryObjective

STRUCTURES = ("tree", "coupled_tree", "closed_chain")
# Longest motion accepted, s: the replay, the plots and the recording sample the motion at a
# fixed rate, so their work grows with t_f (t_f = 1e9 s asked for 3.6 TiB after every solve
# of a report had run).  Ten minutes is 200 times the longest shipped problem (3 s).
MAX_T_F = 600.0
# Most Gauss–Legendre nodes per span (``dynamics.bspline.gauss_legendre``'s own limit)
MAX_POINTS_PER_SPAN = 64
# A singular value of M = A E below this, relative to the largest (and to 1), counts as
# zero: the moment arms are O(1) gears and tendon coefficients (coupled.PIVOT_TOL's value).
ACTUATION_TOL = 1e-10


@dataclass(frozen=True)
class Actuation:
    """How a tree's actuators reach its independent joints (module docstring, issue 24).

    Attributes:
        names: (d,) the independent joints.
        M: (na, d) = A E, the actuators' moment arms on them.
        reach: (d, r) orthonormal basis of range(Mᵀ), the motions an actuator drives.
        passive: (p, d) rows Nᵀ: τ_p = passive @ (Eᵀ τ) is what no actuator delivers.
        labels: (p,) one phrase per passive row ("passive joint 'shoulder' torque").
        units: (p,) "N·m", "N" or "N·m or N".
        passive_joints: the independent joints no actuator drives at all (zero columns of
            M); every passive row is one of them unless the actuators couple joints.
    """

    names: tuple[str, ...]
    M: np.ndarray
    reach: np.ndarray
    passive: np.ndarray
    labels: tuple[str, ...]
    units: tuple[str, ...]
    passive_joints: tuple[str, ...]

    @property
    def rank(self) -> int:
        """r, the motions the actuators reach."""
        return self.reach.shape[1]

    @property
    def underactuated(self) -> bool:
        """Some motion of the independent joints has no actuator (p > 0)."""
        return self.passive.shape[0] > 0

    @property
    def posable(self) -> bool:
        """False when no actuator moves any joint (r = 0 with d > 0): the cost would be
        identically zero and every motion unforced."""
        return self.rank > 0 or not self.names

    def verdict(self) -> str:
        """``lienewton info``'s line: "usable", "usable with constraints: …" or
        "not usable: …"."""
        if not self.posable:
            return ("not usable: no actuator moves any of the joints "
                    f"{list(self.names)} (every moment arm on them is zero)")  # fmt: skip
        if not self.underactuated:
            return "usable"
        what = (f"passive joints {list(self.passive_joints)}"
                if len(self.passive_joints) == self.passive.shape[0]
                else f"{self.passive.shape[0]} unactuated motions")  # fmt: skip
        return (f"usable with constraints: {what} (τ = 0 at the collocation points, by "
                "default a C1 cubic spline with 2 Gauss–Legendre points per span; or hold "
                "them still with [hold]; docs/underactuated.md)")  # fmt: skip


def model_actuation(model: Model) -> Actuation | None:
    """The :class:`Actuation` of a model as a problem without ``[hold]`` builds it: a tree's
    joints, or the independent joints of its MJCF couplings (the split ``build`` makes when
    the problem names no ``independent``); None for a closed chain (its passive joints are
    the loops' dependent ones) or couplings that cannot be split (``build`` names why).
    ``lienewton info`` prints its :meth:`Actuation.verdict`."""
    if model.equalities:
        return None
    A, _, _ = _actuation(model, [])
    couplings = [c for c in model.couplings if c.active]
    if not couplings:
        return actuation(model, A)
    from lienewton.dynamics.coupled import LinearCouplings

    try:
        split = LinearCouplings(model, couplings)
    except ProblemError:
        return None
    return actuation(model, A, split.E, tuple(model.joint_names[j] for j in split.independent))


def actuation(model: Model, A: np.ndarray, E: np.ndarray | None = None,
              names: tuple[str, ...] | None = None) -> Actuation:  # fmt: skip
    """The :class:`Actuation` of a tree: which motions of its independent joints the
    actuators reach, and the passive rows for the others.

    ``build`` (its under-actuation check) and ``lienewton info`` (its verdict) both call
    this, so the two say the same.

    Args:
        model: the tree.
        A: (na, n) moment matrix of the cost's forces (:func:`_actuation`).
        E: (n, d) the couplings' map q = E y + c; None: the identity (every joint
            independent).
        names: (d,) the independent joints' names; None: the model's joints.
    """
    E = np.eye(model.n) if E is None else np.asarray(E, dtype=float)
    names = tuple(model.joint_names) if names is None else tuple(names)
    M = np.asarray(A, dtype=float).reshape(-1, model.n) @ E
    d = M.shape[1]
    if M.shape[0]:
        _, sv, Vt = np.linalg.svd(M)
    else:
        sv, Vt = np.zeros(0), np.eye(d)
    tol = ACTUATION_TOL * max(1.0, float(sv.max(initial=0.0)))
    r = int(np.sum(sv > tol))
    idle = [k for k in range(d) if not np.any(np.abs(M[:, k]) > tol)]
    rest = [k for k in range(d) if k not in idle]
    joint_units = ["N·m" if model.joint_types[model.joint_index(n)] == "hinge" else "N"
                   for n in names]  # fmt: skip
    if r == len(rest):  # null(M) is spanned by the undriven joints: rows τ_j themselves
        passive = np.eye(d)[idle]
        reach = np.eye(d)[:, rest]
        labels = tuple(f"passive joint {names[k]!r} torque" for k in idle)
        units = tuple(joint_units[k] for k in idle)
    else:  # the actuators couple joints: an orthonormal basis of null(M), signs fixed
        passive = Vt[r:].copy()
        for row in passive:
            row *= np.sign(row[np.argmax(np.abs(row))])
        reach = Vt[:r].T.copy()
        labels, units = [], []
        for i, row in enumerate(passive):
            joints = [names[k] for k in np.flatnonzero(np.abs(row) > 1e-9)]
            labels.append(f"unactuated motion {i + 1} (joints {joints}) generalized force")
            kinds = {joint_units[k] for k in np.flatnonzero(np.abs(row) > 1e-9)}
            units.append(kinds.pop() if len(kinds) == 1 else "N·m or N")
        labels, units = tuple(labels), tuple(units)
    for arr in (M, reach, passive):
        arr.setflags(write=False)
    return Actuation(names, M, reach, passive, labels, units,
                     tuple(names[k] for k in idle))  # fmt: skip


@dataclass(frozen=True)
class BuiltProblem:
    """What :func:`build` returns: the objective a solver runs, and what it was built from.

    The harness reads the model, the problem and the structure from here; the solvers see
    only :attr:`objective` (an :class:`lienewton.solvers.objective.Objective`).

    Attributes:
        objective: J over the free control points.
        model: the loaded model.
        problem: the problem (file units).
        loop: a closed chain's loop closures, else None.
        couplings: a tree's linear couplings (joint/tendon equalities, ``[hold]``), or the
            empty set of a tree driven through a moment matrix; None for a plain tree or a
            closed chain.
        actuated_names: (na,) names of the forces u the cost weighs (actuators, or the
            driven joints of a model without actuators).
        hold: held joint -> value, SI units.
        actuation: a tree's :class:`Actuation` (its passive rows, issue 24); None for a
            closed chain.
        notes: one line each for what the problem's modes leave out of the plan that the
            model declares (a URDF's velocity limits with ``[limits] joints = "soft"``);
            the CLI prints them (:meth:`notes_after`).
        infeasible_notes: one line each to print after a run that ends ``infeasible``:
            why such an end may not mean the motion is infeasible (hard limits on the fixed
            weighted minimum-norm split of redundant actuators).
    """

    objective: TrajectoryObjective
    model: Model
    problem: Problem
    loop: LoopClosure | None
    couplings: LinearCouplings | None
    actuated_names: tuple[str, ...]
    hold: Mapping[str, float]
    actuation: Actuation | None = None
    notes: tuple[str, ...] = ()
    infeasible_notes: tuple[str, ...] = ()

    def notes_after(self, result) -> tuple[str, ...]:
        """The lines to print after ``result`` (a :class:`~lienewton.solvers.result.Result`
        of this problem), one ``note: ...`` each: :attr:`notes`, then
        :attr:`infeasible_notes` when the run ended ``infeasible``."""
        from lienewton.solvers.result import Status

        extra = self.infeasible_notes if result.status is Status.INFEASIBLE else ()
        return self.notes + extra

    @property
    def underactuated(self) -> bool:
        """A tree with passive directions, solved with τ_p = 0 rows (issue 24)."""
        return self.actuation is not None and self.actuation.underactuated

    @property
    def structure(self) -> str:
        """"closed_chain", "coupled_tree" (couplings, holds or a moment matrix) or "tree"."""
        if self.loop is not None:
            return "closed_chain"
        return "tree" if self.couplings is None else "coupled_tree"

    @property
    def joint_names(self) -> tuple[str, ...]:
        """(d,) names of the splined (independent) joints."""
        return self.objective.joint_names


def build(problem: Problem, threads: int | None = None) -> BuiltProblem:
    """Load the model and assemble the objective of a problem.

    A tree splines all its joints, or, with couplings (MJCF joint/tendon equalities, the
    problem's ``[hold]``), its independent joints; the couplings fix the others.  A closed
    chain (MJCF equality ``connect``/``weld``) splines its independent joints, named by the
    problem or, when not, chosen among the actuated joints as the DOF-sized set with the
    best-conditioned J_w at the reference pose (the keyframe, or qpos0).  The stage's
    outputs are the actuator forces (exactly or redundantly actuated).  Dependent joints
    of a closed chain with an MJCF range, or named in [bounds], are kept in range by a
    soft penalty μ Σ max(0, |q − mid| − half)² in the cost (μ = ``[cost] range_weight``),
    since control-point bounds cannot reach them; the split still minimises only the
    weighted forces.

    Args:
        problem: the problem (file units).
        threads: compiled-kernel threads of the stage; None: the default.
    Returns:
        The :class:`BuiltProblem`: the objective with the model, problem and structure.
    Raises:
        ProblemError / ModelError: with the file and key at fault (for a problem made by
            ``Problem.create``, with the argument at fault).
    """
    try:
        return _build(problem, threads)
    except ProblemError as e:
        if problem.source is not None:
            raise
        # worded for a file's keys; the user gave Problem.create's arguments
        raise ProblemError(in_memory_wording(str(e), problem.name)) from e


def _build(problem: Problem, threads: int | None) -> BuiltProblem:
    where = problem.source or problem.name
    model = _load_model(problem, where)
    holds = _holds(problem, model, where)
    A, act_names, alias = _actuation(model, holds)
    loop, coupled, names = _structure(problem, model, holds, where)
    if not names:  # nothing left to spline (every joint held: numpy's reshape of size 0)
        key = "hold" if problem.hold else "mjcf"
        raise ProblemError(f"{where}: key '{key}': [hold] and the model's couplings fix every "
                           "joint; expected at least one joint left to move")  # fmt: skip
    if loop is None:
        act = _check_actuated(problem, model, A, coupled, names, where)
    else:
        act = None
        _check_closed_chain_actuated(problem, model, loop, where)
    moved = _target_joints(problem, model, loop, coupled, names, where)
    q0, qf = _end_poses(problem, model, loop, names, where, act, moved)
    free_end = np.isnan(qf)  # joints a target or passivity frees (not in [end])
    _check_still(problem, model, coupled, A, act_names, alias, where)
    w, lim_lo, lim_hi = _force_terms(problem, model, holds, act_names, alias, where)
    tau_ext = _external_torques(problem, model, where)
    lo, hi = _bounds(problem, model, loop, coupled, names, q0, qf, where)
    spline, quad = _spline(problem, where, act is not None and act.underactuated)
    x0 = _initial_guess(problem, model, names, free_end, spline, (lo, hi), where)
    stage, cost, coupled = _stage_and_cost(problem, model, loop, coupled, A,
                                           (w, lim_lo, lim_hi), tau_ext, (q0, qf), threads,
                                           where, act)  # fmt: skip
    spec, split = _constraints(problem, model, loop, coupled, stage, A, (act_names, alias),
                               spline, where, act)  # fmt: skip
    obj = _objective(problem, stage, spline, quad, (q0, qf), cost, (lo, hi), x0, names,
                     (free_end, spec), where)  # fmt: skip
    _check_determined(problem, obj, act, where)
    # J at x0 is the first kernel call: compile (or load) every kernel a solve of this
    # problem calls before it, so that the one-line notice precedes a first run's silence
    # (9 s cold on the two-link before the notice came from the commands' own warm-up)
    warmup.warm_up(threads, kernels=warmup.kernels_for_structure(loop is not None))
    _check_finite(obj, problem, where)
    _check_constraints(obj, where)
    return BuiltProblem(obj, model, problem, loop, coupled, tuple(act_names),
                        {c.name: c.a0 for c in holds}, act,
                        notes=tuple(_soft_notes(problem, model, loop, coupled)
                                    + _unused_notes(problem, model, loop, coupled,
                                                    (lim_lo, lim_hi), where)
                                    + _keyframe_notes(problem, model)),
                        infeasible_notes=() if split is None else (split,))  # fmt: skip


def _load_model(problem: Problem, where: str) -> Model:
    """The problem's model, loaded with its ``ignore`` list; the keyframe checked.  An
    in-memory model (``Problem.mjb``, from ``Problem.create``) is read from its MJB bytes."""
    if problem.mjb is not None and problem.hold:  # e.g. replace(hold=...), past create
        raise ProblemError(f"{where}: key 'hold': {problem.mjcf} is in memory, and [hold] needs "
                           "a model file (the replay adds its equality through MjSpec); "
                           "expected a joint equality in the spec instead")  # fmt: skip
    try:
        if problem.mjb is not None:
            model = load_binary(problem.mjb, ignore=problem.ignore, where=problem.mjcf)
        else:
            model = load_mjcf(problem.mjcf, ignore=problem.ignore)
    except LieNewtonError as e:
        key = "ignore" if "ignore" in str(e) and problem.ignore else "mjcf"
        raise ProblemError(f"{where}: key '{key}': {e}") from None
    keys = [k for k, _ in model.keyframes]
    for key, name in (("keyframe", problem.keyframe), ("start", problem.start_keyframe),
                      ("end", problem.end_keyframe)):  # fmt: skip
        if name is not None and name not in keys:
            raise ProblemError(
                f"{where}: key '{key}': no keyframe {name!r} in {problem.mjcf}; "
                f"keyframes are {keys}"
            )
    for key, name in (("start", problem.start_keyframe), ("end", problem.end_keyframe)):
        _check_keyframe_at_rest(model, key, name, problem.mjcf, where)
    return model


def _check_keyframe_at_rest(model: Model, key: str, name: str | None, mjcf: str,
                            where: str) -> None:  # fmt: skip
    """A keyframe that ``start``/``end`` names sets no joint velocity or actuator
    activation: the plan starts and ends at rest (q̇ = 0), so its pose alone is used, and
    a moving keyframe is refused rather than its velocity dropped.  (Its ``ctrl`` is
    replaced by the plan's forces: :func:`_keyframe_notes`.)"""
    if name is None:
        return
    for kname, qvel, act, _ in model.keyframe_states:
        if kname != name:
            continue
        moving = [f"joint {model.joint_names[j]!r} qvel {float(qvel[j]):.6g}"
                  for j in np.flatnonzero(qvel != 0)]  # fmt: skip
        moving += [f"act[{i}] {float(act[i]):.6g}" for i in np.flatnonzero(act != 0)]
        if moving:
            raise ProblemError(
                f"{where}: key '{key}': keyframe {name!r} of {mjcf} sets {', '.join(moving)}, "
                "but the plan starts and ends at rest (q̇ = 0, the pose of the keyframe "
                "only); expected a keyframe with zero qvel and act"
            )
        return


def _holds(problem: Problem, model: Model, where: str) -> list[Coupling]:
    """One "hold" :class:`~lienewton.models.model.Coupling` per ``[hold]`` entry (SI)."""
    out = []
    for name, value in problem.hold.items():
        if name not in model.joint_names:
            raise ProblemError(
                f"{where}: key 'hold.{name}': no such joint; expected one of "
                f"{list(model.joint_names)}"
            )
        j = model.joint_index(name)
        v = float(to_si(model.joint_types[j], value))
        if abs(v) > MAX_POSE:
            raise ProblemError(
                f"{where}: key 'hold.{name}': {v:.6g} (SI units) is beyond ±{MAX_POSE:g} "
                "rad or m; expected a joint position"
            )
        a = np.zeros(model.n)
        a[j] = 1.0
        out.append(Coupling(name, "hold", a, v, np.zeros(model.n), 0.0, np.zeros(5),
                            element1=name))  # fmt: skip
    return out


def _actuation(model: Model, holds) -> tuple[np.ndarray, list[str], dict[str, int]]:
    """The moment matrix A (na, n) of the cost's forces, their names, and joint aliases.

    With actuators: A = ``model.actuator_moments`` and the names are the actuators'
    (``actuatorK`` if unnamed); a joint driven by exactly one joint-transmission actuator
    is an alias of it in ``[cost]`` tables.  Without actuators every joint that is not
    held is driven directly (A its identity rows), named as the joint.
    """
    if model.actuators:
        A = model.actuator_moments
        names = [a.name or f"actuator{i}" for i, a in enumerate(model.actuators)]
        drivers: dict[int, list[int]] = {}
        for i, a in enumerate(model.actuators):
            if a.joint >= 0:
                drivers.setdefault(a.joint, []).append(i)
        alias = {model.joint_names[j]: v[0] for j, v in drivers.items() if len(v) == 1}
        return A, names, alias
    held = {int(np.flatnonzero(c.a)[0]) for c in holds}
    free = [j for j in range(model.n) if j not in held]
    return np.eye(model.n)[free], [model.joint_names[j] for j in free], {}


def _structure(problem: Problem, model: Model, holds, where: str):
    """(loop, coupled, names): the loop closures of a closed chain or the linear couplings
    of a tree (None when absent) and the names of the splined (independent) joints."""
    all_names = model.joint_names
    couplings = [c for c in model.couplings if c.active] + holds
    if model.equalities:
        if couplings:
            kinds = sorted({c.type for c in couplings})
            raise ProblemError(
                f"{where}: model {problem.mjcf} has connect/weld loops and {kinds} couplings; "
                "a closed chain with joint/tendon equalities or [hold] is not supported yet "
                "(expected one of the two)"
            )
        loop = _closed_chain(problem, model, where)
        return loop, None, tuple(all_names[i] for i in loop.independent)
    if couplings:
        coupled = _couplings(problem, model, couplings, where)
        return None, coupled, tuple(all_names[i] for i in coupled.independent)
    if problem.independent and set(problem.independent) != set(all_names):
        raise ProblemError(
            f"{where}: key 'independent': a tree's independent joints are all of its "
            f"joints {list(all_names)}, got {list(problem.independent)}"
        )
    return None, None, all_names


def _closed_chain(problem: Problem, model: Model, where: str) -> LoopClosure:
    """The problem's loop closures and independent joints (see :func:`build`)."""
    names = model.joint_names
    motors = [a for a in model.actuators]
    if not motors:
        raise ProblemError(
            f"{where}: model {problem.mjcf} has loop closures but no actuators; name the "
            "driven joints with <motor joint=...>"
        )
    # joints an actuator drives on its own (joint transmissions): the candidates
    actuated = [a.joint for a in motors if a.joint >= 0]
    for j in problem.independent:
        if j not in names:
            raise ProblemError(
                f"{where}: key 'independent': no joint {j!r} in {problem.mjcf}; "
                f"joints are {list(names)}"
            )
    indep = [model.joint_index(j) for j in problem.independent] or None
    if indep is not None:
        idle = [names[j] for j in indep if j not in actuated]
        if idle:
            raise ProblemError(
                f"{where}: key 'independent': joints {idle} are not actuated; the "
                f"independent joints are a subset of the actuated ones "
                f"{[names[j] for j in actuated]}"
            )
    q_ref = dict(model.keyframes)[problem.keyframe] if problem.keyframe else model.qpos0
    try:
        loop = LoopClosure(model, indep, q_ref, candidates=actuated)
    except ProblemError as e:
        key = "independent" if indep is not None else "keyframe"
        raise ProblemError(f"{where}: key '{key}': {e}") from None
    return loop


def _check_closed_chain_actuated(problem: Problem, model: Model, loop, where: str) -> None:
    """An under-actuated closed chain (fewer actuators than DOF) cannot be posed yet: its
    passive directions would be the loop map's, not constant rows (issue 24 builds trees);
    nor can ``[collocation]`` (its passive joints follow from the loops)."""
    if problem.collocation_points is not None:
        raise ProblemError(
            f"{where}: key 'collocation.points_per_span': {problem.mjcf} is a closed chain, "
            "whose passive joints are solved through the loop closure (the paper's reduced "
            "system), so there is no passive torque to collocate; [collocation] applies only "
            "to the passive joints of open trees; expected no [collocation] table"
        )
    motors = len(model.actuators)
    if motors < loop.dof:
        raise ProblemError(
            f"{where}: model {problem.mjcf} has {loop.dof} DOF but only {motors} "
            "actuators: an underactuated closed chain is not supported (passive joints are "
            "supported on trees, docs/underactuated.md); expected at least as many "
            "actuators as DOF"
        )


def _couplings(problem: Problem, model: Model, couplings, where: str):
    """The linear couplings of a tree, with its independent joints (named or chosen)."""
    from lienewton.dynamics.coupled import LinearCouplings

    for j in problem.independent:
        if j not in model.joint_names:
            raise ProblemError(
                f"{where}: key 'independent': no joint {j!r} in {problem.mjcf}; "
                f"joints are {list(model.joint_names)}"
            )
    held = [c.name for c in couplings if c.type == "hold"]
    both = sorted(set(held) & set(problem.independent))
    if both:
        raise ProblemError(
            f"{where}: key 'independent': joints {both} are held by [hold]; expected joints "
            "that move"
        )
    indep = [model.joint_index(j) for j in problem.independent] or None
    try:
        coupled = LinearCouplings(model, couplings, independent=indep)
    except ProblemError as e:
        key = "independent" if indep is not None else "mjcf"
        raise ProblemError(f"{where}: key '{key}': {e}") from None
    # a dependent joint in [start]/[end]: name the independent joint to give (issue 21)
    coupled.check_named(where, {"start": problem.start, "end": problem.end,
                                "initial_guess": problem.initial_guess})  # fmt: skip
    return coupled


def _check_actuated(problem: Problem, model: Model, A, coupled, names, where: str
                    ) -> Actuation:  # fmt: skip
    """The tree's :class:`Actuation`; a tree with passive joints is posed with τ_p = 0 rows
    (module docstring), refused only when no actuator moves any joint."""
    act = actuation(model, A, None if coupled is None else coupled.E, names)
    if not act.posable:
        raise ProblemError(
            f"{where}: no actuator of {problem.mjcf} moves any of the joints {list(names)} "
            "(their moment arms are all zero, or the joints they drive are held): the cost "
            "would be zero for every motion; expected an actuator on a joint that moves"
        )
    if problem.collocation_points is not None and not act.underactuated:
        raise ProblemError(
            f"{where}: key 'collocation.points_per_span': every joint of {problem.mjcf} is "
            "actuated, so there is no passive torque to collocate; expected no "
            "[collocation] table"
        )
    return act


def _joint_vector(model: Model, names, table: dict, where: str, key: str, default, convert,
                  kind: str = "independent joint"):  # fmt: skip
    """Per-joint values from a name table, in model units; unknown names are errors."""
    unknown = sorted(set(table) - set(names))
    if unknown:
        raise ProblemError(
            f"{where}: key '{key}.{unknown[0]}': no such {kind}; expected one of {list(names)}"
        )
    out = []
    for name in names:
        if name in table:
            out.append(convert(model.joint_types[model.joint_index(name)], table[name]))
        elif default is None:
            raise ProblemError(f"{where}: missing key '{key}.{name}' (every {kind} needs one)")
        else:
            out.append(default)
    return np.array(out, dtype=float)


def _pose(problem: Problem, model: Model, names, key: str, where: str,
          act: Actuation | None = None, moved=frozenset()) -> np.ndarray:  # fmt: skip
    """(d,) start or end pose of the independent joints: the TOML table, or a keyframe.

    The end may leave out a joint some ``[[target]]``'s frame moves with (``moved``,
    :func:`_target_joints`) or a passive joint (issue 24): NaN marks their free end.  Every
    joint needs a start, passive ones included."""
    frame = problem.start_keyframe if key == "start" else problem.end_keyframe
    if frame is not None:
        q = dict(model.keyframes)[frame]
        return np.array([q[model.joint_index(j)] for j in names], dtype=float)
    table = problem.start if key == "start" else problem.end
    passive = set(act.passive_joints) if act is not None else set()
    if key == "end" and (passive or problem.targets):
        missing = [n for n in names if n not in table and n not in passive | set(moved)]
        if missing and problem.targets:
            frames = [f"{t.key} ({'site' if t.site is not None else 'body'} "
                      f"{t.site if t.site is not None else t.body!r})"
                      for t in problem.targets]  # fmt: skip
            also = f", or is passive ({sorted(passive)})" if passive else ""
            raise ProblemError(
                f"{where}: missing key 'end.{missing[0]}': no [[target]]'s frame moves with "
                f"joint {missing[0]!r} (not on the chain from the world to {', '.join(frames)}),"
                f" so nothing would decide its end; expected its end pose (a joint may be "
                f"left out of [end] only when a target's frame moves with it{also})"
            )
        if missing:
            raise ProblemError(
                f"{where}: missing key 'end.{missing[0]}' (every actuated joint needs one; "
                f"only the passive joints {sorted(passive)} may leave their end free)"
            )
        table = dict(table) | {n: np.nan for n in names if n not in table}
    try:
        return _joint_vector(model, names, table, where, key, None, to_si)
    except ProblemError as e:
        if "missing key" not in str(e):
            raise
        if key == "start" and passive:
            missing = next(n for n in names if n not in table)
            if missing in passive:
                raise ProblemError(
                    f"{where}: missing key 'start.{missing}': {missing!r} is a passive joint "
                    "(no actuator drives it); the problem cannot be posed without its start "
                    "pose (only its end may be left free)"
                ) from None
        if key != "end":
            raise
        raise ProblemError(f"{e}, unless a [[target]] decides the end") from None


def _end_poses(problem: Problem, model: Model, loop, names, where: str, act=None,
               moved=frozenset()):  # fmt: skip
    """(q0, qf), each (d,) in SI units, within ±MAX_POSE; for a closed chain whose
    independent joints were chosen, a missing pose names the choice.  ``moved``: the
    joints a target's frame moves with, which ``[end]`` may leave out (:func:`_pose`)."""
    try:
        q0 = _pose(problem, model, names, "start", where, act)
        qf = _pose(problem, model, names, "end", where, act, moved)
    except ProblemError as e:
        if loop is None or problem.independent:
            raise
        raise ProblemError(
            f"{e}; the key 'independent' is not given, so the independent joints were chosen "
            f"among the motors as {list(names)} (name them to choose)"
        ) from None
    for label, pose in (("start", q0), ("end", qf)):
        big = np.flatnonzero(np.abs(pose) > MAX_POSE)
        if big.size:
            j = big[0]
            raise ProblemError(
                f"{where}: key '{label}.{names[j]}': pose {pose[j]:.6g} (SI units) is beyond "
                f"±{MAX_POSE:g} rad or m; expected a joint position"
            )
    if np.isnan(qf).any():
        free = [names[j] for j in np.flatnonzero(np.isnan(qf))]
        if loop is not None:
            raise ProblemError(
                f"{where}: key 'end': {free} have no end pose; a closed chain's loops need "
                "every independent joint's end pose (free ends are for trees)"
            )
        if problem.terminal is not None or problem.fix_acceleration:
            raise ProblemError(
                f"{where}: key 'end': {free} have no end pose (a free end); expected no "
                "[terminal] penalty and no spline.fix_acceleration with free ends"
            )
    return q0, qf


def _check_still(problem: Problem, model: Model, coupled, A, act_names, alias, where: str
                 ) -> None:  # fmt: skip
    """Refuse keys that name a joint [hold] (or the couplings) keep still, or an actuator
    that drives only such joints: each would be accepted and change nothing.

    ``[limits.velocity]`` (a still joint has q̇ = 0), ``[external_torques]`` (a constant
    torque on a still joint is carried by the hold's reaction, which the cost does not
    weigh: the reduced dynamics see Eᵀτ, and E's row of a still joint is zero), and the
    ``[cost] weights`` / ``torque_limits`` and ``[limits.force]`` of an actuator whose moment
    arms are all on still joints (its force in the split is zero whatever the plan).
    """
    if coupled is None:
        return
    moving = _moving(model, None, coupled)
    still = {model.joint_names[j] for j in np.flatnonzero(~moving)}
    if not still:
        return

    def why(joint: str) -> str:
        if joint in problem.hold:
            unit = "°" if model.joint_types[model.joint_index(joint)] == "hinge" else " m"
            return f"held by [hold] at {problem.hold[joint]:g}{unit}"
        return "kept still by [hold] through the model's couplings"

    moves = [n for n in model.joint_names if n not in still]
    for key, table in (("limits.velocity", problem.velocity_limits),
                       ("external_torques", problem.external_torques)):  # fmt: skip
        for name in table:
            if name not in still:
                continue
            reason = ("it does not move, so a velocity limit cannot apply"
                      if key == "limits.velocity" else
                      "a constant torque on it is carried by the hold's reaction, which the "
                      "cost does not weigh (J is the same with it or without)")  # fmt: skip
            raise ProblemError(
                f"{where}: key '{key}.{name}': joint {name!r} is {why(name)}: {reason}; "
                f"expected a joint that moves, one of {moves}"
            )
    A = np.asarray(A, dtype=float).reshape(len(act_names), model.n)
    idle = {}  # actuator index -> the still joints it drives, for those driving no other
    for k in range(len(act_names)):
        cols = np.flatnonzero(A[k])
        if cols.size and not moving[cols].any():
            idle[k] = [model.joint_names[j] for j in cols]
    live = [n for k, n in enumerate(act_names) if k not in idle]
    for key, table in (("cost.weights", problem.weights),
                       ("cost.torque_limits", problem.torque_limits),
                       ("limits.force", problem.force_limits)):  # fmt: skip
        for name in table:
            k = (list(act_names).index(name) if name in act_names
                 else alias.get(name, -1))  # fmt: skip
            what = "a weight" if key == "cost.weights" else "a force limit"
            if k < 0 and not model.actuators and name in still:  # driven directly: not in u
                raise ProblemError(
                    f"{where}: key '{key}.{name}': joint {name!r} is {why(name)}, so the plan "
                    f"drives no force there (the hold carries its torque) and {what} cannot "
                    f"apply; expected a joint that moves, one of {live}"
                )
            if k not in idle:
                continue
            joints = idle[k]
            drives = f"joint {joints[0]!r}" if len(joints) == 1 else f"joints {joints}"
            raise ProblemError(
                f"{where}: key '{key}.{name}': actuator {act_names[k]!r} drives only {drives}, "
                f"{why(joints[0])}, so its force is 0 in every plan (the hold carries the "
                f"joint's torque) and {what} cannot apply; expected an actuator that moves a "
                f"joint, one of {live}"
            )


def _actuator_vector(names, alias, table: dict, where: str, key: str, default) -> np.ndarray:
    """Per-actuator values from a ``[cost]`` table naming actuators or alias joints.

    ``default`` None means 1.0 (weights); NaN marks "not given" (limits).
    """
    out = np.full(len(names), 1.0 if default is None else default)
    for name, v in table.items():
        if name in names:
            out[names.index(name)] = v
        elif name in alias:
            out[alias[name]] = v
        else:
            choices = list(names) + [a for a in alias if a not in names]
            raise ProblemError(
                f"{where}: key '{key}.{name}': no such actuator; expected one of {choices}"
            )
    return out


def _force_limits(model: Model, holds, given: np.ndarray, declared: bool = True):
    """(lo, hi) soft limits of the forces: the TOML's symmetric ``torque_limits`` where
    given, else (when ``declared``: ``[limits] actuators = "soft"``) the actuator's
    ``forcerange``, narrowed for an actuator without bias by gain · ``ctrlrange`` (its force
    is gain · ctrl); ±inf where there is none."""
    n = given.size
    lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
    for i, a in enumerate(model.actuators if declared else ()):
        lo[i], hi[i] = (float(v) for v in a.forcerange)
        if not a.has_bias and np.all(np.isfinite(a.ctrlrange)):
            c = sorted(float(a.gain) * np.asarray(a.ctrlrange, dtype=float))
            lo[i], hi[i] = max(lo[i], c[0]), min(hi[i], c[1])
    set_ = ~np.isnan(given)
    lo[set_], hi[set_] = -given[set_], given[set_]
    return lo, hi


def _force_terms(problem: Problem, model: Model, holds, act_names, alias, where: str):
    """(w, lo, hi), each (na,): the force weights w_k > 0 of ``[cost] weights`` and the
    soft limits (:func:`_force_limits`)."""
    w = _actuator_vector(act_names, alias, problem.weights, where, "cost.weights", None)
    if np.any(w <= 0):  # the loader refuses these by key; Problem.replace does not check
        k = int(np.flatnonzero(w <= 0)[0])
        raise ProblemError(f"{where}: key 'cost.weights.{act_names[k]}': got {float(w[k])!r}, "
                           "expected a weight > 0")  # fmt: skip
    lim = _actuator_vector(act_names, alias, problem.torque_limits, where, "cost.torque_limits",
                           np.nan)  # fmt: skip
    if np.any(lim <= 0):
        k = int(np.flatnonzero(lim <= 0)[0])
        raise ProblemError(f"{where}: key 'cost.torque_limits.{act_names[k]}': got "
                           f"{float(lim[k])!r}, expected a limit > 0")  # fmt: skip
    # the MJCF's limits are the cost's penalty only when [limits] actuators = "soft"
    lim_lo, lim_hi = _force_limits(model, holds, lim, problem.limits_actuators == "soft")
    return w, lim_lo, lim_hi


def _external_torques(problem: Problem, model: Model, where: str) -> np.ndarray | None:
    """(n,) constant joint torques of ``[external_torques]`` (N·m or N), None if all zero."""
    ext = _joint_vector(
        model, model.joint_names, problem.external_torques, where, "external_torques", 0.0,
        lambda t, v: v, "joint",
    )  # fmt: skip
    return ext if np.any(ext) else None


def _bounds(problem: Problem, model: Model, loop, coupled, names, q0, qf, where: str):
    """(lo, hi), each (d,): control-point bounds of the independent joints (the MJCF
    ranges, overridden by ``[bounds]``); the end poses must lie within them."""
    all_names = model.joint_names
    index = [model.joint_index(j) for j in names]
    lo = np.where(model.limited, model.range[:, 0], -np.inf)[index]
    hi = np.where(model.limited, model.range[:, 1], np.inf)[index]
    dependent = [] if loop is None else [all_names[j] for j in loop.dependent]
    follow = [] if coupled is None else [all_names[j] for j in coupled.dependent]
    for name, (a, b) in problem.bounds.items():
        if name in dependent:
            continue  # a soft range (_soft_ranges)
        if name in follow:
            raise ProblemError(
                f"{where}: key 'bounds.{name}': the joint follows a coupling or a [hold], so "
                f"its range is fixed by them; expected one of the independent joints "
                f"{list(names)}"
            )
        if name not in names:
            raise ProblemError(
                f"{where}: key 'bounds.{name}': no such joint; expected one of "
                f"{list(names) + dependent}"
            )
        j = names.index(name)
        t = model.joint_types[model.joint_index(name)]
        lo[j], hi[j] = to_si(t, a), to_si(t, b)
    for label, pose in (("start", q0), ("end", qf)):
        bad = np.flatnonzero((pose < lo) | (pose > hi))
        if bad.size:
            j = bad[0]
            raise ProblemError(
                f"{where}: key '{label}.{names[j]}': pose {pose[j]:.6g} lies outside the "
                f"joint's bounds [{lo[j]:.6g}, {hi[j]:.6g}] (SI units); expected a pose "
                "within them"
            )
    return lo, hi


def spline_continuity(problem: Problem, passive: bool) -> int:
    """c of ``[spline] continuity``, or its default: 1 for a tree with passive joints (the
    C1 transcription of issue 24), degree − 1 (simple knots, the paper's) otherwise."""
    if problem.continuity is not None:
        return int(problem.continuity)
    return 1 if passive and problem.degree >= 2 else int(problem.degree) - 1


def collocation_points(problem: Problem, spline: ClampedBSpline) -> int:
    """``[collocation] points_per_span``, or its default degree − continuity: as many
    points as the spline has new control points per joint and span (2 for the C1 cubic,
    de Boor–Swartz's k − 1 for C1 splines of degree k)."""
    if problem.collocation_points is not None:
        return int(problem.collocation_points)
    return spline.degree - spline.continuity


def _spline(problem: Problem, where: str, passive: bool = False
            ) -> tuple[ClampedBSpline, Quadrature]:  # fmt: skip
    """The uniform clamped B-spline of ``[spline]`` (its continuity: :func:`spline_continuity`;
    ``control_points`` or ``spans``) and its Gauss–Legendre quadrature."""
    if isinstance(problem.t_f, int | float) and 0 < problem.t_f < MIN_T_F:
        raise ProblemError(
            f"{where}: key 't_f': got {problem.t_f:.6g} s, expected a time >= {MIN_T_F:g} s"
        )
    if isinstance(problem.t_f, int | float) and problem.t_f > MAX_T_F:
        raise ProblemError(
            f"{where}: key 't_f': got {problem.t_f:.6g} s, expected a time <= {MAX_T_F:g} s "
            "(the replay, plots and recording grow with t_f)"
        )
    # the torques need q̈ (eqs. 22–25): a degree-1 spline has none (scipy raised ValueError)
    if isinstance(problem.degree, int | np.integer) and problem.degree < 2:
        raise ProblemError(
            f"{where}: key 'spline.degree': got {problem.degree}, expected an integer >= 2 "
            "(the torques need joint accelerations)"
        )
    k = problem.degree
    c = spline_continuity(problem, passive)
    if not (isinstance(c, int | np.integer) and 1 <= c <= k - 1):
        raise ProblemError(
            f"{where}: key 'spline.continuity': got {c!r}, expected an integer in [1, degree "
            f"− 1 = {k - 1}] (C^c at the interior knots, each repeated degree − c times)"
        )
    why = ("the default for a tree with passive joints; " if problem.continuity is None
           and passive else "")  # fmt: skip
    m = problem.control_points
    # a file's spans, its control points derived (Problem.with_degree: solve --degree): the
    # messages name the key the file gave
    S = problem.spans
    derived = (isinstance(S, int | np.integer) and 1 <= S <= MAX_CONTROL_POINTS
               and m is not None and m == control_points_for(S, k, c))  # fmt: skip
    key = "spline.spans" if derived else "spline.control_points"
    if m is None:
        key = "spline.spans"
        S = problem.spans
        if isinstance(S, int | np.integer) and S > MAX_CONTROL_POINTS:
            raise ProblemError(f"{where}: key '{key}': got {S}, expected an integer in [1, "
                               f"{MAX_CONTROL_POINTS}]")  # fmt: skip
        m = control_points_for(S, k, c) if isinstance(S, int | np.integer) and S >= 1 else S
    elif spans_for(m, k, c) is None and isinstance(m, int | np.integer) and m > k:
        per = k - c
        S = (m - k - 1) // per + 1
        raise ProblemError(
            f"{where}: key '{key}': got {m}, but the spline is C{c} ({why}continuity = {c}): "
            f"each interior knot repeats degree − continuity = {per} times, so m = (S − 1)·"
            f"{per} + {k + 1} for S spans, and {m} − {k + 1} = {m - k - 1} is not a multiple "
            f"of {per}; expected e.g. {control_points_for(S, k, c)} or "
            f"{control_points_for(S + 1, k, c)}, or 'spline.spans' instead"
        )
    # The fewest control points: more than the degree, and room for one free point beside
    # the fixed ends.  Said here with the key, before ClampedBSpline and the objective
    # refuse the count without it.
    from lienewton.dynamics.objective import fixed_ends

    nfix, nend = fixed_ends(problem.fix_acceleration, problem.terminal is not None)
    least = max(k + 1, nfix + nend + 1)
    if isinstance(m, int | np.integer) and m < least:
        reason = (f"more than the degree {k}" if least == k + 1 else
                  f"{nfix} fixed at the start, {nend} at the end, and one free")  # fmt: skip
        if key == "spline.control_points":
            raise ProblemError(f"{where}: key '{key}': got {m}, expected at least {least} "
                               f"control points ({reason})")  # fmt: skip
        S_min = next(n for n in range(1, least + 1) if control_points_for(n, k, c) >= least)
        raise ProblemError(f"{where}: key '{key}': got {problem.spans}, which gives {m} control "
                           f"points at degree {k}, continuity {c}; expected at least {S_min} "
                           f"({least} control points: {reason})")  # fmt: skip
    # Checked here rather than in parse_problem: a sweep replaces control_points.
    if isinstance(m, int | np.integer) and m > MAX_CONTROL_POINTS:
        raise ProblemError(
            f"{where}: key '{key}': got {m}, expected an integer in [{least}, "
            f"{MAX_CONTROL_POINTS}] (the fewest this spline takes to the largest supported)"
            if key == "spline.control_points" else
            f"{where}: key '{key}': gives {m} control points, expected at most "
            f"{MAX_CONTROL_POINTS}"
        )  # fmt: skip
    pps = problem.points_per_span  # said with the key here; gauss_legendre refuses it without
    if isinstance(pps, int | np.integer) and not 1 <= pps <= MAX_POINTS_PER_SPAN:
        raise ProblemError(f"{where}: key 'quadrature.points_per_span': got {pps}, expected an "
                           f"integer in [1, {MAX_POINTS_PER_SPAN}]")  # fmt: skip
    try:
        spline = ClampedBSpline.uniform(m, k, problem.t_f, c)
        quad = gauss_legendre(spline, problem.points_per_span)
    except ProblemError as e:
        raise ProblemError(f"{where}: {e}") from None
    return spline, quad


def _initial_guess(problem: Problem, model: Model, names, free_end, spline, bounds,
                   where: str) -> np.ndarray | None:  # fmt: skip
    """x0 of ``[initial_guess]`` (free control points, (nfree · d,) SI, then the free
    ends: a free-end joint gives one more value, its end), or None.  Every value must lie
    within the joint's control-point bounds ``bounds`` = (lo, hi), each (d,) SI: the solver
    would otherwise move it there unannounced."""
    if not problem.initial_guess:
        return None
    nfix = 3 if problem.fix_acceleration else 2
    nfree = spline.n_ctrl - nfix - (0 if problem.terminal else nfix)
    unknown = sorted(set(problem.initial_guess) - set(names))
    if unknown:
        raise ProblemError(
            f"{where}: key 'initial_guess.{unknown[0]}': no such independent joint; expected "
            f"one of {list(names)}"
        )
    if set(problem.initial_guess) != set(names):
        missing = sorted(set(names) - set(problem.initial_guess))
        raise ProblemError(
            f"{where}: key 'initial_guess': give every independent joint; missing {missing}"
        )
    cols, ends = [], []
    for j, name in enumerate(names):
        vals = problem.initial_guess[name]
        want = nfree + 1 if free_end[j] else nfree
        if len(vals) != want:
            extra = " and the free end" if free_end[j] else ""
            raise ProblemError(
                f"{where}: key 'initial_guess.{name}': {len(vals)} values, expected {want} "
                f"(the free control points of {spline.n_ctrl}{extra})"
            )
        col = to_si(model.joint_types[model.joint_index(name)], vals)
        big = np.flatnonzero(np.abs(col) > MAX_POSE)
        if big.size:  # as start/end: 1e300 degrees made J NaN at x0
            raise ProblemError(
                f"{where}: key 'initial_guess.{name}[{big[0]}]': {col[big[0]]:.6g} (SI "
                f"units) is beyond ±{MAX_POSE:g} rad or m; expected a joint position"
            )
        lo, hi = bounds[0][j], bounds[1][j]
        out = np.flatnonzero((col < lo) | (col > hi))
        if out.size:
            i = int(out[0])
            t = model.joint_types[model.joint_index(name)]
            unit = "degrees" if t == "hinge" else "m"
            a, b = (float(np.rad2deg(v)) if t == "hinge" else float(v) for v in (lo, hi))
            raise ProblemError(
                f"{where}: key 'initial_guess.{name}[{i}]': {vals[i]:.6g} lies outside the "
                f"joint's bounds [{a:.6g}, {b:.6g}] ({unit}); expected control points within "
                "them (the solver would otherwise move it onto them unannounced)"
            )
        cols.append(col[:nfree])
        if free_end[j]:
            ends.append(col[nfree])
    x0 = np.stack(cols, axis=1).ravel()
    return np.concatenate([x0, ends]) if ends else x0


def _stage_and_cost(problem: Problem, model: Model, loop, coupled, A, forces, tau_ext, poses,
                    threads, where: str, act: Actuation | None = None):  # fmt: skip
    """(stage, cost, coupled): the stage (trajectory -> outputs u), the cost ℓ(u), and the
    tree's couplings (an empty set for a tree driven through A without any).

    A closed chain: the split's actuator forces, then its dependent joints' soft ranges
    (weight 0, range-penalised only).  A plain tree driven joint by joint: u = τ.  Any
    other tree: the actuator forces through A and the couplings.

    Args:
        forces: (w, lo, hi) of :func:`_force_terms`.
        poses: (q0, qf), the end poses of the independent joints.
        act: a tree's :class:`Actuation`; an under-actuated one gets the stage of its
            reached forces (``CoupledTreeTorques(reach=...)``).
    """
    from lienewton.dynamics.objective import TorqueCost, TreeTorques

    w, lim_lo, lim_hi = forces
    cost = TorqueCost(w, lim_hi, problem.limit_weight, lower=lim_lo)
    if loop is not None:
        from lienewton.dynamics.closed_chain import ClosedChainTorques

        start, closed = _check_closes(loop, *poses, where)
        ranges = _soft_ranges(problem, model, loop, where)
        _check_dependent_poses(problem, model, loop, closed, where)
        # gear-1 joint motors: the index form of the split (the bundled chains' figures)
        stage = ClosedChainTorques(model, loop, _split_actuation(model, A), w, tau_ext,
                                   threads=threads, ranges=ranges, start=start)  # fmt: skip
        if ranges is not None:  # outputs after u: range-penalised only (weight 0)
            nr = len(ranges[0])
            half = (np.asarray(ranges[2]) - np.asarray(ranges[1])) / 2
            cost = TorqueCost(
                np.concatenate([w, np.zeros(nr)]), np.concatenate([lim_hi, half]),
                np.concatenate([np.full(w.size, problem.limit_weight),
                                np.full(nr, problem.range_weight)]),
                lower=np.concatenate([lim_lo, -half]),
            )  # fmt: skip
        return stage, cost, None
    if coupled is None and A.shape == (model.n, model.n) and np.array_equal(A, np.eye(model.n)):
        return TreeTorques(model, tau_ext, threads=threads), cost, None  # u = τ: plain tree
    from lienewton.dynamics.coupled import CoupledTreeTorques, LinearCouplings

    if coupled is None:
        coupled = LinearCouplings(model, [])
    reach = act.reach if act is not None and act.underactuated else None
    try:
        stage = CoupledTreeTorques(model, coupled, A, w, tau_ext, threads=threads, reach=reach)
    except ProblemError as e:
        raise ProblemError(f"{where}: {e}") from None
    return stage, cost, coupled


def _split_actuation(model: Model, A: np.ndarray):
    """The closed-chain split's actuation: joint indices when every actuator is a gear-1
    joint motor (the split's index form, which the bundled figures were measured with),
    else the moment matrix."""
    joints = [a.joint for a in model.actuators]
    if all(j >= 0 for j in joints) and np.array_equal(A, np.eye(model.n)[joints]):
        return joints
    return A


def _soft_ranges(problem: Problem, model: Model, loop, where: str):
    """(joints, lo, hi) of the dependent joints kept in range softly: their MJCF ranges
    (with ``[limits] joints = "soft"``; "hard" makes them constraints, "off" drops them),
    overridden by [bounds] entries naming them, which are always soft; None if there are
    none."""
    ranges = {}
    for j in loop.dependent if problem.limits_joints == "soft" else ():
        if model.limited[j]:
            ranges[int(j)] = (float(model.range[j, 0]), float(model.range[j, 1]))
    for name, (a, b) in problem.bounds.items():
        j = model.joint_index(name) if name in model.joint_names else -1
        if j in set(loop.dependent.tolist()):
            t = model.joint_types[j]
            ranges[j] = (float(to_si(t, a)), float(to_si(t, b)))
    if not ranges:
        return None
    for j, (a, b) in ranges.items():
        if not a < b:
            raise ProblemError(
                f"{where}: key 'bounds.{model.joint_names[j]}': range [{a:.6g}, {b:.6g}] "
                "(SI units); expected lo < hi"
            )
    idx = sorted(ranges)
    return idx, [ranges[j][0] for j in idx], [ranges[j][1] for j in idx]


def _check_closes(loop, q0, qf, where: str):
    """The loops close at the start and end poses, reached by continuation from q_ref
    without crossing a singular pose (det J_w keeps the reference pose's sign).

    Returns:
        ((y, w) at the start pose, (d,) and (n − d,); {"start": q, "end": q}, the closed
        poses of every joint, each (n,)).
    """
    y_ref = loop.q_ref[loop.independent]
    path = [("start", y_ref, q0), ("end", q0, qf)]
    start = None
    closed = {}
    # both poses in the reference pose's assembly mode: det J_w keeps its sign on the way
    sign = loop.mode_sign(y_ref, loop.q_ref[loop.dependent])
    for label, a, b in path:
        y = a + np.linspace(0.0, 1.0, 41)[:, None] * (b - a)
        try:
            q = loop.solve(y, start=start)
            loop.check_conditioning(q, mode_sign=sign)
            if start is None:
                start = (q[-1, loop.independent].copy(), q[-1, loop.dependent].copy())
            closed[label] = q[-1].copy()
        except LoopClosureError as e:
            origin = "reference pose" if label == "start" else "start"
            raise ProblemError(
                f"{where}: key '{label}': the loops cannot be closed at the {label} pose, "
                f"reached from the {origin} along a straight line: {e}; expected a pose "
                f"the loops reach from the {origin}"
            ) from None
    return start, closed


# Slack (rad or m) on a dependent joint's closed pose against its range: the loop closure
# solves q to ‖h‖ < 1e-13 (loops.NEWTON_TOL), so a pose on a bound may land an ulp past it.
CLOSED_POSE_SLACK = 1e-9


def _check_dependent_poses(problem: Problem, model: Model, loop, closed, where: str) -> None:
    """The loops' dependent joints lie within their hard MJCF ranges (``[limits] joints =
    "hard"``) at the start and end poses, as the independent joints' poses must lie within
    their bounds (:func:`_bounds`): the spline fixes both poses, so the loops fix the
    dependent joints there too, and the range rows at the first and last nodes could only
    hold through a jump.  A soft range (a ``[bounds]`` entry naming a dependent joint, or an
    MJCF range with ``joints = "soft"``) is a penalty, not a bound: a fixed pose outside it
    is accepted and penalised (tests/test_closed_chain_solutions.py,
    ``test_dependent_joint_ranges_are_soft_penalties``)."""
    if problem.limits_joints != "hard":
        return
    ranges = _dependent_ranges(problem, model, loop, None, where)
    for label in ("start", "end"):
        for j, (a, b) in ranges.items():
            v = float(closed[label][j])
            if a - CLOSED_POSE_SLACK <= v <= b + CLOSED_POSE_SLACK:
                continue
            raise ProblemError(
                f"{where}: key '{label}': the loops put the dependent joint "
                f"{model.joint_names[j]!r} at {v:.6g} at the {label} pose, outside its MJCF "
                f"range [{a:.6g}, {b:.6g}] (SI units), a hard limit ([limits] joints = "
                f'"hard"); expected a {label} pose whose loop closure lies within it'
            )


def _objective(problem: Problem, stage, spline, quad, poses, cost, bounds, x0, names,
               extra, where: str):  # fmt: skip
    """The :class:`~lienewton.dynamics.objective.TrajectoryObjective` of the pieces;
    ``extra`` is (free_end (d,) bool, the ConstraintSpec or None)."""
    from lienewton.dynamics.objective import TrajectoryObjective

    (q0, qf), (lo, hi), (free_end, spec) = poses, bounds, extra
    try:
        return TrajectoryObjective(
            stage, spline, quad, q0, qf, cost,
            fix_acceleration=problem.fix_acceleration, terminal=problem.terminal,
            lower=lo, upper=hi, x0=x0, joint_names=names,
            free_end=free_end if free_end.any() else None, constraints=spec,
        )  # fmt: skip
    except ProblemError as e:
        raise ProblemError(f"{where}: {e}") from None


def _constraints(problem: Problem, model: Model, loop, coupled, stage, A, actuation, spline,
                 where: str, act: Actuation | None = None):  # fmt: skip
    """(the hard constraints, a ConstraintSpec or None when there are none; the line
    :attr:`BuiltProblem.infeasible_notes` gets for hard limits on a redundant split,
    :func:`_split_note`, or None).

    Rows at the cost's nodes (:mod:`lienewton.dynamics.limits`): the MJCF's ctrl and force
    limits (``[limits] actuators = "hard"``), ``[limits.force]``, the MJCF ranges of the
    dependent joints and the model's velocity limits (``[limits] joints = "hard"``),
    ``[limits.velocity]``; the passive rows of an under-actuated tree at their own
    collocation points (:func:`_passive_rows`); and the targets (:func:`_targets`).  Every
    inequality is tightened by ``[limits] margin``.
    """
    from lienewton.dynamics import limits
    from lienewton.dynamics.constraints import ConstraintSpec
    from lienewton.dynamics.outputs import stage_outputs

    names, alias = actuation
    layout = stage_outputs(stage).layout
    margin = problem.limits_margin
    rows = []
    if problem.limits_actuators == "hard" and model.actuators:
        rows.append(limits.actuator_rows(model, layout, names, margin, where))
    if problem.force_limits:
        rows.append(limits.user_force_rows(model, layout, names, alias, A,
                                           problem.force_limits, margin, where))  # fmt: skip
    split = _split_note(model, loop, coupled, A, names, rows)
    if problem.limits_joints == "hard":
        rows.append(limits.joint_range_rows(model, layout,
                                            _dependent_ranges(problem, model, loop, coupled,
                                                              where), margin))  # fmt: skip
    velocity = _velocity_limits(problem, model, loop, coupled, where)
    if velocity:
        rows.append(limits.velocity_rows(model, layout, velocity, margin))
    if margin > 0 and not any(r.rows for r in rows):  # only the limits above take a margin
        raise ProblemError(
            f"{where}: key 'limits.margin': margin {margin:g} given but the problem has no "
            "hard limits to tighten (no MJCF ctrlrange or forcerange with [limits] actuators "
            '= "hard", no [limits.force] or [limits.velocity], no dependent-joint range or '
            'URDF velocity with [limits] joints = "hard"); expected no margin, or a hard limit'
        )
    if act is not None and act.underactuated:
        rows.append(_passive_rows(problem, act, layout, coupled, spline, where))
    targets = _targets(problem, model, spline, where)
    spec = ConstraintSpec(tuple(rows), targets)
    return (None if spec.empty else spec), split


# |projection| of a row's force coefficients onto the split's freedom, relative to the
# row's, above which the row depends on the split (M's entries are O(1) gears)
SPLIT_TOL = 1e-9


def _split_note(model: Model, loop, coupled, A, names, rows) -> str | None:
    """The line :attr:`BuiltProblem.infeasible_notes` gets when hard limits act on the
    forces of redundant actuators, or None.

    With more actuators than the motions they reach, the forces u are the fixed weighted
    minimum-norm split of the joint torques (:mod:`lienewton.dynamics.coupled`, eqs. 64–73;
    the cost's weights Ŵ), not a split the solver chooses: a row c·u on them depends on the
    split when c has a part in null(Mᵀ), M = A E (na, d) the moment arms on the independent
    joints (forces that deliver no torque).  A limit on the joint torque (Aᵀu)_j does not.
    A closed chain's split is the loop's (G_aᵀ u = Gᵀ τ_r, state-dependent): every actuator
    row counts when the actuators outnumber the DOF.

    Args:
        A: (na, n) moment matrix of the forces u.
        names: (na,) their names.
        rows: the actuator NodeRows (ctrl, force and [limits.force] rows).
    """
    na = len(names)
    C = [r.K[i, :na] for r in rows for i in range(r.K.shape[0]) if np.any(r.K[i, :na])]
    if not na or not C:
        return None
    def tail(limited: list[str]) -> str:
        return ("another split of the same torques might meet them, so infeasible here does "
                "not mean no plan exists; [cost] weights choose the split (a larger weight on "
                f"{limited[0]!r} moves force off it onto the others)")

    if loop is not None:
        if na <= loop.dof:
            return None
        limited = sorted({names[k] for c in C for k in np.flatnonzero(c)})
        return (f"the hard limits on {limited} act on the weighted minimum-norm split of the "
                f"closed chain's joint torques among its {na} actuators {list(names)} for "
                f"{loop.dof} degrees of freedom (the paper's split, fixed by [cost] weights, "
                f"not one the solver chooses): {tail(limited)}")  # fmt: skip
    if coupled is None:  # a plain tree driven joint by joint: u = τ, no split
        return None
    M = np.asarray(A, dtype=float).reshape(na, model.n) @ np.asarray(coupled.E, dtype=float)
    scale = max(1.0, float(np.abs(M).max(initial=0.0)))
    live = np.flatnonzero(np.abs(M).max(axis=1, initial=0.0) > ACTUATION_TOL * scale)
    if live.size < 2:
        return None
    U, sv, _ = np.linalg.svd(M[live], full_matrices=True)
    r = int(np.sum(sv > ACTUATION_TOL * scale))
    N = U[:, r:]  # (live, live − r): force combinations that deliver no torque
    if not N.shape[1]:
        return None
    limited, traded = set(), set()
    for c in C:
        cl = c[live]
        free = N @ (N.T @ cl)
        if np.linalg.norm(free) <= SPLIT_TOL * max(np.linalg.norm(cl), 1e-300):
            continue  # a torque limit: the same for every split
        limited |= {int(live[i]) for i in np.flatnonzero(cl)}
        traded |= {int(live[i]) for i in np.flatnonzero(np.abs(free) > SPLIT_TOL)}
    if not limited:
        return None
    group = sorted(limited | traded)
    joints = [model.joint_names[int(coupled.independent[j])]
              for j in np.flatnonzero(np.any(M[group] != 0, axis=0))]  # fmt: skip
    which = f"joint {joints[0]!r}" if len(joints) == 1 else f"joints {joints}"
    lim = [names[k] for k in sorted(limited)]
    return (f"the hard limits on {lim} act on the weighted minimum-norm split of the torque "
            f"of {which} among its redundant actuators {[names[k] for k in group]} (the "
            f"paper's split, fixed by [cost] weights, not one the solver chooses): "
            f"{tail(lim)}")  # fmt: skip


def _soft_notes(problem: Problem, model: Model, loop, coupled) -> list[str]:
    """Lines for the model's joint limits that ``[limits] joints = "soft"`` leaves out
    (models/README.md, ``limits.joints``): a URDF's velocity limits (there is no velocity
    penalty) and the MJCF ranges of a coupled tree's moving followers (no range penalty on
    a tree), each not replaced by ``[limits.velocity]`` or ``[bounds]``."""
    if problem.limits_joints != "soft":
        return []
    out = []
    moving = _moving(model, loop, coupled)
    vel = [j for j in np.flatnonzero(np.isfinite(model.velocity_limit))
           if moving[j] and model.joint_names[j] not in problem.velocity_limits]
    if vel:
        listed = ", ".join(f"{model.joint_names[j]!r} ±{model.velocity_limit[j]:.6g} "
                           f"{'rad/s' if model.joint_types[j] == 'hinge' else 'm/s'}"
                           for j in vel)  # fmt: skip
        out.append(f'[limits] joints = "soft" leaves out the model\'s velocity limits of '
                   f"{listed} (there is no velocity penalty; \"hard\" makes them rows, "
                   "[limits.velocity] sets one)")  # fmt: skip
    if loop is None and coupled is not None:
        follow = [model.joint_names[j] for j in coupled.dependent
                  if moving[j] and model.limited[j]
                  and model.joint_names[j] not in problem.bounds]  # fmt: skip
        if follow:
            out.append(f'[limits] joints = "soft" leaves out the MJCF ranges of the coupled '
                       f"joints {follow} (a tree has no range penalty; \"hard\" makes them "
                       "rows)")  # fmt: skip
    return out


def _default(key: str):
    """The :class:`Problem` field's default (the value of a key the file leaves out)."""
    return Problem.__dataclass_fields__[key].default


def _unused_notes(problem: Problem, model: Model, loop, coupled, limits,
                  where: str) -> list[str]:  # fmt: skip
    """Lines for keys given a value that has nothing to act on (as a solver's "option ctol
    unused" note): ``[cost] range_weight`` without soft ranges (a tree, or a closed chain
    whose dependent joints have none), ``[cost] limit_weight`` without soft force limits,
    ``[limits] actuators``/``joints`` modes other than "hard" without any limit of their
    kind, and a URDF's ``<limit effort>`` (not applied: :func:`urdf_effort_note`)."""
    from lienewton.models.mjcf import urdf_effort_note

    out = []
    if problem.range_weight != _default("range_weight"):
        ranges = None if loop is None else _soft_ranges(problem, model, loop, where)
        if ranges is None:
            why = ("the model is a tree (no closed chain), which has no range penalty"
                   if loop is None else "no dependent joint of the closed chain has a soft "
                   'range (an MJCF range with [limits] joints = "soft", or [bounds])')  # fmt: skip
        else:
            why = ""
        if why:
            out.append(f"[cost] range_weight = {problem.range_weight:g} is unused: {why}")
    lim_lo, lim_hi = limits
    soft = bool(np.isfinite(lim_lo).any() or np.isfinite(lim_hi).any())
    if problem.limit_weight != _default("limit_weight") and not soft:
        out.append(f"[cost] limit_weight = {problem.limit_weight:g} is unused: no force has a "
                   "soft limit (no [cost] torque_limits, and no MJCF forcerange or ctrlrange "
                   'with [limits] actuators = "soft")')  # fmt: skip
    declared = any(np.isfinite(a.forcerange).any() or np.isfinite(a.ctrlrange).any()
                   for a in model.actuators)  # fmt: skip
    if problem.limits_actuators != "hard" and not declared:
        out.append(f'[limits] actuators = "{problem.limits_actuators}" has nothing to act on: '
                   "no actuator of the model declares a forcerange or ctrlrange")  # fmt: skip
    if loop is not None:
        dependent = [int(j) for j in loop.dependent]
    else:
        dependent = [] if coupled is None else [int(j) for j in coupled.dependent]
    ranged = any(model.limited[j] for j in dependent)
    if (problem.limits_joints != "hard" and not ranged
            and not np.isfinite(model.velocity_limit).any()):  # fmt: skip
        out.append(f'[limits] joints = "{problem.limits_joints}" has nothing to act on: the '
                   "model has no dependent joint with an MJCF range (a coupling's follower, a "
                   "closed chain's passive joint) and no URDF velocity limit")  # fmt: skip
    efforts = {name: v for name, v in model.urdf_effort
               if name not in problem.force_limits and name not in problem.torque_limits}
    if efforts and not model.actuators:
        out.append(urdf_effort_note(efforts))
    return out


def _keyframe_notes(problem: Problem, model: Model) -> list[str]:
    """Lines for a ``start``/``end`` keyframe's ``ctrl``, which the plan's forces replace."""
    out = []
    for key, name in (("start", problem.start_keyframe), ("end", problem.end_keyframe)):
        for kname, _, _, ctrl in model.keyframe_states:
            if kname == name and np.any(ctrl != 0):
                shown = ", ".join(f"{float(v):.6g}" for v in ctrl)
                out.append(f"{key} = {name!r}: the keyframe's ctrl [{shown}] is not used (the "
                           "plan chooses the actuator forces; only its pose is used)")  # fmt: skip
    return out


PASSIVE_NODES = "passive joints"  # the name of the collocation points' node set


def _passive_rows(problem: Problem, act: Actuation, layout, coupled, spline, where: str):
    """τ_p = Nᵀ Eᵀ τ = 0 (module docstring) at the collocation points: ``[collocation]
    points_per_span`` (default :func:`collocation_points`) Gauss–Legendre points on every
    span, a node set of their own.

    Their between-node limits are ±inf: between the points τ_p is the transcription's
    defect, not a limit excess (the validation reports it on a 10× finer grid,
    ``lienewton.harness.validation.passive``), so the limits' between-node report
    (:meth:`~lienewton.dynamics.constraints.TrajectoryConstraints.between_nodes`) leaves
    them out.
    """
    from lienewton.dynamics.constraints import NodeRows
    from lienewton.dynamics.nodes import NodeSet

    points = collocation_points(problem, spline)
    if not 1 <= points <= 64:
        raise ProblemError(f"{where}: key 'collocation.points_per_span': got {points}, expected "
                           "an integer in [1, 64]")  # fmt: skip
    n = layout.n
    p = act.passive.shape[0]
    K = np.zeros((p, layout.size))
    K[:, layout.tau(0) : layout.tau(0) + n] = act.passive @ coupled.E.T
    zero = np.zeros(p)
    labels = tuple(f"{lab} = 0 {unit}" for lab, unit in zip(act.labels, act.units,
                                                           strict=True))  # fmt: skip
    return NodeRows(K, zero, zero, zero, labels, np.full(p, -np.inf), np.full(p, np.inf),
                    NodeSet.gauss(spline, points, PASSIVE_NODES))  # fmt: skip


def _check_determined(problem: Problem, obj, act: Actuation | None, where: str) -> None:
    """Refuse equalities that leave the cost nothing to minimise: the passive rows (p joints
    × P points × S spans) and the targets' rows at least the free parameters N, with the
    arithmetic (module docstring)."""
    if act is None or not act.underactuated:
        return
    spline = obj.spline
    S = len(spline.spans)
    P = collocation_points(problem, spline)
    p = act.passive.shape[0]
    passive = p * P * S
    targets = sum(t.rows for t in obj.constraints.target_list) if obj.constraints else 0
    rows = passive + targets
    if rows < obj.n:
        return
    nfree = obj.n_regular // obj.d
    ends = f" + {obj.free_end.size} free ends" if obj.free_end.size else ""
    extra = f" + {targets} target rows" if targets else ""
    key = ("collocation.points_per_span" if problem.collocation_points is not None
           else "spline.continuity")  # fmt: skip
    raise ProblemError(
        f"{where}: key '{key}': {p} passive row(s) × {P} collocation points per span × {S} "
        f"spans = {passive} equalities τ_p = 0{extra} against N = {obj.d} joints × {nfree} "
        f"free control points{ends} = {obj.n} free parameters of the C{spline.continuity} "
        f"spline ({spline.degree - spline.continuity} new control points per joint and "
        "span): the equalities over-determine the motion; expected fewer equalities than "
        "free parameters (the default: continuity = 1 with degree − 1 points per span)"
    )


def _moving(model: Model, loop, coupled) -> np.ndarray:
    """(n,) bool: joints that move with the spline (a held or locked joint does not)."""
    if coupled is not None:
        return np.any(coupled.E != 0, axis=1)
    return np.ones(model.n, dtype=bool)


def _dependent_ranges(problem: Problem, model: Model, loop, coupled, where: str):
    """joint index -> MJCF range (SI) of the dependent joints (a coupling's follower, a
    closed chain's passive joint) that no [bounds] entry makes a soft range; a joint the
    couplings hold still is checked once instead, naming the [hold]."""
    if loop is not None:
        dependent = [int(j) for j in loop.dependent]
    elif coupled is not None:
        dependent = [int(j) for j in coupled.dependent]
    else:
        return {}
    moving = _moving(model, loop, coupled)
    out = {}
    for j in dependent:
        name = model.joint_names[j]
        if not model.limited[j] or name in problem.bounds:
            continue
        lo, hi = float(model.range[j, 0]), float(model.range[j, 1])
        if not moving[j]:  # q_j = c_j always
            v = float(coupled.c[j])
            if not lo <= v <= hi:
                raise ProblemError(
                    f"{where}: key 'hold': joint {name!r} is held at {v:.6g} (SI units), "
                    f"outside its MJCF range [{lo:.6g}, {hi:.6g}]; expected a value in range"
                )
            continue
        out[j] = (lo, hi)
    return out


def _velocity_limits(problem: Problem, model: Model, loop, coupled, where: str):
    """joint index -> (lo, hi) rad/s or m/s: ``[limits.velocity]``, and the model's own
    (a URDF's) with ``[limits] joints = "hard"``; joints held still are left out."""
    out = {}
    if problem.limits_joints == "hard":
        for j in np.flatnonzero(np.isfinite(model.velocity_limit)):
            v = float(model.velocity_limit[j])
            out[int(j)] = (-v, v)
    for name, (lo, hi) in problem.velocity_limits.items():
        if name not in model.joint_names:
            raise ProblemError(
                f"{where}: key 'limits.velocity.{name}': no such joint; expected one of "
                f"{list(model.joint_names)}"
            )
        j = model.joint_index(name)
        t = model.joint_types[j]
        out[j] = (float(to_si(t, lo)), float(to_si(t, hi)))
    moving = _moving(model, loop, coupled)
    return {j: v for j, v in out.items() if moving[j]}


def _target_frames(problem: Problem, model: Model, where: str):
    """[(spec, kind, name, frame)] of the ``[[target]]`` tables: kind "site" or "body",
    frame the model's :class:`~lienewton.models.model.Site` or ``Body``; an unknown name is
    refused, listing the frames a target can take."""
    out = []
    for spec in problem.targets:
        kind = "site" if spec.site is not None else "body"
        name = spec.site if spec.site is not None else spec.body
        frames = model.sites if kind == "site" else model.bodies
        if name not in [f.name for f in frames]:
            # the frames a target can take: named, and moved by a joint (_target_joints)
            named = [f.name for f in frames if f.name and f.frame >= 0]
            if named:
                raise ProblemError(f"{where}: key '{spec.key}.{kind}': no {kind} {name!r} in "
                                   f"{problem.mjcf}; expected one of the "
                                   f"{'sites' if kind == 'site' else 'bodies'} a joint "
                                   f"moves, {named}")  # fmt: skip
            # no site to offer (a problem's model has a moving body): offer the bodies
            bodies = [b.name for b in model.bodies if b.name and b.frame >= 0]
            raise ProblemError(
                f"{where}: key '{spec.key}.site': no site {name!r}: {problem.mjcf} has no "
                f"named site that a joint moves; expected 'body' instead, naming one of its "
                f"moving bodies {bodies} (or a <site> added to the model)"
            )
        frame = (model.sites[model.site_index(name)] if kind == "site"
                 else model.bodies[model.body_index(name)])  # fmt: skip
        out.append((spec, kind, name, frame))
    return out


def _chain(model: Model, frame: int) -> list[int]:
    """The joint frames from joint frame ``frame`` to the world (its kinematic chain, the
    joints its pose depends on); empty for the world (-1)."""
    out = []
    while frame >= 0:
        out.append(frame)
        frame = int(model.parent[frame])
    return out


def _target_joints(problem: Problem, model: Model, loop, coupled, names, where: str
                   ) -> frozenset[str]:  # fmt: skip
    """The independent joints (of ``names``) that some ``[[target]]``'s frame moves with:
    those ``[end]`` may leave out (a free end the target decides).

    A frame moves with the joints of its chain from the world; with couplings, with the
    independent joints they map onto those (a nonzero column of E on the chain); in a
    closed chain a dependent joint on the chain moves with every independent joint (the
    loop closure; free ends are refused there anyway, :func:`_end_poses`).

    Raises:
        ProblemError: a target on a frame no joint moves (the world body, a body welded to
            it, or one whose joints [hold] or the couplings keep still), naming the target,
            the frame and why.
    """
    out: set[str] = set()
    for spec, kind, name, frame in _target_frames(problem, model, where):
        chain = _chain(model, int(frame.frame))
        if loop is not None:
            dependent = set(int(j) for j in loop.dependent)
            moved = (set(names) if dependent & set(chain)
                     else {model.joint_names[j] for j in chain})  # fmt: skip
        elif coupled is not None:
            cols = np.flatnonzero(np.any(np.asarray(coupled.E)[chain] != 0, axis=0))
            moved = {names[k] for k in cols}
        else:
            moved = {model.joint_names[j] for j in chain}
        if not moved:
            key = f"{where}: key '{spec.key}.{kind}': {kind} {name!r}"
            if not chain:
                raise ProblemError(
                    f"{key} is fixed to the world (the world body, or welded to it: no joint "
                    "between them), so no plan moves it; expected a site or body that a joint "
                    "moves"
                )
            joints = [model.joint_names[j] for j in reversed(chain)]
            held = [j for j in joints if j in problem.hold]
            why = ("[hold] and the model's couplings keep" if len(held) < len(joints)
                   else "[hold] keeps")  # fmt: skip
            raise ProblemError(
                f"{key} moves only with the joints {joints}, which {why} still, so no "
                "plan moves it; expected a site or body that a moving joint carries"
            )
        out |= moved
    return frozenset(out)


def _targets(problem: Problem, model: Model, spline, where: str):
    """The ``[[target]]`` tables as :class:`~lienewton.dynamics.targets.Target` s, each
    refused if its position is beyond its chain's reach
    (:func:`~lienewton.dynamics.targets.check_reach`)."""
    from lienewton.dynamics.kinematics import quat_to_rotation
    from lienewton.dynamics.targets import Target, check_reach

    out = []
    for spec, kind, name, frame in _target_frames(problem, model, where):
        time = spline.t_f if spec.time is None else float(spec.time)
        if not 0 <= time <= spline.t_f:
            raise ProblemError(
                f"{where}: key '{spec.key}.time': {time:.6g} s, expected a time in [0, t_f = "
                f"{spline.t_f:g}] s"
            )
        rot = None
        if spec.orientation is not None:
            rot = quat_to_rotation(spec.orientation, f"{where}: key '{spec.key}.orientation'")
        pos = None if spec.position is None else np.array(spec.position, dtype=float)
        target = Target(f"{spec.key} ({kind} {name!r})", frame, time, pos, rot)
        check_reach(model, target, where)
        out.append(target)
    return tuple(out)


def _check_constraints(obj, where: str) -> None:
    """A constrained problem's rows that no free parameter moves (a target at t = 0, or at
    t_f with its chain's joints all in [end]) must hold at x0
    (:func:`~lienewton.dynamics.constraints.check_fixed_rows`)."""
    if obj.constraints is None:
        return
    from lienewton.dynamics.constraints import check_fixed_rows

    check_fixed_rows(obj.constraints, obj.x0, where)


def _check_finite(obj, problem: Problem, where: str) -> None:
    """J at x0 is finite (or the loops cannot close there, which a run reports itself).

    Values that each pass their own check can still overflow J together (fuzzed: t_f =
    1e-200 s gave NaN, a weight of 1e308 or an external torque of 1e300 gave +inf).  Such
    a problem is refused here, naming the keys that scale J, instead of ending every run
    non_finite.  A loop that cannot close at x0 is not this error: that run ends
    non_finite with the failed closure in its message (README, "Closed chains").
    """
    with np.errstate(all="ignore"):
        f0 = obj.fun(obj.x0)
    if not math.isfinite(f0) and not obj.infeasible:
        raise ProblemError(
            f"{where}: J at the initial guess is {f0}, not a finite number: the magnitudes "
            f"of the keys 't_f' ({problem.t_f:.6g} s), 'cost', 'external_torques', "
            "'terminal' and 'initial_guess', or the MJCF's masses and lengths, overflow "
            "floating point; expected values for which J is finite"
        )
    if obj.infeasible or not math.isfinite(f0):
        return
    with np.errstate(all="ignore"):
        g = np.asarray(obj.grad(obj.x0)[1], dtype=float)
        top = float(np.max(np.abs(g), initial=0.0))
    # A finite ∇J whose squares overflow (entries ~1e301) is fine: the solvers and the
    # harness take scaled norms (solvers.tracker.safe_norm, BLAS nrm2).
    if not math.isfinite(top):
        raise ProblemError(
            f"{where}: ∇J at the initial guess overflows (largest |entry| {top:.3g}; J is "
            f"{f0:.3g}): {_gradient_scales(problem)} scale it past floating point's range; "
            "expected smaller weights, for which ∇J is finite"
        )


def _gradient_scales(problem: Problem) -> str:
    """The keys that scale ∇J, with their values: the likely cause of its overflow."""
    keys = []
    if problem.weights:
        name, w = max(problem.weights.items(), key=lambda kv: abs(kv[1]))
        keys.append(f"'cost.weights.{name}' ({w:.3g})")
    if problem.torque_limits or problem.limits_actuators == "soft":
        keys.append(f"'cost.limit_weight' ({problem.limit_weight:.3g})")
    if problem.terminal is not None:
        keys.append(f"'terminal' ({problem.terminal[0]:.3g}, {problem.terminal[1]:.3g})")
    keys.append(f"'t_f' ({problem.t_f:.6g} s)")
    if problem.external_torques:
        keys.append("'external_torques'")
    return "the keys " + ", ".join(keys)
