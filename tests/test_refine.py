"""Refinement toward the continuous optimum (harness.refine) and exact knot insertion
(dynamics.bspline.ClampedBSpline.insert_knot / halve_spans / from_knots).

Insertion must leave the motion unchanged (to rounding), reproduce the builder's uniform
knots and fixed end control points, and so warm-start each finer level at the coarser J;
J must then never rise from level to level, and the two-link arm must settle at the
continuous optimum the issue quotes (J ≈ 60.80, against 62.52 at the bundled 9 points).
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from regression import TWO_LINK_J, TWO_LINK_J_STAR
from scipy.interpolate import BSpline, insert

from lienewton.dynamics.bspline import ClampedBSpline
from lienewton.dynamics.build import build
from lienewton.harness import refine
from lienewton.harness.cli import app as cli
from lienewton.models import problem as problems
from lienewton.models.errors import ProblemError

TIMES = np.linspace(0.0, 1.0, 2001)


def _curve(spline: ClampedBSpline, C, t, nu=0):
    return spline.basis(t * spline.t_f, nu) @ C


@pytest.mark.parametrize("degree", [2, 3, 4, 5])
@pytest.mark.parametrize("m", [7, 9, 12])
def test_halving_keeps_the_curve_and_gives_uniform_knots(degree, m):
    rng = np.random.default_rng(degree * 100 + m)
    spline = ClampedBSpline.uniform(m, degree, t_f=1.2)
    C = rng.normal(size=(m, 3))
    fine, Q = spline.halve_spans(C)
    S = m - degree
    assert fine.n_ctrl == 2 * S + degree and Q.shape == (fine.n_ctrl, 3)
    # the halved knots are the builder's uniform ones, to 1e-15 t_f
    uni = ClampedBSpline.uniform(2 * S + degree, degree, 1.2)
    np.testing.assert_allclose(fine.knots, uni.knots, rtol=0, atol=1e-15 * 1.2)
    for nu in range(3):  # q, q̇, q̈ identical (q̈ scales with 1/h², hence the looser bound)
        a, b = _curve(spline, C, TIMES, nu), _curve(uni, Q, TIMES, nu)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * max(1.0, np.abs(a).max()))
    # the end control points are kept: a clamped spline's ends interpolate p₁ and p_m
    np.testing.assert_array_equal(Q[[0, -1]], C[[0, -1]])


def test_insertion_matches_scipy_on_non_uniform_knots():
    rng = np.random.default_rng(1)
    k = 3
    inner = np.sort(rng.uniform(0.0, 2.0, 5))
    knots = np.concatenate([np.zeros(k + 1), inner, np.full(k + 1, 2.0)])
    spline = ClampedBSpline.from_knots(knots, k)
    C = rng.normal(size=(spline.n_ctrl, 2))
    for t_new in (0.01, inner[2], 1.999, 0.5 * (inner[0] + inner[1])):
        fine, Q = spline.insert_knot(t_new, C)
        for j in range(2):  # scipy's insert (FITPACK) works on one coordinate at a time
            ref = insert(t_new, BSpline(knots, C[:, j], k))
            np.testing.assert_allclose(fine.knots, ref.t, rtol=0, atol=1e-15)
            np.testing.assert_allclose(Q[:, j], ref.c[: fine.n_ctrl], rtol=0, atol=1e-14)
    fine, Q = spline.halve_spans(C)
    assert fine.spans.shape[0] == 2 * spline.spans.shape[0]
    np.testing.assert_allclose(_curve(fine, Q, TIMES), _curve(spline, C, TIMES), atol=1e-12)


def test_from_knots_refuses_bad_vectors_naming_the_knots():
    good = ClampedBSpline.uniform(9).knots
    spline = ClampedBSpline.from_knots(good, 3)
    assert spline.n_ctrl == 9 and spline.t_f == 1.0 and np.array_equal(spline.knots, good)
    bad = {
        "non-decreasing": good[::-1],
        "repeated degree + 1": np.concatenate([[0.0], good[2:]]),
        "start at 0": good + 1.0,
        "repeats more than degree": np.sort(np.concatenate([good, [0.5, 0.5, 0.5]])),
        "finite": np.where(good == 1.0, np.inf, good),
    }
    for what, knots in bad.items():
        with pytest.raises(ProblemError, match="knots") as e:
            ClampedBSpline.from_knots(knots, 3)
        assert what.split()[0] in str(e.value), (what, str(e.value))
    with pytest.raises(ProblemError, match="degree"):
        ClampedBSpline.from_knots(good, 0)
    with pytest.raises(ProblemError, match="knot insertion"):
        ClampedBSpline.uniform(9).insert_knot(1.0, np.zeros((9, 2)))
    with pytest.raises(ProblemError, match="knot insertion"):
        ClampedBSpline.uniform(9).insert_knot(0.5, np.zeros((8, 2)))


@pytest.fixture(scope="module")
def two_link():
    return problems.load_problem("two_link")


@pytest.mark.parametrize("variant", ["plain", "fix_acceleration", "terminal"])
def test_warm_start_reproduces_the_coarse_motion(two_link, variant):
    changes = {"plain": {}, "fix_acceleration": {"fix_acceleration": True},
               "terminal": {"terminal": (1e4, 1e2)}}[variant]  # fmt: skip
    built = build(two_link.replace(**changes))
    obj = built.objective
    rng = np.random.default_rng(3)
    x = obj.x0 + 0.1 * rng.normal(size=obj.n)
    fine_built, xw = refine.halved_objective(built, x)
    fine = fine_built.objective
    assert fine.spline.n_ctrl == 2 * (obj.spline.n_ctrl - 3) + 3
    assert (fine.n_fixed_start, fine.n_fixed_end) == (obj.n_fixed_start, obj.n_fixed_end)
    t = TIMES * obj.spline.t_f
    for a, b in zip(obj.trajectory(x, t), fine.trajectory(xw, t), strict=True):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * max(1.0, np.abs(a).max()))
    # the same motion on twice the quadrature nodes: J agrees to the quadrature error
    assert fine.fun(xw) == pytest.approx(obj.fun(x), rel=1e-8)


def test_initial_guess_is_replaced_by_the_warm_start(two_link):
    built = build(two_link.replace(initial_guess={
        "shoulder": [-80.0, -60.0, -40.0, -20.0, -10.0],
        "elbow": [10.0, 30.0, 50.0, 70.0, 80.0]}))  # fmt: skip
    obj = built.objective
    fine_built, xw = refine.halved_objective(built, obj.x0)
    fine = fine_built.objective
    assert xw.shape == (fine.n,)
    assert fine.fun(xw) == pytest.approx(obj.fun(obj.x0), rel=1e-8)


def test_two_link_refines_to_the_continuous_optimum(two_link):
    ref = refine.refine(two_link, rtol=1e-4)
    assert ref.converged and ref.status == refine.CONVERGED
    funs = [lv.fun for lv in ref.levels]
    # the bundled 9 control points: the pin's J, to its 1e-9 relative (measured 8e-16)
    assert funs[0] == pytest.approx(TWO_LINK_J.value, rel=1e-9), TWO_LINK_J.explain(funs[0])
    assert [lv.control_points for lv in ref.levels] == [9, 15, 27, 51, 99][: len(funs)]
    for prev, lv in zip(ref.levels, ref.levels[1:], strict=False):
        # J never rises: each warm start is the coarser motion (quadrature error ~1e-8)
        assert lv.start_fun == pytest.approx(prev.fun, rel=1e-8)
        assert lv.fun <= prev.fun * (1 + 1e-8)
    assert all(lv.status == "converged" for lv in ref.levels)
    assert abs(funs[-1] - funs[-2]) <= 1e-4 * abs(funs[-1])
    assert ref.estimate == pytest.approx(TWO_LINK_J_STAR.value, abs=0.01), TWO_LINK_J_STAR.explain(
        ref.estimate)
    # the estimate is within 1e-4 of the finest level, and below it
    assert abs(ref.estimate - funs[-1]) <= 1e-4 * abs(funs[-1]) and ref.estimate <= funs[-1]
    assert 0 < ref.error_estimate <= 1e-4 * abs(funs[-1])
    assert ref.order is not None and 3 < ref.order < 6  # cubic splines: ~4 measured
    # the gap inherits the estimate's error against J* (the --refine 1e-6 pin): measured
    # 2.1e-5 in J (3.5e-7 relative) at this rtol 1e-4, 3.6e-7 in the gap
    assert ref.gap(0) == pytest.approx(TWO_LINK_J.value / TWO_LINK_J_STAR.value - 1, abs=5e-5)
    assert ref.built.objective.spline.n_ctrl == ref.levels[-1].control_points
    assert ref.fun == funs[-1]
    record = json.loads(json.dumps(ref.to_json(), allow_nan=False))
    assert record["schema"] == refine.REFINE_SCHEMA and len(record["levels"]) == len(funs)


def test_limits_end_the_refinement_without_claiming_convergence(two_link):
    ref = refine.refine(two_link, rtol=1e-8, max_levels=2)
    assert ref.status == refine.MAX_LEVELS and not ref.converged and len(ref.levels) == 2
    assert ref.error_estimate == pytest.approx(ref.levels[0].fun - ref.levels[1].fun)
    ref = refine.refine(two_link, rtol=1e-8, max_control_points=20)
    assert ref.status == refine.MAX_CONTROL_POINTS
    assert [lv.control_points for lv in ref.levels] == [9, 15]
    ref = refine.refine(two_link, rtol=1e-4, max_iter=2)  # level 0 cannot converge in 2
    assert ref.status == refine.LEVEL_NOT_CONVERGED and len(ref.levels) == 1
    assert ref.levels[0].status == "max_iter" and ref.error_estimate is None
    assert "max_iter" in ref.lines()[-1]


def test_a_given_coarse_result_is_not_solved_again(two_link):
    from lienewton import solvers

    built = build(two_link)
    obj = built.objective
    r = solvers.minimize(obj, "newton", tol=1e-2)
    ref = refine.refine(built, rtol=1e-3, coarse=r)
    assert ref.levels[0].result is r and ref.converged


@pytest.mark.parametrize(("kwargs", "key"), [
    ({"rtol": 0.0}, "rtol"), ({"rtol": 1e-12}, "rtol"), ({"rtol": float("nan")}, "rtol"),
    ({"max_levels": 0}, "max_levels"), ({"max_time": -1.0}, "max_time"),
])  # fmt: skip
def test_bad_settings_name_the_setting(two_link, kwargs, key):
    with pytest.raises(ProblemError, match=key):
        refine.refine(two_link, **kwargs)


def test_extrapolation():
    # J_k = 1 + 2^-4k: Richardson recovers J* = 1 and p = 4 exactly
    funs = [1 + 2.0 ** (-4 * k) for k in range(4)]
    est, err, p = refine.extrapolate(funs)
    assert est == pytest.approx(1.0, abs=1e-14) and p == pytest.approx(4.0)
    assert err == pytest.approx(funs[-1] - 1.0)
    assert refine.extrapolate([3.0]) == (3.0, None, None)
    assert refine.extrapolate([3.0, 2.0]) == (2.0, 1.0, None)  # two levels: no order
    assert refine.extrapolate([3.0, 2.0, 2.5]) == (2.5, 0.5, None)  # not shrinking
    assert refine.extrapolate([]) == (None, None, None)


def _run(capsys, *argv):
    code = cli.main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_solve_refine(capsys):
    code, out, _ = _run(capsys, "solve", "two_link", "--solver", "newton", "--refine", "1e-3")
    assert code == 0
    est = re.search(r"estimate J\* = ([0-9.]+) ± ", out)
    assert est and float(est.group(1)) == pytest.approx(TWO_LINK_J_STAR.value, abs=0.01)
    assert "refinement: converged (rtol 0.001)" in out
    assert "level 0 (9 control points) is 2.8" in out
    rows = [ln for ln in out.splitlines() if ln.split()[:1] and ln.split()[0].isdigit()]
    assert [int(r.split()[1]) for r in rows] == [9, 15, 27, 51]
    code, out, _ = _run(capsys, "solve", "two_link", "--solver", "newton", "--refine", "1e-3",
                        "--json")  # fmt: skip
    assert code == 0 and out.count("\n") == 1
    rec = json.loads(out)
    assert rec["schema"] == "lienewton.solve/2"  # the finest level, as an ordinary record
    assert len(rec["knots"]) == 51 + 3 + 1 and len(rec["control_points"][0]) == 51
    ref = rec["refinement"]
    assert ref["converged"] and [lv["control_points"] for lv in ref["levels"]] == [9, 15, 27, 51]
    assert ref["levels"][-1]["cost"] == rec["cost"]
    assert ref["estimate"] == pytest.approx(TWO_LINK_J_STAR.value, abs=0.01)


def test_cli_refine_errors_name_the_option(capsys):
    for bad in ("0", "1", "1e-12", "nan"):
        code, out, err = _run(capsys, "solve", "two_link", "--solver", "newton", "--refine", bad)
        assert code == 2 and "--refine" in err and out == ""
    code, out, _ = _run(capsys, "solve", "two_link", "--solver", "newton", "--refine", "1e-6",
                        "--max-iter", "2")  # fmt: skip
    assert code == 1 and "level_not_converged" in out


def test_paper_states_the_gap_of_the_bundled_resolution(two_link):
    from types import SimpleNamespace

    from lienewton import solvers
    from lienewton.harness.cli import paper as paper_cmd

    built = build(two_link)
    r = solvers.minimize(built.objective, "newton", tol=1e-2)
    writer = SimpleNamespace(problems=[
        SimpleNamespace(name="two_link", solved=True, built=built, runs=[("newton", r)]),
        SimpleNamespace(name="other", solved=False, built=None, runs=[]),
    ])  # fmt: skip
    md, lines = paper_cmd.refinement_section(writer, budget=1e6)  # its rtol ends it, not a clock
    assert md.startswith("## Refinement toward the continuous optimum")
    row = next(ln for ln in md.splitlines() if ln.startswith("| two_link"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "9" and cells[3] == "99" and cells[-1] == "converged"
    assert cells[6] == "2.83 %" and cells[7].startswith("2.83 ± ")
    assert "other" in md and "no converged Newton run" in md
    assert lines[0].startswith("refinement two_link: 9 control points J = 62.522288 is 2.83 %")
    assert lines[1] == "refinement other: not run (no converged Newton run)"
