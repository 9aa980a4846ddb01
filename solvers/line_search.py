"""Line searches: Armijo backtracking along the projection arc, and a strong-Wolfe search.

:func:`armijo_step` is the Armijo search with its round-off retry
(:meth:`lienewton.solvers.tracker.Tracker.roundoff_step`) and the evaluation at the
accepted point, the one step every method takes (steepest descent, Newton, and BFGS off
the face of the box).

Both searches treat a trial value of ``+inf`` (an infeasible point) as "too far" and shorten the
step. A trial value of NaN or ``-inf`` ends the search with ``Status.NON_FINITE``: it signals
a broken objective, and a run that meets one must not go on to report convergence.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from lienewton.solvers.bounds import Box
from lienewton.solvers.options_check import Count, Real
from lienewton.solvers.result import Status

# The searches' options as the methods expose them (lienewton.solvers.options_check):
# Armijo's c1 in (0, 1); a backtracking factor in (0, 1) (at or below 0.1 the quadratic
# step's safeguard [0.1α, shrink·α] leaves only shrink·α: every reduction is by exactly
# ``shrink``); at least one reduction. Wolfe's 0 < c1 < c2 < 1 (N&W eq. 3.7): the methods
# with both searches add WOLFE_RULES.
ARMIJO_RULES = {"c1": Real(0, 1), "shrink": Real(0, 1), "max_backtracks": Count(1)}
WOLFE_RULES = {"c1": Real(0, "c2"), "c2": Real("c1", 1), "max_wolfe_evals": Count(1)}


@dataclasses.dataclass(frozen=True)
class LineSearch:
    """Outcome of a line search.

    Attributes:
        status: None on success, else ``LINE_SEARCH_FAILED`` or ``NON_FINITE``.
        alpha: Accepted step length (0.0 on failure).
        x: Accepted point, shape (N,) (the start point on failure).
        f: f(x).
        g: Gradient at x if the search evaluated it (Wolfe search), else None.
        curvature: True if the strong-Wolfe curvature condition holds at x.
        roundoff: on failure, True when the first (full) trial step changed f by no more
            than rounding error: the search could not *measure* a decrease, which near a
            minimiser is expected rather than a sign of a bad direction.
    """

    status: Status | None
    alpha: float
    x: np.ndarray
    f: float
    g: np.ndarray | None = None
    curvature: bool = False
    roundoff: bool = False


_EPS = float(np.finfo(float).eps)


def _broken(f: float) -> bool:
    return math.isnan(f) or f == -math.inf


def armijo_arc(
    fun: Callable[[np.ndarray], float],
    x: np.ndarray,
    f0: float,
    g: np.ndarray,
    d: np.ndarray,
    box: Box,
    active: np.ndarray,
    *,
    alpha0: float = 1.0,
    c1: float = 1e-4,
    shrink: float = 0.5,
    max_backtracks: int = 60,
) -> LineSearch:
    """Armijo backtracking along the projection arc x(α) = P(x + α d) (Bertsekas 1982).

    Tries α = alpha0 first and accepts the first α with f(x(α)) < f(x) and

        f(x(α)) ≤ f(x) + c1 [α Σ_{i∉A} g_i d_i + Σ_{i∈A} g_i (x_i(α) − x_i)],

    Bertsekas' (1982) step-size rule with σ = c1: the free variables are
    credited with the linear model of the unprojected step, the ε-active ones with the
    projected step they actually make. Without bounds this is the ordinary Armijo rule. The
    strict f(x(α)) < f(x) keeps a step whose decrease is lost in rounding from counting as
    progress. Once a trial lands within rounding noise of f(x) (``ROUNDOFF``·max(1, |f|))
    while the linear model also predicts less than that, shorter steps cannot do better:
    the search stops and reports ``roundoff``, so that the caller may judge the step by
    the gradient instead (:meth:`lienewton.solvers.tracker.Tracker.roundoff_step`).

    After a rejected trial, the next α minimises the quadratic through f(x), the slope and
    f(x(α)) (Nocedal & Wright, section 3.5), safeguarded to [0.1α, ``shrink``·α]; an
    infeasible trial (+inf) just shrinks α by ``shrink``. The safeguard keeps the usual
    convergence theory of backtracking.

    Args:
        fun: Objective value, f(x).
        x: Current feasible point, shape (N,).
        f0: f(x).
        g: Gradient at x, shape (N,).
        d: Search direction, shape (N,); descent on the free variables.
        box: Bounds.
        active: ε-active set, shape (N,) bool.
        alpha0: First trial step (1.0 = the full Newton step).
        c1: Sufficient-decrease constant.
        shrink: Largest backtracking factor, in (0, 1) (at or below 0.1 every reduction
            is by exactly ``shrink``).
        max_backtracks: Give up after this many reductions.
    """
    free = ~active
    slope = float(g[free] @ d[free])
    alpha = alpha0
    first_f = None
    noise = ROUNDOFF * max(1.0, abs(f0))
    for _ in range(max_backtracks + 1):
        xt = box.project(x + alpha * d)
        if np.linalg.norm(xt - x) <= 4 * _EPS * max(1.0, float(np.linalg.norm(x))):
            break  # the step has underflowed: no representable decrease along d
        ft = float(fun(xt))
        if first_f is None:
            first_f = ft
        if _broken(ft):
            return LineSearch(Status.NON_FINITE, alpha, xt, ft)
        predicted = alpha * slope + float(g[active] @ (xt[active] - x[active]))
        if ft < f0 and ft <= f0 + c1 * predicted:
            return LineSearch(None, alpha, xt, ft)
        if abs(ft - f0) <= noise and abs(predicted) <= noise:
            break  # even the linear model predicts a decrease below rounding: stop
        if math.isfinite(ft) and predicted < 0:
            # minimiser of q(a) = f0 + (predicted/α) a + c a², q(α) = ft
            curv = ft - f0 - predicted
            a_new = -predicted * alpha / (2 * curv) if curv > 0 else shrink * alpha
            alpha = min(max(a_new, 0.1 * alpha), shrink * alpha)
        else:
            alpha *= shrink
    roundoff = first_f is not None and abs(first_f - f0) <= noise
    return LineSearch(Status.LINE_SEARCH_FAILED, 0.0, x, f0, roundoff=roundoff)


# f values closer than this (relative) are rounding noise: J of the two-link, a sum over 60
# quadrature nodes, scatters by up to 1.4e-15 relative under 1e-13 perturbations of x.
ROUNDOFF = 32 * np.finfo(float).eps


def _interpolate(
    a_lo: float, f_lo: float, d_lo: float, a_hi: float, f_hi: float, d_hi: float
) -> float:
    """Minimiser of the cubic through (a_lo, f_lo, d_lo), (a_hi, f_hi, d_hi) (N&W eq. 3.59),
    safeguarded to the middle 80% of the interval; bisection if that fails."""
    lo, hi = min(a_lo, a_hi), max(a_lo, a_hi)
    margin = 0.1 * (hi - lo)
    mid = 0.5 * (a_lo + a_hi)
    if not all(map(math.isfinite, (f_lo, d_lo, f_hi, d_hi))):
        return mid  # an infeasible end (+inf) carries no slope: bisect
    d1 = d_lo + d_hi - 3.0 * (f_lo - f_hi) / (a_lo - a_hi)
    disc = d1 * d1 - d_lo * d_hi
    if disc < 0:
        return mid
    d2 = math.copysign(math.sqrt(disc), a_hi - a_lo)
    denom = d_hi - d_lo + 2.0 * d2
    if denom == 0:
        return mid
    a = a_hi - (a_hi - a_lo) * (d_hi + d2 - d1) / denom
    if not (lo + margin <= a <= hi - margin):
        return mid
    return a


def strong_wolfe(
    fg: Callable[[np.ndarray], tuple[float, np.ndarray]],
    x: np.ndarray,
    f0: float,
    g0: np.ndarray,
    d: np.ndarray,
    *,
    alpha0: float = 1.0,
    alpha_max: float = math.inf,
    c1: float = 1e-4,
    c2: float = 0.9,
    max_evals: int = 40,
) -> LineSearch:
    """Strong-Wolfe line search along x + α d (Nocedal & Wright, Alg. 3.5 with zoom 3.6).

    Finds α with f(x + αd) ≤ f0 + c1 α g0ᵀd and |g(x + αd)ᵀd| ≤ c2 |g0ᵀd|. The bracketing
    phase doubles α up to ``alpha_max`` (the distance to the nearest bound). If it reaches
    ``alpha_max`` with sufficient decrease but no curvature, that step is accepted with
    ``curvature=False``. If the evaluation budget runs out after a sufficient decrease was
    seen, the best such point is returned with ``curvature=False``; otherwise the search
    fails with ``LINE_SEARCH_FAILED``.

    Args:
        fg: Returns (f, g) at a point; g is ignored where f is +inf.
        x: Start point, shape (N,).
        f0: f(x).
        g0: Gradient at x, shape (N,).
        d: Descent direction, shape (N,).
        alpha0: First trial step.
        alpha_max: Upper limit on α.
        c1: Sufficient-decrease constant.
        c2: Curvature constant (N&W recommend 0.9 for quasi-Newton methods).
        max_evals: Maximum number of (f, g) evaluations.
    """
    dphi0 = float(g0 @ d)
    evals = 0
    best = LineSearch(Status.LINE_SEARCH_FAILED, 0.0, x, f0)

    def probe(a: float) -> tuple[float, np.ndarray | None, float, LineSearch | None]:
        nonlocal evals, best
        evals += 1
        xa = x + a * d
        fa, ga = fg(xa)
        fa = float(fa)
        if _broken(fa) or (math.isfinite(fa) and not np.isfinite(ga).all()):
            return fa, None, math.nan, LineSearch(Status.NON_FINITE, a, xa, fa)
        if not math.isfinite(fa):
            return fa, None, math.nan, None
        if fa <= f0 + c1 * a * dphi0 and fa < best.f:
            best = LineSearch(None, a, xa, fa, ga)
        return fa, ga, float(ga @ d), None

    def zoom(a_lo, f_lo, d_lo, a_hi, f_hi, d_hi) -> LineSearch:
        while evals < max_evals:
            a = _interpolate(a_lo, f_lo, d_lo, a_hi, f_hi, d_hi)
            if a == a_lo or a == a_hi:
                break  # interval collapsed to rounding
            fa, ga, da, stop = probe(a)
            if stop:
                return stop
            if fa > f0 + c1 * a * dphi0 or fa >= f_lo:
                a_hi, f_hi, d_hi = a, fa, da
            else:
                if abs(da) <= -c2 * dphi0:
                    return LineSearch(None, a, x + a * d, fa, ga, curvature=True)
                if da * (a_hi - a_lo) >= 0:
                    a_hi, f_hi, d_hi = a_lo, f_lo, d_lo
                a_lo, f_lo, d_lo = a, fa, da
        return best

    a_prev, f_prev, d_prev = 0.0, f0, dphi0
    a = min(alpha0, alpha_max)
    while evals < max_evals and a > 0:
        fa, ga, da, stop = probe(a)
        if stop:
            return stop
        if fa > f0 + c1 * a * dphi0 or (a_prev > 0 and fa >= f_prev):
            return zoom(a_prev, f_prev, d_prev, a, fa, da)
        if abs(da) <= -c2 * dphi0:
            return LineSearch(None, a, x + a * d, fa, ga, curvature=True)
        if da >= 0:
            return zoom(a, fa, da, a_prev, f_prev, d_prev)
        if a >= alpha_max:
            return best  # sufficient decrease at the boundary; curvature not reachable
        a_prev, f_prev, d_prev = a, fa, da
        a = min(2.0 * a, alpha_max)
    return best


class Stepper(Protocol):
    """What :func:`armijo_step` needs of a :class:`~lienewton.solvers.tracker.Tracker`."""

    box: Box

    def fun(self, x: np.ndarray) -> float: ...

    def roundoff_step(
        self, evaluate: Callable, x_trial: np.ndarray, f: float
    ) -> tuple[Any, ...] | None: ...


@dataclasses.dataclass(frozen=True)
class Step:
    """Outcome of :func:`armijo_step`.

    Attributes:
        status: None if a step was taken, else the line search's failure status.
        x: The new point, shape (N,) (the old one on failure).
        values: ``evaluate(x)`` at the new point (f, g, ...), None on failure.
        alpha: The accepted step length (``alpha0`` for a round-off step, 0.0 on failure).
        roundoff: True if the step was accepted by the round-off rule, not by Armijo.
    """

    status: Status | None
    x: np.ndarray
    values: tuple[Any, ...] | None
    alpha: float
    roundoff: bool = False


def armijo_step(
    tracker: Stepper,
    evaluate: Callable[[np.ndarray], tuple[Any, ...]],
    x: np.ndarray,
    f: float,
    g: np.ndarray,
    d: np.ndarray,
    active: np.ndarray,
    *,
    alpha0: float = 1.0,
    c1: float = 1e-4,
    shrink: float = 0.5,
    max_backtracks: int = 60,
) -> Step:
    """:func:`armijo_arc` from x along d, with the round-off retry, then ``evaluate`` there.

    When the search fails because even its first trial P(x + alpha0·d) changed f by no
    more than rounding (``LineSearch.roundoff``), that trial is taken if the tracker's
    :meth:`~lienewton.solvers.tracker.Tracker.roundoff_step` accepts it (f did not rise
    above the noise and the projected gradient shrank); otherwise the failure stands.

    Args:
        tracker: The run's tracker (its ``fun``, ``box`` and ``roundoff_step``).
        evaluate: ``tracker.grad`` or ``tracker.hess``: what the method needs at the new
            point, returning (f, g, ...).
        x, f, g: Current point, shape (N,), f(x) and the gradient, shape (N,).
        d: Search direction, shape (N,).
        active: ε-active set, shape (N,) bool.
        alpha0, c1, shrink, max_backtracks: As for :func:`armijo_arc`.
    """
    ls = armijo_arc(
        tracker.fun,
        x,
        f,
        g,
        d,
        tracker.box,
        active,
        alpha0=alpha0,
        c1=c1,
        shrink=shrink,
        max_backtracks=max_backtracks,
    )
    if ls.status is Status.LINE_SEARCH_FAILED and ls.roundoff:
        trial = tracker.box.project(x + alpha0 * d)
        out = tracker.roundoff_step(evaluate, trial, f)
        if out is not None:
            return Step(None, trial, out, alpha0, roundoff=True)
    if ls.status is not None:
        return Step(ls.status, x, None, 0.0)
    return Step(None, ls.x, evaluate(ls.x), ls.alpha)
