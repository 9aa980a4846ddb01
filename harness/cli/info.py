"""The `lienewton info` command (registered with ``cli_common.command``).

``lienewton info`` lists the bundled models, one line each. ``lienewton info MODEL`` (an
MJCF ``.xml`` or a ``.urdf`` file, or a bundled model name) describes one model and says
whether lienewton can plan motions for it:

* joints (type, range, armature, damping, frictionloss), actuators (type, transmission,
  gain and bias, ctrlrange, forcerange), equalities, tendons, keyframes, read from the
  compiled ``mujoco.MjModel`` itself, so that the listing also works for a model that
  lienewton's loader refuses;
* the degrees of freedom as MuJoCo sees them: nv minus the rank of the equality rows of the
  constraint Jacobian at qpos0 (:func:`mujoco_dof`);
* what the plan leaves out (``Model.ignored``, when the loader accepts the model);
* every unsupported element with the reason and a fix (``lienewton.models.mjcf.diagnose``);
* a last line ``usable``, ``usable with constraints: …`` (a tree with passive joints, solved
  with τ_p = 0 rows: issue 24) or ``not usable: …`` (N unsupported elements, or no actuator
  that moves a joint), the actuation part from ``lienewton.dynamics.build.model_actuation``,
  the function ``build`` itself uses.

Exit codes: 0 usable (or the bundled list), 2 not usable, or a missing / unparsable file
(then the usual one-line ``lienewton: error: …``). ``--json`` prints one object (schema
:data:`INFO_SCHEMA`) instead of the text, with the same exit codes.
"""

from __future__ import annotations

import argparse
import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from lienewton import models
from lienewton.harness import output
from lienewton.harness.cli.common import ERROR_EXIT, UsageError, arg, command, split_names
from lienewton.models import problem as problems
from lienewton.models.errors import ModelError

INFO_SCHEMA = "lienewton.info/1"
CONTACTS_LINE = "contacts: off in the plan and the replay (lienewton plans contact-free motions)"
RANK_TOL = 1e-9  # relative to the largest singular value of the equality Jacobian

_OBJ = mujoco.mjtObj


@dataclass
class Finding:
    """One unsupported element, as ``lienewton.models.mjcf.diagnose`` reports it.

    Used for its fallback.

    Attributes:
        element: the element, e.g. ``<joint> 'ball'``.
        reason: why lienewton cannot use it.
        fix: what to change in the file (or the ``--ignore`` to give), "" if none is known.
    """

    element: str
    reason: str
    fix: str = ""


@dataclass
class ModelInfo:
    """Everything ``info MODEL`` shows (see the module docstring).

    Attributes:
        source: the file described.
        name: MuJoCo's model name.
        nq, nv, nu: MuJoCo's sizes.
        joints, actuators, equalities, tendons: one dict per element (the JSON rows).
        dof: nv minus the rank of the equality Jacobian at qpos0.
        equality_rank: that rank.
        keyframes: keyframe names ("" for unnamed ones shown as key #i).
        ignored: ``Model.ignored`` lines when the loader accepts the model.
        unsupported: the findings; empty when the model is usable.
        load_error: the loader's message when it refused the model although ``diagnose``
            found nothing (then counted as one unsupported element).
        time_constant: the smallest joint time constant at qpos0 and the RK4 step it needs
            (:mod:`lienewton.harness.validation.stiffness`), one line.
        time_constant_json: the same as JSON.
        coupled: the joints the model's joint/tendon equalities couple, each independent
            or dependent as ``build`` splits them (:func:`coupled_rows`); empty without
            couplings.
        coupled_note: why they are not split, when the split fails ("" otherwise).
    """

    source: str
    name: str
    nq: int
    nv: int
    nu: int
    joints: list[dict[str, Any]] = field(default_factory=list)
    actuators: list[dict[str, Any]] = field(default_factory=list)
    equalities: list[dict[str, Any]] = field(default_factory=list)
    tendons: list[dict[str, Any]] = field(default_factory=list)
    dof: int = 0
    equality_rank: int = 0
    keyframes: list[str] = field(default_factory=list)
    ignored: list[str] = field(default_factory=list)
    unsupported: list[Finding] = field(default_factory=list)
    time_constant: str = ""
    time_constant_json: dict[str, Any] = field(default_factory=dict)
    actuation: str = ""
    coupled: list[dict[str, Any]] = field(default_factory=list)
    coupled_note: str = ""

    @property
    def usable(self) -> bool:
        return not self.unsupported and not self.actuation.startswith("not usable")

    def verdict(self) -> str:
        """The last line of the text output: the unsupported elements first, then the
        actuation's verdict (``Actuation.verdict``: "usable with constraints: …" for passive
        joints)."""
        n = len(self.unsupported)
        if n:
            return f"not usable: {n} unsupported element{'s' * (n != 1)}"
        return self.actuation or "usable"


# --------------------------------------------------------------------------- raw facts


def _name(m: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(m, obj, int(i)) or ""


def _label(m: mujoco.MjModel, obj: mujoco.mjtObj, i: int, kind: str) -> str:
    """``name`` or ``kind #i`` for an unnamed element."""
    return _name(m, obj, i) or f"{kind} #{int(i)}"


def _enum(enum, value: int, prefix: str) -> str:
    """MuJoCo's enum name without its prefix, lower case (e.g. mjJNT_HINGE -> hinge)."""
    try:
        return enum(int(value)).name.removeprefix(prefix).lower()
    except ValueError:  # a value this mujoco build does not name
        return str(int(value))


def _range(lo: float, hi: float, limited: bool, unit: str, scale: float = 1.0) -> str:
    if not limited:
        return "unlimited"
    return f"[{lo * scale:.4g}, {hi * scale:.4g}] {unit}".rstrip()


def joint_rows(m: mujoco.MjModel) -> list[dict[str, Any]]:
    """One row per joint: name, type, range (degrees for hinges), armature, damping, friction.

    Ball and free joints have several DOFs; their passive terms are shown for the first.
    """
    rows = []
    for j in range(m.njnt):
        typ = _enum(mujoco.mjtJoint, m.jnt_type[j], "mjJNT_")
        lo, hi = (float(v) for v in m.jnt_range[j])
        limited = bool(m.jnt_limited[j])
        if typ == "hinge":
            shown = _range(lo, hi, limited, "deg", 180.0 / math.pi)
        elif typ == "slide":
            shown = _range(lo, hi, limited, "m")
        elif typ == "ball":  # MuJoCo's ball range is the largest rotation angle
            shown = f"max {math.degrees(hi):.4g} deg" if limited else "unlimited"
        else:
            shown = "-"
        dof = int(m.jnt_dofadr[j])
        rows.append(
            {
                "name": _label(m, _OBJ.mjOBJ_JOINT, j, "joint"),
                "type": typ,
                "range": shown,
                "limited": limited,
                "range_raw": [lo, hi],
                "armature": float(m.dof_armature[dof]),
                "damping": float(m.dof_damping[dof]),
                "frictionloss": float(m.dof_frictionloss[dof]),
            }
        )
    return rows


def actuator_kind(m: mujoco.MjModel, a: int) -> str:
    """motor / position / velocity / general, or the raw dyn/gain/bias types otherwise."""
    dyn = int(m.actuator_dyntype[a])
    gain = int(m.actuator_gaintype[a])
    bias = int(m.actuator_biastype[a])
    affine = (int(mujoco.mjtBias.mjBIAS_NONE), int(mujoco.mjtBias.mjBIAS_AFFINE))
    if dyn != int(mujoco.mjtDyn.mjDYN_NONE) or gain != int(mujoco.mjtGain.mjGAIN_FIXED) or (
        bias not in affine
    ):
        return (
            f"dyn={_enum(mujoco.mjtDyn, dyn, 'mjDYN_')} "
            f"gain={_enum(mujoco.mjtGain, gain, 'mjGAIN_')} "
            f"bias={_enum(mujoco.mjtBias, bias, 'mjBIAS_')}"
        )
    kp = float(m.actuator_gainprm[a, 0])
    b = [float(v) for v in m.actuator_biasprm[a, :3]]
    if bias == int(mujoco.mjtBias.mjBIAS_NONE) or b == [0.0, 0.0, 0.0]:
        return "motor"
    if b[0] == 0 and b[2] == 0 and b[1] == -kp:
        return "position"
    if b[0] == 0 and b[1] == 0 and b[2] == -kp:
        return "velocity"
    return "general"


def _transmission(m: mujoco.MjModel, a: int) -> str:
    trn = int(m.actuator_trntype[a])
    target = int(m.actuator_trnid[a, 0])
    gear = float(m.actuator_gear[a, 0])
    if trn == int(mujoco.mjtTrn.mjTRN_JOINT):
        where = f"joint {_label(m, _OBJ.mjOBJ_JOINT, target, 'joint')}"
    elif trn == int(mujoco.mjtTrn.mjTRN_TENDON):
        where = f"tendon {_label(m, _OBJ.mjOBJ_TENDON, target, 'tendon')}"
    elif trn in (int(mujoco.mjtTrn.mjTRN_SITE), int(mujoco.mjtTrn.mjTRN_SLIDERCRANK)):
        kind = _enum(mujoco.mjtTrn, trn, "mjTRN_")
        where = f"{kind} {_label(m, _OBJ.mjOBJ_SITE, target, 'site')}"
    elif trn == int(mujoco.mjtTrn.mjTRN_BODY):
        where = f"body {_label(m, _OBJ.mjOBJ_BODY, target, 'body')}"
    else:
        where = f"{_enum(mujoco.mjtTrn, trn, 'mjTRN_')} #{target}"
    return f"{where}, gear {gear:g}"


def _limits(lo: float, hi: float, limited: bool) -> str:
    return f"[{lo:.4g}, {hi:.4g}]" if limited else "unlimited"


def actuator_rows(m: mujoco.MjModel) -> list[dict[str, Any]]:
    """One row per actuator: name, type, transmission, gain, bias, ctrlrange, forcerange."""
    rows = []
    for a in range(m.nu):
        cr, fr = m.actuator_ctrlrange[a], m.actuator_forcerange[a]
        # MuJoCo's ctrllimited/forcelimited are resolved at compile time ("auto" included).
        ctrl_lim, force_lim = bool(m.actuator_ctrllimited[a]), bool(m.actuator_forcelimited[a])
        rows.append(
            {
                "name": _label(m, _OBJ.mjOBJ_ACTUATOR, a, "actuator"),
                "type": actuator_kind(m, a),
                "transmission": _transmission(m, a),
                "gain": float(m.actuator_gainprm[a, 0]),
                "bias": [float(v) for v in m.actuator_biasprm[a, :3]],
                "ctrlrange": _limits(float(cr[0]), float(cr[1]), ctrl_lim),
                "forcerange": _limits(float(fr[0]), float(fr[1]), force_lim),
            }
        )
    return rows


# Object type of each equality's element ids (connect/weld may name bodies or sites).
_EQ_OBJ = {
    int(mujoco.mjtEq.mjEQ_JOINT): (_OBJ.mjOBJ_JOINT, "joint"),
    int(mujoco.mjtEq.mjEQ_TENDON): (_OBJ.mjOBJ_TENDON, "tendon"),
}


def equality_rows(m: mujoco.MjModel) -> list[dict[str, Any]]:
    """One row per equality: name, type, its two elements, active at the start or not."""
    rows = []
    for e in range(m.neq):
        typ = int(m.eq_type[e])
        if typ in _EQ_OBJ:
            obj, kind = _EQ_OBJ[typ]
        elif int(m.eq_objtype[e]) == int(_OBJ.mjOBJ_SITE):
            obj, kind = _OBJ.mjOBJ_SITE, "site"
        elif typ in (int(mujoco.mjtEq.mjEQ_CONNECT), int(mujoco.mjtEq.mjEQ_WELD)):
            obj, kind = _OBJ.mjOBJ_BODY, "body"
        else:  # flex equalities name a flex; other ids are MuJoCo internals
            obj, kind = _OBJ.mjOBJ_FLEX, "flex"
        elements = []
        for i in (int(m.eq_obj1id[e]), int(m.eq_obj2id[e])):
            if i >= 0:
                elements.append(f"{kind} {_label(m, obj, i, kind)}")
            elif kind == "body":
                elements.append("body world")  # a missing body2 is the world in MJCF
        rows.append(
            {
                "name": _label(m, _OBJ.mjOBJ_EQUALITY, e, "equality"),
                "type": _enum(mujoco.mjtEq, typ, "mjEQ_"),
                "elements": elements,
                "active": bool(m.eq_active0[e]),
            }
        )
    return rows


def tendon_rows(m: mujoco.MjModel) -> list[dict[str, Any]]:
    """One row per tendon: name, fixed or spatial, and its path (joint coefficients)."""
    rows = []
    joint_wrap = int(mujoco.mjtWrap.mjWRAP_JOINT)
    for t in range(m.ntendon):
        adr, num = int(m.tendon_adr[t]), int(m.tendon_num[t])
        wraps = range(adr, adr + num)
        fixed = all(int(m.wrap_type[w]) == joint_wrap for w in wraps)
        if fixed:
            path = [
                f"{float(m.wrap_prm[w]):g}*{_label(m, _OBJ.mjOBJ_JOINT, m.wrap_objid[w], 'joint')}"
                for w in wraps
            ]
        else:
            path = [_enum(mujoco.mjtWrap, m.wrap_type[w], "mjWRAP_") for w in wraps]
        rows.append(
            {
                "name": _label(m, _OBJ.mjOBJ_TENDON, t, "tendon"),
                "type": "fixed" if fixed else "spatial",
                "path": path,
                "length0": float(m.tendon_length0[t]),
            }
        )
    return rows


def mujoco_dof(m: mujoco.MjModel) -> tuple[int, int]:
    """(nv − rank, rank) of the equality rows of MuJoCo's constraint Jacobian at qpos0.

    The model is copied with a dense Jacobian and the constraint and equality disable flags
    cleared (a file may disable them for its own simulation), so every active equality gives
    its rows; contacts are disabled because only the equality rows are counted.
    """
    mc = copy.deepcopy(m)  # the caller's model keeps its own options
    mc.opt.jacobian = int(mujoco.mjtJacobian.mjJAC_DENSE)
    flags = int(mc.opt.disableflags)
    flags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    flags &= ~int(mujoco.mjtDisableBit.mjDSBL_EQUALITY)
    flags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    mc.opt.disableflags = flags
    d = mujoco.MjData(mc)
    mujoco.mj_forward(mc, d)
    rows = np.flatnonzero(d.efc_type[: d.nefc] == int(mujoco.mjtConstraint.mjCNSTR_EQUALITY))
    if rows.size == 0 or mc.nv == 0:
        return int(mc.nv), 0
    J = np.asarray(d.efc_J[: d.nefc * mc.nv]).reshape(d.nefc, mc.nv)[rows]
    s = np.linalg.svd(J, compute_uv=False)
    rank = int(np.sum(s > RANK_TOL * max(float(s[0]), 1.0))) if s.size else 0
    return int(mc.nv) - rank, rank


def keyframe_names(m: mujoco.MjModel) -> list[str]:
    return [_label(m, _OBJ.mjOBJ_KEY, k, "key") for k in range(m.nkey)]


# --------------------------------------------------------------------------- loader verdict


def _finding_from_error(message: str, path: str) -> Finding:
    text = message.removeprefix(f"{path}: ")
    element, sep, reason = text.partition(": ")
    return Finding(element, reason) if sep else Finding("model", text)


def describe(path: str, ignore: Sequence[str] = ()) -> ModelInfo:
    """The :class:`ModelInfo` of the model file ``path``.

    Raises:
        ModelError: the file is missing or MuJoCo cannot parse or compile it.
    """
    from lienewton.models import mjcf
    from lienewton.models.mjcf_compile import compile_model

    p = Path(path)
    expected = "expected a model file (an MJCF .xml or a URDF)"
    if p.is_dir():
        raise ModelError(f"{path}: a folder; {expected}")
    if p.exists() and not p.is_file():
        raise ModelError(f"{path}: not a regular file; {expected}")
    if not p.exists():
        raise ModelError(f"{path}: model file not found")
    if p.suffix.lower() == ".toml":
        raise ModelError(f"{path}: a problem file; {expected}, {_problem_model(p)}")
    # One compile serves the listing, the findings and the loader (it was three: 2 min for
    # a 3000-link URDF); the size cap and the number checks run inside it.
    compiled = compile_model(str(p))
    m = compiled.m
    info = ModelInfo(
        source=str(p),
        name=_name(m, _OBJ.mjOBJ_MODEL, 0) or p.stem,
        nq=int(m.nq),
        nv=int(m.nv),
        nu=int(m.nu),
        joints=joint_rows(m),
        actuators=actuator_rows(m),
        equalities=equality_rows(m),
        tendons=tendon_rows(m),
        keyframes=keyframe_names(m),
    )
    info.dof, info.equality_rank = mujoco_dof(m)
    if m.nv:
        from lienewton.harness.validation import stiffness

        tc = stiffness.time_constants(m)
        info.time_constant, info.time_constant_json = tc.line(), tc.to_json()
    info.unsupported = [Finding(str(f.element), str(f.reason), str(f.fix or ""))
                        for f in mjcf.diagnose_compiled(compiled, ignore)]  # fmt: skip
    try:
        model = mjcf.load_compiled(compiled, ignore)
    except ModelError as e:
        if not info.unsupported:  # diagnose and the loader disagree: show the loader's word
            info.unsupported = [_finding_from_error(str(e), str(p))]
    else:
        info.ignored = list(getattr(model, "ignored", ()))
        efforts = dict(model.urdf_effort)
        if efforts and not model.actuators:  # as solve's note (build._unused_notes)
            info.ignored.append(mjcf.urdf_effort_note(efforts))
        from lienewton.dynamics.build import model_actuation  # issue 24: passive joints

        act = model_actuation(model)
        info.actuation = "" if act is None else act.verdict()
        info.coupled, info.coupled_note = coupled_rows(model)
        if info.coupled_note:  # build refuses the model with this message: not usable
            reason = info.coupled_note.removeprefix(f"{p}: ")
            info.actuation = f"not usable: the couplings cannot be split: {reason}"
    return info


def coupled_rows(model) -> tuple[list[dict[str, Any]], str]:
    """The coupled joints of a tree, as ``build`` splits them: one row per joint that a
    joint/tendon equality involves, ``independent`` (it is splined: ``[start]`` and
    ``[end]`` name it) or ``dependent`` (the couplings set it: its formula, the joints it
    follows and the couplings), from :class:`lienewton.dynamics.coupled.LinearCouplings`
    itself, the elimination ``build`` uses when the problem has no key ``independent``
    (a ``[hold]`` adds rows after these, so it does not change their split).  Returns
    (rows, note): no rows for a model without couplings or with connect/weld loops (whose
    independent joints ``build`` chooses among the motors); the split's error as the note
    when it fails."""
    from lienewton.models.errors import ProblemError

    if model.equalities or not any(c.active for c in model.couplings):
        return [], ""
    from lienewton.dynamics.coupled import LinearCouplings

    try:
        split = LinearCouplings(model, model.couplings)
    except ProblemError as e:
        return [], str(e)
    names, dependent = model.joint_names, set(split.dependent.tolist())
    rows = []
    for j in split.coupled_joints():
        if int(j) not in dependent:
            rows.append({"joint": names[j], "role": "independent"})
            continue
        labels, follows, formula = split.source(int(j))
        rows.append({"joint": names[j], "role": "dependent", "formula": formula,
                     "follows": [names[k] for k in follows], "couplings": labels})  # fmt: skip
    return rows, ""


# --------------------------------------------------------------------------- output


def _g(v: float) -> str:
    return f"{v:.4g}"


def info_lines(info: ModelInfo) -> list[str]:
    """The text output of ``info MODEL``; the last line is :meth:`ModelInfo.verdict`."""
    out = [f"{info.source}: model {info.name!r}, nq = {info.nq}, nv = {info.nv}, nu = {info.nu}"]
    out += ["", f"joints ({len(info.joints)}):"]
    if info.joints:
        rows = [(j["name"], j["type"], j["range"], _g(j["armature"]), _g(j["damping"]),
                 _g(j["frictionloss"])) for j in info.joints]  # fmt: skip
        out += _indent(output.format_table(
            ("name", "type", "range", "armature", "damping", "frictionloss"), rows, "<<<>>>"
        ))  # fmt: skip
    out += ["", f"actuators ({len(info.actuators)}):"]
    if info.actuators:
        rows = [(a["name"], a["type"], a["transmission"], _g(a["gain"]),
                 "(" + ", ".join(_g(b) for b in a["bias"]) + ")", a["ctrlrange"], a["forcerange"])
                for a in info.actuators]  # fmt: skip
        out += _indent(output.format_table(
            ("name", "type", "transmission", "gain", "bias", "ctrlrange", "forcerange"), rows,
            "<<<><<<",
        ))  # fmt: skip
    out += ["", f"equalities ({len(info.equalities)}):"]
    for e in info.equalities:
        state = "active" if e["active"] else "inactive"
        out.append(f"  {e['name']}: {e['type']} {', '.join(e['elements']) or '-'} ({state})")
    out += ["", f"tendons ({len(info.tendons)}):"]
    for t in info.tendons:
        out.append(f"  {t['name']}: {t['type']} {' + '.join(t['path'])}")
    if info.coupled or info.coupled_note:
        out += ["", f"coupled joints ({len(info.coupled)}; [start] and [end] name the "
                "independent ones, the couplings set the dependent ones):"]  # fmt: skip
        for c in info.coupled:
            if c["role"] == "independent":
                out.append(f"  {c['joint']}: independent")
            else:
                out.append(f"  {c['joint']}: dependent, {c['formula']} "
                           f"({', '.join(c['couplings'])})")  # fmt: skip
        if info.coupled_note:
            out.append(f"  not split: {info.coupled_note}")
    out += [
        "",
        f"degrees of freedom: {info.dof} (MuJoCo: nv {info.nv} minus rank "
        f"{info.equality_rank} of the equality Jacobian at qpos0)",
        f"keyframes ({len(info.keyframes)}): {', '.join(info.keyframes) or '-'}",
        CONTACTS_LINE,
    ]
    if info.time_constant:
        out.append(f"{info.time_constant} (at qpos0)")
    if info.ignored:
        out += ["the plan ignores:"] + [f"  {line}" for line in info.ignored]
    if info.unsupported:
        out += [f"unsupported ({len(info.unsupported)}):"]
        for f in info.unsupported:
            fix = f"; fix: {f.fix}" if f.fix else ""
            out.append(f"  {f.element}: {f.reason}{fix}")
    out.append(info.verdict())
    return out


def _indent(text: str) -> list[str]:
    return [f"  {line}" for line in text.splitlines()]


def info_record(info: ModelInfo) -> dict[str, Any]:
    """The JSON object of ``info MODEL --json`` (schema :data:`INFO_SCHEMA`)."""
    return {
        "schema": INFO_SCHEMA,
        "source": info.source,
        "name": info.name,
        "nq": info.nq,
        "nv": info.nv,
        "nu": info.nu,
        "joints": info.joints,
        "actuators": info.actuators,
        "equalities": info.equalities,
        "tendons": info.tendons,
        "coupled_joints": info.coupled,
        "dof": info.dof,
        "equality_rank": info.equality_rank,
        "keyframes": info.keyframes,
        "contacts": "off",
        "ignored": info.ignored,
        "unsupported": [vars(f) for f in info.unsupported],
        "time_constant": info.time_constant_json or None,
        "usable": info.usable,
        "verdict": info.verdict(),
    }


def _problem_model(path: Path) -> str:
    """Where a problem file's model is, for the refusal of ``info PROBLEM.toml``."""
    import tomllib

    try:
        model = tomllib.loads(path.read_text(encoding="utf-8-sig")).get("mjcf")
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        model = None
    if not isinstance(model, str):
        return "such as the file its 'mjcf' key names"
    if not model.startswith(problems.PACKAGE_PREFIX) and not Path(model).is_absolute():
        model = str(path.parent / model)
    return f"such as its model: lienewton info {model}"


def _resolve(name: str) -> str:
    """A path as given; ``package:DIST/PATH`` the file a pip distribution installed (as a
    problem's ``mjcf`` key); a bare bundled model name (no suffix, no such file) its
    bundled path."""
    if name.startswith(problems.PACKAGE_PREFIX):
        return str(problems.package_file(name, "info"))
    p = Path(name)
    if p.exists() or p.suffix:
        return name
    return str(models.bundled_path(name))


def _bundled_list() -> int:
    paths = models.bundled_models()
    if not paths:
        print(f"no bundled models found in {models.bundled.bundled_dir()}")
        return 0
    print(f"{len(paths)} bundled model(s) in {models.bundled.bundled_dir()}:")
    for path in paths:
        model = models.load_mjcf(path)
        joints = ", ".join(model.joint_names) or "-"
        print(
            f"{path.name}: {model.n} joints ({joints}), {len(model.actuators)} actuators, "
            f"{len(model.equalities)} equality constraints"
        )
    return 0


@command(
    "info",
    "describe a model file (joints, actuators, equalities, what lienewton cannot use), "
    "or list the bundled models",
    arg("model", nargs="?", metavar="MODEL",
        help="an MJCF .xml or .urdf file, or a bundled model name (default: list the bundled "
             "models)"),
    arg("--ignore", action="append", default=[], metavar="WHAT",
        help="leave WHAT out of the plan, as a problem's `ignore` key does (e.g. frictionloss;"
             " repeat or comma-separate)"),
    arg("--json", action="store_true",
        help=f"print one JSON object (schema {INFO_SCHEMA}) instead of the text"),
)  # fmt: skip
def _info(args: argparse.Namespace) -> int:
    """Describe ``args.model`` (exit 0 usable, 2 not) or list the bundled models."""
    ignore = [w for item in args.ignore for w in split_names("--ignore", item)]
    if args.model is None:
        if ignore or args.json:
            raise UsageError("--ignore and --json need a MODEL file")
        return _bundled_list()
    info = describe(_resolve(args.model), ignore)
    if args.json:
        print(output.dumps(info_record(info)))
    else:
        print("\n".join(info_lines(info)))
    return 0 if info.usable else ERROR_EXIT
