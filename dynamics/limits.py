"""Actuator and joint limits as rows on the stage outputs (issue 19 §2).

Each limit is one :class:`~lienewton.dynamics.constraints.NodeRows` row, linear in the
node outputs o = (u, τ, q, q̇, q̈) (:mod:`lienewton.dynamics.outputs`), imposed at every node
of the cost's Gauss–Legendre rule.

Actuator limits, as MuJoCo applies them (``mj_fwdActuation``): the control is clamped to
``ctrlrange`` when ``ctrllimited`` (and the ``clampctrl`` flag is on), the force is
gain·ctrl + b₀ + b₁L + b₂L̇ with L = moment·q and L̇ = moment·q̇ the actuator's length and
velocity, and then the force is clamped to ``forcerange`` when ``forcelimited``
(``models.mjcf`` keeps both as MuJoCo compiled them, ``autolimits`` included: an
unlimited side is ±inf).  So a planned force u_k is delivered exactly by a control in
range when

    ctrl row:   (u_k − b₀ − b₁ moment·q − b₂ moment·q̇) / gain ∈ ctrlrange,
    force row:  u_k ∈ forcerange.

The ctrl row is the control that gives u_k at the node's state, in the control's units
(N·m for a gear-1 motor, rad for a position servo's ctrl), so the sign of the gain needs
no case: a motor (no bias) gets the plain bounds gain × ctrlrange, a servo bounds that
move with the state.  MuJoCo clamps the force *after* the control, so forcerange wins:
where every control in range would give a force beyond forcerange, MuJoCo still delivers
the forcerange bound itself.  That single saturated force is the only one MuJoCo delivers
that these rows exclude (they ask for an in-range control that gives u_k unclamped); a
plan resting on it depends on the clamp, which the replay's clamping check reports.  A
joint's (or tendon's) ``actuatorfrcrange`` is folded into its single actuator's forcerange
by the loader.  A gain of 0 (force independent of the control) is refused.

On redundant actuators (more than the motions they reach) u_k is the fixed weighted
minimum-norm split of the joint torques (``[cost] weights``), not a split the solver
chooses, so these rows bound that split: a problem can end ``infeasible`` although another
split would meet them.  ``build`` records this (``dynamics/build.py``, ``_split_note``) as
a note that ``solve`` prints after an infeasible end.

Limits the problem adds (always hard): ``[limits.force]`` bounds an actuator's force u_k
(named by actuator, or by the joint a single actuator drives, as ``[cost]`` tables do) or,
for any other joint, the torque the actuators apply there, (Aᵀu)_j; ``[limits.velocity]``
bounds q̇_j.

Joint limits: the control-point bounds keep every *independent* joint inside its range at
every time (the convex hull of a B-spline), so they get no rows.  A *dependent* joint (a
coupling's follower, a closed chain's passive joint) cannot be reached by those bounds;
its MJCF range becomes the row q_j ∈ range at the nodes.  Velocity limits (URDF
``<limit velocity>``, ``Model.velocity_limit``, and ``[limits.velocity]``) are rows
q̇_j ∈ [−v, v] for any joint.

``[limits] margin`` (a fraction, default 0) tightens every node limit [lo, hi] to
[lo + δ, hi − δ], δ = margin · (hi − lo)/2 (half the range; for a ctrl row half the
control range, in control units), so that the small excess between nodes
(:meth:`~lienewton.dynamics.constraints.TrajectoryConstraints.between_nodes`) stays
inside the real limit; a one-sided limit moves by margin · |bound|.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from lienewton.dynamics.constraints import NodeRows
from lienewton.dynamics.outputs import OutputLayout
from lienewton.models.errors import ProblemError
from lienewton.models.model import Model

__all__ = [
    "actuator_rows",
    "joint_range_rows",
    "tighten",
    "user_force_rows",
    "velocity_rows",
]

MODES = ("hard", "soft", "off")


def tighten(lo, hi, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """[lo, hi] moved inward by margin · (hi − lo)/2 (margin · |bound| on a one-sided limit).

    Args:
        lo, hi: (r,) limits, ±inf for a missing side.
        margin: fraction in [0, 1).
    """
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    if margin == 0:
        return lo.copy(), hi.copy()
    both = np.isfinite(lo) & np.isfinite(hi)
    with np.errstate(invalid="ignore"):  # hi/2 − lo/2: (hi − lo)/2 overflows near ±1.8e308
        half = np.where(both, hi / 2 - lo / 2, np.nan)
    d_lo = np.where(both, margin * half, margin * np.abs(np.where(np.isfinite(lo), lo, 0.0)))
    d_hi = np.where(both, margin * half, margin * np.abs(np.where(np.isfinite(hi), hi, 0.0)))
    return lo + d_lo, hi - d_hi


def _unit(model: Model, j: int, rate: bool = False) -> str:
    base = "rad" if model.joint_types[j] == "hinge" else "m"
    return base + ("/s" if rate else "")


def _rows(layout: OutputLayout, entries, margin: float) -> NodeRows:
    """NodeRows from [(coefficients {index: value}, k0, lo, hi, label)]."""
    r = len(entries)
    K = np.zeros((r, layout.size))
    k0, lo, hi, labels = np.zeros(r), np.zeros(r), np.zeros(r), []
    for i, (coef, c0, a, b, label) in enumerate(entries):
        for idx, v in coef.items():
            K[i, idx] += v
        k0[i], lo[i], hi[i] = c0, a, b
        labels.append(label)
    tlo, thi = tighten(lo, hi, margin)
    return NodeRows(K, k0, tlo, thi, tuple(labels), lo, hi)


def actuator_rows(model: Model, layout: OutputLayout, names: Sequence[str], margin: float,
                  where: str) -> NodeRows:  # fmt: skip
    """The ctrl and force rows of every actuator whose MJCF declares the limit (module
    docstring): ctrl rows first, then force rows.

    Args:
        model: the model; its actuators are the outputs u (in order).
        layout: the stage's output layout.
        names: (na,) actuator names for the labels.
        margin: ``[limits] margin``.
        where: the file, for messages.
    Raises:
        ProblemError: a ctrl-limited actuator with gain 0, naming it.
    """
    ctrl, force = [], []
    for k, a in enumerate(model.actuators):
        name = names[k]
        lo, hi = (float(v) for v in a.ctrlrange)
        if np.isfinite(lo) or np.isfinite(hi):
            g = float(a.gain)
            if g == 0:
                raise ProblemError(
                    f"{where}: actuator {name!r}: gain 0 with a ctrlrange, so its force does "
                    "not depend on ctrl; expected a non-zero gain (or [limits] actuators = "
                    '"off")'
                )
            b0, b1, b2 = (float(v) for v in a.bias)
            moment = np.asarray(a.moment, dtype=float)
            coef = {layout.u(k): 1.0 / g}
            for j in np.flatnonzero(moment):
                if b1:
                    coef[layout.q(j)] = coef.get(layout.q(j), 0.0) - b1 * moment[j] / g
                if b2:
                    coef[layout.qd(j)] = coef.get(layout.qd(j), 0.0) - b2 * moment[j] / g
            ctrl.append((coef, -b0 / g, lo, hi, f"actuator {name!r} ctrl in [{lo:.6g}, {hi:.6g}]"))
        flo, fhi = (float(v) for v in a.forcerange)
        if np.isfinite(flo) or np.isfinite(fhi):
            force.append(({layout.u(k): 1.0}, 0.0, flo, fhi,
                          f"actuator {name!r} force in [{flo:.6g}, {fhi:.6g}]"))  # fmt: skip
    return _rows(layout, ctrl + force, margin)


def user_force_rows(model: Model, layout: OutputLayout, names: Sequence[str],
                    alias: Mapping[str, int], A: np.ndarray,
                    table: Mapping[str, tuple[float, float]], margin: float,
                    where: str) -> NodeRows:  # fmt: skip
    """``[limits.force]``: name -> (lo, hi) in N·m or N.

    A name is an actuator (u_k), a joint one actuator drives alone (that actuator's u_k,
    as in ``[cost]``), or another joint: the torque the actuators apply there, (Aᵀu)_j.

    Raises:
        ProblemError: an unknown name, or a joint no actuator drives.
    """
    entries = []
    for name, (lo, hi) in table.items():
        key = f"limits.force.{name}"
        if name in names:
            k = list(names).index(name)
            coef, what = {layout.u(k): 1.0}, f"actuator {name!r} force"
        elif name in alias:
            k = alias[name]
            coef, what = {layout.u(k): 1.0}, f"actuator {names[k]!r} (joint {name!r}) force"
        elif name in model.joint_names:
            j = model.joint_index(name)
            col = np.asarray(A, dtype=float)[:, j]
            if not np.any(col):
                raise ProblemError(
                    f"{where}: key '{key}': no actuator drives joint {name!r}; expected an "
                    f"actuator or a driven joint, one of {list(names)}"
                )
            coef = {layout.u(k): float(col[k]) for k in np.flatnonzero(col)}
            what = f"joint {name!r} actuator torque"
        else:
            raise ProblemError(
                f"{where}: key '{key}': no such actuator or joint; expected one of "
                f"{list(names) + [a for a in alias if a not in names]}"
            )
        entries.append((coef, 0.0, lo, hi, f"{what} in [{lo:.6g}, {hi:.6g}] ([limits.force])"))
    return _rows(layout, entries, margin)


def joint_range_rows(model: Model, layout: OutputLayout, ranges: Mapping[int, tuple[float, float]],
                     margin: float) -> NodeRows:  # fmt: skip
    """q_j ∈ [lo, hi] (SI) for the joints of ``ranges`` (index -> (lo, hi))."""
    entries = [({layout.q(j): 1.0}, 0.0, lo, hi,
                f"joint {model.joint_names[j]!r} position in [{lo:.6g}, {hi:.6g}] "
                f"{_unit(model, j)}") for j, (lo, hi) in ranges.items()]  # fmt: skip
    return _rows(layout, entries, margin)


def velocity_rows(model: Model, layout: OutputLayout, limits: Mapping[int, tuple[float, float]],
                  margin: float) -> NodeRows:  # fmt: skip
    """q̇_j ∈ [lo, hi] (SI) for the joints of ``limits`` (index -> (lo, hi))."""
    entries = [({layout.qd(j): 1.0}, 0.0, lo, hi,
                f"joint {model.joint_names[j]!r} velocity in [{lo:.6g}, {hi:.6g}] "
                f"{_unit(model, j, rate=True)}") for j, (lo, hi) in limits.items()]  # fmt: skip
    return _rows(layout, entries, margin)
