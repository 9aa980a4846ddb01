"""The bench's peer and command: CasADi computes what we compute, and `lienewton bench --quick`
writes a report whose contents are checked (not its timings: those live in the report)."""

from __future__ import annotations

import csv
import math
import os

import numpy as np
import pytest
from ci_require import require
from hypothesis import HealthCheck, given, settings

from lienewton import models
from lienewton.dynamics import fast
from lienewton.dynamics.build import build
from lienewton.harness.bench import casadi_peer
from lienewton.harness.cli.app import main
from lienewton.models.problem import load_problem
from randmodels import model_and_states

ca = require("casadi", "casadi")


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
    built = build(load_problem(name))
    obj = built.objective
    t = obj.quad.t
    sample = casadi_peer._closed_sample(ca, built)
    q = obj.joint_states(obj.x0, t)[0]
    y, yd, ydd = obj.trajectory(obj.x0, t)
    dep = built.loop.dependent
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
    built = build(load_problem(name))
    obj = built.objective
    vals = []
    for mapped in (False, True):
        nlp, lbx, ubx, start, ng = casadi_peer.build_nlp(built, mapped=mapped)
        f = ca.Function("f", [nlp["x"]], [nlp["f"], ca.gradient(nlp["f"], nlp["x"]), nlp["g"]])
        vals.append([np.asarray(v).ravel() for v in f(start)])
        assert lbx.shape == ubx.shape == start.shape
    for a, b in zip(*vals, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    assert vals[0][0][0] == pytest.approx(obj.fun(obj.x0), rel=1e-12)
    if name == "closed_chain":  # the start closes the loops at every node
        assert np.abs(vals[0][2]).max() < 1e-12


def test_ipopt_reaches_our_newton_cost_on_the_two_link():
    from lienewton import solvers

    built = build(load_problem("two_link"))
    obj = built.objective
    ours = solvers.minimize(obj, method="newton", tol=1e-2)
    peer = casadi_peer.solve(built)
    assert peer.success, peer.status
    assert peer.cost == pytest.approx(ours.fun, rel=1e-6)
    # the same problem: its optimum is a stationary point of ours
    assert np.linalg.norm(obj.grad(peer.x)[1]) < 1e-2


def test_peer_refuses_what_it_does_not_transcribe():
    built = build(load_problem("rower_ranges"))
    with pytest.raises(models.ProblemError, match="soft ranges|quadratic"):
        casadi_peer.build_nlp(built)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_bench_quick_writes_a_checked_report(tmp_path, capsys, monkeypatch):
    import dataclasses

    from lienewton.harness.bench import sections as benches

    # `bench --quick` caps each finite-difference run at QUICK's 10 s (the CLI takes no
    # budget): the test gives them 1e6 s, so that convergence or the iteration cap ends them
    # (the two-link's converge in 0.1–3.9 s) and which rows say "converged" or "dense not
    # timed" never depends on the machine's load
    monkeypatch.setattr(benches, "QUICK", dataclasses.replace(benches.QUICK, fd_budget=1e6))
    out = tmp_path / "bench"
    assert main(["bench", "--quick", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "bench.csv").open()))
    sections = {r["section"] for r in rows}
    assert sections == {
        "casadi", "pinocchio", "finite_differences", "scaling_control_points",
        "scaling_bodies", "memory", "threads", "peers", "ipopt", "limits", "underactuated",
    }  # fmt: skip
    by = {(r["section"], r["case"], r["method"], r["quantity"]): r for r in rows}
    # the peers' section: our dynamics checked against mj_inverse; without a peer Python the
    # peers' rows say so rather than failing the bench
    assert by[("peers", "two_link", "ours newton", "dynamics_check")]["status"] == "passed"
    if not os.environ.get("LIENEWTON_PEER_PYTHON"):
        peer = by[("peers", "two_link", "crocoddyl fddp rk4", "solve")]
        assert peer["status"] == "not installed"
    # CasADi reached our cost, and each ratio is the quotient of its two medians; the pair
    # is our fastest method at the same J (newton or bfgs: which one is the machine's)
    (pair,) = {r["method"] for r in rows if r["section"] == "casadi" and r["case"] == "two_link"
               and r["method"].endswith(" / casadi ipopt sx") and r["quantity"] == "same_cost"}
    ours = pair.removesuffix(" / casadi ipopt sx")
    assert ours in ("ours newton", "ours bfgs")
    same = by[("casadi", "two_link", pair, "same_cost")]
    assert float(same["ratio"]) <= 1e-6 and same["met"] == "True"
    solve = by[("casadi", "two_link", pair, "ratio solve")]
    paired = "solve (paired with casadi ipopt sx)"
    a = float(by[("casadi", "two_link", ours, paired)]["seconds"])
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
    # the scipy foil keeps our bounds, and fd_newton_f is a foil row
    scipy_row = by[("finite_differences", "two_link", "scipy L-BFGS-B (FD gradient)", "solve")]
    assert scipy_row["status"] == "converged" and "outside the bounds" not in scipy_row["note"]
    assert ("finite_differences", "two_link", "fd_newton_f / newton", "ratio solve") in by
    # Curtis–Powell–Reid grouping: the grouped Hessian is the dense one, with fewer calls
    grouped = by[("finite_differences", "two_link m=16", "fd_newton grouped",
                  "hessian_approximation")]  # fmt: skip
    assert "gradient calls" in grouped["note"]
    assert ("finite_differences", "two_link m=16", "fd_newton grouped / fd_newton dense",
            "ratio solve") in by  # fmt: skip
    # both thread settings, idle and loaded; the busy loops are gone afterwards
    for load in ("idle", "loaded"):
        key = ("threads", "two_link", "ours threads=1", f"eval_grad_hess {load}")
        assert float(by[key]["seconds"]) > 0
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


def test_busy_loops_run_for_the_block_and_are_stopped():
    from lienewton.harness.bench.scaling import busy_loops

    with busy_loops(2) as procs:
        assert len(procs) == 2 and all(p.poll() is None for p in procs)
    assert all(p.poll() is not None for p in procs)


def _stored_run(folder, machine, number, when, ratios):
    """A pytest-benchmark JSON as --benchmark-autosave writes it, with ``ratios``:
    {name: (ratio, better)}."""
    import json

    path = folder / machine / f"{number:04d}_abc_{when}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({
        "machine_info": {"node": machine},
        "commit_info": {"id": "0123456789abcdef", "dirty": False},
        "datetime": when,
        "benchmarks": [
            {"name": name, "fullname": f"tests/bench/t.py::{name}", "group": "g",
             "stats": {"median": 1.0},
             "extra_info": {"baseline": "test_peer", "ratio": r, "better": better}}
            for name, (r, better) in ratios.items()
        ] + [{"name": "test_peer", "fullname": "tests/bench/t.py::test_peer", "group": "g",
              "stats": {"median": 1.0}, "extra_info": {}}],
    }))  # fmt: skip


def test_bench_history_flags_a_ratio_that_worsened(tmp_path, capsys):
    from lienewton.harness.bench import history as bench_history

    # two machines: runs are ordered by date across them, not by file number
    _stored_run(tmp_path, "m1", 1, "2026-01-01T00:00:00", {"test_ours_a": (0.50, "lower"),
                                                           "test_fd_b": (10.0, "higher")})
    _stored_run(tmp_path, "m2", 1, "2026-01-02T00:00:00", {"test_ours_a": (0.60, "lower"),
                                                           "test_fd_b": (7.0, "higher")})
    _stored_run(tmp_path, "m1", 2, "2026-01-03T00:00:00", {"test_ours_a": (0.70, "lower"),
                                                           "test_fd_b": (8.0, "higher")})
    runs = bench_history.load_runs(tmp_path)
    assert [r.machine for r in runs] == ["m1", "m2", "m1"]
    rows = bench_history.history(runs, 0.25, "first")
    got = {(r.run.datetime[8:10], r.key.split("::")[1].split(" ")[0]): r for r in rows}
    # hand-computed: against the first run, ours 0.5 → 0.6 is +20 %, → 0.7 is +40 % (worse);
    # the foil 10 → 7 is 30 % worse for us, 10 → 8 is 20 %
    assert got["02", "test_ours_a"].change == pytest.approx(0.2)
    assert not got["02", "test_ours_a"].worse
    assert got["03", "test_ours_a"].change == pytest.approx(0.4) and got["03", "test_ours_a"].worse
    assert got["02", "test_fd_b"].change == pytest.approx(0.3) and got["02", "test_fd_b"].worse
    assert got["03", "test_fd_b"].change == pytest.approx(0.2)
    assert not got["03", "test_fd_b"].worse
    assert got["01", "test_ours_a"].change is None  # the first run is the reference
    # against the previous run: 0.6 → 0.7 is +16.7 %, 7 → 8 is an improvement
    prev = {(r.run.datetime[8:10], r.key.split("::")[1].split(" ")[0]): r
            for r in bench_history.history(runs, 0.25, "previous")}  # fmt: skip
    assert prev["03", "test_ours_a"].change == pytest.approx(0.1 / 0.6)
    assert prev["03", "test_fd_b"].change == pytest.approx(-1 / 7)
    # the command: exit 1 when the latest run has a worse ratio, 0 under a looser threshold
    capsys.readouterr()
    assert main(["bench-history", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert out.count("WORSE") == 2 and "test_ours_a / test_peer" in out
    assert main(["bench-history", str(tmp_path), "--threshold", "0.5"]) == 0
    assert main(["bench-history", str(tmp_path), "--against", "previous"]) == 0


def test_bench_history_names_what_it_expected(tmp_path, capsys):
    assert main(["bench-history", str(tmp_path)]) == 2
    assert "expected pytest-benchmark runs" in capsys.readouterr().err
    bad = tmp_path / "m" / "0001_x.json"
    bad.parent.mkdir()
    bad.write_text("{}")
    assert main(["bench-history", str(tmp_path)]) == 2
    assert "expected a pytest-benchmark JSON with a 'benchmarks' list" in capsys.readouterr().err


def test_stored_runs_carry_the_ratios(tmp_path):
    """The conftest hook puts each benchmark's ratio to its baseline into the stored JSON."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "bench_conftest", Path(__file__).parent / "bench" / "conftest.py"
    )
    conftest = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(conftest)
    out = {"benchmarks": [
        {"name": "test_peer", "group": "g", "stats": {"median": 2.0}, "extra_info": {}},
        {"name": "test_ours", "group": "g", "stats": {"median": 0.5},
         "extra_info": {"baseline": "test_peer"}},
        {"name": "test_fd", "group": "g", "stats": {"median": 8.0},
         "extra_info": {"baseline": "test_ours"}},
        {"name": "test_orphan", "group": "g", "stats": {"median": 1.0},
         "extra_info": {"baseline": "test_deselected"}},
    ]}  # fmt: skip
    conftest.pytest_benchmark_update_json(None, [], out)
    info = {b["name"]: b["extra_info"] for b in out["benchmarks"]}
    assert info["test_ours"] == {"baseline": "test_peer", "ratio": 0.25, "better": "lower"}
    assert info["test_fd"] == {"baseline": "test_ours", "ratio": 16.0, "better": "higher"}
    assert "ratio" not in info["test_orphan"] and "ratio" not in info["test_peer"]


def test_grouping_rows_when_the_dense_hessian_exceeds_the_budget():
    """Beyond the budget the dense FD Hessian is not timed (a row says why) and the capped
    FD solves give lower bounds; the grouped approximation is still timed."""
    import dataclasses

    from lienewton.harness.bench import sections as bench

    s = dataclasses.replace(bench.QUICK, fd_cases=(), fd_budget=1e-9)
    b = bench.Bench(progress=lambda m: None)
    bench.bench_finite_differences(b, s)
    by = {(r.method, r.quantity): r for r in b.rows}
    assert "not timed" in by["fd_newton dense", "hessian_approximation"].note
    assert by["fd_newton grouped", "hessian_approximation"].seconds > 0
    assert ("fd_newton grouped / fd_newton dense", "ratio hessian_approximation") not in by
    ratio = by["fd_newton dense / newton", "ratio solve"]
    assert ratio.bound == "≥" and "budget" in ratio.note
    # both capped: no ratio rather than a meaningless one
    assert math.isnan(by["fd_newton grouped / fd_newton dense", "ratio solve"].ratio)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_cold_runs_and_the_compiled_library_give_the_same_answers(tmp_path):
    """The casadi section's fresh-process runs (here with the warm numba cache: the
    mechanics, not the compile) and a solver loaded from a compiled library reach the J of
    the in-process solves, both sides agreeing to 1e-8 at their chosen tolerances."""
    from lienewton.harness.bench import casadi_rows as bench_casadi
    from lienewton.harness.bench.rows import solve

    built = build(load_problem("two_link"), threads=1)
    warm = solve(built.objective, "newton", tol=bench_casadi.OURS_TOL)
    args = ("two_link", "newton", bench_casadi.OURS_TOL)
    ours = bench_casadi.cold_run(bench_casadi._OURS_COLD, args)
    assert ours["status"] == "converged" and ours["wall"] > 0
    assert ours["cost"] == pytest.approx(warm.fun, rel=1e-12)
    peer = bench_casadi.peer_cold("two_link", "sx", casadi_peer.IPOPT_TOL)
    assert abs(peer["cost"] - warm.fun) <= bench_casadi.SAME_J * abs(peer["cost"])
    if bench_casadi.c_compiler() is None:
        pytest.skip("no C compiler")
    library = tmp_path / "two_link.so"
    first = casadi_peer.solve(built, codegen=True, library=library)
    again = casadi_peer.solve(built, codegen=True, library=library)
    assert first.compiled and not again.compiled and library.exists()
    assert again.cost == pytest.approx(first.cost, rel=1e-12)
    assert abs(again.cost - warm.fun) <= bench_casadi.SAME_J * abs(again.cost)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_one_newton_iteration_per_side_needs_no_budget():
    """The per-iteration rows of the grouping case: the first iteration from x0 on each side,
    run to its end whatever the budget, and the ratio to ours; dense only where its Hessian
    fits the budget."""
    import dataclasses

    from lienewton.harness.bench import sections as bench

    # fd_budget 1e6 s (QUICK's is 10): whether the dense Hessian is timed (2n gradient calls
    # within the budget) and how the solves end never depend on the machine's load
    s = dataclasses.replace(bench.QUICK, fd_cases=(), cpr_control_points=(64,), fd_budget=1e6)
    b = bench.Bench(progress=lambda m: None)
    bench.bench_finite_differences(b, s)
    by = {(r.method, r.quantity): r for r in b.rows}
    for label in ("newton", "fd_newton dense", "fd_newton grouped"):
        row = by[label, "newton_iteration"]
        assert row.iterations == 1 and row.seconds > 0
    ratio = by["fd_newton dense / newton", "ratio newton_iteration"]
    assert ratio.ratio == pytest.approx(
        by["fd_newton dense", "newton_iteration"].seconds / by["newton", "newton_iteration"].seconds
    )
    assert ratio.target == ">= 10" and ratio.met == (ratio.ratio >= 10)
    assert by["fd_newton dense / newton", "ratio solve"].target == ""


def test_bench_history_names_the_stored_runs_it_does_not_show(tmp_path, capsys):
    """A stored run without a ratio beside runs with one is said, not dropped unseen."""
    _stored_run(tmp_path, "m1", 1, "2026-01-01T00:00:00", {"test_ours_a": (0.50, "lower")})
    _stored_run(tmp_path, "m1", 2, "2026-01-02T00:00:00", {})
    code = main(["bench-history", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    assert ("note: 1 stored run carried no ratio and is not shown: "
            "m1/0002_abc_2026-01-02T00:00:00.json") in out
    assert out.rstrip().endswith("1 runs, 1 ratios; latest run no ratio worsened beyond the "
                                 "threshold")
