"""Profiles of a sweep (issues 15, 20, 21): a small synthetic results table with
hand-computed answers, and Hypothesis tables against a direct re-computation.

One definition of *solved* (harness/sweep/profiles.py): stationary by the harness's own
measure at the returned point (the ``stationary`` column) and J within ε of the best J any
run found on the instance (Moré–Wild). Four complete instances (seeds 0, 1, 2, 4 of
problem "p") and one incomplete one (seed 3, newton only), solvers newton and bfgs:

====  =========================================  ==========================================
seed  newton                                     bfgs
====  =========================================  ==========================================
0     converged, stationary, 1 s, 10 fev         converged, stationary, 2 s, 5 fev
1     converged, stationary, 3 s, 30 fev, but    max_iter yet stationary, 1 s, 4 fev, at
      stuck at J = 5 > J_best = 3: not solved    J_best: solved (the claim is not the test)
2     error (∞)                                  max_iter, not stationary (∞)
3     converged, 5 s (bfgs has no row)           —
4     converged, stationary, 2 s, 8 fev          claims converged, NOT stationary: flagged
====  =========================================  ==========================================

Solved at ε = 1e-3: s0 both, s1 bfgs, s4 newton; wall-time ratios s0 (1, 2), s1 (∞, 1),
s2 (∞, ∞), s4 (1, ∞); evaluation ratios s0 (2, 1), s1 (∞, 1), s2 (∞, ∞), s4 (1, ∞).
The data-profile iterations are in :data:`ITERATIONS` (worked out there).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lienewton.harness.cli import app as cli
from lienewton.harness.cli import common
from lienewton.harness.sweep import profiles as prof
from lienewton.harness.sweep import run as sweeps

INF = math.inf


def _row(seed, solver, status, t, nfev, iterations=3, stationary=True):
    row = {
        "run_id": f"p|{solver}|m5|k3|q10|s{seed}", "problem": "p", "solver": solver,
        "control_points": 5, "degree": 3, "points_per_span": 10, "seed": seed,
        "status": status, "converged": status == "converged", "message": "",
    }  # fmt: skip
    if status != "error":
        row.update(iterations=iterations, nfev=nfev, ngev=0, nhev=0, cost=1.0,
                   grad_norm=1e-3, best_cost=1.0, time_to_best_s=t, wall_time_s=t,
                   stationarity=1e-3 if stationary else 0.5, stationarity_violation=0.0,
                   stationary=stationary, stationarity_tol=1e-2)  # fmt: skip
    return row


ROWS = [
    _row(0, "newton", "converged", 1.0, 10, iterations=4),
    _row(0, "bfgs", "converged", 2.0, 5, iterations=6),
    _row(1, "bfgs", "max_iter", 1.0, 4),
    _row(1, "newton", "converged", 3.0, 30, iterations=8),
    _row(2, "newton", "error", None, None),
    _row(2, "bfgs", "max_iter", 7.0, 50, stationary=False),
    _row(3, "newton", "converged", 5.0, 40, iterations=10),
    _row(4, "newton", "converged", 2.0, 8, iterations=1),
    _row(4, "bfgs", "converged", 1.0, 6, iterations=1, stationary=False),
]
# (run, [(iteration, J, nfev)]).  s0: J_best = 1 (newton), J0 = 10, J0 - J_best = 9.
#   eps 1e-3 (J - 1 <= 0.009): newton at it 2 (6 fev), bfgs at it 2 (4 fev).
#   eps 1e-6 (J - 1 <= 9e-6): newton at it 3 (10 fev), bfgs never (1.001).
# s1: J_best = 3 (bfgs, which did not claim convergence), J0 = 20, J0 - J_best = 17.
#   newton never gets below 5: never; bfgs at it 1 (4 fev) for both eps.
# s2: newton an error row (no iterates), bfgs never stationary (its J falls, the test
#   fails): never.
# s4: J_best = 2, both at it 1; bfgs passes the J test but is not stationary: never.
ITERATIONS = {
    "p|newton|m5|k3|q10|s0": [(0, 10.0, 1), (1, 4.0, 3), (2, 1.0001, 6), (3, 1.0, 10)],
    "p|bfgs|m5|k3|q10|s0": [(0, 10.0, 1), (1, 2.0, 2), (2, 1.005, 4), (3, 1.001, 5)],
    "p|newton|m5|k3|q10|s1": [(0, 20.0, 1), (1, 5.0, 4), (2, 5.0, 30)],
    "p|bfgs|m5|k3|q10|s1": [(0, 20.0, 1), (1, 3.0, 4)],
    # every run that is not an error has its history (sweep-report refuses one without)
    "p|bfgs|m5|k3|q10|s2": [(0, 10.0, 1), (1, 6.0, 20), (2, 4.0, 35), (3, 3.0, 50)],
    "p|newton|m5|k3|q10|s3": [(0, 9.0, 1), (1, 0.5, 40)],  # incomplete instance: left out
    "p|newton|m5|k3|q10|s4": [(0, 10.0, 1), (1, 2.0, 8)],
    "p|bfgs|m5|k3|q10|s4": [(0, 10.0, 1), (1, 2.0, 6)],
}


def _write(folder, rows, iterations):
    results = folder / "results.csv"
    results.write_text(",".join(sweeps.COLUMNS) + "\n" + "".join(map(sweeps.format_row, rows)))
    def record(k, j, n):  # the values of ITERATION_COLUMNS[1:] (an unconstrained run)
        values = {"iteration": k, "J": j, "grad_norm": 0.5, "step": 0.1, "nfev": n, "ngev": 0,
                  "nhev": 0, "wall_time_s": 0.01 * (k + 1)}  # fmt: skip
        return tuple(values.get(c, 0) for c in sweeps.ITERATION_COLUMNS[1:])

    lines = [sweeps.format_iterations(rid, [record(*h) for h in hist])
             for rid, hist in iterations.items()]  # fmt: skip
    (folder / "iterations.csv").write_text(",".join(sweeps.ITERATION_COLUMNS) + "\n"
                                           + "".join(lines))  # fmt: skip
    return results, sweeps.read_results(results), sweeps.read_iterations(folder / "iterations.csv")


@pytest.fixture(scope="module")
def csvs(tmp_path_factory):
    return _write(tmp_path_factory.mktemp("profiles"), ROWS, ITERATIONS)


def _cells(frame) -> dict:
    return {(k[-1], s): float(frame.loc[k, s]) for k in frame.index for s in frame.columns}


def test_performance_ratios_count_unsolved_runs_as_infinite_and_skip_incomplete(csvs):
    _, results, iterations = csvs
    rows, incomplete, solvers = prof.complete(results)
    assert (incomplete, solvers) == (1, ["newton", "bfgs"])  # METHODS order, not row order
    assert _cells(prof.performance_ratios(results, iterations, "wall_time_s")) == {
        (0, "newton"): 1.0, (0, "bfgs"): 2.0, (1, "newton"): INF, (1, "bfgs"): 1.0,
        (2, "newton"): INF, (2, "bfgs"): INF, (4, "newton"): 1.0, (4, "bfgs"): INF,
    }  # fmt: skip
    assert _cells(prof.performance_ratios(results, iterations, "evaluations")) == {
        (0, "newton"): 2.0, (0, "bfgs"): 1.0, (1, "newton"): INF, (1, "bfgs"): 1.0,
        (2, "newton"): INF, (2, "bfgs"): INF, (4, "newton"): 1.0, (4, "bfgs"): INF,
    }  # fmt: skip


def test_performance_profiles_by_hand(csvs):
    _, results, iterations = csvs
    ratios = prof.performance_ratios(results, iterations, "wall_time_s")
    time = prof.profile(ratios, [1.0, 1.9, 2.0, 1e9])
    assert time["newton"].tolist() == [0.5, 0.5, 0.5, 0.5]
    assert time["bfgs"].tolist() == [0.25, 0.25, 0.5, 0.5]
    evals = prof.profile(prof.performance_ratios(results, iterations, "evaluations"), [1.0, 2.0])
    assert evals["newton"].tolist() == [0.25, 0.5]
    assert evals["bfgs"].tolist() == [0.5, 0.5]


def test_data_profiles_by_hand(csvs):
    _, results, iterations = csvs
    e3 = prof.evaluations_to_pass(results, iterations, 1e-3)
    assert _cells(e3) == {
        (0, "newton"): 6.0, (0, "bfgs"): 4.0, (1, "newton"): INF, (1, "bfgs"): 4.0,
        (2, "newton"): INF, (2, "bfgs"): INF, (4, "newton"): 8.0, (4, "bfgs"): INF,
    }  # fmt: skip
    e6 = prof.evaluations_to_pass(results, iterations, 1e-6)
    assert _cells(e6) == {
        (0, "newton"): 10.0, (0, "bfgs"): INF, (1, "newton"): INF, (1, "bfgs"): 4.0,
        (2, "newton"): INF, (2, "bfgs"): INF, (4, "newton"): 8.0, (4, "bfgs"): INF,
    }  # fmt: skip
    d = prof.profile(e3, [3, 4, 6, 8])
    assert d["newton"].tolist() == [0.0, 0.0, 0.25, 0.5]
    assert d["bfgs"].tolist() == [0.0, 0.5, 0.5, 0.5]


def test_solver_table_by_hand(csvs):
    _, results, iterations = csvs
    newton, bfgs = prof.solver_table(results, iterations)
    assert newton == {
        "solver": "newton", "runs": 5, "claimed": 4, "stationary": 4,
        "claimed_not_stationary": 0, "solved": 2, "success": 0.5, "median_time_s": 1.5,
        "median_iterations": 2.5, "geomean_ratio": 1.0, "ratio_instances": 2,
    }  # fmt: skip
    assert bfgs["solver"] == "bfgs" and (bfgs["runs"], bfgs["claimed"]) == (4, 2)
    assert (bfgs["stationary"], bfgs["claimed_not_stationary"], bfgs["solved"]) == (2, 1, 2)
    assert bfgs["success"] == 0.5
    assert (bfgs["median_time_s"], bfgs["median_iterations"]) == (1.5, 4.5)
    assert bfgs["geomean_ratio"] == pytest.approx(math.sqrt(2.0))
    assert bfgs["ratio_instances"] == 2


def test_success_equals_the_data_profile_at_its_epsilon_and_the_claim_is_flagged(csvs):
    """The success column is the data profile's final value at the same ε, for each ε; a
    run claiming convergence above the tolerance is listed as such in summary.md."""
    path, results, iterations = csvs
    for eps in prof.EPSILONS:
        table = {r["solver"]: r["success"] for r in prof.solver_table(results, iterations, eps)}
        e = prof.evaluations_to_pass(results, iterations, eps)
        top = float(np.nanmax(np.where(np.isfinite(e.to_numpy()), e.to_numpy(), np.nan)))
        final = prof.profile(e, [top])
        assert table == {s: final.loc[top, s] for s in e.columns}, eps
    assert prof.claimed_not_stationary(results).sum() == 1
    assert cli.main(["sweep-report", str(path)]) == 0
    text = sweeps.companions(path)["summary"].read_text()
    assert "| newton | 5 | 4 | 4 | 0 | 2 | 50% |" in text
    assert "| bfgs | 4 | 2 | 2 | 1 | 2 | 50% |" in text
    assert "Runs whose method claims convergence above the tolerance (1):" in text
    assert "- `p|bfgs|m5|k3|q10|s4`: harness ‖pg‖ 0.5 > tol 0.01" in text
    assert "For α → ∞ (solved at this ε): newton 50%, bfgs 50%." in text  # ε = 1e-3
    assert "For α → ∞ (solved at this ε): newton 50%, bfgs 25%." in text  # ε = 1e-6


def _direct_solved(rows, iterations, eps) -> dict[str, float]:
    """The definition, re-computed run by run in plain Python: success per solver over the
    complete instances."""
    solvers = sorted({r["solver"] for r in rows})
    by_instance: dict[int, dict[str, dict]] = {}
    for r in rows:
        by_instance.setdefault(r["seed"], {})[r["solver"]] = r
    complete = {k: v for k, v in by_instance.items() if len(v) == len(solvers)}
    out = {s: 0 for s in solvers}
    for runs in complete.values():
        js = [j for r in runs.values() for _, j, _ in iterations.get(r["run_id"], [])
              if math.isfinite(j)]  # fmt: skip
        if not js:
            continue
        best = min(js)
        for s, r in runs.items():
            hist = [(k, j) for k, j, _ in iterations.get(r["run_id"], []) if math.isfinite(j)]
            if not hist or not r.get("stationary", False):
                continue
            j0 = min(hist)[1]  # the lowest iteration's J
            if any(j - best <= eps * (j0 - best) for _, j in hist):
                out[s] += 1
    return {s: out[s] / len(complete) for s in solvers} if complete else {}


@st.composite
def tables(draw):
    solvers = ["newton", "bfgs", "example_powell"]
    seeds = draw(st.integers(1, 4))
    rows, its = [], {}
    for seed in range(seeds):
        for s in solvers:
            if draw(st.booleans()) and seed == seeds - 1 and s == "bfgs":
                continue  # an incomplete instance now and then
            status = draw(st.sampled_from(["converged", "max_iter", "error"]))
            row = _row(seed, s, status, draw(st.floats(0.01, 5.0)), draw(st.integers(1, 50)),
                       stationary=draw(st.booleans()))  # fmt: skip
            rows.append(row)
            if status != "error":
                j0 = draw(st.floats(5.0, 50.0))
                js = draw(st.lists(st.floats(0.5, 5.0), min_size=0, max_size=4))
                its[row["run_id"]] = [(k, j, k + 1) for k, j in enumerate([j0, *js])]
    return rows, its


@pytest.mark.slow
@settings(max_examples=30, deadline=None)
@given(tables())
def test_success_matches_a_direct_computation_and_the_data_profile(tmp_path_factory, table):
    rows, its = table
    _, results, iterations = _write(tmp_path_factory.mktemp("hyp"), rows, its)
    for eps in prof.EPSILONS:
        got = {r["solver"]: r["success"] for r in prof.solver_table(results, iterations, eps)}
        want = _direct_solved(rows, its, eps)
        e = prof.evaluations_to_pass(results, iterations, eps)
        if not len(e):
            continue
        assert got == pytest.approx(want), eps
        final = {s: float(np.isfinite(e[s].to_numpy()).mean()) for s in e.columns}
        assert final == pytest.approx(want), eps


def test_evaluations_count_every_objective_call_once():
    import pandas as pd

    frame = pd.DataFrame({"solver": ["newton", "bfgs", "fd_bfgs", "fd_newton", "newton"],
                          "nfev": [3, 0, 900, 13, 1], "ngev": [0, 40, 5, 333, 2],
                          "nhev": [12, 0, 0, 10, None]})  # fmt: skip
    got = prof.evaluations(frame).tolist()
    # all calls; f-only FD: its f calls; FD Hessian from gradients: f and gradient calls
    assert got[:4] == [15.0, 40.0, 900.0, 346.0] and math.isnan(got[4])


def test_geometric_mean_of_ratios():
    import pandas as pd

    rows = [_row(s, solver, "converged", t, 1) for s, (a, b) in enumerate([(1, 2), (1, 8)])
            for solver, t in (("newton", a), ("bfgs", b))]  # fmt: skip
    its = pd.DataFrame([{"run_id": r["run_id"], "iteration": k, "J": j, "nfev": 1, "ngev": 0,
                         "nhev": 0, "wall_time_s": 0.1 * k}
                        for r in rows for k, j in ((0, 2.0), (1, 1.0))])  # fmt: skip
    table = prof.solver_table(pd.DataFrame(rows), its)
    assert table[1]["geomean_ratio"] == pytest.approx(4.0)  # sqrt(2 * 8)


def test_sweep_report_writes_summary_and_plots(csvs, capsys):
    results, _, _ = csvs
    assert cli.main(["sweep-report", str(results)]) == 0
    printed = capsys.readouterr().out
    files = sweeps.companions(results)
    for role in ("summary", "profile_time", "profile_evaluations", "data_profile", "median_J"):
        assert f"{role}: {files[role]}" in printed
        assert files[role].stat().st_size > (100 if role == "summary" else 10_000)
    text = files["summary"].read_text()
    assert "9 runs, 2 solvers, 4 complete problem instances" in text
    assert "1 incomplete instances left out" in text
    assert "| newton | 5 | 4 | 4 | 0 | 2 | 50% | 1.5 | 2 | 1 | 2 |" in text
    assert "| bfgs | 0.50 | 0.50 | 0.50 | 0.50 | 0.50 | 0.50 |" in text  # evaluations profile
    assert "![Data profiles](data_profile.png)" in text
    # Plots are PNGs with content (not checked pixel by pixel).
    assert files["profile_time"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sweep_report_errors_name_the_file(tmp_path, capsys):
    missing = tmp_path / "results.csv"
    assert cli.main(["sweep-report", str(missing)]) == common.ERROR_EXIT
    err = capsys.readouterr().err
    assert str(missing) in err and "results CSV" in err
    missing.write_text(",".join(sweeps.COLUMNS) + "\n")
    (tmp_path / "iterations.csv").write_text(",".join(sweeps.ITERATION_COLUMNS) + "\n")
    assert cli.main(["sweep-report", str(missing)]) == common.ERROR_EXIT
    assert "no runs yet" in capsys.readouterr().err


def test_profile_of_no_instances_is_nan():
    import pandas as pd

    out = prof.profile(pd.DataFrame({"newton": []}, dtype=float), [1.0])
    assert np.isnan(out.loc[1.0, "newton"])


def test_infeasible_iterates_count_neither_for_j_best_nor_for_the_j_test():
    """A constrained run's iterate that violates its rows (an augmented-Lagrangian inner
    iterate, IPOPT's restoration) may lie below the feasible optimum: it must not set
    J_best, nor pass the test."""
    import pandas as pd

    rows = pd.DataFrame([_row(0, "newton", "converged", 1.0, 3),
                         _row(0, "ipopt", "converged", 1.0, 3)])  # fmt: skip
    its = pd.DataFrame([
        {"run_id": rows.run_id[0], "iteration": k, "J": j, "constraint_violation": v}
        for k, j, v in ((0, 10.0, 0.0), (1, 1.0, 0.3), (2, 2.0, 0.0))
    ] + [
        {"run_id": rows.run_id[1], "iteration": k, "J": j, "constraint_violation": v}
        for k, j, v in ((0, 10.0, 0.0), (1, 2.0, 1e-7))
    ]).assign(nfev=1, ngev=0, nhev=0, wall_time_s=0.1)  # fmt: skip
    passed = prof.first_pass(rows, its, 1e-6)
    # J_best = 2 (feasible), not 1: both pass, newton at its feasible iterate 2
    assert passed.loc[rows.run_id[0], "iteration"] == 2.0
    assert passed.loc[rows.run_id[1], "iteration"] == 1.0
