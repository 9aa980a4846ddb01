"""Hostile input, round two (issue 22) and the solve records of issue 21: every case of the
issue's list, by surface, each asserting its one-line error and exit status, or its correct
answer.

Surfaces: solve records fed to ``validate`` (schema, types, shapes, the files' hashes, the
fixed control points, t_f, joint names, degree, knots, J against the record's cost);
URDF and MJCF numbers and sizes (``info`` compiles once); problem files and ``package:``
paths; bounds on work (t_f, replay steps, ``--timestep``); ``sweep-report`` CSVs;
``bench-history`` folders; report folders (read-only ``--out``, ``a/../dd``, ``--force``
and its manifest) and sweep outputs (``output`` keys, the lock).  The SIGKILL and the
two-sweeps tests are in tests/reliability/test_report_kill.py and
tests/reliability/test_sweep_lock.py.

Every error is checked the same way (:func:`one_line`): exit status 2, nothing on stdout
that claims a result, and exactly one stderr line ``lienewton: error: <file>: …`` holding
the key or element at fault and what was expected.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import shutil
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from lienewton.dynamics.build import MAX_T_F, build
from lienewton.harness.bench import history
from lienewton.harness.cli import app as cli
from lienewton.harness.report import folder as reports
from lienewton.harness.sweep import run as sweeps
from lienewton.harness.sweep import store
from lienewton.harness.validation import bounds, record
from lienewton.models import bundled_path, load_mjcf
from lienewton.models.errors import LieNewtonError, ModelError, ProblemError
from lienewton.models.mjcf_check import MAX_JOINTS
from lienewton.models.problem import load_problem

TWO_LINK_TOML = bundled_path("two_link").with_suffix(".toml").read_text()
TWO_LINK_XML = bundled_path("two_link").read_text()


def run(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def one_line(code: int, err: str, *fragments: str) -> None:
    """Exit 2 and one stderr line ``lienewton: error: …`` holding every fragment."""
    assert code == 2, err
    assert err.startswith("lienewton: error: ") and err.count("\n") == 1, err
    for f in fragments:
        assert f in err, (f, err)


def two_link_copy(folder: Path, **changes: str) -> Path:
    """The bundled two-link problem and model copied into ``folder`` (text replacements
    applied to the TOML file)."""
    folder.mkdir(parents=True, exist_ok=True)
    text = TWO_LINK_TOML
    for old, new in changes.items():
        assert old in text
        text = text.replace(old, new)
    (folder / "two_link.xml").write_text(TWO_LINK_XML)
    path = folder / "two_link.toml"
    path.write_text(text)
    return path


# =========================================================================== records


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """(folder, problem file, record dict) of `solve --json` on a copy of the two-link."""
    folder = tmp_path_factory.mktemp("records")
    problem = two_link_copy(folder / "problem")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert cli.main(["solve", str(problem), "--json"]) == 0
    return folder, problem, json.loads(buf.getvalue())


def _tampered(rec: dict, key: str, value) -> dict:
    out = json.loads(json.dumps(rec))
    out[key] = value
    return out


def _point(rec: dict, joint: int, index: int, value: float) -> dict:
    out = json.loads(json.dumps(rec))
    out["control_points"][joint][index] = value
    return out


# (case, the record's JSON text from the solved record, fragments of the error)
RECORD_CASES = {
    "a list": (lambda r: "[1, 2]", ["the JSON is a list; expected an object"]),
    "a string": (lambda r: '"hello"', ["the JSON is a str; expected an object"]),
    "a number": (lambda r: "3.5", ["the JSON is a float"]),
    "empty": (lambda r: "", ["not a JSON solve record"]),
    "not JSON": (lambda r: "{schema: 1", ["not a JSON solve record"]),
    "deeply nested": (lambda r: "[" * 100_000 + "]" * 100_000,
                      ["nested deeper than the parser allows", "at most 16"]),
    "nested 17 deep": (lambda r: json.dumps(_tampered(r, "extra",
                                                      json.loads("[" * 16 + "0" + "]" * 16))),
                       ["JSON nested 17 deep", "at most 16"]),
    "a folder": (lambda r: None, ["not a regular file"]),
    "NaN token": (lambda r: json.dumps(_point(r, 0, 4, math.nan)), ["NaN is not strict JSON"]),
    "Infinity token": (lambda r: json.dumps(_tampered(r, "cost", math.inf)),
                       ["Infinity is not strict JSON"]),
    "no schema": (lambda r: json.dumps({"problem": "two_link"}), ["missing key 'schema'"]),
    "older schema": (lambda r: json.dumps(_tampered(r, "schema", "lienewton.solve/1")),
                     ["key 'schema'", "older schema", "run `lienewton solve --json` again"]),
    "other schema": (lambda r: json.dumps(_tampered(r, "schema", "lienewton.validate/1")),
                     ["key 'schema'", "'lienewton.solve/2'"]),
    "problem_file 42": (lambda r: json.dumps(_tampered(r, "problem_file", 42)),
                        ["key 'problem_file': got 42 (int)", "absolute path"]),
    "problem_file null": (lambda r: json.dumps(_tampered(r, "problem_file", None)),
                          ["key 'problem_file': got None", "absolute path"]),
    "problem_file relative": (lambda r: json.dumps(_tampered(r, "problem_file", "p.toml")),
                              ["key 'problem_file': got 'p.toml'", "absolute path"]),
    "hash not hex": (lambda r: json.dumps(_tampered(r, "problem_sha256", "abc")),
                     ["key 'problem_sha256'", "64 lower-case hex"]),
    "no hash": (lambda r: json.dumps({k: v for k, v in r.items() if k != "mjcf_sha256"}),
                ["missing key 'mjcf_sha256'"]),
    "control points ragged": (
        lambda r: json.dumps(_tampered(r, "control_points", [[0.0] * 9, [0.0] * 8])),
        ["key 'control_points[1]'", "9 numbers"]),
    "control points text": (
        lambda r: json.dumps(_tampered(r, "control_points", [["a"] * 9, [0.0] * 9])),
        ["key 'control_points[0][0]': got 'a' (str)", "a finite number"]),
    "control points scalar": (lambda r: json.dumps(_tampered(r, "control_points", 5)),
                              ["key 'control_points': got 5 (int)", "2 rows"]),
    "control point null": (lambda r: json.dumps(_point(r, 1, 3, None)),
                           ["key 'control_points[1][3]': got None", "a finite number"]),
    "control point true": (lambda r: json.dumps(_point(r, 1, 3, True)),
                           ["key 'control_points[1][3]': got True (bool)"]),
    "one row": (lambda r: json.dumps(_tampered(r, "control_points", r["control_points"][:1])),
                ["key 'control_points'", "2 rows, one per joint"]),
    "degree null": (lambda r: json.dumps(_tampered(r, "degree", None)),
                    ["key 'degree': got None", "an integer"]),
    "degree three": (lambda r: json.dumps(_tampered(r, "degree", "three")),
                     ["key 'degree': got 'three' (str)", "an integer"]),
    "degree 3.9": (lambda r: json.dumps(_tampered(r, "degree", 3.9)),
                   ["key 'degree': got 3.9 (float)", "an integer"]),
    "degree 3.0": (lambda r: json.dumps(_tampered(r, "degree", 3.0)),
                   ["key 'degree': got 3.0 (float)"]),
    "degree 4": (lambda r: json.dumps(_tampered(r, "degree", 4)),
                 ["key 'knots'", "m + degree + 1 = 14 knots"]),
    "knots of length 2": (lambda r: json.dumps(_tampered(r, "knots", [0.0, 1.0])),
                          ["key 'knots'", "13 knots"]),
    "knots nested": (lambda r: json.dumps(_tampered(r, "knots", [[0.0]] * 13)),
                     ["key 'knots[0]': got [0.0] (list)", "a finite number"]),
    "knots a string": (lambda r: json.dumps(_tampered(r, "knots", "abc")),
                       ["key 'knots': got 'abc' (str)", "list of finite numbers"]),
    "knot moved": (lambda r: json.dumps(_tampered(r, "knots", r["knots"][:5] + [0.45]
                                                  + r["knots"][6:])),
                   ["key 'knots[5]': got 0.45", "uniform knot vector"]),
    "t_f": (lambda r: json.dumps(_tampered(r, "t_f", 2.0)),
            ["key 't_f': got 2.0 s, expected the problem's 1.0 s"]),
    "t_f text": (lambda r: json.dumps(_tampered(r, "t_f", "1")), ["key 't_f': got '1' (str)"]),
    "joint names swapped": (
        lambda r: json.dumps(_tampered(r, "joint_names", ["elbow", "shoulder"])),
        ["key 'joint_names': got ['elbow', 'shoulder']", "the problem's ['shoulder', 'elbow']"]),
    "joint names repeated": (
        lambda r: json.dumps(_tampered(r, "joint_names", ["elbow", "elbow"])),
        ["key 'joint_names'", "distinct joint names"]),
    "fixed start point edited to 1 rad": (
        lambda r: json.dumps(_point(r, 0, 0, 1.0)),
        ["key 'control_points[0][0]': got 1.0", "shoulder's fixed control point"]),
    "fixed end point edited": (
        lambda r: json.dumps(_point(r, 1, 8, 0.5)),
        ["key 'control_points[1][8]': got 0.5", "elbow's fixed control point"]),
    "free point edited by 1e-3 rad": (
        lambda r: json.dumps(_point(r, 0, 4, r["control_points"][0][4] + 1e-3)),
        ["key 'cost'", "J at the record's control points is", "1e-09 relative"]),
    "cost edited": (lambda r: json.dumps(_tampered(r, "cost", r["cost"] * (1 + 1e-6))),
                    ["key 'cost'", "(the plan or its cost was edited)"]),
    "cost null": (lambda r: json.dumps(_tampered(r, "cost", None)),
                  ["key 'cost': got None", "a finite number"]),
    "quadrature": (lambda r: json.dumps(_tampered(r, "quadrature", {"points_per_span": 4})),
                   ["key 'quadrature.points_per_span': got 4, expected 10"]),
    "mjcf elsewhere": (lambda r: json.dumps(_tampered(r, "mjcf", "/nonexistent/arm.xml")),
                       ["key 'mjcf': the problem now names"]),
    "an unknown key": (lambda r: json.dumps({**r, "foo": 1}),
                       ["key 'foo': not a key of lienewton.solve/2 records",
                        "(an edited record?)"]),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(RECORD_CASES))
def test_a_tampered_record_is_refused_naming_the_key(solved, tmp_path, capsys, case):
    _, _, rec = solved
    text, fragments = RECORD_CASES[case]
    path = tmp_path / "record.json"
    content = text(rec)
    if content is None:
        path.mkdir()
    else:
        path.write_text(content)
    code, out, err = run(capsys, "validate", path)
    one_line(code, err, f"lienewton: error: {path}: ", *fragments)
    assert "verdict" not in out  # nothing was replayed


def test_a_record_validates_from_another_folder(solved, tmp_path, capsys, monkeypatch):
    folder, _, rec = solved
    path = tmp_path / "rec.json"
    path.write_text(json.dumps(rec))
    assert Path(rec["problem_file"]).is_absolute() and Path(rec["mjcf"]).is_absolute()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # neither the problem's folder nor the record's
    code, out, err = run(capsys, "validate", path)
    assert code == 0, err
    assert out.splitlines()[-1].startswith("verdict: PASS")


def test_a_changed_problem_file_or_model_is_refused(solved, tmp_path, capsys):
    folder, problem, rec = solved
    path = tmp_path / "rec.json"
    path.write_text(json.dumps(rec))
    original = problem.read_text()
    try:
        problem.write_text(original + "\n# edited after the solve\n")
        code, _, err = run(capsys, "validate", path)
        one_line(code, err, "key 'problem_sha256'", f"{problem} hashes to sha256 ",
                 "(its content is not the one the record was made from)")
        problem.write_text(original)
        xml = problem.with_suffix(".xml")
        xml.write_text(TWO_LINK_XML.replace('mass="1"', 'mass="1.5"', 1))
        code, _, err = run(capsys, "validate", path)
        one_line(code, err, "key 'mjcf_sha256'", f"{xml} hashes to sha256 ",
                 "(its content is not the one the record was made from)")
        problem.unlink()
        code, _, err = run(capsys, "validate", path)
        one_line(code, err, "key 'problem_sha256'", "cannot be read")
    finally:
        problem.write_text(original)
        problem.with_suffix(".xml").write_text(TWO_LINK_XML)


def test_a_record_larger_than_the_cap_is_refused_before_parsing(solved, tmp_path, capsys,
                                                                monkeypatch):  # fmt: skip
    _, _, rec = solved
    path = tmp_path / "rec.json"
    path.write_text(json.dumps(rec))
    monkeypatch.setattr(record, "MAX_BYTES", 100)
    code, _, err = run(capsys, "validate", path)
    one_line(code, err, "bytes; expected a solve record of at most 100 bytes")


def test_a_record_that_is_not_utf8_is_refused(tmp_path, capsys):
    path = tmp_path / "rec.json"
    path.write_bytes(b'{"schema": "\xff\xfe"}')
    code, _, err = run(capsys, "validate", path)
    one_line(code, err, "not UTF-8 text")


def test_the_record_keeps_the_files_absolute_paths_and_hashes(solved):
    _, problem, rec = solved
    import hashlib

    assert rec["schema"] == "lienewton.solve/2"
    assert rec["problem_file"] == str(problem.resolve())
    assert rec["problem_sha256"] == hashlib.sha256(problem.read_bytes()).hexdigest()
    xml = problem.with_suffix(".xml")
    assert rec["mjcf"] == str(xml.resolve())
    assert rec["mjcf_sha256"] == hashlib.sha256(xml.read_bytes()).hexdigest()


# =========================================================================== URDF / MJCF

URDF = textwrap.dedent("""\
    <robot name="two">
      <link name="base"><inertial><mass value="1"/>
        <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <link name="a"><inertial><origin xyz="0 0 0.1"/><mass value="1"/>
        <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <link name="b"><inertial><origin xyz="0 0 0.1"/><mass value="1"/>
        <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <joint name="j1" type="revolute"><parent link="base"/><child link="a"/>
        <origin xyz="0 0 0.2"/><axis xyz="0 1 0"/>
        <limit LIMIT1 effort="10" velocity="1"/></joint>
      <joint name="j2" type="JTYPE"><parent link="a"/><child link="b"/>
        <origin xyz="0 0 0.2"/><axis xyz="0 1 0"/>
        <limit lower="-1" upper="1" effort="EFFORT" velocity="1"/>MIMIC</joint>
    </robot>
""")


def _urdf(tmp_path: Path, *, limit1='lower="-1" upper="1"', jtype="revolute", effort="10",
          mimic="") -> Path:  # fmt: skip
    path = tmp_path / "arm.urdf"
    path.write_text(URDF.replace("LIMIT1", limit1).replace("JTYPE", jtype)
                    .replace("EFFORT", effort).replace("MIMIC", mimic))  # fmt: skip
    return path


URDF_CASES = {
    "mimic multiplier nan": (dict(mimic='<mimic joint="j1" multiplier="nan"/>'),
                             ["<joint> 'j2': <mimic> multiplier='nan'; expected a finite"]),
    "mimic offset inf": (dict(mimic='<mimic joint="j1" multiplier="1" offset="inf"/>'),
                         ["<joint> 'j2': <mimic> offset='inf'"]),
    "mimic multiplier text": (dict(mimic='<mimic joint="j1" multiplier="half"/>'),
                              ["multiplier='half' is not a number"]),
    "mimic naming a missing joint": (dict(mimic='<mimic joint="jx"/>'),
                                     ["<mimic joint='jx'> names no joint", "['j1']"]),
    "mimic without a joint": (dict(mimic="<mimic/>"), ["<mimic joint=None> names no joint"]),
    "mimic of itself": (dict(mimic='<mimic joint="j2"/>'), ["names the joint itself"]),
    "mimic on a fixed joint": (dict(jtype="fixed", mimic='<mimic joint="j1"/>'),
                               ["couples 'j2' of type 'fixed'", "drop the coupling"]),
    "inverted limits": (dict(limit1='lower="1" upper="-1"'),
                        ["<joint> 'j1': <limit> lower=1 > upper=-1", "unlimited"]),
    "limit nan": (dict(limit1='lower="nan" upper="1"'), ["<limit> lower='nan'"]),
    "limit inf": (dict(limit1='lower="-1" upper="inf"'), ["<limit> upper='inf'"]),
    "negative effort": (dict(effort="-5"), ["<joint> 'j2': <limit> effort=-5"]),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(URDF_CASES))
def test_bad_urdf_numbers_are_refused_by_info_solve_and_the_loader(tmp_path, capsys, case):
    kwargs, fragments = URDF_CASES[case]
    path = _urdf(tmp_path, **kwargs)
    code, out, err = run(capsys, "info", path)
    one_line(code, err, f"lienewton: error: {path}: ", *fragments)
    with pytest.raises(ModelError) as info:
        load_mjcf(path)
    assert str(info.value).startswith(f"{path}: ")
    problem = tmp_path / "p.toml"
    problem.write_text('mjcf = "arm.urdf"\nt_f = 1.0\n[start]\nj1 = 0.0\nj2 = 0.0\n'
                       '[end]\nj1 = 10.0\nj2 = 10.0\n[spline]\ncontrol_points = 6\n')  # fmt: skip
    code, out, err = run(capsys, "solve", problem)
    one_line(code, err, f"{problem}: key 'mjcf': {path}: ", *fragments)


def test_a_good_mimic_is_kept_as_a_coupling(tmp_path):
    """The correct answer: a valid <mimic> becomes the joint equality it says."""
    model = load_mjcf(_urdf(tmp_path, mimic='<mimic joint="j1" multiplier="0.5" offset="0.1"/>'))
    (c,) = model.couplings
    assert (c.element1, c.element2) == ("j2", "j1")
    np.testing.assert_allclose(c.poly[:2], [0.1, 0.5])


def test_a_urdf_without_joints_is_not_usable(tmp_path, capsys):
    path = tmp_path / "one.urdf"
    path.write_text('<robot name="one"><link name="base"><inertial><mass value="1"/>'
                    '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>'
                    "</link></robot>")  # fmt: skip
    code, out, err = run(capsys, "info", path)
    assert code == 2 and out.splitlines()[-1] == "not usable: 1 unsupported element"
    assert "the model has no joints; expected at least one hinge or slide joint" in out
    problem = tmp_path / "p.toml"
    problem.write_text('mjcf = "one.urdf"\nt_f = 1.0\n[start]\n[end]\n[spline]\n'
                       "control_points = 6\n")  # fmt: skip
    code, _, err = run(capsys, "solve", problem)
    one_line(code, err, "key 'mjcf'", "the model has no joints")


def _star_urdf(path: Path, n: int) -> Path:
    links = "".join(f'<link name="l{i}"><inertial><mass value="1"/><inertia ixx="1" iyy="1" '
                    f'izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
                    for i in range(n + 1))  # fmt: skip
    joints = "".join(f'<joint name="j{i}" type="revolute"><parent link="l0"/><child link="l{i}"/>'
                     f'<axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>'
                     "</joint>" for i in range(1, n + 1))  # fmt: skip
    path.write_text(f'<robot name="star">{links}{joints}</robot>')
    return path


def test_a_3000_link_urdf_is_refused_before_it_is_compiled(tmp_path, capsys, monkeypatch):
    """info on a 3000-link URDF compiled it three times (2 min 4 s); now the size cap is
    checked on the parsed file, and nothing is compiled (a compile would raise here)."""
    import mujoco

    path = _star_urdf(tmp_path / "star.urdf", 3000)
    monkeypatch.setattr(mujoco, "MjSpec", None)  # any compile attempt would raise TypeError
    code, _, err = run(capsys, "info", path)
    one_line(code, err, f"{path}: 3000 joints; expected at most {MAX_JOINTS}")


def test_info_compiles_the_model_once(monkeypatch, capsys):
    from lienewton.models import mjcf_compile

    calls = []
    original = mjcf_compile.compile_model
    monkeypatch.setattr(mjcf_compile, "compile_model",
                        lambda source: calls.append(source) or original(source))  # fmt: skip
    path = bundled_path("rower")
    code, out, _ = run(capsys, "info", path)
    assert code == 0 and out.splitlines()[-1] == "usable"
    assert calls == [str(path)]


MJCF_CASES = {
    "damping nan": ('<joint name="elbow" type="hinge" axis="0 -1 0"/>',
                    '<joint name="elbow" type="hinge" axis="0 -1 0" damping="nan"/>',
                    ["<joint> 'elbow': damping nan; expected a finite number >= 0"]),
    "damping inf": ('<joint name="elbow" type="hinge" axis="0 -1 0"/>',
                    '<joint name="elbow" type="hinge" axis="0 -1 0" damping="inf"/>',
                    ["<joint> 'elbow': damping inf"]),
    "negative damping": ('<joint name="elbow" type="hinge" axis="0 -1 0"/>',
                         '<joint name="elbow" type="hinge" axis="0 -1 0" damping="-1"/>',
                         ["<joint> 'elbow': damping -1; expected a finite number >= 0"]),
    "negative armature": ('<joint name="elbow" type="hinge" axis="0 -1 0"/>',
                          '<joint name="elbow" type="hinge" axis="0 -1 0" armature="-0.1"/>',
                          ["<joint> 'elbow': armature -0.1"]),
    "range nan": ('<joint name="elbow" type="hinge" axis="0 -1 0"/>',
                  '<joint name="elbow" type="hinge" axis="0 -1 0" range="nan 10" limited="true"/>',
                  ["<joint> 'elbow': range [nan, 0.174533]; expected finite numbers lo < hi"]),
    "axis nan": ('<joint name="elbow" type="hinge" axis="0 -1 0"/>',
                 '<joint name="elbow" type="hinge" axis="0 nan 0"/>',
                 ["<joint> 'elbow': axis [", "expected finite numbers"]),
    "body pos inf": ('<body name="link2" pos="1 0 0">', '<body name="link2" pos="inf 0 0">',
                     ["<body> 'link2': pos [inf, 0.0, 0.0]"]),
    "gear nan": ('<motor name="elbow" joint="elbow" gear="1"/>',
                 '<motor name="elbow" joint="elbow" gear="nan"/>',
                 ["<actuator> 'elbow': gear [nan"]),
    "polycoef nan": ("</worldbody>", '</worldbody><equality><joint joint1="elbow" '
                     'joint2="shoulder" polycoef="0 nan 0 0 0"/></equality>',
                     ["<equality> #0: data (polycoef, anchors) [0.0, nan"]),
    "gravity nan": ('gravity="0 0 -9.81"', 'gravity="0 0 nan"', ["<option> gravity"]),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(MJCF_CASES))
def test_bad_mjcf_numbers_are_refused(tmp_path, capsys, case):
    old, new, fragments = MJCF_CASES[case]
    assert old in TWO_LINK_XML
    path = tmp_path / "arm.xml"
    path.write_text(TWO_LINK_XML.replace(old, new, 1))
    code, _, err = run(capsys, "info", path)
    one_line(code, err, f"lienewton: error: {path}: ", *fragments)
    problem = two_link_copy(tmp_path / "p")
    (tmp_path / "p" / "two_link.xml").write_text(path.read_text())
    code, _, err = run(capsys, "solve", problem)
    one_line(code, err, "key 'mjcf'", *fragments)


# =========================================================================== problem files


def test_hold_on_every_joint_is_refused(tmp_path, capsys):
    problem = two_link_copy(tmp_path, **{
        "[start]          # hanging at rest (degrees)\nshoulder = -90.0\nelbow = 0.0":
            "[hold]\nshoulder = 0.0\nelbow = 0.0\n\n[start]",
        "[end]            # link 1 horizontal, link 2 straight up, at rest\nshoulder = 0.0\n"
        "elbow = 90.0": "[end]",
    })  # fmt: skip
    code, _, err = run(capsys, "solve", problem)
    one_line(code, err, "key 'hold'", "fix every joint; expected at least one joint left")


@pytest.mark.parametrize("t_f", ["1e4", "1e9", "601.0"])
def test_a_longer_motion_than_the_bound_is_refused_when_built(tmp_path, capsys, t_f):
    problem = two_link_copy(tmp_path, **{"t_f = 1.0": f"t_f = {t_f}"})
    for command in ("solve", "validate"):
        code, out, err = run(capsys, command, problem)
        one_line(code, err, "key 't_f'", f"expected a time <= {MAX_T_F:g} s")
        assert "iterations" not in out  # refused before solving


def test_report_lists_a_too_long_motion_and_writes_the_rest(tmp_path, capsys):
    """t_f = 1e9 asked for 3.6 TiB after every solve, and report wrote nothing; now the
    problem is an error row before any run, and the report is written."""
    long = two_link_copy(tmp_path / "long", **{"t_f = 1.0": "t_f = 1e9",
                                               'name = "two_link"': 'name = "long"'})
    out = tmp_path / "report"
    code, stdout, _ = run(capsys, "report", long, "two_link", "--solvers", "newton",
                          "--out", out)  # fmt: skip
    assert code == 1  # a problem could not be built (documented exit status)
    assert "long: error: " in stdout and "key 't_f'" in stdout
    import pandas as pd

    rows = pd.read_csv(out / "results.csv").set_index("problem")
    assert rows.loc["long", "status"] == "error" and rows.loc["two_link", "status"] == "converged"


@pytest.mark.parametrize(
    ("spec", "fragments"),
    [
        ("package:numpy/../../x.xml", ["leaves the install folder"]),
        ("package:numpy/numpy/../../../../../../etc/passwd", ["leaves the install folder"]),
        ("package:numpy//etc/passwd", ["relative file path inside its install folder"]),
        ("package:numpy/scipy/__init__.py", ["is not a file that 'numpy' installed"]),
        ("package:numpy/no/such/file.xml", ["'numpy' has no file no/such/file.xml"]),
        ("package:no-such-dist-xyz/a.xml", ["'no-such-dist-xyz' is not installed"]),
        ("package:numpy", ["expected 'package:DIST/PATH'"]),
    ],
)  # fmt: skip
def test_package_paths_stay_inside_the_distribution(tmp_path, capsys, spec, fragments):
    problem = two_link_copy(tmp_path, **{'mjcf = "two_link.xml"': f'mjcf = "{spec}"'})
    code, _, err = run(capsys, "solve", problem)
    one_line(code, err, f"{problem}: key 'mjcf': ", *fragments)
    code, _, err = run(capsys, "info", spec)
    one_line(code, err, "info: key 'mjcf': ", *fragments)


def test_a_symlink_out_of_the_install_folder_is_refused(tmp_path, monkeypatch):
    """A link planted in an install folder, and listed in its distribution's RECORD,
    pointing out of that folder resolves outside: refused.  The distribution is a fake one
    in tmp_path (a ``*.dist-info`` with its RECORD), put on sys.path, so that no test
    writes into the venv; its plain file, listed the same way, resolves."""
    from lienewton.models.problem import package_file

    site = tmp_path / "site"
    info = site / "lienewton_fake_dist-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: lienewton-fake-dist\n"
                                   "Version: 1.0\n")  # fmt: skip
    (info / "RECORD").write_text("fake/arm.xml,,\nfake/link.xml,,\n"
                                 "lienewton_fake_dist-1.0.dist-info/METADATA,,\n"
                                 "lienewton_fake_dist-1.0.dist-info/RECORD,,\n")  # fmt: skip
    (site / "fake").mkdir()
    (site / "fake" / "arm.xml").write_text(TWO_LINK_XML)
    (tmp_path / "outside.xml").write_text(TWO_LINK_XML)
    try:
        (site / "fake" / "link.xml").symlink_to(tmp_path / "outside.xml")
    except OSError:
        pytest.skip("this file system has no symbolic links")
    monkeypatch.syspath_prepend(str(site))
    inside = package_file("package:lienewton-fake-dist/fake/arm.xml", "p.toml")
    assert inside == (site / "fake" / "arm.xml").resolve()
    with pytest.raises(ProblemError, match="leaves the install folder"):
        package_file("package:lienewton-fake-dist/fake/link.xml", "p.toml")


def test_a_shipped_package_path_still_resolves():
    """The correct answer: the robot problems' package: files load."""
    import importlib.metadata

    from lienewton.models.problem import package_file

    try:
        importlib.metadata.distribution("robosuite-models")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("robosuite-models is not installed (the robots extra)")

    path = package_file("package:robosuite-models/robosuite_models/assets/robots/arx5/robot.xml",
                        "arx5.toml")  # fmt: skip
    assert path.is_file() and path.is_absolute() and ".." not in path.parts


# =========================================================================== bounds on work


def test_validate_timestep_below_the_bound_is_refused_before_solving(capsys):
    code, out, err = run(capsys, "validate", "two_link", "--timestep", "1e-8")
    one_line(code, err, "--timestep: got 1e-08 s", f"at least {bounds.MIN_TIMESTEP:g} s")
    assert out == ""  # nothing solved, nothing replayed


@pytest.mark.parametrize(("option", "value"), [("--timestep", "inf"), ("--timestep", "nan"),
                                               ("--timestep", "-1"), ("--window", "inf"),
                                               ("--window", "nan")])  # fmt: skip
def test_validate_non_finite_steps_are_refused(capsys, option, value):
    code, out, err = run(capsys, "validate", "two_link", option, value)
    one_line(code, err, f"{option}: got ")
    assert out == ""


def test_too_many_replay_steps_are_refused_before_solving(tmp_path, capsys):
    problem = two_link_copy(tmp_path, **{"t_f = 1.0": "t_f = 500.0"})
    code, out, err = run(capsys, "validate", problem, "--timestep", "5e-4")
    one_line(code, err, "2e+06 steps", f"at most {bounds.MAX_REPLAY_STEPS:.3g}",
             "give a step of at least 0.001 s")
    assert "iterations" not in out


def test_the_chosen_step_is_bounded_too_before_the_first_replay(tmp_path):
    from lienewton.harness.validation.validate import validate

    # dm-control's manipulator over 3 s: its stable step (5.79 µs) needs 1.04e6 steps at
    # dt/2, and no longer step is stable, so the message must not suggest one.
    from lienewton.models.problem import robot_problems

    text = next(p for p in robot_problems() if p.name == "manipulator.toml").read_text()
    assert "t_f = 1.5\n" in text
    (tmp_path / "long.toml").write_text(text.replace("t_f = 1.5\n", "t_f = 3.0\n"))
    built = build(load_problem(tmp_path / "long.toml"))
    with pytest.raises(bounds.ReplayBoundError) as info:
        validate(built, built.objective.x0)
    said = str(info.value)
    assert said.startswith("chosen timestep: the replay of t_f = 3 s at dt/2 = 2.89")
    assert "steps, expected at most 1e+06" in said and "give a step of at least" not in said
    assert re.search(r"the model's RK4 stability allows a step of at most 5\.79e-06 s, so "
                     r"give a motion of at most 2\.9 s, or --integrator implicitfast$", said)


def test_every_shipped_problem_is_within_the_bounds():
    """The bounds admit every bundled and robot problem: t_f, and the replay at the step
    validate chooses (2 ms, or the stable step of the model along the guess's poses: the
    manipulator's 5.79 µs, 5.2e5 steps at dt/2)."""
    from lienewton.harness.validation.replay_model import DEFAULT_TIMESTEP, replay_model
    from lienewton.harness.validation.validate import chosen_timestep
    from lienewton.models.problem import bundled_problems, robot_problems

    steps = {}
    for path in bundled_problems() + robot_problems():
        built = build(load_problem(path))
        t_f = built.objective.spline.t_f
        assert t_f <= MAX_T_F
        m0, _ = replay_model(built, DEFAULT_TIMESTEP, "rk4")
        stiffness, dt = chosen_timestep(built, m0, built.objective.x0)
        bounds.check_replay(t_f, dt, stability=stiffness.rk4_step)
        steps[built.problem.name] = 2 * t_f / dt
    assert max(steps, key=steps.get) == "manipulator"
    assert 5.1e5 < steps["manipulator"] < 5.3e5 < bounds.MAX_REPLAY_STEPS / 1.8


# =========================================================================== sweep CSVs


@pytest.fixture(scope="module")
def sweep_csvs(tmp_path_factory):
    """A finished two-link sweep's results.csv and iterations.csv (4 runs)."""
    folder = tmp_path_factory.mktemp("sweep")
    grid = folder / "grid.toml"
    grid.write_text('problems = ["two_link"]\nsolvers = ["newton", "bfgs"]\n'
                    "control_points = [7]\nseeds = [0, 1]\n")  # fmt: skip
    sweeps.run_sweep(sweeps.load_sweep(grid), folder / "out" / "results.csv", progress=False,
                     record=False)  # fmt: skip
    return folder / "out"


def _csv_with(src: Path, dst: Path, column: str, value: str, line: int = 2) -> Path:
    """A copy of the sweep folder whose results.csv has ``value`` in ``column`` at ``line``."""
    shutil.copytree(src, dst)
    lines = (dst / "results.csv").read_text().splitlines(keepends=True)
    header = lines[0].rstrip("\n").split(",")
    cells = lines[line - 1].rstrip("\n").split(",")
    cells[header.index(column)] = value
    lines[line - 1] = ",".join(cells) + "\n"
    (dst / "results.csv").write_text("".join(lines))
    return dst / "results.csv"


SWEEP_CSV_CASES = {
    "a float in an integer column": ("iterations", "6.5", "an integer (or an empty cell)"),
    "a 20-digit integer": ("nfev", "12345678901234567890", "an integer in [0, 2^53]"),
    "a negative count": ("ngev", "-1", "an integer in [0, 2^53]"),
    "zero control points": ("control_points", "0", "an integer in [1, 2^53]"),
    "a negative wall time": ("wall_time_s", "-1.0", "a finite number >= 0"),
    "an infinite wall time": ("wall_time_s", "inf", "a finite number >= 0"),
    "a negative time to best": ("time_to_best_s", "-0.5", "a finite number >= 0"),
    "text in a float column": ("cost", "abc", "a number (or an empty cell)"),
    "a negative gradient norm": ("grad_norm", "-1e-3", "a number >= 0"),
    "a boolean that is not one": ("converged", "yes", "True or False"),
    "an underscored number": ("cost", "1_000.0", "a number (or an empty cell)"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(SWEEP_CSV_CASES))
def test_a_bad_sweep_cell_is_refused_naming_line_and_column(sweep_csvs, tmp_path, capsys, case):
    column, value, expected = SWEEP_CSV_CASES[case]
    path = _csv_with(sweep_csvs, tmp_path / "s", column, value)
    code, out, err = run(capsys, "sweep-report", path)
    one_line(code, err, f"{path}: line 2: column {column!r}: got {value!r}, expected {expected}")
    assert not (path.parent / "summary.md").exists()  # refused before anything was written


def test_an_iterations_csv_of_another_sweep_is_refused(sweep_csvs, tmp_path, capsys):
    other = tmp_path / "other"
    other.mkdir()
    grid = other / "g.toml"
    grid.write_text('problems = ["two_link"]\nsolvers = ["steepest_descent"]\nmax_iter = 3\n')
    sweeps.run_sweep(sweeps.load_sweep(grid), other / "results.csv", progress=False,
                     record=False)  # fmt: skip
    mixed = tmp_path / "mixed"
    shutil.copytree(sweep_csvs, mixed)
    shutil.copy(other / "iterations.csv", mixed / "iterations.csv")
    code, _, err = run(capsys, "sweep-report", mixed / "results.csv")
    one_line(code, err, "run id 'two_link|steepest_descent|m9|k3|q10|s0'",
             "expected the iterations CSV of the same sweep")


def test_a_torn_last_line_and_a_non_finite_cost_are_read(sweep_csvs, tmp_path, capsys):
    """The correct answers: a torn tail is ignored, a NaN or inf J (a non_finite run) is a
    number, and the report is written.  (The row is made a non_finite run's: status,
    converged and stationary as the writer writes them; a stationary row's J is finite,
    refused otherwise: tests/test_hostile_round4_records.py.)"""
    path = _csv_with(sweep_csvs, tmp_path / "s", "cost", "nan", line=3)
    lines = path.read_text().splitlines(keepends=True)
    header, cells = lines[0].rstrip("\n").split(","), lines[2].rstrip("\n").split(",")
    for column, value in (("status", "non_finite"), ("converged", "False"),
                          ("stationary", "False")):  # fmt: skip
        cells[header.index(column)] = value
    lines[2] = ",".join(cells) + "\n"
    path.write_text("".join(lines))
    with open(path, "a") as f:
        f.write("two_link|newton|m7|k3|q10|s9,two_link,new")  # killed mid-append
    rows = store.read_results(path)
    assert len(rows) == 4 and math.isnan(rows["cost"].iloc[1])
    assert str(rows["iterations"].dtype) == "Int64" and rows["converged"].dtype == bool
    code, out, err = run(capsys, "sweep-report", path)
    assert code == 0, err


# =========================================================================== bench-history


def _bench_dir(tmp_path: Path, *runs: object) -> Path:
    folder = tmp_path / "bench"
    machine = folder / "Linux-CPython-3.11-64bit"
    machine.mkdir(parents=True)
    for i, data in enumerate(runs, start=1):
        text = data if isinstance(data, str) else json.dumps(data)
        (machine / f"{i:04d}_abc_20250101.json").write_text(text)
    return folder


def _bench(ratio=2.0, better="lower", name="test_ours[x]", base="test_peer[x]", **extra):
    info = {"ratio": ratio, "baseline": base, "better": better} | extra
    return {"fullname": name, "name": name, "extra_info": info}


def _run(*benchmarks, datetime="2025-01-01T00:00:00", commit=None) -> dict:
    return {"datetime": datetime, "commit_info": commit or {"id": "abc", "dirty": False},
            "benchmarks": list(benchmarks)}  # fmt: skip


BENCH_CASES = {
    "the file is a list": ([1, 2], "the file: got [1, 2] (list), expected a JSON object"),
    "benchmarks is an object": ({"datetime": "d", "benchmarks": {"a": 1}},
                                "key 'benchmarks': got {'a': 1} (dict)"),
    "benchmarks is a number": ({"datetime": "d", "benchmarks": 3}, "key 'benchmarks': got 3"),
    "an entry is a string": (_run("test_x"), "benchmarks[0]: got 'test_x' (str), expected an "
                             "object"),
    "an entry without a name": (_run({"extra_info": {}}), "benchmarks[0].fullname: got None"),
    "extra_info is a list": (_run({"name": "t", "extra_info": [1]}),
                             "benchmarks[0].extra_info: got [1] (list)"),
    "a ratio that is a string": (_run(_bench(ratio="2")), "extra_info.ratio: got '2' (str)"),
    "a ratio that is a boolean": (_run(_bench(ratio=True)), "extra_info.ratio: got True (bool)"),
    "a ratio of 0": (_run(_bench(ratio=0)), "extra_info.ratio: got 0 (int), expected a finite "
                     "ratio of medians > 0"),
    "a negative ratio": (_run(_bench(ratio=-1.5)), "extra_info.ratio: got -1.5"),
    "a NaN ratio": (_run(_bench(ratio=math.nan)), "extra_info.ratio: got nan"),
    "a ratio without a baseline": (_run(_bench(base=None)), "extra_info.baseline: got None"),
    "an unknown direction": (_run(_bench(better="sideways")),
                             "extra_info.better: got 'sideways' (str), expected 'lower' or "
                             "'higher'"),
    "a repeated name": (_run(_bench(), _bench()), "benchmarks[1].fullname"),
    "no datetime": ({"benchmarks": [_bench()]}, "key 'datetime': got None"),
    "commit_info is a list": (_run(_bench(), commit=[1]), "key 'commit_info': got [1] (list)"),
    "commit id a number": (_run(_bench(), commit={"id": 5}), "key 'commit_info'"),
    "deeply nested": ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    "not JSON": ("{nope", "expected a pytest-benchmark JSON"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(BENCH_CASES))
def test_a_malformed_benchmark_run_is_refused(tmp_path, capsys, case):
    data, fragment = BENCH_CASES[case]
    folder = _bench_dir(tmp_path, data)
    code, out, err = run(capsys, "bench-history", folder)
    path = folder / "Linux-CPython-3.11-64bit" / "0001_abc_20250101.json"
    one_line(code, err, f"lienewton: error: {path}: ", fragment)
    assert out == ""


def test_bench_history_still_flags_a_worsened_ratio(tmp_path, capsys):
    """The correct answers: ours / peer 2.0 then 3.0 is 50 % worse (exit 1); a foil / ours
    ratio ("higher" is better) that falls by 40 % is worse too; a first ratio of 0 was
    never a reference (refused above)."""
    folder = _bench_dir(
        tmp_path,
        _run(_bench(2.0), _bench(10.0, "higher", "test_fd[x]", "test_ours[x]"),
             datetime="2025-01-01T00:00:00"),
        _run(_bench(3.0), _bench(6.0, "higher", "test_fd[x]", "test_ours[x]"),
             datetime="2025-01-02T00:00:00"),
    )  # fmt: skip
    code, out, err = run(capsys, "bench-history", folder)
    assert code == 1, err
    rows = history.history(history.load_runs(folder), 0.25)
    changes = {(r.key, r.run.datetime[:10]): r.change for r in rows if r.change is not None}
    assert changes[("test_ours[x] / test_peer[x]", "2025-01-02")] == pytest.approx(0.5)
    assert changes[("test_fd[x] / test_ours[x]", "2025-01-02")] == pytest.approx(0.4)
    assert all(r.worse for r in rows if r.change is not None)


# =========================================================================== report folders


def _read_only_folder(tmp_path: Path) -> Path:
    """A folder this process cannot create anything in (root ignores permission bits, so
    there a path under /proc, which no one can write)."""
    if os.geteuid() == 0:
        return Path("/proc") / f"lienewton-{os.getpid()}" / "report"
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    return ro / "report"


def test_a_read_only_out_is_refused_before_any_solve(tmp_path, capsys):
    out = _read_only_folder(tmp_path)
    code, stdout, err = run(capsys, "report", "two_link", "--solvers", "newton", "--out", out)
    one_line(code, err, f"report folder {out}", "expected a writable folder")
    assert "converged" not in stdout  # nothing was solved


@pytest.mark.parametrize("force", [(), ("--force",)])
def test_an_out_that_is_a_file_is_refused_as_a_file_with_or_without_force(tmp_path, capsys,
                                                                          force):  # fmt: skip
    """Not "use --force", which could never replace a file with a folder."""
    out = tmp_path / "afile"
    out.write_text("mine")
    code, stdout, err = run(capsys, "report", "two_link", "--solvers", "newton", "--out", out,
                            *force)  # fmt: skip
    one_line(code, err, f"report folder {out} exists and is not a folder; expected a folder")
    assert "--force" not in err and out.read_text() == "mine" and "converged" not in stdout


def test_out_through_dotdot_leaves_no_stray_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, stdout, err = run(capsys, "report", "two_link", "--solvers", "newton", "--out",
                            "a/../dd")  # fmt: skip
    assert code == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dd"]
    assert (tmp_path / "dd" / "summary.md").is_file()


@pytest.mark.slow
def test_force_deletes_only_what_the_manifest_lists(tmp_path, capsys):
    out = tmp_path / "r"
    assert run(capsys, "report", "two_link", "--solvers", "newton", "--out", out)[0] == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["schema"] == "lienewton.report-manifest/1"
    assert set(manifest["files"]) == {p.name for p in out.iterdir()} - {"manifest.json"}
    mine = {"convergence_mine.png": b"mine", "snapshots_x.png": b"mine too",
            "notes.md": b"my notes"}  # fmt: skip
    for name, data in mine.items():
        (out / name).write_bytes(data)
    (out / "sub").mkdir()
    (out / "sub" / "f.txt").write_text("nested")
    code, _, err = run(capsys, "report", "closed_chain", "--solvers", "newton", "--out", out,
                       "--force")  # fmt: skip
    assert code == 0, err
    for name, data in mine.items():
        assert (out / name).read_bytes() == data
    assert (out / "sub" / "f.txt").read_text() == "nested"
    assert not list(out.glob("*_two_link.png"))  # the old report's own plots are gone
    assert (out / "convergence_closed_chain.png").is_file()
    assert not [p for p in tmp_path.iterdir() if reports.TMP_MARK in p.name]


def test_force_refuses_a_file_no_manifest_lists(tmp_path, capsys):
    out = tmp_path / "r"
    out.mkdir()
    (out / "results.csv").write_text("my own table")
    code, _, err = run(capsys, "report", "two_link", "--out", out, "--force")
    one_line(code, err, "results.csv would be replaced but no lienewton manifest.json")
    assert (out / "results.csv").read_text() == "my own table"


@pytest.mark.slow
def test_a_plot_name_of_the_users_in_the_way_is_refused_and_the_folder_kept(tmp_path, capsys):
    out = tmp_path / "r"
    assert run(capsys, "report", "two_link", "--solvers", "newton", "--out", out)[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    (out / "torques_closed_chain.png").write_bytes(b"mine")
    code, _, err = run(capsys, "report", "closed_chain", "--solvers", "newton", "--out", out,
                       "--force")  # fmt: skip
    one_line(code, err, "torques_closed_chain.png is in the way", "the folder is left as it was")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before | {
        "torques_closed_chain.png": b"mine"}
    assert not [p for p in tmp_path.iterdir() if reports.TMP_MARK in p.name]


def test_the_working_directory_is_not_a_report_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "keep.txt").write_text("x")
    for out in (".", str(tmp_path.parent)):
        code, _, err = run(capsys, "report", "two_link", "--out", out, "--force")
        one_line(code, err, "holds the working directory")
    assert (tmp_path / "keep.txt").read_text() == "x"


def test_a_stale_staging_folder_of_a_dead_process_is_removed(tmp_path, capsys):
    out = tmp_path / "r"
    stale = tmp_path / f".r{reports.TMP_MARK}999999999-deadbeef"
    stale.mkdir()
    (stale / "results.csv").write_text("half")
    live = tmp_path / f".r{reports.TMP_MARK}{os.getpid()}-cafe0123"  # this process: kept
    live.mkdir()
    assert run(capsys, "report", "two_link", "--solvers", "newton", "--out", out)[0] == 0
    assert not stale.exists() and live.exists()


# =========================================================================== sweep outputs

SWEEP = 'problems = ["two_link"]\nsolvers = ["newton"]\n'


@pytest.mark.parametrize("output", ["/tmp/lienewton-abs/results.csv", "../up.csv",
                                    "a/../../up.csv", "link/results.csv"])  # fmt: skip
def test_a_sweep_output_key_outside_the_working_directory_is_refused(tmp_path, capsys,
                                                                     monkeypatch, output):
    work = tmp_path / "work"
    work.mkdir()
    (work / "link").symlink_to(tmp_path)  # inside by name, outside in fact
    sweep = work / "s.toml"
    sweep.write_text(SWEEP + f"output = {output!r}\n")
    monkeypatch.chdir(work)
    code, _, err = run(capsys, "sweep", sweep)
    one_line(code, err, f"{sweep}: key 'output': {output!r}", "outside the working directory",
             "--out")
    assert sorted(p.name for p in work.iterdir()) == ["link", "s.toml"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"]


def test_a_sweep_output_key_inside_and_an_out_anywhere_are_taken(tmp_path, capsys, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    sweep = work / "s.toml"
    sweep.write_text(SWEEP + 'output = "runs/../here/results.csv"\n')
    monkeypatch.chdir(work)
    code, out, err = run(capsys, "sweep", sweep, "--no-record", "--no-report")
    assert code == 0, err
    assert (work / "here" / "results.csv").is_file() and not (work / "runs").exists()
    elsewhere = tmp_path / "elsewhere" / "results.csv"
    code, out, err = run(capsys, "sweep", sweep, "--out", elsewhere, "--no-record", "--no-report")
    assert code == 0 and elsewhere.is_file(), err


def test_a_held_sweep_lock_refuses_a_second_sweep_with_its_pid(tmp_path, capsys):
    """The lock of a live holder (a child process here) refuses a sweep before it opens,
    truncates (--force) or resumes any file."""
    import subprocess

    out = tmp_path / "results.csv"
    out.write_text("the first sweep's rows\n")
    sweep = tmp_path / "s.toml"
    sweep.write_text(SWEEP)
    hold = textwrap.dedent("""
        import sys, time
        from pathlib import Path
        from lienewton.harness.sweep.lock import output_lock
        with output_lock(Path(sys.argv[1])):
            print("held", flush=True)
            time.sleep(600)
    """)
    child = subprocess.Popen([sys.executable, "-c", hold, str(out)], stdout=subprocess.PIPE,
                             text=True)  # fmt: skip
    try:
        assert child.stdout.readline().strip() == "held"
        for extra in ([], ["--force"], ["--resume"]):
            code, _, err = run(capsys, "sweep", sweep, "--out", out, *extra)
            one_line(code, err, f"another sweep (pid {child.pid}) is writing this output")
        code, _, err = run(capsys, "sweep-report", out)
        one_line(code, err, f"pid {child.pid}")
        assert out.read_text() == "the first sweep's rows\n"
    finally:
        child.kill()
        child.wait()
    # the holder is gone (killed): the kernel released its lock, and the next sweep takes
    # it over, though the lock file still names the dead pid
    assert (tmp_path / ".results.csv.lock").read_text().strip() == str(child.pid)
    code, _, err = run(capsys, "sweep", sweep, "--out", out, "--force", "--no-record",
                       "--no-report")  # fmt: skip
    assert code == 0, err
    assert not (tmp_path / ".results.csv.lock").exists()  # removed by the sweep that ended
    assert len(store.read_results(out)) == 1


def test_every_error_here_is_a_lienewton_error():
    """The classes the surfaces above raise all derive from LieNewtonError (so the CLI
    prints them on one line with exit 2)."""
    from lienewton.harness.report.staging import ReportFolderError
    from lienewton.harness.sweep.lock import OutputLocked

    for cls in (record.RecordError, bounds.ReplayBoundError, history.HistoryError,
                ReportFolderError, OutputLocked, store.SweepError):  # fmt: skip
        assert issubclass(cls, LieNewtonError)
