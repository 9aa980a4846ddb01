"""Sweep files: the grid of runs (problems × solvers × splines × quadrature × seeds).

A sweep file is TOML.  Every key, with its default (all but ``problems`` and
``lienewton.solvers`` are optional):

.. code-block:: toml

    name = "two_link_grid"        # default: the file stem; names the default output folder
    description = "..."           # free text, ignored
    problems = ["two_link", "my_arm.toml"]  # bundled names, or paths (ending in .toml or
                                  # holding a "/") relative to this file, or absolute
    solvers = ["newton", "bfgs"]  # names from solvers.METHODS
    control_points = [7, 9]       # per joint; default: each problem's own
    degree = [3]                  # spline degree; default: each problem's own
    points_per_span = [10]        # Gauss–Legendre nodes per knot span; default: the problem's
    seeds = [0, 1]                # start points, default [0] (see below)
    perturbation = 0.1            # σ of the start perturbation, rad (hinges) or m (slides);
                                  # refused where unused: starts > 1, or every seed 0
    starts = 1                    # starting points per run (multi-start, see below)
    criterion = "relative"        # stopping test: "relative" (tol × max(1, |J|)) or
                                  # "absolute"; default per problem (below)
    tol = 1e-6                    # projected-gradient tolerance; default per problem (below)
    max_iter = 50                 # iteration limit; default: each solver's own
    max_time = 60.0               # wall-clock budget per run, s
    output = "results.csv"        # CSV path, relative to the working directory and inside
                                  # it (else refused: use --out);
                                  # default reports/sweeps/<name>/results.csv

    [options.newton]              # options of one solver of the sweep, for all its runs
    beta = 1e-6
    [options.ipopt]               # a method taking **options (ipopt) takes any key
    mu_strategy = "adaptive"

Stopping test: ``criterion`` and ``tol`` apply to every run and are resolved per problem by
:func:`lienewton.harness.tolerance.default_tolerance`, as ``solve`` resolves them: without
either key the bundled paper problems stop at the paper's absolute ‖pg‖ ≤ 1e-2 and any other
problem file at the relative ‖pg‖ ≤ 1e-6·max(1, |J|); ``criterion`` alone takes its own
default tol (relative 1e-6, absolute 1e-2), ``tol`` alone each problem's default criterion.
The harness's stationarity verdict of each row (``stationary``, against
``stationarity_tol``) uses the same test, so ``stationarity_tol`` shows it per row: the tol,
times max(1, |J|) for the relative criterion.

The grid axes (``problems`` ... ``seeds``) are non-empty lists without repeats; the
runs are their Cartesian product, in that order.  Unknown keys, wrong types and
unknown solvers or problems are :class:`~lienewton.models.errors.ProblemError` naming the file
and the key (the checks of :mod:`lienewton.models.toml_check`, shared with problem files).
Problems are loaded when the sweep file is read (so a typo fails before
any run), but built per run: a problem that fails to build (a closed chain, bounds
that exclude the start, a spline with too few control points for its degree) is a
failed run, not a failed sweep.  A problem with an ``[initial_guess]`` has a fixed
number of free control points, so sweeping its ``control_points`` gives error rows.

``[options.NAME]`` tables: NAME must be one of ``solvers``; each key must be an option
the method declares (``lienewton solvers`` lists them; a method taking ``**options``
accepts any), never one of minimize's own keywords (``tol``, ``max_iter``, ``max_time``
are the sweep's keys), and is checked when the file is read; the values (any TOML value
but a table) are passed to every run of that solver (``solvers.minimize(...,
options=...)``) and are not part of the run id.  The values of lienewton's own methods
(the built-ins and the ipopt and scipy adapters) are checked when the file is read too,
by the method's own checks (those ``solve --option`` meets; :func:`_check_values`), each
key alone and then the table together; a plugin's values are checked by its runs.

Start points: seed 0 is the problem's own x0 (its ``[initial_guess]`` or the even
spacing between start and end).  Seed k > 0 is
``clip(x0 + numpy.random.default_rng(k).normal(0.0, perturbation, n), lower, upper)``,
so every solver of a grid point starts from the same perturbed point.  ``perturbation``
applies only there: given with ``starts`` > 1 (below) or with no seed > 0 it is refused,
naming the key and why, rather than ignored.

Multi-start: with ``starts = K`` (K > 1; an integer, not a grid axis: every run of the
sweep is one) each run is :func:`lienewton.harness.multistart.multistart` of its solver
from K starting points, the run's seed seeding their perturbations (start 0 is always the
problem's own x0, start 1 the minimum-jerk guess, starts k >= 2 seeded bumps of the two;
``perturbation`` is not used, so the key is refused), ``max_time`` per start. The row is
the multi-start as one run: ``status``, ``converged``, ``cost``, ``grad_norm`` those of
its kept run (the converged start with the lowest J; if none converged, the start with
the lowest best J, not converged), ``best_cost`` the lowest J any start reached;
``iterations``, ``nfev``, ``ngev``, ``nhev`` and ``wall_time_s`` the sums over the starts
(the work the multi-start did), ``time_to_best_s`` the time from the first start to the
kept start's best point; ``message`` ends with the distinct minima found (``K starts: M
distinct minima, J a to b``). Its history in ``iterations.csv`` is the starts' histories
one after another, the iteration numbers, evaluation counts and times running on from
start to start (so it has ``iterations`` + K rows). The run id ends in ``|K<K>`` (e.g.
``two_link|newton|m9|k3|q10|s0|K4``), so a resumed sweep never mixes rows of another K.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from lienewton import solvers
from lienewton.harness.multistart import MAX_STARTS
from lienewton.harness.tolerance import CRITERIA, default_tolerance
from lienewton.models import problem as problems
from lienewton.models import toml_check as check
from lienewton.models.errors import LieNewtonError, ProblemError
from lienewton.solvers.errors import SolverError

DEFAULT_MAX_TIME = 60.0  # s per run
DEFAULT_PERTURBATION = 0.1  # rad (hinges) or m (slides)
ERROR_STATUS = "error"  # the status of a run that raised (it has no history)
_KEYS = {
    "name",
    "description",
    "problems",
    "solvers",
    "control_points",
    "degree",
    "points_per_span",
    "seeds",
    "perturbation",
    "starts",
    "criterion",
    "tol",
    "max_iter",
    "max_time",
    "output",
    "options",
}


class SweepError(LieNewtonError):
    """A sweep cannot run as asked (existing CSV, foreign CSV header, unreachable cluster)."""


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One grid point: everything a worker needs, all picklable (no live MuJoCo objects)."""

    run_id: str
    problem: problems.Problem
    solver: str
    control_points: int
    degree: int
    points_per_span: int
    seed: int
    perturbation: float
    tol: float
    max_iter: int | None
    max_time: float
    starts: int = 1  # starting points (multi-start when > 1; module docstring)
    options: tuple[tuple[str, Any], ...] = ()  # the solver's [options.NAME], (key, value)s
    criterion: str = "absolute"  # of tol: "relative" (× max(1, |J|)) or "absolute"


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A validated sweep file (see the module docstring for the keys)."""

    name: str
    source: str
    problems: tuple[problems.Problem, ...]
    solvers: tuple[str, ...]
    control_points: tuple[int, ...] | None
    degree: tuple[int, ...] | None
    points_per_span: tuple[int, ...] | None
    seeds: tuple[int, ...]
    perturbation: float = DEFAULT_PERTURBATION
    tol: float | None = None  # None: each problem's default (module docstring)
    max_iter: int | None = None
    max_time: float = DEFAULT_MAX_TIME
    output: str | None = None
    starts: int = 1
    options: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()  # [options.NAME]
    criterion: str | None = None  # None: each problem's default (module docstring)

    def options_for(self, solver: str) -> tuple[tuple[str, Any], ...]:
        """The ``[options.<solver>]`` table as (key, value) pairs (empty without one)."""
        return dict(self.options).get(solver, ())

    @property
    def output_path(self) -> Path:
        """The CSV: ``output`` or ``reports/sweeps/<name>/results.csv`` (cwd-relative)."""
        return (
            Path(self.output)
            if self.output
            else Path("reports", "sweeps", self.name, "results.csv")
        )

    def runs(self) -> list[RunSpec]:
        """Every grid point, in grid order."""
        out = []
        for p, solver in itertools.product(self.problems, self.solvers):
            criterion, tol = default_tolerance(p, self.criterion, self.tol)
            axes = (
                self.control_points or (None,),
                self.degree or (p.degree,),
                self.points_per_span or (p.points_per_span,),
                self.seeds,
            )
            for m, k, q, seed in itertools.product(*axes):
                m = p.with_degree(k).control_points if m is None else m
                out.append(
                    RunSpec(
                        run_id(p.name, solver, m, k, q, seed, self.starts),
                        p,
                        solver,
                        m,
                        k,
                        q,
                        seed,
                        self.perturbation,
                        tol,
                        self.max_iter,
                        self.max_time,
                        self.starts,
                        self.options_for(solver),
                        criterion,
                    )
                )
        return out


def run_id(
    problem: str,
    solver: str,
    control_points: int,
    degree: int,
    points_per_span: int,
    seed: int,
    starts: int = 1,
) -> str:
    """The stable key of a grid point, e.g. ``two_link|newton|m9|k3|q10|s0`` (``…|K4`` for
    a multi-start of 4 starts)."""
    tail = f"|K{starts}" if starts > 1 else ""
    return f"{problem}|{solver}|m{control_points}|k{degree}|q{points_per_span}|s{seed}{tail}"


def _load_entry(where: str, base: Path, i: int, entry: str) -> problems.Problem:
    """A ``problems`` entry: a bundled name, or a path relative to the sweep file."""
    target: str | Path = entry
    if entry.endswith(".toml") or "/" in entry or os.sep in entry:
        path = Path(entry)
        target = path if path.is_absolute() else base / path
    try:
        return problems.load_problem(target)
    except LieNewtonError as e:
        raise ProblemError(f"{where}: key 'problems[{i}]': {e}") from None


def parse_sweep(data: dict[str, Any], where: str, base: Path | None = None) -> Sweep:
    """Validate a parsed sweep table (``where`` names the file in messages).

    Raises:
        ProblemError: naming ``where``, the key and what was expected.
    """
    base = base if base is not None else Path.cwd()
    check.check_keys(where, data, _KEYS)
    check.require(where, data, ("problems", "solvers"))
    name = data.get("name", Path(where).stem)
    if (
        not isinstance(name, str)
        or not re.fullmatch(r"[A-Za-z0-9_.-]+", name)
        or name in {".", ".."}
    ):
        raise check.error(where, "name", check.described(name), "a name of letters, digits, "
                          "'_', '-' or '.' (it names the output folder)")  # fmt: skip
    description = data.get("description", "")
    if not isinstance(description, str):
        raise check.error(where, "description", check.described(description), "a string")
    entries = check.str_list(where, "problems", data["problems"])
    loaded = tuple(_load_entry(where, base, i, e) for i, e in enumerate(entries))
    seen: dict[str, int] = {}
    for i, p in enumerate(loaded):
        if "|" in p.name:
            raise ProblemError(
                f"{where}: key 'problems[{i}]': problem name {p.name!r} contains "
                "'|', which separates the fields of a run id"
            )
        if p.name in seen:
            raise ProblemError(
                f"{where}: key 'problems': entries {seen[p.name]} and {i} are "
                f"both named {p.name!r}; run ids need distinct problem names"
            )
        seen[p.name] = i
    names = check.str_list(where, "solvers", data["solvers"])
    for i, s in enumerate(names):
        if s not in solvers.METHODS:
            # a broken plugin in the registry's own words (Registry.failure)
            what = solvers.registry.load_failure(s, "solver") or f"unknown solver {s!r}"
            raise ProblemError(
                f"{where}: key 'solvers[{i}]': {what}; expected one "
                f"of {', '.join(solvers.METHODS)}"
            )
    options = _parse_options(where, data.get("options", {}), names)
    axes = {}
    for key in ("control_points", "degree", "points_per_span"):
        axes[key] = check.int_list(where, key, data[key], 1) if key in data else None
    seeds = check.int_list(where, "seeds", data["seeds"], 0) if "seeds" in data else (0,)
    max_iter = data.get("max_iter")
    if max_iter is not None:
        check.integer(where, "max_iter", max_iter, 0)
    starts = check.integer(where, "starts", data.get("starts", 1), 1)
    if starts > MAX_STARTS:
        raise check.error(where, "starts", check.described(starts),
                          f"an integer from 1 to {MAX_STARTS}")  # fmt: skip
    output = data.get("output")
    if output is not None and (not isinstance(output, str) or not output.endswith(".csv")):
        raise check.error(where, "output", check.described(output), "a path ending in .csv")
    criterion = data.get("criterion")
    if criterion is not None and criterion not in CRITERIA:
        raise check.error(where, "criterion", check.described(criterion),
                          " or ".join(repr(c) for c in CRITERIA))  # fmt: skip
    perturbation = check.positive(
        where, "perturbation", data.get("perturbation", DEFAULT_PERTURBATION), zero=True
    )
    if "perturbation" in data:  # given where no start uses it: refused, not ignored
        if starts > 1:
            raise check.error(where, "perturbation",
                              f"{check.described(data['perturbation'])} with starts = {starts}",
                              "no 'perturbation' key when starts > 1 (a multi-start draws its "
                              "own start points: the problem's x0, the minimum-jerk guess and "
                              "seeded bumps of the two; it does not use perturbation)")  # fmt: skip
        if not any(seeds):
            raise check.error(where, "perturbation",
                              f"{check.described(data['perturbation'])} with seeds = "
                              f"{list(seeds)}", "a seed > 0 in 'seeds' for it to perturb, or "
                              "no 'perturbation' key (seed 0 starts from the problem's own "
                              "x0, unperturbed)")  # fmt: skip
    return Sweep(
        name=name,
        source=where,
        problems=loaded,
        solvers=names,
        control_points=axes["control_points"],
        degree=axes["degree"],
        points_per_span=axes["points_per_span"],
        seeds=seeds,
        perturbation=perturbation,
        tol=check.positive(where, "tol", data["tol"]) if "tol" in data else None,
        criterion=criterion,
        max_iter=max_iter,
        max_time=check.positive(where, "max_time", data.get("max_time", DEFAULT_MAX_TIME)),
        output=output,
        starts=starts,
        options=options,
    )


# minimize()'s own keywords that a sweep key sets (the rest of solvers.registry.COMMON,
# e.g. callback, gauss_newton, no sweep sets at all).
_SWEEP_SET = ("tol", "max_iter", "criterion", "max_time")


def _frozen(value: Any) -> Any:
    return tuple(_frozen(v) for v in value) if isinstance(value, list) else value


def _parse_options(
    where: str, table: Any, names: tuple[str, ...]
) -> tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]:
    """The ``[options.NAME]`` tables, checked against each method's declared options."""
    if not isinstance(table, dict):
        raise check.error(where, "options", check.described(table),
                          "a table of [options.SOLVER] tables")  # fmt: skip
    out = []
    for solver, opts in table.items():
        key = f"options.{solver}"
        if solver not in names:
            raise check.error(where, key, "a table", f"a table for one of the sweep's solvers "
                              f"({', '.join(names)})")  # fmt: skip
        if not isinstance(opts, dict):
            raise check.error(where, key, check.described(opts), "a table of options")
        declared = solvers.registry.get(solver).options
        pairs = []
        for name, value in opts.items():
            if name in solvers.registry.COMMON:
                why = (f"{name!r} is set by the sweep's own key" if name in _SWEEP_SET else
                       f"{name!r} is one of minimize's own keywords, which a sweep does not "
                       "set")  # fmt: skip
                raise check.error(where, f"{key}.{name}", "a method option",
                                  f"one of the method's options; {why}")  # fmt: skip
            if declared is not None and name not in declared:
                raise check.error(where, f"{key}.{name}", "an unknown option",
                                  f"one of {solver!r}'s options: "
                                  f"{', '.join(sorted(declared)) or 'none'}")  # fmt: skip
            if isinstance(value, dict):
                raise check.error(where, f"{key}.{name}", "a table", "a TOML value")
            pairs.append((name, _frozen(value)))
        _check_values(where, solver, pairs)
        out.append((solver, tuple(pairs)))
    return tuple(out)


def _check_values(where: str, solver: str, pairs: list[tuple[str, Any]]) -> None:
    """The option values, checked now by the method's own check
    (``MethodSpec.check_options``, the one its runs and ``solve --option`` meet), not at
    run time as error rows.  Each option alone first (the message names its key), then
    the table (bounds naming another option: c2 in (c1, 1)).  A method that declares no
    check (a plugin's may not) has its values checked by its runs (its keys were checked
    above)."""
    check_values = solvers.registry.get(solver).check_options
    if check_values is None:
        return

    def call(options: dict[str, Any], key: str) -> None:
        try:
            check_values(options)
        except SolverError as e:
            raise ProblemError(f"{where}: key {key!r}: {e}") from None
        except (TypeError, ValueError) as e:  # a plugin's float(value)
            raise ProblemError(f"{where}: key {key!r}: method {solver!r} refused the value: "
                               f"{type(e).__name__}: {e}") from None  # fmt: skip

    for name, value in pairs:
        call({name: value}, f"options.{solver}.{name}")
    if len(pairs) > 1:
        call(dict(pairs), f"options.{solver}")


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and validate a sweep file.

    Raises:
        ProblemError: unreadable file, invalid TOML, or a bad key (named in the message).
    """
    path = Path(path)
    return parse_sweep(check.read_toml(path, "sweep"), str(path), base=path.parent)


def start_point(obj, seed: int, perturbation: float) -> np.ndarray:
    """x0 of a seed: the problem's own for 0, else x0 + N(0, σ²) clipped into the bounds."""
    x0 = np.array(obj.x0, dtype=float)
    if seed == 0:
        return x0
    x = x0 + np.random.default_rng(seed).normal(0.0, perturbation, size=x0.shape)
    lo = np.full(x.shape, -np.inf) if obj.lower is None else np.asarray(obj.lower, dtype=float)
    hi = np.full(x.shape, np.inf) if obj.upper is None else np.asarray(obj.upper, dtype=float)
    return np.clip(x, lo, hi)


def one_line(text: str) -> str:
    """``text`` on one line (so that every CSV row is exactly one line of the file)."""
    return "; ".join(s.strip() for s in str(text).splitlines() if s.strip())
