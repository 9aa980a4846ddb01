"""The tracking gains and the time constants along the replay's steps stop at t_f.

At t_f = 0.35 s and dt = 2 ms the last step k·dt = 175 × 0.002 = 0.35000000000000003 s lies
past t_f, where the clamped basis is 0 and q(t) reads 0 instead of the end pose.  The replay
capped its grid at t_f (commit a7daa5b); the tracking gains (``tracking.feedback``) and the
time constants with them now use the same grid (``stiffness.step_times``).  Checked against
MuJoCo's mass matrix at the problem's ``[end]`` pose, where every clamped plan ends.
"""

from __future__ import annotations

import math
from fractions import Fraction

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lienewton.dynamics.build import build
from lienewton.harness.validation import replay_model as RM
from lienewton.harness.validation import rollout, tracking
from lienewton.harness.validation import stiffness as stiff
from lienewton.models.problem import load_problem

T_F, DT = 0.35, 2e-3  # 175 steps whose last rounds past t_f


@pytest.fixture(scope="module")
def fast_two_link():
    built = build(load_problem("two_link").replace(t_f=T_F))
    return built, built.objective.x0


def test_the_rounding_is_real_and_the_basis_is_zero_past_t_f(fast_two_link):
    built, x = fast_two_link
    assert 175 * DT > T_F  # the case of the fix: k·dt rounds past t_f
    q_past = built.objective.joint_states(x, np.array([175 * DT]))[0][0]
    np.testing.assert_array_equal(q_past, 0.0)  # not the end pose (0, π/2)


def test_tracking_gains_at_the_last_step_are_those_of_the_end_pose(fast_two_link):
    built, x = fast_two_link
    m, _ = RM.replay_model(built, DT)
    fb, gains = tracking.feedback(built, x, m, DT)
    assert gains.inertia.shape == (176, 2) and fb.K.shape == (176, 2, 4)
    end = np.radians([built.problem.end[j] for j in built.model.joint_names])
    d = mujoco.MjData(m)
    d.qpos[:] = end
    mujoco.mj_fwdPosition(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    np.testing.assert_allclose(gains.inertia[-1], 1 / np.diag(np.linalg.inv(M)), rtol=1e-12)
    w = tracking.NATURAL_FREQUENCY
    np.testing.assert_allclose(gains.kp[-1], gains.inertia[-1] * w * w, rtol=1e-12)
    # two_link's motors have gear 1: P is the identity, and the gain's blocks are the PD's
    np.testing.assert_allclose(fb.K[-1], np.hstack([np.diag(gains.kp[-1]), np.diag(gains.kd[-1])]),
                               rtol=1e-12)  # fmt: skip


def test_the_gains_grid_is_the_replays(fast_two_link):
    """The tracking replay reads its gains at its own steps: the same times."""
    built, x = fast_two_link
    m, _ = RM.replay_model(built, DT)
    fb, _ = tracking.feedback(built, x, m, DT)
    run = rollout.replay(built, x, DT, feedback=fb)
    np.testing.assert_array_equal(run.t, stiff.step_times(T_F, DT))
    assert run.t[-1] == T_F


@settings(max_examples=60, deadline=None)
@given(t_f=st.floats(0.05, 5.0), n=st.integers(1, 4000))
def test_step_times_are_the_multiples_of_dt_capped_at_t_f(t_f, n):
    """Against exact rational arithmetic: k·dt for the step dt = t_f/n, never past t_f and
    within one rounding of the exact k·t_f/n."""
    dt = t_f / n
    t = stiff.step_times(t_f, dt)
    assert t.size == n + 1 and t[0] == 0 and t[-1] <= t_f
    assert np.all(np.diff(t) >= 0)
    exact = np.array([float(Fraction(t_f) * k / n) for k in range(n + 1)])
    assert np.all(np.abs(t - exact) <= 4 * np.spacing(t_f))
    assert math.isclose(t[-1], t_f, rel_tol=1e-12)
