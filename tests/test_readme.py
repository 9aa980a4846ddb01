"""The README and the docs pages: their examples run as written and give what they say, and
their copied tables are the recorded runs'.

The README is the front page; the text it used to hold is in docs/ (guide.md,
problem_format.md, robots.md, results.md, ...), and each test below reads the page its text
is on.  The figures the pages quote are pinned once, in tests/regression.py.
"""

from __future__ import annotations

import importlib.metadata
import re
import shlex
from pathlib import Path

import pytest
from mdsections import code_blocks, page_section
from regression import ARX5, FOURBAR, TWO_LINK_J

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
PAPER_RECORD = DOCS / "record" / "paper" / "summary.md"


def _require_robosuite_models() -> None:
    try:
        importlib.metadata.distribution("robosuite-models")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("robosuite-models is not installed")


def test_readme_python_in_five_lines_runs():
    """The README's "Python in five lines" is five lines of code, and the top-level API gives
    the two-link optimum and a PASS verdict."""
    (block,) = code_blocks(page_section(README, "## Python in five lines"), "python")
    assert len([line for line in block.splitlines() if line.strip()]) == 5
    namespace: dict = {}
    exec(compile(block, str(README), "exec"), namespace)  # noqa: S102
    result, check = namespace["result"], namespace["check"]
    assert result.success
    assert result.fun == pytest.approx(TWO_LINK_J.value, rel=1e-9), TWO_LINK_J.explain(result.fun)
    assert check.verdict == "pass"


def test_guide_python_example_runs():
    blocks = code_blocks(page_section(DOCS / "guide.md", "## Using it from Python"), "python")
    assert blocks, "docs/guide.md has no Python example"
    namespace: dict = {}
    exec(compile(blocks[0], str(DOCS / "guide.md"), "exec"), namespace)  # noqa: S102
    result = namespace["result"]
    assert result.success and abs(result.fun - TWO_LINK_J.value) < 1e-6
    assert namespace["H"].shape == (5, 6, 6)


def test_four_bar_example_solves_and_validates(tmp_path):
    """docs/problem_format.md's worked four-bar: its MJCF and TOML blocks, written as files,
    solve and replay."""
    from lienewton.dynamics.build import build
    from lienewton.harness.validation import validate
    from lienewton.models.problem import load_problem
    from lienewton.solvers import minimize

    section = page_section(DOCS / "problem_format.md", "### Worked example: a four-bar linkage")
    xml = code_blocks(section, "xml")[0]
    toml = code_blocks(section, "toml")[0]
    (tmp_path / "fourbar.xml").write_text(xml)
    (tmp_path / "fourbar.toml").write_text(toml)
    built = build(load_problem(tmp_path / "fourbar.toml"))
    obj = built.objective
    newton = minimize(obj, method="newton")
    bfgs = minimize(obj, method="bfgs")
    J, nit = FOURBAR.value
    assert newton.success and bfgs.success and newton.nit == nit, FOURBAR.explain(newton.nit)
    assert abs(newton.fun - J) < 1e-6 and abs(bfgs.fun - newton.fun) < 1e-5 * newton.fun
    assert f"both converge to J = {J}" in section and f"Newton takes {nit} iterations" in section
    v = validate.validate(built, newton.x)
    assert v.order >= 1.8 and v.replay.max_error.max() <= 1e-4
    assert v.replay.loop_residual <= 1e-7


@pytest.mark.slow
def test_own_robot_walkthrough(tmp_path, capsys):
    """docs/robots.md: info refuses frictionloss with both fixes; the TOML solves and
    validates with the figures the page gives."""
    from lienewton.harness.cli.app import main

    _require_robosuite_models()
    section = (DOCS / "robots.md").read_text()
    spec = "package:robosuite-models/robosuite_models/assets/robots/arx5/robot.xml"
    assert main(["info", spec]) == 2
    out = capsys.readouterr().out
    assert "frictionloss=0.001 is not supported" in out and 'ignore = ["frictionloss"]' in out
    assert main(["info", spec, "--ignore", "frictionloss"]) == 0
    capsys.readouterr()
    toml = code_blocks(section, "toml")[0]
    path = tmp_path / "arx5.toml"
    path.write_text(toml)
    assert main(["solve", str(path)]) == 0  # newton by default
    out = capsys.readouterr().out
    nit, J = ARX5.value
    assert f"iterations:    {nit}" in out and f"J:             {J}" in out, ARX5.explain(out)
    assert f"{nit} iterations, J = {J}" in section
    assert main(["validate", str(path)]) == 0
    out = capsys.readouterr().out
    assert "verdict: PASS" in out and "decided by windowed" in out


@pytest.mark.slow
def test_readme_tour_runs_as_written(tmp_path, capsys, monkeypatch):
    """The README's two-minute tour on models/robots/arx5.toml: each `lienewton` line runs
    (the report into a temporary folder) and prints what its comment says."""
    from lienewton.harness.cli.app import main

    _require_robosuite_models()
    (block,) = code_blocks(page_section(README, "## A two-minute tour on a real arm"))
    lines = [line.split("#", 1) for line in block.splitlines() if "/lienewton " in line]
    assert [shlex.split(cmd)[1] for cmd, *_ in lines] == ["solve", "validate", "report"]
    monkeypatch.chdir(ROOT)  # the tour's paths are relative to the checkout
    nit, J = ARX5.value
    outs = {}
    for cmd, *comment in lines:
        args = shlex.split(cmd)[1:]
        if args[0] == "report":
            args[args.index("--out") + 1] = str(tmp_path / "arx5")
        assert main(args) == 0, cmd
        outs[args[0]] = capsys.readouterr().out, comment[0] if comment else ""
    out, comment = outs["solve"]
    assert f"newton: converged, {nit} iterations, J = {J}" in comment
    assert f"iterations:    {nit}" in out and f"J:             {J}" in out, ARX5.explain(out)
    out, comment = outs["validate"]
    assert "verdict: PASS" in comment and "verdict: PASS" in out
    for name in ("summary.md", "results.csv", "recording.rrd"):
        assert (tmp_path / "arx5" / name).is_file(), name


def _record_table(header: str) -> str:
    record = PAPER_RECORD.read_text()
    return record[record.index(header):].split("\n\n", 1)[0]


def test_results_paper_tables_are_the_recorded_run():
    """docs/results.md's `lienewton paper` tables are copied from docs/record/paper/summary.md."""
    section = page_section(DOCS / "results.md", "## What `lienewton paper` prints")
    for header in ("| Problem | Algorithm | Paper: iterations", "| Problem | Bundled ctrl pts"):
        assert _record_table(header) in section, f"the table {header!r} is not the record's"


def test_readme_headline_paper_rows_are_the_recorded_run():
    """The README's headline table is the record's header and some of its rows, verbatim."""
    table = _record_table("| Problem | Algorithm | Paper: iterations").splitlines()
    section = page_section(README, "## Headline figures")
    ours = [line for line in section.splitlines() if line.startswith("| ")]
    start = ours.index(table[0])
    rows = []
    for line in ours[start:]:
        if not line.startswith("| ") or line.startswith("| comparison"):
            break
        rows.append(line)
    assert rows[:2] == table[:2] and len(rows) > 2
    missing = [row for row in rows[2:] if row not in table[2:]]
    assert not missing, f"README headline rows not in {PAPER_RECORD}: {missing}"


def test_readme_limits_excerpt_is_the_reaching_problem_and_its_figures_are_the_docs():
    """The README's "Limits and targets" TOML lines are lines of the problem file the
    reaching test runs, and its before/after J are docs/limits.md's measured table."""
    text = page_section(README, "## Limits and targets")
    (block,) = code_blocks(text, "toml")
    problem = (ROOT / "models" / "robots" / "panda_reach.toml").read_text().splitlines()
    for line in block.splitlines():
        assert not line.strip() or line in problem, line
    limits = (DOCS / "limits.md").read_text()
    for figure in re.findall(r"\| (\d+\.\d{7}) \|", text):
        assert f"| {figure} |" in limits, figure
    assert len(re.findall(r"\| (\d+\.\d{7}) \|", text)) == 2
