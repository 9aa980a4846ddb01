"""Hostile input to ``validate`` and its records (audit s35): a record whose run did not
converge, edited outcome and problem fields, integers beyond a float's range, a window
shorter than one replay step, a record not named ``.json``, and a ``loop_residual``
threshold on a tree.

Each refusal is asserted exactly (the file, the key, what was expected) with exit 2 and
nothing on stdout; an acceptance is checked against something independent of the code under
test (the solve's own exit code, the two-link's problem file, a replay at another window).
Every file is written under tmp_path; the records point at the bundled two-link problem.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from hostile_files import refused, run, write_record

from lienewton.dynamics.build import build
from lienewton.harness.cli.app import main
from lienewton.harness.validation import bounds, record
from lienewton.harness.validation import validate as V
from lienewton.harness.validation.rollout import replay
from lienewton.models import bundled_path
from lienewton.models.problem import load_problem

# the solvers' statuses, written out here (not read from the code under test)
STATUSES = ("converged, max_iter, budget_exhausted, line_search_failed, non_finite, "
            "indefinite, callback_stop, infeasible")  # fmt: skip
FINITE = "a finite number (within a float's range, |x| <= 1.8e308)"
BIG = 10**400  # JSON allows it; float() of it overflows


@pytest.fixture(scope="module")
def records(tmp_path_factory) -> dict[str, dict]:
    """The two-link's records: "ok" (converged) and "nc" (--max-iter 3: max_iter), with the
    exit codes of their solves (an independent account of whether each converged)."""
    import contextlib
    import io

    out = {}
    for name, extra in (("ok", ()), ("nc", ("--max-iter", "3"))):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
            code = main(["solve", "two_link", "--json", *extra])
        out[name] = {"code": code, "record": json.loads(buf.getvalue())}
    return out


# -- 1. a record whose run did not converge ---------------------------------------------------


def test_a_record_whose_run_did_not_converge_exits_1_naming_its_status(records, tmp_path,
                                                                       capsys):  # fmt: skip
    """The solve exited 1 (max_iter); validating its record replays the plan (its verdict
    is printed, said to be on the plan as recorded) and exits 1 too, with one stderr line."""
    nc = records["nc"]
    assert nc["code"] == 1 and nc["record"]["status"] == "max_iter"  # the solve's own account
    path = write_record(tmp_path / "nc.json", nc["record"])
    code, out, err = run(capsys, "validate", path)
    assert code == 1
    assert err == (f"lienewton: {path}: newton did not converge (max_iter, 3 iterations); the "
                   "verdict is on the plan as recorded, not an optimum\n")  # fmt: skip
    lines = out.splitlines()
    assert lines[-2] == ("plan: as recorded, not an optimum: newton did not converge "
                         "(max_iter, 3 iterations)")
    assert lines[-1].startswith("verdict: ")  # the plan's own verdict, whatever it is
    code, out, err = run(capsys, "validate", path, "--json")
    assert code == 1 and json.loads(out)["plan_converged"] is False
    assert err.endswith("the verdict is on the plan as recorded, not an optimum\n")


def test_a_converged_record_says_its_plan_converged(records, tmp_path, capsys):
    ok = records["ok"]
    assert ok["code"] == 0
    path = write_record(tmp_path / "ok.json", ok["record"])
    code, out, _ = run(capsys, "validate", path, "--json")
    v = json.loads(out)
    assert (code, v["verdict"], v["plan_converged"]) == (0, "pass", True)


def test_a_refinement_that_did_not_converge_is_not_an_optimum(records, tmp_path):
    """`solve --refine` exits 1 when its refinement stops short, even if the finest level
    converged: the record says so in its "refinement" block, and load_plan keeps it."""
    block = {"converged": False, "status": "max_levels"}
    path = write_record(tmp_path / "r.json", records["ok"]["record"], refinement=block)
    assert record.load_plan(path)[2].not_converged == "its refinement did not converge (max_levels)"
    path = write_record(tmp_path / "r.json", records["ok"]["record"])
    assert record.load_plan(path)[2].not_converged is None


def _fixed_flipped(rec: dict) -> list:
    fixed = copy.deepcopy(rec["fixed"])
    fixed[0][2] = True  # a free point claimed fixed
    return fixed


# key -> (value, the error after "<file>: key ")
EDITS = {
    "converged banana": ("converged", "banana",
                         "'converged': got 'banana' (str), expected true or false"),
    "converged null": ("converged", None,
                       "'converged': got None (NoneType), expected true or false"),
    "converged but max_iter": (
        "converged", True, "'converged': got true with status 'max_iter'; expected false (a "
        "run has converged exactly when its status is 'converged')"),
    "status 42": ("status", 42, f"'status': got 42 (int), expected one of {STATUSES}"),
    "status upper case": ("status", "MAX_ITER",
                          f"'status': got 'MAX_ITER' (str), expected one of {STATUSES}"),
    "iterations -5": ("iterations", -5, "'iterations': got -5 (int), expected an integer >= 0"),
    "iterations 2.5": ("iterations", 2.5,
                       "'iterations': got 2.5 (float), expected an integer >= 0"),
    "iterations true": ("iterations", True,
                        "'iterations': got True (bool), expected an integer >= 0"),
    "solver 7": ("solver", 7, "'solver': got 7 (int), expected the name of the method that ran"),
    "problem renamed": ("problem", "three_link", "'problem': got 'three_link', expected "
                        "'two_link', the name of {problem_file}"),
    "weights 1e9": ("weights", [1e9, 1e9], "'weights': got [1000000000.0, 1000000000.0], "
                    "expected [1.0, 1.0], the problem's force weights ([cost] weights)"),
    "weights text": ("weights", ["a", 1.0], f"'weights[0]': got 'a' (str), expected {FINITE}"),
    "units furlong": ("units", ["furlong", "parsec"], "'units': got ['furlong', 'parsec'], "
                      "expected ['rad', 'rad'], the units of the problem's joints (rad: hinge, "
                      "m: slide)"),
    "units one": ("units", ["rad"], "'units': got ['rad'] (list), expected a list of 2 strings"),
    "passive joints": ("passive_joints", ["elbow"], "'passive_joints': got ['elbow'], expected "
                       "[], the problem's joints that no actuator drives"),
    "passive joints text": ("passive_joints", "elbow",
                            "'passive_joints': got 'elbow' (str), expected a list of strings"),
    "fixed flipped": ("fixed", _fixed_flipped, "'fixed[0][2]': got true, expected false, the "
                      "problem's: shoulder's control point 2 is free"),
    "fixed ragged": ("fixed", [[True] * 9, [True] * 8], "'fixed': got [[True, True, True, "
                     "True, True, True, True, True, True], ... (list), expected 2 "
                     "rows of 9 true/false, one per joint and control point"),
    "fixed as 0/1": ("fixed", [[1] * 9, [1] * 9], "'fixed': got [[1, 1, 1, 1, 1, 1, 1, 1, 1], "
                     "[1, 1, 1, 1, 1, 1, 1, 1, 1]] (list), expected 2 rows of 9 true/false, "
                     "one per joint and control point"),
    "quadrature rule": ("quadrature", {"rule": "simpson", "points_per_span": 10},
                        "'quadrature.rule': got 'simpson' (str), expected 'gauss-legendre', "
                        "the rule of every solve"),
    "quadrature extra key": (
        "quadrature", {"rule": "gauss-legendre", "points_per_span": 10, "order": 4},
        "'quadrature.order': not a key of the record's quadrature; expected only 'rule' and "
        "'points_per_span'"),
    "refinement inconsistent": (
        "refinement", {"converged": True, "status": "max_levels"},
        "'refinement.converged': got true with status 'max_levels'; expected false (a run has "
        "converged exactly when its status is 'converged')"),
    "refinement status": (
        "refinement", {"converged": False, "status": "tired"},
        "'refinement.status': got 'tired' (str), expected one of converged, "
        "level_not_converged, max_control_points, max_levels, budget_exhausted"),
    # 2. integers beyond a float's range: refused by key, not an OverflowError
    "cost 1e400": ("cost", BIG, f"'cost': got an integer of 401 digits (100000000000...), "
                   f"expected {FINITE}"),
    "t_f 1e400": ("t_f", BIG, f"'t_f': got an integer of 401 digits (100000000000...), "
                  f"expected {FINITE}"),
    "t_f -1e400": ("t_f", -BIG, f"'t_f': got an integer of 401 digits (-10000000000...), "
                   f"expected {FINITE}"),
    "weights 1e400": ("weights", [1, BIG], f"'weights[1]': got an integer of 401 digits "
                      f"(100000000000...), expected {FINITE}"),
    "knots 1e400": ("knots", lambda r: r["knots"][:4] + [BIG] + r["knots"][5:],
                    f"'knots[4]': got an integer of 401 digits (100000000000...), "
                    f"expected {FINITE}"),
    "control point 1e400": ("control_points",
                            lambda r: [r["control_points"][0][:3] + [BIG]
                                       + r["control_points"][0][4:], r["control_points"][1]],
                            f"'control_points[0][3]': got an integer of 401 digits "
                            f"(100000000000...), expected {FINITE}"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(EDITS))
def test_an_edited_record_field_is_refused_by_key(records, tmp_path, capsys, case):
    """Each field edited alone: refused before any replay, naming the file and the key."""
    key, value, message = EDITS[case]
    base = records["nc" if case == "converged but max_iter" else "ok"]["record"]
    if callable(value):
        value = value(base)
    path = write_record(tmp_path / "r.json", base, **{key: value})
    message = message.replace("{problem_file}", base["problem_file"])
    refused(*run(capsys, "validate", path), f"{path}: key {message}")


def test_the_auditors_nc_edit_is_refused_at_its_first_edited_key(records, tmp_path, capsys):
    """nc_edit.json of the audit: five fields edited at once; the first checked is named."""
    path = write_record(tmp_path / "nc_edit.json", records["nc"]["record"], converged="banana",
                 status=42, iterations=-5, weights=[1e9, 1e9], units=["furlong", "parsec"])
    refused(*run(capsys, "validate", path),
            f"{path}: key 'converged': got 'banana' (str), expected true or false")


# -- 3. --window shorter than one replay step -------------------------------------------------


def test_a_window_shorter_than_the_chosen_step_is_refused_before_any_replay(records, tmp_path,
                                                                            capsys):  # fmt: skip
    path = write_record(tmp_path / "ok.json", records["ok"]["record"])
    refused(*run(capsys, "validate", path, "--window", "1e-9", "--threshold", "replay_error=0"),
            "--window: got 1e-09 s, shorter than the chosen replay step dt = 0.002 s; expected "
            "a window of at least one step, >= 0.002 s (a longer one is rounded to a whole "
            "number of steps)")  # fmt: skip


def test_a_window_shorter_than_the_given_timestep_is_refused_before_loading(tmp_path, capsys):
    """With --timestep the refusal comes first: the record does not even exist."""
    refused(*run(capsys, "validate", tmp_path / "absent.json", "--timestep", "0.002",
                 "--window", "0.001"),
            "--window: got 0.001 s, shorter than the --timestep dt = 0.002 s; expected a "
            "window of at least one step, >= 0.002 s (a longer one is rounded to a whole "
            "number of steps)")  # fmt: skip


@pytest.fixture(scope="module")
def two_link_plan(records):
    built = build(load_problem("two_link"))
    x = built.objective.parameters(np.array(records["ok"]["record"]["control_points"]).T)
    return built, x


def test_the_window_steps_bound(two_link_plan):
    assert bounds.window_steps(0.002, 0.002) == 1
    assert bounds.window_steps(0.002 * (1 - 1e-12), 0.002) == 1  # a rounding of one step
    assert bounds.window_steps(0.101, 0.002) == 50
    built, x = two_link_plan
    with pytest.raises(bounds.WindowError) as e:
        replay(built, x, 0.002, window=1e-9)
    assert str(e.value) == ("window: got 1e-09 s, shorter than the replay step dt = 0.002 s; "
                            "expected a window of at least one step, >= 0.002 s (a longer one "
                            "is rounded to a whole number of steps)")  # fmt: skip


def test_a_rounded_window_prints_the_window_it_used(two_link_plan):
    """0.101 s at dt = 2 ms is 50.5 steps, replayed as 50: the same defects as a 0.1 s
    window (the independent run), and the line and the JSON say 0.1 s."""
    built, x = two_link_plan
    v = V.validate(built, x, 0.002, window=0.101, tracking=False)
    asked = replay(built, x, 0.002, window=0.1)
    assert np.array_equal(v.windowed.window_defects, asked.window_defects)
    assert len(asked.window_defects) == 10  # restarts at 0.1, …, 0.9 s, and the end
    line = next(ln for ln in v.lines() if ln.startswith("windowed replay"))
    assert line.startswith("windowed replay dt = 2 ms, restarted from the plan every 0.1 s "
                           "(50 steps of dt: the window 0.101 s, rounded): max end-of-window "
                           "defect ")  # fmt: skip
    j = v.to_json()
    assert (j["window"], j["window_requested"]) == (0.1, 0.101)
    whole = V.validate(built, x, 0.002, window=5.0, tracking=False)  # longer than t_f = 1 s
    line = next(ln for ln in whole.lines() if ln.startswith("windowed replay"))
    assert "not restarted (the window 5 s is not shorter than t_f = 1 s)" in line


# -- 4. a record not named .json --------------------------------------------------------------


@pytest.mark.parametrize("name", ["r.JSON", "r.Json", "r.out", "record"])
def test_a_record_is_read_as_one_whatever_its_name(records, tmp_path, capsys, name):
    """Read as a record (by suffix in any case, or by content): its edited weights are
    refused by key, which only the record reader does (the TOML reader said "not valid TOML")."""
    path = write_record(tmp_path / name, records["ok"]["record"], weights=[2.0, 1.0])
    refused(*run(capsys, "validate", path),
            f"{path}: key 'weights': got [2.0, 1.0], expected [1.0, 1.0], the problem's force "
            "weights ([cost] weights)")  # fmt: skip


def test_a_file_that_is_neither_a_record_nor_a_problem_names_both(tmp_path, capsys):
    path = tmp_path / "notes.txt"
    path.write_text("hello world\n")
    code, out, err = run(capsys, "validate", path)
    refused(code, out, err, f"{path}: neither a `solve --json` record (a JSON object, starting "
            "with '{') nor a problem file (not valid TOML: Expected '=' after a key in a "
            "key/value pair (at line 1, column 7)); expected a record or a problem's TOML file")


def test_a_problem_file_not_named_toml_is_still_a_problem(tmp_path, capsys):
    """A TOML problem named .cfg: read as a problem (its structural threshold refusal is the
    problem path's, before any solve)."""
    text = bundled_path("two_link").with_suffix(".toml").read_text()
    path = tmp_path / "two_link.cfg"
    path.write_text(text.replace('mjcf = "two_link.xml"', f'mjcf = "{bundled_path("two_link")}"'))
    refused(*run(capsys, "validate", path, "--threshold", "target_error=1"),
            "--threshold: threshold 'target_error': problem 'two_link' has no [[target]], so no "
            "target_error criterion; expected a threshold of a criterion it has")  # fmt: skip


# -- 5. loop_residual on a tree ---------------------------------------------------------------

LOOP = ("--threshold: threshold 'loop_residual': problem 'two_link' has no loop, coupling or "
        "hold (no equality constraint in its replay model), so no loop_residual criterion; "
        "expected a threshold of a criterion it has")  # fmt: skip


def test_loop_residual_on_a_tree_is_refused_before_the_solve(capsys):
    refused(*run(capsys, "validate", "two_link", "--threshold", "loop_residual=1"), LOOP)


def test_loop_residual_on_a_tree_record_is_refused_before_any_replay(records, tmp_path, capsys):
    path = write_record(tmp_path / "ok.json", records["ok"]["record"])
    refused(*run(capsys, "validate", path, "--threshold", "loop_residual=1"), LOOP)


def test_loop_residual_of_a_closed_chain_is_accepted():
    V.check_applicable(build(load_problem("closed_chain")), {"loop_residual": 1.0})
