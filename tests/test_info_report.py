"""`lienewton info MODEL`, `lienewton report`, and the progress bars on stderr."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from lienewton import models
from lienewton.harness.cli import app as cli
from lienewton.harness.cli import common
from lienewton.harness.cli import info as info_cmd
from lienewton.harness.cli import report as report_cmd

BAD_XML = """<mujoco model="bad">
  <worldbody>
    <body name="upper">
      <joint name="shoulder" type="ball"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.5" size="0.05"/>
      <body name="lower" pos="0 0 -0.5">
        <joint name="elbow" type="hinge" axis="0 1 0" range="-90 90" limited="true"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.5" size="0.04"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <general name="filtered" joint="elbow" dyntype="filter" dynprm="0.05"/>
  </actuator>
</mujoco>
"""

FRICTION_XML = """<mujoco model="rubbing">
  <worldbody>
    <body name="link">
      <joint name="hinge" type="hinge" axis="0 1 0" frictionloss="0.2" damping="0.1"
             armature="0.01"/>
      <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.05"/>
    </body>
  </worldbody>
  <actuator>
    <position name="servo" joint="hinge" kp="20" ctrlrange="-1 1" forcerange="-5 5"/>
  </actuator>
  <keyframe><key name="home" qpos="0.3"/></keyframe>
</mujoco>
"""


def _main(argv: list[str]) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``lienewton argv``, in-process."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(argv)
    return code, out.getvalue(), err.getvalue()


# --------------------------------------------------------------------------- info


def test_info_on_a_bundled_model_file_lists_joints_actuators_and_is_usable():
    code, out, err = _main(["info", str(models.bundled_path("two_link"))])
    assert code == 0, err
    lines = out.splitlines()
    assert lines[-1] == "usable"
    assert any(line.split()[:3] == ["shoulder", "hinge", "unlimited"] for line in lines)
    act = next(line for line in lines if line.strip().startswith("shoulder  motor"))
    assert "joint shoulder, gear 1" in act
    assert info_cmd.CONTACTS_LINE in lines
    assert "degrees of freedom: 2 " in out
    assert "unsupported" not in out


def test_info_by_bundled_name_shows_the_loop_and_its_dof():
    code, out, _ = _main(["info", "closed_chain"])
    assert code == 0
    assert "coupler_forearm: connect body coupler, body forearm (active)" in out
    # a planar four-bar's connect removes 2 of its 5 DOFs (MuJoCo's equality Jacobian rank)
    assert "degrees of freedom: 3 (MuJoCo: nv 5 minus rank 2" in out
    assert "keyframes (1): start" in out


def test_info_names_every_unsupported_element_with_a_fix(tmp_path):
    path = tmp_path / "bad.xml"
    path.write_text(BAD_XML)
    code, out, err = _main(["info", str(path)])
    assert code == common.ERROR_EXIT
    assert err == ""  # not an error of the command: the model is described, then judged
    lines = out.splitlines()
    assert lines[-1] == "not usable: 2 unsupported elements"
    ball = next(line for line in lines if "'shoulder'" in line and "ball" in line)
    assert "fix:" in ball
    filt = next(line for line in lines if "'filtered'" in line)
    assert "fix:" in filt
    # the raw MuJoCo facts are listed although the loader refuses the model
    assert any(line.split()[:2] == ["shoulder", "ball"] for line in lines)
    assert "dyn=filter gain=fixed bias=none" in out


def test_info_ignore_frictionloss_makes_the_model_usable(tmp_path):
    path = tmp_path / "rubbing.xml"
    path.write_text(FRICTION_XML)
    code, out, _ = _main(["info", str(path)])
    assert code == common.ERROR_EXIT
    assert "frictionloss" in out and out.splitlines()[-1] == "not usable: 1 unsupported element"
    code, out, _ = _main(["info", str(path), "--ignore", "frictionloss"])
    assert code == 0
    assert out.splitlines()[-1] == "usable"
    assert "the plan ignores:" in out
    servo = next(line for line in out.splitlines() if line.strip().startswith("servo"))
    assert "position" in servo and "[-1, 1]" in servo and "[-5, 5]" in servo
    assert "keyframes (1): home" in out


def test_info_json_is_one_object(tmp_path):
    path = tmp_path / "bad.xml"
    path.write_text(BAD_XML)
    code, out, _ = _main(["info", str(path), "--json"])
    assert code == common.ERROR_EXIT
    record = json.loads(out)
    assert record["schema"] == info_cmd.INFO_SCHEMA
    assert record["usable"] is False and len(record["unsupported"]) == 2
    assert {f["element"] for f in record["unsupported"]} >= {"<joint> 'shoulder'"}
    assert [j["name"] for j in record["joints"]] == ["shoulder", "elbow"]


@pytest.mark.parametrize(
    "text, expected",
    [(None, "not found"), ("<mujoco><worldbody><body></mujoco>", "could not parse")],
)
def test_info_missing_or_broken_file_is_a_one_line_error(tmp_path, text, expected):
    path = tmp_path / "model.xml"
    if text is not None:
        path.write_text(text)
    code, out, err = _main(["info", str(path)])
    assert code == common.ERROR_EXIT and out == ""
    assert len(err.splitlines()) == 1 and err.startswith("lienewton: error: ")
    assert expected in err


def _site_packages(package: str) -> Path:
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        pytest.skip(f"{package} is not installed")
    return Path(list(spec.submodule_search_locations)[0])


def test_info_on_robosuite_arx5_needs_ignore_frictionloss():
    path = _site_packages("robosuite_models") / "assets" / "robots" / "arx5" / "robot.xml"
    if not path.is_file():
        pytest.skip(f"{path} is missing")
    code, out, _ = _main(["info", str(path)])
    assert code == common.ERROR_EXIT
    assert out.splitlines()[-1] == "not usable: 6 unsupported elements"
    assert out.count("frictionloss=0.001") == 6
    code, out, _ = _main(["info", str(path), "--ignore", "frictionloss"])
    assert code == 0 and out.splitlines()[-1] == "usable"
    assert "joint1  hinge  [-573, 573] deg" in out


def test_info_on_dm_control_acrobot_is_usable():
    path = _site_packages("dm_control") / "suite" / "acrobot.xml"
    code, out, _ = _main(["info", str(path)])
    # the shoulder is passive (issue 24): usable with τ_shoulder = 0 rows, exit 0
    assert code == 0 and out.splitlines()[-1].startswith(
        "usable with constraints: passive joints ['shoulder'] (τ = 0 at the collocation points")
    assert "joint elbow, gear 2" in out and "actuators (1):" in out


# --------------------------------------------------------------------------- report


@pytest.fixture(scope="module")
def two_link_report(tmp_path_factory):
    """(folder, exit code, stdout, stderr) of `report two_link --solvers newton`, whose
    budget (--budget 1e6, not --quick's 5 s, which report refuses beside it) never ends a
    run: the iteration cap does, never the machine's load."""
    out = tmp_path_factory.mktemp("report") / "two_link"
    code, stdout, stderr = _main(
        ["report", "two_link", "--solvers", "newton", "--out", str(out), "--progress",
         "--budget", "1e6"]
    )
    return out, code, stdout, stderr


def test_report_writes_the_folder_with_the_verdict(two_link_report):
    out, code, stdout, _ = two_link_report
    assert code == 0
    for name in ("summary.md", "results.csv", "iterations.csv", "recording.rrd"):
        assert (out / name).stat().st_size > 0, name
    for kind in ("convergence", "torques", "snapshots"):
        assert (out / f"{kind}_two_link.png").stat().st_size > 5_000
    df = pd.read_csv(out / "results.csv")
    assert list(df.solver) == ["newton"] and df.status[0] == "converged"
    text = (out / "summary.md").read_text(encoding="utf-8")
    assert "### MuJoCo validation (newton)" in text
    assert "- verdict: " in text  # harness.validate's last line
    assert "- solvers: newton\n" in text
    verdict = next(line for line in stdout.splitlines() if line.startswith("validation ("))
    assert verdict.startswith("validation (newton): verdict: ")
    assert f"summary: {out / 'summary.md'}" in stdout


def test_report_progress_goes_to_stderr_only(two_link_report):
    _, _, stdout, stderr = two_link_report
    assert "two_link/newton" in stderr and "1/1" in stderr
    assert "\r" not in stdout and "run/s" not in stdout and "it/s" not in stdout


def test_report_on_a_problem_file_defaults_to_reports_name(tmp_path, monkeypatch):
    src = Path(models.bundled.bundled_dir())
    for name in ("two_link.xml", "two_link.toml"):
        shutil.copy(src / name, tmp_path / name)
    toml = tmp_path / "two_link.toml"
    toml.write_text(toml.read_text().replace('name = "two_link"', 'name = "my_arm"'))
    monkeypatch.chdir(tmp_path)
    # a missing problem beside it is listed as an error (exit 1), the other still reported
    code, stdout, stderr = _main(["report", str(toml), "nowhere.toml", "--solvers", "newton",
                                  "--budget", "1e6"])  # fmt: skip
    assert code == 1, stderr
    folder = tmp_path / report_cmd.REPORTS_DIR / "my_arm"
    df = pd.read_csv(folder / "results.csv")
    assert list(df.problem) == ["my_arm", "nowhere"]
    assert list(df.status) == ["converged", "error"]
    assert "nowhere: error: nowhere.toml: problem file not found" in stdout
    # the folder now exists: a second run needs --force
    code, _, stderr = _main(["report", str(toml), "--solvers", "newton"])
    assert code == common.ERROR_EXIT and "already exists" in stderr


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--solvers", "newton,nope"], "unknown solver 'nope'"),
        (["--solvers", ","], "--solvers: entry 1 of ',' is empty"),
        (["--solvers", " "], "no solver given"),
        (["--budget", "0"], "--budget"),
    ],
)
def test_report_usage_errors(tmp_path, argv, message):
    code, _, err = _main(["report", "two_link", "--out", str(tmp_path / "r"), *argv])
    assert code == common.ERROR_EXIT and message in err
    assert not (tmp_path / "r").exists()


def test_parse_solvers_all_is_every_method():
    from lienewton import solvers

    assert report_cmd.parse_solvers("all") == list(solvers.METHODS)
    assert report_cmd.parse_solvers("bfgs, newton") == ["bfgs", "newton"]
    with pytest.raises(common.UsageError, match="'bfgs' given more than once"):
        report_cmd.parse_solvers("bfgs, newton,bfgs")


# --------------------------------------------------------------------------- compare


def test_compare_progress_leaves_stdout_unchanged():
    # --max-time 1e6: convergence ends both runs, never the 60 s default budget under load
    argv = ["compare", "two_link", "--solvers", "newton,bfgs", "--max-time", "1e6"]
    code, plain, plain_err = _main(argv)
    assert code == 0 and plain_err == ""  # stderr is not a terminal: no bar by default
    code, out, err = _main([*argv, "--progress"])
    assert code == 0
    assert "two_link/bfgs" in err and "2/2" in err

    def table(text):  # the wall times differ from run to run
        return [line.split()[:2] + line.split()[3:] for line in text.splitlines()]

    assert table(out) == table(plain)
