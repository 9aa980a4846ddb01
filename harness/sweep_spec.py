"""Sweep files: the grid of runs (problems × solvers × splines × quadrature × seeds).

A sweep file is TOML.  Every key, with its default (all but ``problems`` and
``solvers`` are optional):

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
    perturbation = 0.1            # σ of the start perturbation, rad (hinges) or m (slides)
    tol = 1e-2                    # projected-gradient tolerance (absolute criterion)
    max_iter = 50                 # iteration limit; default: each solver's own
    max_time = 60.0               # wall-clock budget per run, s
    output = "results.csv"        # CSV path, relative to the working directory;
                                  # default reports/sweeps/<name>/results.csv

The grid axes (``problems`` ... ``seeds``) are non-empty lists without repeats; the
runs are their Cartesian product, in that order.  Unknown keys, wrong types and
unknown solvers or problems are :class:`~models.errors.ProblemError` naming the file
and the key.  Problems are loaded when the sweep file is read (so a typo fails before
any run), but built per run: a problem that fails to build (a closed chain, bounds
that exclude the start, a spline with too few control points for its degree) is a
failed run, not a failed sweep.  A problem with an ``[initial_guess]`` has a fixed
number of free control points, so sweeping its ``control_points`` gives error rows.

Start points: seed 0 is the problem's own x0 (its ``[initial_guess]`` or the even
spacing between start and end).  Seed k > 0 is
``clip(x0 + numpy.random.default_rng(k).normal(0.0, perturbation, n), lower, upper)``,
so every solver of a grid point starts from the same perturbed point.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

import solvers
from models import problem as problems
from models.errors import LieNewtonError, ProblemError

DEFAULT_MAX_TIME = 60.0  # s per run
DEFAULT_PERTURBATION = 0.1  # rad (hinges) or m (slides)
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
    "tol",
    "max_iter",
    "max_time",
    "output",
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
    tol: float = 1e-2
    max_iter: int | None = None
    max_time: float = DEFAULT_MAX_TIME
    output: str | None = None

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
            axes = (
                self.control_points or (p.control_points,),
                self.degree or (p.degree,),
                self.points_per_span or (p.points_per_span,),
                self.seeds,
            )
            for m, k, q, seed in itertools.product(*axes):
                out.append(
                    RunSpec(
                        run_id(p.name, solver, m, k, q, seed),
                        p,
                        solver,
                        m,
                        k,
                        q,
                        seed,
                        self.perturbation,
                        self.tol,
                        self.max_iter,
                        self.max_time,
                    )
                )
        return out


def run_id(
    problem: str, solver: str, control_points: int, degree: int, points_per_span: int, seed: int
) -> str:
    """The stable key of a grid point, e.g. ``two_link|newton|m9|k3|q10|s0``."""
    return f"{problem}|{solver}|m{control_points}|k{degree}|q{points_per_span}|s{seed}"


def _what(v: Any) -> str:
    return f"{v!r} ({type(v).__name__})"


def _int_list(where: str, key: str, v: Any, minimum: int) -> tuple[int, ...]:
    expected = f"a non-empty list of distinct integers >= {minimum}"
    if not isinstance(v, list):
        raise ProblemError(f"{where}: key {key!r}: got {_what(v)}, expected {expected}")
    if not v:
        raise ProblemError(f"{where}: key {key!r}: empty list (no runs), expected {expected}")
    for i, x in enumerate(v):
        if not isinstance(x, int) or isinstance(x, bool) or x < minimum:
            raise ProblemError(
                f"{where}: key '{key}[{i}]': got {_what(x)}, expected an integer >= {minimum}"
            )
    if len(set(v)) != len(v):
        raise ProblemError(f"{where}: key {key!r}: values repeat in {v}, expected {expected}")
    return tuple(v)


def _str_list(where: str, key: str, v: Any) -> tuple[str, ...]:
    expected = "a non-empty list of distinct strings"
    if not isinstance(v, list):
        raise ProblemError(f"{where}: key {key!r}: got {_what(v)}, expected {expected}")
    if not v:
        raise ProblemError(f"{where}: key {key!r}: empty list (no runs), expected {expected}")
    for i, x in enumerate(v):
        if not isinstance(x, str) or not x:
            raise ProblemError(
                f"{where}: key '{key}[{i}]': got {_what(x)}, expected a non-empty string"
            )
    if len(set(v)) != len(v):
        raise ProblemError(f"{where}: key {key!r}: values repeat in {v}, expected {expected}")
    return tuple(v)


def _positive(where: str, key: str, v: Any, *, zero: bool = False) -> float:
    ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    if not ok or not (v >= 0 if zero else v > 0):
        what = "a finite number >= 0" if zero else "a finite number > 0"
        raise ProblemError(f"{where}: key {key!r}: got {_what(v)}, expected {what}")
    return float(v)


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
    extra = sorted(set(data) - _KEYS)
    if extra:
        raise ProblemError(f"{where}: unknown key {extra[0]!r}; expected one of {sorted(_KEYS)}")
    for key in ("problems", "solvers"):
        if key not in data:
            raise ProblemError(f"{where}: missing key {key!r}")
    name = data.get("name", Path(where).stem)
    if (
        not isinstance(name, str)
        or not re.fullmatch(r"[A-Za-z0-9_.-]+", name)
        or name in {".", ".."}
    ):
        raise ProblemError(
            f"{where}: key 'name': got {_what(name)}, expected a name of letters, "
            "digits, '_', '-' or '.' (it names the output folder)"
        )
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ProblemError(
            f"{where}: key 'description': got {_what(description)}, expected a string"
        )
    entries = _str_list(where, "problems", data["problems"])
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
    names = _str_list(where, "solvers", data["solvers"])
    for i, s in enumerate(names):
        if s not in solvers.METHODS:
            raise ProblemError(
                f"{where}: key 'solvers[{i}]': unknown solver {s!r}; expected one "
                f"of {', '.join(solvers.METHODS)}"
            )
    axes = {}
    for key in ("control_points", "degree", "points_per_span"):
        axes[key] = _int_list(where, key, data[key], 1) if key in data else None
    seeds = _int_list(where, "seeds", data["seeds"], 0) if "seeds" in data else (0,)
    max_iter = data.get("max_iter")
    if max_iter is not None and (
        not isinstance(max_iter, int) or isinstance(max_iter, bool) or max_iter < 0
    ):
        raise ProblemError(
            f"{where}: key 'max_iter': got {_what(max_iter)}, expected an integer >= 0"
        )
    output = data.get("output")
    if output is not None and (not isinstance(output, str) or not output.endswith(".csv")):
        raise ProblemError(
            f"{where}: key 'output': got {_what(output)}, expected a path ending in .csv"
        )
    return Sweep(
        name=name,
        source=where,
        problems=loaded,
        solvers=names,
        control_points=axes["control_points"],
        degree=axes["degree"],
        points_per_span=axes["points_per_span"],
        seeds=seeds,
        perturbation=_positive(
            where, "perturbation", data.get("perturbation", DEFAULT_PERTURBATION), zero=True
        ),
        tol=_positive(where, "tol", data.get("tol", 1e-2)),
        max_iter=max_iter,
        max_time=_positive(where, "max_time", data.get("max_time", DEFAULT_MAX_TIME)),
        output=output,
    )


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and validate a sweep file.

    Raises:
        ProblemError: unreadable file, invalid TOML, or a bad key (named in the message).
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ProblemError(f"{path}: not valid TOML: {e}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ProblemError(f"{path}: cannot read the sweep file: {e}") from None
    return parse_sweep(data, str(path), base=path.parent)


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
