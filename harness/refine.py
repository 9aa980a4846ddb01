"""Refinement toward the continuous optimum: re-solve with the knot spans halved.

A problem's J is the minimum over one spline space (its ``control_points``); the motion a
user wants is the minimum over all motions.  :func:`refine` solves the problem, then
repeatedly inserts a knot at the midpoint of every span (:meth:`ClampedBSpline.halve_spans`,
exact: the curve is unchanged), rebuilds the problem with the finer spline and re-solves
from the inserted control points, until J changes by at most ``rtol`` relative::

    S spans, m = S + k control points  ->  2S spans, m' = 2S + k.

Because the finer space contains the coarser motion and the warm start *is* that motion,
each level starts at the previous J (up to the quadrature error, ~1e-8 relative: the finer
level has twice the nodes) and can only go down: the levels stay in one basin, unlike
re-solving each size from the linear guess, which may find a different minimum per size.

Why here (``lienewton.harness``) and not in ``lienewton.solvers`` or
``lienewton.dynamics``: ``lienewton.solvers`` stays generic
(no splines, no problems); the spline algebra lives in ``lienewton.dynamics.bspline``; rebuilding a
problem at another resolution needs ``lienewton.dynamics.build.build``, and running the levels needs
``lienewton.solvers.minimize`` -- the combination of the two is what ``lienewton.harness`` does.

Each level is
``lienewton.dynamics.build.build(problem.replace(control_points=m', initial_guess={}))``
(the guess is replaced by the warm start), so stage, cost, bounds, fixed end control points
and terminal penalty are the problem's own.  That is the same problem only if the halved
knot vector equals the uniform one the builder makes (checked to 1e-15 t_f) and the
inserted control points reproduce the fixed ones (p₁ = p₂ = q0, p_{m−1} = p_m = q_f, and
the third ones with ``fix_acceleration``; checked to 1e-12); a mismatch is an error, never
a silent change of problem.  A free end (a joint that ``[end]`` leaves to a target) is not
fixed: its last two control points stay equal (the curve still ends at rest), and the warm
start is ``obj.parameters`` of the inserted points, its end included.

Discretisation error: with J_k the optimum of level k and Δ_k = J_{k−1} − J_k, an error
J_k − J* ≈ C h_k^p (h halves per level) gives Δ_{k−1}/Δ_k = 2^p.  With three or more levels
the observed ratio r gives the order p = log2 r and the Richardson estimate
J* ≈ J_k − Δ_k/(r − 1), error estimate |Δ_k|/(r − 1); when r <= 1 (not yet in the
asymptotic range, or at the quadrature noise floor) or with only two levels the error
estimate is |Δ_k| with no extrapolation (J* ≈ J_k).  The two-link arm shows p ≈ 4 (cubic
splines).  Below ~1e-8 relative the differences are quadrature noise, so ``rtol`` must be at
least :data:`MIN_RTOL`.

Stopping: converged when |J_k − J_{k−1}| <= rtol |J_k| between two converged levels.  The
refinement also ends, *not* converged, when a level's solve does not converge (that level's
status is reported; :data:`BUDGET_EXHAUSTED` when it was the budget), when the next level
would exceed ``max_control_points`` (default the builder's limit, 1000 per joint) or
``max_levels``, or when the wall-clock budget ``max_time`` (all levels together) is spent.

JSON (``solve --refine RTOL --json``): the ``lienewton.solve/2`` record of the finest level,
with one added key ``"refinement"`` = :meth:`Refinement.to_json` (schema
:data:`REFINE_SCHEMA`); readers of ``lienewton.solve/2`` that ignore unknown keys read the
finest level as an ordinary solve.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lienewton import solvers
from lienewton.dynamics.bspline import control_points_for
from lienewton.dynamics.build import BuiltProblem, build
from lienewton.models import problem as problems
from lienewton.models.errors import ProblemError
from lienewton.solvers import registry
from lienewton.solvers.constraints import is_constrained
from lienewton.solvers.result import Result

REFINE_SCHEMA = "lienewton.refine/1"
MIN_RTOL = 1e-8  # J's quadrature error is below 1e-8 relative (10 nodes per span)
DEFAULT_MAX_LEVELS = 8  # 9 control points -> 771 after 7 halvings
KNOT_TOL = 1e-15  # relative to t_f: halved knots vs the builder's uniform ones
FIXED_TOL = 1e-12  # relative to max(1, |q|): inserted vs the builder's fixed control points

# statuses of a refinement
CONVERGED = "converged"
LEVEL_NOT_CONVERGED = "level_not_converged"
MAX_CONTROL_POINTS = "max_control_points"
MAX_LEVELS = "max_levels"
BUDGET_EXHAUSTED = "budget_exhausted"


@dataclass(frozen=True)
class Level:
    """One level of a refinement.

    Attributes:
        control_points: m per joint, fixed ones included.
        n: free parameters N = (m − fixed) · d.
        spans: knot spans S (m = S + degree; 2S + 2 for a C1 cubic, issue 24).
        iterations: solver iterations at this level.
        fun: J at the end of the level's solve.
        start_fun: J at the warm start (level 0: at its x0); for k > 0 this is the previous
            level's motion on this level's quadrature, equal to its J to ~1e-8 relative.
        grad_norm: projected-gradient norm at the end.
        status: the solve's status, lower case (``converged``, ``max_iter``, ...).
        wall_time: build plus solve, s.
        result: the :class:`~solvers.result.Result` (not in the JSON).
    """

    control_points: int
    n: int
    spans: int
    iterations: int
    fun: float
    start_fun: float
    grad_norm: float
    status: str
    wall_time: float
    result: Result = field(repr=False, compare=False)

    def to_json(self) -> dict[str, Any]:
        return {"control_points": self.control_points, "n": self.n, "spans": self.spans,
                "iterations": self.iterations, "cost": self.fun, "start_cost": self.start_fun,
                "grad_norm": self.grad_norm, "status": self.status,
                "wall_time_s": self.wall_time}  # fmt: skip


@dataclass
class Refinement:
    """The outcome of :func:`refine`.

    Attributes:
        levels: one :class:`Level` per solve, coarsest first.
        built: the finest level's problem (:func:`lienewton.dynamics.build.build`).
        x: (N,) the finest level's free control points.
        fun: J of the finest level.
        result: the finest level's Result.
        status: :data:`CONVERGED`, :data:`LEVEL_NOT_CONVERGED`, :data:`MAX_CONTROL_POINTS`,
            :data:`MAX_LEVELS` or :data:`BUDGET_EXHAUSTED`.
        message: why it ended, one line.
        rtol: the requested relative change.
        estimate: extrapolated continuous J* (module docstring), at most the lowest J of
            any level; None without a converged level.
        error_estimate: estimated |J_finest − J*|; None with fewer than two converged levels.
        order: observed convergence order p (J − J* ∝ h^p), None with fewer than three
            converged levels or when the differences do not shrink.
        wall_time: all levels, s.
    """

    levels: list[Level]
    built: Any
    x: np.ndarray
    fun: float
    result: Result
    status: str
    message: str
    rtol: float
    estimate: float | None = None
    error_estimate: float | None = None
    order: float | None = None
    wall_time: float = 0.0

    @property
    def converged(self) -> bool:
        return self.status == CONVERGED

    def gap(self, level: int = 0) -> float | None:
        """Relative excess (J_level − J*)/J* of a level over the estimate (0: the problem's
        own resolution); None without an estimate."""
        if self.estimate is None or not self.levels or self.estimate == 0:
            return None
        return (self.levels[level].fun - self.estimate) / abs(self.estimate)

    def lines(self) -> list[str]:
        """Text: one line per level, then the estimate and the outcome."""
        out = [f"{'level':>5} {'ctrl pts':>8} {'N':>6} {'iter':>5} {'J':>18} {'ΔJ/J':>10} "
               f"{'time (s)':>9}  status"]  # fmt: skip
        prev = None
        for i, lv in enumerate(self.levels):
            rel = "" if prev is None else f"{(lv.fun - prev) / abs(lv.fun):.2e}"
            out.append(f"{i:>5} {lv.control_points:>8} {lv.n:>6} {lv.iterations:>5} "
                       f"{lv.fun:>18.10g} {rel:>10} {lv.wall_time:>9.3f}  {lv.status}")  # fmt: skip
            prev = lv.fun
        if self.estimate is not None and self.error_estimate is not None:
            how = (f"Richardson, observed order p = {self.order:.2f}" if self.order is not None
                   else "no extrapolation")  # fmt: skip
            out.append(f"estimate J* = {self.estimate:.10g} ± {self.error_estimate:.2g} ({how})")
            g = self.gap(0)
            if g is not None:
                out.append(f"level 0 ({self.levels[0].control_points} control points) is "
                           f"{100 * g:.3g} % above the estimate")  # fmt: skip
        out.append(f"refinement: {self.status} (rtol {self.rtol:g}): {self.message}; "
                   f"{self.wall_time:.2f} s")  # fmt: skip
        return out

    def to_json(self) -> dict[str, Any]:
        """The ``refinement`` key of ``solve --refine --json`` (schema REFINE_SCHEMA)."""
        return {"schema": REFINE_SCHEMA, "status": self.status, "converged": self.converged,
                "message": self.message, "rtol": self.rtol, "estimate": self.estimate,
                "error_estimate": self.error_estimate, "order": self.order,
                "gap_of_first_level": self.gap(0), "wall_time_s": self.wall_time,
                "levels": [lv.to_json() for lv in self.levels]}  # fmt: skip


def extrapolate(funs: list[float]) -> tuple[float | None, float | None, float | None]:
    """(estimate, error estimate, order) from the J of successive halvings (module
    docstring); Nones for an empty list, no error estimate for one level."""
    if not funs:
        return None, None, None
    if len(funs) < 2:
        return funs[-1], None, None
    d1 = funs[-2] - funs[-1]
    if len(funs) >= 3:
        d0 = funs[-3] - funs[-2]
        if d1 != 0 and d0 / d1 > 1:
            r = d0 / d1
            return funs[-1] - d1 / (r - 1), abs(d1) / (r - 1), math.log2(r)
    return funs[-1], abs(d1), None


def halved_objective(built, x: np.ndarray):
    """The problem on the halved spline and the warm start reproducing ``built``'s motion.

    Args:
        built: a built problem (:func:`lienewton.dynamics.build.build`), m control points,
            S spans.
        x: (N,) its objective's free control points.
    Returns:
        (fine built problem with 2S + k control points, (N',) its free control points).
    Raises:
        ProblemError: the halved knots are not the builder's uniform knots, or the inserted
            control points do not reproduce the fixed ones (then the finer problem would
            not be the same problem).
    """
    problem, obj = built.problem, built.objective
    spline, Q = obj.spline.halve_spans(obj.control_points(x))
    fine_built = build(problem.replace(control_points=spline.n_ctrl, initial_guess={}))
    fine = fine_built.objective
    where = f"{problem.source or problem.name}: refinement to {spline.n_ctrl} control points"
    if fine.spline.knots.shape != spline.knots.shape or not np.allclose(
        fine.spline.knots, spline.knots, rtol=0, atol=KNOT_TOL * spline.t_f
    ):
        raise ProblemError(f"{where}: the halved knot vector is not the uniform one of "
                           "key 'spline.control_points'")  # fmt: skip
    m = spline.n_ctrl
    fixed = fine.fixed_mask()  # (m, d); a free end's last two points are one parameter
    scale = max(1.0, float(np.abs(fine.template).max()))
    err = np.abs(Q[fixed] - fine.template[fixed]).max() if fixed.any() else 0.0
    if not err <= FIXED_TOL * scale:
        raise ProblemError(
            f"{where}: the inserted control points miss the fixed end ones by {err:.3g} "
            "(keys 'start', 'end', 'spline.fix_acceleration')"
        )
    # a free end (a joint [end] leaves to a target) keeps p_{m−1} = p_m: the halved curve
    # still ends at rest, so knot insertion keeps the two equal
    F = fine.free_end
    tie = float(np.abs(Q[m - 2, F] - Q[m - 1, F]).max()) if F.size else 0.0
    if not tie <= FIXED_TOL * scale:
        raise ProblemError(f"{where}: the inserted end control points of the free-end joints "
                           f"differ by {tie:.3g}; expected a motion that ends at rest")  # fmt: skip
    return fine_built, fine.parameters(Q)


def _level(obj, x0, result: Result, seconds: float) -> Level:
    return Level(obj.spline.n_ctrl, obj.n, len(obj.spline.spans), result.nit, float(result.fun),
                 float(obj.fun(obj.x0 if x0 is None else x0)), float(result.grad_norm),
                 result.status.name.lower(), seconds, result)  # fmt: skip


# refine's check of a given coarse Result: |fun − J(x)| <= COARSE_RTOL · max(|J(x)|, 1).
# J is deterministic, so a Result of this problem agrees to rounding (a re-evaluation of
# the same x gives the same bits); a Result of another problem misses by far more.
COARSE_RTOL = 1e-9


def check_coarse(obj, coarse: Any) -> None:
    """ProblemError unless ``coarse`` is a :class:`Result` of ``obj``: its x has shape
    (N,), is finite, and its fun equals J(x) to :data:`COARSE_RTOL` relative."""
    if not isinstance(coarse, Result):
        raise ProblemError(f"refine: coarse: got {type(coarse).__name__}, expected a "
                           "lienewton Result of the built problem, or None")  # fmt: skip
    x = coarse.x
    if not (isinstance(x, np.ndarray) and x.shape == (obj.n,) and x.dtype.kind == "f"):
        shape = getattr(x, "shape", type(x).__name__)
        raise ProblemError(f"refine: coarse: its x has shape {shape}, expected ({obj.n},): a "
                           "Result of another problem")  # fmt: skip
    if not np.all(np.isfinite(x)):
        raise ProblemError("refine: coarse: its x is not finite")
    J = float(obj.fun(x))
    fun = float(coarse.fun)
    if not (math.isfinite(fun) and abs(fun - J) <= COARSE_RTOL * max(abs(J), 1.0)):
        raise ProblemError(f"refine: coarse: its fun {fun:.10g} is not J(coarse.x) = {J:.10g} "
                           f"of this problem (relative tolerance {COARSE_RTOL:g}): a Result of "
                           "another problem")  # fmt: skip


def refine(
    problem_or_built,
    x0: np.ndarray | None = None,
    rtol: float = 1e-4,
    method: str = "newton",
    *,
    tol: float = 1e-2,
    max_levels: int = DEFAULT_MAX_LEVELS,
    max_control_points: int = problems.MAX_CONTROL_POINTS,
    max_time: float | None = None,
    coarse: Result | None = None,
    progress=None,
    **minimize_kwargs,
) -> Refinement:
    """Solve a problem, then re-solve with the spans halved until J settles.

    Args:
        problem_or_built: a :class:`lienewton.models.problem.Problem`, a bundled name or TOML
            path, or a :class:`~lienewton.dynamics.build.BuiltProblem`.
        x0: (N,) start of level 0; None for the problem's initial guess.
        rtol: stop when |J_k − J_{k−1}| <= rtol |J_k|; at least :data:`MIN_RTOL`.
        method: a :data:`lienewton.solvers.METHODS` name, used at every level.
        tol: the solver's stopping tolerance at every level (‖projected g‖₂).
        max_levels: most levels, the problem's own included (>= 1).
        max_control_points: most control points per joint of a level.
        max_time: wall-clock budget for all levels, s; None for none.
        coarse: an already computed Result of level 0 at ``problem_or_built`` (a built one),
            e.g. the Newton run of a report; level 0 is then not solved again.
        progress: called with each :class:`Level` as it completes, or None.
        **minimize_kwargs: passed to :func:`lienewton.solvers.minimize` (``max_iter``, ...).
    Returns:
        The :class:`Refinement`.
    Raises:
        ProblemError: an invalid setting (naming it) or a problem that cannot be refined.
    """
    if not (isinstance(rtol, int | float) and math.isfinite(rtol) and MIN_RTOL <= rtol < 1):
        raise ProblemError(f"refine: rtol: got {rtol!r}, expected a number in [{MIN_RTOL:g}, 1) "
                           "(J's quadrature error is ~1e-8 relative)")  # fmt: skip
    if not (isinstance(max_levels, int) and max_levels >= 1):
        raise ProblemError(f"refine: max_levels: got {max_levels!r}, expected an integer >= 1")
    if max_time is not None and not (math.isfinite(max_time) and max_time > 0):
        raise ProblemError(f"refine: max_time: got {max_time!r}, expected a time > 0 s")
    start = time.perf_counter()
    if isinstance(problem_or_built, BuiltProblem):
        built = problem_or_built
    else:
        problem = problem_or_built
        if not isinstance(problem, problems.Problem):
            problems.check_name_or_path(problem, "refine: problem_or_built",
                                        "a BuiltProblem, a Problem, ")  # fmt: skip
            problem = problems.load_problem(problem)
        built = build(problem)
        if coarse is not None:
            raise ProblemError("refine: coarse: a Result needs the built problem it was solved "
                               "on")  # fmt: skip

    own = built.objective.spline.n_ctrl
    if not (isinstance(max_control_points, int) and not isinstance(max_control_points, bool)
            and max_control_points >= own):  # fmt: skip
        raise ProblemError(f"refine: max_control_points: got {max_control_points!r}, expected "
                           f"an integer >= the problem's own {own} control points per joint")
    if coarse is not None:
        check_coarse(built.objective, coarse)

    def remaining() -> float | None:
        return None if max_time is None else max_time - (time.perf_counter() - start)

    spec = registry.get(method)
    # A knot-inserted plan is a solution of the nearby coarser problem: Newton's augmented
    # Lagrangian starts from it by Newton's method on the KKT system (its option warm_start;
    # issue 24: its first subproblem left the acrobot's warm start for another minimum).
    # Other methods (IPOPT's own warm_start means something else) get nothing, and so does
    # a problem without constraints (no multipliers to start from: the run would note the
    # option as unused, one the user never gave).
    warm = ({"warm_start": True}
            if is_constrained(built.objective)
            and spec.options is not None and "warm_start" in spec.options
            and "hess" in spec.needs and "warm_start" not in minimize_kwargs
            and minimize_kwargs.get("accelerate", True) is not False else {})  # fmt: skip

    def solve(o, x, level_kw=None):
        t = time.perf_counter()
        # a budget spent while building a level still evaluates its warm start (a run of
        # 0 iterations that ends budget_exhausted) rather than passing a negative max_time
        rem = remaining()
        r = solvers.minimize(o, method=method, x0=x, tol=tol,
                             max_time=None if rem is None else max(rem, 1e-6),
                             **minimize_kwargs, **(level_kw or {}))  # fmt: skip
        return r, time.perf_counter() - t

    if coarse is None:
        result, seconds = solve(built.objective, x0)
    else:
        result, seconds = coarse, float(coarse.wall_time)
    levels = [_level(built.objective, x0, result, seconds)]
    if progress is not None:
        progress(levels[-1])
    x = result.x
    status, message = None, ""
    while status is None:
        last = levels[-1]
        if not result.success:
            spent = result.status is solvers.Status.BUDGET_EXHAUSTED and max_time is not None
            status = BUDGET_EXHAUSTED if spent else LEVEL_NOT_CONVERGED
            message = (f"level {len(levels) - 1} ({last.control_points} control points) ended "
                       f"{last.status}: {result.message}")  # fmt: skip
            break
        if len(levels) >= 2:
            change = abs(last.fun - levels[-2].fun)
            if change <= rtol * abs(last.fun):
                status = CONVERGED
                message = (f"|ΔJ| = {change:.3g} <= rtol |J| between {levels[-2].control_points}"
                           f" and {last.control_points} control points")  # fmt: skip
                break
        fine_spline = built.objective.spline  # the next level keeps its continuity
        m_next = control_points_for(2 * last.spans, fine_spline.degree, fine_spline.continuity)
        if len(levels) >= max_levels:
            status, message = MAX_LEVELS, f"{max_levels} levels reached before rtol"
        elif m_next > max_control_points:
            status = MAX_CONTROL_POINTS
            message = (f"the next level would have {m_next} > {max_control_points} control "
                       "points per joint")  # fmt: skip
        elif remaining() is not None and remaining() <= 0:
            status, message = BUDGET_EXHAUSTED, f"max_time {max_time:g} s spent before rtol"
        else:
            t = time.perf_counter()
            fine, xw = halved_objective(built, x)
            t_build = time.perf_counter() - t
            r, seconds = solve(fine.objective, xw, warm)
            built, x, result = fine, r.x, r
            levels.append(_level(fine.objective, xw, r, t_build + seconds))
            if progress is not None:
                progress(levels[-1])
    funs = [lv.fun for lv in levels if lv.status == "converged"]
    # a non-converged finest level is not an optimum: extrapolate from the converged ones
    estimate, error, order = extrapolate(funs)
    # every level's J is the cost of a motion, so J* is at most the lowest of them (a
    # non-converged finer level may be lower still than the extrapolation)
    lowest = min((lv.fun for lv in levels if math.isfinite(lv.fun)), default=None)
    if estimate is not None and lowest is not None and lowest < estimate:
        error = max(error or 0.0, funs[-1] - lowest)
        estimate, order = lowest, None
    return Refinement(levels, built, x, float(result.fun), result, status, message, float(rtol),
                      estimate, error, order, time.perf_counter() - start)  # fmt: skip
