"""BFGS quasi-Newton method (dense inverse-Hessian update) with box bounds.

Nocedal & Wright, Alg. 6.1: the inverse-Hessian approximation M is updated by

    M ← (I − ρ s yᵀ) M (I − ρ y sᵀ) + ρ s sᵀ,  ρ = 1 / sᵀy          (N&W eq. 6.17)

in O(N²). Issue 13 measured why this took 349 iterations on the rower (scipy's BFGS: 139)
and 67 on the two-link (scipy: 31), and changed two things:

* M starts as the identity and is *not* rescaled by sᵀy / yᵀy before the first update
  (N&W eq. 6.20). The first step is along −g, which the stiff directions dominate, so
  sᵀy / yᵀy ≈ 1/λ_max of the Hessian, and M = (sᵀy / yᵀy) I made the steps in the other
  N − 2 directions up to λ_max/λ_min times too short (condition number 289 on the two-link,
  3e5 on the rower). The strong-Wolfe test with c2 = 0.9 accepts such short steps (it asks
  only for a 10 % drop in slope), so the update corrected them slowly. An M that
  overestimates steps is corrected fast instead: the line search shortens the step and the
  update shrinks M along it. From I: 31 and 119 iterations, and never more than with the
  scaling for J multiplied by 1e-4 … 1e2. No update had been skipped and 333 of the rower's
  349 steps were unit steps: neither skipping nor the step length was the cause.
* The Wolfe search's first trial is N&W eq. 3.60 capped at 1 (see :func:`run_bfgs`), which
  saves the zoom steps that unit trials from the still partly identity M would need.

The update is skipped when sᵀy ≤ ε‖s‖‖y‖ (counted in ``Result.nskip``), which keeps M
positive definite; a direction that is nevertheless not a descent direction resets M to I.

Line search and bounds:
* If every ε-active variable (Bertsekas' set A, :mod:`lienewton.solvers.bounds`) sits exactly on its
  bound (in particular if none is active), the projection arc is the ray x + α d_face,
  d_face = d with the active components zeroed, up to the first free variable's bound; the
  step then comes from a strong-Wolfe search (N&W Alg. 3.5/3.6, c1 = 1e-4, c2 = 0.9) on it,
  α capped at that bound, so that sᵀy > 0 is guaranteed whenever the curvature condition is
  met. Should it fail, Armijo backtracking is tried before giving up.
* Otherwise (an active variable not yet on its bound) the step comes from Armijo
  backtracking along the projection arc P(x + α d) (Bertsekas 1982). There is no
  curvature guarantee then and no Powell damping: such steps are rare (10 of 39 on the
  closed chain, 15 of 103 on rower_ranges) and skipped updates rarer (at most 1 per run).

The direction: d_i = −M_ii g_i on A and, on the free set F, d_F = −S g_F where
S = M_FF − M_FA M_AA⁻¹ M_AF is the Schur complement of M_AA in M. S is the inverse of the
free block B_FF of the Hessian approximation B = M⁻¹, so it obeys the secant condition
S y_F = s_F for steps that leave the active variables in place, and it is positive definite
whenever M is. (The plain block M_FF would also give descent, but is not a quasi-Newton
matrix for the free subproblem.) Costs one Cholesky of M_AA.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from lienewton.solvers.bounds import EPS_ACTIVE_RULES
from lienewton.solvers.line_search import ARMIJO_RULES, WOLFE_RULES, armijo_step, strong_wolfe
from lienewton.solvers.method import make_method
from lienewton.solvers.options_check import Choice
from lienewton.solvers.result import Result, Status
from lienewton.solvers.tracker import Tracker

_EPS = float(np.finfo(float).eps)
INITIAL_STEPS = ("interpolate", "unit")


def bfgs_update(M: np.ndarray, s: np.ndarray, y: np.ndarray) -> np.ndarray:
    """N&W eq. 6.17 expanded to rank-two outer products, O(N²). Requires sᵀy > 0.

    Args:
        M: Inverse-Hessian approximation, shape (N, N).
        s: Step x_{k+1} − x_k, shape (N,).
        y: Gradient change g_{k+1} − g_k, shape (N,).
    """
    rho = 1.0 / float(s @ y)
    My = M @ y
    return (
        M
        - rho * (np.outer(My, s) + np.outer(s, My))
        + (rho + rho * rho * float(y @ My)) * np.outer(s, s)
    )


def bfgs_direction(M: np.ndarray, g: np.ndarray, active: np.ndarray) -> np.ndarray | None:
    """Two-metric direction from the inverse approximation M (module docstring).

    Returns:
        d, shape (N,), or None if M_AA could not be factorised.
    """
    if not active.any():
        return -(M @ g)
    free = ~active
    d = np.empty_like(g)
    d[active] = -np.diag(M)[active] * g[active]
    if free.any():
        gf = g[free]
        M_af = M[np.ix_(active, free)]
        try:
            factor = scipy.linalg.cho_factor(M[np.ix_(active, active)], check_finite=False)
        except np.linalg.LinAlgError:
            return None
        d[free] = -(M[np.ix_(free, free)] @ gf - M_af.T @ scipy.linalg.cho_solve(factor, M_af @ gf))
    return d


def _is_descent(d: np.ndarray | None, g: np.ndarray, active: np.ndarray) -> bool:
    if d is None or not np.isfinite(d).all():
        return False
    free = ~active
    return not free.any() or float(g[free] @ d[free]) < 0


def run_bfgs(
    tracker: Tracker,
    *,
    eps_active: float = 1e-3,
    c1: float = 1e-4,
    c2: float = 0.9,
    shrink: float = 0.5,
    max_backtracks: int = 60,
    max_wolfe_evals: int = 40,
    initial_step: str = "interpolate",
) -> Result:
    """The BFGS iteration on a prepared :class:`Tracker`.

    Its keyword arguments are the method's options (:data:`SPEC`), checked against
    :data:`RULES` by the method's function before the run.
    """
    box = tracker.box
    n = int(tracker.problem.n)
    x = tracker.x0
    f, g = tracker.grad(x)
    M = np.eye(n)
    updated = False  # M has taken an update since the start or the latest reset
    f_prev: float | None = None  # f at the previous iterate
    interpolate = initial_step == "interpolate"
    step = 0.0

    def line_search(x, f, g, d, active, alpha0, alpha_wolfe):
        """(status, x_new, f_new, g_new): strong Wolfe (first trial ``alpha_wolfe``) along
        the face of the box the ε-active variables sit on, if they all sit exactly on their
        bounds; else (or if Wolfe fails) Armijo along the projection arc (from ``alpha0``).
        """
        on_face = box.at_bounds(x)
        if not active.any() or bool(np.all((on_face[0] | on_face[1])[active])):
            # The active variables are on their bounds and d pushes them outwards, so the
            # projection arc P(x + αd) is the ray x + α d_face until a free variable meets
            # its bound: a line search with a curvature guarantee is possible there.
            d_face = np.where(active, 0.0, d)
            alpha_max = box.step_to_boundary(x, d_face)
            if alpha_max >= alpha_wolfe:
                ls = strong_wolfe(
                    lambda z: tracker.grad(box.project(z)),  # project away rounding at a cap
                    x,
                    f,
                    g,
                    d_face,
                    alpha0=alpha_wolfe,
                    alpha_max=alpha_max,
                    c1=c1,
                    c2=c2,
                    max_evals=max_wolfe_evals,
                )
                if ls.status is None:
                    return None, box.project(ls.x), ls.f, ls.g
                if ls.status is not Status.LINE_SEARCH_FAILED:
                    return ls.status, x, f, g
        taken = armijo_step(
            tracker,
            tracker.grad,
            x,
            f,
            g,
            d,
            active,
            alpha0=alpha0,
            c1=c1,
            shrink=shrink,
            max_backtracks=max_backtracks,
        )
        if taken.status is not None:
            return taken.status, x, f, g
        return None, taken.x, *taken.values

    while True:
        status = tracker.record(x, f, g, step)
        if status is not None:
            return tracker.finish(x, f, g, status)
        active = box.active(x, g, min(eps_active, tracker.history[-1].grad_norm))
        d = bfgs_direction(M, g, active)
        if not _is_descent(d, g, active):
            M, updated = np.eye(n), False
            d = bfgs_direction(M, g, active)
        # Until M carries curvature information its steps have no natural length: keep the
        # first trial step at most 1 long.
        alpha0 = 1.0 if updated else min(1.0, 1.0 / max(float(np.linalg.norm(d)), _EPS))
        # The Wolfe search can extrapolate, so its first trial may be short: N&W eq. 3.60
        # (the step that repeats the last decrease, α0 = 2(f_k − f_{k−1}) / gᵀd) capped by
        # min(1, 1.01 α0) as N&W advise for quasi-Newton methods. It saves the zoom steps of
        # unit trials that overshoot while M is still the identity in most directions
        # (rower: 423 → 148 gradient calls).
        alpha_wolfe = alpha0
        slope = float(g[~active] @ d[~active])
        if interpolate and updated and f_prev is not None and f < f_prev and slope < 0:
            alpha_wolfe = min(1.0, 1.01 * 2.0 * (f - f_prev) / slope)
        status, x_new, f_new, g_new = line_search(x, f, g, d, active, alpha0, alpha_wolfe)
        if status is not None:
            return tracker.finish(x, f, g, status)
        s, y = x_new - x, g_new - g
        sy = float(s @ y)
        if sy > _EPS * float(np.linalg.norm(s) * np.linalg.norm(y)):
            M, updated = bfgs_update(M, s, y), True
        else:
            tracker.nskip += 1
        step = float(np.linalg.norm(s))
        f_prev = f
        x, f, g = x_new, f_new, g_new


# The options' valid values (lienewton.solvers.options_check), shared by fd_bfgs: both
# searches' constants, 0 < c1 < c2 < 1 for the Wolfe search.
RULES = {
    **EPS_ACTIVE_RULES,
    **ARMIJO_RULES,
    **WOLFE_RULES,
    "initial_step": Choice(INITIAL_STEPS),
}

SPEC = make_method(
    "bfgs",
    run_bfgs,
    rules=RULES,
    max_iter=None,
    supports={"bounds", "constraints", "gradient"},
    needs={"fun", "grad"},
    module=__name__,
    doc="""Minimise with BFGS (module docstring). Uses ``grad`` only, never ``hess``.

Default ``max_iter`` None: 200·N (scipy's default for its quasi-Newton methods: BFGS needs
about N iterations per phase of progress).

Options:
    eps_active: ε0 of Bertsekas' ε-active set (1e-3).
    c1: Sufficient-decrease constant, both line searches (1e-4).
    c2: Strong-Wolfe curvature constant (0.9).
    shrink: Backtracking factor of the Armijo search (0.5).
    max_backtracks: Step reductions before the Armijo search fails (60).
    max_wolfe_evals: Gradient evaluations allowed per Wolfe search (40).
    initial_step: First trial of the Wolfe search once M has been updated:
        "interpolate" (N&W eq. 3.60, capped at 1) or "unit" (α = 1). Measured
        (iterations, gradient calls): two-link (32, 42) against (31, 100), rower
        (133, 148) against (119, 423); on the closed chain "interpolate" ends in the
        lower of its two minima (J = 80.12, 39 iterations), "unit" in Newton's
        (J = 92.43, 21 iterations).
""",
)
bfgs = SPEC.fn
