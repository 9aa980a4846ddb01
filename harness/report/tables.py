"""What a report shows of each problem, as tables: the results and iterations frames, and
the Markdown of ``summary.md``.

:class:`ProblemReport` is one problem's content (its objective, solver runs, validation);
:func:`best_run` picks the *shown solution* (the converged run with the lowest J, else the
best point of the run with the lowest best J).  :func:`results_frame` and
:func:`iterations_frame` are the ``results.csv`` and ``iterations.csv`` tables (columns
:data:`RESULTS_COLUMNS`, :data:`ITERATIONS_COLUMNS`); :func:`problem_markdown` is one
problem's section of ``summary.md``.  pandas is imported only when a frame is built.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lienewton.harness import output
from lienewton.solvers.result import Result

# the plots a section embeds, in order
PLOT_KINDS = ("convergence", "torques", "angles", "snapshots")
PLAN_RATE = 100.0  # samples per second of the plan on the recording's time timeline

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
    "stationarity",
    "stationary",
    "wall_time_s",
    "best_cost",
    "time_to_best_s",
    "message",
)
ITERATIONS_COLUMNS = ("problem", "solver", "iteration", "J", "grad_norm", "step", "elapsed_s")

NOT_SUPPORTED = "not_supported"
ERROR = "error"


@dataclass
class ProblemReport:
    """What the report shows of one problem.

    Attributes:
        name: the problem's name (used in file and entity names).
        built: the built problem (:func:`lienewton.dynamics.build.build`); None if it could
            not be built.
        runs: (solver name, result) pairs, in the order to show.
        validation: :func:`lienewton.harness.validation.validate.validate` of the shown
            solution, or None.
        validation_note: why there is no validation (shown instead of the figures).
        status: "ok", :data:`NOT_SUPPORTED` or :data:`ERROR`.
        message: for a problem that was not solved, why (shown verbatim).
        solvers: the solvers a not-solved problem would have run (one CSV row each).
        failures: (solver, message) of runs that raised instead of returning a result
            (status :data:`ERROR` in the CSV and the table).
        notes: extra lines shown under the problem's table.
        tol, criterion: the stopping test its runs used (``"relative"``: tol × max(1, |J|));
            tol None: the report's (the writer's ``tol``, absolute).
        ctols: solver -> the ``ctol`` option its run was given (the harness's measure
            holds it to that; others to the default).
    """

    name: str
    built: Any = None
    runs: list[tuple[str, Result]] = field(default_factory=list)
    validation: Any = None
    validation_note: str | None = None
    status: str = "ok"
    message: str = ""
    solvers: tuple[str, ...] = ()
    failures: list[tuple[str, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    tol: float | None = None
    criterion: str = "absolute"
    ctols: dict[str, float] = field(default_factory=dict)

    @property
    def obj(self):
        """The objective of :attr:`built` (None if the problem could not be built)."""
        return None if self.built is None else self.built.objective

    @property
    def solved(self) -> bool:
        return self.status == "ok" and self.built is not None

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


def measures(p: ProblemReport, tol: float | None) -> dict[str, Any]:
    """solver → the harness's own stationarity measure of its run at the report's tol
    (:mod:`lienewton.harness.validation.stationarity`; empty without a tol or a built
    problem)."""
    from lienewton.harness.validation.stationarity import DEFAULT_CTOL, measure_result

    tol = p.tol if p.tol is not None else tol  # the problem's own test first
    if tol is None or not p.solved:
        return {}
    return {name: measure_result(p.obj, r, tol=tol, criterion=p.criterion,
                                 ctol=p.ctols.get(name, DEFAULT_CTOL))
            for name, r in p.runs}  # fmt: skip


def results_frame(problems: Sequence[ProblemReport], tol: float | None = None):
    """The ``results.csv`` table (pandas DataFrame, columns :data:`RESULTS_COLUMNS`);
    ``stationarity``/``stationary`` are the harness's own measure at ``tol``
    (:func:`measures`; empty without a tol)."""
    import pandas as pd

    rows = []
    for p in problems:
        if p.solved:
            measured = measures(p, tol)
            for name, r in p.runs:
                m = measured.get(name)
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
                        "stationarity": None if m is None else m.residual,
                        "stationary": None if m is None else m.stationary,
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


def torque_labels(built, nu: int) -> list[str]:
    """Names of the nu torque columns: actuators (or their joints), else joint names."""
    model = built.model
    acts = getattr(model, "actuators", ())
    if len(acts) == nu:
        # an unnamed actuator is named after what it drives (joint -1: a tendon)
        return [
            a.name
            or (model.joint_names[a.joint] if a.joint >= 0 else f"tendon {a.tendon or k}")
            for k, a in enumerate(acts)
        ]
    if len(built.joint_names) == nu:
        return list(built.joint_names)
    return [f"u{k}" for k in range(nu)]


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


SUMMARY_HEADERS = output.COMPARISON_HEADERS + ("Best J", "Time to best (s)",
                                               output.STATIONARITY_HEADER)  # fmt: skip


def comparison_rows(runs: Sequence[tuple[str, Result]],
                    measured: dict[str, Any] | None = None) -> list[tuple[str, ...]]:  # fmt: skip
    """Cells of :data:`SUMMARY_HEADERS`: ``output.format_comparison``'s plus best J and time,
    and the harness's own stationarity measure (``measured``, :func:`measures`)."""
    measured = measured or {}
    return [
        output.comparison_cells(name, r) + (_num(r.best_fun, ".10g"), _num(r.time_to_best, ".3f"),
                                            output.stationarity_cell(measured.get(name)))
        for name, r in runs
    ]


def _stopping(p: ProblemReport, tol: float | None) -> str:
    """``"‖pg‖ ≤ 1e-06·max(1, |J|) (relative)"``: the problem's test ("" without a tol)."""
    from lienewton.harness.tolerance import describe

    tol = p.tol if p.tol is not None else tol
    return "" if tol is None else describe(p.criterion, tol)


def problem_markdown(p: ProblemReport, files: dict[str, str], tol: float | None) -> str:
    """The summary section of one problem."""
    out = [f"## {p.name}", ""]
    if not p.solved:
        label = "Not yet supported" if p.status == NOT_SUPPORTED else "Not solved (error)"
        out += [f"**{label}:** {p.message}", ""]
        return "\n".join(out)
    o = p.obj
    measured = measures(p, tol)
    out += [
        f"{len(o.joint_names)} joints ({', '.join(o.joint_names)}), {o.spline.n_ctrl} control "
        f"points, degree {o.spline.degree}, t_f = {o.spline.t_f:g} s, {o.n} free parameters"
        + (f"; stopping test {_stopping(p, tol)}" if _stopping(p, tol) else "")
        + ".",
        "",
        markdown_table(
            SUMMARY_HEADERS,
            comparison_rows(p.runs, measured)
            + [(n, "-", "-", "-", "-", ERROR, "-", "-", "-") for n, _ in p.failures],
            "<>>>><>>>",
        ),
        "",
        "A run stopped by its budget or iteration limit shows its status (`budget_exhausted`, "
        "`max_iter`), never `converged`; its best J and the time it was reached are in the "
        "next two columns. *Harness ‖pg‖* is the harness's own stationarity measure at the "
        "returned point (the projected-gradient norm computed by the harness, not the "
        "solver's report; `lienewton.harness.validation.stationarity`), `> tol` when it is "
        "above the tolerance, whatever the status says.",
        "",
    ]
    flagged = [f"- **{n}** claims converged, but the harness's ‖pg‖ "
               f"{measured[n].line(True)}" for n, r in p.runs
               if r.success and n in measured and not measured[n].stationary]  # fmt: skip
    out += flagged + ([""] if flagged else [])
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

