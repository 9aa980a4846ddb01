"""Build a :class:`models.Model` from MJCF or URDF, through MuJoCo's own compiler.

MuJoCo compiles the file (defaults, ``fromto`` geoms, inertia from geoms,
``fullinertia``, URDF import, …) and the frozen model is read off
``mujoco.MjModel``, so the two engines see the same numbers.

Read from the compiled model:

* hinge and slide joints (``ref``, ``armature``, linear ``damping`` and ``stiffness``,
  ``springref``); ``range`` becomes a bound on the spline control points;
* actuators without activation dynamics (dyntype none), with a fixed gain and no or
  an affine bias (``<motor>``, ``<position>``, ``<velocity>``, ``<general>`` of that
  kind), on a joint or on a fixed tendon; ``forcerange`` and a joint's or tendon's
  ``actuatorfrcrange`` (folded into its single actuator's force range);
* fixed tendons (``<tendon><fixed>``: length = coef · q);
* equalities: ``connect`` and ``weld`` between bodies or between sites (converted to the
  body form of :class:`~models.model.Equality`), ``joint`` couplings and ``tendon``
  couplings of fixed tendons (:class:`~models.model.Coupling`); inactive ones
  (``active="false"``) are skipped;
* keyframes (by name).

Everything else that would change the dynamics is refused with a
:class:`~models.errors.ModelError` ``"<file>: <element>: <reason>; <fix>"``;
:func:`diagnose` lists every such element at once.  ``frictionloss`` is refused unless the
caller passes ``ignore=("frictionloss",)`` (:data:`IGNORABLE`).  Whatever the plan leaves out
on purpose is written, one line each, to ``Model.ignored`` (inactive equalities, ignored
frictionloss, tendon range limits, mesh geoms stripped from a URDF).

URDF files are read with ``mujoco.MjSpec.from_file``; mesh geoms whose files MuJoCo cannot
open (``package://`` paths, missing files, formats other than STL/OBJ/MSH) are removed with
their meshes before compiling: contacts are off in plan and replay, and inertia comes from
``<inertial>``.  :func:`compile_source` returns that same ``MjModel`` for the replay.

Not modelled, by design and without error: contacts (the optimiser plans
contact-free motions and the replay disables them) and joint-limit forces
(limits become bounds on the spline control points instead).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from dynamics.lie import Ad, exp_se3, inv_se3, quat_to_mat, spatial_inertia, transform
from models.errors import ModelError
from models.model import Actuator, Body, Coupling, Equality, Model, Tendon

# Things a caller may ask the loader to leave out of the plan (recorded in Model.ignored).
IGNORABLE = ("frictionloss",)

_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)
_CONNECT = int(mujoco.mjtEq.mjEQ_CONNECT)
_WELD = int(mujoco.mjtEq.mjEQ_WELD)
_EQ_JOINT = int(mujoco.mjtEq.mjEQ_JOINT)
_EQ_TENDON = int(mujoco.mjtEq.mjEQ_TENDON)
_OBJ_SITE = int(mujoco.mjtObj.mjOBJ_SITE)
_OBJ_BODY = int(mujoco.mjtObj.mjOBJ_BODY)
_TRN_JOINT = (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT))
_TRN_TENDON = int(mujoco.mjtTrn.mjTRN_TENDON)
_WRAP_JOINT = int(mujoco.mjtWrap.mjWRAP_JOINT)
_DSBL = mujoco.mjtDisableBit
# mesh formats MuJoCo reads itself
_MESH_SUFFIXES = (".stl", ".obj", ".msh")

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


@dataclass(frozen=True)
class _Compiled:
    m: mujoco.MjModel
    where: str
    source: str | None
    xml: str | None
    notes: tuple[str, ...]


def _check_ignore(ignore: Sequence[str], where: str) -> frozenset[str]:
    if isinstance(ignore, str):
        ignore = (ignore,)
    bad = [x for x in ignore if x not in IGNORABLE]
    if bad:
        raise ModelError(
            f"{where}: cannot ignore {bad}; the things that can be ignored are {list(IGNORABLE)}"
        )
    return frozenset(ignore)


def _is_urdf_text(text: str) -> bool:
    head = text.lstrip()
    if head.startswith("<?xml"):
        head = head[head.find("?>") + 2 :].lstrip()
    while head.startswith("<!--"):
        head = head[head.find("-->") + 3 :].lstrip()
    return head.startswith("<robot")


def _moves(body) -> bool:
    """True when a spec body or one of its ancestors has a joint."""
    while body is not None and body.name != "world":
        if len(body.joints):
            return True
        body = body.parent
    return False


def _strip_missing_meshes(spec: mujoco.MjSpec, where: str) -> list[str]:
    """Remove mesh geoms (and meshes) whose files MuJoCo cannot open; one note per removal.

    A URDF names meshes as ``package://`` URIs or relative paths for ROS to resolve; the
    plan needs neither collisions nor visuals, and inertia comes from ``<inertial>``.
    """
    base = Path(spec.modelfiledir or ".") / (spec.meshdir or "")
    missing: dict[str, str] = {}
    for mesh in spec.meshes:
        file = mesh.file or ""
        path = base / file
        if not file:
            continue  # a mesh given by vertices: MuJoCo compiles it
        if "://" in file or not path.is_file():
            missing[mesh.name] = "file not found"
        elif path.suffix.lower() not in _MESH_SUFFIXES:
            missing[mesh.name] = f"format {path.suffix} not read by MuJoCo"
    if not missing:
        return []
    from_geoms = spec.compiler.inertiafromgeom
    removed = 0
    for geom in list(spec.geoms):
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH and geom.meshname in missing:
            body = geom.parent
            # a moving body whose inertia MuJoCo would take from this geom
            if _moves(body) and (
                from_geoms == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE
                or (
                    from_geoms == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_AUTO
                    and not body.explicitinertial
                )
            ):
                raise ModelError(
                    f"{where}: <link> {body.name!r}: its inertia would come from mesh "
                    f"{geom.meshname!r}, which MuJoCo cannot open ({missing[geom.meshname]}); "
                    "give the link an <inertial>"
                )
            spec.delete(geom)
            removed += 1
    for mesh in list(spec.meshes):
        if mesh.name in missing:
            spec.delete(mesh)
    reasons = ", ".join(sorted(set(missing.values())))
    return [
        f"<mesh>: {len(missing)} mesh(es) MuJoCo cannot open ({reasons}) removed with their "
        f"{removed} geom(s): contacts are off and inertia comes from <inertial>"
    ]


def _one_line(e: Exception) -> str:
    return " ".join(str(e).split())


def _compile(source: str | os.PathLike) -> _Compiled:
    """Compile MJCF or URDF (path or text) as the loader reads it."""
    if isinstance(source, str) and source.lstrip().startswith("<"):
        where = "<MJCF string>"
        try:
            if _is_urdf_text(source):
                where = "<URDF string>"
                spec = mujoco.MjSpec.from_string(source)
                notes = _strip_missing_meshes(spec, where)
                m = spec.compile()
            else:
                m, notes = mujoco.MjModel.from_xml_string(source), []
        except ValueError as e:
            raise ModelError(f"{where}: MuJoCo could not parse the MJCF: {_one_line(e)}") from None
        return _Compiled(m, where, None, source, tuple(notes))
    path = Path(source)
    if not path.is_file():
        raise ModelError(f"{path}: MJCF file not found")
    try:
        if path.suffix.lower() == ".urdf":
            spec = mujoco.MjSpec.from_file(str(path))
            notes = _strip_missing_meshes(spec, str(path))
            m = spec.compile()
        else:
            m, notes = mujoco.MjModel.from_xml_path(str(path)), []
    except ValueError as e:
        kind = "URDF" if path.suffix.lower() == ".urdf" else "MJCF"
        raise ModelError(f"{path}: MuJoCo could not parse the {kind}: {_one_line(e)}") from None
    return _Compiled(m, str(path), str(path), None, tuple(notes))


def compile_source(source: str | os.PathLike, ignore: Sequence[str] = ()) -> mujoco.MjModel:
    """The ``MjModel`` exactly as :func:`load_mjcf` reads it, for the replay.

    URDF mesh stripping is included, and what ``ignore`` leaves out of the plan is turned
    off here too (``"frictionloss"`` sets MuJoCo's frictionloss disable flag), so that the
    replay integrates the dynamics the plan was made for.

    Args:
        source: path to an ``.xml`` or ``.urdf`` file, or the XML text itself.
        ignore: names from :data:`IGNORABLE`.
    Raises:
        ModelError: missing file, parse or compile error, or an unknown ``ignore`` value.
    """
    c = _compile(source)
    if "frictionloss" in _check_ignore(ignore, c.where):
        c.m.opt.disableflags |= int(_DSBL.mjDSBL_FRICTIONLOSS)
    return c.m


def load_mjcf(source: str | os.PathLike, ignore: Sequence[str] = ()) -> Model:
    """Load a model from an MJCF or URDF file path, or from MJCF/URDF text.

    Args:
        source: path to an ``.xml`` or ``.urdf`` file, or the XML text itself (any
            string whose first non-blank character is ``<``).
        ignore: things of the file to leave out of the plan, from :data:`IGNORABLE`
            (``"frictionloss"``); each one left out is recorded in ``Model.ignored``.
    Returns:
        The frozen model; q is MuJoCo's qpos (joint ``ref`` folded into M_k).
    Raises:
        ModelError: the file is missing, does not parse or compile, uses an element the
            core does not support (the first :func:`diagnose` finding), or ``ignore``
            names something not in :data:`IGNORABLE`.
    """
    c = _compile(source)
    return from_mjmodel(c.m, source=c.source, xml=c.xml, ignore=ignore, notes=c.notes)


def diagnose(source: str | os.PathLike, ignore: Sequence[str] = ()) -> list[Finding]:
    """Every element of the file that :func:`load_mjcf` refuses, each with a fix.

    Args:
        source: as for :func:`load_mjcf`.
        ignore: as for :func:`load_mjcf`.
    Returns:
        The findings in file order (joints, bodies, tendons, options, equalities,
        actuators); empty when the file loads.
    Raises:
        ModelError: the file is missing or does not compile (nothing to diagnose).
    """
    c = _compile(source)
    return _findings(c.m, _check_ignore(ignore, c.where))


def _name(m: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(m, obj, i) or ""


def _label(m: mujoco.MjModel, obj: mujoco.mjtObj, i: int, kind: str) -> str:
    name = _name(m, obj, i)
    return f"{kind} {name!r}" if name else f"{kind} #{i}"


def _enum_name(enum, value: int, prefix: str) -> str:
    return enum(int(value)).name.removeprefix(prefix).lower()


def _tendon_is_fixed(m: mujoco.MjModel, t: int) -> bool:
    adr, num = int(m.tendon_adr[t]), int(m.tendon_num[t])
    return bool(np.all(m.wrap_type[adr : adr + num] == _WRAP_JOINT))


def _friction_active(m: mujoco.MjModel) -> bool:
    return not int(m.opt.disableflags) & int(_DSBL.mjDSBL_FRICTIONLOSS)


def _findings(m: mujoco.MjModel, ignore: frozenset[str]) -> list[Finding]:
    """Every element of the compiled model that the core would get wrong."""
    out: list[Finding] = []

    def add(element: str, reason: str, fix: str) -> None:
        out.append(Finding(element, reason, fix))

    joint = lambda j: _label(m, mujoco.mjtObj.mjOBJ_JOINT, j, "<joint>")  # noqa: E731
    friction = _friction_active(m) and "frictionloss" not in ignore
    for j in range(m.njnt):
        kind = int(m.jnt_type[j])
        if kind not in (_HINGE, _SLIDE):
            name = _enum_name(mujoco.mjtJoint, kind, "mjJNT_")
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
                _label(m, mujoco.mjtObj.mjOBJ_BODY, b, "<body>"),
                f"gravcomp={m.body_gravcomp[b]:g} is not supported",
                'set gravcomp="0"',
            )
    for t in range(m.ntendon):
        label = _label(m, mujoco.mjtObj.mjOBJ_TENDON, t, "<tendon>")
        if not _tendon_is_fixed(m, t):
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
    if m.opt.density != 0 or m.opt.viscosity != 0:
        add(
            "<option>",
            "fluid forces (density or viscosity > 0) are not supported",
            'set density="0" viscosity="0"',
        )
    if m.nu and int(m.opt.disableflags) & int(_DSBL.mjDSBL_ACTUATION):
        add(
            "<option>",
            "actuation is disabled, so the actuators exert no force",
            'remove <flag actuation="disable"/> or the actuators',
        )
    for e in range(m.neq):
        label = _label(m, mujoco.mjtObj.mjOBJ_EQUALITY, e, "<equality>")
        kind = int(m.eq_type[e])
        if kind not in (_CONNECT, _WELD, _EQ_JOINT, _EQ_TENDON):
            name = _enum_name(mujoco.mjtEq, kind, "mjEQ_")
            add(
                f"{label} <{name}>",
                "only <connect>, <weld>, <joint> and <tendon> equalities are supported",
                "replace it by a <connect> or <weld>" if name == "distance" else "remove it",
            )
        elif kind in (_CONNECT, _WELD) and int(m.eq_objtype[e]) not in (_OBJ_BODY, _OBJ_SITE):
            add(label, "expected bodies or sites", "give body1/body2 or site1/site2")
        elif kind == _EQ_TENDON:
            for t in (int(m.eq_obj1id[e]), int(m.eq_obj2id[e])):
                if t >= 0 and not _tendon_is_fixed(m, t):
                    add(
                        label,
                        f"couples the spatial tendon "
                        f"{_name(m, mujoco.mjtObj.mjOBJ_TENDON, t)!r}; only fixed tendons",
                        "use a fixed tendon or a joint equality",
                    )
    for a in range(m.nu):
        label = _label(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a, "<actuator>")
        trn = int(m.actuator_trntype[a])
        if trn == _TRN_TENDON:
            t = int(m.actuator_trnid[a, 0])
            if not _tendon_is_fixed(m, t):
                add(
                    label,
                    f"drives the spatial tendon {_name(m, mujoco.mjtObj.mjOBJ_TENDON, t)!r}",
                    "use a fixed tendon or a joint transmission",
                )
        elif trn not in _TRN_JOINT:
            add(
                label,
                f"{_enum_name(mujoco.mjtTrn, trn, 'mjTRN_')} transmissions are not supported",
                "use a joint or fixed-tendon transmission",
            )
        if int(m.actuator_dyntype[a]) != int(mujoco.mjtDyn.mjDYN_NONE) or m.actuator_actnum[a]:
            add(
                label,
                "activation dynamics are not supported: the plan optimises the force directly",
                "use dyntype none (no timeconst, filter, integrator or muscle)",
            )
        if int(m.actuator_gaintype[a]) != int(mujoco.mjtGain.mjGAIN_FIXED):
            name = _enum_name(mujoco.mjtGain, m.actuator_gaintype[a], "mjGAIN_")
            add(label, f"gaintype {name!r} is not supported", "use gaintype fixed")
        if int(m.actuator_biastype[a]) not in (
            int(mujoco.mjtBias.mjBIAS_NONE),
            int(mujoco.mjtBias.mjBIAS_AFFINE),
        ):
            name = _enum_name(mujoco.mjtBias, m.actuator_biastype[a], "mjBIAS_")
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
        if m.jnt_actfrclimited[j] and _drivers(m, _TRN_JOINT, j) > 1:
            add(
                joint(j),
                "actuatorfrcrange limits the sum of several actuators' forces",
                "give each actuator a forcerange instead",
            )
    for t in range(m.ntendon):
        if m.tendon_actfrclimited[t] and _drivers(m, (_TRN_TENDON,), t) > 1:
            add(
                _label(m, mujoco.mjtObj.mjOBJ_TENDON, t, "<tendon>"),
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


def _raise_first(m: mujoco.MjModel, where: str, ignore: frozenset[str]) -> None:
    found = _findings(m, ignore)
    if found:
        raise ModelError(found[0].message(where))


def _site_pose(m: mujoco.MjModel, s: int) -> tuple[int, np.ndarray]:
    """The site's body and its (4, 4) pose in that body's frame."""
    return int(m.site_bodyid[s]), transform(quat_to_mat(m.site_quat[s]), m.site_pos[s])


def _equality(m: mujoco.MjModel, e: int) -> Equality:
    """A connect or weld in the body form (sites become points and frames on their bodies)."""
    data = np.asarray(m.eq_data[e], dtype=float)
    name = _name(m, mujoco.mjtObj.mjOBJ_EQUALITY, e)
    kind = "connect" if int(m.eq_type[e]) == _CONNECT else "weld"
    o1, o2 = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
    if int(m.eq_objtype[e]) == _OBJ_SITE:
        b1, T1 = _site_pose(m, o1)
        b2, T2 = _site_pose(m, o2)
        a1, a2 = T1[:3, 3], T2[:3, 3]
        # MuJoCo's site weld holds the two site frames together: R₁R_s1 = R₂R_s2, so
        # body2 sits at R_rel = R_s1 R_s2ᵀ in body1 and site2's target is site1's point
        rel = np.eye(4)
        if kind == "weld":
            rel = transform(T1[:3, :3] @ T2[:3, :3].T, a1)
    elif kind == "connect":
        b1, b2, a1, a2, rel = o1, o2, data[0:3], data[3:6], np.eye(4)
    else:
        b1, b2, a1, a2 = o1, o2, data[0:3], data[0:3]
        rel = transform(quat_to_mat(data[6:10]), data[3:6])
    return Equality(
        name,
        kind,
        b1,
        b2,
        np.array(a1),
        np.array(a2),
        rel,
        bool(m.eq_active0[e]),
        np.array(m.eq_solref[e], dtype=float),
    )


def _tendon_coef(m: mujoco.MjModel, t: int) -> np.ndarray:
    """(n,) coefficients of a fixed tendon (joint index = dof index for hinges and slides)."""
    coef = np.zeros(m.njnt)
    adr, num = int(m.tendon_adr[t]), int(m.tendon_num[t])
    for w in range(adr, adr + num):
        coef[int(m.wrap_objid[w])] += m.wrap_prm[w]
    return coef


def _coupling(m: mujoco.MjModel, e: int) -> Coupling:
    """A joint or fixed-tendon equality: a·q − a0 = Σ poly_i (b·q − b0)^i, as MuJoCo's."""
    n = m.njnt
    o1, o2 = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
    if int(m.eq_type[e]) == _EQ_JOINT:
        kind, obj = "joint", mujoco.mjtObj.mjOBJ_JOINT

        def form(j: int) -> tuple[np.ndarray, float]:
            return np.eye(n)[j], float(m.qpos0[m.jnt_qposadr[j]])
    else:
        kind, obj = "tendon", mujoco.mjtObj.mjOBJ_TENDON

        def form(t: int) -> tuple[np.ndarray, float]:
            return _tendon_coef(m, t), float(m.tendon_length0[t])

    a, a0 = form(o1)
    b, b0 = form(o2) if o2 >= 0 else (np.zeros(n), 0.0)
    return Coupling(
        _name(m, mujoco.mjtObj.mjOBJ_EQUALITY, e),
        kind,
        a,
        a0,
        b,
        b0,
        np.array(m.eq_data[e, :5], dtype=float),
        _name(m, obj, o1),
        _name(m, obj, o2) if o2 >= 0 else "",
        bool(m.eq_active0[e]),
        np.array(m.eq_solref[e], dtype=float),
    )


def _actuator(m: mujoco.MjModel, a: int, tendons: Sequence[Tendon]) -> Actuator:
    """A joint or fixed-tendon actuator with fixed gain and no or affine bias."""
    n = m.njnt
    gear, gain = float(m.actuator_gear[a, 0]), float(m.actuator_gainprm[a, 0])
    obj = int(m.actuator_trnid[a, 0])
    inf = np.array([-np.inf, np.inf])
    if int(m.actuator_trntype[a]) == _TRN_TENDON:
        joint, tendon, moment = -1, tendons[obj].name, gear * tendons[obj].coef
        outer = m.tendon_actfrcrange[obj] if m.tendon_actfrclimited[obj] else inf
    else:
        joint, tendon, moment = obj, "", gear * np.eye(n)[obj]
        outer = m.jnt_actfrcrange[obj] if m.jnt_actfrclimited[obj] else inf
    bias = np.zeros(3)
    if int(m.actuator_biastype[a]) == int(mujoco.mjtBias.mjBIAS_AFFINE):
        bias = np.array(m.actuator_biasprm[a, :3], dtype=float)
    if not np.any(bias):
        kind = "motor"
    elif np.array_equal(bias, [0.0, -gain, 0.0]):
        kind = "position"
    elif np.array_equal(bias, [0.0, 0.0, -gain]):
        kind = "velocity"
    else:
        kind = "general"
    force = np.array(m.actuator_forcerange[a]) if m.actuator_forcelimited[a] else inf.copy()
    # the joint's (tendon's) actuatorfrcrange clamps gear · f of its single actuator
    lo, hi = sorted(outer / gear)
    force = np.array([max(force[0], lo), min(force[1], hi)])
    clamp = not int(m.opt.disableflags) & int(_DSBL.mjDSBL_CLAMPCTRL)
    ctrl = np.array(m.actuator_ctrlrange[a]) if m.actuator_ctrllimited[a] and clamp else inf
    return Actuator(
        _name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a),
        joint,
        gear,
        np.array(ctrl, dtype=float),
        moment=moment,
        gain=gain,
        bias=bias,
        forcerange=force,
        kind=kind,
        tendon=tendon,
    )


def from_mjmodel(
    m: mujoco.MjModel,
    source: str | None = None,
    xml: str | None = None,
    ignore: Sequence[str] = (),
    notes: Sequence[str] = (),
) -> Model:
    """Build the frozen model from a compiled ``mujoco.MjModel``.

    Use this with ``mujoco.MjSpec`` to build models in Python:
    ``from_mjmodel(spec.compile())``.

    Args:
        m: compiled MuJoCo model.
        source: file it came from, for messages.
        xml: its MJCF text, kept on the model when there is no file.
        ignore: as for :func:`load_mjcf`.
        notes: lines to put first in ``Model.ignored`` (what compiling left out).
    Returns:
        The frozen model, joint frames in MuJoCo's joint order.
    Raises:
        ModelError: the first :func:`diagnose` finding, or an unknown ``ignore`` value.
    """
    where = source or "<MJCF string>"
    ignored_set = _check_ignore(ignore, where)
    _raise_first(m, where, ignored_set)
    disabled = int(m.opt.disableflags)
    ignored = list(notes)
    n = m.njnt
    names = [_name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}" for j in range(n)]
    types, parent, screw, home = [], [], [], []
    inertia = np.zeros((n, 6, 6))
    body_frame = np.full(m.nbody, -1)
    body_offset = np.tile(np.eye(4), (m.nbody, 1, 1))
    for b in range(1, m.nbody):
        pb = int(m.body_parentid[b])
        frame = int(body_frame[pb])
        pre = body_offset[pb] @ transform(quat_to_mat(m.body_quat[b]), m.body_pos[b])
        for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b] + m.body_jntnum[b])):
            if j != len(types):  # MuJoCo numbers joints in body order; we rely on it
                raise ModelError(f"{where}: unexpected joint order at {names[j]!r}")
            axis = np.asarray(m.jnt_axis[j], dtype=float)
            axis = axis / np.linalg.norm(axis)
            if int(m.jnt_type[j]) == _HINGE:
                S = np.concatenate([axis, np.cross(m.jnt_pos[j], axis)])
                types.append("hinge")
            else:
                S = np.concatenate([np.zeros(3), axis])
                types.append("slide")
            ref = m.qpos0[m.jnt_qposadr[j]]
            # f = M exp(S q) with M = T exp(-S ref) reproduces MuJoCo's exp(S (q - ref)).
            home.append(pre @ exp_se3(S, -ref))
            screw.append(S)
            parent.append(frame)
            frame, pre = j, np.eye(4)
        body_frame[b], body_offset[b] = frame, pre
        if frame >= 0 and m.body_mass[b] > 0:
            Ri = quat_to_mat(m.body_iquat[b])
            J_body = spatial_inertia(
                m.body_mass[b], m.body_ipos[b], Ri @ np.diag(m.body_inertia[b]) @ Ri.T
            )
            X = Ad(inv_se3(pre))  # twist in the joint frame -> twist in the body frame
            inertia[frame] += X.T @ J_body @ X

    dof = m.jnt_dofadr[:n]
    qadr = m.jnt_qposadr[:n]
    damping = np.array(m.dof_damping[dof], dtype=float)
    stiffness = np.array(m.jnt_stiffness[:n], dtype=float)
    if disabled & mujoco.mjtDisableBit.mjDSBL_DAMPER:
        damping[:] = 0
    if disabled & mujoco.mjtDisableBit.mjDSBL_SPRING:
        stiffness[:] = 0
    gravity = (
        np.zeros(3) if disabled & mujoco.mjtDisableBit.mjDSBL_GRAVITY else np.array(m.opt.gravity)
    )

    bodies = tuple(
        Body(_name(m, mujoco.mjtObj.mjOBJ_BODY, b), int(body_frame[b]), body_offset[b].copy())
        for b in range(m.nbody)
    )
    tendons = tuple(
        Tendon(
            _name(m, mujoco.mjtObj.mjOBJ_TENDON, t),
            _tendon_coef(m, t),
            float(m.tendon_length0[t]),
        )
        for t in range(m.ntendon)
    )
    for t in range(m.ntendon):
        if m.tendon_limited[t]:
            ignored.append(
                f"<tendon> {tendons[t].name!r}: range {m.tendon_range[t].tolist()} is not "
                "enforced (limits are not modelled, as for joints)"
            )
    if "frictionloss" in ignored_set and _friction_active(m):
        lost = [
            f"{names[j]}={m.dof_frictionloss[m.jnt_dofadr[j]]:g}"
            for j in range(n)
            if m.dof_frictionloss[m.jnt_dofadr[j]] != 0
        ] + [
            f"tendon {tendons[t].name}={m.tendon_frictionloss[t]:g}"
            for t in range(m.ntendon)
            if m.tendon_frictionloss[t] != 0
        ]
        if lost:
            ignored.append(f"frictionloss left out (ignore): {', '.join(lost)}")
    equalities, couplings = [], []
    equality_off = bool(disabled & (int(_DSBL.mjDSBL_EQUALITY) | int(_DSBL.mjDSBL_CONSTRAINT)))
    for e in range(m.neq):
        kind = int(m.eq_type[e])
        label = _label(m, mujoco.mjtObj.mjOBJ_EQUALITY, e, "<equality>")
        name = _enum_name(mujoco.mjtEq, kind, "mjEQ_")
        if equality_off:
            ignored.append(f"{label} ({name}) is disabled by <option><flag>: skipped")
        elif not m.eq_active0[e]:
            ignored.append(f'{label} ({name}) is inactive (active="false"): skipped')
        elif kind in (_CONNECT, _WELD):
            equalities.append(_equality(m, e))
        else:
            couplings.append(_coupling(m, e))
    actuators = tuple(_actuator(m, a, tendons) for a in range(m.nu))
    keyframes = tuple(
        (_name(m, mujoco.mjtObj.mjOBJ_KEY, k) or f"key{k}", np.array(m.key_qpos[k, qadr]))
        for k in range(m.nkey)
    )
    model_name = _name(m, mujoco.mjtObj.mjOBJ_MODEL, 0) or (
        Path(source).stem if source else "model"
    )
    return Model(
        joint_names=tuple(names),
        joint_types=tuple(types),
        parent=np.array(parent, dtype=np.int64).reshape(n),
        screw=np.array(screw).reshape(n, 6),
        home=np.array(home).reshape(n, 4, 4),
        inertia=inertia,
        armature=np.array(m.dof_armature[dof], dtype=float),
        damping=damping,
        stiffness=stiffness,
        springref=np.array(m.qpos_spring[qadr], dtype=float),
        gravity=gravity,
        qpos0=np.array(m.qpos0[qadr], dtype=float),
        range=np.array(m.jnt_range[:n], dtype=float).reshape(n, 2),
        limited=np.array(m.jnt_limited[:n], dtype=bool),
        bodies=bodies,
        equalities=tuple(equalities),
        actuators=actuators,
        tendons=tendons,
        couplings=tuple(couplings),
        ignored=tuple(ignored),
        keyframes=keyframes,
        name=model_name,
        source=source,
        xml=xml,
    )
