"""Under-actuated swing-ups solved (issue 24, slow tier): against an independent CasADi +
IPOPT transcription, under refinement, in MuJoCo's replay, with several starts.

* **Independent solves**: tests/swingup_peer.py writes the dynamics from the Lagrangian by
  CasADi's AD (checked here against ``mj_inverse``), the same C1 spline (scipy's basis),
  τ_passive = 0 at the same 2 Gauss–Legendre points per span and the cost at the same 10
  per span; from the same straight-line start, J agrees to 1e-6 relative.  Where our
  Newton reaches another local minimum than IPOPT (the acrobot), the peer started at
  Newton's plan stays there: the same NLP has that minimum too.
* **Convergence**: the passive torque on a 10× finer grid falls as the spans double (its
  observed order printed); the cart-pole's windowed replay at 2 ms is within 1e-3 as
  shipped; the acrobot's transcription defect (a clamp-free replay) falls with the spans.
* **Refinement**: the table (m, J, gap to J*) of each swing-up, by knot insertion.
* **Multi-start**: ``--starts`` with the passive rows (and the force limits): every
  counted minimum is feasible.
"""

from __future__ import annotations

import importlib.metadata
import math

import mujoco
import numpy as np
import pytest
from ci_require import require

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness import multistart
from lienewton.harness.bench import peer_measure
from lienewton.harness.bench import swingup_rows as sr
from lienewton.harness.refine import halved_objective, refine
from lienewton.harness.validation import passive as pas
from lienewton.harness.validation.validate import validate
from lienewton.models.problem import load_problem
from lienewton.solvers import augmented_lagrangian as al

pytestmark = pytest.mark.slow


def _require_dm_control() -> None:
    try:
        importlib.metadata.distribution("dm-control")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("dm-control is not installed (pip install -e '.[robots]')")


def _peer():
    require("casadi", "casadi")
    import swingup_peer

    return swingup_peer


def _mj(built) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(built.problem.mjcf)


def _order(values) -> list[float]:
    return [math.log2(a / b) for a, b in zip(values[:-1], values[1:], strict=True)]


# -- the independent transcription --------------------------------------------------------


@pytest.mark.parametrize("name", ["cartpole", "acrobot"])
def test_the_peers_dynamics_are_mujocos(name):
    _require_dm_control()
    peer = _peer()
    built = build(load_problem(name))
    err = peer.check_against_mujoco(_mj(built), np.random.default_rng(0))
    assert err <= 1e-9, err


def test_cartpole_matches_the_casadi_peer_from_the_same_start():
    """The shipped cart-pole (|f| ≤ 1 hard) at 16 spans: our Newton and IPOPT on our
    derivatives against the peer's IPOPT, all from the straight-line start."""
    _require_dm_control()
    peer = _peer()
    built = build(load_problem("cartpole").replace(spans=16, control_points=None))
    obj = built.objective
    ref = peer.solve_swingup(_mj(built), obj.q0, obj.qf, obj.spline.t_f, 16, obj.x0)
    assert ref.status == "Solve_Succeeded"
    for method, kw in (("ipopt", {}), ("newton", {"ctol": 1e-9, "tol": 1e-8})):
        r = solvers.minimize(obj, method=method, **kw)
        assert r.success, r.message
        print(f"cartpole 16 spans: {method} J = {r.fun!r}, peer {ref.J!r}, "
              f"{abs(r.fun - ref.J) / ref.J:.2e} relative")
        assert abs(r.fun - ref.J) <= 1e-6 * ref.J
        assert np.abs(r.x - ref.x).max() <= 1e-3  # the same minimum, control point by point
    between = pas.passive_torque(built, r.x).between
    assert between == pytest.approx(ref.passive_between, rel=1e-3)  # the same 10x grid


def test_acrobot_matches_the_casadi_peer_and_newton_finds_a_minimum_of_the_same_nlp():
    """The shipped acrobot (t_f = 4 s, no force limit) at 16 spans: our IPOPT adapter and the
    peer from the straight-line start; our Newton reaches another local minimum, which the
    peer, started there, keeps (to 1e-6)."""
    _require_dm_control()
    peer = _peer()
    built = build(load_problem("acrobot").replace(spans=16, control_points=None))
    obj, m = built.objective, _mj(built)
    args = (m, obj.q0, obj.qf, obj.spline.t_f, 16)
    ref = peer.solve_swingup(*args, obj.x0, force_limits=False)
    assert ref.status == "Solve_Succeeded"
    r = solvers.minimize(obj, method="ipopt")
    assert r.success and abs(r.fun - ref.J) <= 1e-6 * ref.J, (r.fun, ref.J)
    n = solvers.minimize(obj, method="newton", ctol=1e-9, tol=1e-8)
    assert n.success, n.message
    again = peer.solve_swingup(*args, n.x, force_limits=False)
    print(f"acrobot 16 spans: ipopt J = {r.fun!r}, peer {ref.J!r}; newton J = {n.fun!r}, "
          f"peer from newton's plan {again.J!r}")
    assert again.status == "Solve_Succeeded" and abs(again.J - n.fun) <= 1e-6 * n.fun


# -- convergence -------------------------------------------------------------------------


def test_cartpole_passive_torque_falls_as_the_spans_double_and_the_shipped_one_passes():
    _require_dm_control()
    base = load_problem("cartpole")
    between, defects = [], []
    built, x = build(base.replace(spans=8, control_points=None)), None
    m = sr.replay_model(built)
    for _ in range(4):  # 8, 16, 32, 64 spans by knot insertion
        r = solvers.minimize(built.objective, method="ipopt", x0=x)
        assert r.success, r.message
        between.append(pas.passive_torque(built, r.x).between)
        obj = built.objective
        A = built.model.actuator_moments
        prof = peer_measure.Profile(np.array([0.0, obj.spline.t_f]), "smooth",
                                    fn=lambda t, o=obj, xx=r.x, a=A: o.torques(xx, t) @ a)
        q, qd, _ = obj.joint_states(r.x, sr.window_times(obj.spline.t_f))
        defects.append(sr.windowed_defect(m, prof, obj.spline.t_f, q, qd))
        built, x = halved_objective(built, r.x)
    print("cartpole passive torque between the points, 8-64 spans:", between,
          "orders", _order(between), "; windowed defects", defects, "orders", _order(defects))
    assert all(b < 0.6 * a for a, b in zip(between[:-1], between[1:], strict=True))
    assert _order(between)[-1] >= 1.5 and _order(defects)[-1] >= 1.5
    # the shipped problem (32 spans): PASS, decided by the windowed replay within 1e-3
    shipped = build(base)
    r = solvers.minimize(shipped.objective, method="newton", tol=1e-6, criterion="relative")
    assert r.success, r.message
    v = validate(shipped, r.x)
    print("\n".join(v.lines()))
    assert v.verdict == "pass" and v.decided_by == "windowed", v.verdict_line()
    assert v.windowed.window_defect <= 1e-3
    assert any(line.startswith("passive torque between the collocation points") for line in
               v.notes)  # fmt: skip


def test_acrobot_defect_falls_with_the_spans_and_its_plan_exceeds_the_motor():
    """The acrobot by knot insertion from 32 spans (Newton): the passive torque between the
    points and the transcription's defect (a windowed replay of the planned joint torques,
    which the motor's ctrlrange does not clamp) fall; the shipped plan needs more than the
    motor's ±1 (gear 2: ±2 N·m), so MuJoCo's own replay clamps it and the verdict says so."""
    _require_dm_control()
    base = load_problem("acrobot")
    built, x = build(base.replace(spans=32, control_points=None)), None
    m = sr.replay_model(built)
    between, defects, Js = [], [], []
    for _ in range(3):  # 32, 64, 128 spans
        r = solvers.minimize(built.objective, method="newton", x0=x, max_iter=5000)
        assert r.success, r.message
        obj = built.objective
        A = built.model.actuator_moments
        prof = peer_measure.Profile(np.array([0.0, obj.spline.t_f]), "smooth",
                                    fn=lambda t, o=obj, xx=r.x, a=A: o.torques(xx, t) @ a)
        q, qd, _ = obj.joint_states(r.x, sr.window_times(obj.spline.t_f))
        defects.append(sr.windowed_defect(m, prof, obj.spline.t_f, q, qd))
        between.append(pas.passive_torque(built, r.x).between)
        Js.append(r.fun)
        last = (built, r)
        built, x = halved_objective(built, r.x)
    print("acrobot 32-128 spans: J", Js, "passive between", between, "orders",
          _order(between), "; defects", defects, "orders", _order(defects))
    assert between[-1] < between[0] and defects[-1] < defects[0]
    built, r = last
    v = validate(built, r.x, tracking=False)
    print(v.verdict_line())
    assert v.verdict == "fail" and any("clamped" in c.name and not c.passed
                                       for c in v.criteria)  # fmt: skip


# -- refinement and starts --------------------------------------------------------------------


@pytest.mark.parametrize(("name", "spans", "method", "levels"),
                         [("cartpole", 16, "ipopt", 3), ("acrobot", 64, "newton", 2)])
def test_refinement_tables(name, spans, method, levels):
    """(m, J, gap to J*) per level; the cart-pole's levels fall and give an order.  The
    acrobot by Newton stops at 128 spans: from there its 256-span level leaves the warm
    start (the next two tests)."""
    _require_dm_control()
    ref = refine(load_problem(name).replace(spans=spans, control_points=None), rtol=1e-6,
                 method=method, tol=1e-9, max_levels=levels, max_iter=5000)  # fmt: skip
    print("\n".join(ref.lines()))
    for i, lv in enumerate(ref.levels):
        print(f"{name}: m = {lv.control_points}, spans {lv.spans}, J = {lv.fun:.10g}, gap "
              f"{ref.gap(i)}")
    assert len(ref.levels) == levels
    assert all(lv.status == "converged" for lv in ref.levels)
    if name == "cartpole":
        funs = [lv.fun for lv in ref.levels]
        assert funs == sorted(funs, reverse=True) and ref.order is not None


@pytest.fixture(scope="module")
def acrobot_256():
    """The shipped acrobot (128 spans) solved by Newton, and the 256-span problem with the
    knot-inserted plan (the same motion: its passive torque at the new collocation points
    is the 128-span plan's defect)."""
    _require_dm_control()
    built = build(load_problem("acrobot"))
    r = solvers.minimize(built.objective, method="newton", tol=1e-9, max_iter=5000)
    assert r.success, r.message
    fine, x = halved_objective(built, r.x)
    return r, fine, x


@pytest.mark.timeout(900)  # 128 spans at tol 1e-9 (the fixture), then 256 twice
def test_acrobot_256_spans_by_ipopt_and_newton_stays_there(acrobot_256):
    """At 256 spans, IPOPT on our derivatives from the knot-inserted 128-span plan converges
    next to it (J within 1e-3 relative), and our Newton started at IPOPT's
    answer stays at the same minimum (J to 1e-6; tol 1e-6, the problem's default)."""
    coarse, fine, x = acrobot_256
    ip = solvers.minimize(fine.objective, method="ipopt", tol=1e-9, x0=x)
    assert ip.success and ip.constraint_violation <= 1e-6, ip.message
    print(f"acrobot 256 spans: ipopt J = {ip.fun!r} ({ip.nit} iterations) from the 128-span "
          f"J = {coarse.fun!r}")
    assert abs(ip.fun - coarse.fun) <= 1e-3 * coarse.fun
    n = solvers.minimize(fine.objective, method="newton", tol=1e-6, x0=ip.x)
    print(f"newton from ipopt's plan: {n.status.name} J = {n.fun!r}, {n.nit} iterations, "
          f"{n.outer_iterations} outer; {n.detail}")
    assert n.success and abs(n.fun - ip.fun) <= 1e-6 * ip.fun


@pytest.mark.timeout(900)
def test_acrobot_256_spans_newton_from_the_knot_inserted_plan(acrobot_256):
    """Newton's augmented Lagrangian from the knot-inserted 128-span plan at 256 spans stays
    at that minimum, as IPOPT does (previous test), with ``warm_start=True`` (as refine
    passes it): Newton's method on the KKT system from the warm start (solvers/kkt_newton.py;
    the plain PHR loop left it for J = 185.70, docs/underactuated.md).
    At tol 1e-6 (the problem's default, as in the previous test) the run converges; at
    tol 1e-9, below this problem's rounding floor of ‖pg_L‖ (about 5e-9 measured), it may
    not converge, but it ends at the same minimum, and a claimed convergence must hold."""
    coarse, fine, x = acrobot_256
    n = solvers.minimize(fine.objective, method="newton", tol=1e-6, max_iter=5000, x0=x,
                         warm_start=True)
    print(f"acrobot 256 spans, newton from the knot-inserted plan: {n.status.name} J = "
          f"{n.fun!r}, {n.nit} iterations, {n.outer_iterations} outer; {n.detail}")
    assert n.success and n.constraint_violation <= 1e-6, n.message
    assert abs(n.fun - coarse.fun) <= 1e-3 * coarse.fun
    tight = solvers.minimize(fine.objective, method="newton", tol=1e-9, max_iter=5000, x0=x,
                             warm_start=True)
    print(f"at tol 1e-9: {tight.status.name} J = {tight.fun!r}, |pgL| {tight.grad_norm:.3e}; "
          f"{tight.detail}")
    assert abs(tight.fun - n.fun) <= 1e-6 * n.fun
    if tight.success:
        assert tight.grad_norm <= 1e-9 and tight.constraint_violation <= 1e-6


def test_starts_find_feasible_minima_with_the_passive_rows():
    _require_dm_control()
    built = build(load_problem("cartpole").replace(spans=16, control_points=None))
    ms = multistart.multistart(built, "ipopt", 4, seed=0)
    print("\n".join(ms.lines()))
    assert ms.converged
    for run in ms.runs:
        if run.minimum is not None:
            assert run.result.constraint_violation <= 1e-6


def test_the_infeasibility_checks_phi_stop_changes_its_cost_not_the_run(monkeypatch):
    """The cart-pole as shipped (``newton`` at minimize's default tol) runs the augmented
    Lagrangian's infeasibility check from outer iteration 4, where its violation stalled
    over three penalty increases from ρ = 10. Ending that check once φ has fallen by
    RESTORATION_FALL, as well as once the max violation has fallen by τ, gives the same run
    (the check decides only whether x^k is a stationary point of φ, and the loop goes on
    from x^k) in fewer iterations of the check, and the run's counts differ by exactly the
    check's."""
    _require_dm_control()
    obj = build(load_problem("cartpole")).objective
    real = al.restore
    checks, runs = {}, {}
    for phi_stop in (True, False):

        def restore(*args, phi_stop=phi_stop, **kwargs):
            checks[phi_stop] = real(*args, **kwargs, phi_stop=phi_stop)
            return checks[phi_stop]

        monkeypatch.setattr(al, "restore", restore)
        runs[phi_stop] = solvers.minimize(obj, "newton")
    fast, slow = checks[True], checks[False]
    print(f"cart-pole's check: {fast.nit} iterations with the φ stop (φ to "
          f"{fast.phi_fraction:.3g}), {slow.nit} without (φ to {slow.phi_fraction:.3g})")
    assert not fast.stationary and not slow.stationary
    assert fast.phi_fraction <= 1 - al.RESTORATION_FALL and fast.nit < slow.nit
    assert fast.nhev < slow.nhev
    a, b = runs[True], runs[False]
    assert a.success and b.success
    np.testing.assert_array_equal(a.x, b.x)
    assert (a.fun, a.nit, a.outer_iterations) == (b.fun, b.nit, b.outer_iterations)
    assert a.nhev - fast.nhev == b.nhev - slow.nhev and a.nfev - fast.nfev == b.nfev - slow.nfev
