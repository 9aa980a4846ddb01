"""Round-4 hostile tests of the Python API's argument checks (the audit's items 1, 2, 12,
14-22): a wrong argument raises the project's own error, or TypeError, in one line naming
the parameter; nothing is coerced or dropped."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

import lienewton
from lienewton.dynamics.compiled import resolve_threads
from lienewton.harness.multistart import multistart, start_points
from lienewton.harness.refine import COARSE_RTOL, refine
from lienewton.models.errors import InputError, ProblemError
from lienewton.models.problem import Problem, load_problem
from lienewton.solvers import Result

TWO_JOINTS = ("<mujoco><worldbody><body><joint name='a'/><geom size='0.1'/>"
              "<body pos='1 0 0'><joint name='b'/><geom size='0.1'/></body></body>"
              "</worldbody>{}</mujoco>")  # fmt: skip
POSES = {"start": {"a": 0.0, "b": 0.0}, "end": {"a": 1.0, "b": 1.0}, "t_f": 1.0,
         "control_points": 6}  # fmt: skip


@pytest.fixture(scope="module")
def built():
    return lienewton.build("two_link")


@pytest.fixture(scope="module")
def result(built):
    return lienewton.minimize(built)


def _one_line(e: pytest.ExceptionInfo) -> str:
    text = str(e.value)
    assert "\n" not in text
    return text


# -- item 1: an MjSpec MuJoCo refuses is refused, not compiled with elements dropped -------


@pytest.mark.parametrize("extra, fragment", [
    ("<equality><joint joint1='a' joint2='zzz'/></equality>",
     "unknown element 'zzz' in equality constraint 0"),
    ("<actuator><motor joint='a'/><motor joint='zzz'/></actuator>",
     "unknown transmission target 'zzz'"),
    ("<tendon><fixed name='t'><joint joint='zzz' coef='1'/></fixed></tendon>",
     "joint 'zzz' not found in tendon 0"),
    ("<sensor><jointpos joint='zzz'/></sensor>", "unrecognized name 'zzz'"),
])  # fmt: skip
def test_spec_that_mujoco_refuses_is_refused(extra, fragment):
    spec = mujoco.MjSpec.from_string(TWO_JOINTS.format(extra))
    with pytest.raises(ProblemError) as e:
        Problem.create(spec, **POSES)
    text = _one_line(e)
    assert text.startswith("Problem.create: argument 'model': MuJoCo cannot compile the MjSpec: ")
    assert fragment in text


def test_valid_spec_still_accepted_and_untouched():
    spec = mujoco.MjSpec.from_string(
        TWO_JOINTS.format("<actuator><motor joint='a'/><motor joint='b'/></actuator>"))
    p = Problem.create(spec, **POSES)
    assert p.mjb is not None and lienewton.build(p).model is not None


# -- item 2: refine's coarse Result is checked ------------------------------------------------


def test_refine_coarse_not_a_result(built):
    with pytest.raises(ProblemError, match=r"^refine: coarse: got str, expected a lienewton "
                       r"Result of the built problem, or None$"):  # fmt: skip
        refine(built, coarse="x")


def test_refine_coarse_of_another_size(built, result):
    other = dataclasses.replace(result, x=np.zeros(built.objective.n + 5))
    with pytest.raises(ProblemError, match=r"^refine: coarse: its x has shape \(15,\), "
                       r"expected \(10,\): a Result of another problem$"):  # fmt: skip
        refine(built, coarse=other)


def test_refine_coarse_of_another_problem_same_size(built, result):
    other = dataclasses.replace(result, fun=result.fun * (1 + 100 * COARSE_RTOL))
    with pytest.raises(ProblemError) as e:
        refine(built, coarse=other)
    assert "refine: coarse: its fun" in _one_line(e)
    assert "of this problem (relative tolerance 1e-09): a Result of another problem" in str(e.value)


def test_refine_coarse_own_result_accepted(built, result):
    ref = refine(built, coarse=result, max_levels=1)
    assert ref.levels[0].result is result


# -- item 21: max_control_points below the problem's own -------------------------------------


@pytest.mark.parametrize("value", [2, 8, 9.5, True, "20"])
def test_refine_max_control_points_below_own(built, value):
    with pytest.raises(ProblemError, match=r"^refine: max_control_points: got .*, expected an "
                       r"integer >= the problem's own 9 control points per joint$"):  # fmt: skip
        refine(built, max_control_points=value)


# -- item 12: validate's x -----------------------------------------------------------------


@pytest.mark.parametrize("make, fragment", [
    (lambda x: x[:-1], "validate: x: got shape (9,), expected (10,)"),
    (lambda x: x.reshape(2, -1), "validate: x: got shape (2, 5), expected (10,)"),
    (lambda x: None, "validate: x: got NoneType, expected (10,) finite real numbers"),
    (lambda x: [str(v) for v in x], "validate: x: got an array of dtype <U"),
    (lambda x: np.full(10, np.nan), "validate: x: not finite (NaN or inf at index 0)"),
    (lambda x: x > 0, "validate: x: got an array of dtype bool"),
])  # fmt: skip
def test_validate_refuses_bad_x(built, result, make, fragment):
    with pytest.raises(ProblemError) as e:
        lienewton.validate(built, make(result.x))
    assert fragment in _one_line(e)


def test_validate_refuses_result_of_another_size(built, result):
    other = dataclasses.replace(result, x=np.zeros(15))
    with pytest.raises(ProblemError, match=r"^validate: x \(a Result's x\): got shape \(15,\), "
                       r"expected \(10,\)$"):  # fmt: skip
        lienewton.validate(built, other)


# -- item 18: validate's options ----------------------------------------------------------


@pytest.mark.parametrize("timestep", ["abc", True, float("inf"), float("nan"), -1.0, 0])
def test_validate_timestep(built, result, timestep):
    with pytest.raises(ProblemError, match=r"^timestep: got .*, expected a finite positive "
                       r"time in s or None$"):  # fmt: skip
        lienewton.validate(built, result, timestep=timestep)


def test_validate_thresholds_not_a_mapping(built, result):
    with pytest.raises(ProblemError, match=r"^thresholds: got list, expected a mapping of "
                       r"names \("):  # fmt: skip
        lienewton.validate(built, result, thresholds=[1])


@pytest.mark.parametrize("value", ["1", True, None])
def test_validate_threshold_value_not_a_number(built, result, value):
    with pytest.raises(ProblemError, match=r"^threshold 'replay_error': got .*, expected a "
                       r"number >= 0$"):  # fmt: skip
        lienewton.validate(built, result, thresholds={"replay_error": value})


def test_validate_tracking_not_a_bool(built, result):
    with pytest.raises(ProblemError, match=r"^tracking: got 'no', expected True or False$"):
        lienewton.validate(built, result, tracking="no")


# -- item 17: entry points given the wrong kind of object -----------------------------------


def test_validate_built_wrong_kind(result):
    with pytest.raises(TypeError, match=r"^validate: built: got Result, expected a "
                       r"BuiltProblem \(what lienewton.build returns\)$"):  # fmt: skip
        lienewton.validate(result, result)
    with pytest.raises(TypeError, match=r"^validate: built: got str"):
        lienewton.validate("two_link", result)


@pytest.mark.parametrize("value, kind", [(None, "NoneType"), (3, "int"), (b"two_link", "bytes")])
def test_build_and_load_problem_wrong_kind(value, kind):
    with pytest.raises(TypeError, match=rf"^build: problem: got {kind}, expected a Problem, a "
                       r"bundled problem's name or a TOML file's path \(str or "
                       r"os.PathLike\)$"):  # fmt: skip
        lienewton.build(value)
    with pytest.raises(TypeError, match=rf"^load_problem: name_or_path: got {kind}, expected "
                       r"a bundled problem's name"):  # fmt: skip
        load_problem(value)


def test_build_of_built_refused(built):
    with pytest.raises(TypeError, match=r"^build: problem: got BuiltProblem, expected a "
                       r"Problem, .*\(it is built already: use it as it is\)$"):  # fmt: skip
        lienewton.build(built)


def test_refine_none():
    with pytest.raises(TypeError, match=r"^refine: problem_or_built: got NoneType, expected "
                       r"a BuiltProblem, a Problem, a bundled problem's name"):  # fmt: skip
        refine(None)


def test_multistart_wrong_kind(built):
    for value, kind in (("two_link", "str"), (built.problem, "Problem")):
        with pytest.raises(TypeError, match=rf"^multistart: built: got {kind}, expected a "
                           r"BuiltProblem \(what lienewton.build returns\)$"):  # fmt: skip
            multistart(value)


def test_minimize_wrong_kind():
    with pytest.raises(TypeError, match=r"^minimize: problem: got str, expected a "
                       r"BuiltProblem \(lienewton.build\(problem\)\) or an "
                       r"Objective$"):  # fmt: skip
        lienewton.minimize("two_link")


# -- item 19: multistart's arguments --------------------------------------------------------


@pytest.mark.parametrize("kw, pattern", [
    ({"rtol": "a"}, r"^multistart: rtol: got 'a', expected a finite number >= 0$"),
    ({"rtol": float("nan")}, r"^multistart: rtol: got nan, expected a finite number >= 0$"),
    ({"angle": -1}, r"^multistart: angle: got -1, expected a finite number >= 0$"),
    ({"scale": np.full(2, np.nan)},
     r"^multistart: scale: got \[nan, nan\], expected \(2,\) finite numbers > 0$"),
    ({"scale": np.zeros(2)},
     r"^multistart: scale: got \[0.0, 0.0\], expected \(2,\) finite numbers > 0$"),
    ({"scale": [-1.0, 0.5]},
     r"^multistart: scale: got \[-1.0, 0.5\], expected \(2,\) finite numbers > 0$"),
    ({"scale": ["1", "1"]},
     r"^multistart: scale: got an array of dtype <U1, expected \(2,\) finite numbers > 0$"),
    ({"scale": "1"}, r"^multistart: scale: got str, expected \(2,\) finite numbers > 0$"),
    ({"x0": np.zeros(10)}, r"^multistart: x0: not accepted; the starts are start_points'"),
    ({"progress": 5}, r"^multistart: progress: got 5, expected a callable or None$"),
])  # fmt: skip
def test_multistart_arguments(built, kw, pattern):
    with pytest.raises(ProblemError, match=pattern):
        multistart(built, count=3, **kw)


def test_start_points_scale_checked(built):
    with pytest.raises(ProblemError, match=r"^multistart: scale has shape \(3,\), expected "
                       r"\(2,\)$"):  # fmt: skip
        start_points(built, 3, scale=[1.0, 1.0, 1.0])
    assert len(start_points(built, 3, scale=[0.1, 0.2])) == 3


# -- item 22: lienewton.minimize has solvers.minimize's positional signature ---------------


def test_minimize_positional_x0(built):
    o = built.objective
    r = lienewton.minimize(built, "newton", o.x0, 1e-2, 3)
    assert isinstance(r, Result) and r.nit <= 3
    assert r.history[0].fun == pytest.approx(o.fun(o.x0), rel=1e-12)


# -- item 14: the objective's x and gauss_newton -------------------------------------------


@pytest.mark.parametrize("make, message", [
    (lambda x: x[:-1], "x: got shape (9,), expected (10,)"),
    (lambda x: x.reshape(2, -1), "x: got shape (2, 5), expected (10,)"),
    (lambda x: ["1"] * 10, "x: got an array of dtype <U1, expected (10,) real numbers"),
    (lambda x: np.ones(10, bool), "x: got an array of dtype bool, expected (10,) real numbers"),
    (lambda x: None, "x: got NoneType, expected (10,) real numbers"),
])  # fmt: skip
@pytest.mark.parametrize("call", ["fun", "grad", "hess"])
def test_objective_refuses_bad_x(built, make, message, call):
    o = built.objective
    with pytest.raises(InputError) as e:
        getattr(o, call)(make(o.x0))
    assert _one_line(e) == message


def test_objective_accepts_lists_and_ints(built):
    o = built.objective
    assert o.fun(list(o.x0)) == o.fun(o.x0)
    assert np.isfinite(o.fun(np.zeros(o.n, int)))


def test_objective_gauss_newton_must_be_bool(built):
    o = built.objective
    with pytest.raises(InputError, match=r"^gauss_newton: got 'yes', expected True or False$"):
        o.hess(o.x0, gauss_newton="yes")
    assert o.hess(o.x0, gauss_newton=np.bool_(True))[0] == o.hess(o.x0, gauss_newton=True)[0]


# -- item 15: threads ----------------------------------------------------------------------


@pytest.mark.parametrize("value", [2.9, "2", True, "abc", float("nan"), float("inf"), 0, -1])
def test_threads_refused(value):
    with pytest.raises(InputError) as e:
        resolve_threads(value)
    assert _one_line(e) == f"threads: got {value!r}, expected a positive integer, 'auto' or None"


def test_threads_accepted():
    assert resolve_threads(2) == 2
    assert resolve_threads(np.int64(3)) == 3
    assert resolve_threads("auto") >= 1


def test_build_threads_refused():
    with pytest.raises(InputError, match=r"^threads: got 2.9, expected a positive integer"):
        lienewton.build("two_link", threads=2.9)


# -- item 16: 0-d arrays are scalars ----------------------------------------------------------


def test_create_takes_zero_d_arrays():
    spec = mujoco.MjSpec.from_string(
        TWO_JOINTS.format("<actuator><motor joint='a'/><motor joint='b'/></actuator>"))
    p = Problem.create(spec, start={"a": np.array(0.0), "b": 0.0}, end={"a": 1.0, "b": 1.0},
                       t_f=np.array(1.0), control_points=np.array(6))  # fmt: skip
    assert p.t_f == 1.0 and isinstance(p.t_f, float)
    assert p.control_points == 6 and isinstance(p.control_points, int)


# -- item 20: an MJCF XML string as model ------------------------------------------------------


@pytest.mark.parametrize("text", [TWO_JOINTS.format(""), "\n  <!-- a comment -->\n<mujoco/>"])
def test_create_refuses_xml_string(text):
    with pytest.raises(ProblemError) as e:
        Problem.create(text, **POSES)
    assert _one_line(e) == (
        "Problem.create: argument 'model': got an XML string, expected a file path, "
        "'package:DIST/PATH', a mujoco.MjSpec (mujoco.MjSpec.from_string(xml)) or a "
        "mujoco.MjModel")
