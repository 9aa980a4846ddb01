"""``lienewton problems``, ``solve`` and ``compare``, and the output helpers of harness.output.

The JSON of ``solve`` is checked for being self-sufficient: the trajectory is rebuilt from it
with scipy's BSpline alone, the boundary poses come from the TOML file itself, and the cost is
recomputed with MuJoCo's ``mj_inverse`` (an engine independent of the project's dynamics).
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pytest
from regression import BUNDLED, CLOSED_CHAIN_BFGS_J
from scipy import integrate
from scipy.interpolate import BSpline

from lienewton import models, solvers
from lienewton.dynamics.build import build
from lienewton.harness import output as report
from lienewton.harness.cli import app as cli
from lienewton.harness.cli import common
from lienewton.harness.cli import solve as solve_cmd
from lienewton.models import problem as problems

REQUIRED_KEYS = {
    "schema", "problem", "solver", "converged", "status", "message", "iterations", "cost",
    "grad_norm", "wall_time_s", "joint_names", "passive_joints", "t_f", "degree", "knots",
    "control_points", "fixed", "weights", "quadrature",
}  # fmt: skip
TOL = 1e-2  # the CLI's default, the paper's ‖g‖ < 1e-2


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def solve_json(capsys, *argv: str) -> tuple[int, dict]:
    code, out, err = run(capsys, "solve", *argv, "--json")
    assert out.endswith("\n") and out.count("\n") == 1, "one JSON line on stdout, nothing else"
    return code, json.loads(out)


@pytest.fixture(scope="module")
def two_link_toml() -> dict:
    path = problems.resolve_problem("two_link")
    data = tomllib.loads(path.read_text())
    data["mjcf_path"] = str((path.parent / data["mjcf"]).resolve())
    return data


# --------------------------------------------------------------------------- independent checks


def splines(record: dict) -> list[BSpline]:
    knots = np.array(record["knots"])
    return [BSpline(knots, np.array(c), record["degree"]) for c in record["control_points"]]


def file_pose(mj: mujoco.MjModel, table: dict, names: list[str]) -> np.ndarray:
    """A [start]/[end] table of a problem file in SI units (hinge degrees -> radians)."""
    out = []
    for name in names:
        hinge = mj.jnt_type[mj.joint(name).id] == mujoco.mjtJoint.mjJNT_HINGE
        out.append(math.radians(table[name]) if hinge else float(table[name]))
    return np.array(out)


class MujocoCost:
    """ℓ(t) = Σ_k w_k τ_k(t)² with τ from ``mj_inverse`` along the JSON's splines."""

    def __init__(self, record: dict, mjcf: str):
        self.mj = mujoco.MjModel.from_xml_path(mjcf)
        self.data = mujoco.MjData(self.mj)
        self.q = splines(record)
        self.qd = [s.derivative(1) for s in self.q]
        self.qdd = [s.derivative(2) for s in self.q]
        ids = [self.mj.joint(n).id for n in record["joint_names"]]
        self.qadr = [self.mj.jnt_qposadr[i] for i in ids]
        self.vadr = [self.mj.jnt_dofadr[i] for i in ids]
        self.w = np.array(record["weights"])
        assert self.mj.nq == self.mj.nv == len(ids), "every joint is splined (a tree)"

    def __call__(self, t: float) -> float:
        d = self.data
        for j in range(len(self.q)):
            d.qpos[self.qadr[j]] = self.q[j](t)
            d.qvel[self.vadr[j]] = self.qd[j](t)
            d.qacc[self.vadr[j]] = self.qdd[j](t)
        mujoco.mj_inverse(self.mj, d)
        tau = d.qfrc_inverse[self.vadr]
        return float(self.w @ tau**2)

    def spans(self, record: dict) -> list[tuple[float, float]]:
        u = np.unique(record["knots"])
        return list(zip(u[:-1], u[1:], strict=True))

    def gauss_legendre(self, record: dict, points_per_span: int) -> float:
        x, w = np.polynomial.legendre.leggauss(points_per_span)
        total = 0.0
        for a, b in self.spans(record):
            h = (b - a) / 2
            total += sum(h * wi * self(a + h + h * xi) for xi, wi in zip(x, w, strict=True))
        return total

    def adaptive(self, record: dict) -> float:
        """scipy's adaptive quad span by span (q̈ has a kink at every knot)."""
        return sum(
            integrate.quad(self, a, b, epsabs=0.0, epsrel=1e-12, limit=200)[0]
            for a, b in self.spans(record)
        )


# --------------------------------------------------------------------------- solve --json


def test_solve_json_is_one_object_with_every_schema_key(capsys):
    code, out, err = run(capsys, "solve", "two_link", "--solver", "newton", "--json")
    assert code == 0
    record = json.loads(out)  # the whole of stdout is one object
    assert isinstance(record, dict)
    assert REQUIRED_KEYS <= set(record)
    assert record["schema"] == report.SOLVE_SCHEMA == "lienewton.solve/2"
    assert record["problem"] == "two_link"
    assert record["solver"] == "newton"
    assert record["joint_names"] == ["shoulder", "elbow"]
    assert record["passive_joints"] == []
    assert record["quadrature"] == {"rule": "gauss-legendre", "points_per_span": 10}
    assert record["weights"] == [1.0, 1.0]
    assert (record["t_f"], record["degree"]) == (1.0, 3)
    assert len(record["knots"]) == 9 + 3 + 1
    assert np.array(record["control_points"]).shape == (2, 9)
    assert np.array(record["fixed"]).shape == (2, 9)
    for token in ("NaN", "Infinity"):
        assert token not in out


def test_solve_json_converges_as_the_api_does(capsys):
    code, record = solve_json(capsys, "two_link", "--solver", "newton")
    direct = solvers.minimize(build(problems.load_problem("two_link")).objective, "newton", tol=TOL)
    assert code == 0
    assert record["converged"] is True and record["status"] == "converged"
    assert record["message"] == solvers.Status.CONVERGED.message
    assert record["iterations"] == direct.nit
    assert record["cost"] == pytest.approx(direct.fun, rel=1e-12)
    assert record["grad_norm"] == pytest.approx(direct.grad_norm, rel=1e-6)
    assert record["grad_norm"] <= TOL
    assert record["evaluations"]["hess"] == direct.nhev
    assert record["settings"] == {"tol": TOL, "criterion": "absolute", "max_iter": 200,
                                  "max_time_s": None}


def test_solve_json_trajectory_meets_the_files_boundary_conditions(capsys, two_link_toml):
    _, record = solve_json(capsys, "two_link", "--solver", "newton")
    mj = mujoco.MjModel.from_xml_path(two_link_toml["mjcf_path"])
    names = record["joint_names"]
    q0 = file_pose(mj, two_link_toml["start"], names)
    qf = file_pose(mj, two_link_toml["end"], names)
    np.testing.assert_allclose(q0, [-math.pi / 2, 0.0], atol=0)
    t_f = record["t_f"]
    assert t_f == two_link_toml["t_f"]
    q = splines(record)
    np.testing.assert_allclose([s(0.0) for s in q], q0, rtol=0, atol=1e-12)
    np.testing.assert_allclose([s(t_f) for s in q], qf, rtol=0, atol=1e-12)
    # at rest at both ends (eqs. 3–4: the two fixed control points per end coincide)
    for s in q:
        assert abs(s.derivative(1)(0.0)) < 1e-10 and abs(s.derivative(1)(t_f)) < 1e-10
    # ... and actually moves in between
    assert max(abs(s(0.5 * t_f) - s(0.0)) for s in q) > 0.5


def test_solve_json_fixed_marks_the_first_and_last_two_control_points(capsys, two_link_toml):
    _, record = solve_json(capsys, "two_link", "--solver", "newton")
    fixed = np.array(record["fixed"])
    C = np.array(record["control_points"])
    expected = np.array([True, True] + [False] * 5 + [True, True])
    assert fixed.dtype == bool
    np.testing.assert_array_equal(fixed, np.tile(expected, (2, 1)))
    mj = mujoco.MjModel.from_xml_path(two_link_toml["mjcf_path"])
    q0 = file_pose(mj, two_link_toml["start"], record["joint_names"])
    qf = file_pose(mj, two_link_toml["end"], record["joint_names"])
    np.testing.assert_array_equal(C[:, :2], np.stack([q0, q0], axis=1))
    np.testing.assert_array_equal(C[:, -2:], np.stack([qf, qf], axis=1))
    assert np.all(np.abs(C[:, 2:-2] - C[:, :1]) > 1e-3)  # the free ones moved off the start


def test_solve_json_cost_matches_mujoco_inverse_dynamics(capsys, two_link_toml):
    """J from the JSON alone: splines + mj_inverse + the quadrature the JSON names.

    The same rule (Gauss–Legendre, ``points_per_span`` nodes on each knot span), written
    here independently, must give ``cost`` to 1e-8 relative (measured: ~1e-15). The exact
    integral (scipy's adaptive quad) differs from it only by the rule's discretisation error,
    which the default 10 nodes per span keep below 1e-8 (6 nodes gave 3.4e-6 at the optimum).
    """
    _, record = solve_json(capsys, "two_link", "--solver", "newton")
    cost = MujocoCost(record, two_link_toml["mjcf_path"])
    K = record["quadrature"]["points_per_span"]
    same_rule = cost.gauss_legendre(record, K)
    assert same_rule == pytest.approx(record["cost"], rel=1e-8)
    exact = cost.adaptive(record)
    assert cost.gauss_legendre(record, 30) == pytest.approx(exact, rel=1e-11)
    assert exact == pytest.approx(record["cost"], rel=1e-8)


def test_solve_json_non_converging_run_exits_1(capsys):
    code, record = solve_json(capsys, "two_link", "--solver", "steepest_descent", "--max-iter", "3")
    assert code == common.NOT_CONVERGED_EXIT == 1
    assert record["converged"] is False
    assert record["status"] == "max_iter"
    assert record["message"] == solvers.Status.MAX_ITER.message
    assert record["iterations"] == 3
    assert record["grad_norm"] > TOL
    assert record["settings"]["max_iter"] == 3
    assert np.isfinite(record["cost"]) and record["cost"] > 0


def test_solve_control_points_option_changes_the_spline(capsys, two_link_toml):
    code, record = solve_json(capsys, "two_link", "--solver", "newton", "--control-points", "12")
    assert code == 0 and record["converged"] is True
    C = np.array(record["control_points"])
    assert C.shape == (2, 12)
    assert len(record["knots"]) == 12 + 3 + 1
    np.testing.assert_allclose(np.diff(np.unique(record["knots"])), 1 / 9, rtol=1e-12)
    expected = np.array([True, True] + [False] * 8 + [True, True])
    np.testing.assert_array_equal(record["fixed"], np.tile(expected, (2, 1)))
    mj = mujoco.MjModel.from_xml_path(two_link_toml["mjcf_path"])
    qf = file_pose(mj, two_link_toml["end"], record["joint_names"])
    np.testing.assert_allclose([s(1.0) for s in splines(record)], qf, atol=1e-12)
    cost = MujocoCost(record, two_link_toml["mjcf_path"])
    K = record["quadrature"]["points_per_span"]
    assert cost.gauss_legendre(record, K) == pytest.approx(record["cost"], rel=1e-8)


def test_solve_degree_option_changes_the_spline(capsys):
    code, record = solve_json(capsys, "two_link", "--solver", "newton", "--degree", "4")
    assert code == 0
    assert record["degree"] == 4
    assert len(record["knots"]) == 9 + 4 + 1
    assert record["knots"][:5] == [0.0] * 5 and record["knots"][-5:] == [1.0] * 5


def test_solve_accepts_a_toml_path(capsys, tmp_path, two_link_toml):
    path = tmp_path / "slow_lift.toml"
    path.write_text(
        f'mjcf = "{two_link_toml["mjcf_path"]}"\nt_f = 1.5\n'
        "[start]\nshoulder = -90.0\nelbow = 0.0\n"
        "[end]\nshoulder = 0.0\nelbow = 90.0\n"
        "[spline]\ncontrol_points = 7\n"
    )
    code, record = solve_json(capsys, str(path), "--solver", "bfgs")
    assert code == 0 and record["converged"] is True
    assert record["problem"] == "slow_lift"
    assert record["t_f"] == 1.5 and record["knots"][-1] == 1.5
    assert np.array(record["control_points"]).shape == (2, 7)
    cost = MujocoCost(record, two_link_toml["mjcf_path"])
    K = record["quadrature"]["points_per_span"]
    assert cost.gauss_legendre(record, K) == pytest.approx(record["cost"], rel=1e-8)


def test_solve_json_keeps_stray_prints_off_stdout(capsys, monkeypatch):
    real = solvers.minimize

    def chatty(*a, **k):
        print("progress that must not reach stdout")
        return real(*a, **k)

    monkeypatch.setattr(solvers, "minimize", chatty)
    code, out, err = run(capsys, "solve", "two_link", "--solver", "newton", "--json")
    assert code == 0
    assert json.loads(out)["converged"] is True
    assert "progress that must not reach stdout" in err


def test_solve_text_output_reports_the_run(capsys):
    code, out, err = run(capsys, "solve", "two_link", "--solver", "bfgs")
    direct = solvers.minimize(build(problems.load_problem("two_link")).objective, "bfgs", tol=TOL)
    assert code == 0 and err == ""
    fields = dict(line.split(":", 1) for line in out.splitlines())
    fields = {k: v.strip() for k, v in fields.items()}
    assert fields["solver"] == "bfgs"
    assert fields["status"].startswith("converged (")
    assert int(fields["iterations"]) == direct.nit
    assert float(fields["J"]) == pytest.approx(direct.fun, rel=1e-9)
    assert float(fields["‖g‖"].split()[0]) == pytest.approx(direct.grad_norm, rel=1e-3)
    assert float(fields["wall time"].split()[0]) >= 0
    assert fields["active bounds"].startswith("0 of 10 ")


def test_solve_text_output_of_a_non_converging_run_exits_1(capsys):
    code, out, _ = run(
        capsys, "solve", "two_link", "--solver", "steepest_descent", "--max-iter", "2"
    )
    assert code == 1
    assert "status:        max_iter (maximum number of iterations reached)" in out
    assert "iterations:    2" in out


# --------------------------------------------------------------------------- user errors


def one_line_error(err: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("lienewton: error: ")
    return lines[0]


@pytest.mark.parametrize(
    "argv",
    [
        ["solve", "two_link", "--solver", "newtn"],
        ["solve", "two_link", "--solver", "newtn", "--json"],
        ["compare", "two_link", "--solvers", "newton,newtn"],
    ],
)
def test_unknown_solver_is_a_one_line_error_naming_the_valid_ones(capsys, argv):
    code, out, err = run(capsys, *argv)
    assert code == common.ERROR_EXIT == 2
    assert out == ""
    line = one_line_error(err)
    assert "'newtn'" in line
    for name in solvers.METHODS:
        assert name in line


@pytest.mark.parametrize("cmd", [["solve", "no_such_problem", "--solver", "newton"], ["compare"]])
def test_unknown_problem_is_a_one_line_error_listing_the_bundled_ones(capsys, cmd):
    argv = cmd if len(cmd) > 1 else [*cmd, "no_such_problem"]
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == ""
    line = one_line_error(err)
    assert "'no_such_problem'" in line
    bundled = [p.stem for p in problems.bundled_problems()]
    assert bundled
    for name in bundled:
        assert name in line


@pytest.mark.parametrize(
    "extra, what",
    [
        (["--tol", "-1"], "--tol"),
        (["--tol", "nan"], "--tol"),
        (["--max-iter", "-1"], "--max-iter"),
        (["--max-time", "0"], "--max-time"),
        (["--control-points", "3"], "control points"),
        (["--degree", "0"], "degree"),
    ],
)
def test_bad_option_values_are_one_line_errors(capsys, extra, what):
    code, out, err = run(capsys, "solve", "two_link", "--solver", "newton", "--json", *extra)
    assert code == 2 and out == ""
    assert what in one_line_error(err)


# --------------------------------------------------------------------------- compare


def parse_table(out: str) -> list[list[str]]:
    lines = out.splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("Algorithm"))
    assert lines[header].split() == ["Algorithm", "Iterations", "Time", "(s)", "Final", "J",
                                     "‖g‖", "Status", "Harness", "‖pg‖"]  # fmt: skip
    assert set(lines[header + 1]) <= {"-", " "}
    # the table's rows, without the harness's column (its own tests:
    # tests/test_solvers_plugin_pkg.py) and the lines that follow the table
    width = len(lines[header + 1])
    body = [line for line in lines[header + 2 :] if not line.startswith("not run")
            and ": claims converged" not in line and len(line) <= width]  # fmt: skip
    return [line.split()[:6] for line in body]


def test_compare_prints_a_row_per_solver(capsys):
    # --max-time 1e6 (compare's default budget is 60 s): the iteration cap ends each run,
    # never the machine's load
    code, out, err = run(capsys, "compare", "two_link", "--max-iter", "2", "--max-time", "1e6")
    assert code == 0
    rows = parse_table(out)
    assert [r[0] for r in rows] == list(solvers.METHODS)
    obj = build(problems.load_problem("two_link")).objective
    by_name = {r[0]: r for r in rows}
    for name, (_, nit, time_s, J, g, status) in by_name.items():
        assert int(nit) == 2
        assert float(time_s) >= 0
        assert status == "max_iter"
        assert float(g) > TOL
        if not name.startswith("fd_"):
            direct = solvers.minimize(obj, name, tol=TOL, max_iter=2)
            assert float(J) == pytest.approx(direct.fun, rel=1e-9)
            assert float(g) == pytest.approx(direct.grad_norm, rel=1e-3)
    # finite differences of fun follow the analytic methods closely over two steps
    for name in ("newton", "bfgs"):
        assert float(by_name[f"fd_{name}"][3]) == pytest.approx(float(by_name[name][3]), rel=1e-5)


def test_compare_converged_newton_and_bfgs_agree_on_the_optimum(capsys):
    code, out, _ = run(capsys, "compare", "two_link", "--solvers", "newton,bfgs",
                       "--max-time", "1e6")  # convergence ends the runs, never the load
    assert code == 0
    rows = parse_table(out)
    assert [r[0] for r in rows] == ["newton", "bfgs"]
    assert [r[5] for r in rows] == ["converged", "converged"]
    (_, it_n, _, J_n, g_n, _), (_, it_b, _, J_b, g_b, _) = rows
    assert float(J_n) == pytest.approx(float(J_b), rel=1e-8)
    assert float(g_n) <= TOL and float(g_b) <= TOL
    assert int(it_n) < int(it_b)  # the paper: Newton takes fewer iterations than BFGS


def test_compare_run_out_of_time_shows_its_status(capsys):
    code, out, _ = run(
        capsys, "compare", "two_link", "--solvers", "fd_newton,fd_bfgs", "--max-time", "1e-3"
    )
    assert code == 0
    rows = parse_table(out)
    assert [r[0] for r in rows] == ["fd_newton", "fd_bfgs"]
    for _, _, time_s, J, g, status in rows:
        assert status == "budget_exhausted"
        assert float(time_s) >= 0.0005  # at least the 1 ms budget, to the printed 3 decimals
        assert float(g) > TOL
        assert float(J) > 63.0  # far from the optimum, J = 62.522...
    assert "converged" not in out


def test_compare_defaults_to_every_solver_with_a_60_s_budget(capsys, monkeypatch):
    calls = []
    real = solvers.minimize

    def spy(obj, method, **kwargs):
        calls.append((method, kwargs))
        return real(obj, method, tol=kwargs["tol"], max_iter=0)

    monkeypatch.setattr(solvers, "minimize", spy)
    code, out, _ = run(capsys, "compare", "two_link")
    assert code == 0
    assert [m for m, _ in calls] == list(solvers.METHODS)
    for _, kwargs in calls:
        assert kwargs == {"tol": TOL, "max_iter": None, "max_time": solve_cmd.COMPARE_MAX_TIME,
                          "criterion": "absolute"}  # the bundled paper problem's default
    assert solve_cmd.COMPARE_MAX_TIME == 60.0
    assert [r[0] for r in parse_table(out)] == list(solvers.METHODS)


def test_solve_has_no_default_time_budget(capsys, monkeypatch):
    calls = []
    real = solvers.minimize

    def spy(obj, method, **kwargs):
        calls.append(kwargs)
        return real(obj, method, **kwargs)

    monkeypatch.setattr(solvers, "minimize", spy)
    assert cli.main(["solve", "two_link", "--solver", "newton", "--max-iter", "1"]) == 1
    capsys.readouterr()
    assert calls == [{"tol": TOL, "max_iter": 1, "max_time": None, "criterion": "absolute"}]


# --------------------------------------------------------------------------- problems


def test_problems_lists_every_bundled_problem(capsys):
    code, out, _ = run(capsys, "problems")
    assert code == 0
    paths = problems.bundled_problems()
    lines = out.splitlines()
    assert lines[0].startswith(f"{len(paths)} bundled problem(s) in ")
    assert lines[1].split() == ["Problem", "Model", "Kind", "Independent", "joints", "Control",
                                "points", "Degree", "t_f", "(s)"]  # fmt: skip
    rows = [line.split() for line in lines[3:]]
    assert len(rows) == len(paths)
    for path, row in zip(paths, rows, strict=True):
        name, model, *kind, joints, m, k, t_f = row
        p = problems.load_problem(path)
        mj = models.load_mjcf(p.mjcf)
        assert name == p.name
        assert model == Path(p.mjcf).name
        assert kind == (["tree"] if not mj.equalities else [str(len(mj.equalities)), "loops"])
        assert int(joints) == (len(p.independent) or mj.n)
        assert (int(m), int(k), float(t_f)) == (p.control_points, p.degree, p.t_f)
    two_link = rows[[r[0] for r in rows].index("two_link")]
    assert two_link == ["two_link", "two_link.xml", "tree", "2", "9", "3", "1"]


# --------------------------------------------------------------------------- report helpers


def test_to_jsonable_turns_nan_and_inf_into_null_recursively():
    value = {
        "a": math.nan,
        "b": [math.inf, -math.inf, 1.5, (np.float64(np.nan), np.float32(2.0))],
        "c": np.array([[1.0, np.nan], [np.inf, -0.0]]),
        "d": {"e": np.int64(3), "f": np.bool_(True), 4: None},
        "g": "NaN",
    }
    out = report.to_jsonable(value)
    assert out == {
        "a": None,
        "b": [None, None, 1.5, [None, 2.0]],
        "c": [[1.0, None], [None, -0.0]],
        "d": {"e": 3, "f": True, "4": None},
        "g": "NaN",
    }
    assert type(out["d"]["e"]) is int and type(out["d"]["f"]) is bool
    text = report.dumps(value)
    assert json.loads(text) == out
    assert "NaN" not in text.replace('"NaN"', "") and "Infinity" not in text


def test_to_jsonable_rejects_unknown_types():
    with pytest.raises(TypeError, match="object"):
        report.to_jsonable({"x": object()})


def test_dumps_is_strict_json():
    assert report.dumps({"x": math.inf}) == '{"x": null}'
    # the sanitiser, not json's NaN extension, is what keeps the output valid
    with pytest.raises(ValueError):
        json.dumps({"x": math.inf}, allow_nan=False)


def test_solve_record_writes_non_finite_results_as_null():
    built = build(problems.load_problem("two_link"))
    obj = built.objective
    good = solvers.minimize(obj, "newton", tol=TOL, max_iter=1)
    bad = dataclasses.replace(
        good, fun=math.inf, grad_norm=math.nan, best_fun=math.inf, status=solvers.Status.NON_FINITE
    )
    x = bad.x.copy()
    x[0] = math.nan
    bad = dataclasses.replace(bad, x=x)
    record = json.loads(report.dumps(report.solve_record(built, "newton", bad)))
    assert record["cost"] is None and record["grad_norm"] is None and record["best_cost"] is None
    assert record["converged"] is False and record["status"] == "non_finite"
    # x[0] is the first free control point of the first joint: index n_fixed_start
    assert record["control_points"][0][obj.n_fixed_start] is None
    assert record["control_points"][0][0] == pytest.approx(-math.pi / 2, abs=1e-15)


def test_format_comparison_aligns_columns_and_prints_non_finite():
    obj = build(problems.load_problem("two_link")).objective
    r = solvers.minimize(obj, "newton", tol=TOL, max_iter=1)
    nan = dataclasses.replace(r, fun=math.nan, grad_norm=math.inf)
    text = report.format_comparison([("newton", r), ("a_long_method_name", nan)])
    lines = text.splitlines()
    assert len(lines) == 4
    assert len(lines[1]) == max(len(line) for line in lines)  # the rule spans every column
    assert lines[2].split()[:2] == ["newton", "1"]
    assert float(lines[2].split()[3]) == pytest.approx(r.fun, rel=1e-9)
    assert lines[3].split()[3:5] == ["nan", "inf"]
    # numeric columns are right-aligned: the Iterations cells end where its header ends
    end = lines[0].index("Iterations") + len("Iterations")
    assert lines[2][end - 1] == "1" and lines[3][end - 1] == "1"


@pytest.mark.parametrize("name, max_iter", [
    ("closed_chain", "200"), pytest.param("rower", "1000", marks=pytest.mark.slow)])
def test_compare_closed_chains_table(capsys, name, max_iter):
    """Table I style on the closed chains: Newton and BFGS converge (to the same J on the
    rower; closed_chain has two local minima, and BFGS reaches the lower one, J = 80.12
    against Newton's 92.43: tests/test_solvers_hygiene.py checks both are minima)."""
    code, out, _ = run(capsys, "compare", name, "--solvers", "newton,bfgs", "--max-iter",
                       max_iter, "--max-time", "1e6")  # the iteration cap decides, not the load
    assert code == 0
    rows = parse_table(out)
    assert [r[0] for r in rows] == ["newton", "bfgs"]
    assert [r[5] for r in rows] == ["converged", "converged"]
    (_, it_n, _, J_n, g_n, _), (_, it_b, _, J_b, g_b, _) = rows
    if name == "rower":
        assert float(J_n) == pytest.approx(float(J_b), rel=1e-5)
    else:
        assert float(J_b) == pytest.approx(CLOSED_CHAIN_BFGS_J.value, rel=1e-6)
        assert float(J_n) == pytest.approx(BUNDLED["closed_chain"].value[0], rel=1e-6)
    assert int(it_n) < int(it_b)
