"""Solver comparison from a sweep's CSVs: performance and data profiles, a summary, plots.

Definitions (what the tables and plots show):

* A *problem instance* is a (problem, control points, degree, points per span, seed)
  tuple (:data:`INSTANCE`); each solver of the sweep ran it once.  Only *complete*
  instances, those with a row for every solver of the table, enter the profiles, the
  ratios and the solved counts (an interrupted sweep leaves some incomplete; the summary
  says how many).
* One definition of *solved* (:func:`solved`), used by the summary's success column, the
  performance profiles and the data profiles alike.  A run is solved at ε when

  1. it is *stationary* by the harness's own measure at the point it returned (the
     results' ``stationary`` column: the projected-gradient norm, computed by the harness
     and not reported by the solver, ≤ the sweep's ``tol``, one tolerance for every
     method; with constraints the KKT residual, and the violation ≤ 1e-6;
     :mod:`lienewton.harness.validation.stationarity`), and
  2. its J reached the level of the best run: some iterate has
     J − J_best ≤ ε (J₀ − J_best), with J_best the lowest finite J any run reached on the
     instance (any iterate, from ``iterations.csv``; with constraints only the iterates
     whose ``constraint_violation`` is at most :data:`FEASIBLE` = 1e-6, the ctol of the
     stationarity measure, count, for J and for J_best: an infeasible iterate's J is below
     the feasible optimum) and J₀ the run's J at iteration 0 (the start, the same for every
     method): the convergence test of Moré & Wild,
     "Benchmarking derivative-free optimization algorithms", SIAM J. Optim. 20(1), 2009,
     eq. (2.2), f(x₀) − f(x) ≥ (1 − τ)(f(x₀) − f_L) with τ = ε.

  So a method that stops at a point the harness does not find stationary, or at a local
  minimum worse than another run's, has not solved the instance, whatever its status
  says.  The method's own claim (status ``converged``) is a separate column; a run that
  claims convergence but is not stationary is flagged (:func:`claimed_not_stationary`).
  The success column and the performance profiles use :data:`SUCCESS_EPS` = 1e-3, each
  data profile its own ε; an unsolved run (an error row included) has the value ∞.
* Objective evaluations (:func:`evaluations`): every call of the objective, of J, ∇J or
  ∇²J, counts once; finite-difference approximations made from such calls do not count
  again.  (The analytic methods get J from their gradient and Hessian calls: their
  ``nfev`` is only the line search's J-only calls, 0 for BFGS, so ``nfev`` alone would
  not compare.)
* Performance profile (Dolan–Moré) on a metric (the run's wall time or objective
  evaluations): the ratio r(p, s) = t(p, s) / min over solvers of t(p, ·), ∞ for a run
  not solved at :data:`SUCCESS_EPS` or when no solver solved p; ρ_s(τ) is the fraction of
  instances with r(p, s) ≤ τ.
* Data profile (Moré–Wild): e(p, s) is the objective evaluations made up to the first
  iterate that passes the J test at ε, for a run solved at ε (∞ otherwise); d_s(α) is
  the fraction of instances with e(p, s) ≤ α.  Its value for α → ∞ is the fraction
  solved at ε: the success column is the data profile at its ε.
* Per solver (:func:`solver_table`): runs, how many claim convergence, how many are
  stationary by the harness's measure and how many claim convergence without being
  stationary, how many are solved at :data:`SUCCESS_EPS` and the success rate (solved /
  complete instances), median wall time and median iterations of its solved runs, and
  the geometric mean, over the complete instances it solved, of its wall-time ratio to
  the best.

:func:`write_report` writes ``summary.md`` and four PNG plots beside the results CSV
(names: :func:`~harness.sweep_store.companions`), each atomically.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lienewton.harness.report.folder import _save_png, atomic_write_text
from lienewton.harness.report.plots import _figure
from lienewton.harness.report.tables import markdown_table
from lienewton.harness.sweep.spec import SweepError
from lienewton.harness.sweep.store import (
    check_iterations,
    companions,
    read_iterations,
    read_results,
)

INSTANCE: tuple[str, ...] = ("problem", "control_points", "degree", "points_per_span", "seed")
CLAIMED = "converged"  # the status of a method's own claim of convergence
METRICS = {"wall_time_s": "wall time", "evaluations": "objective evaluations"}
FD_PREFIX = "fd_"  # the finite-difference methods' names
EPSILONS = (1e-3, 1e-6)
SUCCESS_EPS = EPSILONS[0]  # ε of the success column and the performance profiles
FEASIBLE = 1e-6  # an iterate counts for J_best and the J test when its violation is at most this
TAUS = (1.0, 1.5, 2.0, 4.0, 10.0, 100.0)  # the summary's performance-profile columns


def evaluations(frame):
    """Objective evaluations of each row (a results or iterations row with a ``solver``).

    Every call of the objective counts once, whatever its order (a gradient or Hessian
    call also returns J), and an approximation made from such calls does not count again:

    * methods working from f alone (:data:`lienewton.solvers.driver.FUN_ONLY`: ``fd_bfgs``,
      ``fd_newton_f``): ``nfev``, which counts every J call of their differences
      (their ``ngev``/``nhev`` count approximations formed);
    * the other ``fd_*`` methods (``fd_newton``: Hessians from differences of ∇J):
      ``nfev + ngev`` (``nhev`` counts the Hessians formed from those gradient calls);
    * the analytic methods: ``nfev + ngev + nhev``.

    Shape: a float Series like ``frame``'s index; NaN where a count is missing.
    """
    from lienewton.solvers.driver import FUN_ONLY

    name = frame["solver"].astype(str)
    fun_only = name.isin(FUN_ONLY).to_numpy()
    fd_grad = (name.str.startswith(FD_PREFIX) & ~name.isin(FUN_ONLY)).to_numpy()
    n = {c: frame[c].astype(float) for c in ("nfev", "ngev", "nhev")}
    total = n["nfev"] + n["ngev"] + n["nhev"]
    total = total.where(~fd_grad, n["nfev"] + n["ngev"])
    return total.where(~fun_only, n["nfev"])


def _key(frame) -> list[tuple]:
    return list(frame[list(INSTANCE)].itertuples(index=False, name=None))


def solver_order(names) -> list[str]:
    """The distinct ``names`` in the order of :data:`lienewton.solvers.METHODS`, others by name."""
    from lienewton import solvers

    known = list(solvers.METHODS)
    return sorted(set(names), key=lambda s: (known.index(s) if s in known else len(known), s))


def check_unique(results, source: str | Path = "the results") -> None:
    """One row per (instance, solver) pair.

    Raises:
        SweepError: ``"<source>: line <n>: run '<id>' has more than one row (also line
            <m>); …"``, the lines as in the file (the header is line 1) when ``results`` is
            a frame as :func:`~lienewton.harness.sweep.store.read_results` returns it.
    """
    columns = list(INSTANCE) + ["solver"]
    dup = results.duplicated(columns)
    if not dup.any():
        return
    i = int(np.flatnonzero(dup.to_numpy())[0])
    keys = list(results[columns].itertuples(index=False, name=None))
    j = keys.index(keys[i])  # the first row of that run
    raise SweepError(
        f"{source}: line {i + 2}: run {results['run_id'].iloc[i]!r} has more than one row "
        f"(also line {j + 2}); expected one row per run (rows of two different sweeps?)"
    )


def complete(results, source: str | Path = "the results"):
    """(rows of complete instances, number of incomplete instances, solvers in order).

    Solvers are in the order of :data:`lienewton.solvers.METHODS`, others after them by name (not
    in row order, which is completion order); an instance is complete if every solver
    has a row for it.  ``source`` names the results in an error (its file).

    Raises:
        SweepError: a (instance, solver) pair has two rows (not a sweep's results):
            :func:`check_unique`.
    """
    solvers = solver_order(results["solver"])
    check_unique(results, source)
    counts = results.groupby(list(INSTANCE), sort=False)["solver"].transform("size")
    full = counts == len(solvers)
    incomplete = results.loc[~full, list(INSTANCE)].drop_duplicates()
    return results[full], len(incomplete), solvers


def performance_ratios(results, iterations, metric: str, eps: float = SUCCESS_EPS):
    """r(p, s): DataFrame, one row per complete instance (index :data:`INSTANCE`), one
    column per solver; ∞ for a run not solved at ``eps`` (:func:`solved`) or an instance
    no solver solved."""
    import pandas as pd

    rows, _, solvers = complete(results)
    raw = evaluations(rows) if metric == "evaluations" else rows[metric].astype(float)
    value = raw.where(solved(results, iterations, eps).loc[rows.index], math.inf)
    table = (
        pd.DataFrame({"solver": rows["solver"], "value": value})
        .set_index(pd.MultiIndex.from_tuples(_key(rows), names=list(INSTANCE)))
        .pivot(columns="solver", values="value")
    )
    table = table.reindex(columns=solvers)
    v = table.to_numpy(float)  # (instances, solvers); a missing cell cannot occur (complete)
    best = v.min(axis=1, initial=math.inf)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = v / best
    r[(v == 0) & (best == 0)] = 1.0  # 0/0: a tie at a metric of 0
    r[~np.isfinite(v) | ~np.isfinite(best[:, 0])[:, None]] = math.inf  # unsolved
    return pd.DataFrame(r, index=table.index, columns=table.columns)


def profile(values, grid: Sequence[float]):
    """ρ_s(x) for x in ``grid``: the fraction of rows of ``values`` (instances × solvers,
    ratios or evaluations) that are ≤ x, per solver; DataFrame indexed by ``grid``."""
    import pandas as pd

    v = values.to_numpy(float)  # (instances, solvers)
    x = np.asarray(list(grid), dtype=float)
    with np.errstate(invalid="ignore"):  # no instances: 0/0, NaN
        frac = (v[:, :, None] <= x[None, None, :]).sum(axis=0).T / len(v)
    out = {s: frac[:, j] for j, s in enumerate(values.columns)}
    return pd.DataFrame(out, index=pd.Index(list(grid), name="x"))


def first_pass(results, iterations, eps: float):
    """The first iterate of each run (of a complete instance) that passes the J test at
    ``eps`` (module docstring): DataFrame indexed by ``run_id``, columns ``iteration``,
    ``evaluations`` (:func:`evaluations` up to it) and ``wall_time_s``; runs that never
    pass are absent."""
    import pandas as pd

    rows, _, _ = complete(results)
    rows = rows[["run_id", "solver", *INSTANCE]]
    its = iterations.merge(rows, on="run_id", how="inner")
    its = its[np.isfinite(its["J"].astype(float))]
    if "constraint_violation" in its.columns:  # a constrained run's infeasible iterates
        its = its[~(its["constraint_violation"].astype(float) > FEASIBLE)]
    if its.empty:
        return pd.DataFrame(columns=["iteration", "evaluations", "wall_time_s"],
                            index=pd.Index([], name="run_id"), dtype=float)  # fmt: skip
    best = its.groupby(list(INSTANCE))["J"].transform("min").astype(float)
    j0 = its.sort_values("iteration").groupby("run_id")["J"].transform("first")
    j0 = j0.reindex(its.index).astype(float)
    its = its.assign(evaluations=evaluations(its))
    ok = (its["J"].astype(float) - best <= eps * (j0 - best)) & its["evaluations"].notna()
    first = its[ok].sort_values("iteration").groupby("run_id", sort=False).head(1)
    return first.set_index("run_id")[["iteration", "evaluations", "wall_time_s"]].astype(float)


def solved(results, iterations, eps: float = SUCCESS_EPS):
    """Whether each row of ``results`` is solved at ``eps`` (module docstring): stationary
    by the harness's measure and at the J level of the best run, in a complete instance.

    Returns:
        A bool Series with ``results``' index.
    """
    rows, _, _ = complete(results)
    passed = results["run_id"].isin(first_pass(results, iterations, eps).index)
    stationary = results["stationary"].fillna(False).astype(bool)
    return stationary & passed & results.index.isin(rows.index)


def claimed_not_stationary(results):
    """The rows whose method claims convergence (status ``converged``) at a point the
    harness does not find stationary (a bool Series with ``results``' index)."""
    return (results["status"] == CLAIMED) & ~results["stationary"].fillna(False).astype(bool)


def evaluations_to_pass(results, iterations, eps: float):
    """e(p, s) of the data profile at tolerance ``eps``: DataFrame, complete instances ×
    solvers, the :func:`evaluations` up to the first iterate passing the J test, for a run
    solved at ``eps`` (∞ otherwise)."""
    import pandas as pd

    rows, _, solvers = complete(results)
    index = pd.MultiIndex.from_tuples(_key(rows), names=list(INSTANCE)).unique()
    values = np.full((len(index), len(solvers)), math.inf)
    first = first_pass(results, iterations, eps)
    ok = solved(results, iterations, eps)
    row_of = {k: i for i, k in enumerate(index)}
    col_of = {s: j for j, s in enumerate(solvers)}
    for r in rows[ok.loc[rows.index]].itertuples(index=False):
        key = tuple(getattr(r, c) for c in INSTANCE)
        values[row_of[key], col_of[r.solver]] = float(first.loc[r.run_id, "evaluations"])
    return pd.DataFrame(values, index=index, columns=solvers)


def solver_table(results, iterations, eps: float = SUCCESS_EPS) -> list[dict]:
    """Per solver (in :func:`solver_order`): runs; claims of convergence, stationary runs
    (harness), claims without stationarity; solved at ``eps`` and the success rate over
    the complete instances; median wall time and iterations of the solved runs;
    geometric-mean time ratio over solved instances."""
    ratios = performance_ratios(results, iterations, "wall_time_s", eps)
    done = solved(results, iterations, eps)
    flagged = claimed_not_stationary(results)
    rows, _, _ = complete(results)
    out = []
    for s in solver_order(results["solver"]):
        mask = results["solver"] == s
        mine = results[mask]
        ok = mine[done[mask]]
        instances = int((rows["solver"] == s).sum())
        r = ratios[s][np.isfinite(ratios[s])] if s in ratios else ratios.iloc[:0, 0]
        out.append(
            {
                "solver": s,
                "runs": len(mine),
                "claimed": int((mine["status"] == CLAIMED).sum()),
                "stationary": int(mine["stationary"].fillna(False).astype(bool).sum()),
                "claimed_not_stationary": int(flagged[mask].sum()),
                "solved": len(ok),
                "success": len(ok) / instances if instances else math.nan,
                "median_time_s": float(ok["wall_time_s"].median()) if len(ok) else math.nan,
                "median_iterations": float(ok["iterations"].median()) if len(ok) else math.nan,
                "geomean_ratio": float(np.exp(np.log(r.to_numpy(float)).mean()))
                if len(r)
                else math.nan,
                "ratio_instances": len(r),
            }
        )
    return out


# --------------------------------------------------------------------------- plots


def _step_plot(path: Path, curves, xlabel: str, title: str, *, logx: bool, panels=None):
    """One or more panels of ρ_s(x) step curves; ``curves``: list of (panel title, frame)."""
    fig = _figure(figsize=(6.5 * len(curves), 4.5))
    axes = fig.subplots(1, len(curves), squeeze=False)[0]
    for ax, (sub, frame) in zip(axes, curves, strict=True):
        x = np.asarray(frame.index, dtype=float)
        for s in frame.columns:
            ax.step(x, frame[s].to_numpy(float), where="post", label=s)
        if logx:
            ax.set_xscale("log", base=2 if "τ" in xlabel else 10)
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("fraction of instances")
        ax.set_title(sub)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    fig.suptitle(title)
    fig.subplots_adjust(left=0.09, right=0.97, bottom=0.13, top=0.86, wspace=0.25)
    return _save_png(path, fig)


def _tau_grid(ratios) -> np.ndarray:
    finite = ratios.to_numpy(float)
    finite = finite[np.isfinite(finite)]
    top = max(2.0, float(finite.max()) * 1.05) if finite.size else 2.0
    return np.unique(np.concatenate([np.geomspace(1.0, top, 200), finite]))


def _alpha_grid(tables) -> np.ndarray:
    vals = np.concatenate([t.to_numpy(float).ravel() for t in tables])
    vals = vals[np.isfinite(vals)]
    top = max(10.0, float(vals.max()) * 1.05) if vals.size else 10.0
    return np.unique(np.concatenate([np.geomspace(1.0, top, 200), vals]))


def median_cost_curves(results, iterations, points: int = 100) -> dict[str, dict]:
    """Per problem: times (shape (points,)) and per solver the median over its runs of
    the run's last J at or before each time (J0 before its first iterate, its final J
    after it ended; runs with no iterates are left out; NaN J stays NaN).

    Returns problem -> {"t": array, solver: array}."""
    out: dict[str, dict] = {}
    its = iterations.merge(results[["run_id", "problem", "solver"]], on="run_id")
    for problem, pi in its.groupby("problem", sort=False):
        tmax = float(pi["wall_time_s"].max())
        tmin = float(pi.loc[pi["wall_time_s"] > 0, "wall_time_s"].min()) if (
            pi["wall_time_s"] > 0).any() else 1e-3  # fmt: skip
        t = np.geomspace(min(tmin, tmax), max(tmax, tmin * 1.01), points)
        curves: dict = {"t": t}
        for solver, si in pi.groupby("solver", sort=False):
            cols = []
            for _, run in si.groupby("run_id", sort=False):
                run = run.sort_values("iteration")
                rt, rj = run["wall_time_s"].to_numpy(float), run["J"].to_numpy(float)
                k = np.searchsorted(rt, t, side="right") - 1
                # Before its first iterate is logged a run stands at its start, J0.
                cols.append(rj[np.clip(k, 0, None)])
            with warnings.catch_warnings():  # a time before every run's start: NaN, expected
                warnings.simplefilter("ignore", RuntimeWarning)
                curves[solver] = np.nanmedian(np.vstack(cols), axis=0) if cols else None
        out[str(problem)] = curves
    return out


def _plot_median_cost(path: Path, curves: dict[str, dict], title: str) -> Path:
    n = max(len(curves), 1)
    fig = _figure(figsize=(5.5 * n, 4.2))
    axes = fig.subplots(1, n, squeeze=False)[0]
    for ax, (problem, c) in zip(axes, curves.items(), strict=False):
        positive = True
        for s, j in c.items():
            if s == "t" or j is None:
                continue
            ax.plot(c["t"], j, label=s)
            positive &= bool(np.all(j[np.isfinite(j)] > 0))
        ax.set_xscale("log")
        if positive:
            ax.set_yscale("log")
        ax.set_xlabel("wall time since the run started (s)")
        ax.set_ylabel("median J over the runs")
        ax.set_title(problem)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.subplots_adjust(left=0.09, right=0.97, bottom=0.13, top=0.86, wspace=0.25)
    return _save_png(path, fig)


# --------------------------------------------------------------------------- summary


def _fmt(v: float, spec: str) -> str:
    return "–" if v is None or not math.isfinite(v) else format(v, spec)


def summary_markdown(results, iterations, name: str, files: dict[str, Path]) -> str:
    """The ``summary.md`` text: counts, the per-solver table, both profiles at a few
    points, and the plots."""
    rows, incomplete, solvers = complete(results)
    n_inst = len(rows[list(INSTANCE)].drop_duplicates())
    lines = [f"# Sweep summary: {name}", ""]
    statuses = results["status"].value_counts().sort_index()
    lines.append(
        f"{len(results)} runs, {len(solvers)} solvers, {n_inst} complete problem instances "
        f"(problem, control points, degree, points per span, seed)"
        + (f"; {incomplete} incomplete instances left out of the profiles" if incomplete else "")
        + ". Statuses: "
        + ", ".join(f"{n} {s}" for s, n in statuses.items())
        + "."
    )
    tols = results["stationarity_tol"].astype(float)
    tols = tols[np.isfinite(tols)]
    tol_text = (f"{tols.min():.3g}" if tols.min() == tols.max() else
                f"{tols.min():.3g} to {tols.max():.3g}") if len(tols) else "–"  # fmt: skip
    eps = SUCCESS_EPS
    lines += ["", "## Per solver", ""]
    lines.append(
        markdown_table(
            ("Solver", "Runs", "Claims converged", "Stationary", "Claims, not stationary",
             f"Solved (ε = {eps:g})", "Success", "Median time (s)", "Median iterations",
             "Geo-mean time ratio", "Instances in ratio"),
            [
                (r["solver"], str(r["runs"]), str(r["claimed"]), str(r["stationary"]),
                 str(r["claimed_not_stationary"]), str(r["solved"]), _fmt(r["success"], ".0%"),
                 _fmt(r["median_time_s"], ".3g"), _fmt(r["median_iterations"], ".0f"),
                 _fmt(r["geomean_ratio"], ".3g"), str(r["ratio_instances"]))
                for r in solver_table(results, iterations, eps)
            ],
        )
    )  # fmt: skip
    lines += [
        "",
        "*Claims converged*: the method's own status. *Stationary*: the harness's own "
        "measure at the returned point (projected-gradient norm, or with constraints the "
        f"KKT residual and the violation), computed by the harness, ≤ tol = {tol_text} "
        "for every method. *Solved*: stationary, and J within ε of the best J any run "
        "found on the instance, J − J_best ≤ ε (J₀ − J_best) (Moré & Wild 2009, eq. 2.2), "
        f"ε = {eps:g}; *Success* is solved over the complete instances, the value the data "
        f"profile at ε = {eps:g} ends at. The performance profiles count only solved runs "
        "(at this ε). Median time and iterations are over the solver's solved runs; the "
        "geometric mean of its wall-time ratio to the best solver is over the complete "
        "instances it solved.",
    ]
    flagged = results[claimed_not_stationary(results)]
    if len(flagged):
        lines += ["", f"Runs whose method claims convergence above the tolerance "
                  f"({len(flagged)}):", ""]  # fmt: skip
        for r in flagged.head(20).itertuples(index=False):
            lines.append(f"- `{r.run_id}`: harness ‖pg‖ {_fmt(r.stationarity, '.3g')} > "
                         f"tol {_fmt(r.stationarity_tol, '.3g')}"
                         + (f", violation {r.stationarity_violation:.3g}"
                            if r.stationarity_violation > 0 else "")
                         + f" ({r.message})")  # fmt: skip
        if len(flagged) > 20:
            lines.append(f"- and {len(flagged) - 20} more")
    for metric, label in METRICS.items():
        ratios = performance_ratios(results, iterations, metric)
        prof = profile(ratios, TAUS)
        lines += ["", f"## Performance profile: {label}", "",
                  f"Fraction of instances solved (ε = {eps:g}) within τ × the best solver's "
                  + label + ".", ""]  # fmt: skip
        lines.append(
            markdown_table(
                ("Solver", *(f"τ = {t:g}" for t in TAUS)),
                [(s, *(_fmt(prof.loc[t, s], ".2f") for t in TAUS)) for s in prof.columns],
            )
        )
    for eps in EPSILONS:
        e = evaluations_to_pass(results, iterations, eps)
        finite = e.to_numpy(float)
        finite = finite[np.isfinite(finite)]
        # α at the quartiles of the evaluations that passed: values that occur, not guesses.
        quartiles = (0.25, 0.5, 0.75, 1.0)
        alphas = (
            sorted({float(np.quantile(finite, q, method="higher")) for q in quartiles})
            if finite.size
            else []
        )
        prof = profile(e, alphas)
        final = {s: float(np.isfinite(e[s].to_numpy(float)).mean()) if len(e) else math.nan
                 for s in e.columns}  # d_s(α → ∞): the fraction solved at this ε
        lines += ["", f"## Data profile: ε = {eps:g}", "",
                  "Fraction of instances solved at this ε (stationary, and J − J_best ≤ "
                  "ε (J₀ − J_best)) within α objective evaluations of the first iterate at "
                  "that level. For α → ∞ (solved at this ε): "
                  + ", ".join(f"{s} {_fmt(v, '.0%')}" for s, v in final.items()) + ".",
                  ""]  # fmt: skip
        if alphas:
            lines.append(
                markdown_table(
                    ("Solver", *(f"α = {a:g}" for a in alphas)),
                    [(s, *(_fmt(prof.loc[a, s], ".2f") for a in alphas)) for s in prof.columns],
                )
            )
        else:
            lines.append("No run passed the test.")
    lines += ["", "## Plots", ""]
    for role, caption in (
        ("profile_time", "Performance profile, wall time"),
        ("profile_evaluations", "Performance profile, objective evaluations"),
        ("data_profile", "Data profiles"),
        ("median_J", "Median J against wall time"),
    ):
        if role in files:
            lines.append(f"![{caption}]({files[role].name})")
            lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def write_report(results_csv: str | Path, iterations_csv: str | Path | None = None,
                 *, name: str | None = None) -> dict[str, Path]:  # fmt: skip
    """Write ``summary.md`` and the plots beside ``results_csv``; returns role -> path.

    ``iterations_csv`` defaults to the companion name; ``name`` (the title) to the
    CSV's folder name.

    Raises:
        SweepError: a CSV is missing or not a sweep's, or holds no runs.
    """
    results_csv = Path(results_csv)
    files = companions(results_csv)
    iterations_csv = Path(iterations_csv) if iterations_csv else files["iterations"]
    for p, what in ((results_csv, "results"), (iterations_csv, "iterations")):
        if p.is_dir():  # "no such file" would send the user looking for a missing path
            raise SweepError(f"{p}: is a directory; expected the sweep's {what} CSV "
                             f"(e.g. {p / f'{what}.csv'})")  # fmt: skip
        if not p.is_file():
            raise SweepError(f"{p}: no such file; expected the sweep's {what} CSV")
    results = read_results(results_csv)
    if results.empty:
        raise SweepError(f"{results_csv}: no runs yet; expected at least one results row")
    check_unique(results, results_csv)  # named by its file, before anything is written
    iterations = read_iterations(iterations_csv)
    check_iterations(results, iterations, results_csv, iterations_csv)  # the same sweep's
    name = name or results_csv.resolve().parent.name
    written: dict[str, Path] = {}
    for metric, label in METRICS.items():
        ratios = performance_ratios(results, iterations, metric)
        role = "profile_time" if metric == "wall_time_s" else "profile_evaluations"
        written[role] = _step_plot(
            files[role], [(f"{label}; solved: stationary, ε = {SUCCESS_EPS:g}",
                           profile(ratios, _tau_grid(ratios)))],
            "performance ratio τ (to the best solver)",
            f"{name}: performance profile on {label} ({len(ratios)} instances)", logx=True,
        )  # fmt: skip
    tables = [evaluations_to_pass(results, iterations, eps) for eps in EPSILONS]
    alphas = _alpha_grid(tables)
    written["data_profile"] = _step_plot(
        files["data_profile"],
        [(f"ε = {eps:g}", profile(t, alphas)) for eps, t in zip(EPSILONS, tables, strict=True)],
        "objective evaluations α", f"{name}: data profiles ({len(tables[0])} instances)",
        logx=True,
    )  # fmt: skip
    written["median_J"] = _plot_median_cost(
        files["median_J"], median_cost_curves(results, iterations),
        f"{name}: median J against time, per solver",
    )  # fmt: skip
    text = summary_markdown(results, iterations, name, written)
    written["summary"] = atomic_write_text(files["summary"], text)
    return written
