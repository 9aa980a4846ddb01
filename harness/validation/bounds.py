"""Bounds on the work of a MuJoCo replay, checked before any replay starts.

A replay integrates the whole motion at a fixed step, and ``validate`` runs it several times
(at dt and dt/2, windowed, as the servo and the tracking controller would), so its work is
proportional to t_f/dt.  Without a bound, t_f = 1e4 s at the default 2 ms ran for more than
two minutes, ``--timestep 1e-8`` for more than one, and t_f = 1e9 s asked for 3.6 TiB.  Each
bound below is refused with a :class:`ReplayBoundError` naming the value, the bound and what
to change, before the first step:

* :data:`MIN_TIMESTEP` — the smallest replay step, s.  The stiffest model shipped with the
  robot problems (dm-control's manipulator, a 7.2 µs joint time constant and a coupled
  mode of 4.2 µs) is replayed at 5.79 µs; 1 µs leaves a factor of five below it.
* :data:`MAX_REPLAY_STEPS` — the most steps of one replay at the finer step dt/2, i.e.
  2·t_f/dt.  The manipulator needs 5.2e5 (t_f = 1.5 s at 5.79 µs, the step of its fastest
  coupled mode); every other bundled and robot problem needs at most 2.0e4 (t_f ≤ 3 s at
  ≥ 0.2 ms).  1e6 admits all of them with a factor of 1.9 to spare
  (``tests/reliability/test_hostile_inputs.py`` checks each at the step ``validate``
  chooses) and caps one ``validate`` at roughly twenty minutes on this 2-core machine.
  When the step the model's stability allows is too short for the motion, the message
  says so instead of suggesting a longer, unstable step.

* the windowed replay's ``window`` — at least one replay step: a shorter window used to be
  rounded up to one step while the report printed the window asked for (``--window 1e-9``
  said "restarted from the plan every 1e-09 s" of a replay restarted every 2 ms).  A longer
  window is rounded to the nearest whole number of steps (the default 0.1 s is not a
  multiple of every chosen step, e.g. 0.8737 ms), and the report prints the window used.

The largest t_f of a problem is bounded where problems are built
(:data:`lienewton.dynamics.build.MAX_T_F`), so that ``report`` refuses such a problem
before it solves it.
"""

from __future__ import annotations

import math

from lienewton.models.errors import LieNewtonError

MIN_TIMESTEP = 1e-6  # s
MAX_REPLAY_STEPS = 1_000_000  # steps of one replay at dt/2


WINDOW_RTOL = 1e-9  # a window this close below one step is one step (0.1/50 rounds)


class ReplayBoundError(LieNewtonError):
    """A replay would exceed a bound on its work (:data:`MIN_TIMESTEP`,
    :data:`MAX_REPLAY_STEPS`); the CLI prints it on one line with exit 2."""


class WindowError(ReplayBoundError):
    """A windowed replay's ``window`` that is not a time of at least one replay step
    (:func:`window_steps`); its message starts ``window: ``, which ``validate`` turns into
    ``--window: ``."""


def window_steps(window: float, dt: float, step: str = "replay step") -> int:
    """The whole number of steps of ``dt`` a window of ``window`` s restarts after: at least
    one step (within :data:`WINDOW_RTOL`), else refused; a longer window is rounded to the
    nearest whole number of steps (the report prints the window used).

    Args:
        window: s between restarts.  dt: the replay step, s.
        step: how ``dt`` was set, for the message ("replay step", "chosen replay step").
    Raises:
        WindowError: not a finite time, or shorter than one step.
    """
    if isinstance(window, bool) or not (isinstance(window, int | float)
                                        and math.isfinite(window) and window > 0):  # fmt: skip
        raise WindowError(f"window: got {window!r}, expected a finite time > 0 s")
    if window < dt * (1 - WINDOW_RTOL):
        raise WindowError(
            f"window: got {window:g} s, shorter than the {step} dt = {dt:g} s; expected a "
            f"window of at least one step, >= {dt:g} s (a longer one is rounded to a whole "
            "number of steps)"
        )
    return max(1, int(round(window / dt)))


def check_timestep(dt: float, what: str = "--timestep") -> float:
    """``dt`` is a finite replay step of at least :data:`MIN_TIMESTEP` s; returns it."""
    if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
        raise ReplayBoundError(f"{what}: got {dt!r}, expected a finite time > 0 s")
    if dt < MIN_TIMESTEP:
        raise ReplayBoundError(
            f"{what}: got {dt:g} s, expected a replay step of at least {MIN_TIMESTEP:g} s "
            "(lienewton's lower bound on the replay step)"
        )
    return float(dt)


def check_replay(t_f: float, dt: float, what: str = "--timestep",
                 stability: float | None = None) -> None:  # fmt: skip
    """The replays of a motion of ``t_f`` s at ``dt`` (and dt/2) stay within the bounds.

    Args:
        t_f: the motion's duration, s.
        dt: the replay step, s (the replay also runs at dt/2).
        what: the option or key that set ``dt``, for the message.
        stability: the model's stable RK4 step, s (``Stiffness.rk4_step``), or None: the
            message then does not suggest a longer step than the model allows.
    Raises:
        ReplayBoundError: dt below :data:`MIN_TIMESTEP`, above t_f, or 2·t_f/dt above
            :data:`MAX_REPLAY_STEPS`.
    """
    check_timestep(dt, what)
    if dt > t_f:
        raise ReplayBoundError(f"{what}: got {dt:g} s, expected a step at most t_f = {t_f:g} s")
    steps = 2.0 * t_f / dt
    if steps > MAX_REPLAY_STEPS:
        need = 2 * t_f / MAX_REPLAY_STEPS
        if stability is not None and need > stability:  # no step both stable and allowed
            fix = (f"the model's RK4 stability allows a step of at most {stability:.3g} s, so "
                   f"give a motion of at most {MAX_REPLAY_STEPS * stability / 2:.3g} s, or "
                   "--integrator implicitfast")  # fmt: skip
        else:
            fix = f"give a step of at least {need:.3g} s, or a shorter motion"
        raise ReplayBoundError(
            f"{what}: the replay of t_f = {t_f:g} s at dt/2 = {dt / 2:g} s takes {steps:.3g} "
            f"steps, expected at most {MAX_REPLAY_STEPS:.3g} (lienewton's bound on replay "
            f"work); {fix}"
        )
