"""Report folders: one folder per run, under ``reports/``.

:class:`ReportWriter` collects the solver runs of one or more problems (a
:class:`ProblemReport` each) and writes them into one folder:

* ``results.csv`` — one row per (problem, solver): status, converged, iterations,
  nfev / ngev / nhev, cost (final J), grad_norm, wall_time_s, best_cost, time_to_best_s,
  message. A problem that could not be solved has one row per solver it would have run,
  with status ``not_supported`` (or ``error``), its message and no numbers.
* ``iterations.csv`` — every solver's history: problem, solver, iteration, J, grad_norm,
  step, elapsed_s (``nit + 1`` rows a run: iteration 0 is the starting point).
* ``recording.rrd`` — a rerun recording: per-solver convergence scalars
  ``convergence/<problem>/<solver>/J`` and ``…/grad_norm`` on the ``iteration`` sequence
  timeline; on the ``time`` timeline (seconds) the shown solution's torques
  ``<problem>/torque/<actuator>`` and joint positions ``<problem>/q/<joint>`` (rad or m),
  and the body poses (``rr.Transform3D``, world frame, from ``mujoco.mj_kinematics``) of the
  plan ``<problem>/plan/<body>`` and of its MuJoCo replay ``<problem>/replay/<body>``, each
  with the body's geoms (capsules, boxes, cylinders, spheres) as static children
  ``…/<body>/geoms``; the replay's joint positions are ``<problem>/q_replay/<joint>``.
* ``convergence_<problem>.png`` — log₁₀‖g‖ against iteration per solver (the paper's Fig. 3);
  ``torques_<problem>.png`` — the shown solution's torques;
  ``snapshots_<problem>.png`` — stick figures of the initial motion (x0, top row) above the
  optimised one (bottom row), MuJoCo's body and geom positions projected on the x–z plane
  (the paper's Fig. 5).
* ``summary.md`` — per problem the Table-I style table (Markdown), the MuJoCo validation
  figures and the plots; then any extra sections the caller adds.

The *shown solution* of a problem is its converged run with the lowest J; if no run
converged, the best point (``best_x``) of the run with the lowest ``best_fun``, labelled as
not converged.

Every file is written under a temporary name in the report folder and renamed over the
final name (:func:`atomic_write`), so a crash never leaves a half-written file in place of
a previous one. Writing into a folder that already exists is an error
(:class:`ReportExistsError`) unless ``force=True``; with ``force`` the files of this
report replace the old ones, and plots of problems no longer in the report are removed.
"""

from __future__ import annotations

import math
import os
import re
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from harness import report
from models.errors import LieNewtonError
from solvers.result import Result

RESULTS_CSV = "results.csv"
ITERATIONS_CSV = "iterations.csv"
RECORDING = "recording.rrd"
SUMMARY = "summary.md"
PLOT_KINDS = ("convergence", "torques", "snapshots")
TMP_MARK = ".tmp-"  # temporary files are ".<name>.tmp-<random>"
APPLICATION_ID = "lienewton"
PLAN_RATE = 100.0  # samples per second of the plan on the recording's time timeline
SNAPSHOTS = 6  # stick figures per row

RESULTS_COLUMNS = (
    "problem",
    "solver",
    "status",
    "converged",
    "iterations",
    "nfev",
    "ngev",
    "nhev",
    "cost",
    "grad_norm",
    "wall_time_s",
    "best_cost",
    "time_to_best_s",
    "message",
)
ITERATIONS_COLUMNS = ("problem", "solver", "iteration", "J", "grad_norm", "step", "elapsed_s")

NOT_SUPPORTED = "not_supported"
ERROR = "error"


class ReportExistsError(LieNewtonError):
    """The report folder already exists and ``force`` was not given."""


def check_report_folder(folder: Path, force: bool) -> None:
    """ReportExistsError if ``folder`` exists and ``force`` is false, or is not a folder."""
    if folder.exists() and not force:
        raise ReportExistsError(
            f"report folder {folder} already exists; use --force (force=True) to overwrite it"
        )
    if folder.exists() and not folder.is_dir():
        raise ReportExistsError(f"report folder {folder} exists and is not a folder")


# --------------------------------------------------------------------------- atomic files


def atomic_write(path: str | Path, write: Callable[[Path], Any]) -> Path:
    """Write ``path`` through ``write(tmp)`` on a temporary name, then rename it into place.

    The temporary file lives in the same folder (so the rename is atomic). If ``write``
    raises, the temporary file is removed and the exception propagates; a file already at
    ``path`` is left untouched.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}{TMP_MARK}{uuid.uuid4().hex[:8]}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """:func:`atomic_write` of UTF-8 text."""
    return atomic_write(path, lambda tmp: _write_text(tmp, text))


def _write_text(tmp: Path, text: str) -> None:
    with open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(text)


def _write_frame(tmp: Path, frame) -> None:
    frame.to_csv(tmp, index=False, float_format="%.17g")


# --------------------------------------------------------------------------- content


@dataclass
class ProblemReport:
    """What the report shows of one problem.

    Attributes:
        name: the problem's name (used in file and entity names).
        obj: its objective (``models.problem.build``); None if it could not be built.
        runs: (solver name, result) pairs, in the order to show.
        validation: :func:`harness.validate.validate` of the shown solution, or None.
        validation_note: why there is no validation (shown instead of the figures).
        status: "ok", :data:`NOT_SUPPORTED` or :data:`ERROR`.
        message: for a problem that was not solved, why (shown verbatim).
        solvers: the solvers a not-solved problem would have run (one CSV row each).
        failures: (solver, message) of runs that raised instead of returning a result
            (status :data:`ERROR` in the CSV and the table).
        notes: extra lines shown under the problem's table.
    """

    name: str
    obj: Any = None
    runs: list[tuple[str, Result]] = field(default_factory=list)
    validation: Any = None
    validation_note: str | None = None
    status: str = "ok"
    message: str = ""
    solvers: tuple[str, ...] = ()
    failures: list[tuple[str, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def solved(self) -> bool:
        return self.status == "ok" and self.obj is not None

    def shown(self) -> tuple[str, Result, np.ndarray, bool] | None:
        """(solver, result, x, converged) of the solution the report shows (module doc)."""
        return best_run(self.runs)


def best_run(runs: Sequence[tuple[str, Result]]) -> tuple[str, Result, np.ndarray, bool] | None:
    """The converged run with the lowest J, else the run with the lowest best J (its best_x).

    Returns (solver, result, x, converged), or None if no run has a finite J.
    """
    done = [(n, r) for n, r in runs if r.success and math.isfinite(r.fun)]
    if done:
        name, r = min(done, key=lambda nr: nr[1].fun)
        return name, r, r.x, True
    finite = [(n, r) for n, r in runs if math.isfinite(r.best_fun)]
    if not finite:
        return None
    name, r = min(finite, key=lambda nr: nr[1].best_fun)
    return name, r, r.best_x, False


def plan_times(t_f: float, rate: float = PLAN_RATE) -> np.ndarray:
    """Sample times of the plan on the recording's ``time`` timeline and in the plots."""
    return np.linspace(0.0, t_f, max(int(round(t_f * rate)), 1) + 1)


def results_frame(problems: Sequence[ProblemReport]):
    """The ``results.csv`` table (pandas DataFrame, columns :data:`RESULTS_COLUMNS`)."""
    import pandas as pd

    rows = []
    for p in problems:
        if p.solved:
            for name, r in p.runs:
                rows.append(
                    {
                        "problem": p.name,
                        "solver": name,
                        "status": r.status.name.lower(),
                        "converged": bool(r.success),
                        "iterations": r.nit,
                        "nfev": r.nfev,
                        "ngev": r.ngev,
                        "nhev": r.nhev,
                        "cost": r.fun,
                        "grad_norm": r.grad_norm,
                        "wall_time_s": r.wall_time,
                        "best_cost": r.best_fun,
                        "time_to_best_s": r.time_to_best,
                        "message": r.message,
                    }
                )
            for name, message in p.failures:
                rows.append(
                    {
                        "problem": p.name,
                        "solver": name,
                        "status": ERROR,
                        "converged": False,
                        "message": message,
                    }
                )
        else:
            for name in p.solvers or ("",):
                rows.append(
                    {
                        "problem": p.name,
                        "solver": name,
                        "status": p.status,
                        "converged": False,
                        "message": p.message,
                    }
                )
    frame = pd.DataFrame(rows, columns=list(RESULTS_COLUMNS))
    for c in ("iterations", "nfev", "ngev", "nhev"):
        frame[c] = frame[c].astype("Int64")
    frame["converged"] = frame["converged"].astype(bool)
    return frame


def iterations_frame(problems: Sequence[ProblemReport]):
    """The ``iterations.csv`` table (columns :data:`ITERATIONS_COLUMNS`)."""
    import pandas as pd

    rows = [
        (p.name, name, h.iteration, h.fun, h.grad_norm, h.step, h.elapsed)
        for p in problems
        if p.solved
        for name, r in p.runs
        for h in r.history
    ]
    return pd.DataFrame(rows, columns=list(ITERATIONS_COLUMNS))


# --------------------------------------------------------------------------- MuJoCo poses


@dataclass(frozen=True)
class Poses:
    """World poses from ``mj_kinematics`` at T configurations (body 0, the world, included).

    Attributes:
        xpos: (T, nbody, 3) body origins; xquat: (T, nbody, 4) orientations, (w, x, y, z).
        geom_xpos: (T, ngeom, 3); geom_xmat: (T, ngeom, 3, 3).
    """

    xpos: np.ndarray
    xquat: np.ndarray
    geom_xpos: np.ndarray
    geom_xmat: np.ndarray


def mujoco_model(obj):
    """The compiled MuJoCo model of ``obj``'s model, as lienewton's loader compiles it.

    ``models.mjcf.compile_source`` when it exists (a URDF whose meshes are missing compiles
    without them, as the loader does), else MuJoCo's own parser; a model loaded from a
    string (no file) is compiled from its ``xml``.

    Raises:
        ValueError: the model has neither a file nor its text (nothing to compile).
        ModelError, ValueError: MuJoCo cannot compile it.
    """
    from models import mjcf

    source = obj.model.source if obj.model.source is not None else obj.model.xml
    if source is None:
        raise ValueError(f"model {obj.model.name!r} has no file and no MJCF text")
    compile_source = getattr(mjcf, "compile_source", None)
    if compile_source is not None:
        return compile_source(source)
    if obj.model.source is None:
        return mujoco.MjModel.from_xml_string(source)
    return mujoco.MjModel.from_xml_path(source)


def body_poses(m, qpos: np.ndarray) -> Poses:
    """Body and geom poses of MuJoCo model ``m`` at each row of ``qpos`` (T, nq)."""

    qpos = np.atleast_2d(np.asarray(qpos, dtype=float))
    if qpos.shape[1] != m.nq:
        raise ValueError(f"qpos has {qpos.shape[1]} columns, the model has nq = {m.nq}")
    d = mujoco.MjData(m)
    T = qpos.shape[0]
    xpos, xquat = np.empty((T, m.nbody, 3)), np.empty((T, m.nbody, 4))
    gpos, gmat = np.empty((T, m.ngeom, 3)), np.empty((T, m.ngeom, 3, 3))
    for k in range(T):
        d.qpos[:] = qpos[k]
        mujoco.mj_kinematics(m, d)
        xpos[k], xquat[k] = d.xpos, d.xquat
        gpos[k], gmat[k] = d.geom_xpos, d.geom_xmat.reshape(-1, 3, 3)
    return Poses(xpos, xquat, gpos, gmat)


def _body_names(m) -> list[str]:

    names = []
    for b in range(m.nbody):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
        names.append(name)
    return names


def _positions(obj, m, x, t) -> np.ndarray:
    """MuJoCo qpos (T, nq) of the plan x at times t (q is qpos; closed chains: every joint,
    the loops solved)."""
    q = obj.joint_states(x, t)[0]
    if q.shape[1] != m.nq:
        raise ValueError(
            f"the plan has {q.shape[1]} joint coordinates but the MuJoCo model has nq = {m.nq}"
        )
    return q


def torque_labels(obj, nu: int) -> list[str]:
    """Names of the nu torque columns: actuators (or their joints), else joint names."""
    model = obj.model
    acts = getattr(model, "actuators", ())
    if len(acts) == nu:
        # an unnamed actuator is named after what it drives (joint -1: a tendon)
        return [
            a.name
            or (model.joint_names[a.joint] if a.joint >= 0 else f"tendon {a.tendon or k}")
            for k, a in enumerate(acts)
        ]
    if len(obj.joint_names) == nu:
        return list(obj.joint_names)
    return [f"u{k}" for k in range(nu)]


# --------------------------------------------------------------------------- plots


def _figure(**kwargs):
    import matplotlib

    matplotlib.use("Agg", force=True)
    from matplotlib.figure import Figure

    return Figure(**kwargs)  # no pyplot: no global state, no GUI


def _save_png(path: Path, fig) -> Path:
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=100))


def plot_convergence(path: Path, p: ProblemReport, tol: float | None) -> Path:
    """log₁₀‖g‖ against iteration for every run of ``p``."""
    fig = _figure(figsize=(7, 4.5))
    ax = fig.subplots()
    for name, r in p.runs:
        it = [h.iteration for h in r.history]
        g = np.array([h.grad_norm for h in r.history], dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            lg = np.log10(np.where(g > 0, g, np.nan))
        ax.plot(it, lg, marker="o" if len(it) <= 60 else None, ms=3, label=f"{name} ({r.nit})")
    if tol is not None and tol > 0:
        ax.axhline(math.log10(tol), color="k", ls="--", lw=0.8, label=f"tol {tol:g}")
    ax.set_xlabel("iteration")
    ax.set_ylabel("log10 ‖g‖")
    ax.set_title(f"{p.name}: convergence")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save_png(path, fig)


def plot_torques(path: Path, p: ProblemReport, t: np.ndarray) -> Path:
    """Torques of the shown solution against time."""
    name, r, x, converged = p.shown()
    u = p.obj.torques(x, t)
    fig = _figure(figsize=(7, 4.5))
    ax = fig.subplots()
    for k, label in enumerate(torque_labels(p.obj, u.shape[1])):
        ax.plot(t, u[:, k], label=label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("torque (N m or N)")
    state = "" if converged else ", not converged: best point"
    ax.set_title(
        f"{p.name}: torques of {name} (J = {r.fun if converged else r.best_fun:.6g}{state})"
    )
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save_png(path, fig)


# MuJoCo geom types as plain ints: geom_type holds ints, and `int in (enum, ...)` is False.
_SPHERE, _CAPSULE, _CYLINDER, _BOX = (
    int(getattr(mujoco.mjtGeom, f"mjGEOM_{n}")) for n in ("SPHERE", "CAPSULE", "CYLINDER", "BOX")
)


def _draw_stick(ax, m, poses: Poses, k: int, color) -> np.ndarray:
    """One stick figure: parent→child body origins and the geoms, projected on x–z.

    Returns the (n, 2) x–z points drawn, for common axis limits.
    """

    xp = poses.xpos[k]
    drawn = [xp[1:][:, [0, 2]]]
    for b in range(1, m.nbody):
        parent = m.body_parentid[b]
        if parent > 0:  # world children (bases, fixtures) hang from nothing drawn
            ax.plot(xp[[parent, b], 0], xp[[parent, b], 2], color="0.5", lw=0.8, zorder=1)
    ax.plot(xp[1:, 0], xp[1:, 2], "o", color=color, ms=2.5, zorder=3)
    for g in range(m.ngeom):
        c, R, size = poses.geom_xpos[k, g], poses.geom_xmat[k, g], m.geom_size[g]
        col = color if m.geom_bodyid[g] > 0 else "0.6"
        typ = int(m.geom_type[g])
        if typ in (_CAPSULE, _CYLINDER):
            a, b = c - R[:, 2] * size[1], c + R[:, 2] * size[1]
            ax.plot([a[0], b[0]], [a[2], b[2]], color=col, lw=2.5, solid_capstyle="round", zorder=2)
            drawn.append(np.array([[a[0], a[2]], [b[0], b[2]]]))
        elif typ == _BOX:
            sx, sz = size[0], size[2]
            corners = np.array(
                [[-sx, 0, -sz], [sx, 0, -sz], [sx, 0, sz], [-sx, 0, sz], [-sx, 0, -sz]]
            )
            w = c + corners @ R.T
            ax.plot(w[:, 0], w[:, 2], color=col, lw=1.2, zorder=2)
            drawn.append(w[:, [0, 2]])
        elif typ == _SPHERE:
            from matplotlib.patches import Circle

            ax.add_patch(Circle((c[0], c[2]), size[0], fill=False, color=col, lw=1.2))
            drawn.append(
                np.array([[c[0] - size[0], c[2] - size[0]], [c[0] + size[0], c[2] + size[0]]])
            )
    return np.concatenate(drawn)


def plot_snapshots(path: Path, p: ProblemReport, m) -> Path:
    """Stick figures of the initial motion (x0, top) and the shown solution (bottom)."""
    name, r, x, converged = p.shown()
    t = np.linspace(0.0, p.obj.spline.t_f, SNAPSHOTS)
    rows = [
        ("initial motion (x0)", p.obj.x0, "tab:gray"),
        (f"optimised ({name}{'' if converged else ', not converged'})", x, "tab:blue"),
    ]
    poses = [body_poses(m, _positions(p.obj, m, xx, t)) for _, xx, _ in rows]
    fig = _figure(figsize=(2.2 * SNAPSHOTS, 5.0))
    axes = fig.subplots(2, SNAPSHOTS, squeeze=False)
    drawn = []
    for row, ((label, _, color), ps) in enumerate(zip(rows, poses, strict=True)):
        for k in range(SNAPSHOTS):
            ax = axes[row, k]
            drawn.append(_draw_stick(ax, m, ps, k, color))
            if row == 0:
                ax.set_title(f"t = {t[k]:.2f} s", fontsize=9)
            if k == 0:
                ax.set_ylabel(label, fontsize=9)
    pts = np.concatenate(drawn)
    lo, hi = pts.min(axis=0) - 0.1, pts.max(axis=0) + 0.1
    for ax in axes.ravel():
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"{p.name}: x–z projection")
    fig.tight_layout()
    return _save_png(path, fig)


# --------------------------------------------------------------------------- recording


def _part(s: str) -> str:
    import rerun as rr

    return rr.escape_entity_path_part(str(s))


def _rgba(m, g: int, tint: tuple[float, float, float, float] | None) -> list[int]:
    c = np.asarray(m.geom_rgba[g], dtype=float)
    if tint is not None:
        c = np.asarray(tint, dtype=float)
    return [int(round(255 * float(np.clip(v, 0, 1)))) for v in c]


def _log_geoms(rec, m, body: int, path: str, tint) -> None:
    """The geoms of ``body`` as static rerun shapes in the body's frame, at ``path``."""
    import rerun as rr

    caps, boxes, cyls, balls = [], [], [], []
    for g in np.flatnonzero(m.geom_bodyid == body):
        pos, quat, size = m.geom_pos[g], m.geom_quat[g], m.geom_size[g]
        xyzw = [quat[1], quat[2], quat[3], quat[0]]
        color = _rgba(m, g, tint)
        typ = int(m.geom_type[g])
        if typ == _CAPSULE:
            R = np.empty(9)
            mujoco.mju_quat2Mat(R, quat)
            start = pos - R.reshape(3, 3)[:, 2] * size[1]  # rerun: from (0,0,0) to (0,0,len)
            caps.append((start, xyzw, 2 * size[1], size[0], color))
        elif typ == _BOX:
            boxes.append((pos, xyzw, size[:3], color))
        elif typ == _CYLINDER:
            cyls.append((pos, xyzw, 2 * size[1], size[0], color))
        elif typ == _SPHERE:
            balls.append((pos, [size[0]] * 3, color))
    if caps:
        rec.log(
            f"{path}/capsules",
            rr.Capsules3D(
                translations=[c[0] for c in caps],
                quaternions=[c[1] for c in caps],
                lengths=[c[2] for c in caps],
                radii=[c[3] for c in caps],
                colors=[c[4] for c in caps],
            ),
            static=True,
        )
    if boxes:
        rec.log(
            f"{path}/boxes",
            rr.Boxes3D(
                centers=[b[0] for b in boxes],
                quaternions=[b[1] for b in boxes],
                half_sizes=[b[2] for b in boxes],
                colors=[b[3] for b in boxes],
                fill_mode="solid",
            ),
            static=True,
        )
    if cyls:
        rec.log(
            f"{path}/cylinders",
            rr.Cylinders3D(
                centers=[c[0] for c in cyls],
                quaternions=[c[1] for c in cyls],
                lengths=[c[2] for c in cyls],
                radii=[c[3] for c in cyls],
                colors=[c[4] for c in cyls],
            ),
            static=True,
        )
    if balls:
        rec.log(
            f"{path}/spheres",
            rr.Ellipsoids3D(
                centers=[b[0] for b in balls],
                half_sizes=[b[1] for b in balls],
                colors=[b[2] for b in balls],
                fill_mode="solid",
            ),
            static=True,
        )


def _log_motion(rec, m, root: str, t: np.ndarray, poses: Poses, tint) -> None:
    """Transform3D of every moving body on the time timeline, with its geoms."""
    import rerun as rr

    names = _body_names(m)
    times = [rr.TimeColumn("time", duration=t)]
    for b in range(1, m.nbody):
        path = f"{root}/{_part(names[b])}"
        q = poses.xquat[:, b]
        rec.send_columns(
            path,
            indexes=times,
            columns=rr.Transform3D.columns(
                translation=poses.xpos[:, b], quaternion=q[:, [1, 2, 3, 0]]
            ),
        )
        _log_geoms(rec, m, b, f"{path}/geoms", tint)


def _log_series(rec, root: str, t: np.ndarray, labels: Sequence[str], values: np.ndarray):
    import rerun as rr

    times = [rr.TimeColumn("time", duration=t)]
    for k, label in enumerate(labels):
        rec.send_columns(
            f"{root}/{_part(label)}",
            indexes=times,
            columns=rr.Scalars.columns(scalars=values[:, k]),
        )


REPLAY_TINT = (0.95, 0.55, 0.2, 0.6)


def write_recording(tmp: Path, problems: Sequence[ProblemReport], models: dict) -> None:
    """The rerun recording of the module docstring, saved to ``tmp``."""
    import rerun as rr

    rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
    rec.save(tmp)
    try:
        for p in problems:
            if not p.solved:
                continue
            pn = _part(p.name)
            rec.log(pn, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            for name, r in p.runs:
                it = [rr.TimeColumn("iteration", sequence=[h.iteration for h in r.history])]
                base = f"convergence/{pn}/{_part(name)}"
                rec.send_columns(
                    f"{base}/J",
                    indexes=it,
                    columns=rr.Scalars.columns(
                        scalars=np.array([h.fun for h in r.history], dtype=float)
                    ),
                )
                rec.send_columns(
                    f"{base}/grad_norm",
                    indexes=it,
                    columns=rr.Scalars.columns(
                        scalars=np.array([h.grad_norm for h in r.history], dtype=float)
                    ),
                )
            shown = p.shown()
            if shown is None:
                continue
            _, _, x, _ = shown
            t = plan_times(p.obj.spline.t_f)
            u = p.obj.torques(x, t)
            _log_series(rec, f"{pn}/torque", t, torque_labels(p.obj, u.shape[1]), u)
            q = p.obj.trajectory(x, t)[0]
            _log_series(rec, f"{pn}/q", t, p.obj.joint_names, q)
            m = models.get(p.name)
            if m is None:
                continue
            _log_geoms(rec, m, 0, f"{pn}/world/geoms", None)
            _log_motion(rec, m, f"{pn}/plan", t, body_poses(m, _positions(p.obj, m, x, t)), None)
            if p.validation is not None:
                rp = p.validation.replay
                _log_motion(rec, m, f"{pn}/replay", rp.t, body_poses(m, rp.q_sim), REPLAY_TINT)
                _log_series(rec, f"{pn}/q_replay", rp.t, p.validation.replay_joint_names,
                            rp.q_sim)  # fmt: skip
        rec.flush()
    finally:
        rec.disconnect()


# --------------------------------------------------------------------------- summary


def _md_cell(s: str) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[str]], align: str = "") -> str:
    """A Markdown pipe table; ``align`` has one ``<`` or ``>`` per column (default left, right…)."""
    align = align or "<" + ">" * (len(headers) - 1)
    rule = ["---:" if a == ">" else "---" for a in align]
    lines = ["| " + " | ".join(_md_cell(h) for h in headers) + " |", "| " + " | ".join(rule) + " |"]
    lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _num(v: float, spec: str) -> str:
    return format(v, spec) if math.isfinite(v) else str(v)


SUMMARY_HEADERS = report.COMPARISON_HEADERS + ("Best J", "Time to best (s)")


def comparison_rows(runs: Sequence[tuple[str, Result]]) -> list[tuple[str, ...]]:
    """Cells of :data:`SUMMARY_HEADERS`: ``report.format_comparison``'s plus best J and time."""
    return [
        (
            name,
            str(r.nit),
            _num(r.wall_time, ".3f"),
            _num(r.fun, ".10g"),
            _num(r.grad_norm, ".3e"),
            r.status.name.lower(),
            _num(r.best_fun, ".10g"),
            _num(r.time_to_best, ".3f"),
        )
        for name, r in runs
    ]


def problem_markdown(p: ProblemReport, files: dict[str, str], tol: float | None) -> str:
    """The summary section of one problem."""
    out = [f"## {p.name}", ""]
    if not p.solved:
        label = "Not yet supported" if p.status == NOT_SUPPORTED else "Not solved (error)"
        out += [f"**{label}:** {p.message}", ""]
        return "\n".join(out)
    o = p.obj
    out += [
        f"{len(o.joint_names)} joints ({', '.join(o.joint_names)}), {o.spline.n_ctrl} control "
        f"points, degree {o.spline.degree}, t_f = {o.spline.t_f:g} s, {o.n} free parameters"
        + (f"; tol ‖g‖ < {tol:g}" if tol is not None else "")
        + ".",
        "",
        markdown_table(
            SUMMARY_HEADERS,
            comparison_rows(p.runs)
            + [(n, "-", "-", "-", "-", ERROR, "-", "-") for n, _ in p.failures],
            "<>>>><>>",
        ),
        "",
        "A run stopped by its budget or iteration limit shows its status (`budget_exhausted`, "
        "`max_iter`), never `converged`; its best J and the time it was reached are in the "
        "last two columns.",
        "",
    ]
    out += [f"- **{n}** failed: {msg}" for n, msg in p.failures] + ([""] if p.failures else [])
    out += [f"{line}" for line in p.notes] + ([""] if p.notes else [])
    shown = p.shown()
    if shown is not None:
        name, r, _, converged = shown
        if converged:
            out.append(f"Shown solution: **{name}**, converged, J = {r.fun:.10g}.")
        else:
            out.append(
                f"Shown solution: **{name}**, NOT converged: its best point, "
                f"J = {r.best_fun:.10g} at {r.time_to_best:.3f} s."
            )
        out.append("")
    out += [f"### MuJoCo validation ({shown[0] if shown else '-'})", ""]
    if p.validation is not None:
        out += [f"- {line}" for line in p.validation.lines()]
    else:
        out.append(f"- not validated: {p.validation_note or 'no solution'}")
    out.append("")
    for kind in PLOT_KINDS:
        if kind in files:
            out += [f"![{kind}]({files[kind]})", ""]
    return "\n".join(out)


# --------------------------------------------------------------------------- writer


class ReportWriter:
    """Collects :class:`ProblemReport` s and writes one report folder (module docstring).

    Args:
        folder: the report folder, e.g. ``reports/paper``; created by :meth:`write`.
        force: allow writing into an existing folder (its files are replaced atomically).
        title: first heading of ``summary.md``.
        tol: the runs' stopping tolerance, shown in the summary and the convergence plots.
    Raises:
        ReportExistsError: at construction, if the folder exists and ``force`` is false
            (so a long job fails before it starts).
    """

    def __init__(
        self,
        folder: str | Path,
        *,
        force: bool = False,
        title: str = "lienewton report",
        tol: float | None = 1e-2,
    ):
        self.folder = Path(folder)
        self.force = force
        self.title = title
        self.tol = tol
        self.problems: list[ProblemReport] = []
        self.sections: list[str] = []
        self.written: list[Path] = []
        self._check_folder()

    def _check_folder(self) -> None:
        check_report_folder(self.folder, self.force)

    def add(self, problem: ProblemReport) -> ProblemReport:
        """Add one problem (sections appear in the order added)."""
        self.problems.append(problem)
        return problem

    def add_problem(
        self,
        name: str,
        obj,
        runs: Sequence[tuple[str, Result]],
        *,
        validation=None,
        validation_note: str | None = None,
    ) -> ProblemReport:
        """Add a solved problem: its objective and its (solver, result) runs."""
        return self.add(ProblemReport(name, obj, list(runs), validation, validation_note))

    def add_unsupported(
        self, name: str, message: str, solvers: Sequence[str] = (), *, status: str = NOT_SUPPORTED
    ) -> ProblemReport:
        """Add a problem that was not solved, with the message to show."""
        return self.add(ProblemReport(name, status=status, message=message, solvers=tuple(solvers)))

    def add_section(self, markdown: str) -> None:
        """Append a Markdown section to ``summary.md`` (after the problems)."""
        self.sections.append(markdown)

    def path(self, name: str) -> Path:
        return self.folder / name

    def write(self) -> Path:
        """Write every file (each atomically); returns the path of ``summary.md``."""
        self._check_folder()
        self.folder.mkdir(parents=True, exist_ok=True)
        self.written = []
        self._save(RESULTS_CSV, lambda tmp: _write_frame(tmp, results_frame(self.problems)))
        self._save(ITERATIONS_CSV, lambda tmp: _write_frame(tmp, iterations_frame(self.problems)))
        mj_models, files, notes = {}, {}, {}
        for p in self.problems:
            files[p.name] = {}
            if not p.solved:
                continue
            try:
                m = mujoco_model(p.obj)
                _positions(p.obj, m, p.obj.x0, np.zeros(1))
                mj_models[p.name] = m
            except (ValueError, OSError, LieNewtonError) as e:  # the plan is not a qpos, or
                notes[p.name] = f"body poses not drawn: {e}"  # the model does not compile
            plots = {}
            if p.runs:
                plots["convergence"] = lambda path, p=p: plot_convergence(path, p, self.tol)
            if p.shown() is not None:
                plots["torques"] = lambda path, p=p: plot_torques(
                    path, p, plan_times(p.obj.spline.t_f)
                )
                if p.name in mj_models:
                    plots["snapshots"] = lambda path, p=p: plot_snapshots(
                        path, p, mj_models[p.name]
                    )
            for kind, draw in plots.items():
                fname = f"{kind}_{p.name}.png"
                try:
                    self.written.append(draw(self.path(fname)))
                except Exception as e:  # noqa: BLE001 — a model the drawing code does not
                    # know (meshes, many bodies, couplings) must not lose the whole report;
                    # the summary says what is missing and why
                    note = f"{kind} plot not drawn: {type(e).__name__}: {e}"
                    notes[p.name] = f"{notes[p.name]}\n\n{note}" if p.name in notes else note
                    if kind == "snapshots":  # the same poses feed the recording
                        mj_models.pop(p.name, None)
                    continue
                files[p.name][kind] = fname
        self._save(RECORDING, lambda tmp: write_recording(tmp, self.problems, mj_models))
        text = self.summary_markdown(files, notes)
        self.written.append(atomic_write_text(self.path(SUMMARY), text))
        self._remove_stale()
        return self.path(SUMMARY)

    def _save(self, name: str, write: Callable[[Path], Any]) -> None:
        self.written.append(atomic_write(self.path(name), write))

    def _remove_stale(self) -> None:
        """Delete plots of an earlier report in this folder that this one did not write."""
        keep = {p.resolve() for p in self.written}
        pattern = re.compile(rf"^({'|'.join(PLOT_KINDS)})_.+\.png$")
        for f in self.folder.iterdir():
            if pattern.match(f.name) and f.resolve() not in keep:
                f.unlink()

    def summary_markdown(
        self, files: dict[str, dict[str, str]] | None = None, notes: dict[str, str] | None = None
    ) -> str:
        """The text of ``summary.md``."""
        files, notes = files or {}, notes or {}
        out = [f"# {self.title}", ""]
        out += [
            f"Files: `{RESULTS_CSV}` (one row per problem and solver), `{ITERATIONS_CSV}` "
            f"(every iteration), `{RECORDING}` (rerun: convergence on the `iteration` "
            "timeline; torques, joint positions and body poses of the plan and of its MuJoCo "
            "replay on the `time` timeline; open with `rerun recording.rrd`).",
            "",
        ]
        for p in self.problems:
            section = problem_markdown(p, files.get(p.name, {}), self.tol)
            if p.name in notes:
                section += f"\n{notes[p.name]}\n"
            out += [section, ""]
        out += [s.rstrip() + "\n" for s in self.sections]
        return "\n".join(out).rstrip() + "\n"
