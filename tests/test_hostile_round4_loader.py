"""Loader faults of the round-4 hostile-input audit (/tmp/s36/hostile/findings.md items 3,
4, 6, 10, 11, 13, 14, 15, 18, 19), each now refused in one line of our own naming the file
and the key, or said in a ``note:`` the build reports (``BuiltProblem.notes``).

Every file is written under ``tmp_path``, beside a copy of the bundled two-link.
"""

from __future__ import annotations

import contextlib
import io
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from lienewton.dynamics.build import build
from lienewton.models import bundled_path
from lienewton.models.errors import ProblemError, escaped
from lienewton.models.problem import load_problem

MODELS = bundled_path("two_link").parent
BASE = ('mjcf = "two_link.xml"\nt_f = 1.0\n[start]\nshoulder = -90.0\nelbow = 0.0\n'
        "[end]\nshoulder = 0.0\nelbow = 90.0\n")  # fmt: skip
SPLINE = "[spline]\ncontrol_points = 6\n"


def _file(tmp_path: Path, body: str, xml: str | None = None, name: str = "p.toml",
          spline: str = SPLINE, model: str = "two_link.xml") -> Path:  # fmt: skip
    """A problem file (the base lift plus ``body``) beside the two-link (or ``xml``)."""
    target = tmp_path / model
    if xml is None:
        shutil.copy(MODELS / "two_link.xml", target)
    else:
        target.write_text(xml)
    path = tmp_path / name
    path.write_text(BASE.replace("two_link.xml", model) + spline + body, encoding="utf-8")
    return path


def _cli(*argv: str) -> tuple[int, str, str]:
    from lienewton.harness.cli import app as cli

    out, err = io.StringIO(), io.StringIO()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy RuntimeWarning may leak
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = cli.main(list(argv))
    return code, out.getvalue(), err.getvalue()


def _refused(*argv: str) -> str:
    """The one error line of a command that must exit 2."""
    code, _, err = _cli(*argv)
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1, (code, err)
    return lines[0]


def _notes(path: Path) -> tuple[str, ...]:
    return build(load_problem(path)).notes


# --------------------------------------------------------------------------- item 3


def _one_joint(key: str) -> str:
    return ('<mujoco><option gravity="0 0 -9.81"/><worldbody><body name="b">'
            '<joint name="j" type="hinge" axis="0 1 0"/>'
            '<inertial pos="0.5 0 0" mass="1" diaginertia="0.01 0.1 0.1"/></body></worldbody>'
            '<actuator><motor name="m" joint="j"/></actuator>'
            f'<keyframe>{key}<key name="rest" qpos="0.1"/></keyframe></mujoco>')  # fmt: skip


def _keyframe_problem(tmp_path: Path, key: str) -> Path:
    (tmp_path / "m.xml").write_text(_one_joint(key))
    path = tmp_path / "k.toml"
    path.write_text('mjcf = "m.xml"\nt_f = 1.0\nstart = "home"\nend = "rest"\n' + SPLINE)
    return path


def test_keyframe_velocity_is_refused_by_key(tmp_path):
    path = _keyframe_problem(tmp_path, '<key name="home" qpos="0.5" qvel="3"/>')
    line = _refused("solve", str(path))
    assert "k.toml: key 'start': keyframe 'home' of " in line
    assert "sets joint 'j' qvel 3, but the plan starts and ends at rest" in line
    assert "expected a keyframe with zero qvel and act" in line


def test_keyframe_ctrl_is_a_note_and_a_resting_keyframe_is_accepted(tmp_path):
    path = _keyframe_problem(tmp_path, '<key name="home" qpos="0.5" ctrl="2"/>')
    notes = _notes(path)
    assert notes == ("start = 'home': the keyframe's ctrl [2] is not used (the plan chooses "
                     "the actuator forces; only its pose is used)",)  # fmt: skip
    path = _keyframe_problem(tmp_path, '<key name="home" qpos="0.5"/>')
    assert _notes(path) == ()


# --------------------------------------------------------------------------- item 4


def test_unused_cost_weights_and_limit_modes_get_notes(tmp_path):
    notes = _notes(_file(tmp_path, "[cost]\nrange_weight = 5.0\n"))
    assert notes == ("[cost] range_weight = 5 is unused: the model is a tree (no closed "
                     "chain), which has no range penalty",)  # fmt: skip
    notes = _notes(_file(tmp_path, "[cost]\nlimit_weight = 5.0\n"))
    assert notes == ("[cost] limit_weight = 5 is unused: no force has a soft limit (no [cost] "
                     "torque_limits, and no MJCF forcerange or ctrlrange with [limits] "
                     'actuators = "soft")',)  # fmt: skip
    notes = _notes(_file(tmp_path, '[limits]\njoints = "soft"\nactuators = "off"\n'))
    assert notes == (
        '[limits] actuators = "off" has nothing to act on: no actuator of the model declares '
        "a forcerange or ctrlrange",
        '[limits] joints = "soft" has nothing to act on: the model has no dependent joint '
        "with an MJCF range (a coupling's follower, a closed chain's passive joint) and no "
        "URDF velocity limit",
    )
    # used values, and the defaults, say nothing
    used = "[cost]\nlimit_weight = 5.0\ntorque_limits = { elbow = 9.0 }\n"
    assert _notes(_file(tmp_path, used)) == ()
    assert _notes(_file(tmp_path, "")) == ()


def test_unused_notes_reach_solve_output(tmp_path):
    code, out, _ = _cli("solve", str(_file(tmp_path, "[cost]\nrange_weight = 5.0\n")))
    assert code == 0 and "note: [cost] range_weight = 5 is unused" in out


# --------------------------------------------------------------------------- item 6


def test_ignore_repeat_is_refused(tmp_path):
    path = _file(tmp_path, "")
    path.write_text('ignore = ["frictionloss", "frictionloss"]\n' + path.read_text())
    line = _refused("solve", str(path))
    assert line.endswith(
        "p.toml: key 'ignore': values repeat in ['frictionloss', "
        "'frictionloss'], expected a list of distinct names such as "
        '["frictionloss"]'
    ), line


# --------------------------------------------------------------------------- item 10


@pytest.mark.parametrize("body", [
    "[cost]\nweights = { elbow = 1e300 }\n",
    "[cost]\nlimit_weight = 1e300\ntorque_limits = { elbow = 1.0 }\n",
], ids=["weight", "limit_weight"])  # fmt: skip
def test_a_gradient_whose_squares_overflow_solves_on_scaled_norms(tmp_path, body):
    """J 1e301, ∇J entries 3e301: finite, though ‖∇J‖² is not; the solvers and the
    harness take scaled norms, so the run converges and the check confirms it."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        code, out, err = _cli("solve", str(_file(tmp_path, body)))
    assert code == 0, err
    assert "harness check: ‖pg‖ " in out and "): stationary" in out


def test_a_gradient_that_overflows_at_the_initial_guess_is_refused(tmp_path):
    from lienewton.dynamics import build as build_module

    problem = load_problem(_file(tmp_path, "[cost]\nweights = { elbow = 1e300 }\n"))
    obj = build(problem).objective

    class Overflowing:  # J finite, ∇J not: what the loader's keys could give together
        infeasible = ""
        x0 = obj.x0

        def fun(self, x):
            return 1e301

        def grad(self, x):
            return 1e301, np.full(x.size, np.inf)

    with pytest.raises(ProblemError) as info:
        build_module._check_finite(Overflowing(), problem, "p.toml")
    line = str(info.value)
    assert line.startswith("p.toml: ∇J at the initial guess overflows (largest |entry| inf; ")
    assert "'cost.weights.elbow' (1e+300)" in line and "expected smaller weights" in line


# --------------------------------------------------------------------------- item 11

POLY = ('<equality><joint joint1="elbow" joint2="shoulder" polycoef="0 1 0.5 0 0"/>'
        "</equality>")  # fmt: skip


def _jeq_xml() -> str:
    return (MODELS / "two_link.xml").read_text().replace("</mujoco>", POLY + "</mujoco>")


def test_info_and_solve_agree_on_a_polynomial_coupling(tmp_path):
    path = _file(tmp_path, "", xml=_jeq_xml(), model="x_jeq.xml")
    code, out, _ = _cli("info", str(tmp_path / "x_jeq.xml"))
    last = out.strip().splitlines()[-1]
    assert code == 2 and last.startswith("not usable: the couplings cannot be split: "), out
    assert "has polycoef [0.0, 1.0, 0.5, 0.0, 0.0]" in last
    line = _refused("solve", str(path))
    assert (
        f"key 'mjcf': {tmp_path / 'x_jeq.xml'}: joint coupling #0 (elbow, shoulder) has "
        "polycoef [0.0, 1.0, 0.5, 0.0, 0.0]: polynomial couplings beyond linear" in line
    )
    assert "np.float64" not in line and "model 'joint'" not in line


# --------------------------------------------------------------------------- item 13


def test_mjcf_that_is_the_folder_is_named_a_folder(tmp_path):
    path = _file(tmp_path, "")
    path.write_text(path.read_text().replace('mjcf = "two_link.xml"', 'mjcf = "."'))
    line = _refused("solve", str(path))
    assert line.endswith(
        f"p.toml: key 'mjcf': '.' is a folder ({tmp_path.resolve()}), not a "
        "model file; expected an MJCF .xml or a URDF file"
    ), line


# --------------------------------------------------------------------------- item 14


@pytest.mark.parametrize("raw, shown", [("\\u200b", "\\u200b"), ("\\u0000", "\\x00")])
def test_invisible_characters_in_names_are_escaped(tmp_path, raw, shown):
    path = _file(tmp_path, "")
    text = path.read_text().replace(
        "[end]\nshoulder = 0.0\nelbow = 90.0", f'[end]\nshoulder = 0.0\n"elbow{raw}" = 90.0'
    )
    path.write_text(text)
    line = _refused("solve", str(path))
    assert f"key 'end.elbow{shown}': no such independent joint" in line, line
    assert "\x00" not in line and "\u200b" not in line


def test_escaped_keeps_ordinary_text():
    text = "p.toml: key 'end.élbow': ‖g‖ ± 1 −2 rad²"
    assert escaped(text) == text and str(ProblemError(text)) == text
    assert str(ProblemError("a\u200bb\x00c")) == "a\\u200bb\\x00c"


# --------------------------------------------------------------------------- item 15


def test_quadrature_points_message_names_the_key(tmp_path):
    line = _refused("solve", str(_file(tmp_path, "[quadrature]\npoints_per_span = 100000\n")))
    assert line.endswith(
        "p.toml: key 'quadrature.points_per_span': got 100000, expected an integer in [1, 64]"
    ), line


@pytest.mark.parametrize("value", ["0.0", "-1.0"])
def test_zero_weight_names_the_actuator(tmp_path, value):
    line = _refused("solve", str(_file(tmp_path, f"[cost]\nweights = {{ elbow = {value} }}\n")))
    assert line.endswith(f"p.toml: key 'cost.weights.elbow': got {value}, expected a weight > 0")


def test_zero_weight_past_the_loader_names_the_actuator(tmp_path):
    problem = load_problem(_file(tmp_path, "")).replace(weights={"elbow": 0.0})
    with pytest.raises(ProblemError) as info:
        build(problem)
    assert str(info.value).endswith("key 'cost.weights.elbow': got 0.0, expected a weight > 0")


def test_degree_flag_on_spans_names_the_spans(tmp_path):
    path = _file(tmp_path, "", spline="[spline]\nspans = 2\ncontinuity = 1\n")
    line = _refused("solve", str(path), "--degree", "2")
    assert (
        "key 'spline.spans': got 2, which gives 4 control points at degree 2, continuity 1; "
        "expected at least 3 (5 control points" in line
    ), line
    assert "spline.control_points" not in line


# --------------------------------------------------------------------------- item 18


def test_problem_file_with_a_utf8_bom_is_read(tmp_path):
    path = _file(tmp_path, "")
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    assert load_problem(path).t_f == 1.0
    code, out, _ = _cli("solve", str(path))
    assert code == 0 and "status:        converged" in out


# --------------------------------------------------------------------------- item 19

URDF = """<robot name="r">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.5 0 0"/><mass value="1"/><inertia ixx="0.01" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.5 0 0"/><mass value="1"/><inertia ixx="0.01" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/><axis xyz="0 1 0"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="1 0 0"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="0"/></joint>
</robot>
"""  # noqa: E501
EFFORT_NOTE = ("the URDF's <limit effort> is not applied: 'j2' effort 0 (MuJoCo applies a "
               "URDF's effort to actuators only, and a URDF has none; [limits.force] or [cost] "
               "torque_limits sets a joint's torque limit)")  # fmt: skip


def test_urdf_effort_gets_a_note_in_solve_and_info(tmp_path):
    (tmp_path / "u.urdf").write_text(URDF)
    path = tmp_path / "u.toml"
    path.write_text('mjcf = "u.urdf"\nt_f = 1.0\n[start]\nj1 = -90.0\nj2 = 0.0\n[end]\n'
                    "j1 = 0.0\nj2 = 30.0\n" + SPLINE)  # fmt: skip
    assert _notes(path) == (EFFORT_NOTE,)
    code, out, _ = _cli("info", str(tmp_path / "u.urdf"))
    assert code == 0 and f"  {EFFORT_NOTE}" in out.splitlines()
    # a torque limit the problem sets for the joint replaces the note
    path.write_text(path.read_text() + "[limits.force]\nj2 = 5.0\n")
    assert _notes(path) == ()
