"""The top-level API: from a problem to a verdict in four calls (``lienewton.<name>``).

    import lienewton
    built = lienewton.build("two_link")            # a bundled name, a TOML path or a Problem
    result = lienewton.minimize(built, method="newton")
    check = lienewton.validate(built, result)      # MuJoCo replay, PASS/FAIL
    print(result.status, result.fun, check.verdict)

A problem without a TOML file: ``lienewton.Problem.create(model, start=..., end=..., t_f=...,
control_points=...)`` (:meth:`lienewton.models.problem.Problem.create`), the file's keys as
keyword arguments in the file's units (degrees for hinges, metres for slides), ``model`` a
path, ``"package:DIST/PATH"``, a ``mujoco.MjSpec`` or a ``mujoco.MjModel``; the TOML
loader runs the same checks.  :func:`build` takes the Problem it returns.

Each function is the layer's own, under one name: :func:`load_problem` is
:func:`lienewton.models.problem.load_problem`; :func:`build` is
:func:`lienewton.dynamics.build.build`, which also takes a name or path; :func:`minimize` is
:func:`lienewton.solvers.minimize`, which also takes a :class:`BuiltProblem`; :func:`validate`
is :func:`lienewton.harness.validation.validate.validate`, which also takes a solver
:class:`~lienewton.solvers.Result` for the plan.  ``lienewton/__init__.py`` loads this module
on first use of one of these names, so ``import lienewton`` (and ``lienewton --version``)
imports neither numpy nor MuJoCo.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from lienewton.dynamics.build import BuiltProblem
from lienewton.dynamics.build import build as _build
from lienewton.harness.validation.validate import Validation
from lienewton.harness.validation.validate import validate as _validate
from lienewton.models.problem import Problem, check_name_or_path, load_problem
from lienewton.solvers import Result
from lienewton.solvers import minimize as _minimize
from lienewton.solvers.driver import DEFAULT_TOL
from lienewton.solvers.objective import Objective

__all__ = ["BuiltProblem", "Problem", "build", "load_problem", "minimize", "validate"]


def build(problem: Problem | str | os.PathLike, threads: int | None = None) -> BuiltProblem:
    """Load the model and assemble the objective (:func:`lienewton.dynamics.build.build`).

    Args:
        problem: a :class:`Problem` (from :func:`load_problem` or ``Problem.create``), or a
            bundled problem's name or a TOML file's path (read by :func:`load_problem`).
        threads: compiled-kernel threads; None: the default (one, or ``LIENEWTON_THREADS``).
    Raises:
        ProblemError / ModelError: naming the file and key at fault.
        TypeError: ``problem`` of another kind; a :class:`BuiltProblem` is refused too (it
            is built already: pass it to :func:`minimize` / :func:`validate` as it is, rather
            than have ``threads`` silently ignored).
    """
    if isinstance(problem, BuiltProblem):
        raise TypeError("build: problem: got BuiltProblem, expected a Problem, a bundled "
                        "problem's name or a TOML file's path (it is built already: use it "
                        "as it is)")  # fmt: skip
    if not isinstance(problem, Problem):
        check_name_or_path(problem, "build: problem", "a Problem, ")
        problem = load_problem(problem)
    return _build(problem, threads)


def minimize(
    problem: BuiltProblem | Objective,
    method: Any = "newton",
    x0: np.ndarray | None = None,
    tol: float = DEFAULT_TOL,
    max_iter: int | None = None,
    callback: Any = None,
    **options: Any,
) -> Result:
    """Minimise J (:func:`lienewton.solvers.minimize`, which documents the arguments; the
    same signature, positional ones included).

    Args:
        problem: what :func:`build` returned, or any
            :class:`~lienewton.solvers.objective.Objective`.
        method: a registered method name (``lienewton.solvers.METHODS``) or a callable.
        x0, tol, max_iter, callback: as :func:`lienewton.solvers.minimize`.
        options: ``criterion``, ``max_time``, ``options``, ...
    Raises:
        TypeError: ``problem`` is a Problem, a name or a path (not built yet).
    """
    if isinstance(problem, Problem | str | os.PathLike):
        raise TypeError(f"minimize: problem: got {type(problem).__name__}, expected a "
                        "BuiltProblem (lienewton.build(problem)) or an Objective")  # fmt: skip
    objective = problem.objective if isinstance(problem, BuiltProblem) else problem
    return _minimize(objective, method, x0, tol, max_iter, callback, **options)


def validate(built: BuiltProblem, plan: Result | np.ndarray, **options: Any) -> Validation:
    """Replay the plan in MuJoCo and give the verdict
    (:func:`lienewton.harness.validation.validate.validate`, which documents ``options``:
    ``timestep``, ``torque_hold``, ``window``, ``thresholds``).

    Args:
        built: what :func:`build` returned.
        plan: a solver's :class:`~lienewton.solvers.Result` (its ``x``), or (N,) free
            control points.
    """
    return _validate(built, plan, **options)  # it unwraps (and checks) a Result's x
