"""Report folders: one folder per run, under ``reports/``.

:class:`ReportWriter` collects the solver runs of one or more problems (a
:class:`ProblemReport` each) and writes them into one folder:

* ``results.csv`` — one row per (problem, solver): status, converged, iterations,
  nfev / ngev / nhev, cost (final J), grad_norm, wall_time_s, best_cost, time_to_best_s,
  message. A problem that could not be solved has one row per solver it would have run,
  with status ``not_supported`` (or ``error``), its message and no numbers.
* ``iterations.csv`` — every solver's history: problem, solver, iteration, J, grad_norm,
  step, elapsed_s (``nit + 1`` rows a run: iteration 0 is the starting point).
* ``recording.rrd`` — a rerun recording of the convergence, the shown solution's torques,
  joint positions and velocities, and the robot (every body's geoms, meshes included, at
  its poses) of the plan and of its MuJoCo replay side by side
  (:mod:`lienewton.harness.report.recording`).
* ``convergence_<problem>.png`` — log₁₀‖g‖ against iteration per solver (the paper's Fig. 3);
  ``torques_<problem>.png`` — the shown solution's torques;
  ``angles_<problem>.png`` — its joint angles, the MuJoCo replay's dashed;
  ``snapshots_<problem>.png`` — stick figures of the initial motion (x0, top row) above the
  optimised one (bottom row), MuJoCo's body and geom positions projected on the x–z plane
  (the paper's Fig. 5) (:mod:`lienewton.harness.report.plots`).
* ``summary.md`` — per problem the Table-I style table (Markdown), the MuJoCo validation
  figures and the plots; then any extra sections the caller adds.

This module is the writer; the content and the tables are
:mod:`lienewton.harness.report.tables` (re-exported here), the body poses
:mod:`lienewton.harness.report.poses`.

The *shown solution* of a problem is its converged run with the lowest J; if no run
converged, the best point (``best_x``) of the run with the lowest ``best_fun``, labelled as
not converged.

* ``manifest.json`` — every file above with its SHA-256, written last
  (:mod:`lienewton.harness.report.staging`).

The folder is written whole (:mod:`lienewton.harness.report.staging`): every file goes into
a hidden temporary sibling, which replaces the old folder in one atomic exchange at the
end, so a crash or SIGKILL at any point leaves either the old report whole or the new one
whole.  Writing into a folder that already exists is an error (:class:`ReportExistsError`)
unless ``force=True``; with ``force`` the new report replaces the files the old one's
manifest lists (so plots of problems no longer in the report go), and every other entry
of the folder, the user's own, is kept.  A file in the way that no manifest lists, a
folder that cannot be written, or the working directory is refused when the writer is
created, before any solving (:func:`~lienewton.harness.report.staging.check_target`).
:func:`atomic_write` (one file under a temporary name, renamed into place) remains for the
sweep and bench files.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lienewton.harness.report.plots import (
    plot_angles,
    plot_convergence,
    plot_snapshots,
    plot_torques,
)
from lienewton.harness.report.poses import mujoco_model, plan_qpos
from lienewton.harness.report.recording import write_recording
from lienewton.harness.report.staging import (
    MANIFEST,
    TMP_MARK,
    ReportExistsError,
    ReportFolderError,
    Staging,
    check_exists,
    check_target,
    target_of,
)
from lienewton.harness.report.tables import (
    ERROR,
    ITERATIONS_COLUMNS,
    NOT_SUPPORTED,
    RESULTS_COLUMNS,
    ProblemReport,
    best_run,
    iterations_frame,
    markdown_table,
    plan_times,
    problem_markdown,
    results_frame,
)
from lienewton.models.errors import LieNewtonError
from lienewton.solvers.result import Result

# The report folder's API: the writer, and the content and tables it is made of.
__all__ = [
    "ERROR", "ITERATIONS_COLUMNS", "MANIFEST", "NOT_SUPPORTED", "RESULTS_COLUMNS",
    "ProblemReport", "ReportExistsError", "ReportFolderError", "ReportWriter", "atomic_write",
    "atomic_write_text", "best_run", "check_report_folder", "markdown_table", "plan_times",
]  # fmt: skip

RESULTS_CSV = "results.csv"
ITERATIONS_CSV = "iterations.csv"
RECORDING = "recording.rrd"
SUMMARY = "summary.md"
FIXED_FILES = (RESULTS_CSV, ITERATIONS_CSV, RECORDING, SUMMARY)  # in every report


def check_report_folder(folder: Path, force: bool) -> None:
    """ReportExistsError if ``folder`` exists and ``force`` is false, or is not a folder."""
    check_exists(folder, force)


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


def _write_png(tmp: Path, fig) -> None:
    fig.savefig(tmp, format="png", dpi=100)


def _save_png(path: Path, fig) -> Path:
    """:func:`atomic_write` of a matplotlib figure as PNG."""
    return atomic_write(path, lambda tmp: _write_png(tmp, fig))


# --------------------------------------------------------------------------- writer


class ReportWriter:
    """Collects :class:`ProblemReport` s and writes one report folder (module docstring).

    Args:
        folder: the report folder, e.g. ``reports/paper``; created by :meth:`write`.
        force: allow replacing an existing folder (the files its manifest lists; the
            user's other entries are kept).
        title: first heading of ``summary.md``.
        tol: the runs' stopping tolerance, shown in the summary and the convergence plots.
    Raises:
        ReportExistsError: at construction, if the folder exists and ``force`` is false
            (so a long job fails before it starts).
        ReportFolderError: at construction, if the folder cannot be written or holds
            files in the way that no manifest lists.
    """

    def __init__(
        self,
        folder: str | Path,
        *,
        force: bool = False,
        title: str = "lienewton report",
        tol: float | None = 1e-2,
    ):
        self.folder = Path(folder)  # as given, for messages and the returned paths
        self.target = target_of(folder)  # as the OS resolves it: no stray "a" of a/../dd
        self.force = force
        self.title = title
        self.tol = tol
        self.problems: list[ProblemReport] = []
        self.sections: list[str] = []
        self.written: list[Path] = []
        self._check_folder()

    def _check_folder(self) -> None:
        check_target(self.target, self.force, FIXED_FILES)

    def add(self, problem: ProblemReport) -> ProblemReport:
        """Add one problem (sections appear in the order added)."""
        self.problems.append(problem)
        return problem

    def add_problem(
        self,
        name: str,
        built,
        runs: Sequence[tuple[str, Result]],
        *,
        validation=None,
        validation_note: str | None = None,
        **fields: Any,
    ) -> ProblemReport:
        """Add a solved problem: its :class:`~lienewton.dynamics.build.BuiltProblem` and its
        (solver, result) runs; ``fields``: other :class:`ProblemReport` fields (``failures``,
        ``tol``, ``criterion``, ``ctols``)."""
        return self.add(ProblemReport(name, built, list(runs), validation, validation_note,
                                      **fields))  # fmt: skip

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
        """Write the folder whole (module docstring); returns the path of ``summary.md``.

        Raises:
            ReportExistsError, ReportFolderError: as at construction (checked again).
            ReportFolderError: a file system error while writing (the old folder is left
                as it was).
        """
        self._check_folder()
        try:
            with Staging(self.target) as staging:
                names = self._write_files(staging)
                staging.commit(names)
        except OSError as e:
            raise ReportFolderError(
                f"report folder {self.folder}: cannot write it ({e.strerror or e}); the "
                "previous contents are kept"
            ) from None
        self.written = [self.path(n) for n in names]
        return self.path(SUMMARY)

    def _write_files(self, staging: Staging) -> list[str]:
        """Every file of the report into the staging folder; returns their names."""
        self.written = []

        def save(name: str, write: Callable[[Path], Any]) -> None:
            self._save(staging, name, write)

        save(RESULTS_CSV, lambda tmp: _write_frame(tmp, results_frame(self.problems, self.tol)))
        save(ITERATIONS_CSV, lambda tmp: _write_frame(tmp, iterations_frame(self.problems)))
        mj_models, files, notes = {}, {}, {}
        for p in self.problems:
            files[p.name] = {}
            if not p.solved:
                continue
            try:
                m = mujoco_model(p.built)
                plan_qpos(p.obj, m, p.obj.x0, np.zeros(1))
                mj_models[p.name] = m
            except (ValueError, OSError, LieNewtonError) as e:  # the plan is not a qpos, or
                notes[p.name] = f"body poses not drawn: {e}"  # the model does not compile
            plots = {}  # kind -> a function making its figure
            if p.runs:
                plots["convergence"] = lambda p=p: plot_convergence(p, self.tol)
            if p.shown() is not None:
                plots["torques"] = lambda p=p: plot_torques(p, plan_times(p.obj.spline.t_f))
                plots["angles"] = lambda p=p: plot_angles(p, plan_times(p.obj.spline.t_f))
                if p.name in mj_models:
                    plots["snapshots"] = lambda p=p: plot_snapshots(p, mj_models[p.name])
            for kind, draw in plots.items():
                fname = f"{kind}_{p.name}.png"
                try:
                    fig = draw()
                    save(fname, lambda tmp, fig=fig: _write_png(tmp, fig))
                except Exception as e:  # noqa: BLE001 — a model the drawing code does not
                    # know (meshes, many bodies, couplings) must not lose the whole report;
                    # the summary says what is missing and why
                    note = f"{kind} plot not drawn: {type(e).__name__}: {e}"
                    notes[p.name] = f"{notes[p.name]}\n\n{note}" if p.name in notes else note
                    if kind == "snapshots":  # the same poses feed the recording
                        mj_models.pop(p.name, None)
                    continue
                files[p.name][kind] = fname
        save(RECORDING, lambda tmp: write_recording(tmp, self.problems, mj_models))
        text = self.summary_markdown(files, notes)
        save(SUMMARY, lambda tmp: _write_text(tmp, text))
        return [p.name for p in self.written]

    def _save(self, staging: Staging, name: str, write: Callable[[Path], Any]) -> None:
        """One file into the staging folder (not yet visible)."""
        path = staging.path(name)
        try:
            write(path)
        except BaseException:  # nothing half-written stays in the staged folder
            path.unlink(missing_ok=True)
            raise
        self.written.append(path)

    def summary_markdown(
        self, files: dict[str, dict[str, str]] | None = None, notes: dict[str, str] | None = None
    ) -> str:
        """The text of ``summary.md``."""
        files, notes = files or {}, notes or {}
        out = [f"# {self.title}", ""]
        out += [
            f"Files: `{RESULTS_CSV}` (one row per problem and solver), `{ITERATIONS_CSV}` "
            f"(every iteration), `{RECORDING}` (rerun: convergence on the `iteration` "
            "timeline; torques, joint positions and velocities, and the robot's geoms at "
            "the poses of the plan and of its MuJoCo replay on the `time` timeline; open "
            f"with `rerun recording.rrd`), `{MANIFEST}` (every file of this report with its "
            "SHA-256).",
            "",
        ]
        for p in self.problems:
            section = problem_markdown(p, files.get(p.name, {}), self.tol)
            if p.name in notes:
                section += f"\n{notes[p.name]}\n"
            out += [section, ""]
        out += [s.rstrip() + "\n" for s in self.sections]
        return "\n".join(out).rstrip() + "\n"
