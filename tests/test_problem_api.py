"""Problems from Python (``Problem.create``): the same Problem as the TOML loader's, the same
checks worded with the argument, and in-memory models (``mujoco.MjSpec``, ``MjModel``)
solved and validated exactly as their file.

The oracles: ``load_problem`` / ``parse_problem`` of the same values (one validation path,
so equal Problems and, built, the same J and ∇J to the last bit); a two-link arm written
with MuJoCo's own MjSpec API against ``models/two_link.xml`` (MuJoCo compiles both to the
same model); MuJoCo's replay verdict.
"""

from __future__ import annotations

import os
import pickle

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import lienewton
from lienewton.models.bundled import bundled_path
from lienewton.models.errors import ProblemError
from lienewton.models.problem import Problem, load_problem, parse_problem, resolve_problem

TWO_LINK = str(bundled_path("two_link"))
START, END = {"shoulder": -90.0, "elbow": 0.0}, {"shoulder": 0.0, "elbow": 90.0}
MOVE = {"start": START, "end": END, "t_f": 1.0, "control_points": 9}

# TOML key -> constructor argument, as docs/problem_format.md's table has them (the keys
# whose names differ; a key inside a table keeps its tail)
TOML_TO_ARG = {
    ("spline", "control_points"): "control_points", ("spline", "spans"): "spans",
    ("spline", "degree"): "degree", ("spline", "continuity"): "continuity",
    ("spline", "fix_acceleration"): "fix_acceleration",
    ("quadrature", "points_per_span"): "points_per_span",
    ("collocation", "points_per_span"): "collocation_points",
    ("cost", "weights"): "weights", ("cost", "torque_limits"): "torque_limits",
    ("cost", "limit_weight"): "limit_weight", ("cost", "range_weight"): "range_weight",
}  # fmt: skip


def arguments(data: dict) -> dict:
    """The constructor's keyword arguments for a parsed problem file (model aside)."""
    out = {}
    for key, value in data.items():
        if key in ("spline", "quadrature", "collocation", "cost"):
            out.update({TOML_TO_ARG[(key, k)]: v for k, v in value.items()})
        elif key == "target":
            out["targets"] = value
        elif key != "mjcf":
            out[key] = value
    return out


def two_link_spec() -> mujoco.MjSpec:
    """models/two_link.xml written with MuJoCo's MjSpec API (not our XML): two 1 m, 1 kg
    links in the x-z plane, hinges about -y, gear-1 motors, gravity 9.81 m/s² along -z."""
    spec = mujoco.MjSpec()
    spec.modelname = "two_link"
    spec.option.gravity = [0.0, 0.0, -9.81]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    parent = spec.worldbody
    for i, joint in enumerate(("shoulder", "elbow")):
        body = parent.add_body(name=f"link{i + 1}", pos=[float(i), 0.0, 0.0])
        body.add_joint(name=joint, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, -1.0, 0.0])
        body.mass, body.ipos = 1.0, [0.5, 0.0, 0.0]
        body.inertia = [1e-6, 1 / 12, 1 / 12]  # a thin rod about its centre, along x
        body.explicitinertial = True
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, 1, 0, 0],
                      size=[0.03, 0, 0], mass=0.0, contype=0, conaffinity=0)  # fmt: skip
        spec.add_actuator(name=joint, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          gear=[1.0, 0, 0, 0, 0, 0])  # fmt: skip
        parent = body
    return spec


def same_at_x0(a, b) -> None:
    """J and ∇J of two built problems at the first one's x0, to the last bit."""
    x0 = a.objective.x0
    assert np.array_equal(x0, b.objective.x0)
    (fa, ga), (fb, gb) = a.objective.grad(x0), b.objective.grad(x0)
    assert fa == fb and np.array_equal(ga, gb)


@pytest.mark.parametrize("name", ["two_link", "closed_chain"])
def test_create_equals_load_problem_and_builds_the_same_objective(name):
    """The bundled file's values as arguments give its Problem (``source`` aside), and the
    built objectives agree bit for bit at x0."""
    import tomllib

    path = resolve_problem(name)
    data = tomllib.loads(path.read_text())
    mjcf = str(path.parent / data["mjcf"])
    made = Problem.create(mjcf, **arguments(data))
    loaded = load_problem(name)
    assert made == loaded.replace(source=None) and made.source is None
    same_at_x0(lienewton.build(made), lienewton.build(loaded))


def test_create_takes_a_path_like_and_relative_paths_from_the_current_folder(monkeypatch):
    from pathlib import Path

    monkeypatch.chdir(bundled_path("two_link").parent)
    a = Problem.create(Path("two_link.xml"), **MOVE)
    b = Problem.create("two_link.xml", **MOVE)
    assert a == b and a.mjcf == TWO_LINK and a.name == "two_link"


# valid values of the optional arguments, drawn (the model's joints and actuators)
JOINT_VALUE = st.floats(-170.0, 170.0, allow_nan=False)
OPTIONAL = {
    "degree": st.integers(3, 5),
    "fix_acceleration": st.booleans(),
    "points_per_span": st.integers(2, 12),
    "weights": st.dictionaries(st.sampled_from(["shoulder", "elbow"]), st.floats(0.1, 10.0)),
    "torque_limits": st.dictionaries(st.sampled_from(["shoulder", "elbow"]),
                                     st.floats(1.0, 100.0)),  # fmt: skip
    "limit_weight": st.floats(1.0, 1e4),
    "bounds": st.dictionaries(st.sampled_from(["shoulder", "elbow"]),
                              st.tuples(st.floats(-400.0, -180.0), st.floats(180.0, 400.0))),
    "external_torques": st.dictionaries(st.sampled_from(["shoulder", "elbow"]),
                                        st.floats(-5.0, 5.0)),  # fmt: skip
    "terminal": st.fixed_dictionaries({"position_weight": st.floats(1.0, 1e4)},
                                      optional={"velocity_weight": st.floats(0.0, 1e2)}),
    "limits": st.fixed_dictionaries({}, optional={
        "actuators": st.sampled_from(["hard", "soft", "off"]),
        "margin": st.floats(0.0, 0.5),
        "force": st.dictionaries(st.sampled_from(["shoulder", "elbow"]), st.floats(5.0, 50.0)),
        "velocity": st.dictionaries(st.sampled_from(["shoulder", "elbow"]),
                                    st.tuples(st.floats(-720.0, -1.0), st.floats(1.0, 720.0))),
    }),
    "ignore": st.just(["frictionloss"]),
    "name": st.text("abcxyz_", min_size=1, max_size=8),
}  # fmt: skip


def as_toml(args: dict) -> dict:
    """The problem file (as ``tomllib`` would parse it) stating the same arguments."""
    back = {arg: key for key, arg in TOML_TO_ARG.items()}
    data: dict = {"mjcf": TWO_LINK}
    for arg, value in args.items():
        if isinstance(value, dict):  # tuples are TOML arrays (lists)
            value = {k: (list(v) if isinstance(v, tuple) else
                         {a: list(b) if isinstance(b, tuple) else b for a, b in v.items()}
                         if isinstance(v, dict) else v) for k, v in value.items()}
        if arg in back:
            table, key = back[arg]
            data.setdefault(table, {})[key] = value
        elif arg == "targets":
            data["target"] = value
        else:
            data[arg] = value
    return data


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.fixed_dictionaries({"start": st.fixed_dictionaries({"shoulder": JOINT_VALUE,
                                                              "elbow": JOINT_VALUE}),
                              "control_points": st.integers(6, 20),
                              "t_f": st.floats(0.1, 5.0)}, optional=OPTIONAL))  # fmt: skip
def test_create_equals_the_file_for_drawn_arguments(args):
    """Any valid set of arguments: the constructor's Problem is the loader's of the file
    stating the same values (tuples in Python, arrays in TOML; numpy scalars accepted)."""
    args = {"end": END, **args}
    made = Problem.create(TWO_LINK, **args)
    parsed = parse_problem(as_toml(args), "drawn.toml")
    if "name" not in args:  # the defaults: the model's stem, the file's stem
        assert made.name == "two_link" and parsed.name == "drawn"
        parsed = parsed.replace(name="two_link")
    assert made == parsed.replace(source=None)
    numpy_args = {**args, "control_points": np.int64(args["control_points"]),
                  "t_f": np.float64(args["t_f"])}  # fmt: skip
    assert Problem.create(TWO_LINK, **numpy_args) == made


# (argument, bad value, TOML key, what the message says after the key)
BAD = [
    ("degree", 1.5, "spline.degree", "got 1.5, expected a positive integer"),
    ("control_points", 0, "spline.control_points", "got 0, expected a positive integer"),
    ("t_f", -1.0, "t_f", "got -1.0, expected a positive number"),
    ("start", {"shoulder": "x", "elbow": 0.0}, "start.shoulder",
     "got 'x', expected a finite number"),
    ("weights", {"elbow": float("nan")}, "cost.weights.elbow",
     "got nan, expected a finite number"),
    ("bounds", {"elbow": [1.0, -1.0]}, "bounds.elbow", "got [1.0, -1.0], expected lower < upper"),
    ("points_per_span", True, "quadrature.points_per_span",
     "got True, expected a positive integer"),
    ("limits", {"margin": 1.5}, "limits.margin", "got 1.5, expected a fraction in [0, 1)"),
    ("limits", {"actuators": "hardest"}, "limits.actuators",
     "got 'hardest', expected one of ['hard', 'soft', 'off']"),
    ("terminal", {"position_weight": -1.0}, "terminal.position_weight",
     "got -1.0, expected a positive number"),
    ("targets", [{"site": "tip", "time": 9.0, "position": [0, 0, 1]}], "target[0].time",
     "got 9.0, expected a time in [0, t_f = 1] s"),
    ("independent", ["elbow", "elbow"], "independent", "joint names repeat: ['elbow', 'elbow']"),
]  # fmt: skip


@settings(max_examples=len(BAD) * 2, deadline=None)
@given(st.sampled_from(BAD), st.booleans())
def test_a_bad_argument_gets_the_files_message_naming_the_argument(bad, in_memory):
    """Each bad value: the file's message ("<file>: key '<key>': ...") and the constructor's
    ("Problem.create: argument '<argument><tail>': ...") say the same after the name."""
    arg, value, key, says = bad
    tail = key.split(".", 2)[2] if key.startswith("cost.") else ""
    named = {"spline.": arg, "quadrature.": arg, "target[": "targets" + key[len("target"):],
             "cost.": arg + ("." + tail if tail else "")}  # fmt: skip
    shown = next((v for p, v in named.items() if key.startswith(p)), key)
    with pytest.raises(ProblemError) as python:
        Problem.create(two_link_spec() if in_memory else TWO_LINK, **{**MOVE, arg: value})
    with pytest.raises(ProblemError) as toml:
        parse_problem(as_toml({**MOVE, arg: value}), "bad.toml")
    assert str(toml.value) == f"bad.toml: key {key!r}: {says}"
    assert str(python.value) == f"Problem.create: argument {shown!r}: {says}"
    assert "\n" not in str(python.value)


def test_structural_errors_name_the_argument():
    """What only the constructor can get wrong, each one line naming the argument."""
    cases = [
        ({"model": 3}, "argument 'model': got 3, expected a file path, 'package:DIST/PATH', a "
                       "mujoco.MjSpec or a mujoco.MjModel"),
        ({"control_points": None}, "argument 'control_points': missing (or 'spans')"),
        ({"spans": 4}, "argument 'control_points': given with 'spans'"),
        ({"limits": {"forse": {}}}, "argument 'limits': unknown key 'forse'; expected one of"),
        ({"terminal": {"velocity_weight": 1.0}}, "argument 'terminal': missing key "
                                                 "'position_weight'"),
        ({"targets": [{"site": "a", "body": "b", "position": [0, 0, 0]}]},
         "argument 'targets[0]': names ['site', 'body']; expected exactly one"),
        ({"model": "package:no-such-dist-xyz/arm.xml"},
         "argument 'model': the pip distribution 'no-such-dist-xyz' is not installed"),
        ({"model": two_link_spec(), "hold": {"elbow": 0.0}},
         "argument 'hold': an in-memory model cannot hold joints"),
    ]  # fmt: skip
    for change, says in cases:
        kw = {"model": TWO_LINK, **MOVE, **change}
        with pytest.raises(ProblemError) as e:
            Problem.create(kw.pop("model"), **kw)
        assert str(e.value).startswith("Problem.create: ") and says in str(e.value), e.value
    broken = two_link_spec()
    broken.body("link2").mass = 0.0  # a moving body without mass: MuJoCo refuses it
    broken.body("link2").inertia = [0.0, 0.0, 0.0]
    with pytest.raises(ProblemError, match=r"^Problem.create: argument 'model': MuJoCo cannot "
                                           r"compile the MjSpec: .*mass"):  # fmt: skip
        Problem.create(broken, **MOVE)


def test_an_mjspec_two_link_solves_and_validates_as_its_file(tmp_path, monkeypatch):
    """The two-link written with MuJoCo's MjSpec API: the problem keeps MuJoCo's binary
    model (no file written), builds the file's objective bit for bit, and its newton solve
    and MuJoCo replay give the file's J (1e-12 relative) and a PASS."""
    monkeypatch.chdir(tmp_path)
    spec = two_link_spec()
    made = Problem.create(spec, **MOVE)
    assert made.mjcf == "<MjSpec 'two_link'>" and made.name == "two_link"
    assert made.model_file is None and made.mjb is not None
    spec.body("link1").mass = 5.0  # the problem holds a compiled copy: later edits stay out
    assert Problem.create(spec, **MOVE) != made
    assert pickle.loads(pickle.dumps(made)) == made  # plain data, for sweep workers
    file_built = lienewton.build(load_problem("two_link"))
    built = lienewton.build(made)
    assert built.model.source is None and built.model.xml is None
    same_at_x0(built, file_built)
    ours = lienewton.minimize(built, method="newton", tol=1e-6)
    theirs = lienewton.minimize(file_built, method="newton", tol=1e-6)
    assert ours.success and ours.fun == pytest.approx(theirs.fun, rel=1e-12, abs=0)
    check = lienewton.validate(built, ours, timestep=4e-3)
    same = lienewton.validate(file_built, theirs, timestep=4e-3)
    assert check.verdict == same.verdict == "pass"
    assert check.criteria == same.criteria
    assert os.listdir(tmp_path) == []  # nothing written, not even a temporary XML


def test_an_mjmodel_is_taken_exactly():
    """A compiled MjModel (here MuJoCo's own compile of the file) gives the file's
    objective bit for bit; changed control points rebuild (a sweep's replace)."""
    m = mujoco.MjModel.from_xml_path(TWO_LINK)
    made = Problem.create(m, **MOVE)
    assert made.mjcf == "<MjModel 'two_link'>"
    same_at_x0(lienewton.build(made), lienewton.build(load_problem("two_link")))
    finer = lienewton.build(made.replace(control_points=12))
    same_at_x0(finer, lienewton.build(load_problem("two_link").replace(control_points=12)))


def test_in_memory_models_name_themselves_in_build_errors_and_records():
    """The builder's messages and a solve record say what the model is, never a path that
    does not exist."""
    from lienewton.harness.output import source_files

    made = Problem.create(two_link_spec(), **{**MOVE, "keyframe": "home"})
    says = (r"^Problem.create \(two_link\): argument 'keyframe': no keyframe 'home' in "
            r"<MjSpec 'two_link'>; keyframes")  # fmt: skip
    with pytest.raises(ProblemError, match=says + r" are \[\]$"):
        lienewton.build(made)
    files = source_files(made)
    assert files["mjcf"] == "<MjSpec 'two_link'>" and files["mjcf_sha256"] is None
    assert files["problem_file"] is None
    held = r"^Problem.create \(two_link\): argument 'hold': .*needs a model file"
    with pytest.raises(ProblemError, match=held):
        lienewton.build(Problem.create(two_link_spec(), **MOVE).replace(hold={"elbow": 0.0}))


BUILD_BAD = [  # (argument changes, the file's key, the constructor's argument)
    ({"start": {"shoulder": 0.0}}, "missing key 'start.elbow'",
     "argument 'start': missing key 'elbow'"),
    ({"weights": {"wrist": 1.0}}, "key 'cost.weights.wrist'", "argument 'weights.wrist'"),
    ({"end": {**END, "wrist": 3.0}}, "key 'end.wrist'", "argument 'end.wrist'"),
    ({"bounds": {"wrist": [0.0, 1.0]}}, "key 'bounds.wrist'", "argument 'bounds.wrist'"),
    ({"torque_limits": {"wrist": 3.0}}, "key 'cost.torque_limits.wrist'",
     "argument 'torque_limits.wrist'"),
    ({"limits": {"velocity": {"wrist": 10.0}}}, "key 'limits.velocity.wrist'",
     "argument 'limits.velocity.wrist'"),
    ({"control_points": 4}, "key 'spline.control_points'", "argument 'control_points'"),
    ({"control_points": 6, "fix_acceleration": True}, "key 'spline.control_points'",
     "argument 'control_points'"),
]  # fmt: skip


@pytest.mark.parametrize(("change", "key", "argument"), BUILD_BAD)
def test_build_errors_of_a_created_problem_name_the_argument(change, key, argument):
    """What only the model can refute (a joint or actuator it lacks, a missing pose) is found
    by build: for a problem file its message names the key, for Problem.create the argument,
    and the rest of the line is the same."""
    with pytest.raises(ProblemError) as from_file:
        lienewton.build(parse_problem(as_toml({**MOVE, **change}), "bad.toml"))
    with pytest.raises(ProblemError) as created:
        lienewton.build(Problem.create(TWO_LINK, **{**MOVE, **change}))
    file_head, made_head = f"bad.toml: {key}", f"Problem.create (two_link): {argument}"
    file_msg, made_msg = str(from_file.value), str(created.value)
    assert file_msg.startswith(file_head), file_msg
    assert made_msg.startswith(made_head), made_msg
    assert file_msg[len(file_head):] == made_msg[len(made_head):]
    assert "\n" not in made_msg


def test_the_guides_example_runs(monkeypatch):
    """docs/guide.md's "Problems from Python" example, run from the repository root (its
    model path is relative to the current folder): solved and PASS in MuJoCo."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    text = (root / "docs" / "guide.md").read_text(encoding="utf-8")
    section = text.split("## Problems from Python", 1)[1].split("\n## ", 1)[0]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(root)
    namespace: dict = {}
    exec(compile(code, "docs/guide.md", "exec"), namespace)  # noqa: S102
    assert namespace["result"].success
    assert lienewton.validate(namespace["built"], namespace["result"]).verdict == "pass"


@pytest.mark.parametrize(("change", "says"), [
    ({"control_points": 4}, "got 4, expected at least 5 control points (2 fixed at the start, "
                            "2 at the end, and one free)"),
    ({"control_points": 6, "fix_acceleration": True},
     "got 6, expected at least 7 control points (3 fixed at the start, 3 at the end, and one "
     "free)"),
    ({"control_points": 3, "terminal": {"position_weight": 1.0}},
     "got 3, expected at least 4 control points (more than the degree 3)"),
])  # fmt: skip
def test_too_few_control_points_name_the_key_and_the_count_needed(change, says):
    """Too few control points for the fixed ends (eq. 5) or the degree: the file's key and
    the fewest that work, before the spline or the objective refuse the count."""
    with pytest.raises(ProblemError) as e:
        lienewton.build(parse_problem(as_toml({**MOVE, **change}), "few.toml"))
    assert str(e.value) == f"few.toml: key 'spline.control_points': {says}"
