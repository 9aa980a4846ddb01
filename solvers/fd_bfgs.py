"""The finite-difference foil for BFGS: :func:`lienewton.solvers.bfgs.bfgs`'s algorithm, with the
gradient approximated by central differences of ``fun``
(:mod:`lienewton.solvers.finite_difference`), built by
:func:`lienewton.solvers.method.make_method` from :func:`lienewton.solvers.bfgs.run_bfgs`.
"""

from __future__ import annotations

from lienewton.solvers.bfgs import RULES, run_bfgs
from lienewton.solvers.fd_newton import function_differences
from lienewton.solvers.method import make_method

SPEC = make_method(
    "fd_bfgs",
    run_bfgs,
    rules=RULES,
    max_iter=None,
    supports={"bounds", "fun_only"},
    needs={"fun"},
    module=__name__,
    prepare=function_differences,
    doc="""BFGS with central-difference gradients (1 + 2N calls of ``fun`` each, in ``nfev``;
``ngev`` counts the FD gradients formed, one per Wolfe trial point). Only ``fun`` (and
the bounds) are used. Default ``max_iter`` None: 200·N.

Options:
    eps_active, c1, c2, shrink, max_backtracks, max_wolfe_evals, initial_step: As for
        :func:`lienewton.solvers.bfgs.bfgs`.
""",
)
fd_bfgs = SPEC.fn
