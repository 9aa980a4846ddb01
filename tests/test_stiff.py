"""Stiff models: joint time constants, the RK4 step they allow, the step validate chooses,
the integrator option, and a replay that blows up naming the joint."""

from __future__ import annotations

import importlib.metadata
import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from ci_require import require
from hypothesis import HealthCheck, assume, given, settings

import randmodels
from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness.cli.app import main
from lienewton.harness.validation import stiffness as S
from lienewton.harness.validation import validate as V
from lienewton.models.problem import load_problem

MODELS = Path(__file__).resolve().parents[1] / "models"


def _spectral_radius(m: mujoco.MjModel, h: float, eps: float = 1e-6) -> float:
    """The spectral radius of MuJoCo's own one-step RK4 map (qpos, qvel) -> next at the
    springs' rest pose (qpos_spring), at rest, without gravity: an equilibrium, so only
    damping and springs shape it, by central differences of ``mj_step``
    (mjd_transitionFD does not take RK4).  Not at qpos0: where a spring's reference differs
    from it, the spring's force through ∂M⁻¹/∂q adds a growing mode of the linearisation
    that no step removes (|λ| = 1 + 2.7e-6 at half the limit and at 1e-6 of it alike, on a
    Hypothesis-found tree)."""
    m.opt.timestep = h
    m.opt.integrator = int(mujoco.mjtIntegrator.mjINT_RK4)
    m.opt.gravity[:] = 0.0
    d = mujoco.MjData(m)
    x0 = np.concatenate([m.qpos_spring, np.zeros(m.nv)])

    def step(x):
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = x[: m.nq], x[m.nq :]
        mujoco.mj_step(m, d)
        return np.concatenate([d.qpos, d.qvel])

    E = np.eye(x0.size) * eps
    A = np.stack([(step(x0 + e) - step(x0 - e)) / (2 * eps) for e in E], axis=1)
    return float(np.abs(np.linalg.eigvals(A)).max())


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(spec=randmodels.tree_spec(max_bodies=6, gravity=False))
def test_the_chosen_step_is_rk4_stable_for_mujocos_linearised_dynamics(spec):
    """On random trees with damping (and springs, sometimes), made stiff (damping ×1e3):
    MuJoCo's own RK4 map is stable (spectral radius ≤ 1) at 0.95× the modes' RK4 limit and
    unstable at 1.05×, so the limit is MuJoCo's; the step used is half of it.  The per-joint
    τ_i (m_i = 1/(M⁻¹)_ii) never underrates the fastest damping rate (λ_max(M⁻¹D) ≥
    max_i D_i (M⁻¹)_ii), but coupling can make a mode faster: 2.785·τ_i may be unstable."""
    assume(spec.damping)
    xml = spec.xml()
    m = mujoco.MjModel.from_xml_string(xml)
    m.dof_damping[:] *= 1e3
    s = S.time_constants(m, m.qpos_spring)  # the pose _spectral_radius linearises at
    assert s.smallest is not None and math.isfinite(s.tau) and math.isfinite(s.rk4_bound)
    assert s.rk4_bound <= S.RK4_REAL_BOUND * s.tau * (1 + 1e-9) or spec.stiffness
    assert _spectral_radius(m, 0.95 * s.rk4_bound) <= 1 + 1e-6
    assert _spectral_radius(m, 1.05 * s.rk4_bound) > 1 + 1e-6


def test_time_constant_formulas_on_one_joint():
    """One hinge: τ_d = (I + armature)/b and 1/ω = sqrt((I + armature)/k)."""
    xml = """<mujoco><worldbody><body><joint name="j" type="hinge" axis="0 0 1" armature="0.1"
    damping="{b}" stiffness="{k}"/><inertial pos="0 0 0" mass="1" diaginertia="0.3 0.3 0.3"/>
    </body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml.format(b=2.0, k=0.0))
    j = S.time_constants(m).smallest
    assert j.joint == "j" and j.inertia == pytest.approx(0.4, rel=1e-12)
    assert j.tau == pytest.approx(0.4 / 2.0, rel=1e-12)
    m = mujoco.MjModel.from_xml_string(xml.format(b=0.0, k=40.0))
    assert S.time_constants(m).tau == pytest.approx(math.sqrt(0.4 / 40.0), rel=1e-12)
    # a spring alone: λ = ±iω, RK4 stable to |hλ| = 2√2 on the imaginary axis
    assert S.time_constants(m).rk4_step == pytest.approx(0.5 * 2 * math.sqrt(2) * 0.1, rel=1e-6)
    assert S.rk4_limit(np.array([-2.0]))[0] == pytest.approx(S.RK4_REAL_BOUND / 2, rel=1e-9)
    # the RK4 limit: |R(z)| = 1 at z = −2.785…
    z = -S.RK4_REAL_BOUND
    assert abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24) == pytest.approx(1.0, abs=1e-12)


def test_the_fast_rk4_limit_is_the_reference_one():
    """rk4_limit's coarse grid and chunks give the fine-grid reference's limit, to rounding,
    on 20 001 directions of the closed left half-plane (the imaginary axis included) and
    random magnitudes, and keep inf where Re λ > 0."""
    angles = np.linspace(np.pi / 2, 3 * np.pi / 2, 20001)
    size = np.random.default_rng(7).uniform(1e-3, 1e4, angles.size)
    lam = size * np.exp(1j * angles)
    fast, ref = S.rk4_limit(lam), S.rk4_limit(lam, reference=True)
    assert np.all(np.isfinite(ref))
    assert np.abs(fast - ref).max() <= 1e-12 * ref.max()
    assert np.allclose(fast * size, ref * size, rtol=1e-12, atol=0)
    assert np.all(np.isinf(S.rk4_limit(np.array([1.0, 0.1 + 1j, 0.0]))))


@pytest.mark.parametrize(
    "t_f, bound, expected",
    [(2.0, 1.0, 2e-3), (2.0, 9.49e-4, 2.0 / 2108), (1.0, 3e-3, 2e-3), (0.7, 1.9e-3, 0.7 / 369)],
)
def test_stable_timestep_is_the_largest_divisor_of_t_f_within_the_bound(t_f, bound, expected):
    h = S.stable_timestep(t_f, bound)
    assert h == pytest.approx(expected, rel=1e-12)
    n = round(t_f / h)
    assert math.isclose(n * h, t_f, rel_tol=1e-12) and h <= min(bound, S.MAX_STEP)
    assert t_f / (n - 1) > min(bound, S.MAX_STEP)  # one step fewer would be too long


# -- a stiff link: blown up at 2 ms, passed at the chosen step -------------------------------

TWO_LINK_XML = (MODELS / "two_link.xml").read_text()
# the robosuite Jaco's last link: 1e-6 kg·m² behind damping 0.01 N·m·s/rad, τ = 1e-4 s
TIP = (
    '<body name="tip" pos="1 0 0"><joint name="tip" type="hinge" axis="1 0 0" '
    'damping="0.01"/><inertial pos="0 0 0" mass="1e-6" diaginertia="1e-6 1e-6 1e-6"/></body>'
)


@pytest.fixture(scope="module")
def stiff_problem(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("stiff")
    old = '<geom fromto="0 0 0 1 0 0"/>\n      </body>'
    assert TWO_LINK_XML.count(old) == 1
    xml = TWO_LINK_XML.replace(old, f'<geom fromto="0 0 0 1 0 0"/>\n        {TIP}\n      </body>')
    xml = xml.replace("</actuator>", '  <motor name="tip" joint="tip" gear="1"/>\n  </actuator>')
    (tmp / "stiff.xml").write_text(xml)
    toml = (MODELS / "two_link.toml").read_text().replace('"two_link.xml"', '"stiff.xml"')
    toml = toml.replace('name = "two_link"', 'name = "stiff"')
    toml = toml.replace("[end]", "tip = 0.0\n\n[end]").rstrip() + "\n"
    toml = toml.replace("[spline]", "tip = 20.0\n\n[spline]")
    path = tmp / "stiff.toml"
    path.write_text(toml)
    built = build(load_problem(path))
    res = solvers.minimize(built.objective, method="newton", tol=1e-6, criterion="relative")
    assert res.success, res.message
    return path, built, res.x


def test_a_stiff_link_blows_up_at_2_ms_and_the_message_names_it(stiff_problem):
    _, built, x = stiff_problem
    v = V.validate(built, x, 2e-3, tracking=False)
    assert v.verdict == "fail" and v.replay.blowup is not None
    assert not math.isfinite(v.replay.error)
    line = v.blowup_line(v.replay)
    assert line.startswith("replay dt = 2 ms blew up at t = ")
    assert "(MuJoCo's QACC warning at joint " in line
    assert "the smallest joint time constant is joint 'tip' 0.0001 s (inertia 1e-06 kg·m² " \
           "against damping 0.01 N·m·s/rad)" in line  # fmt: skip
    assert "the step is above it: leave --timestep out" in line
    failed = {c.name for c in v.criteria if not c.passed}
    assert "replay_error" in failed  # a blow-up is not a drift: the windowed replay cannot save it
    record = json.loads(json.dumps(v.to_json(), allow_nan=False))
    assert record["replay_error"] is None and record["blowups"][0]["replay"] == "torque"


@pytest.mark.slow
def test_the_default_step_is_chosen_stable_and_passes(stiff_problem):
    _, built, x = stiff_problem
    v = V.validate(built, x)
    tau = v.stiffness.tau
    # I/d = 1e-6 / 0.01: the tip's inertia is isotropic about its centre of mass, on the
    # joint's axis, so it couples to no other joint and 1/(M⁻¹)_ii is 1e-6 at every pose
    # (measured 1.2e-15 relative from 1e-4)
    assert v.stiffness.smallest.joint == "tip" and tau == pytest.approx(1e-4, rel=1e-12)
    assert v.timestep_source == "chosen"
    assert v.replay.timestep <= S.SAFETY * S.RK4_REAL_BOUND * tau
    assert v.replay.timestep == S.stable_timestep(built.objective.spline.t_f, v.step_bound)
    assert v.verdict == "pass", v.verdict_line()
    assert v.replay.blowup is None and v.tracking.blowup is None
    assert any(line.startswith(f"replay step dt = {v.replay.timestep * 1e3:.4g} ms (chosen: ")
               for line in v.lines())  # fmt: skip


@pytest.mark.slow
def test_cli_validate_reports_the_step_and_the_integrator(stiff_problem, capsys):
    path, _, _ = stiff_problem
    assert main(["validate", str(path), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["timestep_source"] == "chosen" and record["integrator"] == "rk4"
    assert record["time_constant"]["joint"] == "tip" and record["timestep"] < 2e-4
    # implicitfast integrates the damping implicitly: 2 ms is stable (first order, so the
    # verdict rests on the windowed replay)
    assert main(["validate", str(path), "--integrator", "implicitfast", "--json"]) in (0, 1)
    record = json.loads(capsys.readouterr().out)
    assert record["integrator"] == "implicitfast" and record["timestep"] == 2e-3
    assert record["blowups"] == [] and record["replay_error"] is not None
    assert main(["validate", str(path), "--timestep", "0.002"]) == 1
    out = capsys.readouterr().out
    assert "replay step dt = 2 ms (given; RK4 needs dt ≤ " in out
    assert "blew up at t = " in out and "joint 'tip'" in out


# -- shipped stiff robots -----------------------------------------------------------------


def _require(dist: str) -> None:
    require(dist)  # skipped when not installed, failed in CI (which installs them)


PR2_MJCF = "package:robosuite-models/robosuite_models/assets/robots/pr2/robot.xml"


@pytest.mark.slow
def test_pr2_passes_with_the_step_chosen_for_its_head_damping(capsys):
    """pr2's head tilt: damping 100 N·m·s/rad on 0.068 kg·m² (0.68 ms); at 2 ms RK4 drifted
    2.98 rad.  validate chooses 2 s / 2109 = 0.9483 ms (RK4 needs <= 0.949 ms) and passes;
    info prints the time constant."""
    _require("robosuite-models")
    built = build(load_problem("pr2"))
    x = solvers.minimize(built.objective, method="newton", tol=1e-6, criterion="relative").x
    v = V.validate(built, x)
    print(v.verdict_line())
    assert v.stiffness.smallest.joint == "head_tilt_joint"
    # MuJoCo's own figure at the start pose (the head at 0, 0): 1/(M⁻¹)_ii over the joint's
    # damping.  validate's is the smallest over the plan's poses, so at most the start's and
    # at least the smallest over the head's range: 0.0056 % below it (0.0681332 against
    # 0.0681370 kg·m², the least of 50 random poses); measured equal to the start's, 1e-15
    xml = importlib.metadata.distribution("robosuite-models").locate_file(PR2_MJCF.split("/", 1)[1])
    m = mujoco.MjModel.from_xml_path(str(xml))
    d = mujoco.MjData(m)
    i = int(m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "head_tilt_joint")])
    mujoco.mj_fwdPosition(m, d)  # qpos0: every joint at 0, the start's head
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    assert v.stiffness.tau == pytest.approx(1 / np.linalg.inv(M)[i, i] / m.dof_damping[i],
                                            rel=1e-4)  # fmt: skip
    assert v.timestep_source == "chosen" and v.replay.timestep < 1e-3
    assert v.verdict == "pass" and v.decided_by == "replay", v.verdict_line()
    assert main(["info", PR2_MJCF, "--ignore", "frictionloss"]) == 0
    out = capsys.readouterr().out
    assert "smallest joint time constant: joint 'head_tilt_joint' 0.00068 s" in out
    assert "RK4 needs dt ≤ 0.000949 s" in out


JACO_TOML = """name = "rs_jaco"
mjcf = "package:robosuite/robosuite/models/assets/robots/jaco/robot.xml"
ignore = ["frictionloss"]
t_f = 2.0

[start]
j2s7s300_joint_1 = 0.0
j2s7s300_joint_2 = 180.0
j2s7s300_joint_3 = 0.0
j2s7s300_joint_4 = 180.0
j2s7s300_joint_5 = 0.0
j2s7s300_joint_6 = 180.0
j2s7s300_joint_7 = 0.0

[end]
j2s7s300_joint_1 = 45.0
j2s7s300_joint_2 = 150.0
j2s7s300_joint_3 = 30.0
j2s7s300_joint_4 = 120.0
j2s7s300_joint_5 = 30.0
j2s7s300_joint_6 = 150.0
j2s7s300_joint_7 = 30.0

[spline]
control_points = 9
"""


def test_robosuite_jaco_passes_with_the_chosen_step(tmp_path):
    """robosuite's Jaco (installed by the README's test command, --no-deps): link 7's
    1e-6 kg·m² behind damping 0.01 (τ 9.9e-5 s) blows up at 2 ms; the chosen step passes."""
    _require("robosuite")
    path = tmp_path / "rs_jaco.toml"
    path.write_text(JACO_TOML)
    built = build(load_problem(path))
    x = solvers.minimize(built.objective, method="newton", tol=1e-6, criterion="relative").x
    v = V.validate(built, x)
    print(v.verdict_line())
    assert v.stiffness.smallest.joint == "j2s7s300_joint_7"
    assert v.verdict == "pass", v.verdict_line()
    assert V.validate(built, x, 2e-3, tracking=False).replay.blowup is not None
