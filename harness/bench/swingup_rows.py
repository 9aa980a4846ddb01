r"""`lienewton bench`'s ``underactuated`` section (issue 24): swing-ups against Drake's
DirectCollocation + IPOPT at equal accuracy.

Per case (:data:`LADDERS`: the shipped problem files ``models/robots/cartpole.toml`` and
``acrobot.toml``, each as shipped):

1. **Dynamics check, before any timing**: Drake's generalized forces (its continuous
   ``MultibodyPlant`` parsed from the same MJCF, the passive joints included) against
   MuJoCo's ``mj_inverse`` at seeded random states (``peer_measure.check_states``), refused
   beyond ``peer_measure.CHECK_TOL``; and Drake's force per unit input, which gives the map
   from our actuator forces f to its u (Drake's MJCF parser leaves ``gear`` out: u = gear·f;
   ``peer_drake_swingup_script.py``).
2. **The continuous optimum J\***: our refinement by knot insertion
   (:func:`lienewton.harness.refine.refine`, IPOPT on our exact derivatives, tol 1e-9,
   from the first rung of the case's spans ladder to the limit of 1000 control points),
   Richardson-extrapolated, with its error estimate and observed order.
3. **Ladders, one measure for every answer.**  Ours: spans doubling
   (:data:`LADDERS`), each solved from the problem's own straight-line
   guess, by each of :attr:`SwingupSettings.methods` (our ``newton`` and the ``ipopt``
   adapter on our derivatives).  Drake: intervals N doubling, from the same guess (our
   straight-line spline's states at the knots, and its forces clipped into the limits as
   u; Drake's IPOPT has no Hessian: limited-memory quasi-Newton), IPOPT ``tol`` 1e-8.
   Each answer is re-costed as J = ∫ Σ w f² on a fine Gauss–Legendre rule
   (``peer_measure.cost``: ours its spline's forces, Drake's its piecewise-linear input)
   and replayed in MuJoCo *windowed* (:func:`windowed_defect`: RK4 at 2 ms with the
   profile's joint torques as ``qfrc_applied``, restarted every 0.1 s from the method's
   own planned state — Drake's cubic Hermite reconstruction —; the largest end-of-window
   error), since the swing-up ends at an unstable pose.
4. **Equal accuracy**: the first rung whose J is within :data:`ACCURACY` = 1e-4 relative
   of J\*, whose windowed defect is within :data:`WINDOW_TOL` = 1e-3, and which converged.
   **Same minimum**: the two answers' J agree to 2·ACCURACY and their planned q agree to
   :data:`SAME_PLAN` at the window times.  Then each method is timed at its rung (median
   of :attr:`SwingupSettings.repeats` alternating rounds, the solve alone; Drake's inside
   its subprocess), and the ratio ours / Drake is reported with the target ≤ 0.1.

Times are wall-clock on a shared machine: only ratios measured in one run compare.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from lienewton.harness.bench import peer_measure
from lienewton.harness.bench.peers import available, climb, peer_python

SCRIPT = Path(__file__).with_name("peer_drake_swingup_script.py")
ACCURACY = 1e-4  # |J − J*| ≤ ACCURACY |J*|
WINDOW_TOL = 1e-3  # rad or m: the windowed replay's largest end-of-window defect
SAME_PLAN = 0.05  # rad or m: planned q of two answers at the window times
WINDOW = 0.1  # s between restarts of the windowed replay
REPLAY_STEP = 2e-3  # s
TARGET = "<= 0.1"
# per case: (our spans ladder, the first of them also where the refinement for J* starts;
# Drake's N ladder).  The acrobot is badly resolved below 64 spans (J 40.5, 181, 28.34 at
# 16, 32, 64 spans by knot insertion, models/robots/acrobot.toml), so its ladder starts there.
LADDERS = {
    "cartpole": ((16, 32, 64, 128, 256), (25, 50, 100, 200, 400)),
    "acrobot": ((64, 128, 256), (50, 100, 200, 400)),
}


@dataclass(frozen=True)
class SwingupSettings:
    """What the section measures; :data:`FULL` and :data:`QUICK`.

    Attributes:
        cases: (problem name, our spans ladder, Drake's N ladder) each.
        methods: our methods.
        repeats: alternating rounds of the timing at equal accuracy.
    """

    cases: tuple[tuple[str, tuple[int, ...], tuple[int, ...]], ...] = tuple(
        (name, *ladders) for name, ladders in LADDERS.items())
    methods: tuple[str, ...] = ("ipopt", "newton")
    repeats: int = 5
    timeout: float = 1800.0
    ipopt_tol: float = 1e-8
    max_iter: int = 5000


FULL = SwingupSettings()
QUICK = SwingupSettings(cases=(("cartpole", (16, 32, 64), (25, 50, 100)),), methods=("ipopt",),
                        repeats=1, timeout=600.0)  # fmt: skip


@dataclass
class Answer:
    """One solve, measured: J re-costed, its gap to J*, the windowed defect, the plan at
    the window times, iterations, status, solve seconds."""

    method: str
    resolution: int
    J: float
    defect: float
    q_windows: np.ndarray
    iterations: int | None
    status: str
    seconds: float
    rel: float = math.nan

    @property
    def reached(self) -> bool:
        return (self.status == "converged" and self.rel <= ACCURACY
                and self.defect <= WINDOW_TOL)  # fmt: skip


def replay_model(built) -> mujoco.MjModel:
    """The problem's MuJoCo model (its own compile), contacts and constraints off."""
    from lienewton.harness.validation.replay_model import compile_model

    m = compile_model(built)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    return m


def windowed_defect(m, profile: peer_measure.Profile, t_f: float, q_plan, v_plan) -> float:
    """Largest end-of-window max |q_sim − q_plan| of RK4 replays (``peer_measure.replay``,
    the profile as joint torques) restarted at t = k·WINDOW from the plan's (q, v) there.

    Args:
        q_plan, v_plan: (W + 1, n) the plan's state at t = 0, WINDOW, …, t_f.
    """
    starts = np.arange(0.0, t_f - 1e-12, WINDOW)
    worst = 0.0
    for k, t0 in enumerate(starts):
        length = min(WINDOW, t_f - t0)
        steps = max(1, int(round(length / REPLAY_STEP)))
        shifted = peer_measure.Profile(np.array([0.0, length]), "smooth",
                                       fn=lambda t, t0=t0: profile(t + t0))  # fmt: skip
        _, Q, _ = peer_measure.replay(m, shifted, q_plan[k], v_plan[k], length, steps)
        err = float(np.abs(Q[-1] - q_plan[k + 1]).max())
        worst = max(worst, err) if math.isfinite(err) else math.nan
    return worst


def window_times(t_f: float) -> np.ndarray:
    return np.r_[np.arange(0.0, t_f - 1e-12, WINDOW), t_f]


def ours(built, m, method: str, s: SwingupSettings) -> tuple[Answer, object]:
    """Our solve from the problem's own guess, measured."""
    from lienewton import solvers

    obj = built.objective
    t0 = time.perf_counter()
    r = solvers.minimize(obj, method=method, tol=1e-8, max_iter=s.max_iter)
    seconds = time.perf_counter() - t0
    A = built.model.actuator_moments
    spans = obj.spline.spans
    profile = peer_measure.Profile(np.r_[spans[:, 0], spans[-1, 1]], "smooth",
                                   fn=lambda t: obj.torques(r.x, t) @ A)  # fmt: skip
    forces = peer_measure.Profile(profile.breakpoints, "smooth",
                                  fn=lambda t: obj.torques(r.x, t))  # fmt: skip
    J = peer_measure.cost(forces, obj.cost.weights[: A.shape[0]], obj.spline.t_f)
    tw = window_times(obj.spline.t_f)
    q, qd, _ = obj.joint_states(r.x, tw)
    defect = windowed_defect(m, profile, obj.spline.t_f, q, qd)
    status = r.status.name.lower()
    return Answer(f"ours {method}", len(spans), J, defect, q, r.nit, status, seconds), r


def drake_spec(built, N: int, s: SwingupSettings, gear: np.ndarray) -> dict:
    """Drake's solve spec: the same motion, cost, limits and start guess (module docstring)."""
    obj = built.objective
    t_f = obj.spline.t_f
    t = np.linspace(0.0, t_f, 201)
    q, qd, _ = obj.joint_states(obj.x0, t)
    f = obj.torques(obj.x0, t)
    lo, hi = _force_limits(built)
    f0 = np.clip(f, lo, hi)
    w = np.asarray(obj.cost.weights[: gear.size], float)
    finite = np.isfinite(lo).all() and np.isfinite(hi).all()
    return {
        "mode": "solve", "model": str(built.problem.mjcf), "joints": list(built.model.joint_names),
        "t_f": t_f, "N": N, "x0": np.r_[q[0], np.zeros_like(q[0])].tolist(),
        "xf": np.r_[q[-1], np.zeros_like(q[-1])].tolist(),
        "weights": (w / gear**2).tolist(),  # Σ w f² with u = gear · f
        "u_lower": (lo * gear).tolist() if finite else None,
        "u_upper": (hi * gear).tolist() if finite else None,
        "tol": s.ipopt_tol, "max_iter": s.max_iter,
        "initial": {"t": t.tolist(), "q": q.tolist(), "v": qd.tolist(),
                    "u": (f0 * gear).tolist()},
        "sample_times": window_times(t_f).tolist(),
    }  # fmt: skip


def _force_limits(built) -> tuple[np.ndarray, np.ndarray]:
    """The actuator forces' hard limits (gain × ctrlrange of a motor, forcerange), ±inf
    where the problem imposes none (``[limits] actuators = "off"``)."""
    na = len(built.model.actuators)
    lo, hi = np.full(na, -np.inf), np.full(na, np.inf)
    if built.problem.limits_actuators != "hard":
        return lo, hi
    for i, a in enumerate(built.model.actuators):
        fl, fh = (float(v) for v in a.forcerange)
        lo[i], hi[i] = max(lo[i], fl), min(hi[i], fh)
        if not a.has_bias and np.all(np.isfinite(a.ctrlrange)):
            c = sorted(float(a.gain) * np.asarray(a.ctrlrange, dtype=float))
            lo[i], hi[i] = max(lo[i], c[0]), min(hi[i], c[1])
    return lo, hi


def drake(python, built, m, N: int, s: SwingupSettings, gear) -> Answer:
    out = peer_measure.run_peer(python, SCRIPT, drake_spec(built, N, s, gear), s.timeout)
    t = np.asarray(out["t"], float)
    u = np.asarray(out["u"], float)
    A = built.model.actuator_moments
    w = np.asarray(built.objective.cost.weights[: gear.size], float)
    forces = peer_measure.Profile(t, "foh", u / gear)
    torques = peer_measure.Profile(t, "foh", (u / gear) @ A)
    t_f = built.objective.spline.t_f
    J = peer_measure.cost(forces, w, t_f)
    q, v = np.asarray(out["sample_q"], float), np.asarray(out["sample_v"], float)
    defect = windowed_defect(m, torques, t_f, q, v)
    return Answer("drake dircol ipopt", N, J, defect, q, out["iterations"], out["status"],
                  float(out["solve_s"]))  # fmt: skip


def check_drake(python, built, s: SwingupSettings) -> tuple[float, np.ndarray, dict]:
    """(relative error of Drake's generalized forces vs mj_inverse, gear (na,) of our f to
    Drake's u, the answer's versions)."""
    m = replay_model(built)
    model = built.model
    q0 = built.objective.q0
    qf = built.objective.qf
    states = peer_measure.check_states(q0, qf)
    ref = peer_measure.mujoco_inverse(m, states)
    out = peer_measure.run_peer(python, SCRIPT, {"mode": "check", "model": str(built.problem.mjcf),
                                                 "joints": list(model.joint_names),
                                                 "states": states}, s.timeout)  # fmt: skip
    err = float(np.abs(np.asarray(out["tau"]) - ref).max() / max(1.0, np.abs(ref).max()))
    # Drake's τ per unit u (n, nu) against our moment arms Aᵀ (n, na): u = gear · f
    D = np.asarray(out["actuation"], float)
    At = model.actuator_moments.T
    gear = np.array([float(At[:, k] @ At[:, k]) / float(At[:, k] @ D[:, k])
                     for k in range(At.shape[1])])  # fmt: skip
    return err, gear, out.get("versions", {})


def _row(make_row, case, method, quantity, **fields):
    return make_row(section="underactuated", case=case, method=method, quantity=quantity,
                    **fields)  # fmt: skip


def _answer_row(make_row, case, a: Answer, quantity="solve", note="", repeats=1):
    text = (f"|J − J*|/J* = {a.rel:.2e}; windowed replay defect {a.defect:.2e} (RK4 "
            f"{REPLAY_STEP * 1e3:g} ms, restarted every {WINDOW:g} s)")
    return _row(make_row, case, a.method, quantity, seconds=a.seconds, x=a.resolution,
                repeats=repeats, iterations=a.iterations, cost=a.J, status=a.status,
                note="; ".join(n for n in (text, note) if n))  # fmt: skip


def _is_reached(a: Answer) -> bool:
    return a.reached


def _climbed(climbed, chosen: dict, rows: list, make_row, name: str) -> None:
    """Record a ladder's outcome (``peers.climb``'s): the rung at equal accuracy in
    ``chosen``, or a row for the finest rung that did not get there."""
    tried, hit = climbed
    if hit is not None:
        chosen[hit.method] = hit
    elif tried:
        rows.append(_answer_row(make_row, name, tried[-1], "solve at equal accuracy",
                                "did not reach equal accuracy within the ladder"))  # fmt: skip


def measure_case(case, python, s: SwingupSettings, make_row, progress) -> list:
    from lienewton.dynamics.build import build
    from lienewton.harness.refine import refine
    from lienewton.models.problem import load_problem

    name, spans_ladder, drake_ladder = case
    rows = []
    problem = load_problem(name)
    built0 = build(problem)
    m = replay_model(built0)
    why = available(python, "drake")
    drake_ok = not why
    if why:
        rows.append(_row(make_row, name, "drake dircol ipopt", "solve", status="not installed",
                         note=why))  # fmt: skip
    else:
        try:
            err, gear, versions = check_drake(python, built0, s)
        except peer_measure.PeerError as e:
            rows.append(_row(make_row, name, "drake", "dynamics_check", status="failed",
                             note=str(e)))  # fmt: skip
            drake_ok = False
        else:
            ok = err <= peer_measure.CHECK_TOL
            rows.append(_row(make_row, name, "drake", "dynamics_check", ratio=err,
                             status="passed" if ok else "refused", met=ok,
                             target=f"<= {peer_measure.CHECK_TOL:g}",
                             note=f"generalized forces (passive joints included) vs "
                                  f"mj_inverse; u = {gear.tolist()} × f (Drake leaves the "
                                  f"MJCF gear out); "
                                  + ", ".join(f"{k} {v}" for k, v in versions.items())))
            drake_ok = ok
    # 2. J*
    progress(f"underactuated: {name}: J* by refinement from {spans_ladder[0]} spans")
    ref = refine(problem.replace(spans=spans_ladder[0], control_points=None), rtol=1e-8,
                 method="ipopt", tol=1e-9, max_iter=s.max_iter)  # fmt: skip
    J_star = ref.estimate
    levels = "; ".join(f"{lv.spans} spans: {lv.fun:.10g}" for lv in ref.levels)
    rows.append(_row(make_row, name, "continuous optimum", "estimate", cost=J_star,
                     note=f"ours refined by knot insertion (IPOPT on our derivatives), "
                          f"{ref.status}: error estimate {ref.error_estimate:.2g}, order "
                          f"{'none' if ref.order is None else f'{ref.order:.2f}'}; "
                          f"{levels}"))  # fmt: skip
    # 3. ladders
    chosen: dict[str, Answer] = {}
    for method in s.methods:

        def our_rung(S, method=method):
            a, _ = ours(build(problem.replace(spans=S, control_points=None)), m, method, s)
            a.rel = abs(a.J - J_star) / abs(J_star)
            progress(f"underactuated: {name} {a.method} {S} spans: J = {a.J:.10g} "
                     f"({a.rel:.1e}), defect {a.defect:.1e}, {a.seconds:.3g} s")
            rows.append(_answer_row(make_row, name, a))
            return a

        _climbed(climb(spans_ladder, our_rung, _is_reached), chosen, rows, make_row, name)
    if drake_ok:

        def drake_rung(N):
            a = drake(python, built0, m, N, s, gear)
            a.rel = abs(a.J - J_star) / abs(J_star)
            progress(f"underactuated: {name} drake N = {N}: J = {a.J:.10g} ({a.rel:.1e}), "
                     f"defect {a.defect:.1e}, {a.seconds:.3g} s, {a.status}")
            rows.append(_answer_row(make_row, name, a))
            return a

        def failed(N, e):
            rows.append(_row(make_row, name, "drake dircol ipopt", "solve", x=N,
                             status="failed", note=str(e)))  # fmt: skip

        _climbed(climb(drake_ladder, drake_rung, _is_reached, failed), chosen, rows, make_row,
                 name)  # fmt: skip
    # 4. the same minimum, paired times, ratios
    peer = chosen.get("drake dircol ipopt")
    mine = [a for k, a in chosen.items() if k.startswith("ours")]
    if peer is None or not mine:
        return rows
    times: dict[str, list[float]] = {k: [] for k in chosen}
    for k in range(s.repeats):
        progress(f"underactuated: {name} paired timing, round {k + 1} of {s.repeats}")
        for a in mine:
            built = build(problem.replace(spans=a.resolution, control_points=None))
            times[a.method].append(ours(built, m, a.method.split()[-1], s)[0].seconds)
        times[peer.method].append(drake(python, built0, m, peer.resolution, s, gear).seconds)
    for key, ts in times.items():
        chosen[key].seconds = float(np.median(ts))
    rows.append(_answer_row(make_row, name, peer, "solve at equal accuracy",
                            repeats=s.repeats))  # fmt: skip
    for a in mine:
        rows.append(_answer_row(make_row, name, a, "solve at equal accuracy",
                                repeats=s.repeats))  # fmt: skip
        dq = float(np.abs(a.q_windows - peer.q_windows).max())
        dJ = abs(a.J - peer.J) / abs(J_star)
        same = dJ <= 2 * ACCURACY and dq <= SAME_PLAN
        fields = dict(baseline=peer.method, x=a.resolution)
        if not same:
            fields["note"] = (f"another minimum (J differ by {dJ:.1e} relative, plans by "
                              f"{dq:.3g} at the window times): no ratio")  # fmt: skip
        else:
            ratio = a.seconds / peer.seconds
            fields.update(ratio=ratio, target=TARGET, met=ratio <= 0.1,
                          note=f"the same minimum (J within {dJ:.1e} of each other relative "
                               f"to J*, plans within {dq:.2g} rad/m at the window times); "
                               f"ours at {a.resolution} spans, Drake at N = "
                               f"{peer.resolution}")  # fmt: skip
        rows.append(_row(make_row, name, f"{a.method} / {peer.method}",
                         "ratio solve at equal accuracy", **fields))
    return rows


def bench_underactuated_rows(settings=None, make_row: Callable = dict, progress=print,
                             python: str | None = None) -> list:  # fmt: skip
    """The section's rows (``make_row(**fields)``, the fields of ``harness.bench.Row``).

    ``settings``: a :class:`SwingupSettings`; the bench's ``Settings`` selects
    :data:`QUICK` when its ``repeats`` is at most 3 (``--quick``), else :data:`FULL`.
    """
    if not isinstance(settings, SwingupSettings):
        settings = QUICK if getattr(settings, "repeats", 15) <= 3 else FULL
    python = peer_python(python)
    rows = []
    for case in settings.cases:
        progress(f"underactuated: {case[0]}")
        rows.extend(measure_case(case, python, settings, make_row, progress))
    return rows


def bench_underactuated(bench, settings) -> None:
    """The ``underactuated`` section of ``lienewton bench`` (module docstring)."""
    from lienewton.harness.bench.rows import Row

    for row in bench_underactuated_rows(settings, make_row=Row, progress=bench.progress):
        bench.add(row)
