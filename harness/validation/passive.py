"""The passive torque of an under-actuated plan, by MuJoCo's terms (issue 24).

A tree with passive joints is planned with τ_p = Nᵀ Eᵀ τ = 0 at the collocation points only
(``lienewton.dynamics.build``: by default 2 Gauss–Legendre points per span of a C1 cubic
spline).  Between the points τ_p is not zero: it is what the plan asks of a joint that no
actuator drives, the transcription's defect, and the replay's drift grows with it.  This
module measures it from MuJoCo alone (:func:`passive_torque`), with

    τ_p(t) = Nᵀ Eᵀ (M q̈ + bias + armature·q̈ − qfrc_passive − τ_ext)

(``replay_model.equality_terms``: ``mj_rne`` plus armature, MuJoCo's passive forces; the
constraint forces of held joints drop out through Eᵀ, whose rows vanish on them), at

* the collocation points themselves (what the solver imposed: ≈ 0, its feasibility
  tolerance), and
* an even grid :data:`FACTOR` times as fine as the collocation points over [0, t_f]
  (FACTOR · (points per span) · S + 1 times, both ends included: the grid of the
  independent CasADi transcription, tests/swingup_peer.py, so the two figures compare).

The inverse-dynamics criterion of an under-actuated plan compares only what the actuators
deliver (:func:`actuated_inverse_error`): the reduced generalized force Eᵀ(τ_MuJoCo − Bᵀu −
τ_ext) with its passive part N Nᵀ removed, relative to ‖τ_MuJoCo‖, at the cost's nodes; the
passive part is this module's report, not an error of the forces.

Units: N·m on hinges, N on slides (a coupled passive direction mixes them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from lienewton.harness.validation.replay_model import dense_model, equality_terms, external_torques

FACTOR = 10  # the grid is this many times as fine as the collocation points


@dataclass(frozen=True)
class PassiveTorque:
    """τ_p of a plan at its collocation points and between them (module docstring).

    Attributes:
        labels: (p,) the passive rows ("passive joint 'shoulder' torque").
        units: (p,) "N·m", "N" or "N·m or N".
        points: collocation points per span.
        spans: knot spans S.
        at_points: max |τ_p| at the collocation points, over rows and points.
        between: max |τ_p| on the fine grid (FACTOR × the points).
        between_per_row: (p,) the same per row.
        worst_time: s, where ``between`` is reached.
        grid: the fine grid's size.
    """

    labels: tuple[str, ...]
    units: tuple[str, ...]
    points: int
    spans: int
    at_points: float
    between: float
    between_per_row: tuple[float, ...]
    worst_time: float
    grid: int

    def lines(self) -> list[str]:
        """The report's lines: the figures and what they mean."""
        per = zip(self.labels, self.between_per_row, self.units, strict=True)
        rows = ", ".join(f"{lab} {v:.3g} {u}" for lab, v, u in per)
        return [
            f"passive torque (MuJoCo's inverse dynamics; no actuator drives it, the replay "
            f"applies none): max {self.at_points:.3g} at the {self.points * self.spans} "
            f"collocation points ({self.points} per span, where the plan imposes 0)",
            f"passive torque between the collocation points, on a {FACTOR}x finer grid "
            f"({self.grid} times): max {rows} (at t = {self.worst_time:.4g} s); it is the "
            "transcription's defect and falls as the spans are refined "
            "(docs/underactuated.md)",
        ]

    def to_json(self) -> dict[str, Any]:
        def num(v):
            return float(v) if math.isfinite(v) else None

        return {
            "rows": list(self.labels),
            "units": list(self.units),
            "collocation_points_per_span": self.points,
            "spans": self.spans,
            "at_collocation_points": num(self.at_points),
            "between_points": num(self.between),
            "between_points_per_row": [num(v) for v in self.between_per_row],
            "worst_time": self.worst_time,
            "grid": self.grid,
            "grid_factor": FACTOR,
        }


def _passive_map(built) -> np.ndarray:
    """(p, n) Nᵀ Eᵀ: joint torques ↦ the passive rows."""
    E = built.objective.stage.E
    return built.actuation.passive @ E.T


def _passive_rows(built, x, t, force) -> np.ndarray:
    """τ_p (T, p) = Nᵀ Eᵀ (force(m, d, q, q̇, q̈) − τ_ext) at times t (T,): the one loop of
    :func:`passive_values` and :func:`qfrc_inverse_passive`, which differ in the
    generalised force (MuJoCo's terms or ``mj_inverse``'s ``qfrc_inverse``)."""
    obj = built.objective
    m, d = dense_model(built)
    q, qd, qdd = obj.joint_states(x, np.asarray(t, dtype=float))
    K = _passive_map(built)
    ext = external_torques(built)
    out = np.empty((q.shape[0], K.shape[0]))
    for s in range(q.shape[0]):
        out[s] = K @ (force(m, d, q[s], qd[s], qdd[s]) - ext)
    return out


def _equality_force(m, d, q, qd, qdd) -> np.ndarray:
    _, _, rne, passive = equality_terms(m, d, q, qd, qdd)
    return rne - passive


def _inverse_force(m, d, q, qd, qdd) -> np.ndarray:
    d.qpos[:], d.qvel[:], d.qacc[:] = q, qd, qdd
    mujoco.mj_inverse(m, d)
    return d.qfrc_inverse


def passive_values(built, x, t) -> np.ndarray:
    """τ_p (T, p) at times t (T,) by MuJoCo's terms (module docstring)."""
    return _passive_rows(built, x, t, _equality_force)


def collocation_times(built) -> np.ndarray:
    """The collocation points' times (the passive rows' node set)."""
    from lienewton.dynamics.build import PASSIVE_NODES

    for _, nodes in built.objective.constraints.node_rows:
        if nodes.name == PASSIVE_NODES:
            return np.asarray(nodes.t)
    raise ValueError("the problem has no passive rows")


def passive_torque(built, x) -> PassiveTorque | None:
    """The report of the module docstring; None for a plan without passive joints."""
    if not getattr(built, "underactuated", False):
        return None
    obj = built.objective
    tc = collocation_times(built)
    spans = len(obj.spline.spans)
    points = tc.size // spans
    at = np.abs(passive_values(built, x, tc))
    grid = np.linspace(0.0, obj.spline.t_f, FACTOR * tc.size + 1)
    fine = np.abs(passive_values(built, x, grid))
    worst = float(fine.max()) if np.all(np.isfinite(fine)) else math.nan
    s = int(np.argmax(np.nan_to_num(fine, nan=np.inf).max(axis=1)))
    act = built.actuation
    return PassiveTorque(act.labels, act.units, points, spans,
                         float(at.max()) if np.all(np.isfinite(at)) else math.nan, worst,
                         tuple(float(v) for v in fine.max(axis=0)), float(grid[s]),
                         grid.size)  # fmt: skip


def actuated_inverse_error(built, x) -> float:
    """max over the cost's nodes of ‖(I − N Nᵀ) Eᵀ (qfrc_inverse − Bᵀu − τ_ext)‖ / ‖qfrc‖
    (module docstring): mj_inverse against the planned forces on what they can drive."""
    obj = built.objective
    m, d = dense_model(built)
    q, qd, qdd = obj.joint_states(x, obj.quad.t)
    u = obj.torques(x, obj.quad.t)
    ext = external_torques(built)
    E = obj.stage.E
    N = built.actuation.passive  # (p, d), orthonormal rows
    keep = np.eye(N.shape[1]) - N.T @ N
    errors = []
    for s in range(q.shape[0]):
        _, B, rne, passive = equality_terms(m, d, q[s], qd[s], qdd[s])
        ref = rne - passive  # mj_inverse's qfrc_inverse without constraint forces
        r = keep @ (E.T @ (ref - B.T @ u[s] - ext))
        errors.append(float(np.linalg.norm(r) / max(np.linalg.norm(E.T @ ref), 1e-12)))
    a = np.asarray(errors)
    return float(a.max()) if a.size and np.all(np.isfinite(a)) else (0.0 if not a.size
                                                                     else math.nan)  # fmt: skip


def qfrc_inverse_passive(built, x, t) -> np.ndarray:
    """τ_p (T, p) from ``mj_inverse``'s ``qfrc_inverse`` itself (armature, damping and
    springs included) on a tree without equalities: the tests' independent check of the
    rows at the optimum."""
    return _passive_rows(built, x, t, _inverse_force)


def notes(built, x) -> list[str]:
    """The validation's lines for an under-actuated plan (none for others): the passive
    torque (:func:`passive_torque`) and how the verdict treats the open-loop replay."""
    report = passive_torque(built, x)
    if report is None:
        return []
    return report.lines() + [
        "under-actuated: the replay applies only the actuator forces (the passive joints "
        "get none); a swing-up to an unstable pose drifts open loop, so the verdict is "
        "decided by the windowed replay, restarted from the plan every window, whenever "
        "the full replay drifts beyond its threshold; the inverse-dynamics check compares "
        "the forces the actuators deliver (the passive torque is the lines above)"
    ]
