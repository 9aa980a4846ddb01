"""Hostile inputs to ``lienewton sweep`` and ``sweep-report``: each refused with one line of
our own naming the file, key or option and what was expected, before any file changes.

Tiny grids on the bundled two-link; every file under ``tmp_path``; no timing asserted.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hostile_files import NEWTON, copy_pair, finished_sweep

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness.cli import app as cli
from lienewton.harness.sweep import run as sweeps
from lienewton.harness.sweep import store
from lienewton.models.errors import ProblemError
from lienewton.models.problem import load_problem
from lienewton.solvers.errors import SolverError

ROOT = Path(__file__).resolve().parents[1]

BFGS = 'name = "b"\nproblems = ["two_link"]\nsolvers = ["bfgs"]\nmax_iter = 3\n'
RUN_ID = "two_link|newton|m9|k3|q10|s0"


def cli_run(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def refused(message: str) -> str:
    """What the CLI prints on stderr for a refusal: one line."""
    return f"lienewton: error: {message}\n"


@pytest.fixture(scope="module")
def converged(tmp_path_factory) -> Path:
    """A finished one-run sweep (Newton on the two-link, converged): its results.csv."""
    return finished_sweep(tmp_path_factory.mktemp("converged"))


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


# ------------------------------------------------------------ 1. iterations missing rows


def test_report_refuses_a_converged_run_whose_iterations_are_missing(capsys, converged,
                                                                     tmp_path):  # fmt: skip
    row = sweeps.read_results(converged).iloc[0]
    assert row["status"] == "converged" and bool(row["stationary"]) and row["iterations"] > 0
    # the complete pair: the run is solved (the reference the truncated pair is held to)
    whole = copy_pair(converged, tmp_path / "whole")
    code, _, err = cli_run(capsys, "sweep-report", whole)
    assert code == 0, err
    summary = (tmp_path / "whole" / "summary.md").read_text()
    assert "| newton | 1 | 1 | 1 | 0 | 1 | 100% |" in summary
    # header-only iterations (the auditor's sr/d): refused, nothing written
    cut = copy_pair(converged, tmp_path / "cut")
    iterations = sweeps.companions(cut)["iterations"]
    iterations.write_text(",".join(sweeps.ITERATION_COLUMNS) + "\n")
    before = snapshot(cut.parent)
    code, _, err = cli_run(capsys, "sweep-report", cut)
    assert code == 2
    assert err == refused(
        f"{iterations}: no rows for run id {RUN_ID!r} of {cut} (status converged after "
        f"{int(row['iterations'])} iterations); expected every run that is not an error to "
        "have its iterations (the complete iterations CSV of the same sweep)"
    )
    assert snapshot(cut.parent) == before  # no summary.md, no plots


def test_an_error_row_needs_no_iterations(converged, tmp_path):
    path = copy_pair(converged, tmp_path)
    spec = sweeps.load_sweep(converged.parent / "a.toml").runs()[0]
    bad = sweeps.error_row(spec, ValueError("boom"), 0.1) | {"run_id": RUN_ID + "x"}
    with open(path, "a") as fh:
        fh.write(sweeps.format_row(bad))
    frame = sweeps.read_results(path)
    store.check_iterations(frame, sweeps.read_iterations(sweeps.companions(path)["iterations"]),
                           path, "it.csv")  # fmt: skip


# ------------------------------------------------------------ 2a. perturbation unused


@pytest.mark.parametrize(
    ("extra", "got", "expected"),
    [
        ("starts = 2\nperturbation = 0.5\n", "0.5 (float) with starts = 2",
         "no 'perturbation' key when starts > 1 (a multi-start draws its own start points: "
         "the problem's x0, the minimum-jerk guess and seeded bumps of the two; it does not "
         "use perturbation)"),
        ("seeds = [0]\nperturbation = 0.5\n", "0.5 (float) with seeds = [0]",
         "a seed > 0 in 'seeds' for it to perturb, or no 'perturbation' key (seed 0 starts "
         "from the problem's own x0, unperturbed)"),
        ("perturbation = 0.2\n", "0.2 (float) with seeds = [0]",  # seeds default [0]
         "a seed > 0 in 'seeds' for it to perturb, or no 'perturbation' key (seed 0 starts "
         "from the problem's own x0, unperturbed)"),
    ],
)  # fmt: skip
def test_perturbation_where_no_start_uses_it_is_refused(capsys, tmp_path, extra, got,
                                                        expected):  # fmt: skip
    path = tmp_path / "s.toml"
    path.write_text(NEWTON + extra)
    message = f"{path}: key 'perturbation': got {got}, expected {expected}"
    with pytest.raises(ProblemError) as info:
        sweeps.load_sweep(path)
    assert str(info.value) == message
    code, _, err = cli_run(capsys, "sweep", path, "--out", tmp_path / "never.csv")
    assert (code, err) == (2, refused(message))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_perturbation_of_perturbed_single_starts_is_used(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(NEWTON + "seeds = [0, 1]\nperturbation = 0.5\n")
    assert [r.perturbation for r in sweeps.load_sweep(path).runs()] == [0.5, 0.5]
    path.write_text(NEWTON + "starts = 2\nseeds = [0, 1]\n")  # no key: nothing to refuse
    assert [r.starts for r in sweeps.load_sweep(path).runs()] == [2, 2]


# ------------------------------------------------------------ 2b. option values


@pytest.fixture(scope="module")
def two_link_objective():
    return build(load_problem("two_link"), threads=1).objective


@pytest.mark.parametrize(
    ("solver", "table", "key", "options"),
    [
        ("newton", 'beta = "x"', "options.newton.beta", {"beta": "x"}),
        ("newton", "c1 = 2.0", "options.newton.c1", {"c1": 2.0}),
        ("fd_newton", 'hessian = "nope"', "options.fd_newton.hessian", {"hessian": "nope"}),
        # each alone is valid; together c1 >= c2 breaks c1 in (0, c2)
        ("bfgs", "c1 = 0.5\nc2 = 0.4", "options.bfgs", {"c1": 0.5, "c2": 0.4}),
    ],
)  # fmt: skip
def test_option_values_are_refused_when_the_file_is_read(capsys, tmp_path, two_link_objective,
                                                         solver, table, key, options):  # fmt: skip
    # what the method itself says when a run is given these options (the run-time check)
    with pytest.raises(SolverError) as own:
        solvers.minimize(two_link_objective, solver, max_iter=1, **options)
    path = tmp_path / "s.toml"
    path.write_text(f'problems = ["two_link"]\nsolvers = ["{solver}"]\n'
                    f"[options.{solver}]\n{table}\n")  # fmt: skip
    message = f"{path}: key {key!r}: {own.value}"
    with pytest.raises(ProblemError) as info:
        sweeps.load_sweep(path)
    assert str(info.value) == message
    code, _, err = cli_run(capsys, "sweep", path, "--out", tmp_path / "never.csv")
    assert (code, err) == (2, refused(message))  # not exit 1 with error rows
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_valid_option_values_pass_and_reach_the_runs(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(NEWTON + "[options.newton]\nbeta = 1e-6\nc1 = 1e-3\n")
    (run,) = sweeps.load_sweep(path).runs()
    assert run.options == (("beta", 1e-6), ("c1", 1e-3))


# ------------------------------------------------------------ 2c. resume another sweep


def test_resume_refuses_another_sweeps_csv_and_changes_nothing(capsys, converged, tmp_path):
    out = copy_pair(converged, tmp_path / "out")
    with open(out, "ab") as fh:
        fh.write(b"two_link|newton|m9,two")  # a torn tail: it must not be cut either
    before = snapshot(out.parent)
    other = tmp_path / "b.toml"
    other.write_text(BFGS)
    code, _, err = cli_run(capsys, "sweep", other, "--out", out, "--resume", "--quiet")
    assert code == 2
    assert err == refused(
        f"{out}: --resume: run id {RUN_ID!r} is not a run of the sweep {other}; expected "
        "the results CSV of this sweep; give `lienewton sweep` another --out, or --force "
        "to start it anew"
    )
    assert snapshot(out.parent) == before
    # its own sweep resumes it: nothing to run, the torn tail cut
    code, out_text, err = cli_run(capsys, "sweep", converged.parent / "a.toml", "--out", out,
                                  "--resume", "--quiet", "--no-record", "--no-report")  # fmt: skip
    assert code == 0, err
    assert "1 runs (0 run now, 1 already done)" in out_text
    assert out.read_bytes() == converged.read_bytes()


# ------------------------------------------------------------ 2d. --out must be a .csv


@pytest.mark.parametrize("name", ["results.txt", "results"])
def test_out_must_end_in_csv(capsys, tmp_path, name):
    sweep = tmp_path / "a.toml"
    sweep.write_text(NEWTON)
    given = f"{tmp_path}/{name}"
    code, _, err = cli_run(capsys, "sweep", sweep, "--out", given)
    assert (code, err) == (2, refused(f"--out: got {given!r}, expected a path ending in .csv"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.toml"]


def test_out_naming_a_directory_is_refused(capsys, tmp_path):
    sweep = tmp_path / "a.toml"
    sweep.write_text(NEWTON)
    folder = tmp_path / "x.csv"
    folder.mkdir()
    code, _, err = cli_run(capsys, "sweep", sweep, "--out", folder)
    assert (code, err) == (2, refused(
        f"--out: {str(folder)!r} is a directory; expected the results CSV's path "
        f"(e.g. {folder / 'results.csv'})"))  # fmt: skip
    assert list(folder.iterdir()) == []


# ------------------------------------------------------------ 2e. --workers cap


def test_workers_above_the_cap_are_refused(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(sweeps.os, "cpu_count", lambda: 2)
    sweep = tmp_path / "a.toml"
    sweep.write_text(NEWTON)
    code, _, err = cli_run(capsys, "sweep", sweep, "--out", tmp_path / "r.csv",
                           "--workers", 100000)  # fmt: skip
    assert (code, err) == (2, refused(
        "--workers: got 100000, expected at most 8 (4 x the 2 CPUs os.cpu_count() reports)"))
    with pytest.raises(sweeps.SweepError, match=r"^--workers: got 9, expected at most 8 "):
        sweeps.run_sweep(sweeps.load_sweep(sweep), tmp_path / "r.csv", workers=9)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.toml"]


def test_workers_beyond_the_runs_to_do_are_capped_and_said(tmp_path, monkeypatch):
    monkeypatch.setattr(sweeps.os, "cpu_count", lambda: 2)
    calls = []

    def run_specs(todo, sink, **kw) -> None:  # records what the pool would be given
        calls.append((len(todo), kw["workers"]))

    monkeypatch.setattr(sweeps, "run_specs", run_specs)
    sweep = tmp_path / "a.toml"
    sweep.write_text(NEWTON)
    lines: list[str] = []
    sweeps.run_sweep(sweeps.load_sweep(sweep), tmp_path / "r.csv", workers=8, progress=False,
                     log=lines.append, record=False)  # fmt: skip
    assert lines == [f"sweep a: 1 runs, 0 already in {tmp_path / 'r.csv'}, 1 to run on 1 "
                     "local worker (--workers 8, capped at the 1 run(s) to do)"]  # fmt: skip
    assert calls == [(1, 2)]  # still a pool (crash isolation), which starts one process


# ------------------------------------------------------------ 3. messages


def test_report_header_mismatch_names_no_option_report_lacks(capsys, converged, tmp_path):
    path = copy_pair(converged, tmp_path)
    path.write_text("x,y\n1,2\n")
    code, _, err = cli_run(capsys, "sweep-report", path)
    assert (code, err) == (2, refused(
        f"{path}: not a sweep CSV of this version: header 'x,y', expected "
        f"{','.join(sweeps.COLUMNS)!r}"))  # fmt: skip
    # sweep --resume, which has them, still names them
    sweep = tmp_path / "a.toml"
    sweep.write_text(NEWTON)
    code, _, err = cli_run(capsys, "sweep", sweep, "--out", path, "--resume")
    assert code == 2 and err.endswith(
        "; give `lienewton sweep` another --out, or --force to start it anew\n")
    assert path.read_text() == "x,y\n1,2\n"


def test_report_of_a_directory_says_it_is_one(capsys, converged, tmp_path):
    folder = copy_pair(converged, tmp_path / "d").parent
    before = snapshot(folder)
    code, _, err = cli_run(capsys, "sweep-report", folder)
    assert (code, err) == (2, refused(
        f"{folder}: is a directory; expected the sweep's results CSV "
        f"(e.g. {folder / 'results.csv'})"))  # fmt: skip
    code, _, err = cli_run(capsys, "sweep-report", folder / "results.csv", "--iterations", folder)
    assert (code, err) == (2, refused(
        f"{folder}: is a directory; expected the sweep's iterations CSV "
        f"(e.g. {folder / 'iterations.csv'})"))  # fmt: skip
    assert snapshot(folder) == before


def test_the_degree_axis_keeps_a_files_spans(tmp_path):
    """A problem file with ``[spline] spans = 8, continuity = 1`` under ``degree = [3, 4,
    5]``: each run has 8 spans, m = 7·(k − 1) + k + 1 (as ``solve --degree``), and the
    built spline says so; a ``control_points`` axis still wins."""
    text = (ROOT / "models" / "robots" / "cartpole.toml").read_text().replace("spans = 32",
                                                                           "spans = 8")
    (tmp_path / "cp8.toml").write_text(text)
    (tmp_path / "s.toml").write_text('problems = ["cp8.toml"]\nsolvers = ["newton"]\n'
                                     "degree = [3, 4, 5]\n")  # fmt: skip
    runs = sweeps.load_sweep(tmp_path / "s.toml").runs()
    assert [(r.degree, r.control_points) for r in runs] == [(3, 18), (4, 26), (5, 34)]
    for r in runs:
        p = r.problem.replace(control_points=r.control_points, degree=r.degree)
        spline = build(p).objective.spline
        assert len(spline.spans) == 8 and spline.degree == r.degree
    (tmp_path / "s.toml").write_text('problems = ["cp8.toml"]\nsolvers = ["newton"]\n'
                                     "degree = [4]\ncontrol_points = [29]\n")  # fmt: skip
    assert [r.control_points for r in sweeps.load_sweep(tmp_path / "s.toml").runs()] == [29]
