"""Problem TOML files: the bundled ones load, bad ones fail with a named error."""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest

from lienewton.dynamics.build import build
from lienewton.models import bundled_path, load_mjcf
from lienewton.models.errors import ProblemError
from lienewton.models.problem import bundled_problems, load_problem

GOOD = """
name = "lift"
mjcf = "arm.xml"
t_f = 1.0
[start]
shoulder = -90.0
elbow = 0.0
[end]
shoulder = 0.0
elbow = 90.0
[spline]
control_points = 9
"""


@pytest.fixture
def folder(tmp_path):
    (tmp_path / "arm.xml").write_text(bundled_path("two_link").read_text())
    return tmp_path


def _write(folder, text, name="p.toml"):
    path = folder / name
    path.write_text(textwrap.dedent(text))
    return path


def test_bundled_problems_load_and_build():
    names = [p.stem for p in bundled_problems()]
    assert "two_link" in names
    for path in bundled_problems():
        problem = load_problem(path)
        built = build(problem)
        obj = built.objective
        assert np.isfinite(obj.fun(obj.x0))
        assert (built.loop is not None) == bool(load_mjcf(problem.mjcf).equalities)


def test_units_and_defaults(folder):
    built = build(load_problem(_write(folder, GOOD)))
    obj = built.objective
    assert built.problem.name == "lift"
    np.testing.assert_allclose(obj.q0, [-math.pi / 2, 0.0], atol=1e-15)
    np.testing.assert_allclose(obj.qf, [0.0, math.pi / 2], atol=1e-15)
    assert obj.spline.degree == 3 and obj.quad.points_per_span == 10
    assert np.all(obj.cost.weights == 1.0) and np.all(np.isinf(obj.cost.limits))
    assert np.all(np.isinf(obj.lower)) and np.all(np.isinf(obj.upper))  # two_link: unlimited


def test_paths_resolve_relative_to_the_file(folder, monkeypatch, tmp_path_factory):
    path = _write(folder, GOOD)
    monkeypatch.chdir(tmp_path_factory.mktemp("elsewhere"))
    assert load_problem(path).mjcf == str((folder / "arm.xml").resolve())


BAD = [
    # (edit of GOOD, substring the message must contain)
    (lambda s: s.replace('mjcf = "arm.xml"\n', ""), "missing key 'mjcf'"),
    (lambda s: s.replace("t_f = 1.0", "t_f = -1.0"), "key 't_f'"),
    (lambda s: s.replace("t_f = 1.0", "t_f = nan"), "key 't_f'"),
    (lambda s: s.replace("t_f = 1.0", 't_f = "one"'), "expected a positive number"),
    (lambda s: s.replace("t_f = 1.0", "t_f = 1.0\ncolour = 3"), "unknown key 'colour'"),
    (lambda s: s + "spin = 2\n", "unknown key 'spin' in [spline]"),
    (lambda s: s.replace("control_points = 9", "control_points = 0"), "spline.control_points"),
    (lambda s: s.replace("control_points = 9", "control_points = 9.5"), "integer"),
    (lambda s: s.replace("control_points = 9", "control_points = 4"), "control points"),
    (lambda s: s + "degree = 9\n", "control points"),
    (lambda s: s.replace("elbow = 0.0\n", "", 1), "missing key 'start.elbow'"),
    (lambda s: s.replace("elbow = 0.0", "elbo = 0.0", 1), "start.elbo"),
    (lambda s: s.replace('"arm.xml"', '"../arm.xml"'), "leaves the problem's folder"),
    (lambda s: s.replace('"arm.xml"', '"missing.xml"'), "not found"),
    (lambda s: s + "[bounds]\nshoulder = [-45.0, 45.0]\n", "outside the joint's bounds"),
    (lambda s: s + "[bounds]\nshoulder = [45.0, -45.0]\n", "lower < upper"),
    (lambda s: s + "[cost]\nweights = { elbow = -1.0 }\n",
     "key 'cost.weights.elbow': got -1.0, expected a weight > 0"),
    (lambda s: s + "[initial_guess]\nshoulder = [1.0]\nelbow = [1.0]\n", "expected 5"),
    (lambda s: s + "[terminal]\nvelocity_weight = 1.0\n", "terminal.position_weight"),
    (lambda s: s + "[quadrature]\npoints_per_span = 0\n", "points_per_span"),
    (lambda s: s.replace("[end]", "[end"), "not valid TOML"),
]


@pytest.mark.parametrize("edit, needle", BAD)
def test_bad_files_name_the_file_and_key(folder, edit, needle):
    path = _write(folder, edit(GOOD))
    with pytest.raises(ProblemError) as info:
        build(load_problem(path))
    msg = str(info.value)
    assert needle in msg
    assert str(path) in msg or "p.toml" in msg


def test_unknown_problem_lists_the_bundled_ones():
    with pytest.raises(ProblemError, match="two_link"):
        load_problem("no_such_problem")


def test_bounds_default_to_the_mjcf_joint_ranges(folder):
    xml = bundled_path("two_link").read_text().replace(
        '<joint name="elbow" type="hinge" axis="0 -1 0"/>',
        '<joint name="elbow" type="hinge" axis="0 -1 0" limited="true" range="-10 120"/>',
    )
    (folder / "arm.xml").write_text(xml)
    obj = build(load_problem(_write(folder, GOOD))).objective
    d = obj.d
    np.testing.assert_allclose(obj.lower[1::d], math.radians(-10), rtol=1e-15)
    np.testing.assert_allclose(obj.upper[1::d], math.radians(120), rtol=1e-15)
    assert np.all(np.isinf(obj.lower[0::d])) and np.all(np.isinf(obj.upper[0::d]))
    # a [bounds] entry overrides the MJCF range
    text = GOOD + "[bounds]\nelbow = [-5.0, 100.0]\n"
    obj = build(load_problem(_write(folder, text, "q.toml"))).objective
    np.testing.assert_allclose(obj.upper[1::d], math.radians(100), rtol=1e-15)
