"""The finite-difference foil for BFGS: :func:`lienewton.solvers.bfgs.bfgs`'s algorithm, with the
gradient approximated by central differences of ``fun``
(:mod:`lienewton.solvers.finite_difference`).
"""

from __future__ import annotations

from typing import TextIO

import numpy as np

from lienewton.solvers.bfgs import run_bfgs
from lienewton.solvers.fd_newton import run_fd
from lienewton.solvers.finite_difference import FiniteDifferenceObjective
from lienewton.solvers.objective import Objective
from lienewton.solvers.result import Result
from lienewton.solvers.tracker import Callback


def fd_bfgs(
    problem: Objective,
    x0: np.ndarray | None = None,
    *,
    tol: float = 1e-2,
    max_iter: int | None = None,
    criterion: str = "absolute",
    max_time: float | None = None,
    callback: Callback | None = None,
    output: TextIO | None = None,
    **bfgs_options,
) -> Result:
    """BFGS with central-difference gradients (1 + 2N calls of ``fun`` each, in ``nfev``;
    ``ngev`` counts the FD gradients formed, one per Wolfe trial point).

    Args:
        problem: The objective; only ``fun`` (and bounds) are used.
        x0, tol, max_iter, criterion, max_time, callback, output: As for
            :func:`lienewton.solvers.bfgs.bfgs` (max_iter None: 200·N).
        **bfgs_options: ``eps_active``, ``c1``, ``c2``, ``shrink``, ``max_backtracks``,
            ``max_wolfe_evals``, ``initial_step`` of :func:`lienewton.solvers.bfgs.bfgs`.
    """
    return run_fd(
        FiniteDifferenceObjective(problem, "dense", derivatives="fun"),
        x0,
        lambda tracker: run_bfgs(tracker, **bfgs_options),
        method="fd_bfgs",
        tol=tol,
        max_iter=200 * int(problem.n) if max_iter is None else max_iter,
        criterion=criterion,
        max_time=max_time,
        callback=callback,
        output=output,
    )
