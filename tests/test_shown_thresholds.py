"""What ``solve`` and ``compare`` print beside ‖g‖ and in the harness check is the threshold
the run was held to: the relative criterion's tol·max(1, |J|), and a ``ctol`` option given
with ``--option`` (harness/output.py, harness/validation/stationarity.py)."""

from __future__ import annotations

import contextlib
import io
import re

from lienewton.harness.cli import app as cli
from lienewton.harness.validation.stationarity import DEFAULT_CTOL, ctol_of


def _main(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(list(argv))
    return code, out.getvalue(), err.getvalue()


def _field(out: str, key: str) -> str:
    return re.search(rf"^{key}:\s+(.+)$", out, re.M).group(1)


def test_the_relative_threshold_is_printed_as_the_run_was_held_to_it():
    code, out, _ = _main("solve", "two_link", "--criterion", "relative", "--tol", "1e-6")
    assert code == 0
    J = float(_field(out, "J"))
    g = _field(out, "‖g‖")
    shown = re.fullmatch(r"(\S+) \(tol 1e-06·max\(1, \|J\|\) = (\S+), relative\)", g)
    assert shown, g
    threshold = float(shown.group(2))
    assert abs(threshold - 1e-6 * max(1.0, J)) <= 5e-3 * threshold  # 3 digits shown
    assert float(shown.group(1)) <= threshold
    check = re.search(r"^harness check: ‖pg‖ \S+ \(tol (\S+)\)", out, re.M)
    assert check and float(check.group(1)) == float(f"{threshold:.3g}")
    code, out, _ = _main("solve", "two_link")  # the paper's absolute test: as before
    assert code == 0 and _field(out, "‖g‖").endswith(" (tol 0.01)")


def test_compare_names_its_criterion():
    code, out, _ = _main("compare", "two_link", "--solvers", "newton", "--criterion",
                         "relative", "--tol", "1e-6")  # fmt: skip
    assert code == 0
    assert "10 free parameters; ‖pg‖ ≤ 1e-06·max(1, |J|) (relative)" in out.splitlines()[0]


def test_the_harness_check_holds_a_run_to_its_own_ctol():
    assert ctol_of(None) == ctol_of({}) == DEFAULT_CTOL
    assert ctol_of({"ctol": 1e-7, "c1": 0.1}) == ctol_of((("ctol", 1e-7),)) == 1e-7
    code, out, err = _main("solve", "panda_reach", "--option", "ctol=1e-7")
    assert code == 0, err
    check = _field(out, "harness check")
    assert "(ctol 1e-07; λ from method): stationary" in check, check
    violation = float(re.search(r"violation (\S+),", check).group(1))
    assert violation <= 1e-7
    code, out, _ = _main("solve", "panda_reach")
    assert code == 0 and "(ctol 1e-06; λ from method)" in _field(out, "harness check")


def test_the_control_point_range_starts_at_the_fewest_the_spline_takes():
    code, _, err = _main("solve", "two_link", "--control-points", "1001")
    assert code == 2
    assert "got 1001, expected an integer in [5, 1000] (the fewest this spline takes" in err
    code, _, err = _main("solve", "two_link", "--control-points", "4")
    assert code == 2 and "got 4, expected at least 5 control points" in err
