"""What the MJCF/URDF loader refuses: one :class:`Finding` per element, each with a fix.

:func:`findings` walks a compiled ``mujoco.MjModel`` and lists every element that would
change the dynamics but that the core does not model (ball and free joints, spatial
tendons, activation dynamics, fluid forces, ...); the loader raises the first one
(:func:`raise_first`) and ``lienewton.models.mjcf.diagnose`` returns them all.  Also here:
the MuJoCo enum values and name helpers that the loader shares with this check, and
:data:`IGNORABLE`, what a caller may ask the loader to leave out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from lienewton.models.errors import ModelError

# Things a caller may ask the loader to leave out of the plan (recorded in Model.ignored).
IGNORABLE = ("frictionloss",)

HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)
CONNECT = int(mujoco.mjtEq.mjEQ_CONNECT)
WELD = int(mujoco.mjtEq.mjEQ_WELD)
EQ_JOINT = int(mujoco.mjtEq.mjEQ_JOINT)
EQ_TENDON = int(mujoco.mjtEq.mjEQ_TENDON)
OBJ_SITE = int(mujoco.mjtObj.mjOBJ_SITE)
OBJ_BODY = int(mujoco.mjtObj.mjOBJ_BODY)
TRN_JOINT = (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT))
TRN_TENDON = int(mujoco.mjtTrn.mjTRN_TENDON)
WRAP_JOINT = int(mujoco.mjtWrap.mjWRAP_JOINT)
DSBL = mujoco.mjtDisableBit

_FRICTION_FIX = (
    'set <option><flag frictionloss="disable"/></option> in the MJCF, or '
    'ignore = ["frictionloss"] in the problem\'s TOML file'
)


@dataclass(frozen=True)
class Finding:
    """One element of a model file that the loader refuses.

    Attributes:
        element: the element, e.g. ``"<joint> 'shoulder'"``.
        reason: why it is refused.
        fix: what to change so that the file loads.
    """

    element: str
    reason: str
    fix: str

    def message(self, where: str) -> str:
        """The one-line error text: ``"<where>: <element>: <reason>; <fix>"``."""
        return f"{where}: {self.element}: {self.reason}; {self.fix}"


def check_ignore(ignore: Sequence[str], where: str) -> frozenset[str]:
    if isinstance(ignore, str):
        ignore = (ignore,)
    bad = [x for x in ignore if x not in IGNORABLE]
    if bad:
        raise ModelError(
            f"{where}: cannot ignore {bad}; the things that can be ignored are {list(IGNORABLE)}"
        )
    return frozenset(ignore)


def mj_name(m: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(m, obj, i) or ""


def mj_label(m: mujoco.MjModel, obj: mujoco.mjtObj, i: int, kind: str) -> str:
    name = mj_name(m, obj, i)
    return f"{kind} {name!r}" if name else f"{kind} #{i}"


def enum_name(enum, value: int, prefix: str) -> str:
    return enum(int(value)).name.removeprefix(prefix).lower()


def tendon_is_fixed(m: mujoco.MjModel, t: int) -> bool:
    adr, num = int(m.tendon_adr[t]), int(m.tendon_num[t])
    return bool(np.all(m.wrap_type[adr : adr + num] == WRAP_JOINT))


def friction_active(m: mujoco.MjModel) -> bool:
    return not int(m.opt.disableflags) & int(DSBL.mjDSBL_FRICTIONLOSS)


def findings(m: mujoco.MjModel, ignore: frozenset[str]) -> list[Finding]:
    """Every element of the compiled model that the core would get wrong."""
    out: list[Finding] = []

    def add(element: str, reason: str, fix: str) -> None:
        out.append(Finding(element, reason, fix))

    joint = lambda j: mj_label(m, mujoco.mjtObj.mjOBJ_JOINT, j, "<joint>")  # noqa: E731
    friction = friction_active(m) and "frictionloss" not in ignore
    for j in range(m.njnt):
        kind = int(m.jnt_type[j])
        if kind not in (HINGE, SLIDE):
            name = enum_name(mujoco.mjtJoint, kind, "mjJNT_")
            fix = (
                "model it as three hinges with intersecting axes"
                if name == "ball"
                else "fix the base (remove the free joint) or model it as three slides and "
                "three hinges"
            )
            add(joint(j), f"type {name!r} is not supported; expected 'hinge' or 'slide'", fix)
            continue
        if np.any(m.jnt_stiffnesspoly[j] != 0):
            add(joint(j), "nonlinear stiffness is not supported", "use a linear stiffness only")
        if m.jnt_plasticadr[j] >= 0 or np.any(m.jnt_springyield[j] != 0):
            add(joint(j), "spring plasticity is not supported", "remove the spring's yield")
        if m.jnt_actgravcomp[j]:
            add(
                joint(j),
                "actuatorgravcomp is not supported",
                'remove actuatorgravcomp="true" (gravity is part of the inverse dynamics)',
            )
        if m.jnt_limited[j] and not np.all(np.isfinite(m.jnt_range[j])):
            add(
                joint(j),
                f"range {m.jnt_range[j].tolist()} is not finite",
                'give two finite numbers, or limited="false"',
            )
        d = int(m.jnt_dofadr[j])
        if m.dof_frictionloss[d] != 0 and friction:
            add(joint(j), f"frictionloss={m.dof_frictionloss[d]:g} is not supported", _FRICTION_FIX)
        if np.any(m.dof_dampingpoly[d] != 0):
            add(joint(j), "nonlinear damping is not supported", "use a linear damping only")
    for b in range(m.nbody):
        if m.body_gravcomp[b] != 0:
            add(
                mj_label(m, mujoco.mjtObj.mjOBJ_BODY, b, "<body>"),
                f"gravcomp={m.body_gravcomp[b]:g} is not supported",
                'set gravcomp="0"',
            )
    for t in range(m.ntendon):
        label = mj_label(m, mujoco.mjtObj.mjOBJ_TENDON, t, "<tendon>")
        if not tendon_is_fixed(m, t):
            add(
                label,
                "spatial tendons are not supported; only <fixed> tendons",
                "use a fixed tendon or a joint transmission",
            )
            continue
        for attr, value in (
            ("stiffness", m.tendon_stiffness[t]),
            ("damping", m.tendon_damping[t]),
            ("armature", m.tendon_armature[t]),
        ):
            if value != 0:
                add(label, f"{attr}={value:g} is not supported", f'set {attr}="0"')
        if np.any(m.tendon_stiffnesspoly[t] != 0) or np.any(m.tendon_dampingpoly[t] != 0):
            add(label, "nonlinear stiffness or damping is not supported", "remove them")
        if m.tendon_plasticadr[t] >= 0 or np.any(m.tendon_springyield[t] != 0):
            add(label, "spring plasticity is not supported", "remove the spring's yield")
        if m.tendon_frictionloss[t] != 0 and friction:
            add(label, f"frictionloss={m.tendon_frictionloss[t]:g} is not supported", _FRICTION_FIX)
    if m.nflex:
        add("<flex>", "flexible bodies are not supported", "remove the flex")
    if m.nplugin:
        add("<plugin>", "engine plugins are not supported", "remove the plugin")
    fluid = {"density": float(m.opt.density), "viscosity": float(m.opt.viscosity)}
    for attr, value in fluid.items():
        if not np.isfinite(value):  # MuJoCo compiles "nan" and "inf" as given
            what = "not a number (NaN)" if np.isnan(value) else "infinite"
            add("<option>", f"{attr}={value:g} is {what}, and fluid forces are not supported",
                f'set {attr}="0"')  # fmt: skip
    if all(np.isfinite(v) for v in fluid.values()) and any(v != 0 for v in fluid.values()):
        given = ", ".join(f"{k}={v:g}" for k, v in fluid.items() if v != 0)
        add(
            "<option>",
            f"fluid forces ({given}) are not supported",
            'set density="0" viscosity="0"',
        )
    if m.nu and int(m.opt.disableflags) & int(DSBL.mjDSBL_ACTUATION):
        add(
            "<option>",
            "actuation is disabled, so the actuators exert no force",
            'remove <flag actuation="disable"/> or the actuators',
        )
    for e in range(m.neq):
        label = mj_label(m, mujoco.mjtObj.mjOBJ_EQUALITY, e, "<equality>")
        kind = int(m.eq_type[e])
        if kind not in (CONNECT, WELD, EQ_JOINT, EQ_TENDON):
            name = enum_name(mujoco.mjtEq, kind, "mjEQ_")
            add(
                f"{label} <{name}>",
                "only <connect>, <weld>, <joint> and <tendon> equalities are supported",
                "replace it by a <connect> or <weld>" if name == "distance" else "remove it",
            )
        elif kind in (CONNECT, WELD) and int(m.eq_objtype[e]) not in (OBJ_BODY, OBJ_SITE):
            add(label, "expected bodies or sites", "give body1/body2 or site1/site2")
        elif kind == EQ_TENDON:
            for t in (int(m.eq_obj1id[e]), int(m.eq_obj2id[e])):
                if t >= 0 and not tendon_is_fixed(m, t):
                    add(
                        label,
                        f"couples the spatial tendon "
                        f"{mj_name(m, mujoco.mjtObj.mjOBJ_TENDON, t)!r}; only fixed tendons",
                        "use a fixed tendon or a joint equality",
                    )
    for a in range(m.nu):
        label = mj_label(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a, "<actuator>")
        trn = int(m.actuator_trntype[a])
        if trn == TRN_TENDON:
            t = int(m.actuator_trnid[a, 0])
            if not tendon_is_fixed(m, t):
                add(
                    label,
                    f"drives the spatial tendon {mj_name(m, mujoco.mjtObj.mjOBJ_TENDON, t)!r}",
                    "use a fixed tendon or a joint transmission",
                )
        elif trn not in TRN_JOINT:
            add(
                label,
                f"{enum_name(mujoco.mjtTrn, trn, 'mjTRN_')} transmissions are not supported",
                "use a joint or fixed-tendon transmission",
            )
        if int(m.actuator_dyntype[a]) != int(mujoco.mjtDyn.mjDYN_NONE) or m.actuator_actnum[a]:
            add(
                label,
                "activation dynamics are not supported: the plan optimises the force directly",
                "use dyntype none (no timeconst, filter, integrator or muscle)",
            )
        if int(m.actuator_gaintype[a]) != int(mujoco.mjtGain.mjGAIN_FIXED):
            name = enum_name(mujoco.mjtGain, m.actuator_gaintype[a], "mjGAIN_")
            add(label, f"gaintype {name!r} is not supported", "use gaintype fixed")
        if int(m.actuator_biastype[a]) not in (
            int(mujoco.mjtBias.mjBIAS_NONE),
            int(mujoco.mjtBias.mjBIAS_AFFINE),
        ):
            name = enum_name(mujoco.mjtBias, m.actuator_biastype[a], "mjBIAS_")
            add(label, f"biastype {name!r} is not supported", "use biastype none or affine")
        if np.any(m.actuator_gear[a, 1:] != 0):
            add(
                label,
                "gear has non-zero entries beyond the first",
                "a joint or tendon transmission uses gear[0] only",
            )
        scale = m.actuator_gear[a, 0] * m.actuator_gainprm[a, 0]
        if not (np.isfinite(scale) and scale != 0):
            add(label, f"gear × gain = {scale:g}", "give a finite, non-zero gear and gain")
        if np.any(m.actuator_damping[a] != 0) or np.any(m.actuator_armature[a] != 0):
            add(
                label,
                "actuator damping or armature is not supported",
                "put them on the joint",
            )
        if np.any(m.actuator_dampingpoly[a] != 0) or m.actuator_delay[a] != 0:
            add(label, "actuator delay or nonlinear damping is not supported", "remove them")
        if m.actuator_ctrlnum[a] != 1:
            add(label, f"{m.actuator_ctrlnum[a]} controls per actuator", "use one control")
    # a joint's or tendon's actuatorfrcrange clamps the sum of its actuators' forces; it is
    # folded into the force range of a single actuator only
    for j in range(m.njnt):
        if m.jnt_actfrclimited[j] and _drivers(m, TRN_JOINT, j) > 1:
            add(
                joint(j),
                "actuatorfrcrange limits the sum of several actuators' forces",
                "give each actuator a forcerange instead",
            )
    for t in range(m.ntendon):
        if m.tendon_actfrclimited[t] and _drivers(m, (TRN_TENDON,), t) > 1:
            add(
                mj_label(m, mujoco.mjtObj.mjOBJ_TENDON, t, "<tendon>"),
                "actuatorfrcrange limits the sum of several actuators' forces",
                "give each actuator a forcerange instead",
            )
    return out


def _drivers(m: mujoco.MjModel, trntypes: tuple[int, ...], obj: int) -> int:
    """How many actuators transmit through joint/tendon ``obj``."""
    return sum(
        1
        for a in range(m.nu)
        if int(m.actuator_trntype[a]) in trntypes and int(m.actuator_trnid[a, 0]) == obj
    )


def raise_first(m: mujoco.MjModel, where: str, ignore: frozenset[str]) -> None:
    found = findings(m, ignore)
    if found:
        raise ModelError(found[0].message(where))
