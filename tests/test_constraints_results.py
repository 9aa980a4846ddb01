"""A constrained run's results where users read them: ``solve`` (text and ``--json``),
results.csv and iterations.csv (issue 19's results plumbing).

The numbers are the solver's own (``Result.constraint_violation``, ``outer_iterations``,
``multiplier_norm``, ``worst_constraint``) and are checked against a direct evaluation of
the rows at the returned plan; sweep files written before the columns existed still read,
with the values of an unconstrained run.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness import output
from lienewton.harness.cli import app as cli
from lienewton.harness.sweep import runner, store
from lienewton.models.problem import load_problem

LIMITS = {"shoulder": (-9.7, 9.7), "elbow": (-9.7, 9.7)}


@pytest.fixture(scope="module")
def constrained():
    built = build(load_problem("two_link").replace(force_limits=LIMITS))
    return built, solvers.minimize(built.objective, method="newton", tol=1e-6,
                                   criterion="relative")  # fmt: skip


def _violation(obj, x) -> float:
    c = obj.constraints.values(x)
    return float(np.maximum(np.maximum(obj.constraints.lower - c,
                                       c - obj.constraints.upper), 0).max())  # fmt: skip


def test_solve_record_carries_the_constraint_keys(constrained):
    built, result = constrained
    record = json.loads(output.dumps(output.solve_record(built, "newton", result)))
    assert record["constraint_violation"] == pytest.approx(_violation(built.objective, result.x),
                                                           rel=1e-12, abs=1e-15)  # fmt: skip
    assert record["outer_iterations"] == result.outer_iterations > 0
    assert record["multiplier_norm"] == pytest.approx(np.abs(result.multipliers).max())
    assert record["worst_constraint"] == result.worst_constraint
    plain = build(load_problem("two_link"))
    r0 = solvers.minimize(plain.objective, method="newton")
    rec0 = output.solve_record(plain, "newton", r0)
    assert (rec0["constraint_violation"], rec0["outer_iterations"], rec0["multiplier_norm"],
            rec0["worst_constraint"]) == (0.0, 0, 0.0, "")  # fmt: skip


def test_solve_record_marks_a_free_end_as_free():
    from test_targets import _two_link_target

    p = load_problem("two_link")
    half = np.deg2rad(60.0) / 2
    built = build(p.replace(end={"shoulder": 0.0}, targets=_two_link_target(
        p, None, orientation=(float(np.cos(half)), 0.0, -float(np.sin(half)), 0.0))))  # fmt: skip
    result = solvers.minimize(built.objective, method="newton", max_iter=1)
    fixed = np.array(output.solve_record(built, "newton", result)["fixed"])
    assert fixed[0].tolist() == [True, True] + [False] * 5 + [True, True]  # the shoulder
    assert fixed[1].tolist() == [True, True] + [False] * 7  # the elbow: a free end


def test_solve_text_prints_the_violation_and_the_between_node_excess(tmp_path, capsys):
    toml = tmp_path / "limited.toml"
    toml.write_text(
        f'mjcf = "{load_problem("two_link").mjcf}"\nt_f = 1.0\n'
        "[start]\nshoulder = -90.0\nelbow = 0.0\n[end]\nshoulder = 0.0\nelbow = 90.0\n"
        "[spline]\ncontrol_points = 9\n[limits.force]\nshoulder = 9.7\nelbow = 9.7\n"
    )
    code = cli.main(["solve", str(toml), "--tol", "1e-6"])
    out = capsys.readouterr().out
    assert code == 0
    line = next(ln for ln in out.splitlines() if ln.startswith("constraints:"))
    assert "outer iterations" in line and "‖λ‖∞" in line
    between = next(ln for ln in out.splitlines() if ln.startswith("between nodes:"))
    assert "on a grid 10 times finer" in between


def test_sweep_rows_and_iterations_carry_the_constraint_columns(tmp_path, constrained):
    _, result = constrained
    cols = runner._constraint_columns(result)
    assert cols == {"constraint_violation": result.constraint_violation,
                    "outer_iterations": result.outer_iterations,
                    "multiplier_norm": result.multiplier_norm}  # fmt: skip
    history = runner._history(result)
    assert len(history[0]) == len(store.ITERATION_COLUMNS) - 1
    i_v, i_o = (store.ITERATION_COLUMNS.index(c) - 1 for c in ("constraint_violation", "outer"))
    assert [h[i_o] for h in history] == [int(r.outer) for r in result.history]
    assert history[-1][i_v] == pytest.approx(result.history[-1].violation)
    # a results row and its iterations, written and read back
    row = {c: None for c in store.COLUMNS} | cols | {
        "run_id": "two_link|newton|m9|k3|q10|s0", "problem": "two_link", "solver": "newton",
        "status": "converged", "converged": True, "message": "ok", "stationary": True,
        # a stationary row's own figures (the reader checks them against its verdict)
        "cost": result.fun, "stationarity": 0.0, "stationarity_tol": 1e-2,
    }  # fmt: skip
    path = tmp_path / "results.csv"
    path.write_text(",".join(store.COLUMNS) + "\n" + store.format_row(row))
    back = store.read_results(path)
    assert back["outer_iterations"].iloc[0] == result.outer_iterations
    assert back["constraint_violation"].iloc[0] == result.constraint_violation
    its = tmp_path / "iterations.csv"
    its.write_text(",".join(store.ITERATION_COLUMNS) + "\n"
                   + store.format_iterations(row["run_id"], history))  # fmt: skip
    frame = store.read_iterations(its)
    assert frame["outer"].tolist() == [int(r.outer) for r in result.history]


def test_sweep_files_written_before_the_constraint_columns_still_read(tmp_path):
    legacy = [c for c in store.COLUMNS if c not in store.ADDED_COLUMNS]
    row = {"run_id": "p|newton|m5|k3|q10|s0", "problem": "p", "solver": "newton",
           "control_points": 5, "degree": 3, "points_per_span": 10, "seed": 0,
           "status": "converged", "converged": True, "message": "ok", "iterations": 3,
           "nfev": 4, "ngev": 4, "nhev": 3, "cost": 1.5, "grad_norm": 1e-3, "best_cost": 1.5,
           "stationarity": 1e-3, "stationarity_violation": 0.0, "stationary": True,
           "stationarity_tol": 1e-2, "time_to_best_s": 0.1, "wall_time_s": 0.2}  # fmt: skip
    path = tmp_path / "results.csv"
    path.write_text(",".join(legacy) + "\n" + ",".join(str(row[c]) for c in legacy) + "\n")
    frame = store.read_results(path)
    assert list(frame.columns) == list(store.COLUMNS)
    assert frame["constraint_violation"].iloc[0] == 0.0
    assert frame["outer_iterations"].iloc[0] == 0 and frame["multiplier_norm"].iloc[0] == 0.0
    assert frame["cost"].iloc[0] == 1.5 and frame["iterations"].iloc[0] == 3
    it_legacy = [c for c in store.ITERATION_COLUMNS if c not in store.ADDED_ITERATION_COLUMNS]
    its = tmp_path / "iterations.csv"
    its.write_text(",".join(it_legacy) + "\n" + "p|newton|m5|k3|q10|s0,0,2.0,0.5,0.1,1,0,0,0.01\n")
    frame = store.read_iterations(its)
    assert list(frame.columns) == list(store.ITERATION_COLUMNS)
    assert frame["outer"].iloc[0] == 0 and frame["J"].iloc[0] == 2.0
