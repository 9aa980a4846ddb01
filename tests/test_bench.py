"""The bench's peer and command: CasADi computes what we compute, and `lienewton bench --quick`
writes a report whose contents are checked (not its timings: those live in the report)."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

import models
from dynamics import fast
from harness import casadi_peer
from harness.cli import main
from models.problem import build, load_problem
from randmodels import model_and_states

ca = pytest.importorskip("casadi")


def _sx_inverse_dynamics(model):
    q, qd, qdd = (ca.SX.sym(s, model.n) for s in ("q", "qd", "qdd"))
    return ca.Function("id", [q, qd, qdd], [casadi_peer.inverse_dynamics_sx(ca, model, q, qd, qdd)])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(model_and_states(max_T=3))
def test_symbolic_inverse_dynamics_equals_ours_on_random_trees(case):
    xml, n, (q, qd, qdd) = case
    model = models.load_mjcf(xml)
    f = _sx_inverse_dynamics(model)
    ours = fast.inverse_dynamics(model, q, qd, qdd)
    for t in range(q.shape[0]):
        sym = np.asarray(f(q[t], qd[t], qdd[t])).ravel()
        np.testing.assert_allclose(sym, ours[t], rtol=1e-10, atol=1e-10 * (1 + np.abs(ours).max()))


@pytest.mark.parametrize("name", ["closed_chain", "rower"])
def test_symbolic_closed_chain_sample_gives_our_torques(name):
    """The reduced-system equations written symbolically (loop Jacobians by AD, the split
    in closed form) give u of our stage at every node, with the loops closed."""
    obj = build(load_problem(name))
    t = obj.quad.t
    sample = casadi_peer._closed_sample(ca, obj)
    q = obj.joint_states(obj.x0, t)[0]
    y, yd, ydd = obj.trajectory(obj.x0, t)
    dep = obj.loop.dependent
    u = np.empty((t.size, obj.stage.n_torques))
    for s in range(t.size):
        us, h = sample(y[s], q[s, dep], yd[s], ydd[s])
        u[s] = np.asarray(us).ravel()
        assert np.abs(np.asarray(h)).max() < 1e-12
    ours = obj.torques(obj.x0, t)
    np.testing.assert_allclose(u, ours, rtol=1e-9, atol=1e-9 * np.abs(ours).max())


@pytest.mark.parametrize("name", ["two_link", "closed_chain"])
def test_mapped_and_expanded_transcriptions_agree_with_ours(name):
    """The mapped form (generated code) and the expanded SX graph are the same NLP: the
    same f, ∇f and constraints at the start, and f equals our J there."""
    obj = build(load_problem(name))
    vals = []
    for mapped in (False, True):
        nlp, lbx, ubx, start, ng = casadi_peer.build_nlp(obj, mapped=mapped)
        f = ca.Function("f", [nlp["x"]], [nlp["f"], ca.gradient(nlp["f"], nlp["x"]), nlp["g"]])
        vals.append([np.asarray(v).ravel() for v in f(start)])
        assert lbx.shape == ubx.shape == start.shape
    for a, b in zip(*vals, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    assert vals[0][0][0] == pytest.approx(obj.fun(obj.x0), rel=1e-12)
    if name == "closed_chain":  # the start closes the loops at every node
        assert np.abs(vals[0][2]).max() < 1e-12


def test_ipopt_reaches_our_newton_cost_on_the_two_link():
    import solvers

    obj = build(load_problem("two_link"))
    ours = solvers.minimize(obj, method="newton", tol=1e-2)
    peer = casadi_peer.solve(obj)
    assert peer.success, peer.status
    assert peer.cost == pytest.approx(ours.fun, rel=1e-6)
    # the same problem: its optimum is a stationary point of ours
    assert np.linalg.norm(obj.grad(peer.x)[1]) < 1e-2


def test_peer_refuses_what_it_does_not_transcribe():
    obj = build(load_problem("rower_ranges"))
    with pytest.raises(models.ProblemError, match="soft ranges|quadratic"):
        casadi_peer.build_nlp(obj)


def test_bench_quick_writes_a_checked_report(tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "--quick", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "bench.csv").open()))
    sections = {r["section"] for r in rows}
    assert sections == {
        "casadi", "pinocchio", "finite_differences", "scaling_control_points",
        "scaling_bodies", "memory",
    }  # fmt: skip
    by = {(r["section"], r["case"], r["method"], r["quantity"]): r for r in rows}
    # CasADi reached our cost, and each ratio is the quotient of its two medians
    same = by[("casadi", "two_link", "ours newton / casadi ipopt sx", "same_cost")]
    assert float(same["ratio"]) <= 1e-6 and same["met"] == "True"
    solve = by[("casadi", "two_link", "ours newton / casadi ipopt sx", "ratio solve")]
    paired = "solve (paired with casadi ipopt sx)"
    a = float(by[("casadi", "two_link", "ours newton", paired)]["seconds"])
    b = float(by[("casadi", "two_link", "casadi ipopt sx", "solve")]["seconds"])
    assert float(solve["ratio"]) == pytest.approx(a / b, rel=1e-12)
    # every judged row carries a target and a verdict; timings are positive and finite
    for r in rows:
        if r["seconds"]:
            assert 0 < float(r["seconds"]) < math.inf
        if r["target"]:
            assert r["met"] in ("True", "False")
    slope = by[("scaling_control_points", "two_link", "ours newton", "loglog_slope")]
    assert slope["target"] == "<= 1.1" and math.isfinite(float(slope["ratio"]))
    mem = by[("memory", "rower", "ours newton", "peak_rss_mib")]
    assert float(mem["ratio"]) > 10  # MiB: the interpreter and numpy alone exceed it
    summary = (out / "summary.md").read_text()
    assert "nproc" in summary and "cpu" in summary
    assert "## CasADi + IPOPT on the same transcription" in summary
    for png in ("scaling_control_points.png", "scaling_bodies.png", "pinocchio.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # an existing folder is not overwritten without --force
    capsys.readouterr()
    assert main(["bench", "--quick", "--out", str(out), "--section", "memory"]) == 2
    assert "already exists" in capsys.readouterr().err
