"""`lienewton bench`'s ``limits`` section: hard limits (issue 19) against their peers.

Two comparisons, each a ratio of paired medians measured in this one process:

1. **CasADi SX + IPOPT on the same transcription, at the same J** (targets: end to end
   ≤ 0.5, solve ≤ 1), on the constrained two-link (|u| ≤ :data:`TWO_LINK_LIMIT` N·m on both
   joints, ``[limits.force]``, the problem's 9 control points) and the Panda with its hard
   limits. The Panda is example-robot-data's URDF (``models/robots/panda_urdf.toml``'s
   model, poses and 2 s), with the gripper's fingers fixed (``peer_cases.strip_urdf``):
   the CasADi peer transcribes plain trees, and the fingers' URDF ``<mimic>`` makes a
   coupled stage. Its hard limits are then the URDF's velocity limits at the nodes
   (``<limit velocity>``, kept by the loader; the joint ranges stay control-point bounds),
   15 rows of joints 6 and 7 active at the optimum. The peer is
   :func:`lienewton.harness.bench.casadi_peer.solve`, which imposes the objective's own
   rows on the same nodes. Both sides start from the problem's guess.

   *The same J.* Each side stops at one fixed test, the loosest decade at which its J is
   within 0.5e-8 of the common optimum J* on both problems (J* from both sides at tol
   1e-11 and ctol 1e-11, which agree to 1.1e-12 and 1.2e-13), so that the two agree to
   :data:`SAME_J` = 1e-8: ours Newton's augmented Lagrangian at ‖pgL‖ ≤ 1e-6·max(1, |J|)
   (criterion "relative") and ctol :data:`OURS_CTOL` = 1e-7 N·m or rad/s (measured J − J*:
   two_link −4.8e-11, panda7 −2.9e-10; at ctol 1e-6, −4.8e-9 and −1.9e-9: the AL ends up
   to ctol outside, where J is lower by Σλ·violation), IPOPT at ``tol`` :data:`IPOPT_TOL`
   = 1e-8 (two_link 3.1e-9, panda7 2.9e-10; at 1e-7, 9.6e-9 on the two-link). The
   ``same_cost`` row checks it in every run.

   *End to end, warm*: set-up plus solve. Ours: load the TOML and the MJCF or URDF and
   build the objective (numba's kernels in its cache). CasADi: its SX graph and
   ``nlpsol``. The cold end to end is the ``casadi`` section's (unconstrained) business.

2. **Crocoddyl's BoxFDDP at equal accuracy** (target ≤ 0.5): the torque-limited two-link,
   |τ| ≤ 9.7 N·m on both joints (Crocoddyl's box is on its controls, the joint torques; the
   two-link's motors have gear 1, so ours are the same rows), at its best settings:
   linear controls (``ControlParametrizationModelPolyOne``, RK4) and ``th_stop`` matched
   to ours. Crocoddyl's stopping quantity is Σ‖Q_u‖², the squared gradient with respect to
   its controls; ours stops at ‖pgL‖₂ ≤ :data:`LADDER_TOL` = 1e-2, so ``th_stop`` =
   LADDER_TOL² = 1e-4 (measured: BoxFDDP's J at 1e-4 and at its usual 1e-9 agree to 1e-8
   at N = 25 … 200, in 8 iterations against 11–12). The rest is the ``peers`` section's
   protocol (:mod:`lienewton.harness.bench.peers`), with the limits:

   * *Dynamics and gravity first.* Crocoddyl's forward dynamics against MuJoCo's
     ``mj_inverse`` (``peer_measure.check_dynamics``; Pinocchio 4.1.0 once dropped
     gravity), and Crocoddyl's own cost of our plan: our torques sampled as its PolyOne
     parameters at the finest rung, rolled out by its integrator (the script's ``cost``
     mode), whose running cost must match our J and whose rollout must reach the goal;
     without gravity it would not.
   * *The continuous optimum J\\**: our constrained plan refined by exact knot insertion
     from 9 to :data:`REFINE_CONTROL_POINTS` control points per joint (10 nodes per span,
     each level warm-started by the previous one), Richardson-extrapolated
     (:func:`lienewton.harness.refine.extrapolate`).
   * *One measure*: J = ∫Σ τ² dt of each answer's own torque profile on a fine
     Gauss–Legendre grid (ours: the spline's inverse dynamics; Crocoddyl's: linear on each
     interval through its two parameters), and MuJoCo's RK4 replay of it.
   * *Equal accuracy*: each side climbs its ladder (ours: 6·2^k + 3 control points per
     joint, 4 nodes per span, from the 9-point guess by knot insertion; Crocoddyl: N
     intervals) to the first rung whose J is within ``peers.ACCURACY`` = 1e-4 of J* and
     whose replay ends within ``peers.REPLAY_TOL`` of the goal, and is timed there, in
     alternation (ours in this process, Crocoddyl's ``solver.solve`` alone in its
     subprocess). The largest |τ| of each answer on the fine grid is reported beside it:
     ours holds the limit at its nodes, Crocoddyl at its parameters, and between them
     either may exceed it.
"""

from __future__ import annotations

import functools
import tempfile
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from lienewton.harness.bench.rows import Bench, Row, Settings, median_time, paired_medians

# The peers' modules import MuJoCo; they are imported where used, so that importing the
# bench's section list stays light (as harness/bench/sections.py does for ``peers``).

SECTION = "limits"
TWO_LINK_LIMIT = 9.7  # N·m, both joints: the unconstrained optimum needs 12.6
SAME_J = 1e-8
OURS_TOL = 1e-6  # relative: ‖pgL‖ ≤ OURS_TOL·max(1, |J|)
OURS_CTOL = 1e-7
IPOPT_TOL = 1e-8
PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
PANDA_START = (0.0, -45.0, 0.0, -135.0, 0.0, 90.0, 45.0)  # degrees, panda_urdf.toml's
PANDA_END = (30.0, -20.0, 20.0, -100.0, 20.0, 120.0, 60.0)
PANDA_T_F = 2.0  # s, as models/robots/panda_urdf.toml
# Crocoddyl's comparison (module docstring, 2)
LADDER_TOL = 1e-2  # ‖pgL‖₂ of our ladder's solves, absolute
TH_STOP = LADDER_TOL**2  # Crocoddyl's th_stop, matched to ours
LADDER_CONTROL_POINTS = (9, 15, 27, 51, 99, 195)
CROCODDYL_LADDER = (6, 12, 25, 50, 100, 200, 400, 800, 1600)
REFINE_CONTROL_POINTS = 387
QUICK_LADDER_CONTROL_POINTS = (9, 15, 27, 51)
QUICK_CROCODDYL_LADDER = (50, 100, 200)
QUICK_REFINE_CONTROL_POINTS = 99
BOX_FDDP = "crocoddyl boxfddp poly1 rk4"
# max |x_N| difference of the two RK4 rollouts of one plan (rad, rad/s): both integrate
# the same torques at the same stages, so only rounding and the dynamics differ
ROLLOUT_TOL = 1e-8
OURS = "ours newton"


def two_link_problem(control_points: int | None = None, nodes: int | None = None):
    """The two-link with |u| ≤ :data:`TWO_LINK_LIMIT` on both joints (a ``Problem``)."""
    from lienewton.models.problem import load_problem

    p = load_problem("two_link")
    limit = (-TWO_LINK_LIMIT, TWO_LINK_LIMIT)
    p = p.replace(force_limits={"shoulder": limit, "elbow": limit})
    if control_points is not None:
        p = p.replace(control_points=control_points)
    if nodes is not None:
        p = p.replace(points_per_span=nodes)
    return p


def panda7_toml(folder: Path) -> Path:
    """The fingerless Panda's problem file (module docstring, 1), written into ``folder``
    with its URDF; FileNotFoundError without example-robot-data."""
    from lienewton.harness.bench import peer_cases

    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise FileNotFoundError("panda7: pip package 'example-robot-data' is not installed "
                                "(pip install example-robot-data)") from None  # fmt: skip
    src = Path(str(dist.locate_file(peer_cases.PANDA_URDF)))
    urdf = peer_cases.strip_urdf(src, Path(folder) / "panda7.urdf")
    start = dict(zip(PANDA_JOINTS, PANDA_START, strict=True))
    end = dict(zip(PANDA_JOINTS, PANDA_END, strict=True))
    lines = ['name = "panda7"', f'mjcf = "{urdf}"', f"t_f = {PANDA_T_F}", "[start]"]
    lines += [f"{k} = {v}" for k, v in start.items()] + ["[end]"]
    lines += [f"{k} = {v}" for k, v in end.items()] + ["[spline]", "control_points = 9"]
    path = Path(folder) / "panda7.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _built(name: str, folder: Path):
    """(a function building the case afresh, the built problem): what ours times as set-up."""
    from lienewton.dynamics.build import build
    from lienewton.models.problem import load_problem

    if name == "two_link":
        def make():
            return build(two_link_problem())
    else:
        toml = panda7_toml(folder)

        def make():
            return build(load_problem(toml))
    return make, make()


def _solve_ours(obj, x0=None, **kw):
    from lienewton import solvers

    return solvers.minimize(obj, method="newton", x0=x0, **kw)


def bench_limits(bench: Bench, s: Settings) -> None:
    """Both comparisons of the module docstring."""
    quick = s.repeats <= 3
    try:
        import casadi  # noqa: F401
    except ImportError:
        bench.add(Row(SECTION, "-", "casadi ipopt", "solve",
                      note="casadi not installed (pip install 'lienewton[bench]')"))  # fmt: skip
    else:
        with tempfile.TemporaryDirectory(prefix="lienewton-limits-") as folder:
            for name in ("two_link",) if quick else ("two_link", "panda7"):
                try:
                    _casadi_case(bench, s, name, Path(folder))
                except FileNotFoundError as e:
                    bench.add(Row(SECTION, name, "casadi ipopt", "solve",
                                  status="not installed", note=str(e)))  # fmt: skip
    _crocoddyl_case(bench, s, quick)


# -- 1. CasADi + IPOPT ------------------------------------------------------------------------


def _casadi_case(bench: Bench, s: Settings, name: str, folder: Path) -> None:
    from lienewton.harness.bench import casadi_peer

    bench.progress(f"limits: {name} against CasADi + IPOPT")
    make, built = _built(name, folder)
    obj = built.objective
    cons = obj.constraints
    reps_setup = max(1, s.repeats // 3)
    t_setup = median_time(make, reps_setup, warmup=1)
    ours_kw = dict(tol=OURS_TOL, criterion="relative", ctol=OURS_CTOL)
    res = _solve_ours(obj, **ours_kw)
    peer = casadi_peer.solve(built, tol=IPOPT_TOL)
    (t_solve, t_peer), rounds = paired_medians(
        [functools.partial(_solve_ours, obj, **ours_kw),
         functools.partial(casadi_peer.solve_only, peer)],
        min_rounds=3, max_rounds=200, min_time=s.min_time,
    )  # fmt: skip
    meth = "casadi ipopt sx"
    c = cons.values(res.x)
    active = int((np.minimum(cons.upper - c, c - cons.lower) <= 1e-6).sum())
    add = bench.add
    add(Row(SECTION, name, "ours", "setup", t_setup, repeats=reps_setup,
            note="load the TOML and the model, build the objective"))  # fmt: skip
    add(Row(SECTION, name, OURS, f"solve (paired with {meth})", t_solve, repeats=rounds,
            iterations=res.nit, cost=res.fun, status=res.status.name.lower(),
            note=f"augmented Lagrangian: {res.outer_iterations} outer iterations; "
            f"‖pgL‖ ≤ {OURS_TOL:g}·max(1, |J|), ctol {OURS_CTOL:g}; {cons.m} rows, "
            f"{active} active; violation {res.constraint_violation:.1e}"))  # fmt: skip
    add(Row(SECTION, name, meth, "setup", peer.setup_s, repeats=1, note="SX graph and nlpsol"))
    add(Row(SECTION, name, meth, "solve", t_peer, repeats=rounds, iterations=peer.iterations,
            cost=peer.cost, status=peer.status,
            note=f"{peer.n_variables} variables, {peer.n_constraints} constraints; IPOPT tol "
            f"{peer.tol:g}, bounds not relaxed"))  # fmt: skip
    ours_e2e, peer_e2e = t_setup + t_solve, peer.setup_s + t_peer
    add(Row(SECTION, name, OURS, f"end_to_end (paired with {meth})", ours_e2e,
            note="warm: set-up and solve medians"))  # fmt: skip
    add(Row(SECTION, name, meth, "end_to_end", peer_e2e, note="warm: SX graph and nlpsol, "
            "solve median"))  # fmt: skip
    rel = abs(res.fun - peer.cost) / abs(peer.cost)
    same = res.success and peer.success and rel <= SAME_J
    add(Row(SECTION, name, f"{OURS} / {meth}", "same_cost", ratio=rel,
            note=f"|J_ours − J_casadi| / |J_casadi|; J_ours {res.fun:.12g}, J_casadi "
            f"{peer.cost:.12g}; same active rows: "
            f"{_same_active(cons, res.x, peer.constraint_values)}")).judge(f"<= {SAME_J:g}")
    for q, (a, b), target in (("end_to_end", (ours_e2e, peer_e2e), "<= 0.5"),
                              ("solve", (t_solve, t_peer), "<= 1")):  # fmt: skip
        notes = (["warm"] if q == "end_to_end" else []) + ([] if same else [
            "J differs beyond 1e-8 or a side did not converge: not the same answer"])
        row = add(Row(SECTION, name, f"{OURS} / {meth}", f"ratio {q}", ratio=a / b,
                      baseline=meth, note="; ".join(notes)))  # fmt: skip
        if same:
            row.judge(target)


def _same_active(cons, x, peer_values, tol: float = 1e-6) -> str:
    """"yes" if the rows within ``tol`` of a bound are the same at our x and in the peer's
    row values, else how many differ."""
    def active(c):
        return np.minimum(cons.upper - c, c - cons.lower) <= tol

    a, b = active(cons.values(x)), active(np.asarray(peer_values, float))
    diff = int((a != b).sum())
    return "yes" if diff == 0 else f"no ({diff} rows differ)"


# -- 2. Crocoddyl BoxFDDP ---------------------------------------------------------------------


@dataclass
class Rung:
    """One solve of a ladder, re-costed (peers' measure) and its largest torque."""

    answer: object  # peers.Answer
    max_torque: float


def _ladder_objective(m: int, nodes: int):
    from lienewton.dynamics.build import build

    return build(two_link_problem(m, nodes)).objective


def _inserted(obj9, x9, m: int, nodes: int):
    """(objective at m control points, the 9-point guess inserted exactly): the knots of
    repeated span halving are the uniform ones the problem file's m gives."""
    obj, x = obj9, x9
    while obj.spline.n_ctrl < m:
        spline, C = obj.spline.halve_spans(obj.control_points(x))
        obj = _ladder_objective(spline.n_ctrl, nodes)
        if not np.allclose(obj.spline.knots, spline.knots, rtol=0, atol=1e-12):
            raise ValueError(f"two_link at {spline.n_ctrl} control points: the problem's "
                             "knots are not the halved ones")  # fmt: skip
        x = obj.parameters(C)
    if obj.spline.n_ctrl != m:
        raise ValueError(f"{m} control points per joint is not 6·2^k + 3")
    return obj, x


def _max_torque(profile, t_f: float) -> float:
    t = np.linspace(0.0, t_f, 20001)
    return float(np.abs(profile(t)).max())


def _ours_rung(case, mj, obj, x0) -> tuple[Rung, object]:
    from lienewton.harness.bench import peer_measure, peers

    t0 = time.perf_counter()
    r = _solve_ours(obj, x0, tol=LADDER_TOL)
    seconds = time.perf_counter() - t0
    spans = obj.spline.spans
    profile = peer_measure.Profile(np.r_[spans[:, 0], spans[-1, 1]], "smooth",
                                   fn=lambda t: obj.torques(r.x, t))  # fmt: skip
    t = np.linspace(0.0, case.t_f, 401)
    q, qd, _ = obj.trajectory(r.x, t)
    a = peers._measure(case, mj, OURS, obj.spline.n_ctrl, profile, t, q, qd[-1], q[-1],
                       iterations=r.nit, status=r.status.name.lower(), seconds=seconds,
                       own_cost=float(r.fun))  # fmt: skip
    return Rung(a, _max_torque(profile, case.t_f)), r


def poly1_profile(t_grid: np.ndarray, params: np.ndarray):
    """Crocoddyl's PolyOne controls as a profile: on interval k, u(t) = p0 + 2(p½ − p0)s,
    s = (t − t_k)/dt ∈ [0, 1], from ``params`` (N, 2n) = [p0, p½] per interval (a
    ``peer_measure.Profile``)."""
    from lienewton.harness.bench import peer_measure

    t_grid = np.asarray(t_grid, float)
    params = np.asarray(params, float)
    n = params.shape[1] // 2
    p0, ph = params[:, :n], params[:, n:]

    def fn(t):
        k = np.clip(np.searchsorted(t_grid, t, side="right") - 1, 0, len(t_grid) - 2)
        s = (t - t_grid[k]) / (t_grid[k + 1] - t_grid[k])
        return p0[k] + 2.0 * (ph[k] - p0[k]) * s[:, None]

    return peer_measure.Profile(t_grid, "smooth", fn=fn)


def _script() -> Path:
    from lienewton.harness.bench import peers

    return peers.SCRIPTS["crocoddyl"]


def _box_spec(case, N: int, initial: dict | None, mode: str = "solve", us=None) -> dict:
    from lienewton.harness.bench import peers

    limit = [[-TWO_LINK_LIMIT] * case.n, [TWO_LINK_LIMIT] * case.n]
    spec = {
        "mode": mode, "model": str(case.peer_model), "joints": list(case.joints),
        "armature": case.armature.tolist(), "t_f": case.t_f, "N": N, "integrator": "rk4",
        "x0": np.r_[case.q0, np.zeros(case.n)].tolist(),
        "xf": np.r_[case.qf, np.zeros(case.n)].tolist(), "weights": case.weights.tolist(),
        "terminal_weight": peers.FULL.terminal_weight, "controls": "poly1",
        "solver": "boxfddp", "u_bounds": limit,
    }  # fmt: skip
    if mode == "solve":
        spec.update(tol=TH_STOP, max_iter=peers.FULL.max_iter, initial=initial)
    else:
        spec["us"] = np.asarray(us, float).tolist()
    return spec


def _box_rung(python, case, mj, N: int, initial: dict, timeout: float) -> tuple[Rung, dict]:
    from lienewton.harness.bench import peer_measure, peers

    out = peer_measure.run_peer(python, _script(), _box_spec(case, N, initial), timeout)
    t = np.asarray(out["t"], float)
    profile = poly1_profile(t, np.asarray(out["tau"], float))
    q, v = np.asarray(out["q"], float), np.asarray(out["v"], float)
    a = peers._measure(case, mj, BOX_FDDP, N, profile, t, q, v[-1], q[-1], grid=N,
                       iterations=out["iterations"], status=out["status"],
                       seconds=float(out["solve_s"]), own_cost=float(out["cost"]))  # fmt: skip
    return Rung(a, _max_torque(profile, case.t_f)), out


def continuous_optimum(case, refine_to: int, progress) -> dict:
    """Our constrained plan refined by knot insertion (module docstring, 2):
    {"estimate", "error", "order", "levels"}."""
    from lienewton.harness.bench import peer_cases
    from lienewton.harness.refine import extrapolate

    obj = _ladder_objective(peer_cases.COARSEST, peer_cases.REFERENCE_NODES)
    x, funs, levels = obj.x0, [], []
    while obj.spline.n_ctrl <= refine_to:
        t0 = time.perf_counter()
        r = _solve_ours(obj, x, tol=LADDER_TOL)
        levels.append((obj.spline.n_ctrl, float(r.fun), r.nit, r.status.name.lower(),
                       time.perf_counter() - t0))  # fmt: skip
        progress(f"limits: two_link refinement, {levels[-1][0]} control points: J = {r.fun}")
        if r.success:
            funs.append(float(r.fun))
        spline, C = obj.spline.halve_spans(obj.control_points(r.x))
        obj = _ladder_objective(spline.n_ctrl, peer_cases.REFERENCE_NODES)
        x = obj.parameters(C)
    est, err, order = extrapolate(funs)
    return {"estimate": est, "error": err, "order": order, "levels": levels}


def _rung_row(case: str, rung: Rung, quantity: str = "solve", note: str = "") -> Row:
    """A ladder rung's row (its answer re-costed, :mod:`lienewton.harness.bench.peers`)."""
    a = rung.answer
    text = (f"|J − J*|/J* = {a.rel:.2e}; max |τ| {rung.max_torque:.4g} N·m (limit "
            f"{TWO_LINK_LIMIT:g}); end error {a.end_error:.1e}; replay error plan "
            f"{a.replay_plan:.1e}, end {a.replay_end:.1e}; own cost {a.own_cost:.8g}")
    return Row(SECTION, case, a.method, quantity, a.seconds, x=a.resolution,
               repeats=a.repeats, iterations=a.iterations, cost=a.J, status=a.status,
               note="; ".join(n for n in (text, note) if n))  # fmt: skip


def _crocoddyl_case(bench: Bench, s: Settings, quick: bool) -> None:
    from lienewton.harness.bench import peer_cases, peer_measure, peers
    from lienewton.harness.bench.peers import available, peer_python

    name = "two_link"
    add = bench.add
    case = peer_cases.two_link_case()
    mj = case.mj_model()
    python = peer_python()
    why = available(python, "crocoddyl")
    cps = QUICK_LADDER_CONTROL_POINTS if quick else LADDER_CONTROL_POINTS
    Ns = QUICK_CROCODDYL_LADDER if quick else CROCODDYL_LADDER
    refine_to = QUICK_REFINE_CONTROL_POINTS if quick else REFINE_CONTROL_POINTS
    repeats = 1 if quick else peers.FULL.repeats
    timeout = peers.QUICK.timeout if quick else peers.FULL.timeout
    bench.progress("limits: two_link against Crocoddyl BoxFDDP")
    if not why:
        try:  # gravity and the rest of the dynamics, before any timing
            chk = peer_measure.check_dynamics("crocoddyl", python, peers.SCRIPTS["crocoddyl"],
                                              case.peer_model, case.joints, mj, case.q0,
                                              case.qf, case.armature)  # fmt: skip
            peer_measure.require_dynamics(chk)
        except peer_measure.PeerError as e:
            add(Row(SECTION, name, "crocoddyl", "dynamics_check", status="refused", met=False,
                    note=str(e)))  # fmt: skip
            why = f"refused: {e}"
        else:
            add(Row(SECTION, name, "crocoddyl", "dynamics_check", ratio=chk.rel_error,
                    status="passed", met=True, target=f"<= {peer_measure.CHECK_TOL:g}",
                    note=f"{chk.note()}; {peers._versions(chk.versions)}"))  # fmt: skip
    opt = continuous_optimum(case, refine_to, bench.progress)
    J_star = opt["estimate"]
    levels = "; ".join(f"{c}: {J:.10g} ({it} it, {st})" for c, J, it, st, _ in opt["levels"])
    add(Row(SECTION, name, "continuous optimum", "estimate", cost=J_star,
            note=f"ours with |u| ≤ {TWO_LINK_LIMIT:g} refined by knot insertion, Richardson: "
            f"error estimate {opt['error']}, order {opt['order']}; levels {levels}"))
    # our ladder
    obj9 = _ladder_objective(peer_cases.COARSEST, peer_cases.LADDER_NODES)
    x9 = obj9.x0

    def our_rung(m):
        rung, _ = _ours_rung(case, mj, *_inserted(obj9, x9, m, peer_cases.LADDER_NODES))
        rung.answer.rel = abs(rung.answer.J - J_star) / abs(J_star)
        bench.progress(f"limits: ours at {m}: J = {rung.answer.J:.10g} "
                       f"({rung.answer.rel:.1e}), {rung.answer.seconds:.3g} s")  # fmt: skip
        add(_rung_row(name, rung))
        return rung

    tried, hit = peers.climb(cps, our_rung, lambda r: peers._reached(r.answer))
    ours_rung, ours_hit = (hit or tried[-1]), hit is not None
    ours_at = _inserted(obj9, x9, ours_rung.answer.resolution, peer_cases.LADDER_NODES)
    if why:
        add(Row(SECTION, name, BOX_FDDP, "solve", status="not installed", note=why))
        return
    initial = case.initial()
    _gravity_rows(bench, python, case, mj, ours_at, max(Ns), timeout)

    def box_rung(N):
        rung, out = _box_rung(python, case, mj, N, initial, timeout)
        rung.answer.rel = abs(rung.answer.J - J_star) / abs(J_star)
        bench.progress(f"limits: {BOX_FDDP} N={N}: J = {rung.answer.J:.10g} "
                       f"({rung.answer.rel:.1e}), {rung.answer.seconds:.3g} s, "
                       f"{rung.answer.iterations} it, {rung.answer.status}")  # fmt: skip
        add(_rung_row(name, rung, note=peers._versions(out["versions"])))
        return rung

    def failed(N, e):
        add(Row(SECTION, name, BOX_FDDP, "solve", x=N, status="failed", note=str(e)))

    box_tried, box_hit = peers.climb(Ns, box_rung, lambda r: peers._reached(r.answer), failed)
    if not box_tried:
        return
    box_rung = box_hit or box_tried[-1]
    # paired timing at the chosen rungs: one solve of each per round
    obj, x0 = ours_at
    times = {OURS: [], BOX_FDDP: []}
    for k in range(repeats):
        bench.progress(f"limits: paired timing, round {k + 1} of {repeats}")
        t0 = time.perf_counter()
        _solve_ours(obj, x0, tol=LADDER_TOL)
        times[OURS].append(time.perf_counter() - t0)
        times[BOX_FDDP].append(_box_rung(python, case, mj, box_rung.answer.resolution,
                                         initial, timeout)[0].answer.seconds)  # fmt: skip
    for rung, label in ((ours_rung, OURS), (box_rung, BOX_FDDP)):
        rung.answer.seconds = float(np.median(times[label]))
        rung.answer.repeats = len(times[label])
    for rung, hit_it in ((ours_rung, ours_hit), (box_rung, box_hit is not None)):
        note = (f"reached {peers.ACCURACY:g} of J*" if hit_it else
                f"did not reach {peers.ACCURACY:g} of J* within the ladder (finest: "
                f"{rung.answer.rel:.1e})")  # fmt: skip
        add(_rung_row(name, rung, "solve at equal accuracy", note))
    fields = dict(baseline=BOX_FDDP, x=box_rung.answer.resolution)
    if not ours_hit:
        fields["note"] = f"ours did not reach {peers.ACCURACY:g} of J*: no ratio"
    else:
        ratio = ours_rung.answer.seconds / box_rung.answer.seconds
        fields.update(ratio=ratio, bound="" if box_hit else "≤", target="<= 0.5",
                      met=ratio <= 0.5,
                      note=f"ours at {ours_rung.answer.resolution} control points per "
                      f"joint ({peer_cases.LADDER_NODES} nodes per span), BoxFDDP at N = "
                      f"{box_rung.answer.resolution} (PolyOne, RK4, th_stop {TH_STOP:g}); "
                      f"paired medians of {repeats} rounds")  # fmt: skip
    add(Row(SECTION, name, f"{OURS} / {BOX_FDDP}", "ratio solve at equal accuracy", **fields))


def _gravity_rows(bench: Bench, python, case, mj, ours_at, N: int, timeout: float) -> None:
    """Crocoddyl's rollout and cost of our plan (module docstring, 2): our torques as
    PolyOne parameters on N intervals, rolled out by its RK4 and by MuJoCo's on the same N
    steps (the same stage times and torques, so only the dynamics differ), and its running
    cost against ours of the same piecewise-linear profile."""
    from lienewton import solvers
    from lienewton.harness.bench import peer_measure

    obj, x0 = ours_at
    r = solvers.minimize(obj, method="newton", x0=x0, tol=LADDER_TOL)
    t = np.linspace(0.0, case.t_f, N + 1)
    dt = t[1] - t[0]
    params = np.hstack([obj.torques(r.x, t[:-1]), obj.torques(r.x, t[:-1] + 0.5 * dt)])
    out = peer_measure.run_peer(python, _script(),
                                _box_spec(case, N, None, mode="cost", us=params), timeout)
    profile = poly1_profile(t, params)
    _, Q, V = peer_measure.replay(mj, profile, case.q0, np.zeros(case.n), case.t_f, N)
    mujoco_end = np.r_[Q[-1], V[-1]]
    croc_end = np.r_[out["q_end"], out["v_end"]]
    gap = float(np.abs(croc_end - mujoco_end).max())
    ours_J = peer_measure.cost(profile, case.weights, case.t_f)
    rel = abs(out["running_cost"] - ours_J) / abs(ours_J)
    where = (f"our plan at {obj.spline.n_ctrl} control points, its torques as PolyOne "
             f"parameters on N = {N}")
    bench.add(Row(SECTION, "two_link", "crocoddyl", "rollout of our plan", ratio=gap, x=N,
                  status="passed" if gap <= ROLLOUT_TOL else "failed",
                  met=gap <= ROLLOUT_TOL, target=f"<= {ROLLOUT_TOL:g}",
                  note=f"max |x_N(Crocoddyl's RK4) − x_N(MuJoCo's RK4)| (rad, rad/s) of "
                  f"{where}: the same stages and torques, so gravity and the rest of the "
                  f"dynamics are applied alike; both end {out['end_error']:.1e} from the "
                  f"goal (the sampled torques, open loop)"))  # fmt: skip
    bench.add(Row(SECTION, "two_link", "crocoddyl", "cost of our plan", ratio=rel, x=N,
                  cost=out["running_cost"], status="passed" if rel <= 1e-9 else "failed",
                  met=rel <= 1e-9, target="<= 1e-09",
                  note=f"|Crocoddyl's running cost − ours| / ours of {where} (ours "
                  f"{ours_J:.10g} on the fine grid; its RK4 integrates the quadratic "
                  f"exactly); terminal cost {out['terminal_cost']:.3g}"))  # fmt: skip
