"""Build a :class:`lienewton.models.Model` from MJCF or URDF, through MuJoCo's own compiler.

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
* keyframes (by name);
* sites (name, body, pose), located on the joint-frame tree as bodies are
  (:class:`~models.model.Site`).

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

Modules: compiling (and URDF mesh stripping) is :mod:`lienewton.models.mjcf_compile`, the
checks of the file's numbers and size (URDF ``<mimic>`` and ``<limit>``, finiteness and
order of every compiled number, at most 500 joints) :mod:`lienewton.models.mjcf_check`, the
list of refused elements :mod:`lienewton.models.mjcf_diagnose`; this module reads the
compiled model into a :class:`~lienewton.models.model.Model` (a model without joints is
refused here).  :func:`load_compiled` and :func:`diagnose_compiled` reuse one compile.

In-memory models (``Problem.create`` with a ``mujoco.MjSpec`` or ``MjModel``) arrive as
MuJoCo's binary model (MJB bytes, exact): :func:`load_binary` reads one, with the same
size and number checks, and :func:`compile_binary` gives the replay its ``MjModel``.

Not modelled, by design and without error: contacts (the optimiser plans
contact-free motions and the replay disables them) and joint-limit forces
(limits become bounds on the spline control points instead).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from xml.etree import ElementTree

import mujoco
import numpy as np

from lienewton.models.errors import ModelError
from lienewton.models.mjcf_check import _float, check_numbers, check_size
from lienewton.models.mjcf_compile import Compiled, _is_urdf_text, compile_model
from lienewton.models.mjcf_diagnose import (
    CONNECT,
    DSBL,
    EQ_JOINT,
    HINGE,
    IGNORABLE,
    OBJ_SITE,
    TRN_TENDON,
    WELD,
    Finding,
    check_ignore,
    enum_name,
    findings,
    friction_active,
    mj_label,
    mj_name,
    raise_first,
)
from lienewton.models.model import Actuator, Body, Coupling, Equality, Model, Site, Tendon
from lienewton.models.spatial import Ad, exp_se3, inv_se3, quat_to_mat, spatial_inertia, transform

# Callers import these from here (``lienewton.models.mjcf.diagnose`` and so on).
__all__ = ["IGNORABLE", "Finding", "compile_binary", "compile_source", "diagnose",
           "diagnose_compiled", "from_mjmodel", "load_binary", "load_compiled", "load_mjcf"]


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
    c = compile_model(source)
    if "frictionloss" in check_ignore(ignore, c.where):
        c.m.opt.disableflags |= int(DSBL.mjDSBL_FRICTIONLOSS)
    return c.m


def load_compiled(c: Compiled, ignore: Sequence[str] = ()) -> Model:
    """:func:`load_mjcf` of an already compiled file (``mjcf_compile.compile_model``), so
    that a caller that also needs the ``MjModel`` or the :func:`diagnose_compiled` findings
    (``lienewton info``) compiles the file once.  ``c.m`` is not modified."""
    return from_mjmodel(c.m, source=c.source, xml=c.xml, ignore=ignore, notes=c.notes)


def diagnose_compiled(c: Compiled, ignore: Sequence[str] = ()) -> list[Finding]:
    """:func:`diagnose` of an already compiled file (see :func:`load_compiled`)."""
    return findings(c.m, check_ignore(ignore, c.where))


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
    c = compile_model(source)
    return from_mjmodel(c.m, source=c.source, xml=c.xml, ignore=ignore, notes=c.notes)


def _from_mjb(mjb: bytes, where: str) -> mujoco.MjModel:
    """The ``MjModel`` of MuJoCo's binary format (MJB bytes), read from memory (an assets
    dict, no file), with the size and number checks of a compiled file."""
    name = "model.mjb"
    try:
        m = mujoco.MjModel.from_binary_path(name, {name: bytes(mjb)})
    except (ValueError, TypeError) as e:
        raise ModelError(f"{where}: MuJoCo could not read the binary model: "
                         f"{' '.join(str(e).split())}") from None  # fmt: skip
    check_size(int(m.njnt), int(m.nbody), where)
    check_numbers(m, where)
    return m


def compile_binary(mjb: bytes, ignore: Sequence[str] = (), where: str = "<MJB>") -> mujoco.MjModel:
    """:func:`compile_source` of an in-memory model (``Problem.mjb``, a compiled
    ``mujoco.MjSpec`` or an ``MjModel``): the same ``MjModel``, bit for bit, for the replay;
    ``ignore`` as there."""
    m = _from_mjb(mjb, where)
    if "frictionloss" in check_ignore(ignore, where):
        m.opt.disableflags |= int(DSBL.mjDSBL_FRICTIONLOSS)
    return m


def binary_model_name(m: mujoco.MjModel) -> str:
    """The MJCF model name MuJoCo keeps first in ``names`` (``mj_id2name`` gives None for
    it), or "" for none or MuJoCo's default ``"MuJoCo Model"``."""
    name = bytes(m.names).split(b"\0", 1)[0].decode("utf-8", "replace")
    return "" if name == "MuJoCo Model" else name


def load_binary(mjb: bytes, ignore: Sequence[str] = (), where: str = "<MJB>") -> Model:
    """:func:`load_mjcf` of an in-memory model (``Problem.mjb``): MuJoCo's binary model
    read back exactly.  The model has no file and no MJCF text (``source`` and ``xml``
    None); ``where`` (e.g. ``"<MjSpec 'arm'>"``) names it in messages; ``Model.name`` is
    its MJCF model name, or "model".  No URDF velocity limits (MJB does not carry them).

    Raises:
        ModelError: as :func:`load_mjcf`.
    """
    m = _from_mjb(mjb, where)
    return from_mjmodel(m, ignore=ignore, where=where, name=binary_model_name(m) or "model",
                        velocity_limits={})  # fmt: skip


def urdf_velocity_limits(source: str | None, xml: str | None) -> dict[str, float]:
    """joint name -> ``<limit velocity>`` (rad/s or m/s) of a URDF file (``source``) or text
    (``xml``), which MuJoCo's URDF import does not keep; empty for MJCF.  A URDF is
    recognised by its ``<robot>`` root, whatever the file's suffix (as MuJoCo does).  A
    velocity of 0 is taken as none (URDF requires the attribute, and files write 0 for "not
    given").

    Raises:
        ModelError: the URDF is not well-formed XML, or a ``velocity`` is not a finite
            number >= 0, naming the file and the joint.
    """
    return urdf_limits(source, xml)[0]


def urdf_limits(source: str | None, xml: str | None
                ) -> tuple[dict[str, float], dict[str, str]]:  # fmt: skip
    """(joint name -> ``<limit velocity>``, joint name -> the ``<limit effort>`` text as
    written) of one URDF, read and parsed once; two empty dicts for MJCF.  The loader keeps
    both on the model (``Model.velocity_limit``, ``Model.urdf_effort``).  MuJoCo's URDF
    import applies a joint's effort to an actuator's forcerange only, and a URDF has no
    actuators, so the plan does not apply it (:func:`urdf_effort_note`).

    Raises:
        ModelError: as :func:`urdf_velocity_limits`.
    """
    found = _urdf_root(source, xml, "velocity")
    if found is None:
        return {}, {}
    root, where = found
    velocity, effort = {}, {}
    for joint in root.findall("joint"):
        limit = joint.find("limit")
        name = joint.get("name")
        if limit is None or name is None:
            continue
        element = f"<joint> {name!r}"
        v = _float(where, element, "<limit> velocity", limit.get("velocity"), 0.0)
        if v < 0:
            raise ModelError(f"{where}: {element}: <limit> velocity={v:g}; expected a number "
                             ">= 0 (0: no limit)")  # fmt: skip
        if v > 0:
            velocity[name] = v
        if limit.get("effort") is not None:
            effort[name] = limit.get("effort", "").strip()
    return velocity, effort


def _urdf_root(source: str | None, xml: str | None, what: str):
    """(the XML root, the name for messages) of a URDF file (``source``) or text (``xml``),
    or None for MJCF; ``what`` (``"velocity"``) names the ``<limit>`` attribute read."""
    if source is not None:
        path = Path(source)
        if not (path.is_file() or path.suffix.lower() == ".urdf"):
            return None  # a name for messages only: nothing to read
        try:
            text = path.read_text(encoding="utf-8", errors="replace")
        except OSError as e:
            raise ModelError(f"{source}: cannot read the URDF's <limit {what}>: {e}") from None
        if not (path.suffix.lower() == ".urdf" or _is_urdf_text(text)):
            return None
        where = source
    elif xml is not None and _is_urdf_text(xml):
        text, where = xml, "<URDF string>"
    else:
        return None
    try:
        return ElementTree.fromstring(text), where
    except ElementTree.ParseError as e:  # MuJoCo read it, but the limits would be lost
        raise ModelError(f"{where}: not a well-formed URDF (XML): {e}; expected XML whose "
                         f"<limit {what}> can be read") from None  # fmt: skip


def urdf_effort_note(efforts: dict[str, str]) -> str:
    """The line saying a URDF's ``<limit effort>`` values are not applied (docs/limits.md)."""
    listed = ", ".join(f"{name!r} effort {v}" for name, v in efforts.items())
    return (f"the URDF's <limit effort> is not applied: {listed} (MuJoCo applies a URDF's "
            "effort to actuators only, and a URDF has none; [limits.force] or [cost] "
            "torque_limits sets a joint's torque limit)")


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
    return diagnose_compiled(compile_model(source), ignore)


def _site_pose(m: mujoco.MjModel, s: int) -> tuple[int, np.ndarray]:
    """The site's body and its (4, 4) pose in that body's frame."""
    return int(m.site_bodyid[s]), transform(quat_to_mat(m.site_quat[s]), m.site_pos[s])


def _equality(m: mujoco.MjModel, e: int) -> Equality:
    """A connect or weld in the body form (sites become points and frames on their bodies)."""
    data = np.asarray(m.eq_data[e], dtype=float)
    name = mj_name(m, mujoco.mjtObj.mjOBJ_EQUALITY, e)
    kind = "connect" if int(m.eq_type[e]) == CONNECT else "weld"
    o1, o2 = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
    if int(m.eq_objtype[e]) == OBJ_SITE:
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
    if int(m.eq_type[e]) == EQ_JOINT:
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
        mj_name(m, mujoco.mjtObj.mjOBJ_EQUALITY, e),
        kind,
        a,
        a0,
        b,
        b0,
        np.array(m.eq_data[e, :5], dtype=float),
        mj_name(m, obj, o1),
        mj_name(m, obj, o2) if o2 >= 0 else "",
        bool(m.eq_active0[e]),
        np.array(m.eq_solref[e], dtype=float),
    )


def _actuator(m: mujoco.MjModel, a: int, tendons: Sequence[Tendon]) -> Actuator:
    """A joint or fixed-tendon actuator with fixed gain and no or affine bias."""
    n = m.njnt
    gear, gain = float(m.actuator_gear[a, 0]), float(m.actuator_gainprm[a, 0])
    obj = int(m.actuator_trnid[a, 0])
    inf = np.array([-np.inf, np.inf])
    if int(m.actuator_trntype[a]) == TRN_TENDON:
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
    clamp = not int(m.opt.disableflags) & int(DSBL.mjDSBL_CLAMPCTRL)
    ctrl = np.array(m.actuator_ctrlrange[a]) if m.actuator_ctrllimited[a] and clamp else inf
    return Actuator(
        mj_name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a),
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
    velocity_limits: Mapping[str, float] | None = None,
    where: str | None = None,
    name: str | None = None,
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
        velocity_limits: joint name -> largest |q̇|, for ``Model.velocity_limit``; None
            reads a URDF's ``<limit velocity>`` from ``source`` or ``xml``
            (:func:`urdf_velocity_limits`).
        where: the model's name in messages; default ``source`` (or ``"<MJCF string>"``).
        name: ``Model.name``; default the MJCF model name, else the file's stem or
            ``"model"``.
    Returns:
        The frozen model, joint frames in MuJoCo's joint order.
    Raises:
        ModelError: the first :func:`diagnose` finding, or an unknown ``ignore`` value.
    """
    where = where or source or "<MJCF string>"
    # before the loops below, which name their own elements ``name``
    model_name = name or mj_name(m, mujoco.mjtObj.mjOBJ_MODEL, 0) or (
        Path(source).stem if source else "model"
    )
    ignored_set = check_ignore(ignore, where)
    raise_first(m, where, ignored_set)
    if m.njnt == 0:  # nothing to spline (a URDF of one link, fixed joints only: IndexError)
        raise ModelError(f"{where}: the model has no joints; expected at least one hinge or "
                         "slide joint to plan a motion for")  # fmt: skip
    disabled = int(m.opt.disableflags)
    ignored = list(notes)
    n = m.njnt
    names = [mj_name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}" for j in range(n)]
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
            if int(m.jnt_type[j]) == HINGE:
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
        Body(mj_name(m, mujoco.mjtObj.mjOBJ_BODY, b), int(body_frame[b]), body_offset[b].copy())
        for b in range(m.nbody)
    )
    sites = []
    for s in range(m.nsite):
        b, pose = _site_pose(m, s)  # rides on its body's joint frame, past the body's offset
        name = mj_name(m, mujoco.mjtObj.mjOBJ_SITE, s)
        sites.append(Site(name, b, int(body_frame[b]), body_offset[b] @ pose))
    tendons = tuple(
        Tendon(
            mj_name(m, mujoco.mjtObj.mjOBJ_TENDON, t),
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
    if "frictionloss" in ignored_set and friction_active(m):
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
    equality_off = bool(disabled & (int(DSBL.mjDSBL_EQUALITY) | int(DSBL.mjDSBL_CONSTRAINT)))
    for e in range(m.neq):
        kind = int(m.eq_type[e])
        label = mj_label(m, mujoco.mjtObj.mjOBJ_EQUALITY, e, "<equality>")
        name = enum_name(mujoco.mjtEq, kind, "mjEQ_")
        if equality_off:
            ignored.append(f"{label} ({name}) is disabled by <option><flag>: skipped")
        elif not m.eq_active0[e]:
            ignored.append(f'{label} ({name}) is inactive (active="false"): skipped')
        elif kind in (CONNECT, WELD):
            equalities.append(_equality(m, e))
        else:
            couplings.append(_coupling(m, e))
    actuators = tuple(_actuator(m, a, tendons) for a in range(m.nu))
    keyframes = tuple(
        (mj_name(m, mujoco.mjtObj.mjOBJ_KEY, k) or f"key{k}", np.array(m.key_qpos[k, qadr]))
        for k in range(m.nkey)
    )
    keyframe_states = tuple(
        (keyframes[k][0], np.array(m.key_qvel[k, dof], dtype=float),
         np.array(m.key_act[k], dtype=float), np.array(m.key_ctrl[k], dtype=float))
        for k in range(m.nkey)
    )  # fmt: skip
    vmax = np.full(n, np.inf)
    efforts: dict[str, str] = {}
    if velocity_limits is None:
        velocity_limits, efforts = urdf_limits(source, xml)
    for name, v in velocity_limits.items():
        if name in names:
            vmax[names.index(name)] = float(v)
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
        sites=tuple(sites),
        velocity_limit=vmax,
        urdf_effort=tuple(efforts.items()),
        equalities=tuple(equalities),
        actuators=actuators,
        tendons=tendons,
        couplings=tuple(couplings),
        ignored=tuple(ignored),
        keyframes=keyframes,
        keyframe_states=keyframe_states,
        name=model_name,
        source=source,
        xml=xml,
    )
