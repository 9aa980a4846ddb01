"""Peers at equal accuracy: Crocoddyl FDDP (RK4, Euler) and Drake DirectCollocation +
IPOPT against our Newton solve, on the two-link and a 7-DOF Panda
(:mod:`~lienewton.harness.bench.peer_cases`: the models, motions, and the initial trajectory).

The peers run in their own Python (``--peer-python PATH`` or ``LIENEWTON_PEER_PYTHON``; made
by the command in the README), as subprocesses of the scripts ``harness/peer_*_script.py``,
which import nothing of ours.  Without that Python (or where it cannot import a peer's
library) the peer's rows say "not installed" and ours are still measured.

Per case:

1. **Dynamics check, before any timing.**  Each peer's inverse dynamics (through its own
   forward dynamics, the model its solver uses) and ours against MuJoCo's ``mj_inverse``
   at seeded random states; a peer off by more than ``peer_measure.CHECK_TOL`` relative is
   refused, with a row naming it and the error, and is not run.
2. **The continuous optimum J*.**  Ours refined by exact knot insertion (spans halved per
   level, each level warm-started by the previous motion, as
   :mod:`lienewton.harness.refine`, whose :func:`~lienewton.harness.refine.extrapolate`
   gives J* by Richardson extrapolation and its error estimate), from 9 control points
   per joint to ``refine_control_points``; reported with the order observed.  The peers'
   finest runs are reported beside it (their own extrapolations are in the notes).
3. **One measure for every answer** (:mod:`~lienewton.harness.bench.peer_measure`): J of the
   method's own torque profile on a fine Gauss–Legendre grid (our spline's inverse
   dynamics; Crocoddyl's piecewise-constant u; Drake's piecewise-linear u), the plan's end
   error, and MuJoCo RK4 open-loop replay errors (plan and end).
4. **Equal accuracy.**  Each method climbs a doubling ladder (ours: control points per
   joint 6·2^k + 3 from the same initial trajectory; the peers: intervals N) and stops at
   the first resolution whose J is within ``ACCURACY`` = 1e-4 relative of J* (and whose
   torques, replayed in MuJoCo, end within ``REPLAY_TOL`` = 1e-3 of the goal: a first-order
   method's J can cross J* on the way while its motion is still off); it is timed
   there (median of ``repeats`` rounds of one solve of each method in turn,
   :func:`paired_times`: ours in this process, the peers' solve alone timed inside their
   subprocess, no import or model build).  A peer that reaches it
   gives the ratio ours / peer, with the targets ≤ 0.5 (Crocoddyl FDDP RK4) and ≤ 0.05
   (Drake); one that does not within its ladder gives "≤" (its time at the finest N is a
   lower bound of its time at equal accuracy) — unless its J is more than
   ``OTHER_MINIMUM`` off J* and not approaching it, which is reported as another minimum,
   without a ratio.

Choices (the same problem on every side): J = ∫ Σ τ² dt (unit weights), start and goal at
rest; ours has both end states exact, Drake has them as equality constraints, Crocoddyl
(FDDP has no equality constraints) a terminal penalty ρ/2 ‖x_N − x_f‖², ρ =
``terminal_weight`` = 1e8 (end errors ~1e-7, reported); no joint-range bounds and no torque
limits anywhere; Crocoddyl ``th_stop`` 1e-9 and at most 1000 iterations; IPOPT ``tol``
1e-8 and at most 1000 iterations; ours Newton with the default tol 1e-2 on ‖∇J‖, with
``peer_cases.LADDER_NODES`` = 4 Gauss nodes per span on the timed ladder (10 for the
refinement that estimates J*; every answer is re-costed on the fine grid).
Replays: RK4 with 3200 steps per second, or a multiple of a peer's N above that.

Times are wall-clock on a shared machine: only ratios measured in one run compare.

``bench_peers(settings, make_row)`` returns the rows (fields of ``harness.bench.Row``);
``python -m lienewton.harness.bench.peers --peer-python PATH`` runs it alone.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lienewton.harness.bench import peer_cases, peer_measure

PEER_PYTHON_ENV = "LIENEWTON_PEER_PYTHON"
SCRIPTS = {
    "crocoddyl": Path(__file__).with_name("peer_crocoddyl_script.py"),
    "drake": Path(__file__).with_name("peer_drake_script.py"),
}
LIBRARY = {"crocoddyl": "crocoddyl", "drake": "pydrake"}
# label, peer, integrator
PEER_METHODS = (
    ("crocoddyl fddp rk4", "crocoddyl", "rk4"),
    ("crocoddyl fddp euler", "crocoddyl", "euler"),
    ("drake dircol ipopt", "drake", ""),
)
OURS = "ours newton"
TARGETS = {"crocoddyl fddp rk4": "<= 0.5", "drake dircol ipopt": "<= 0.05"}
ACCURACY = 1e-4  # |J − J*| <= ACCURACY |J*|: equal accuracy
OTHER_MINIMUM = 1e-2  # beyond this and not approaching J*: another minimum
# an answer counts as accurate only if MuJoCo's replay of its torques also ends at the goal
# (rad, rad/s): Euler's J crosses J* on the Panda at N = 100 while its replay ends 0.12 off
REPLAY_TOL = 1e-3
REPLAY_STEPS_PER_S = 3200


@dataclass(frozen=True)
class PeerSettings:
    """What one peer comparison measures; :data:`FULL` and :data:`QUICK`."""

    cases: tuple[str, ...] = ("two_link", "panda7")
    control_points: tuple[int, ...] = (9, 15, 27, 51, 99, 195)
    refine_control_points: int = 387
    # intervals N of each peer method's ladder (Euler is first order: it needs the most)
    ladders: tuple[tuple[str, tuple[int, ...]], ...] = (
        ("crocoddyl fddp rk4", (6, 12, 25, 50, 100, 200, 400, 800, 1600)),
        ("crocoddyl fddp euler", (25, 50, 100, 200, 400, 800, 1600, 3200, 6400, 12800,
                                  25600)),
        ("drake dircol ipopt", (6, 12, 25, 50, 100, 200, 400)),
    )
    repeats: int = 7
    timeout: float = 1200.0  # s, one peer subprocess
    terminal_weight: float = 1e8
    crocoddyl_tol: float = 1e-9
    ipopt_tol: float = 1e-8
    max_iter: int = 1000


FULL = PeerSettings()
QUICK = PeerSettings(cases=("two_link",), control_points=(9, 15, 27, 51),
                     refine_control_points=99, repeats=1, timeout=300.0,
                     ladders=(("crocoddyl fddp rk4", (50, 100, 200)),
                              ("crocoddyl fddp euler", (100, 200)),
                              ("drake dircol ipopt", (25, 50))))  # fmt: skip


@dataclass
class Answer:
    """One solve, re-costed: J (the fine-grid measure), rel = |J − J*|/|J*|, the plan's
    end error, the replay's plan and end errors, iterations, status, solve seconds."""

    method: str
    resolution: int
    J: float
    end_error: float
    replay_plan: float
    replay_end: float
    iterations: int | None
    status: str
    seconds: float
    own_cost: float = math.nan
    rel: float = math.nan
    repeats: int = 1


def peer_python(given: str | None = None) -> str | None:
    """The peer Python: ``given``, else ``$LIENEWTON_PEER_PYTHON``, else None."""
    return given or os.environ.get(PEER_PYTHON_ENV) or None


def available(python: str | None, peer: str) -> str:
    """"" when ``python`` imports the peer's library, else why not (one line)."""
    import subprocess

    if python is None:
        return f"not installed: no peer python (--peer-python or {PEER_PYTHON_ENV})"
    if not Path(python).exists():
        return f"not installed: peer python {python} does not exist"
    try:
        out = subprocess.run([python, "-c", f"import {LIBRARY[peer]}"], capture_output=True,
                             text=True, timeout=120, check=False)  # fmt: skip
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"not installed: {python}: {e}"
    if out.returncode != 0:
        last = (out.stderr.strip().splitlines() or ["?"])[-1]
        return f"not installed: {python} cannot import {LIBRARY[peer]} ({last})"
    return ""


def _measure(case, m, method, res, profile, t_plan, q_plan, qd_end, q_end, grid=1,
             **kw) -> Answer:  # fmt: skip
    """Re-cost and replay one answer; the replay's steps are a multiple of ``grid`` (a
    peer's N), so that no step straddles two pieces of its profile."""
    J = peer_measure.cost(profile, case.weights, case.t_f)
    end = float(max(np.abs(np.asarray(q_end) - case.qf).max(), np.abs(qd_end).max()))
    steps = grid * math.ceil(REPLAY_STEPS_PER_S * case.t_f / grid)
    plan, rend = peer_measure.replay_errors(m, profile, t_plan, q_plan, case.q0, case.qf,
                                            case.t_f, steps)  # fmt: skip
    return Answer(method, res, J, end, plan, rend, **kw)


def ours(case, m, obj, x0) -> tuple[Answer, object]:
    """Our Newton solve at obj's resolution from x0, re-costed and timed."""
    from lienewton import solvers

    t0 = time.perf_counter()
    r = solvers.minimize(obj, method="newton", x0=x0, tol=1e-2)
    seconds = time.perf_counter() - t0
    spans = obj.spline.spans
    profile = peer_measure.Profile(np.r_[spans[:, 0], spans[-1, 1]], "smooth",
                                   fn=lambda t: obj.torques(r.x, t))  # fmt: skip
    t = np.linspace(0.0, case.t_f, 401)
    q, qd, _ = obj.trajectory(r.x, t)
    a = _measure(case, m, OURS, obj.spline.n_ctrl, profile, t, q, qd[-1], q[-1],
                 iterations=r.nit, status=r.status.name.lower(), seconds=seconds,
                 own_cost=float(r.fun))  # fmt: skip
    return a, r


def peer_spec(case, peer, integrator, N, s: PeerSettings, initial) -> dict:
    return {
        "mode": "solve", "model": str(case.peer_model), "joints": list(case.joints),
        "armature": case.armature.tolist(), "t_f": case.t_f, "N": N, "integrator": integrator,
        "x0": np.r_[case.q0, np.zeros(case.n)].tolist(),
        "xf": np.r_[case.qf, np.zeros(case.n)].tolist(), "weights": case.weights.tolist(),
        "terminal_weight": s.terminal_weight, "max_iter": s.max_iter, "initial": initial,
        "tol": s.crocoddyl_tol if peer == "crocoddyl" else s.ipopt_tol,
    }  # fmt: skip


def peer_answer(python, case, m, method, peer, integrator, N, s, initial) -> tuple[Answer, dict]:
    out = peer_measure.run_peer(python, SCRIPTS[peer], peer_spec(case, peer, integrator, N, s,
                                                                 initial), s.timeout)  # fmt: skip
    t = np.asarray(out["t"], float)
    profile = peer_measure.Profile(t, out["hold"], np.asarray(out["tau"], float))
    q, v = np.asarray(out["q"], float), np.asarray(out["v"], float)
    a = _measure(case, m, method, N, profile, t, q, v[-1], q[-1], grid=N,
                 iterations=out["iterations"],
                 status=out["status"], seconds=float(out["solve_s"]),
                 own_cost=float(out["cost"]))  # fmt: skip
    return a, out


def _row(make_row, case: str, method: str, quantity: str, **fields):
    return make_row(section="peers", case=case, method=method, quantity=quantity, **fields)


def _answer_row(make_row, case, a: Answer, note: str = "", quantity: str = "solve", repeats=1):
    text = (f"|J − J*|/J* = {a.rel:.2e}; end error {a.end_error:.1e}; replay error plan "
            f"{a.replay_plan:.1e}, end {a.replay_end:.1e}; own cost {a.own_cost:.8g}")
    return _row(make_row, case, a.method, quantity, seconds=a.seconds, x=a.resolution,
                repeats=repeats, iterations=a.iterations, cost=a.J, status=a.status,
                note="; ".join(n for n in (text, note) if n))  # fmt: skip


def _versions(v: dict) -> str:
    return ", ".join(f"{k} {x}" for k, x in v.items())


def continuous_optimum(case, s: PeerSettings, model, progress) -> tuple[dict, list[float]]:
    """Our refinement by knot insertion: {"estimate", "error", "order", "levels"}."""
    from lienewton import solvers
    from lienewton.harness.refine import extrapolate

    obj = case.objective(peer_cases.COARSEST, model)
    x, funs, levels = obj.x0, [], []
    while obj.spline.n_ctrl <= s.refine_control_points:
        t0 = time.perf_counter()
        r = solvers.minimize(obj, method="newton", x0=x, tol=1e-2)
        levels.append((obj.spline.n_ctrl, float(r.fun), r.nit, r.status.name.lower(),
                       time.perf_counter() - t0))  # fmt: skip
        progress(f"peers: {case.name} refinement, {levels[-1][0]} control points: J = {r.fun}")
        if r.success:
            funs.append(float(r.fun))
        spline, C = obj.spline.halve_spans(obj.control_points(r.x))
        obj = case.objective_on(spline, model)
        x = C[2:-2].ravel()
    est, err, order = extrapolate(funs)
    return {"estimate": est, "error": err, "order": order, "levels": levels}, funs


def _reached(a: Answer) -> bool:
    return a.status == "converged" and a.rel <= ACCURACY and a.replay_end <= REPLAY_TOL


def climb(rungs, solve_rung: Callable, reached: Callable, on_error: Callable | None = None):
    """Climb a resolution ladder to the first rung at equal accuracy: the one loop of the
    ``peers``, ``limits`` and ``underactuated`` sections.

    Args:
        rungs: the resolutions, coarsest first.
        solve_rung: ``solve_rung(rung) -> answer``, which also reports it (rows, progress).
        reached: ``reached(answer) -> bool``, equal accuracy.
        on_error: ``on_error(rung, error)`` for a :class:`peer_measure.PeerError`, which
            ends the climb; None lets it propagate.
    Returns:
        (the answers in order, the first that reached equal accuracy or None).
    """
    tried = []
    for rung in rungs:
        try:
            a = solve_rung(rung)
        except peer_measure.PeerError as e:
            if on_error is None:
                raise
            on_error(rung, e)
            break
        tried.append(a)
        if reached(a):
            return tried, a
    return tried, None


def measure_case(case, python, s: PeerSettings, make_row, progress) -> list:
    rows = []
    add = rows.append
    model, m = case.model(), case.mj_model()
    # 1. dynamics checks (ours and each peer) before any timing
    from lienewton.dynamics import inverse_dynamics

    states = peer_measure.check_states(case.q0, case.qf)
    ref = peer_measure.mujoco_inverse(m, states)
    arr = {k: np.array([st[k] for st in states]) for k in ("q", "v", "a")}
    mine = np.asarray(inverse_dynamics(model, arr["q"], arr["v"], arr["a"], threads=1))
    err = float(np.abs(mine - ref).max())
    add(_row(make_row, case.name, OURS, "dynamics_check", ratio=err / max(1, np.abs(ref).max()),
             status="passed", note=f"max |Δτ| vs mj_inverse = {err:.2g} N·m"))  # fmt: skip
    usable = {}
    for peer in SCRIPTS:
        why = available(python, peer)
        if why:
            for label, p, _ in PEER_METHODS:
                if p == peer:
                    add(_row(make_row, case.name, label, "solve", status="not installed",
                             note=why))  # fmt: skip
            continue
        chk = None
        try:
            chk = peer_measure.check_dynamics(peer, python, SCRIPTS[peer], case.peer_model,
                                              case.joints, m, case.q0, case.qf, case.armature)
            peer_measure.require_dynamics(chk)
        except peer_measure.PeerError as e:
            rel = chk.rel_error if chk is not None else math.nan
            add(_row(make_row, case.name, peer, "dynamics_check", ratio=rel, status="refused",
                     met=False, note=str(e)))  # fmt: skip
            progress(f"peers: {case.name}: {e}")
            continue
        usable[peer] = chk
        add(_row(make_row, case.name, peer, "dynamics_check", ratio=chk.rel_error,
                 status="passed", met=True, target=f"<= {peer_measure.CHECK_TOL:g}",
                 note=f"{chk.note()}; {_versions(chk.versions)}"))  # fmt: skip
    # 2. the continuous optimum
    opt, funs = continuous_optimum(case, s, model, progress)
    J_star = opt["estimate"]
    lv = "; ".join(f"{c}: {J:.10g} ({it} it, {st})" for c, J, it, st, _ in opt["levels"])
    order = "none" if opt["order"] is None else f"{opt['order']:.2f}"
    err_txt = "none" if opt["error"] is None else f"{opt['error']:.2g}"
    add(_row(make_row, case.name, "continuous optimum", "estimate", cost=J_star,
             note=f"ours refined by knot insertion, Richardson: error estimate {err_txt}, "
                  f"order {order}; levels {lv}"))  # fmt: skip
    # 3–4. ladders
    results: dict[str, tuple[Answer, bool, list[Answer]]] = {}
    ladder = case.ladder(s.control_points, model)

    def our_rung(cp):
        a, _ = ours(case, m, *ladder[cp])
        a.rel = abs(a.J - J_star) / abs(J_star)
        progress(f"peers: {case.name} ours at {cp}: J = {a.J:.10g} ({a.rel:.1e}), "
                 f"{a.seconds:.3g} s")
        add(_answer_row(make_row, case.name, a))
        return a

    tried, hit = climb(s.control_points, our_rung, _reached)
    results[OURS] = (hit or tried[-1], hit is not None, tried)
    ours_at = ladder[results[OURS][0].resolution]
    initial = case.initial()
    for label, peer, integ in PEER_METHODS:
        if peer not in usable:
            continue

        def peer_rung(N, label=label, peer=peer, integ=integ):
            a, out = peer_answer(python, case, m, label, peer, integ, N, s, initial)
            a.rel = abs(a.J - J_star) / abs(J_star)
            progress(f"peers: {case.name} {label} N={N}: J = {a.J:.10g} ({a.rel:.1e}), "
                     f"{a.seconds:.3g} s, {a.iterations} it, {a.status}")  # fmt: skip
            crossed = a.rel <= ACCURACY and not _reached(a)
            add(_answer_row(make_row, case.name, a, "; ".join(
                ([f"J within {ACCURACY:g} of J* but not counted (replay end error > "
                  f"{REPLAY_TOL:g} or not converged)"] if crossed else [])
                + [_versions(out["versions"])])))  # fmt: skip
            return a

        def failed(N, e, label=label):
            add(_row(make_row, case.name, label, "solve", x=N, status="failed", note=str(e)))

        tried, hit = climb(dict(s.ladders).get(label, ()), peer_rung, _reached, failed)
        if not tried:
            continue
        results[label] = (hit or tried[-1], hit is not None, tried)
    paired_times(case, m, python, s, results, ours_at, initial, progress)
    add_ratio_rows(rows, case, results, funs, make_row)
    return rows


def paired_times(case, m, python, s, results, ours_at, initial, progress) -> None:
    """Each method at its chosen resolution, timed in alternation: ``repeats`` rounds of
    one solve of each (ours, then every peer), so that every median sees the same machine
    states (other processes' load varies); the answers' ``seconds`` become the medians."""
    from lienewton import solvers

    obj, x0 = ours_at
    peers = {label: (peer, integ) for label, peer, integ in PEER_METHODS if label in results}
    times: dict[str, list[float]] = {label: [] for label in results}
    for k in range(s.repeats):
        progress(f"peers: {case.name} paired timing, round {k + 1} of {s.repeats}")
        t0 = time.perf_counter()
        solvers.minimize(obj, method="newton", x0=x0, tol=1e-2)
        times[OURS].append(time.perf_counter() - t0)
        for label, (peer, integ) in peers.items():
            a = results[label][0]
            times[label].append(peer_answer(python, case, m, label, peer, integ, a.resolution,
                                            s, initial)[0].seconds)  # fmt: skip
    for label, ts in times.items():
        results[label][0].seconds = float(np.median(ts))
        results[label][0].repeats = len(ts)


def add_ratio_rows(rows, case, results, funs, make_row) -> None:
    """The equal-accuracy solve rows and ours / peer ratios (module docstring, point 4)."""
    from lienewton.harness.refine import extrapolate

    ours_a, ours_hit, _ = results[OURS]
    for label, (a, hit, tried) in results.items():
        Js = [t.J for t in tried if t.status == "converged"]
        est = extrapolate(Js)[0] if len(Js) >= 3 else None
        note = ("reached 1e-4 of J*" if hit else
                f"did not reach 1e-4 of J* within the ladder (finest: {a.rel:.1e})")
        if hit and len(tried) == 1:
            note += " at the ladder's first rung (a coarser one might too)"
        if est is not None and label != OURS:
            note += f"; its own extrapolated J* = {est:.8g}"
        rows.append(_answer_row(make_row, case.name, a, note, "solve at equal accuracy",
                                a.repeats))  # fmt: skip
        if label == OURS:
            continue
        approaching = len(tried) >= 2 and tried[-1].rel < 0.5 * tried[-2].rel
        fields = dict(baseline=label, x=a.resolution)
        if not ours_hit:
            fields["note"] = "ours did not reach 1e-4 of J*: no ratio"
        elif not hit and a.rel > OTHER_MINIMUM and not approaching:
            fields["note"] = (f"{label} ends in another minimum (J = {a.J:.8g}, "
                              f"{a.rel:.1e} from J*): no ratio")  # fmt: skip
        else:
            ratio = ours_a.seconds / a.seconds
            fields.update(ratio=ratio, bound="" if hit else "≤",
                          note=f"ours at {ours_a.resolution} control points per joint, "
                               f"{label} at N = {a.resolution}")  # fmt: skip
            target = TARGETS.get(label)
            if target:
                fields["target"] = target
                fields["met"] = ratio <= float(target.split()[1])
        rows.append(_row(make_row, case.name, f"{OURS} / {label}",
                         "ratio solve at equal accuracy", **fields))  # fmt: skip


def bench_peers(settings=None, make_row: Callable = dict, progress=print,
                python: str | None = None) -> list:  # fmt: skip
    """The rows of the peer comparison, each ``make_row(**fields)`` with the fields of
    ``harness.bench.Row`` (pass ``Row``; default plain dicts).

    ``settings``: a :class:`PeerSettings`; any other object (the bench's ``Settings``)
    selects :data:`QUICK` when its ``repeats`` is at most 3 (``--quick``), else
    :data:`FULL`.  ``python``: the peer Python (default :func:`peer_python`).
    """
    if not isinstance(settings, PeerSettings):
        settings = QUICK if getattr(settings, "repeats", 15) <= 3 else FULL
    python = peer_python(python)
    rows = []
    with tempfile.TemporaryDirectory(prefix="lienewton-peers-") as folder:
        for name in settings.cases:
            progress(f"peers: {name}")
            try:
                case = (peer_cases.two_link_case() if name == "two_link"
                        else peer_cases.panda_case(Path(folder)))  # fmt: skip
            except FileNotFoundError as e:
                rows.append(_row(make_row, name, "-", "solve", status="not installed",
                                 note=str(e)))  # fmt: skip
                continue
            rows.extend(measure_case(case, python, settings, make_row, progress))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--peer-python", default=None, help=f"default ${PEER_PYTHON_ENV}")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--cases", nargs="+", default=None, choices=("two_link", "panda7"))
    ap.add_argument("--json", default=None, help="write the rows to this file")
    args = ap.parse_args(argv)
    s = QUICK if args.quick else FULL
    if args.cases:
        s = PeerSettings(**{**asdict(s), "cases": tuple(args.cases)})
    rows = bench_peers(s, progress=lambda m: print(m, file=sys.stderr, flush=True),
                       python=args.peer_python)  # fmt: skip
    text = json.dumps(rows, indent=1, default=float)
    if args.json:
        Path(args.json).write_text(text)
    for r in rows:
        print(json.dumps(r, default=float, ensure_ascii=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
