"""Inverse dynamics against MuJoCo's ``mj_inverse``, and the input contract.

Oracle: for a model with contacts and limits disabled, MuJoCo's
``mj_inverse`` returns ``qfrc_inverse = M(q) q̈ + qfrc_bias(q, q̇) −
qfrc_passive(q, q̇)`` where M includes the joint armature and qfrc_passive =
−damping·q̇ − stiffness·(q − springref).  That is exactly the contract of
``lienewton.dynamics.inverse_dynamics`` (with ``tau_ext = 0``), so the two must agree
to rounding.  MuJoCo and our model are loaded from the same XML string; q is
MuJoCo's qpos (joint ``ref`` folded into the model).

Tolerances: per sample, ‖τ − τ_mj‖_F ≤ 1e-9·‖τ_mj‖_F + 1e-12 (``assert_rel``).
Both sides are O(n) recursions in double precision, so agreement should be
~1e-14; 1e-9 leaves room only for ordering of floating point sums.

Also here: the input contract (InputError naming the argument) and the MJCF
contract (ModelError naming the unsupported element).
"""

from __future__ import annotations

import re

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lienewton import dynamics, models
from lienewton.models.errors import InputError, LieNewtonError, ModelError
from randmodels import (
    assert_rel,
    chain_xml,
    mj_inverse,
    mj_load,
    model_and_states,
    random_states,
    tree_spec,
    tree_xml,
)

RTOL = 1e-9
ATOL = 1e-12

SLOW = settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# --------------------------------------------------------------------------
# τ against mj_inverse


@SLOW
@given(model_and_states())
def test_inverse_dynamics_matches_mj_inverse(case):
    xml, n, (q, qd, qdd) = case
    model = models.load_mjcf(xml)
    assert model.n == n
    tau = dynamics.inverse_dynamics(model, q, qd, qdd)
    assert_rel(tau, mj_inverse(mj_load(xml), q, qd, qdd), RTOL, ATOL, what="tau vs mj_inverse")


@SLOW
@given(model_and_states(), st.integers(0, 2**32 - 1))
def test_tau_ext_is_subtracted(case, seed):
    """τ(tau_ext) = qfrc_inverse − tau_ext: the external joint torque helps the motion."""
    xml, n, (q, qd, qdd) = case
    model = models.load_mjcf(xml)
    tau_ext = np.random.default_rng(seed).uniform(-20, 20, size=q.shape)
    tau = dynamics.inverse_dynamics(model, q, qd, qdd, tau_ext=tau_ext)
    ref = mj_inverse(mj_load(xml), q, qd, qdd) - tau_ext
    assert_rel(tau, ref, RTOL, ATOL, what="tau with tau_ext")


@SLOW
@given(model_and_states(max_T=1))
def test_single_sample_shape(case):
    """(n,) inputs give an (n,) result equal to the batched one."""
    xml, n, (q, qd, qdd) = case
    model = models.load_mjcf(xml)
    tau = dynamics.inverse_dynamics(model, q[0], qd[0], qdd[0])
    assert tau.shape == (n,)
    assert_rel(tau, mj_inverse(mj_load(xml), q, qd, qdd)[0], RTOL, ATOL, batched=False)
    d = dynamics.inverse_dynamics_derivatives(model, q[0], qd[0], qdd[0])
    assert [a.shape for a in d] == [(n,), (n, n), (n, n), (n, n)]


@pytest.mark.parametrize("n", [1, 2, 7, 12])
@pytest.mark.parametrize("gravity", [True, False])
def test_chain_matches_mj_inverse(n, gravity):
    xml = chain_xml(n, gravity=gravity)
    model = models.load_mjcf(xml)
    q, qd, qdd = random_states(np.random.default_rng(n), n, 8)
    tau = dynamics.inverse_dynamics(model, q, qd, qdd)
    assert_rel(tau, mj_inverse(mj_load(xml), q, qd, qdd), RTOL, ATOL, what="chain tau")


def test_static_pendulum_by_hand():
    """A point-mass-like pendulum: τ = m g l sin q + (I + m l²) q̈, computed by hand."""
    m, length, g, izz = 2.0, 0.5, 9.81, 0.01
    xml = f"""<mujoco><compiler angle="radian"/>
      <option gravity="0 0 -{g}"><flag contact="disable"/></option>
      <worldbody><body name="link">
        <joint name="hinge" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 -{length}" mass="{m}" diaginertia="{izz} {izz} {izz}"/>
      </body></worldbody></mujoco>"""
    model = models.load_mjcf(xml)
    q = np.array([[0.0], [0.3], [-1.2], [np.pi / 2]])
    qdd = np.array([[0.0], [1.5], [-2.0], [0.7]])
    qd = np.array([[0.0], [4.0], [-3.0], [0.1]])  # no Coriolis term for one hinge
    expected = m * g * length * np.sin(q) + (izz + m * length**2) * qdd
    tau = dynamics.inverse_dynamics(model, q, qd, qdd)
    assert_rel(tau, expected, 1e-12, 1e-12, what="pendulum")


# --------------------------------------------------------------------------
# the generator itself: MuJoCo compiles what tree_spec describes


@SLOW
@given(tree_spec())
def test_random_models_are_what_the_spec_says(spec):
    m = mj_load(spec.xml())
    assert m.nbody == len(spec.parents) + 1
    # bodies b{i} and joints j{k} are numbered in spec order; MuJoCo numbers
    # them depth-first in XML order, so compare by name
    bid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"b{i}") for i in range(m.nbody - 1)]
    for i, p in enumerate(spec.parents):
        assert m.body_parentid[bid[i]] == (0 if p < 0 else bid[p])
        assert m.body_jntnum[bid[i]] == spec.njoints[i]
    hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
    for k, jt in enumerate(spec.jtypes):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"j{k}")
        assert (int(m.jnt_type[j]) == hinge) == (jt == "hinge")
    mass, a = m.body_mass[1:], m.body_inertia[1:]
    assert np.all((mass >= 0.1) & (mass <= 5.0))
    # principal moments a_i = s_j + s_k with s_i ≥ m·0.05²: strict triangle
    # inequality with margin 2·s_i ≥ 0.005·m (MuJoCo re-diagonalises fullinertia)
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        assert np.all(a[:, j] + a[:, k] - a[:, i] >= 0.005 * mass * (1 - 1e-9))
    assert np.all(m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT)
    assert np.all(m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_LIMIT)
    assert not np.any(m.jnt_limited)


# --------------------------------------------------------------------------
# what the loader reads (diagnostic: a failure here explains a τ mismatch)


@SLOW
@given(tree_xml())
def test_loader_matches_mujoco_parameters(xml):
    model = models.load_mjcf(xml)
    m = mj_load(xml)
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
    assert list(model.joint_names) == names
    assert_rel(model.armature, m.dof_armature, 1e-15, 0, batched=False, what="armature")
    assert_rel(model.damping, m.dof_damping, 1e-15, 0, batched=False, what="damping")
    assert_rel(model.stiffness, m.jnt_stiffness, 1e-15, 0, batched=False, what="stiffness")
    assert_rel(model.springref, m.qpos_spring, 1e-15, 0, batched=False, what="springref")
    assert_rel(model.gravity, m.opt.gravity, 1e-15, 0, batched=False, what="gravity")


# --------------------------------------------------------------------------
# bad input: InputError naming the argument


def _names(arg: str) -> re.Pattern:
    return re.compile(rf"(?<![A-Za-z0-9_]){re.escape(arg)}(?![A-Za-z0-9_])")


@pytest.fixture(scope="module")
def chain4():
    return models.load_mjcf(chain_xml(4))


def _good(T=3, n=4):
    return random_states(np.random.default_rng(0), n, T)


def _call(fn_name, model, q, qd, qdd, **kw):
    fn = getattr(dynamics, fn_name)
    if fn_name == "inverse_dynamics_contraction":
        # a valid multiplier (T=3 samples of n=4): only the state is wrong
        return fn(model, q, qd, qdd, kw.pop("lam", np.ones((3, model.n))))
    return fn(model, q, qd, qdd, **kw)


FUNCS = [
    "inverse_dynamics",
    "inverse_dynamics_derivatives",
    "inverse_dynamics_hessian",
    "inverse_dynamics_contraction",
]


def _bad_cases():
    """(label, argument that must be named, mutate(q, qd, qdd) -> (q, qd, qdd))."""
    n = 4
    rng = np.random.default_rng(1)

    def set_(i, value):
        def f(args):
            args = list(args)
            args[i] = value(args[i])
            return args

        return f

    def put(i, val):
        def g(a):
            a = a.copy()
            a[1, 2] = val
            return a

        return set_(i, g)

    return [
        ("q wide", "q", set_(0, lambda a: rng.normal(size=(3, n + 1)))),
        ("q narrow", "q", set_(0, lambda a: rng.normal(size=(3, n - 1)))),
        ("qd wide", "qd", set_(1, lambda a: rng.normal(size=(3, n + 1)))),
        ("qdd wide", "qdd", set_(2, lambda a: rng.normal(size=(3, n + 1)))),
        ("qd fewer samples", "qd", set_(1, lambda a: a[:2])),
        ("qdd more samples", "qdd", set_(2, lambda a: np.vstack([a, a]))),
        ("q 3-D", "q", set_(0, lambda a: a[:, :, None])),
        ("q wrong n unbatched", "q", set_(0, lambda a: np.zeros(n + 1))),
        ("q scalar", "q", set_(0, lambda a: 1.0)),
        ("q nan", "q", put(0, np.nan)),
        ("qd nan", "qd", put(1, np.nan)),
        ("qdd nan", "qdd", put(2, np.nan)),
        ("q inf", "q", put(0, np.inf)),
        ("qd -inf", "qd", put(1, -np.inf)),
        ("qdd inf", "qdd", put(2, np.inf)),
        ("q strings", "q", set_(0, lambda a: np.array([["a"] * n] * 3))),
    ]


@pytest.mark.parametrize("fn_name", FUNCS)
@pytest.mark.parametrize("case", _bad_cases(), ids=lambda c: c[0])
def test_bad_state_raises_input_error(chain4, fn_name, case):
    _, arg, mutate = case
    q, qd, qdd = mutate(_good())
    with pytest.raises(InputError) as info:
        _call(fn_name, chain4, q, qd, qdd)
    assert isinstance(info.value, LieNewtonError)
    assert _names(arg).search(str(info.value)), f"message does not name {arg!r}: {info.value}"


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((3, 5)),
        np.zeros((2, 4)),
        np.full((3, 4), np.nan),
        np.zeros((3, 4, 1)),
    ],
    ids=["wide", "fewer samples", "nan", "3-D"],
)
def test_bad_tau_ext_raises_input_error(chain4, bad):
    q, qd, qdd = _good()
    with pytest.raises(InputError, match=_names("tau_ext")):
        dynamics.inverse_dynamics(chain4, q, qd, qdd, tau_ext=bad)


@pytest.mark.parametrize(
    "bad",
    [np.zeros((3, 5)), np.zeros((2, 4)), np.full((3, 4), np.inf), np.zeros(4)[None, None]],
    ids=["wide", "fewer samples", "inf", "3-D"],
)
def test_bad_lam_raises_input_error(chain4, bad):
    q, qd, qdd = _good()
    with pytest.raises(InputError, match=_names("lam")):
        dynamics.inverse_dynamics_contraction(chain4, q, qd, qdd, bad)


def test_model_with_other_n_is_rejected():
    """States sized for a 7-DOF model fed to a 4-DOF model."""
    model = models.load_mjcf(chain_xml(4))
    q, qd, qdd = random_states(np.random.default_rng(0), 7, 2)
    for fn_name in FUNCS:
        with pytest.raises(InputError, match=_names("q")):
            _call(fn_name, model, q, qd, qdd)


# --------------------------------------------------------------------------
# unsupported MJCF: ModelError naming the element

_BODY = '<inertial pos="0 0 0.1" mass="1" diaginertia="0.1 0.1 0.1"/>'


def _mjcf(body_inner: str, extra: str = "", body_attrs: str = "") -> str:
    return (
        "<mujoco><worldbody>"
        f'<body name="base" pos="0 0 1"{body_attrs}>{_BODY}'
        '<joint name="hinge0" type="hinge" axis="0 0 1"/>'
        f'<body name="tip" pos="0 0 0.3">{_BODY}{body_inner}</body>'
        "</body></worldbody>"
        f"{extra}</mujoco>"
    )


UNSUPPORTED = {
    # label: (xml, regex the message must contain: the element's tag or name)
    "ball joint": (_mjcf('<joint name="shoulder" type="ball"/>'), r"ball|shoulder"),
    "free joint": (
        '<mujoco><worldbody><body name="floating">' + _BODY + '<freejoint name="root"/>'
        "</body></worldbody></mujoco>",
        r"free|root",
    ),
    "frictionloss": (
        _mjcf('<joint name="sticky" type="hinge" axis="0 1 0" frictionloss="0.5"/>'),
        r"frictionloss",
    ),
    "gravcomp": (
        _mjcf('<joint name="hinge1" type="hinge" axis="0 1 0"/>', body_attrs=' gravcomp="1"'),
        r"gravcomp",
    ),
    "filter actuator": (
        _mjcf(
            '<joint name="hinge1" type="hinge" axis="0 1 0"/>',
            '<actuator><general name="filt" joint="hinge1" dyntype="filter" dynprm="0.1"/>'
            "</actuator>",
        ),
        r"activation|filt",
    ),
    "affine gain": (
        _mjcf(
            '<joint name="hinge1" type="hinge" axis="0 1 0"/>',
            '<actuator><general name="aff" joint="hinge1" gaintype="affine" gainprm="1 1 0"/>'
            "</actuator>",
        ),
        r"gain|aff",
    ),
}


@pytest.mark.parametrize("label", list(UNSUPPORTED))
def test_unsupported_mjcf_raises_model_error(label):
    xml, pattern = UNSUPPORTED[label]
    mj_load(xml)  # MuJoCo accepts it: the refusal is ours, not a broken file
    with pytest.raises(ModelError) as info:
        models.load_mjcf(xml)
    assert isinstance(info.value, LieNewtonError)
    assert re.search(pattern, str(info.value), re.IGNORECASE), (
        f"{label}: message does not name the element ({pattern}): {info.value}"
    )


# Refused before real robots were supported; now read (tests/test_mjcf_features.py checks
# their moments, couplings and forces against MuJoCo).
SUPPORTED_NOW = {
    "tendon": (
        _mjcf(
            '<joint name="hinge1" type="hinge" axis="0 1 0"/>',
            '<tendon><fixed name="coupler"><joint joint="hinge0" coef="1"/>'
            '<joint joint="hinge1" coef="-1"/></fixed></tendon>',
        ),
        r"tendon|coupler",
    ),
    "equality joint": (
        _mjcf(
            '<joint name="hinge1" type="hinge" axis="0 1 0"/>',
            '<equality><joint name="mimic" joint1="hinge0" joint2="hinge1"/></equality>',
        ),
        r"equality.*joint|joint.*equality|mimic",
    ),
    "position actuator": (
        _mjcf(
            '<joint name="hinge1" type="hinge" axis="0 1 0"/>',
            '<actuator><position name="servo" joint="hinge1" kp="10"/></actuator>',
        ),
        r"position|servo",
    ),
    "velocity actuator": (
        _mjcf(
            '<joint name="hinge1" type="hinge" axis="0 1 0"/>',
            '<actuator><velocity name="speedo" joint="hinge1" kv="10"/></actuator>',
        ),
        r"velocity|speedo",
    ),
}


@pytest.mark.parametrize("label", list(SUPPORTED_NOW))
def test_formerly_refused_elements_now_load(label):
    xml, _ = SUPPORTED_NOW[label]
    model = models.load_mjcf(xml)
    assert model.n == 2


def test_unsupported_mjcf_from_file(tmp_path):
    xml, pattern = UNSUPPORTED["ball joint"]
    path = tmp_path / "ball.xml"
    path.write_text(xml)
    with pytest.raises(ModelError, match=pattern):
        models.load_mjcf(path)
    with pytest.raises(ModelError, match=pattern):
        models.load_mjcf(str(path))


def test_motor_actuator_is_supported():
    """The control case for the actuator refusals: a plain motor loads."""
    xml = _mjcf(
        '<joint name="hinge1" type="hinge" axis="0 1 0"/>',
        '<actuator><motor name="drive" joint="hinge1" gear="2"/></actuator>',
    )
    model = models.load_mjcf(xml)
    assert model.n == 2


def test_missing_file_raises_model_error(tmp_path):
    path = tmp_path / "does_not_exist.xml"
    with pytest.raises(ModelError) as info:
        models.load_mjcf(path)
    assert "does_not_exist.xml" in str(info.value)
    with pytest.raises(ModelError, match="does_not_exist.xml"):
        models.load_mjcf(str(path))


@pytest.mark.parametrize(
    "text",
    [
        "<mujoco><worldbody><body></worldbody></mujoco>",
        "<mujoco><worldbody>",
        "<not-mujoco/>",
    ],
    ids=["mismatched tag", "truncated", "wrong root"],
)
def test_malformed_xml_raises_model_error(text, tmp_path):
    with pytest.raises(ModelError, match=re.compile(r"pars|xml|mjcf", re.IGNORECASE)):
        models.load_mjcf(text)
    path = tmp_path / "bad.xml"
    path.write_text(text)
    with pytest.raises(ModelError, match="bad.xml"):
        models.load_mjcf(path)
