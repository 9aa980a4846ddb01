"""Serial chains of any length, for the benchmarks' scaling curves and the tests.

A chain here is generic on purpose: every link offset in all three directions, axes
cycling z, y, x, y, its centre of mass off the joint axis and a full inertia, so that no
term of the dynamics vanishes by symmetry and timings do not profit from zeros.
"""

from __future__ import annotations

import numpy as np


def _fmt(x) -> str:
    return " ".join(repr(float(v)) for v in np.atleast_1d(x))


def chain_xml(n: int = 7, gravity: bool = True, passive: bool = True) -> str:
    """A hand-written spatial serial chain of ``n`` hinge joints.

    Axes cycle z, y, x, y, z, y, x...; every link is offset in all three
    directions and its COM is off the joint axis, so no term vanishes by
    symmetry.  Inertias are full (off-diagonal terms) and well conditioned.
    With ``passive`` the joints carry armature, damping and a spring.
    """
    axes = [(0, 0, 1), (0, 1, 0), (1, 0, 0), (0, 1, 0)]
    body_open = []
    for k in range(n):
        ax = axes[k % len(axes)]
        pos = (0.0, 0.0, 0.0) if k == 0 else (0.02 * ((k % 3) - 1), 0.01 * (k % 2), 0.25 - 0.01 * k)
        m = 3.0 - 0.3 * k if k < 9 else 0.3
        com = (0.01 * ((k + 1) % 3), -0.015 * (k % 2), 0.1)
        ixx, iyy, izz = m * 0.012, m * 0.011, m * 0.004
        ixy, ixz, iyz = m * 0.0005, -m * 0.0003, m * 0.0002
        extra = ""
        if passive:
            extra = (
                f' armature="{0.1 / (k + 1)!r}" damping="{0.5 / (k + 1)!r}"'
                f' stiffness="{0.2 * (k % 2)!r}" springref="{0.1 * k!r}"'
            )
        body_open.append(
            f'<body name="link{k + 1}" pos="{_fmt(pos)}" quat="1 0 0 0">\n'
            f'  <inertial pos="{_fmt(com)}" mass="{m!r}" '
            f'fullinertia="{ixx!r} {iyy!r} {izz!r} {ixy!r} {ixz!r} {iyz!r}"/>\n'
            f'  <joint name="joint{k + 1}" type="hinge" axis="{_fmt(ax)}" pos="0 0 0"{extra}/>'
        )
    grav = "" if gravity else ' gravity="0 0 0"'
    inner = "\n".join(body_open) + "\n" + "</body>\n" * n
    return (
        f'<mujoco model="chain{n}">\n'
        '  <compiler angle="radian"/>\n'
        f'  <option{grav}>\n    <flag contact="disable" limit="disable"/>\n  </option>\n'
        "  <worldbody>\n" + inner + "  </worldbody>\n</mujoco>\n"
    )
