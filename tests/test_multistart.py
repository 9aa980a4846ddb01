"""Multi-start (harness.multistart): the starts, the distinctness rule, the kept result, and
the commands that use it (``solve --starts``, ``report``, sweeps with ``starts``).

The Panda of ``models/robots/panda_urdf.toml`` (example-robot-data's URDF; robosuite-models
ships no Panda) is the arm with local minima: from the problem's own guess Newton converges
to a minimum more than 40 % above the one other starts find (J = 470.8 against 209.3 with
its URDF limits soft, 602.6 against 382.8 with its velocity limits hard).  No J is pinned
here: every J the tests compare is recomputed by the objective at the returned control
points, every single start checked against a plain ``solvers.minimize`` from the same point,
and every command's output against the in-process multi-start.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness import multistart as ms
from lienewton.harness.cli import app as cli
from lienewton.harness.cli import common
from lienewton.harness.sweep import runner
from lienewton.harness.sweep import spec as sweep_spec
from lienewton.models.errors import ProblemError
from lienewton.models.problem import load_problem
from lienewton.solvers.result import Status

ROOT = Path(__file__).resolve().parents[1]
PANDA = ROOT / "models" / "robots" / "panda_urdf.toml"


def _main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def panda():

    return build(load_problem(PANDA))


@pytest.fixture(scope="module")
def two_link():
    return build(load_problem("two_link"))


# BFGS takes about 8x Newton's time on the Panda (40-50 s for 8 starts on 2 busy cores);
# Newton's 8 starts take 3-4 s: both in the slow tier, the two-link's starts in the fast one
@pytest.fixture(scope="module", params=[pytest.param("newton", marks=pytest.mark.slow),
                                        pytest.param("bfgs", marks=pytest.mark.slow)])
def panda_8(request, panda):
    return ms.multistart(panda, request.param, 8, 0)


@pytest.fixture(scope="module")
def chain_4():
    """The bundled closed chain, whose own guess leads Newton to 92.43 and three other starts
    to 80.12 (the minimum BFGS finds from the guess; README, closed-chain results)."""
    return ms.multistart(build(load_problem("closed_chain")), "newton", 4, 0)


# --------------------------------------------------------------------------- the Panda


def test_eight_starts_find_the_lower_minimum_and_keep_it(panda, panda_8):
    obj = panda.objective
    found = panda_8
    default = found.runs[0]
    assert default.start.label == "x0" and default.result.success
    assert found.disagree and len(found.minima) >= 2
    best = found.result
    assert best.success and found.converged
    # the kept run is the converged run of lowest J, and its J is the objective's at its x
    done = [r.result.fun for r in found.runs if r.result.success]
    assert best.fun == min(done) == found.minima[0].fun == found.spread[0]
    assert best is found.runs[found.kept].result
    assert math.isclose(obj.fun(best.x), best.fun, rel_tol=1e-12)
    # the default start lands in a worse minimum: the kept one is far below it
    assert best.fun < 0.7 * default.result.fun
    assert found.warning() is not None and "distinct minima" in found.warning()


@pytest.mark.slow
def test_eight_starts_on_the_motion_before_hard_limits_find_j_at_most_290():
    """Issue 21's figure (J <= 290 by 8 starts; its robosuite Panda is, here, example-robot-
    data's URDF: robosuite-models ships no Panda): on the motion as it was posed before hard
    limits (the URDF's velocity limits not imposed: ``[limits] joints = "soft"``) Newton from
    the guess reaches 470.78, and eight starts find 209.28 and keep it (measured).  With the
    velocity limits hard (the default now) those lower minima break them, and the test above
    holds there (best 382.83)."""

    problem = load_problem(PANDA)
    built = build(problem.replace(limits_joints="soft"))
    assert built.objective.constraints is None  # nothing hard left on this arm
    found = ms.multistart(built, "newton", 8, 0)
    print("\n".join(found.lines()))
    assert found.converged and len(found.minima) >= 2
    assert found.result.fun <= 290.0 and found.result.fun == found.minima[0].fun
    assert found.runs[0].result.fun > 1.5 * found.result.fun  # the guess's minimum is worse


def test_each_start_is_a_plain_minimize_from_that_point(panda, panda_8):
    for r in panda_8.runs[:3]:
        alone = solvers.minimize(panda.objective, method=panda_8.method, x0=r.start.x)
        assert alone.fun == r.result.fun and alone.nit == r.result.nit
        np.testing.assert_array_equal(alone.x, r.result.x)


def test_minima_obey_the_distinctness_rule(panda_8):
    found = panda_8
    res = [r.result for r in found.runs]
    funs = [m.fun for m in found.minima]
    assert funs == sorted(funs)
    for i, m in enumerate(found.minima):
        head = res[m.runs[0]]
        assert head.fun == m.fun == min(res[k].fun for k in m.runs)
        for k in m.runs:
            assert found.runs[k].minimum == i
            assert ms.same_minimum(head.fun, head.x, res[k].fun, res[k].x, ms.RTOL, ms.ANGLE)
        for other in found.minima[i + 1 :]:
            o = res[other.runs[0]]
            assert not ms.same_minimum(head.fun, head.x, o.fun, o.x, ms.RTOL, ms.ANGLE)
    assert sum(len(m.runs) for m in found.minima) == sum(r.success for r in res)


@pytest.mark.slow  # 8 Newton runs on the Panda again (25-50 s); the API test above is fast
def test_solve_cli_starts_json_block(panda):
    code, out, err = _main(["solve", str(PANDA), "--starts", "8", "--json"])
    assert code == 0, err
    rec = json.loads(out)
    block = rec["starts"]
    assert block["count"] == 8 and block["seed"] == 0 and block["method"] == "newton"
    assert block["disagree"] is True and block["distinct_minima"] == len(block["minima"]) >= 2
    kept = block["runs"][block["kept"]]
    assert kept["converged"] and kept["cost"] == rec["cost"] == block["minima"][0]["cost"]
    assert rec["converged"] is True and rec["cost"] < 0.7 * block["runs"][0]["cost"]
    done = [r["cost"] for r in block["runs"] if r["converged"]]
    assert rec["cost"] == min(done) and len(done) == sum(len(m["starts"]) for m in
                                                         block["minima"])  # fmt: skip
    assert [m["cost"] for m in block["minima"]] == sorted(m["cost"] for m in block["minima"])
    # the record's control points are the kept run's: J recomputed from them
    obj = panda.objective
    C = np.array(rec["control_points"]).T
    x = C[obj.n_fixed_start : C.shape[0] - obj.n_fixed_end].ravel()
    assert math.isclose(obj.fun(x), rec["cost"], rel_tol=1e-12)
    assert "warning: local minima: 8 starts of newton found" in err  # stdout: JSON only


def test_solve_cli_text_warns_with_the_spread(chain_4):
    code, out, _ = _main(["solve", "closed_chain", "--starts", "4"])
    assert code == 0
    assert chain_4.disagree and chain_4.runs[0].minimum != 0  # x0 reaches a worse one
    lines = out.splitlines()
    expect = chain_4.lines()
    at = lines.index(next(line for line in lines if line.startswith("starts: 4 of newton")))
    assert lines[at + 1 : at + len(expect)] == expect[1:]  # the header holds the time
    lo, hi = chain_4.spread
    assert f"warning: {chain_4.warning()}" in lines
    assert f"J from {lo:.6g} to {hi:.6g}" in chain_4.warning()
    assert f"J:             {lo:.10g}" in lines  # the kept run is the one printed


# --------------------------------------------------------------------------- starts


def test_starts_are_seeded_bit_for_bit_and_do_not_depend_on_k(panda):
    a = ms.start_points(panda, 8, seed=3)
    b = ms.start_points(panda, 8, seed=3)
    four = ms.start_points(panda, 4, seed=3)
    other = ms.start_points(panda, 8, seed=4)
    assert [s.label for s in a] == ["x0", "minimum-jerk"] + ["x0 + bump",
                                                            "minimum-jerk + bump"] * 3
    for s, t in zip(a, b, strict=True):
        assert s.x.tobytes() == t.x.tobytes()
    for s, t in zip(four, a[:4], strict=True):
        assert s.x.tobytes() == t.x.tobytes()
    obj = panda.objective
    np.testing.assert_array_equal(a[0].x, np.clip(obj.x0, obj.lower, obj.upper))
    for k in range(8):
        assert np.all(a[k].x >= obj.lower) and np.all(a[k].x <= obj.upper)
        same = a[k].x.tobytes() == other[k].x.tobytes()
        assert same == (k < 2)  # only the perturbations depend on the seed


def test_bump_is_a_smooth_displacement_of_its_base(two_link):
    """two_link has no bounds: start k - base = sin(π ξ/t_f) ⊗ a, a ~ N(0, σ²) per joint."""
    obj = two_link.objective
    assert np.all(np.isinf(obj.lower)) and np.all(np.isinf(obj.upper))
    starts = ms.start_points(two_link, 6, seed=11)
    sigma = ms.perturbation_scale(two_link)
    np.testing.assert_array_equal(sigma, [ms.HINGE_SCALE] * obj.d)
    k0, k1 = obj.n_fixed_start, obj.spline.n_ctrl - obj.n_fixed_end
    knots, k = obj.spline.knots, obj.spline.degree
    xi = np.array([knots[i + 1 : i + k + 1].mean() for i in range(k0, k1)])
    shape = np.sin(np.pi * xi / obj.spline.t_f)
    for s in starts[2:]:
        base = starts[s.index % 2].x
        a = np.random.default_rng([11, s.index]).normal(0.0, 1.0, obj.d) * sigma
        d = (s.x - base).reshape(-1, obj.d)
        np.testing.assert_allclose(d, np.outer(shape, a), rtol=1e-13, atol=1e-15)


def test_minimum_jerk_guess_is_the_least_squares_fit(two_link):
    """Normal equations of the fit: the residual is orthogonal to every free basis column."""
    obj = two_link.objective
    x = ms.minimum_jerk_guess(obj)
    sp = obj.spline
    t = np.linspace(0.0, sp.t_f, ms.FIT_SAMPLES_PER_CONTROL_POINT * sp.n_ctrl + 1)
    tau = t / sp.t_f
    target = obj.q0 + (10 * tau**3 - 15 * tau**4 + 6 * tau**5)[:, None] * (obj.qf - obj.q0)
    B = sp.basis(t, 0)
    resid = B @ obj.control_points(x) - target
    k0, k1 = obj.n_fixed_start, sp.n_ctrl - obj.n_fixed_end
    np.testing.assert_allclose(B[:, k0:k1].T @ resid, 0.0, atol=1e-12)
    assert np.abs(resid).max() < 0.02 * np.abs(obj.qf - obj.q0).max()  # a close fit


def test_slide_scale_is_bounded_by_its_range(panda):
    sigma = ms.perturbation_scale(panda)
    obj, model = panda.objective, panda.model
    for j, name in enumerate(obj.joint_names):
        width = obj.upper[j] - obj.lower[j]
        kind = model.joint_types[model.joint_index(name)]
        expect = ms.HINGE_SCALE if kind == "hinge" else ms.SLIDE_SCALE
        assert sigma[j] == min(expect, ms.RANGE_FRACTION * width)
    assert sigma[obj.joint_names.index("panda_finger_joint1")] == 0.25 * 0.04


@pytest.mark.parametrize(("count", "seed"), [(0, 0), (1001, 0), (2, -1), (True, 0), (2.0, 0)])
def test_bad_counts_and_seeds_are_refused(two_link, count, seed):
    with pytest.raises(ProblemError, match="starts|seed"):
        ms.start_points(two_link, count, seed)


# --------------------------------------------------------------------------- the rule


@pytest.fixture(scope="module")
def base_result(two_link):
    return solvers.minimize(two_link.objective, method="newton")


def _result(base, fun, x, status=Status.CONVERGED):
    return dataclasses.replace(base, fun=float(fun), x=np.asarray(x, dtype=float),
                               status=status, best_fun=float(fun))  # fmt: skip


def test_same_minimum_thresholds(base_result):
    x = np.zeros(4)
    j = 100.0
    assert ms.same_minimum(j, x, j * (1 + 0.99 * ms.RTOL), x, ms.RTOL, ms.ANGLE)
    assert not ms.same_minimum(j, x, j * (1 + 1.01 * ms.RTOL), x, ms.RTOL, ms.ANGLE)
    y = x.copy()
    y[2] = 0.99 * ms.ANGLE
    assert ms.same_minimum(j, x, j, y, ms.RTOL, ms.ANGLE)
    y[2] = 1.01 * ms.ANGLE
    assert not ms.same_minimum(j, x, j, y, ms.RTOL, ms.ANGLE)  # same J, another plan
    # below |J| = 1 the tolerance is absolute: 1e-3 · 1
    assert ms.same_minimum(1e-6, x, 5e-4, x, ms.RTOL, ms.ANGLE)


@settings(max_examples=60, deadline=None)
@given(
    runs=st.lists(
        st.tuples(
            st.floats(1.0, 2.0),  # J
            st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3),  # x
            st.booleans(),  # converged
        ),
        min_size=1,
        max_size=12,
    ),
    rtol=st.sampled_from([1e-3, 0.05, 0.3]),
    angle=st.sampled_from([0.01, 0.1, 1.0]),
)
def test_group_minima_properties(base_result, runs, rtol, angle):
    results = [_result(base_result, f, x, Status.CONVERGED if ok else Status.MAX_ITER)
               for f, x, ok in runs]  # fmt: skip
    minima, which = ms.group_minima(results, rtol, angle)
    for r, w in zip(results, which, strict=True):
        assert (w is None) == (not r.success)
    assert [m.fun for m in minima] == sorted(m.fun for m in minima)
    for i, m in enumerate(minima):
        head = results[m.runs[0]]
        assert m.fun == head.fun == min(results[k].fun for k in m.runs)
        for k in m.runs:
            assert which[k] == i
            assert ms.same_minimum(head.fun, head.x, results[k].fun, results[k].x, rtol, angle)
        for later in minima[i + 1 :]:  # the best runs of two minima are distinct
            o = results[later.runs[0]]
            assert not ms.same_minimum(head.fun, head.x, o.fun, o.x, rtol, angle)
    kept = ms.kept_index(results)
    done = [r.fun for r in results if r.success]
    if done:  # the converged run of lowest J, never a lower non-converged one
        assert results[kept].success and results[kept].fun == min(done)
    else:
        assert results[kept].best_fun == min(r.best_fun for r in results)


def test_no_converged_start_is_never_claimed_converged(two_link):
    found = ms.multistart(two_link, "newton", 3, 0, max_iter=1)
    assert not any(r.result.success for r in found.runs)
    assert found.minima == () and not found.converged and found.warning() is None
    assert found.minima_text == "no minimum (no start converged)"
    assert not found.result.success and found.result.status is Status.MAX_ITER
    assert found.result.best_fun == min(r.result.best_fun for r in found.runs)
    assert "NOT converged" in found.lines()[-1]
    assert all(r["minimum"] is None for r in found.to_json()["runs"])


def test_agreeing_starts_have_one_minimum_and_no_warning(two_link):
    found = ms.multistart(two_link, "newton", 4, 0)
    assert len(found.minima) == 1 and not found.disagree and found.warning() is None
    assert found.minima_text == "1 distinct minimum"
    assert found.minima[0].runs and sorted(found.minima[0].runs) == [0, 1, 2, 3]
    alone = solvers.minimize(two_link.objective, method="newton")
    assert found.runs[0].result.fun == alone.fun
    assert abs(found.result.fun - alone.fun) <= ms.RTOL * alone.fun


# --------------------------------------------------------------------------- commands


def test_solve_usage_errors_and_single_start_has_no_block():
    for argv, message in ((["--starts", "0"], "--starts"), (["--seed", "-1"], "--seed")):
        code, _, err = _main(["solve", "two_link", *argv])
        assert code == common.ERROR_EXIT and message in err
    code, out, _ = _main(["solve", "two_link", "--json"])
    assert code == 0 and "starts" not in json.loads(out)
    code, out, _ = _main(["solve", "two_link", "--starts", "2", "--json"])
    assert code == 0 and json.loads(out)["starts"]["count"] == 2


def test_solve_starts_then_refine_starts_from_the_kept_run():
    code, out, err = _main(["solve", "two_link", "--starts", "2", "--refine", "1e-3", "--json"])
    assert code == 0, err
    rec = json.loads(out)
    levels = rec["refinement"]["levels"]
    assert math.isclose(levels[0]["cost"], rec["starts"]["minima"][0]["cost"], rel_tol=1e-15)


@pytest.mark.slow
def test_report_runs_four_starts_and_flags_disagreement(tmp_path):
    """The report's default is 4 starts; on the closed chain they disagree, and it says so.
    (The report solves at the paper's tol 1e-2 with its own iteration cap, as the
    multi-start here does.)"""
    from lienewton.harness.cli import report as report_cmd

    found = ms.multistart(build(load_problem("closed_chain")), "newton", 4, 0,
                          tol=report_cmd.TOL, max_iter=report_cmd.MAX_ITER)  # fmt: skip
    out = tmp_path / "r"
    code, stdout, err = _main(["report", "closed_chain", "--solvers", "newton", "--out",
                               str(out)])  # fmt: skip
    assert code == 0, err
    lo, hi = found.spread
    assert found.disagree
    assert (f"starts (newton): 4, {found.minima_text}, J {lo:.10g} to "
            f"{hi:.10g}; kept start {found.kept}") in stdout  # fmt: skip
    assert f"warning (newton): {found.warning()}" in stdout
    text = (out / "summary.md").read_text(encoding="utf-8")
    assert "**Starts (newton):** 4 (seed 0" in text and "**Warning: local minima" in text
    x0 = found.runs[0].result
    assert f"| start 0 | x0 | {x0.fun:.10g} | {x0.nit} | converged |" in text
    assert "- starts per solver: 4 (seed 0" in text
    row = pd.read_csv(out / "results.csv").iloc[0]
    assert row.status == "converged" and row.cost == found.result.fun  # the kept run


def test_report_starts_usage_error(tmp_path):
    code, _, err = _main(["report", "two_link", "--starts", "0", "--out", str(tmp_path / "r")])
    assert code == common.ERROR_EXIT and "--starts" in err
    assert not (tmp_path / "r").exists()


# --------------------------------------------------------------------------- sweeps


def _sweep(tmp_path, extra: str) -> sweep_spec.Sweep:
    path = tmp_path / "grid.toml"
    path.write_text(f'problems = ["two_link"]\nsolvers = ["newton"]\nseeds = [0, 2]\n{extra}')
    return sweep_spec.load_sweep(path)


def test_sweep_starts_key_makes_each_run_a_multistart(tmp_path, two_link):
    sweep = _sweep(tmp_path, "starts = 3\n")
    specs = sweep.runs()
    assert [s.run_id for s in specs] == ["two_link|newton|m9|k3|q10|s0|K3",
                                         "two_link|newton|m9|k3|q10|s2|K3"]  # fmt: skip
    for spec in specs:
        row = runner.execute(spec, pin_threads=False)
        found = ms.multistart(two_link, "newton", 3, spec.seed, tol=spec.tol,
                              max_time=spec.max_time)  # fmt: skip
        res = [r.result for r in found.runs]
        assert row["status"] == "converged" and row["cost"] == found.result.fun
        assert row["iterations"] == sum(r.nit for r in res)
        assert row["ngev"] == sum(r.ngev for r in res) and row["nhev"] == sum(r.nhev for r in res)
        assert row["message"].endswith(f"; 3 starts: 1 distinct minimum, J {found.spread[0]:.10g}")
        hist = row[runner.HISTORY]
        assert len(hist) == row["iterations"] + 3
        assert [h[0] for h in hist] == list(range(len(hist)))  # iterations run on
        assert [h[1] for h in hist] == [h.fun for r in res for h in r.history]
        assert hist[-1][5] == row["ngev"] and hist[0][1] == res[0].history[0].fun


def test_sweep_without_starts_keeps_its_run_ids(tmp_path):
    sweep = _sweep(tmp_path, "")
    assert sweep.starts == 1
    assert [s.run_id for s in sweep.runs()] == ["two_link|newton|m9|k3|q10|s0",
                                                "two_link|newton|m9|k3|q10|s2"]  # fmt: skip


@pytest.mark.parametrize("value", ["0", "1001", "2.5", "[2]", "true"])
def test_sweep_bad_starts_names_the_key(tmp_path, value):
    with pytest.raises(ProblemError, match=r"grid.toml: key 'starts'"):
        _sweep(tmp_path, f"starts = {value}\n")


def test_the_minimum_lines_list_their_starts_in_start_order(base_result):
    """Starts 4, 0 and 3 reach one minimum, start 4 lowest: its line lists 0, 3, 4 with
    their iterations in that order and names the best start; the kept run is start 4."""
    funs = [10.0 + 1e-6, 20.0, 25.0, 10.0 + 2e-6, 10.0]
    x = np.asarray(base_result.x)
    results = [dataclasses.replace(_result(base_result, f, x), nit=k + 1)
               for k, f in enumerate(funs)]  # fmt: skip
    results[1] = _result(base_result, 20.0, x + 1.0)
    results[2] = _result(base_result, 25.0, x - 1.0)
    minima, which = ms.group_minima(results)
    assert minima[0].runs == (4, 0, 3)  # best first, as Minimum documents
    runs = tuple(ms.StartRun(ms.Start(k, "x0", x), r, w)
                 for k, (r, w) in enumerate(zip(results, which, strict=True)))  # fmt: skip
    found = ms.MultiStart("newton", 0, ms.RTOL, ms.ANGLE, runs, minima, ms.kept_index(results))
    line = next(ln for ln in found.lines() if ln.startswith("  minimum 1:"))
    assert line.endswith("reached from start(s) 0, 3, 4 (iterations 1, 4, 5; best: start 4)")
    assert found.lines()[-1] == "  kept: start 4 (converged)"
