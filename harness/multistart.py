"""Multi-start: one method run from K starting points, the distinct minima it finds, the best.

The minimum-effort problem is not convex: a redundant arm has several locally optimal
motions (Newton on the Panda of ``models/robots/panda_urdf.toml`` converges to J = 470.8 from
the problem's own guess, to 209.3 from others, and to 209.5 and 471.4 from others still).
:func:`multistart` runs one solver from K starting points (:func:`start_points`), groups
the converged runs into distinct minima (:func:`group_minima`) and keeps the best;
:class:`MultiStart` is what it found.

**The starting points** (start k of K; each one projected into the control-point bounds):

* k = 0, ``x0``: the problem's own guess (its ``[initial_guess]``, else the free control
  points of each joint spaced evenly between start and end: the straight line in joint
  space).
* k = 1, ``minimum-jerk``: the free control points that fit, by least squares at
  :data:`FIT_SAMPLES_PER_CONTROL_POINT` × m evenly spaced times, the minimum-jerk profile
  q(t) = q0 + (q_f − q0)(10τ³ − 15τ⁴ + 6τ⁵), τ = t / t_f, with the fixed control points
  kept (:func:`minimum_jerk_guess`): the same path as ``x0``, timed differently.  A joint
  whose end a target decides (left out of ``[end]``: a free end, its last two control points
  one parameter) holds its start pose in both, as in the objective's own guess.
* k ≥ 2, ``x0 + bump`` (k even) or ``minimum-jerk + bump`` (k odd): that guess plus a
  random via-point displacement, a_j sin(π ξ_i / t_f) on free control point i of joint j
  (ξ_i its Greville abscissa, the time it mostly shapes; a free end's parameter is its last
  point, ξ = t_f, where the bump vanishes), with a_j ~ N(0, σ_j²) drawn by
  ``numpy.random.default_rng([seed, k])``.  A smooth bump, not white noise per control
  point: it moves the whole motion through another posture (elbow up instead of down,
  a wrist turned the other way), which is what leads to another minimum; noise of the
  same size would mostly be smoothed away by the first Newton step.  σ_j
  (:func:`perturbation_scale`) is :data:`HINGE_SCALE` rad for a hinge and
  :data:`SLIDE_SCALE` m for a slide, at most :data:`RANGE_FRACTION` of the joint's
  bound width where it has finite bounds.

Start k depends only on (seed, k), never on K: the first four of ``--starts 8`` are
``--starts 4``, and the same seed gives the same starts bit for bit.

**Distinct minima.**  Only runs that converged (``Result.success``) are minima: a run
stopped by its budget or its iteration limit is listed, never counted.  For a constrained
problem ``success`` already means feasible (the solvers' augmented-Lagrangian loop reports
``CONVERGED`` only with the violation and the complementarity within ``ctol``), so the
multi-start counts only feasible, converged runs as minima without a test of its own.
Two converged runs reach the *same* minimum when both

* their J agree to :data:`RTOL` relative, |J_a − J_b| ≤ RTOL · max(|J_a|, |J_b|, 1), and
* their plans agree to :data:`ANGLE`: max_i |x_a,i − x_b,i| ≤ ANGLE over the free control
  points (rad on hinges; the same number read as metres on slides).  The spline is a
  convex combination of its control points, so plans closer than this in the control
  points are closer than this at every time;

otherwise they are *distinct*.  :func:`group_minima` sorts the converged runs by J and puts
each into the first minimum (lowest J first) whose best run is the same as it, else opens
a new one, so a minimum is always compared through its best run (no chains of near
neighbours).  Measured on the Panda (12 starts, Newton and BFGS at the paper's
‖g‖ < 1e-2): runs that reach one minimum agree in J to 6e-7 relative and in the control
points to 0.035 rad; distinct minima differ in J by 8e-4 (209.285 against 209.452, plans
2.1 rad apart: told apart by the angle) to 125 %, and the two minima near 471 (470.783,
471.417: 1.3e-3 apart, a wrist turned through 4.3 rad) are distinct.  RTOL = 1e-3 and
ANGLE = 0.1 rad (5.7°) sit between the two.  (With the Panda's velocity limits hard and the
relative 1e-6 tolerance: scatter 8e-8 in J and 3e-4 rad within a minimum; two BFGS minima
5.3e-5 apart in J but 1.57 rad apart in the plan, told apart by the angle alone.)

**The result.**  The returned :attr:`MultiStart.result` is the converged run with the
lowest J; if no run converged, the run with the lowest ``best_fun``, whose status then
says it did not converge (never a non-converged run called converged).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from lienewton import solvers
from lienewton.models.arrays import real_array
from lienewton.models.errors import ProblemError
from lienewton.solvers.result import Result

if TYPE_CHECKING:
    from lienewton.dynamics.build import BuiltProblem
    from lienewton.dynamics.objective import TrajectoryObjective

RTOL = 1e-3  # relative J tolerance of one minimum (module docstring)
ANGLE = 0.1  # rad (m on slides): control-point tolerance of one minimum
HINGE_SCALE = 0.5  # rad, σ of a hinge's bump amplitude
SLIDE_SCALE = 0.05  # m, σ of a slide's bump amplitude
RANGE_FRACTION = 0.25  # σ_j at most this fraction of joint j's finite bound width
FIT_SAMPLES_PER_CONTROL_POINT = 10  # least-squares samples of the minimum-jerk fit, per m
MAX_STARTS = 1000  # a typo guard (each start is a full solve)

X0, MINIMUM_JERK = "x0", "minimum-jerk"


@dataclass(frozen=True)
class Start:
    """One starting point.

    Attributes:
        index: k, 0-based.
        label: ``x0``, ``minimum-jerk``, ``x0 + bump`` or ``minimum-jerk + bump``.
        x: (N,) free control points, in the bounds (rad or m).
    """

    index: int
    label: str
    x: np.ndarray


@dataclass(frozen=True)
class StartRun:
    """One start and the solver's run from it.

    Attributes:
        start: the starting point.
        result: the run's result.
        minimum: index into :attr:`MultiStart.minima` of the minimum the run reached; None
            for a run that did not converge.
    """

    start: Start
    result: Result
    minimum: int | None


@dataclass(frozen=True)
class Minimum:
    """One distinct minimum.

    Attributes:
        fun: J of its best run.
        runs: the start indices that reached it, best (lowest J) first.
    """

    fun: float
    runs: tuple[int, ...]


@dataclass(frozen=True)
class MultiStart:
    """What :func:`multistart` found (module docstring).

    Attributes:
        method: the solver's name.
        seed: the perturbations' seed.
        rtol, angle: the distinctness tolerances used.
        runs: one per start, in start order.
        minima: the distinct minima, lowest J first (empty if no run converged).
        kept: the start index whose result is :attr:`result`; None if no run has a finite J.
    """

    method: str
    seed: int
    rtol: float
    angle: float
    runs: tuple[StartRun, ...]
    minima: tuple[Minimum, ...]
    kept: int | None

    @property
    def result(self) -> Result:
        """The kept run's result (the first run's if no run has a finite J)."""
        return self.runs[0 if self.kept is None else self.kept].result

    @property
    def converged(self) -> bool:
        """True when at least one run converged (then :attr:`result` is converged)."""
        return bool(self.minima)

    @property
    def disagree(self) -> bool:
        """True when the starts found more than one distinct minimum."""
        return len(self.minima) > 1

    @property
    def spread(self) -> tuple[float, float]:
        """(lowest, highest) J over the distinct minima; (nan, nan) without any."""
        if not self.minima:
            return math.nan, math.nan
        return self.minima[0].fun, self.minima[-1].fun

    @property
    def minima_text(self) -> str:
        """``"1 distinct minimum"``, ``"N distinct minima"`` or ``"no minimum (no start
        converged)"``."""
        n = len(self.minima)
        if n == 0:
            return "no minimum (no start converged)"
        return f"{n} distinct minim{'um' if n == 1 else 'a'}"

    @property
    def wall_time(self) -> float:
        """Seconds of all the runs together."""
        return float(sum(r.result.wall_time for r in self.runs))

    def warning(self) -> str | None:
        """The local-minimum warning line, or None when the starts agree."""
        if not self.disagree:
            return None
        lo, hi = self.spread
        return (
            f"local minima: {len(self.runs)} starts of {self.method} found "
            f"{len(self.minima)} distinct minima, J from {lo:.6g} to {hi:.6g} "
            f"(spread {100 * (hi - lo) / max(abs(lo), 1e-300):.3g} % of the lowest); "
            "kept the lowest"
        )

    def lines(self) -> list[str]:
        """Plain-text lines: one per start, then the minima and the kept run."""
        out = [
            f"starts: {len(self.runs)} of {self.method} in {self.wall_time:.3f} s (seed "
            f"{self.seed}; same minimum: J within {self.rtol:g} relative and control points "
            f"within {self.angle:g} rad)"
        ]
        for r in self.runs:
            res = r.result
            where = "-" if r.minimum is None else f"minimum {r.minimum + 1}"
            out.append(
                f"  start {r.start.index} ({r.start.label}): J = {res.fun:.10g}, "
                f"{res.nit} iterations, {res.status.name.lower()}, {where}"
            )
        for i, m in enumerate(self.minima):
            ks = sorted(m.runs)  # start order; m.runs is best first
            its = ", ".join(str(self.runs[k].result.nit) for k in ks)
            best = f"; best: start {m.runs[0]}" if len(ks) > 1 else ""
            out.append(
                f"  minimum {i + 1}: J = {m.fun:.10g}, reached from start(s) "
                f"{', '.join(map(str, ks))} (iterations {its}{best})"
            )
        if self.kept is None:
            out.append("  kept: none (no run has a finite J)")
        else:
            state = "converged" if self.converged else "NOT converged: no start converged"
            out.append(f"  kept: start {self.kept} ({state})")
        return out

    def to_json(self) -> dict[str, Any]:
        """The ``starts`` block of ``solve --json`` (keys in
        :func:`lienewton.harness.output.solve_record`)."""
        lo, hi = self.spread
        return {
            "count": len(self.runs),
            "seed": self.seed,
            "method": self.method,
            "rtol": self.rtol,
            "angle_rad": self.angle,
            "kept": self.kept,
            "distinct_minima": len(self.minima),
            "disagree": self.disagree,
            "spread": {"lowest": lo, "highest": hi},
            "wall_time_s": self.wall_time,
            "runs": [
                {
                    "start": r.start.index,
                    "label": r.start.label,
                    "status": r.result.status.name.lower(),
                    "converged": bool(r.result.success),
                    "iterations": r.result.nit,
                    "cost": r.result.fun,
                    "best_cost": r.result.best_fun,
                    "wall_time_s": r.result.wall_time,
                    "minimum": r.minimum,
                }
                for r in self.runs
            ],
            "minima": [{"cost": m.fun, "starts": list(m.runs)} for m in self.minima],
        }


# --------------------------------------------------------------------------- starts


def check_count(count: int, where: str = "starts") -> int:
    """``count`` if it is an integer in [1, MAX_STARTS], else ProblemError naming ``where``."""
    if (
        isinstance(count, bool)
        or not isinstance(count, int | np.integer)
        or not (1 <= count <= MAX_STARTS)
    ):
        raise ProblemError(f"{where}: got {count!r}, expected an integer from 1 to {MAX_STARTS}")
    return int(count)


def check_seed(seed: int, where: str = "seed") -> int:
    """``seed`` if it is an integer >= 0 (numpy's seeds), else ProblemError naming ``where``."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ProblemError(f"{where}: got {seed!r}, expected an integer >= 0")
    return int(seed)


def _project(obj: TrajectoryObjective, x: np.ndarray) -> np.ndarray:
    return np.clip(x, obj.lower, obj.upper)


def minimum_jerk_guess(obj: TrajectoryObjective) -> np.ndarray:
    """(N,) free control points fitting the minimum-jerk profile (module docstring), in the
    bounds; the fixed control points are the objective's own."""
    spline = obj.spline
    m, k0, k1 = spline.n_ctrl, obj.n_fixed_start, spline.n_ctrl - obj.n_fixed_end
    t = np.linspace(0.0, spline.t_f, FIT_SAMPLES_PER_CONTROL_POINT * m + 1)
    tau = t / spline.t_f
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    target = obj.q0 + s[:, None] * (obj.qf - obj.q0)  # (T, d)
    B = spline.basis(t, 0)  # (T, m)
    fixed = np.r_[0:k0, k1:m]
    rhs = target - B[:, fixed] @ obj.template[fixed]
    free, *_ = np.linalg.lstsq(B[:, k0:k1], rhs, rcond=None)
    C = obj.template.copy()
    C[k0:k1] = free
    F = obj.free_end
    if F.size:  # a free end's last two points are one more unknown, p_{m−1} = p_m
        A = np.column_stack([B[:, k0 : m - 2], B[:, m - 2] + B[:, m - 1]])
        sol, *_ = np.linalg.lstsq(A, target[:, F] - B[:, :k0] @ obj.template[:k0, F],
                                  rcond=None)  # fmt: skip
        C[k0 : m - 2, F], C[m - 2 :, F] = sol[:-1], sol[-1]
    return _project(obj, obj.parameters(C))


def perturbation_scale(built: BuiltProblem) -> np.ndarray:
    """(d,) σ_j of the bumps, rad (hinges) or m (slides) (module docstring)."""
    obj, model = built.objective, built.model
    sigma = np.array(
        [
            HINGE_SCALE if model.joint_types[model.joint_index(n)] == "hinge" else SLIDE_SCALE
            for n in obj.joint_names
        ]
    )
    width = (obj.upper - obj.lower)[: obj.d]  # the bounds repeat per free control point
    finite = np.isfinite(width)
    sigma[finite] = np.minimum(sigma[finite], RANGE_FRACTION * width[finite])
    return sigma


def _bump(obj: TrajectoryObjective) -> np.ndarray:
    """(m,) sin(π ξ_i / t_f) at every control point's Greville abscissa ξ_i."""
    spline = obj.spline
    k, knots = spline.degree, spline.knots
    xi = np.array([knots[i + 1 : i + k + 1].mean() for i in range(spline.n_ctrl)])
    return np.sin(np.pi * xi / spline.t_f)


def _displacement(obj: TrajectoryObjective, bump: np.ndarray, a: np.ndarray) -> np.ndarray:
    """(N,) the free parameters' share of the bump a_j sin(π ξ_i / t_f) on control point i
    of joint j: ``obj.parameters`` of it on the free control points (a free end's is the
    last point's, ξ = t_f, where the bump vanishes: the target decides the end)."""
    D = np.where(obj.fixed_mask(), 0.0, np.outer(bump, a))
    return obj.parameters(D)


def check_scale(scale: Any, d: int) -> np.ndarray:
    """``scale`` as a float (d,) array; ProblemError unless it is d finite real numbers
    > 0 (a zero σ_j would make the bumped starts duplicates of the two bases)."""
    a = real_array(scale, "multistart: scale", f"({d},) finite numbers > 0", ProblemError)
    if a.shape != (d,):
        raise ProblemError(f"multistart: scale has shape {a.shape}, expected ({d},)")
    if not np.all(np.isfinite(a) & (a > 0)):
        raise ProblemError(f"multistart: scale: got {a.tolist()}, expected ({d},) finite "
                           "numbers > 0")  # fmt: skip
    return a


def _real(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool | np.bool_)


def start_points(
    built: BuiltProblem, count: int, seed: int = 0, *, scale: np.ndarray | None = None
) -> tuple[Start, ...]:
    """The first ``count`` starting points of the module docstring.

    Args:
        built: the built problem (its objective and, for the scales, its model).
        count: K >= 1.
        seed: the perturbations' seed (>= 0).
        scale: (d,) σ_j, rad or m; None for :func:`perturbation_scale`.
    Returns:
        K :class:`Start` s; start k depends only on (seed, k).
    """
    count, seed = check_count(count), check_seed(seed)
    obj = built.objective
    sigma = perturbation_scale(built) if scale is None else check_scale(scale, obj.d)
    bases = [(X0, _project(obj, np.asarray(obj.x0, dtype=float)))]
    if count > 1:
        bases.append((MINIMUM_JERK, minimum_jerk_guess(obj)))
    out = [Start(i, label, x) for i, (label, x) in enumerate(bases)]
    if count > 2:
        bump = _bump(obj)
    for k in range(2, count):
        label, base = bases[k % 2]
        a = np.random.default_rng([seed, k]).normal(0.0, 1.0, obj.d) * sigma
        out.append(Start(k, f"{label} + bump", _project(obj, base + _displacement(obj, bump, a))))
    return tuple(out)


# --------------------------------------------------------------------------- minima


def same_minimum(
    fun_a: float, x_a: np.ndarray, fun_b: float, x_b: np.ndarray, rtol: float, angle: float
) -> bool:
    """True when two converged runs reach the same minimum (module docstring)."""
    if abs(fun_a - fun_b) > rtol * max(abs(fun_a), abs(fun_b), 1.0):
        return False
    return bool(np.max(np.abs(np.asarray(x_a) - np.asarray(x_b)), initial=0.0) <= angle)


def group_minima(
    results: Sequence[Result], rtol: float = RTOL, angle: float = ANGLE
) -> tuple[tuple[Minimum, ...], tuple[int | None, ...]]:
    """The distinct minima of ``results`` and each result's minimum (None: not converged).

    Returns:
        (minima lowest J first, per result the index of its minimum or None).
    """
    order = sorted(
        (i for i, r in enumerate(results) if r.success and math.isfinite(r.fun)),
        key=lambda i: (results[i].fun, i),
    )
    groups: list[list[int]] = []
    for i in order:
        r = results[i]
        for g in groups:
            b = results[g[0]]
            if same_minimum(b.fun, b.x, r.fun, r.x, rtol, angle):
                g.append(i)
                break
        else:
            groups.append([i])
    which: list[int | None] = [None] * len(results)
    for n, g in enumerate(groups):
        for i in g:
            which[i] = n
    minima = tuple(Minimum(float(results[g[0]].fun), tuple(g)) for g in groups)
    return minima, tuple(which)


def kept_index(results: Sequence[Result]) -> int | None:
    """The converged result with the lowest J, else the one with the lowest best J."""
    done = [i for i, r in enumerate(results) if r.success and math.isfinite(r.fun)]
    if done:
        return min(done, key=lambda i: (results[i].fun, i))
    finite = [i for i, r in enumerate(results) if math.isfinite(r.best_fun)]
    return min(finite, key=lambda i: (results[i].best_fun, i)) if finite else None


def multistart(
    built: BuiltProblem,
    method: str = "newton",
    count: int = 4,
    seed: int = 0,
    *,
    rtol: float = RTOL,
    angle: float = ANGLE,
    scale: np.ndarray | None = None,
    max_time: float | None = None,
    progress: Callable[[StartRun], None] | None = None,
    **minimize_kwargs: Any,
) -> MultiStart:
    """Run ``method`` from each of :func:`start_points` and group what it found.

    Args:
        built: the built problem.
        method: a :data:`lienewton.solvers.METHODS` name.
        count: K starts (1 runs the problem's own guess only).
        seed: the perturbations' seed.
        rtol, angle: distinctness tolerances (:func:`same_minimum`).
        scale: (d,) bump σ_j; None for :func:`perturbation_scale`.
        max_time: wall-clock budget per start, s (None: none).
        progress: called with each :class:`StartRun` as it finishes (its ``minimum`` is
            None until all runs are grouped).
        **minimize_kwargs: passed to :func:`lienewton.solvers.minimize` (``tol``,
            ``max_iter``, ``criterion``, ...).
    """
    from lienewton.dynamics.build import BuiltProblem

    if not isinstance(built, BuiltProblem):
        raise TypeError(f"multistart: built: got {type(built).__name__}, expected a "
                        "BuiltProblem (what lienewton.build returns)")  # fmt: skip
    for name, v in (("rtol", rtol), ("angle", angle)):
        if not (_real(v) and math.isfinite(v) and v >= 0):
            raise ProblemError(f"multistart: {name}: got {v!r}, expected a finite number >= 0")
    if "x0" in minimize_kwargs:
        raise ProblemError("multistart: x0: not accepted; the starts are start_points' (the "
                           "problem's guess, minimum jerk and bumps of them: see 'scale')")
    if progress is not None and not callable(progress):
        raise ProblemError(f"multistart: progress: got {progress!r}, expected a callable or "
                           "None")  # fmt: skip
    starts = start_points(built, count, seed, scale=scale)
    results = []
    for s in starts:
        r = solvers.minimize(
            built.objective, method=method, x0=s.x, max_time=max_time, **minimize_kwargs
        )
        results.append(r)
        if progress is not None:
            progress(StartRun(s, r, None))
    minima, which = group_minima(results, rtol, angle)
    runs = tuple(StartRun(s, r, w) for s, r, w in zip(starts, results, which, strict=True))
    return MultiStart(method, check_seed(seed), rtol, angle, runs, minima, kept_index(results))
