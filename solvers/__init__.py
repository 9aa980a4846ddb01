"""Newton-type optimisers for J(P) (Lee et al. 2005, section V), problem-agnostic.

Entry point :func:`minimize` with the method registry :data:`METHODS`: ``steepest_descent``,
``newton``, ``bfgs`` and the finite-difference foils ``fd_newton`` (Hessian from
differences of the analytic gradient), ``fd_newton_f`` and ``fd_bfgs`` (function values
only). A problem
implements :class:`Objective`; Hessians may be :class:`BandedHessian`. Every method honours
box bounds (Bertsekas' projected Newton) and stops on the projected-gradient 2-norm.
"""

from solvers.banded import BandedCholesky, BandedHessian
from solvers.bfgs import bfgs
from solvers.check import DerivativeCheck, check_derivatives
from solvers.errors import DerivativeCheckError, SolverError
from solvers.fd_bfgs import fd_bfgs
from solvers.fd_newton import fd_newton, fd_newton_f
from solvers.finite_difference import (
    FiniteDifferenceObjective,
    fd_gradient,
    fd_hessian,
    fd_hessian_f,
)
from solvers.minimize import METHODS, default_max_iter, method_options, minimize
from solvers.newton import modified_cholesky, newton
from solvers.objective import Hessian, Objective
from solvers.result import IterationRecord, Result, Status
from solvers.steepest_descent import steepest_descent
from solvers.tracker import Tracker

__all__ = [
    "METHODS",
    "BandedCholesky",
    "BandedHessian",
    "DerivativeCheck",
    "DerivativeCheckError",
    "FiniteDifferenceObjective",
    "Hessian",
    "IterationRecord",
    "Objective",
    "Result",
    "SolverError",
    "Status",
    "Tracker",
    "bfgs",
    "check_derivatives",
    "default_max_iter",
    "fd_bfgs",
    "fd_gradient",
    "fd_hessian",
    "fd_hessian_f",
    "fd_newton",
    "fd_newton_f",
    "method_options",
    "minimize",
    "modified_cholesky",
    "newton",
    "steepest_descent",
]
