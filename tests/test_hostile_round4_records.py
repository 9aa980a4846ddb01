"""Hostile input, audit round 4 (s36): records, report folders, sweep-report and
bench-history.

* a record whose method claimed convergence that the harness's own stationarity check did
  not confirm (item 2), and the ``stationarity`` block's type and shape;
* a key repeated in a record's JSON object, at any depth (item 5);
* sweep rows whose cells contradict each other: a non-finite cost on a stationary row, a
  ``converged`` claim with another status (item 7); CRLF line ends (item 12); duplicate rows
  named by their file (item 15c);
* ``report --force`` and a listed file changed since the report wrote it, or listed by a
  forged manifest (item 8a);
* ``bench-history`` on runs none of which carries a ratio (item 8b);
* a record naming a problem file whose content is not the one it was made from (item 13).

Each refusal is asserted exactly (file, key or line and column, what was expected) with
exit 2 and one stderr line; every file is written under tmp_path; no timing asserted.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import hashlib
import io
import json
from pathlib import Path

import pytest
from hostile_files import copy_pair, finished_sweep, refused, run, write_record

from lienewton.harness.cli.app import main
from lienewton.harness.report import staging
from lienewton.harness.report.folder import FIXED_FILES
from lienewton.harness.sweep import run as sweeps
from lienewton.harness.sweep import store
from lienewton.harness.sweep.spec import SweepError
from lienewton.harness.validation import record


def _solve(*extra: str) -> tuple[int, dict]:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
        code = main(["solve", "two_link", "--json", *extra])
    return code, json.loads(buf.getvalue())


@pytest.fixture(scope="module")
def records() -> dict[str, tuple[int, dict]]:
    """The two-link's records: "ok" (newton, converged and stationary) and "claim"
    (scipy trust-exact with gtol 1e10: its own test stops it at the initial guess, which the
    harness does not find stationary), each with its solve's exit code."""
    return {"ok": _solve(),
            "claim": _solve("--solver", "scipy_trust_exact", "--option", "gtol=1e10")}  # fmt: skip


# -- item 2: a claim of convergence the harness did not confirm ------------------------------


def test_a_record_the_harness_found_not_stationary_is_not_an_optimum(records, tmp_path,
                                                                     capsys):  # fmt: skip
    code, rec = records["claim"]
    st = rec["stationarity"]
    # the record's own account: the harness says not stationary, far above its threshold
    assert st["stationary"] is False and st["residual"] > 100 * st["threshold"]
    # the method's claim, as `solve --json` writes it (set here, so that the test holds
    # whatever the writer's status of such a run becomes)
    path = write_record(tmp_path / "claim.json", rec, converged=True, status="converged")
    why = (f"scipy_trust_exact claims converged, but the harness check found it NOT "
           f"stationary: residual ‖pg‖ {st['residual']:.3e} (threshold "
           f"{st['threshold']:.3g})")  # fmt: skip
    code, out, err = run(capsys, "validate", path)
    assert code == 1, err
    assert f"plan: as recorded, not an optimum: {why}\n" in out
    assert err == (f"lienewton: {path}: {why}; the verdict is on the plan as recorded, not an "
                   "optimum\n")  # fmt: skip
    code, out, err = run(capsys, "validate", path, "--json")
    assert code == 1, err
    assert json.loads(out)["plan_converged"] is False


def test_a_converged_stationary_record_is_still_an_optimum(records, tmp_path):
    _, rec = records["ok"]
    assert rec["stationarity"]["stationary"] is True
    built, x, checked = record.load_plan(write_record(tmp_path / "ok.json", rec))
    assert checked.not_converged is None and checked.stationarity["stationary"] is True
    # a record without the block (written before the harness measured) is judged on
    # converged alone
    old = copy.deepcopy(rec)
    del old["stationarity"]
    assert record.check_record(tmp_path / "old.json", old).not_converged is None


def test_a_constrained_claim_names_the_violation_too(records, tmp_path):
    _, rec = records["ok"]
    block = {"residual": 1e-14, "violation": 5.6, "complementarity": 5.6,
             "multipliers": "method", "threshold": 8.6e-5, "ctol": 1e-6, "stationary": False}
    checked = record.check_record(tmp_path / "c.json", dict(rec, stationarity=block))
    assert checked.not_converged == (
        "newton claims converged, but the harness check found it NOT stationary: residual "
        "‖pg‖ 1.000e-14 (threshold 8.6e-05), violation 5.600e+00, complementarity "
        "5.600e+00 (ctol 1e-06)"
    )


STATIONARITY_CASES = {
    "a list": ([1], "key 'stationarity': got [1] (list), expected an object with the keys "
               "residual, violation, complementarity, multipliers, threshold, ctol, "
               "stationary"),
    "no verdict": ({"drop": "stationary"}, "missing key 'stationarity.stationary'; expected "
                   "the harness's measure as `solve --json` writes it"),
    "an extra key": ({"extra": 1}, "key 'stationarity.extra': not a key of the stationarity "
                     "block; expected only residual, violation, complementarity, "
                     "multipliers, threshold, ctol, stationary"),
    "a string residual": ({"residual": "0"}, "key 'stationarity.residual': got '0' (str), "
                          "expected a finite number >= 0, or null (not finite when measured)"),
    "a negative threshold": ({"threshold": -1.0}, "key 'stationarity.threshold': got -1.0 "
                             "(float), expected a finite number >= 0"),
    "a null threshold": ({"threshold": None}, "key 'stationarity.threshold': got None "
                         "(NoneType), expected a finite number >= 0"),
    "unknown multipliers": ({"multipliers": "guess"}, "key 'stationarity.multipliers': got "
                            "'guess' (str), expected '' (no constraints), 'method' or "
                            "'least_squares'"),
    "a string verdict": ({"stationary": "yes"}, "key 'stationarity.stationary': got 'yes' "
                         "(str), expected true or false"),
    "a verdict its numbers contradict": (
        {"stationary": True, "residual": 1.0, "threshold": 1e-3},
        "key 'stationarity.stationary': got true, expected false from the block's own "
        "numbers (stationary exactly when the residual is at most the threshold)"),
    "stationary at a non-finite residual": (
        {"stationary": True, "residual": None},
        "key 'stationarity.stationary': got true, expected false from the block's own "
        "numbers (stationary exactly when the residual is at most the threshold)"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(STATIONARITY_CASES))
def test_the_stationarity_block_is_checked_by_type_and_shape(records, tmp_path, capsys, case):
    _, rec = records["ok"]
    change, message = STATIONARITY_CASES[case]
    if isinstance(change, dict):
        block = dict(rec["stationarity"])
        block.pop(change.pop("drop", None), None)
        block.update(change)
    else:
        block = change
    path = write_record(tmp_path / "s.json", rec, stationarity=block)
    refused(*run(capsys, "validate", path), f"{path}: {message}")


# -- item 5: a key repeated in a record -------------------------------------------------------


def test_a_repeated_top_level_key_is_refused_by_name(records, tmp_path, capsys):
    _, rec = records["ok"]
    text = json.dumps(rec)
    assert text.startswith('{"schema": ')
    path = tmp_path / "dup.json"
    path.write_text('{"cost": 1.0, ' + text[1:])  # the first value would be lost
    refused(*run(capsys, "validate", path),
            f"{path}: key 'cost': given more than once in one object; expected each key once "
            "(JSON would keep the last value and drop the others: an edited record?)")  # fmt: skip


def test_a_repeated_nested_key_is_refused_by_its_path(records, tmp_path):
    _, rec = records["ok"]
    text = json.dumps(rec)
    quad = '"quadrature": {'
    assert text.count(quad) == 1
    path = tmp_path / "dup2.json"
    path.write_text(text.replace(quad, quad + '"rule": "other", '))
    with pytest.raises(record.RecordError) as e:
        record.read_record(path)
    assert str(e.value) == (f"{path}: key 'quadrature.rule': given more than once in one "
                            "object; expected each key once (JSON would keep the last value "
                            "and drop the others: an edited record?)")  # fmt: skip
    # in a list of objects, the path names the element
    path.write_text('{"a": [{"b": 1}, {"c": 1, "c": 2}]}')
    with pytest.raises(record.RecordError, match=r"key 'a\[1\]\.c': given more than once"):
        record.read_record(path)


# -- item 13: another problem file than the record's -----------------------------------------


def test_a_record_naming_another_problem_file_says_its_hash_is_not_the_records(records,
                                                                              tmp_path,
                                                                              capsys):  # fmt: skip
    _, rec = records["ok"]
    other = tmp_path / "other.toml"
    other.write_text(Path(rec["problem_file"]).read_text() + "\n# another problem\n")
    got = hashlib.sha256(other.read_bytes()).hexdigest()
    path = write_record(tmp_path / "other.json", rec, problem_file=str(other))
    refused(*run(capsys, "validate", path),
            f"{path}: key 'problem_sha256': {other} hashes to sha256 {got[:12]}…, not the "
            f"record's {rec['problem_sha256'][:12]}… (its content is not the one the record "
            "was made from); expected the file the plan was solved for: solve again")  # fmt: skip


# -- item 7, 12, 15c: sweep CSVs --------------------------------------------------------------


@pytest.fixture(scope="module")
def converged(tmp_path_factory) -> Path:
    """A finished one-run sweep (Newton on the two-link, converged, stationary)."""
    return finished_sweep(tmp_path_factory.mktemp("converged"))


def edit_row(path: Path, **cells: str) -> None:
    """Set ``cells`` (column -> text) in the first data row of a results CSV."""
    lines = path.read_text().splitlines(keepends=True)
    header = lines[0].rstrip("\n").split(",")
    row = next(csv.reader([lines[1]]))
    for column, text in cells.items():
        row[header.index(column)] = text
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(row)
    lines[1] = buf.getvalue()
    path.write_text("".join(lines))


@pytest.mark.parametrize("cost", ["nan", "inf", "-inf"])
def test_a_stationary_row_with_a_non_finite_cost_is_refused(capsys, converged, tmp_path, cost):
    path = copy_pair(converged, tmp_path / "c")
    edit_row(path, cost=cost)
    code, out, err = run(capsys, "sweep-report", path)
    refused(code, out, err, f"{path}: line 2: column 'cost': got {float(cost)!r} on a "
            "stationary row, expected a finite number (the harness measured a finite J at "
            "that run's point)")  # fmt: skip
    assert not sweeps.companions(path)["summary"].exists()


def test_a_converged_claim_with_another_status_is_refused(capsys, converged, tmp_path):
    path = copy_pair(converged, tmp_path / "m")
    edit_row(path, status="max_iter")  # converged stays True
    refused(*run(capsys, "sweep-report", path),
            f"{path}: line 2: column 'converged': got True with status 'max_iter', expected "
            "False (a run has converged exactly when its status is 'converged')")  # fmt: skip
    edit_row(path, status="converged", converged="False")
    refused(*run(capsys, "sweep-report", path),
            f"{path}: line 2: column 'converged': got False with status 'converged', "
            "expected True (a run has converged exactly when its status is 'converged')")


def test_a_stationary_verdict_its_cells_contradict_is_refused(capsys, converged, tmp_path):
    path = copy_pair(converged, tmp_path / "s")
    edit_row(path, stationarity="1.0", stationarity_tol="0.001")
    refused(*run(capsys, "sweep-report", path),
            f"{path}: line 2: column 'stationarity': got 1.0 on a stationary row, expected a "
            "finite number at most its stationarity_tol 0.001 (the harness's verdict is that "
            "test)")  # fmt: skip
    edit_row(path, stationarity="0.0", status="error", converged="False")
    refused(*run(capsys, "sweep-report", path),
            f"{path}: line 2: column 'stationary': got True with status 'error', expected "
            "False (an error row has no point to measure)")  # fmt: skip


def test_legitimate_rows_stay_accepted(converged, tmp_path):
    """What the writer produces: an error row (status error, converged False, no numbers),
    and a plugin's claim the harness does not confirm (converged, not stationary, even at
    a non-finite J)."""
    path = copy_pair(converged, tmp_path / "ok")
    edit_row(path, stationary="False", cost="nan", stationarity="nan")
    frame = store.read_results(path)
    assert bool(frame["converged"].iloc[0]) and not bool(frame["stationary"].iloc[0])
    row = sweeps.read_results(converged).iloc[0].to_dict()
    error = {c: row[c] for c in ("run_id", "problem", "solver", "control_points", "degree",
                                 "points_per_span", "seed")}  # fmt: skip
    error.update(run_id=row["run_id"].replace("s0", "s1"), seed=1, status="error",
                 converged=False, message="two_link: ValueError: boom", wall_time_s=0.5)
    with open(path, "a") as f:
        f.write(store.format_row(error))
    frame = store.read_results(path)
    assert list(frame["status"]) == ["converged", "error"]


def _crlf(path: Path) -> None:
    path.write_bytes(path.read_bytes().replace(b"\n", b"\r\n"))


def test_a_crlf_results_csv_is_read_as_the_lf_one(capsys, converged, tmp_path):
    lf = copy_pair(converged, tmp_path / "lf" / "same")
    crlf = copy_pair(converged, tmp_path / "crlf" / "same")
    _crlf(crlf)
    _crlf(sweeps.companions(crlf)["iterations"])
    assert store.read_results(crlf).equals(store.read_results(lf))
    assert store.read_iterations(sweeps.companions(crlf)["iterations"]).equals(
        store.read_iterations(sweeps.companions(lf)["iterations"]))
    for path in (lf, crlf):
        code, _, err = run(capsys, "sweep-report", path)
        assert code == 0, err
    summary = sweeps.companions(crlf)["summary"].read_text()
    assert summary == sweeps.companions(lf)["summary"].read_text()
    assert "| newton | 1 | 1 | 1 | 0 | 1 | 100% |" in summary


def test_resume_refuses_crlf_line_ends_and_changes_nothing(converged, tmp_path):
    path = copy_pair(converged, tmp_path / "r")
    iterations = sweeps.companions(path)["iterations"]
    _crlf(path)
    _crlf(iterations)
    before = (path.read_bytes(), iterations.read_bytes())
    hint = "; give `lienewton sweep` another --out, or --force to start it anew"
    expected = ("CRLF line endings (re-saved by a spreadsheet or csv.writer?); --resume "
                "appends the sweep's LF lines and needs the LF line ends it wrote "
                "(sweep-report reads either): convert the file back, e.g. with dos2unix" + hint)
    with pytest.raises(SweepError) as e:
        store.ResultsFile(path, resume=True, force=False)
    assert str(e.value) == f"{path}: {expected}"
    with pytest.raises(SweepError) as e:
        store.IterationsFile(iterations, resume=True, keep=set())
    assert str(e.value) == f"{iterations}: {expected}"
    assert (path.read_bytes(), iterations.read_bytes()) == before


def test_duplicate_rows_are_named_by_their_file_and_line(capsys, converged, tmp_path):
    path = copy_pair(converged, tmp_path / "d")
    lines = path.read_text().splitlines(keepends=True)
    path.write_text(lines[0] + lines[1] + lines[1])
    run_id = lines[1].split(",")[0]
    refused(*run(capsys, "sweep-report", path),
            f"{path}: line 3: run {run_id!r} has more than one row (also line 2); expected "
            "one row per run (rows of two different sweeps?)")  # fmt: skip


# -- item 8a: report --force and the manifest's hashes ---------------------------------------


def _report_folder(tmp_path: Path, files: dict[str, bytes], hashes: dict[str, str]) -> Path:
    folder = tmp_path / "rep"
    folder.mkdir()
    for name, data in files.items():
        (folder / name).write_bytes(data)
    manifest = {"schema": staging.MANIFEST_SCHEMA, "files": hashes}
    (folder / staging.MANIFEST).write_text(json.dumps(manifest))
    return folder


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def _changed(folder: Path, name: str) -> str:
    return (f"report folder {folder}: {name} changed since the report wrote it (not the "
            "SHA-256 its manifest.json lists); --force deletes only the files the command "
            "wrote, and the folder is left as it was: move it or delete it yourself, or "
            "choose another --out")  # fmt: skip


def test_force_refuses_a_listed_file_edited_since_and_a_forged_listing(tmp_path):
    # summary.md as the report wrote it; angles.png edited since; notes.txt the user's,
    # listed by a forged manifest with a made-up hash
    folder = _report_folder(
        tmp_path,
        {"summary.md": b"# report\n", "angles.png": b"my own edit", "notes.txt": b"mine"},
        {"summary.md": _sha(b"# report\n"), "angles.png": _sha(b"png bytes"),
         "notes.txt": "0" * 64},
    )  # fmt: skip
    before = _snapshot(folder)
    with pytest.raises(staging.ReportFolderError) as e:
        staging.check_target(folder, True, FIXED_FILES)
    assert str(e.value) == _changed(folder, "angles.png (and 1 more: notes.txt)")
    assert staging.changed(folder) == ["angles.png", "notes.txt"]
    assert _snapshot(folder) == before


def test_commit_refuses_a_listed_file_edited_while_the_report_ran(tmp_path):
    folder = _report_folder(tmp_path, {"summary.md": b"old\n", "plot.png": b"old png"},
                            {"summary.md": _sha(b"old\n"), "plot.png": _sha(b"old png")})
    staging.check_target(folder, True, FIXED_FILES)  # as written: accepted
    (folder / "plot.png").write_bytes(b"edited meanwhile")
    before = _snapshot(folder)
    with pytest.raises(staging.ReportFolderError) as e:
        with staging.Staging(folder) as st:
            st.path("summary.md").write_text("new\n")
            st.commit(["summary.md"])
    assert str(e.value) == _changed(folder, "plot.png")
    assert _snapshot(folder) == before
    assert [p.name for p in tmp_path.iterdir()] == ["rep"]  # the staged folder is gone


def test_force_deletes_a_listed_file_it_wrote_and_keeps_the_users(tmp_path):
    folder = _report_folder(tmp_path, {"summary.md": b"old\n", "plot.png": b"old png",
                                       "mine.txt": b"user"},
                            {"summary.md": _sha(b"old\n"), "plot.png": _sha(b"old png")})
    staging.check_target(folder, True, FIXED_FILES)
    with staging.Staging(folder) as st:
        st.path("summary.md").write_text("new\n")
        st.commit(["summary.md"])
    assert sorted(p.name for p in folder.iterdir()) == ["manifest.json", "mine.txt",
                                                        "summary.md"]  # fmt: skip
    assert (folder / "mine.txt").read_bytes() == b"user"


def test_force_refuses_a_listed_name_that_is_now_a_folder(tmp_path):
    folder = _report_folder(tmp_path, {}, {"plot.png": _sha(b"png")})
    (folder / "plot.png").mkdir()
    (folder / "plot.png" / "keep.txt").write_text("mine")
    with pytest.raises(staging.ReportFolderError) as e:
        staging.check_target(folder, True, FIXED_FILES)
    assert str(e.value) == _changed(folder, "plot.png")


def test_report_force_keeps_an_edited_figure(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = ("report", "two_link", "--solvers", "newton", "--starts", "1", "--quick",
            "--out", "r")  # fmt: skip
    code, _, err = run(capsys, *args)
    assert code == 0, err
    figure = tmp_path / "r" / "angles_two_link.png"
    assert figure.is_file()
    figure.write_text("my own edited figure")
    before = _snapshot(tmp_path / "r")
    refused(*run(capsys, *args, "--force"), _changed(tmp_path / "r", "angles_two_link.png"))
    assert _snapshot(tmp_path / "r") == before


# -- item 8b: bench-history on runs without a ratio ------------------------------------------


def test_bench_history_refuses_runs_none_of_which_carries_a_ratio(tmp_path, capsys):
    folder = tmp_path / "bench"
    machine = folder / "Linux-CPython-3.11-64bit"
    machine.mkdir(parents=True)
    for i in (1, 2):
        run_data = {"datetime": f"2025-01-0{i}T00:00:00", "commit_info": {"id": "abc"},
                    "benchmarks": [{"fullname": "test_x", "extra_info": {}}]}  # fmt: skip
        (machine / f"000{i}_r.json").write_text(json.dumps(run_data))
    refused(*run(capsys, "bench-history", folder),
            f"{folder}: 2 stored runs but none carried a ratio (extra_info 'ratio' and "
            "'baseline', which tests/bench stores); expected at least one run of `python -m "
            "pytest tests/bench --benchmark-only --benchmark-autosave`, so that there is a "
            "ratio to judge")  # fmt: skip
