"""The bench's ``limits`` section (harness/bench/limits_rows.py): its problems, Crocoddyl's
linear controls as a profile, and the section's rows (relations, never timings).

* The PolyOne profile is checked against Crocoddyl's documented parametrisation (u(t_k) and
  u(t_k + dt/2) per interval, linear in time) and its cost against the closed form of
  ∫(linear)² on each piece.
* The fingerless Panda is a plain tree whose node rows are the URDF's velocity limits, read
  here from the URDF with ElementTree.
* The ladder's knot insertion leaves the 9-point guess's curve unchanged.
* The section, run with the quick settings: IPOPT reaches our J to 1e-8 with the same
  active rows, each ratio is the quotient of its two medians, and, with a peer Python,
  Crocoddyl's rollout of our plan matches MuJoCo's and its answer at the chosen rung is
  within 1e-4 of J*.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from ci_require import require
from hypothesis import given, settings
from hypothesis import strategies as st

from lienewton.harness.bench import limits_rows, peer_measure


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 12), st.integers(1, 3), st.integers(0, 2**32 - 1))
def test_poly1_profile_is_crocoddyls_linear_control(N, n, seed):
    rng = np.random.default_rng(seed)
    t_f = rng.uniform(0.2, 3.0)
    grid = np.linspace(0.0, t_f, N + 1)
    dt = grid[1] - grid[0]
    params = rng.normal(size=(N, 2 * n))
    profile = limits_rows.poly1_profile(grid, params)
    p0, ph = params[:, :n], params[:, n:]
    np.testing.assert_allclose(profile(grid[:-1]), p0, atol=1e-12)
    np.testing.assert_allclose(profile(grid[:-1] + 0.5 * dt), ph, atol=1e-12)
    s = rng.uniform(0, 1, N)
    np.testing.assert_allclose(profile(grid[:-1] + s * dt), p0 + (ph - p0) * 2 * s[:, None],
                               atol=1e-10)  # fmt: skip
    # ∫ Σ w u² dt piece by piece: u from a = u(t_k) to b = 2u(t_k + dt/2) − u(t_k),
    # ∫ = dt (a² + ab + b²)/3
    w = rng.uniform(0.5, 2.0, n)
    a, b = p0, 2 * ph - p0
    exact = float(np.sum(w * dt * (a * a + a * b + b * b) / 3))
    assert peer_measure.cost(profile, w, t_f) == pytest.approx(exact, rel=1e-12)


def test_panda7_is_a_plain_tree_with_the_urdfs_velocity_limits(tmp_path):
    from lienewton.dynamics.build import build
    from lienewton.models.problem import load_problem

    require("example-robot-data")  # the test extra: CI fails without it
    toml = limits_rows.panda7_toml(tmp_path)
    built = build(load_problem(toml))
    assert type(built.objective.stage).__name__ == "TreeTorques"
    cons = built.objective.constraints
    urdf = ET.parse(tmp_path / "panda7.urdf").getroot()
    velocity = {j.get("name"): float(j.find("limit").get("velocity"))
                for j in urdf.findall("joint") if j.get("type") == "revolute"}  # fmt: skip
    assert set(velocity) == set(limits_rows.PANDA_JOINTS)
    for i in range(cons.m):
        label = cons.label(i)
        joint = label.split("'")[1]
        assert "velocity" in label
        assert cons.upper[i] == pytest.approx(velocity[joint], rel=1e-12)
        assert cons.lower[i] == pytest.approx(-velocity[joint], rel=1e-12)


def test_the_ladders_knot_insertion_keeps_the_guess():
    from lienewton.harness.bench import peer_cases

    obj9 = limits_rows._ladder_objective(peer_cases.COARSEST, peer_cases.LADDER_NODES)
    t = np.linspace(0.0, 1.0, 101)
    q9 = obj9.trajectory(obj9.x0, t)[0]
    for m in (15, 51):
        obj, x = limits_rows._inserted(obj9, obj9.x0, m, peer_cases.LADDER_NODES)
        assert obj.spline.n_ctrl == m and obj.constraints is not None
        np.testing.assert_allclose(obj.trajectory(x, t)[0], q9, atol=1e-12)
    with pytest.raises(ValueError, match="6·2"):
        limits_rows._inserted(obj9, obj9.x0, 20, peer_cases.LADDER_NODES)


PEER_PYTHON = os.environ.get("LIENEWTON_PEER_PYTHON")


@pytest.fixture(scope="module")
def quick_section():
    """The section's rows at the quick settings, run once for the module's two tests:
    (bench, {(case, method, quantity): row})."""
    require("casadi", "casadi")
    from lienewton.harness.bench.rows import QUICK, Bench

    bench = Bench(progress=lambda m: None)
    limits_rows.bench_limits(bench, QUICK)
    return bench, {(r.case, r.method, r.quantity): r for r in bench.rows}


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_the_section_quick_rows(quick_section):
    from lienewton.harness.bench.rows import Row

    bench, by = quick_section
    pair = "ours newton / casadi ipopt sx"
    same = by[("two_link", pair, "same_cost")]
    assert same.met and same.ratio <= 1e-8 and "same active rows: yes" in same.note
    a = by[("two_link", "ours newton", "solve (paired with casadi ipopt sx)")].seconds
    b = by[("two_link", "casadi ipopt sx", "solve")].seconds
    assert by[("two_link", pair, "ratio solve")].ratio == pytest.approx(a / b, rel=1e-12)
    setup = by[("two_link", "ours", "setup")].seconds
    peer_e2e = by[("two_link", "casadi ipopt sx", "end_to_end")].seconds
    assert by[("two_link", pair, "ratio end_to_end")].ratio == pytest.approx(
        (setup + a) / peer_e2e, rel=1e-12)
    star = by[("two_link", "continuous optimum", "estimate")].cost
    # our ladder stops at the first rung within 1e-4 of J* (with or without a peer)
    ladder = [r for r in bench.rows
              if (r.case, r.method, r.quantity) == ("two_link", "ours newton", "solve")]
    assert ladder and abs(ladder[-1].cost - star) <= 1e-4 * abs(star)
    for r in bench.rows:
        assert isinstance(r, Row)
        if not math.isnan(r.seconds):
            assert 0 < r.seconds < math.inf
        if r.target:
            assert r.met in (True, False)
    if not PEER_PYTHON:  # the crocoddyl rows say so: test_the_section_peer_rows is skipped
        assert by[("two_link", limits_rows.BOX_FDDP, "solve")].status == "not installed"


@pytest.mark.slow
@pytest.mark.timeout(1800)
@pytest.mark.skipif(not PEER_PYTHON, reason="LIENEWTON_PEER_PYTHON is not set: Crocoddyl "
                    "runs in a peer Python of its own (docs/benchmarks.md), not in the test "
                    "extra, so CI has none")  # fmt: skip
def test_the_section_peer_rows(quick_section):
    """With a peer Python: Crocoddyl's rollout of our plan matches MuJoCo's, its cost of our
    plan is ours, and its answer at the chosen rung is within 1e-4 of J*."""
    _, by = quick_section
    star = by[("two_link", "continuous optimum", "estimate")].cost
    assert by[("two_link", "crocoddyl", "dynamics_check")].met
    ours = by[("two_link", "ours newton", "solve at equal accuracy")]
    assert abs(ours.cost - star) <= 1e-4 * abs(star)
    assert by[("two_link", "crocoddyl", "rollout of our plan")].met
    assert by[("two_link", "crocoddyl", "cost of our plan")].met
    box = by[("two_link", limits_rows.BOX_FDDP, "solve at equal accuracy")]
    ratio = by[("two_link", f"ours newton / {limits_rows.BOX_FDDP}",
                "ratio solve at equal accuracy")]  # fmt: skip
    if "reached" in box.note and "did not" not in box.note:
        assert abs(box.cost - star) <= 1e-4 * abs(star)
        assert ratio.ratio == pytest.approx(ours.seconds / box.seconds, rel=1e-12)
