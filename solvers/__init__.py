"""Newton-type optimisers for J(P) (Lee et al. 2005, section V), problem-agnostic.

Entry point :func:`minimize` with the method registry :data:`METHODS`: ``steepest_descent``,
``newton``, ``bfgs`` and the finite-difference foils ``fd_newton`` (Hessian from
differences of the analytic gradient), ``fd_newton_f`` and ``fd_bfgs`` (function values
only). A problem
implements :class:`Objective`; Hessians may be :class:`BandedHessian`. Every method honours
box bounds (Bertsekas' projected Newton) and stops on the projected-gradient 2-norm.

No name exported here is also a module's name, so ``import lienewton.solvers.newton``
gives the module: the package exports :func:`minimize` (its module is
:mod:`lienewton.solvers.driver`), the types and helpers below, and no method function;
call a method by name through :func:`minimize`, or import it from its module
(``from lienewton.solvers.newton import newton``).
"""

from lienewton.solvers.banded import BandedCholesky, BandedHessian
from lienewton.solvers.check import DerivativeCheck, check_derivatives
from lienewton.solvers.driver import METHODS, default_max_iter, method_options, minimize
from lienewton.solvers.errors import DerivativeCheckError, SolverError
from lienewton.solvers.finite_difference import (
    FiniteDifferenceObjective,
    fd_gradient,
    fd_hessian,
    fd_hessian_f,
)
from lienewton.solvers.newton import modified_cholesky
from lienewton.solvers.objective import Hessian, Objective
from lienewton.solvers.result import IterationRecord, Result, Status
from lienewton.solvers.tracker import Tracker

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
    "check_derivatives",
    "default_max_iter",
    "fd_gradient",
    "fd_hessian",
    "fd_hessian_f",
    "method_options",
    "minimize",
    "modified_cholesky",
]
