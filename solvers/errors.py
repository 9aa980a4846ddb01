"""Exceptions raised by the solvers on purpose.

:class:`SolverError` derives from :class:`ValueError`, so callers that already catch bad
arguments as ``ValueError`` keep working; it is raised for bad input (unknown method name,
wrong array shapes, inconsistent bounds, unknown options). :class:`DerivativeCheckError` is
raised by ``minimize(..., check_derivatives=True)`` when an objective's analytic derivatives
disagree with central finite differences.

The solvers package is kept free of imports from the rest of the project, so these do not
derive from ``lienewton.models.errors.LieNewtonError``; and this module imports nothing of
the package (every solver module imports it), so it cannot be part of an import cycle.
"""

from __future__ import annotations

from typing import Any


class SolverError(ValueError):
    """A solver was called with invalid arguments (method name, shapes, bounds, options)."""


class DerivativeCheckError(Exception):
    """Analytic derivatives disagree with central finite differences at x0.

    Attributes:
        check: The measured relative errors (:class:`lienewton.solvers.check.DerivativeCheck`).
    """

    def __init__(self, message: str, check: Any) -> None:
        super().__init__(message)
        self.check = check
