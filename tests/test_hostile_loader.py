"""Loader and build faults an audit found (accepted silently or crashed), each now refused in
one line naming the file and the key, or said in a note, never silently lost.

1. Hard limits on redundant actuators act on the fixed weighted minimum-norm split: a run
   that ends ``infeasible`` gets a note saying another split might be feasible (checked
   with MuJoCo's inverse dynamics: such a split exists for the infeasible plan).
2. ``[end]`` may leave out only joints a ``[[target]]``'s frame moves with (or passive
   ones); a target on a frame no joint moves is refused.  The dm-control swing-ups (the
   passive free-end rule) build as before.
3. Keys that name a joint ``[hold]`` keeps still (velocity limits, external torques, the
   weight of the actuator that drives only it) are refused; with the refusal bypassed
   they are shown to change nothing.
4. ``[limits] joints = "soft"`` says which URDF velocity limits (and coupled followers'
   ranges) it leaves out.
5. TOML integers beyond floating point's range get the usual one-line error, by digits.
6. Messages: a NaN fluid density, a site target on a model without sites.

Every file is written under ``tmp_path``.
"""

from __future__ import annotations

import math
import shutil
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from refusals import refused as _refused

from lienewton import solvers
from lienewton.dynamics import build as build_module
from lienewton.dynamics.build import build
from lienewton.models import bundled_path, load_mjcf
from lienewton.models import toml_check as check
from lienewton.models.errors import ModelError, ProblemError
from lienewton.models.problem import load_problem, robot_problems
from lienewton.solvers.result import Status

MODELS = bundled_path("two_link").parent
REPO = MODELS.parent


def _two_link(tmp_path: Path, body: str, xml: str | None = None, name: str = "p.toml") -> Path:
    """A problem file ``body`` beside a copy of the bundled two-link (or ``xml``)."""
    model = tmp_path / "two_link.xml"
    if xml is None:
        shutil.copy(MODELS / "two_link.xml", model)
    else:
        model.write_text(xml)
    path = tmp_path / name
    path.write_text('mjcf = "two_link.xml"\nt_f = 1.0\n[spline]\ncontrol_points = 9\n' + body)
    return path


def _with_mid_site() -> str:
    """The two-link with a site ``mid`` at the end of link1 (the elbow's axis)."""
    text = (MODELS / "two_link.xml").read_text()
    anchor = '<body name="link2" pos="1 0 0">'
    assert text.count(anchor) == 1
    return text.replace(anchor, '<site name="mid" pos="1 0 0"/>' + anchor)


# 1. limits on the weighted minimum-norm split of redundant actuators

TWOACT = """<mujoco model="twoact">
  <option gravity="0 0 -9.81"><flag contact="disable"/></option>
  <worldbody>
    <body name="l1"><joint name="a" type="hinge" axis="0 1 0"/>
      <inertial pos="0.5 0 0" mass="1" diaginertia="0.01 0.08 0.08"/></body>
  </worldbody>
  <actuator><motor name="m1" joint="a" gear="1" ctrlrange="-1 1" ctrllimited="true"/>
    <motor name="m2" joint="a" gear="2"/></actuator>
</mujoco>"""

SPLIT_NOTE = (
    "the hard limits on ['m1'] act on the weighted minimum-norm split of the torque of joint "
    "'a' among its redundant actuators ['m1', 'm2'] (the paper's split, fixed by [cost] "
    "weights, not one the solver chooses): another split of the same torques might meet "
    "them, so infeasible here does not mean no plan exists; [cost] weights choose the split "
    "(a larger weight on 'm1' moves force off it onto the others)"
)


def _twoact(tmp_path: Path, extra: str = "") -> Path:
    (tmp_path / "twoact.xml").write_text(TWOACT)
    path = tmp_path / "ta.toml"
    path.write_text('mjcf = "twoact.xml"\nt_f = 1.0\n[start]\na = -90.0\n[end]\na = 0.0\n'
                    "[spline]\ncontrol_points = 7\n" + extra)  # fmt: skip
    return path


def _solve(built):
    return solvers.minimize(built.objective, method="newton", tol=1e-6, criterion="relative")


def test_limits_on_a_redundant_split_say_so_after_an_infeasible_end(tmp_path):
    built = build(load_problem(_twoact(tmp_path)))
    assert built.infeasible_notes == (SPLIT_NOTE,) and built.notes == ()
    result = _solve(built)
    assert result.status is Status.INFEASIBLE, result.message
    assert built.notes_after(result) == (SPLIT_NOTE,)
    # The note's claim, checked with MuJoCo: the plan's joint torque (mj_inverse) has a
    # split that meets m1's ctrlrange (m1 = clip(τ, ±1), m2 = the rest / gear 2) while the
    # plan's own split, m1 = τ/5 (Ŵ = I, gears 1 and 2), leaves it.
    m = mujoco.MjModel.from_xml_string(TWOACT)
    d = mujoco.MjData(m)
    obj = built.objective
    t = np.linspace(0.0, 1.0, 201)
    q, qd, qdd = obj.trajectory(result.x, t)
    tau = np.empty(t.size)
    for i in range(t.size):
        d.qpos[:], d.qvel[:], d.qacc[:] = q[i], qd[i], qdd[i]
        mujoco.mj_inverse(m, d)
        tau[i] = d.qfrc_inverse[0]
    u = obj.torques(result.x, t)
    np.testing.assert_allclose(u[:, 0], tau / 5, rtol=1e-9, atol=1e-9)
    assert np.abs(u[:, 0]).max() > 1.0 + 1e-3
    u1 = np.clip(tau, -1.0, 1.0)
    np.testing.assert_allclose(u1 * 1.0 + (tau - u1) / 2 * 2.0, tau, rtol=0, atol=1e-12)
    # ... and the weights choose the split: m1 weighted 100 converges
    weighted = build(load_problem(_twoact(tmp_path, "[cost]\nweights = {m1 = 100.0}\n")))
    ok = _solve(weighted)
    assert ok.status is Status.CONVERGED, ok.message
    assert weighted.notes_after(ok) == ()


def test_a_joint_torque_limit_does_not_depend_on_the_split(tmp_path):
    """(Aᵀu)_a = u1 + 2 u2 = τ_a whatever the split: no note; nor on a plain tree."""
    path = _twoact(tmp_path, '[limits]\nactuators = "off"\n[limits.force]\na = 50.0\n')
    assert build(load_problem(path)).infeasible_notes == ()
    path = _two_link(tmp_path, "[start]\nshoulder = -90.0\nelbow = 0.0\n[end]\nshoulder = 0.0\n"
                               "elbow = 90.0\n[limits.force]\nelbow = 9.7\n")  # fmt: skip
    assert build(load_problem(path)).infeasible_notes == ()


def test_a_redundant_closed_chain_gets_the_note_and_an_exact_one_does_not():
    """The rower: 7 motors for 5 DOF (the loop's split); the closed chain: 3 for 3."""
    rower = load_problem("rower")
    assert build(rower).infeasible_notes == ()  # no hard limit: nothing acts on the split
    hip = build(rower.replace(force_limits={"hip": (-50.0, 50.0)}))
    assert hip.infeasible_notes == (
        "the hard limits on ['hip'] act on the weighted minimum-norm split of the closed "
        "chain's joint torques among its 7 actuators ['hip', 'knee', 'ankle', 'lumbar', "
        "'shoulder', 'elbow', 'wrist'] for 5 degrees of freedom (the paper's split, fixed by "
        "[cost] weights, not one the solver chooses): another split of the same torques might "
        "meet them, so infeasible here does not mean no plan exists; [cost] weights choose "
        "the split (a larger weight on 'hip' moves force off it onto the others)",
    )
    chain = load_problem("closed_chain").replace(force_limits={"joint1": (-50.0, 50.0)})
    assert build(chain).infeasible_notes == ()


# 2. free ends only for joints a target's frame moves with


def test_a_joint_no_target_moves_may_not_leave_end(tmp_path):
    """The site mid sits on link1: the elbow does not move it, so nothing decides its end."""
    path = _two_link(tmp_path, "[start]\nshoulder = -90.0\nelbow = 0.0\n[end]\nshoulder = 0.0\n"
                     '[[target]]\nsite = "mid"\ntime = 0.5\nposition = [0.7071, 0.0, -0.7071]\n',
                     _with_mid_site())  # fmt: skip
    text = _refused(ProblemError, lambda: build(load_problem(path)))
    assert text == (
        f"{path}: missing key 'end.elbow': no [[target]]'s frame moves with joint 'elbow' (not "
        "on the chain from the world to target[0] (site 'mid')), so nothing would decide its "
        "end; expected its end pose (a joint may be left out of [end] only when a target's "
        "frame moves with it)"
    )
    # the shoulder moves mid: it may leave its end to the target
    path.write_text(path.read_text().replace("[end]\nshoulder = 0.0", "[end]\nelbow = 90.0"))
    obj = build(load_problem(path)).objective
    assert obj.free_end.tolist() == [0]


def test_a_target_on_the_world_is_refused(tmp_path):
    path = _two_link(tmp_path, "[start]\nshoulder = -90.0\nelbow = 0.0\n[end]\n[[target]]\n"
                               'body = "world"\nposition = [0.0, 0.0, 0.0]\n')  # fmt: skip
    text = _refused(ProblemError, lambda: build(load_problem(path)))
    assert text == (
        f"{path}: key 'target[0].body': body 'world' is fixed to the world (the world body, or "
        "welded to it: no joint between them), so no plan moves it; expected a site or body "
        "that a joint moves"
    )


def test_a_target_on_a_body_welded_to_the_world_is_refused(tmp_path):
    xml = (MODELS / "two_link.xml").read_text()
    anchor = '<body name="link1">'
    assert xml.count(anchor) == 1
    xml = xml.replace(anchor, '<body name="base" pos="0 0 0.1"><site name="plate"/></body>'
                      + anchor)  # fmt: skip
    for kind, name in (("body", "base"), ("site", "plate")):
        path = _two_link(tmp_path, "[start]\nshoulder = -90.0\nelbow = 0.0\n[end]\n"
                         f'shoulder = 0.0\n[[target]]\n{kind} = "{name}"\n'
                         "position = [0.0, 0.0, 0.1]\n", xml)  # fmt: skip
        problem = load_problem(path)
        _refused(ProblemError, lambda: build(problem), str(path),  # noqa: B023 (called here)
                 f"key 'target[0].{kind}': {kind} '{name}' is fixed to the world")  # fmt: skip


def test_a_target_on_held_joints_only_is_refused(tmp_path):
    path = _two_link(tmp_path, "[start]\nelbow = 0.0\n[end]\n[hold]\nshoulder = 10.0\n[[target]]\n"
                               'body = "link1"\nposition = [1.0, 0.0, 0.0]\n')  # fmt: skip
    text = _refused(ProblemError, lambda: build(load_problem(path)))
    assert text == (
        f"{path}: key 'target[0].body': body 'link1' moves only with the joints ['shoulder'], "
        "which [hold] keeps still, so no plan moves it; expected a site or body that a moving "
        "joint carries"
    )


def _swingup(name: str):
    path = next((p for p in robot_problems() if p.stem == name), None)
    try:
        return load_problem(path)
    except ProblemError:
        pytest.skip("dm-control is not installed (pip install -e '.[robots]')")


@pytest.mark.parametrize(("name", "passive", "joints"), [
    ("cartpole", "hinge_1", ("slider", "hinge_1")),
    ("acrobot", "shoulder", ("shoulder", "elbow")),
])  # fmt: skip
def test_passive_joints_still_leave_their_end_free(name, passive, joints):
    """issue 24's rule, untouched: as shipped, no free end; a passive joint left out of
    [end] gets one (one more parameter); an actuated one left out is refused."""
    p = _swingup(name)
    obj = build(p).objective
    d, m = len(joints), obj.spline.n_ctrl
    assert obj.joint_names == joints and obj.free_end.size == 0 and obj.n == d * (m - 4)
    k = joints.index(passive)
    end = {j: v for j, v in p.end.items() if j != passive}
    free = build(p.replace(end=end)).objective
    assert free.free_end.tolist() == [k] and free.n == d * (m - 4) + 1
    other = next(j for j in joints if j != passive)
    with pytest.raises(ProblemError, match=rf"missing key 'end.{other}' \(every actuated joint"):
        build(p.replace(end={passive: 0.0}))


# 3. keys that name a held joint


HELD = "[start]\nshoulder = -90.0\n[end]\nshoulder = 0.0\n[hold]\nelbow = 10.0\n"


@pytest.mark.parametrize(("extra", "expected"), [
    ("[external_torques]\nelbow = 3.0\n",
     "key 'external_torques.elbow': joint 'elbow' is held by [hold] at 10°: a constant torque "
     "on it is carried by the hold's reaction, which the cost does not weigh (J is the same "
     "with it or without); expected a joint that moves, one of ['shoulder']"),
    ("[limits.velocity]\nelbow = [10.0, 20.0]\n",
     "key 'limits.velocity.elbow': joint 'elbow' is held by [hold] at 10°: it does not move, "
     "so a velocity limit cannot apply; expected a joint that moves, one of ['shoulder']"),
    ("[cost]\nweights = {elbow = 5.0}\n",
     "key 'cost.weights.elbow': actuator 'elbow' drives only joint 'elbow', held by [hold] at "
     "10°, so its force is 0 in every plan (the hold carries the joint's torque) and a weight "
     "cannot apply; expected an actuator that moves a joint, one of ['shoulder']"),
    ("[limits.force]\nelbow = 2.0\n",
     "key 'limits.force.elbow': actuator 'elbow' drives only joint 'elbow', held by [hold] at "
     "10°, so its force is 0 in every plan (the hold carries the joint's torque) and a force "
     "limit cannot apply; expected an actuator that moves a joint, one of ['shoulder']"),
])  # fmt: skip
def test_keys_naming_a_held_joint_are_refused(tmp_path, monkeypatch, extra, expected):
    path = _two_link(tmp_path, HELD + extra)
    text = _refused(ProblemError, lambda: build(load_problem(path)))
    assert text == f"{path}: {expected}"
    # what the refusal prevents: with it bypassed the key is accepted and changes nothing
    base = build(load_problem(_two_link(tmp_path, HELD, name="base.toml"))).objective
    monkeypatch.setattr(build_module, "_check_still", lambda *args: None)
    lax = build(load_problem(path)).objective
    x = base.x0 + 0.3 * np.random.default_rng(3).standard_normal(base.n)
    np.testing.assert_allclose(lax.fun(x), base.fun(x), rtol=1e-13, atol=0)
    if "limits.force" in extra:  # the row is on u_elbow, which is 0 at every node
        assert np.abs(lax.constraints.values(x)).max() == 0
    else:
        assert lax.constraints is None


def test_an_external_torque_on_a_moving_joint_still_counts(tmp_path):
    """The control for the check above: the same torque on the shoulder changes J."""
    base = build(load_problem(_two_link(tmp_path, HELD))).objective
    pushed = build(load_problem(_two_link(tmp_path, HELD + "[external_torques]\n"
                                          "shoulder = 3.0\n"))).objective  # fmt: skip
    assert pushed.fun(pushed.x0) != base.fun(base.x0)


# 4. [limits] joints = "soft" and a URDF's velocity limits

VEL_URDF = """<robot name="vel">
  <link name="base"/>
  <link name="a"><inertial><mass value="1"/><origin xyz="0.5 0 0"/>
    <inertia ixx="0.01" iyy="0.08" izz="0.08" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="10" velocity="0.5"/></joint>
</robot>"""


def _vel(tmp_path: Path, mode: str, extra: str = "") -> Path:
    (tmp_path / "vel.urdf").write_text(VEL_URDF)
    path = tmp_path / f"v_{mode}.toml"
    path.write_text('mjcf = "vel.urdf"\nt_f = 1.0\n[start]\nj1 = -30.0\n[end]\nj1 = 30.0\n'
                    "[spline]\ncontrol_points = 7\n"
                    f'[limits]\njoints = "{mode}"\n' + extra)  # fmt: skip
    return path


EFFORT_NOTE = ("the URDF's <limit effort> is not applied: 'j1' effort 10 (MuJoCo applies a "
               "URDF's effort to actuators only, and a URDF has none; [limits.force] or [cost] "
               "torque_limits sets a joint's torque limit)")  # fmt: skip


def _limit_notes(built) -> tuple[str, ...]:
    """The notes besides the URDF effort's (tests/test_hostile_round4_loader.py), which
    every build of VEL_URDF carries."""
    assert built.notes[-1] == EFFORT_NOTE
    return built.notes[:-1]


def test_soft_joint_limits_say_which_velocity_limits_they_leave_out(tmp_path):
    soft = build(load_problem(_vel(tmp_path, "soft")))
    assert _limit_notes(soft) == (
        "[limits] joints = \"soft\" leaves out the model's velocity limits of 'j1' ±0.5 rad/s "
        '(there is no velocity penalty; "hard" makes them rows, [limits.velocity] sets one)',
    )
    assert soft.objective.constraints is None  # the semantics kept: no velocity row
    off = build(load_problem(_vel(tmp_path, "off")))
    hard = build(load_problem(_vel(tmp_path, "hard")))
    assert _limit_notes(off) == _limit_notes(hard) == ()
    labels = [lab for rows, _ in hard.objective.constraints.node_rows for lab in rows.labels]
    assert labels == ["joint 'j1' velocity in [-0.5, 0.5] rad/s"]
    # a [limits.velocity] entry replaces the URDF's: nothing left out, no note
    given = build(load_problem(_vel(tmp_path, "soft", "[limits.velocity]\nj1 = 60.0\n")))
    assert _limit_notes(given) == ()


COUPLED = """<mujoco model="cpl">
  <compiler angle="degree"/>
  <option gravity="0 0 -9.81"><flag contact="disable"/></option>
  <worldbody>
    <body name="l1"><joint name="a" type="hinge" axis="0 1 0"/>
      <inertial pos="0.5 0 0" mass="1" diaginertia="0.01 0.08 0.08"/>
      <body name="l2" pos="1 0 0"><joint name="b" type="hinge" axis="0 1 0" range="-20 20"/>
        <inertial pos="0.5 0 0" mass="1" diaginertia="0.01 0.08 0.08"/></body>
    </body>
  </worldbody>
  <equality><joint joint1="b" joint2="a" polycoef="0 0.5 0 0 0"/></equality>
  <actuator><motor name="m" joint="a" gear="1"/></actuator>
</mujoco>"""


def test_soft_joint_limits_say_which_follower_ranges_they_leave_out(tmp_path):
    (tmp_path / "cpl.xml").write_text(COUPLED)
    path = tmp_path / "cpl.toml"
    path.write_text('mjcf = "cpl.xml"\nt_f = 1.0\n[start]\na = -10.0\n[end]\na = 10.0\n'
                    '[spline]\ncontrol_points = 7\n[limits]\njoints = "soft"\n')  # fmt: skip
    soft = build(load_problem(path))
    assert soft.joint_names == ("a",) and soft.objective.constraints is None
    assert soft.notes == ('[limits] joints = "soft" leaves out the MJCF ranges of the coupled '
                          "joints ['b'] (a tree has no range penalty; \"hard\" makes them "
                          "rows)",)  # fmt: skip
    hard = build(load_problem(path).replace(limits_joints="hard"))
    assert hard.notes == ()
    labels = [lab for rows, _ in hard.objective.constraints.node_rows for lab in rows.labels]
    assert labels == [f"joint 'b' position in [{-math.radians(20):.6g}, "
                      f"{math.radians(20):.6g}] rad"]  # fmt: skip


# 5. integers beyond floating point's range

BIG = "1" + "0" * 400  # 401 digits
GOT = "got a 401-digit integer (beyond floating point's ±1.8e+308)"


@pytest.mark.parametrize(("edit", "key", "expected"), [
    (lambda s: s.replace("t_f = 1.0", f"t_f = {BIG}"), "t_f", "a positive number"),
    (lambda s: s.replace("[end]\nshoulder = 0.0", f"[end]\nshoulder = {BIG}"), "end.shoulder",
     "a finite number"),
    (lambda s: s + f"[limits.force]\nelbow = {BIG}\n", "limits.force.elbow", "a positive number"),
    (lambda s: s + f"[limits.force]\nelbow = [-1.0, {BIG}]\n", "limits.force.elbow",
     "a finite number"),
    (lambda s: s.replace("control_points = 9", f"control_points = {BIG}"),
     "spline.control_points", "a positive integer"),
    (lambda s: s + f'[[target]]\nbody = "link2"\ntime = {BIG}\nposition = [1.0, 0.0, 0.0]\n',
     "target[0].time", "a finite number"),
    (lambda s: s + f'[[target]]\nbody = "link2"\nposition = [1.0, -{BIG}, 0.0]\n',
     "target[0].position[1]", "a finite number"),
])  # fmt: skip
def test_integers_beyond_float_range_are_refused_by_digits(tmp_path, edit, key, expected):
    body = "[start]\nshoulder = -90.0\nelbow = 0.0\n[end]\nshoulder = 0.0\nelbow = 90.0\n"
    path = _two_link(tmp_path, body)
    path.write_text(edit(path.read_text()))
    text = _refused(ProblemError, lambda: load_problem(path))
    assert text == f"{path}: key {key!r}: {GOT}, expected {expected}"


def test_an_integer_longer_than_python_reads_is_refused(tmp_path):
    path = _two_link(tmp_path, "[start]\nshoulder = 1" + "0" * 5000 + "\n")
    limit = sys.get_int_max_str_digits()
    text = _refused(ProblemError, lambda: load_problem(path))
    assert text == (f"{path}: an integer of more than {limit} digits, more than Python reads; "
                    "expected a finite number (floating point reaches ±1.8e+308)")  # fmt: skip


def test_the_digit_count_needs_no_decimal_string(tmp_path):
    """A hex integer has no decimal-digit limit in TOML: 16**5000 − 1 has 6021 digits
    (counted here by Python with the limit lifted)."""
    v = int("f" * 5000, 16)
    old = sys.get_int_max_str_digits()
    sys.set_int_max_str_digits(0)
    try:
        digits = len(str(v))
    finally:
        sys.set_int_max_str_digits(old)
    assert digits == 6021 == math.floor(5000 * math.log10(16)) + 1
    path = _two_link(tmp_path, f"[start]\nshoulder = 0x{'f' * 5000}\n[end]\nshoulder = 0.0\n")
    _refused(ProblemError, lambda: load_problem(path), str(path), "key 'start.shoulder': got a "
             "6021-digit integer")  # fmt: skip
    for n in (310, 311, 401):  # the boundary: 10**308 (309 digits) < 1.8e308 < 10**309
        assert check.shown(10 ** (n - 1)).startswith(f"a {n}-digit integer")
        assert check.shown(10 ** (n - 1) - 1).startswith(f"a {n - 1}-digit integer")
    assert check.shown(10**308) == repr(10**308) and not check.huge(10**308)
    assert check.huge(int(sys.float_info.max) + 1) and not check.huge(int(sys.float_info.max))


@pytest.mark.parametrize(("call", "expected"), [
    (lambda: check.positive("s.toml", "tol", -(10**400)), "a finite number > 0"),
    (lambda: check.positive("s.toml", "tol", 10**400, zero=True), "a finite number >= 0"),
    (lambda: check.integer("s.toml", "max_iter", 10**400, 0), "an integer >= 0"),
    (lambda: check.int_list("s.toml", "seeds", [1, 10**400], 0), "an integer >= 0"),
])  # fmt: skip
def test_sweep_readers_refuse_integers_beyond_float_range(call, expected):
    """The sweep file's numbers go through these readers (harness/sweep/spec.py)."""
    text = _refused(ProblemError, call, "s.toml: key ", GOT, f"expected {expected}")
    assert "0000000000" not in text


# 6. messages


def test_a_nan_fluid_density_is_called_nan(tmp_path):
    path = tmp_path / "m.xml"
    xml = (MODELS / "two_link.xml").read_text()
    path.write_text(xml.replace('<option ', '<option density="nan" ', 1))
    text = _refused(ModelError, lambda: load_mjcf(path))
    assert text == (f'{path}: <option>: density=nan is not a number (NaN), and fluid forces '
                    'are not supported; set density="0"')  # fmt: skip
    path.write_text(xml.replace('<option ', '<option density="1.2" ', 1))
    assert _refused(ModelError, lambda: load_mjcf(path)) == (
        f'{path}: <option>: fluid forces (density=1.2) are not supported; set density="0" '
        'viscosity="0"')  # fmt: skip


def test_a_site_target_on_a_model_without_sites_offers_its_bodies(tmp_path):
    path = _two_link(tmp_path, "[start]\nshoulder = -90.0\nelbow = 0.0\n[end]\nshoulder = 0.0\n"
                               '[[target]]\nsite = "tip"\nposition = [1, 0, 0]\n')  # fmt: skip
    assert "<site" not in (tmp_path / "two_link.xml").read_text()
    text = _refused(ProblemError, lambda: build(load_problem(path)))
    model = str(tmp_path / "two_link.xml")
    assert text == (f"{path}: key 'target[0].site': no site 'tip': {model} has no named site "
                    "that a joint moves; expected 'body' instead, naming one of its moving "
                    "bodies ['link1', 'link2'] (or a <site> added to the model)")  # fmt: skip
    path.write_text(path.read_text().replace('site = "tip"', 'body = "hand"'))
    assert _refused(ProblemError, lambda: build(load_problem(path))) == (
        f"{path}: key 'target[0].body': no body 'hand' in {model}; expected one of the "
        "bodies a joint moves, ['link1', 'link2']")  # fmt: skip


def test_a_zero_urdf_velocity_is_documented_where_urdf_velocities_are():
    text = (REPO / "models" / "README.md").read_text()
    at = text.index("A URDF's `<limit velocity>`, which MuJoCo's import")
    assert '`velocity="0"` counts as no limit' in text[at : at + 700]


def test_solve_prints_the_notes_and_records_them_and_validate_takes_the_record(tmp_path):
    """The split's note reaches the user: ``solve`` prints it as a ``note:`` line after an
    infeasible end (exit 1), ``--json`` carries it under "notes", and ``validate`` accepts
    that key (and refuses it edited into something other than strings)."""
    import contextlib
    import io
    import json

    from lienewton.harness.cli import app as cli

    def main(*argv):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = cli.main(list(argv))
        return code, out.getvalue(), err.getvalue()

    path = _twoact(tmp_path)
    code, out, _ = main("solve", str(path))
    assert code == 1 and f"note: {SPLIT_NOTE}" in out.splitlines()
    code, out, err = main("solve", str(path), "--json")
    record = json.loads(out)
    assert code == 1 and record["notes"] == [SPLIT_NOTE] and f"note: {SPLIT_NOTE}" in err
    saved = tmp_path / "r.json"
    saved.write_text(out)
    code, _, err = main("validate", str(saved))
    assert code == 1 and "did not converge (infeasible" in err  # the record was read
    record["notes"] = [3]
    saved.write_text(json.dumps(record))
    code, _, err = main("validate", str(saved))
    assert code == 2 and "key 'notes'" in err and "a list of strings" in err


def test_report_says_the_notes_solve_prints(tmp_path):
    """``report`` on the redundant split: its stdout and summary.md carry the same note as
    ``solve`` (and the run's infeasible status), not a silent failure."""
    import contextlib
    import io

    from lienewton.harness.cli import app as cli

    path, out = _twoact(tmp_path), tmp_path / "report"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
        cli.main(["report", str(path), "--solvers", "newton", "--starts", "1", "--budget",
                  "1e6", "--out", str(out)])  # fmt: skip
    assert f"note: {SPLIT_NOTE}" in buf.getvalue().splitlines()
    assert f"- **Note:** {SPLIT_NOTE}" in (out / "summary.md").read_text()
