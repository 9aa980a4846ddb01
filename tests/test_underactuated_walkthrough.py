"""The underactuated walk-throughs run as written (issue 24, slow tier): the README's acrobot
("Underactuated systems") and docs/underactuated.md's cart-pole, from `info` to `report`.

Each `lienewton` line of the page's code block is run in-process through the command line's
``main`` (the report into a temporary folder), and what its comment and the page's text say
is checked against what it prints: `info`'s verdict on the passive joints, `solve`'s status
and J, `validate`'s verdict and the passive torque it measures by MuJoCo's inverse dynamics,
and the report folder's files.  The figures themselves are checked against independent
computations in tests/test_underactuated_solves.py (a CasADi + IPOPT transcription, MuJoCo's
replay) and tests/test_underactuated.py (``mj_inverse``, central differences).
"""

from __future__ import annotations

import importlib.metadata
import re
import shlex
import sys
from pathlib import Path

import pytest
from mdsections import code_blocks, page_section

from lienewton.harness.cli.app import main
from lienewton.harness.cli.common import NOT_CONVERGED_EXIT

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
UNDERACTUATED = ROOT / "docs" / "underactuated.md"
# What every report folder holds (docs/guide.md, reports), and the snapshot figure the page
# shows, by problem name.
REPORT_FILES = ("summary.md", "results.csv", "iterations.csv", "manifest.json", "recording.rrd")


def _commands(section: str) -> list[tuple[list[str], str]]:
    """The section's one code block as (arguments after `lienewton`, comment) per line."""
    (block,) = code_blocks(section)
    out = []
    for line in block.splitlines():
        if "/lienewton " not in line:
            continue
        cmd, _, comment = line.partition("#")
        out.append((shlex.split(cmd)[1:], comment.strip()))
    return out


def _require_dm_control() -> None:
    try:
        importlib.metadata.distribution("dm-control")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("dm-control is not installed (pip install -e '.[robots]')")


def _run(commands, tmp_path: Path, capsys) -> dict[str, tuple[int, str, str, Path | None]]:
    """Run each command (a report into tmp_path) from the checkout: {command: (exit code,
    stdout, comment, report folder)}.

    A report also gets ``--budget 1e6``, as tests/test_paper.py's runs do: its starts then
    end at the iteration cap (report's MAX_ITER) or at convergence, never at the 30 s
    default budget per run, so which start is kept (and whether any converges) does not
    depend on the machine's load.  The page's command, run by a reader on an idle machine,
    ends the same way within its default budget."""
    outs = {}
    for args, comment in commands:
        args = list(args)
        folder = None
        if args[0] == "report":
            i = args.index("--out") + 1
            folder = tmp_path / Path(args[i]).name
            args[i] = str(folder)
            assert "--budget" not in args and "--quick" not in args, args
            args += ["--budget", "1e6"]
        code = main(args)
        captured = capsys.readouterr()
        if code != 0:  # validate's FAIL, or an error: what it said, for a failure's report
            print(f"lienewton {' '.join(args)} exited {code}:\n{captured.err}", file=sys.stderr)
        outs[args[0]] = code, captured.out, comment, folder
    return outs


def _line(out: str, prefix: str) -> str:
    (line,) = [line for line in out.splitlines() if line.startswith(prefix)]
    return line


def _printed_J(out: str) -> str:
    return _line(out, "J:").split()[1]


def _rounds_to(quoted: str, value: float) -> bool:
    """True if the text's ``quoted`` number is ``value`` rounded to the figures it shows
    (within 0.6 of its last digit: ``value`` is itself printed to 3 figures)."""
    mantissa, _, exponent = quoted.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    unit = 10.0 ** (int(exponent or 0) - decimals)
    return abs(float(quoted) - value) <= 0.6 * unit


def _check_report(folder: Path, name: str, verdict: str) -> None:
    for file in (*REPORT_FILES, f"snapshots_{name}.png"):
        assert (folder / file).is_file(), f"{folder} has no {file}"
    summary = (folder / "summary.md").read_text()
    assert f"verdict: {verdict}" in summary


# report's 4 starts each run to convergence or to its 1000-iteration cap (--budget 1e6):
# the whole test took 190 s with the machine's other core busy, and over 300 s (the
# default timeout) with both busy
@pytest.mark.timeout(900)
def test_readme_acrobot_runs_as_written(tmp_path, capsys, monkeypatch):
    """README "Underactuated systems": info poses the passive shoulder, Newton's augmented
    Lagrangian converges to the J the comment gives, validate says FAIL because MuJoCo clamps
    the 2 N·m motor (the text's reason), with the passive torque the text quotes."""
    _require_dm_control()
    section = page_section(README, "## Underactuated systems")
    commands = _commands(section)
    assert [args[0] for args, _ in commands] == ["info", "solve", "validate", "report"]
    monkeypatch.chdir(ROOT)  # the commands' paths are relative to the checkout
    outs = _run(commands, tmp_path, capsys)

    code, out, comment, _ = outs["info"]
    quoted = "usable with constraints: passive joints ['shoulder']"
    assert code == 0 and quoted in comment and quoted in out.splitlines()[-1]

    # The figures the text quotes are those of the commands, to the accuracy of the solve:
    # 821 iterations of the augmented Lagrangian (912 when the text was first written) end
    # at the stopping test (relative 1e-6), and their last bits can differ across machines
    # (J 28.2302138 then, 28.2302184 on a fresh clone, 28.23021902 now), so J is compared to
    # 1e-6 relative and the figures that follow from the plan to 1 %.
    code, out, comment, _ = outs["solve"]
    assert code == 0 and _line(out, "status:").split()[1] == "converged"
    assert comment.startswith("converged, J = "), comment
    quoted_J = float(comment.removeprefix("converged, J = "))
    assert abs(float(_printed_J(out)) - quoted_J) <= 1e-6 * quoted_J, (comment, _line(out, "J:"))

    code, out, comment, _ = outs["validate"]
    verdict = _line(out, "verdict:")
    assert code == NOT_CONVERGED_EXIT and comment == "verdict: FAIL (clamped)"
    assert verdict.startswith("verdict: FAIL") and "clamped" in verdict
    clamp = re.search(r"clamped ([0-9.]+) > 1e-02", verdict)
    text_clamp = re.search(r"`clamped ([0-9.]+) > 1e-02`", section)
    assert clamp and text_clamp, verdict
    assert float(clamp.group(1)) == pytest.approx(float(text_clamp.group(1)), rel=1e-2)
    at_points = re.search(r"max (\S+) at the (\d+) collocation points", out)
    between = re.search(r"torque (\S+) N·m \(at t", out)
    text = re.search(r"passive torque is (\S+) N·m at the (\d+) collocation points and (\S+) "
                     r"N·m between them", " ".join(section.split()))  # fmt: skip
    assert at_points and between and text, out
    assert at_points.group(2) == text.group(2)
    assert float(at_points.group(1)) <= 1e-6 and float(text.group(1)) <= 1e-6  # ≤ ctol
    assert float(between.group(1)) == pytest.approx(float(text.group(3)), rel=1e-2)

    code, out, _, folder = outs["report"]
    assert code == 0 and folder is not None, out
    _check_report(folder, "acrobot", "FAIL")
    assert "figures/snapshots_acrobot.png" in section
    assert (ROOT / "docs" / "figures" / "snapshots_acrobot.png").is_file()


def test_cartpole_walkthrough_runs_as_written(tmp_path, capsys, monkeypatch):
    """docs/underactuated.md "Walkthrough": the cart-pole with its ±10 N motor as a hard
    constraint converges (the comment's J, the text's iterations and outer iterations) and
    passes, decided by the windowed replay, with the passive torque and defects the text
    quotes."""
    _require_dm_control()
    section = page_section(UNDERACTUATED, "## Walkthrough: the cart-pole from `info` to `report`")
    text = " ".join(section.split())
    commands = _commands(section)
    assert [args[0] for args, _ in commands] == ["info", "solve", "validate", "report"]
    monkeypatch.chdir(ROOT)
    outs = _run(commands, tmp_path, capsys)

    code, out, comment, _ = outs["info"]
    quoted = "usable with constraints: passive joints ['hinge_1']"
    assert code == 0 and quoted in comment and quoted in out.splitlines()[-1]

    code, out, comment, _ = outs["solve"]
    J = _printed_J(out)
    assert code == 0 and _line(out, "status:").split()[1] == "converged"
    digits = comment.split("J = ")[1]
    assert comment.startswith("converged, J = ") and J.startswith(digits), (comment, J)
    nit = _line(out, "iterations:").split()[1]
    outer = re.search(r"(\d+) outer iterations", out)
    assert outer and f"{nit} iterations, {outer.group(1)} outer, J = {J}" in text, (nit, J)

    code, out, comment, _ = outs["validate"]
    verdict = _line(out, "verdict:")
    assert code == 0 and comment == "verdict: PASS, decided by windowed"
    assert verdict.startswith("verdict: PASS") and "(decided by windowed" in verdict
    at_points = re.search(r"max (\S+) at the (\d+) collocation points", out)
    between = re.search(r"torque (\S+) N·m \(at t", out)
    windowed = re.search(r"max end-of-window defect (\S+)", out)
    drift = re.search(r"open loop drifts (\S+) rad", verdict)
    assert at_points and between and windowed and drift, out
    quoted = re.search(r"passive torque \((\S+) N·m at the (\d+) points, (\S+) N·m between "
                       r"them\), the open-loop drift \((\S+) rad\), the windowed defect (\S+) ",
                       text)  # fmt: skip
    assert quoted, "docs/underactuated.md's walkthrough no longer quotes validate's figures"
    assert quoted.group(2) == at_points.group(2)
    for said, printed in zip(quoted.group(1, 3, 4, 5), (at_points.group(1), between.group(1),
                                                        drift.group(1), windowed.group(1)),
                             strict=True):  # fmt: skip
        assert _rounds_to(said, float(printed)), (said, printed)

    code, out, _, folder = outs["report"]
    assert code == 0 and folder is not None
    _check_report(folder, "cartpole", "PASS")
    assert "figures/snapshots_cartpole.png" in section
    assert (ROOT / "docs" / "figures" / "snapshots_cartpole.png").is_file()
