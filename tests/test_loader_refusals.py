"""Bad input the loader once accepted silently or crashed on: each now refused in one line.

Every case is a copy of a bundled problem (two_link, closed_chain) in ``tmp_path`` with one
mistake added: a URDF's ``<limit velocity>`` (lost when the file was saved as ``.xml``,
skipped when not a number), a TOML file nested past the parser's recursion limit,
``[collocation]`` on a closed chain, a start or end pose that puts a loop's dependent joint
outside its hard MJCF range, ``[initial_guess]`` values outside ``[bounds]`` (once clamped) or
naming an unknown joint, a ``[limits] margin`` that overflows a limit or has no limit to
tighten, and a finite quaternion whose squares overflow or underflow.  Each refusal names
the file, the key or element, and what was expected, without a numpy warning first.
"""

from __future__ import annotations

import math
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from refusals import refused as _refused

from lienewton.dynamics.build import build
from lienewton.models import bundled_path, load_mjcf
from lienewton.models.errors import ModelError, ProblemError
from lienewton.models.mjcf import urdf_velocity_limits
from lienewton.models.problem import load_problem

MODELS = bundled_path("two_link").parent

# one continuous joint whose URDF <limit velocity> MuJoCo's import drops (2 rad/s)
URDF = (
    '<robot name="r"><link name="a"/><link name="b"><inertial><mass value="1"/>'
    '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
    '<joint name="j" type="continuous"><parent link="a"/><child link="b"/>'
    '<axis xyz="0 0 1"/><limit effort="10" velocity="{v}"/></joint></robot>'
)


def _copy(tmp_path: Path, name: str, extra: str = "", edit=None) -> Path:
    """The bundled problem ``name`` and its MJCF in ``tmp_path``, with ``extra`` appended
    (and ``edit`` applied to the text first)."""
    src = MODELS / f"{name}.toml"
    shutil.copy(MODELS / f"{name}.xml", tmp_path)
    text = src.read_text()
    if edit is not None:
        text = edit(text)
    path = tmp_path / f"{name}.toml"
    path.write_text(text + "\n" + extra)
    return path


# 1. URDF <limit velocity>


@pytest.mark.parametrize("suffix", [".urdf", ".xml"])
def test_urdf_velocity_limit_is_kept_whatever_the_suffix(tmp_path, suffix):
    path = tmp_path / f"robot{suffix}"
    path.write_text(URDF.format(v="2"))
    assert load_mjcf(path).velocity_limit.tolist() == [2.0]


def test_urdf_velocity_zero_still_means_not_given(tmp_path):
    path = tmp_path / "robot.xml"
    path.write_text(URDF.format(v="0"))
    assert np.isinf(load_mjcf(path).velocity_limit).all()


@pytest.mark.parametrize("suffix", [".urdf", ".xml"])
@pytest.mark.parametrize(("value", "expected"), [
    ("abc", "velocity='abc' is not a number; expected a finite number"),
    ("nan", "velocity='nan'; expected a finite number"),
    ("-1", "velocity=-1; expected a number >= 0"),
])  # fmt: skip
def test_urdf_velocity_that_is_not_a_limit_is_refused(tmp_path, suffix, value, expected):
    path = tmp_path / f"robot{suffix}"
    path.write_text(URDF.format(v=value))
    _refused(ModelError, lambda: load_mjcf(path), str(path), "<joint> 'j'", expected)


def test_urdf_that_the_velocity_reader_cannot_parse_is_refused():
    """Not silently an empty table: the limits would be lost."""
    _refused(ModelError, lambda: urdf_velocity_limits(None, "<robot><joint name='j'>"),
             "<URDF string>", "not a well-formed URDF")  # fmt: skip


# 2. nesting past tomllib's recursion limit


@pytest.mark.parametrize("value", ["[" * 600 + "]" * 600, "{a = " * 600 + "1" + "}" * 600])
def test_deeply_nested_toml_is_refused(tmp_path, value):
    path = _copy(tmp_path, "two_link", edit=lambda s: f"x = {value}\n" + s)
    _refused(ProblemError, lambda: load_problem(path), str(path), "nested too deeply",
             "expected a problem file")  # fmt: skip


def test_deeply_nested_sweep_file_is_refused(tmp_path):
    from lienewton.harness.sweep.spec import load_sweep

    path = tmp_path / "sweep.toml"
    path.write_text("x = " + "[" * 600 + "]" * 600 + "\n")
    _refused(ProblemError, lambda: load_sweep(path), str(path), "nested too deeply",
             "expected a sweep file")  # fmt: skip


# 3. [collocation] on a closed chain


def test_collocation_on_a_closed_chain_is_refused(tmp_path):
    path = _copy(tmp_path, "closed_chain", "[collocation]\npoints_per_span = 2\n")
    _refused(ProblemError, lambda: build(load_problem(path)), str(path),
             "key 'collocation.points_per_span'", "closed chain", "loop closure",
             "expected no [collocation] table")  # fmt: skip


# 4. a dependent joint's closed pose outside its hard MJCF range


def _elbow_range(tmp_path: Path, rng: str, extra: str = "") -> Path:
    """closed_chain with an MJCF range on its dependent elbow (elbow = joint3: 120° at the
    start, 70° at the end)."""
    path = _copy(tmp_path, "closed_chain", extra)
    xml = tmp_path / "closed_chain.xml"
    text = xml.read_text()
    assert text.count('<joint name="elbow" ref="120"/>') == 1
    xml.write_text(text.replace('<joint name="elbow" ref="120"/>',
                                f'<joint name="elbow" ref="120" range="{rng}"/>'))
    return path


@pytest.mark.parametrize(("rng", "label", "value"), [
    ("0 100", "start", "2.0944"),
    ("100 170", "end", "1.22173"),
])  # fmt: skip
def test_dependent_joint_pose_outside_its_hard_range_is_refused(tmp_path, rng, label, value):
    path = _elbow_range(tmp_path, rng)
    _refused(ProblemError, lambda: build(load_problem(path)), str(path), f"key '{label}'",
             "dependent joint 'elbow'", f"at {value} at the {label} pose",
             "MJCF range", "hard limit")  # fmt: skip


def test_dependent_joint_range_holding_both_poses_builds(tmp_path):
    obj = build(load_problem(_elbow_range(tmp_path, "0 170"))).objective
    assert any("joint 'elbow' position" in obj.constraints.label(i)
               for i in range(obj.constraints.m))  # fmt: skip


# 5, 6. [initial_guess]

TWO_LINK_BOUNDS = "[bounds]\nelbow = [-1.0, 100.0]\n"


def test_initial_guess_outside_the_bounds_is_refused_not_clamped(tmp_path):
    guess = "[initial_guess]\nshoulder = [-80.0, -60.0, -40.0, -20.0, -10.0]\n"
    path = _copy(tmp_path, "two_link", TWO_LINK_BOUNDS + guess
                 + "elbow = [0.2, 10.0, 20.0, 150.0, 80.0]\n")  # fmt: skip
    _refused(ProblemError, lambda: build(load_problem(path)), str(path),
             "key 'initial_guess.elbow[3]'", "150", "bounds [-1, 100] (degrees)")  # fmt: skip
    # within the bounds: x0 is the guess itself
    path = _copy(tmp_path, "two_link", TWO_LINK_BOUNDS + guess
                 + "elbow = [0.2, 10.0, 20.0, 99.0, 80.0]\n")  # fmt: skip
    x0 = build(load_problem(path)).objective.x0.reshape(5, 2)
    np.testing.assert_allclose(np.rad2deg(x0[:, 1]), [0.2, 10.0, 20.0, 99.0, 80.0], rtol=1e-15)


def test_initial_guess_naming_an_unknown_joint_names_it(tmp_path):
    path = _copy(tmp_path, "two_link", "[initial_guess]\n"
                 + "".join(f"{j} = [1.0, 2.0, 3.0, 4.0, 5.0]\n"
                           for j in ("shoulder", "elbow", "wrist")))  # fmt: skip
    _refused(ProblemError, lambda: build(load_problem(path)), str(path),
             "key 'initial_guess.wrist'", "no such independent joint",
             "['shoulder', 'elbow']")  # fmt: skip


# 7. [limits] margin


@pytest.mark.parametrize("table", ["force", "velocity"])
def test_margin_that_overflows_a_limit_is_refused_without_warning(tmp_path, table):
    """A one-sided limit near the largest float overflows when tightened outward of it
    (1.5e308 + 0.5·1.5e308 = inf): refused by name, with no numpy warning."""
    limits = f"[limits]\nmargin = 0.5\n[limits.{table}]\nelbow = [1.5e308, inf]\n"
    path = _copy(tmp_path, "two_link", limits)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _refused(ProblemError, lambda: load_problem(path), str(path),
                 f"key 'limits.{table}.elbow'", "limits.margin = 0.5",
                 "expected limits of finite")  # fmt: skip


def test_margin_near_the_largest_float_loads_and_tightens_as_the_rows_do(tmp_path):
    """[−1e308, 1e308] at margin 0.5: the loader's check and the rows' tightening
    (``dynamics.limits.tighten``, hi/2 − lo/2) agree that it stays finite, ±5e307 N·m."""
    from lienewton.dynamics.limits import tighten

    path = _copy(tmp_path, "two_link", "[limits]\nmargin = 0.5\n[limits.force]\n"
                                       "elbow = [-1e308, 1e308]\n")  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cons = build(load_problem(path)).objective.constraints
        lo, hi = tighten(np.array([-1e308]), np.array([1e308]), 0.5)
    finite = np.isfinite(cons.lower)
    np.testing.assert_array_equal(np.unique(cons.lower[finite]), lo)
    np.testing.assert_array_equal(np.unique(cons.upper[np.isfinite(cons.upper)]), hi)
    assert lo[0] == -5e307


def test_margin_without_hard_limits_is_refused(tmp_path):
    """two_link's motors have no ctrlrange or forcerange: nothing for the margin to act on."""
    path = _copy(tmp_path, "two_link", "[limits]\nmargin = 0.5\n")
    _refused(ProblemError, lambda: build(load_problem(path)), str(path),
             "key 'limits.margin'", "no hard limits")  # fmt: skip
    # with a limit to tighten, the same margin builds and tightens it (±20 -> ±10 N·m)
    path = _copy(tmp_path, "two_link", "[limits]\nmargin = 0.5\n[limits.force]\nelbow = 20.0\n")
    cons = build(load_problem(path)).objective.constraints
    assert np.unique(cons.lower).tolist() == [-10.0] and np.unique(cons.upper).tolist() == [10.0]


# 8. [[target]] orientation


def _target(quat: str) -> str:
    return f'[[target]]\nbody = "link2"\norientation = {quat}\n'


def _free_elbow(text: str) -> str:
    return text.replace("elbow = 90.0", "")  # link2's orientation decides the elbow's end


@pytest.mark.parametrize(("quat", "unit"), [
    ("[1e300, 1e300, 0.0, 0.0]", (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)),
    ("[1e-300, 0.0, 0.0, 0.0]", (1.0, 0.0, 0.0, 0.0)),
])  # fmt: skip
def test_huge_or_tiny_quaternion_is_normalised_without_warning(tmp_path, quat, unit):
    path = _copy(tmp_path, "two_link", _target(quat), edit=_free_elbow)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        spec = load_problem(path).targets[0]
    np.testing.assert_allclose(spec.orientation, unit, rtol=1e-15, atol=0)


def test_huge_quaternion_builds_the_rows_of_its_unit_quaternion(tmp_path):
    c, s = math.cos(math.radians(30.0)), math.sin(math.radians(30.0))  # 60° about −y
    built = {}
    for name, scale in (("huge", 1e300), ("unit", 1.0)):
        folder = tmp_path / name
        folder.mkdir()
        path = _copy(folder, "two_link", _target(f"[{c * scale!r}, 0.0, {-s * scale!r}, 0.0]"),
                     edit=_free_elbow)  # fmt: skip
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            built[name] = build(load_problem(path)).objective
    x0 = built["unit"].x0
    np.testing.assert_allclose(built["huge"].constraints.values(x0),
                               built["unit"].constraints.values(x0), rtol=0,
                               atol=1e-15)  # fmt: skip


def test_zero_quaternion_is_still_refused(tmp_path):
    path = _copy(tmp_path, "two_link", _target("[0.0, 0.0, 0.0, 0.0]"), edit=_free_elbow)
    _refused(ProblemError, lambda: load_problem(path), str(path),
             "key 'target[0].orientation'", "expected a nonzero quaternion")  # fmt: skip
