"""Compile an MJCF or URDF file (path or text) into a ``mujoco.MjModel``, as the loader reads it.

URDF files are read with ``mujoco.MjSpec``; mesh geoms whose files MuJoCo cannot open
(``package://`` paths, missing files, formats other than STL/OBJ/MSH) are removed with
their meshes before compiling (:func:`strip_missing_meshes`): contacts are off in plan and
replay, and inertia comes from ``<inertial>``.  Each removal is one note for
``Model.ignored``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import mujoco

from lienewton.models.errors import ModelError
from lienewton.models.mjcf_check import check_mimics, check_numbers, check_size, check_urdf

# mesh formats MuJoCo reads itself
_MESH_SUFFIXES = (".stl", ".obj", ".msh")


@dataclass(frozen=True)
class Compiled:
    """A compiled model file: the ``MjModel``, its name for messages, the file path or
    the XML text (one of the two), and the notes of what compiling left out."""

    m: mujoco.MjModel
    where: str
    source: str | None
    xml: str | None
    notes: tuple[str, ...]


def _is_urdf_text(text: str) -> bool:
    head = text.lstrip()
    if head.startswith("<?xml"):
        head = head[head.find("?>") + 2 :].lstrip()
    while head.startswith("<!--"):
        head = head[head.find("-->") + 3 :].lstrip()
    return head.startswith("<robot")


def is_urdf_file(path: str | os.PathLike) -> bool:
    """True for a ``.urdf`` file or any file whose root element is ``<robot>``: MuJoCo
    imports a URDF by its root, whatever the suffix, so a URDF saved as ``.xml`` must get
    the same checks (and keep its ``<limit velocity>``)."""
    path = Path(path)
    if path.suffix.lower() == ".urdf":
        return True
    try:  # undecodable bytes cannot start "<robot"; MuJoCo reports such a file itself
        return _is_urdf_text(path.read_text(encoding="utf-8", errors="replace"))
    except OSError:
        return False


def _moves(body) -> bool:
    """True when a spec body or one of its ancestors has a joint."""
    while body is not None and body.name != "world":
        if len(body.joints):
            return True
        body = body.parent
    return False


def strip_missing_meshes(spec: mujoco.MjSpec, where: str) -> list[str]:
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


def _compile_spec(spec: mujoco.MjSpec, where: str, urdf: bool, mimics: int) -> tuple:
    """Size cap, URDF mesh stripping, compile, then the compiled numbers: (MjModel, notes)."""
    check_size(len(spec.joints), len(spec.bodies), where)
    notes = strip_missing_meshes(spec, where) if urdf else []
    m = spec.compile()
    check_size(int(m.njnt), int(m.nbody), where)  # what the compiler expanded
    if urdf:
        check_mimics(m, mimics, where)
    check_numbers(m, where)
    return m, notes


def compile_model(source: str | os.PathLike) -> Compiled:
    """Compile MJCF or URDF (path or text) as the loader reads it: the one compile of a file.

    Before compiling, a URDF's joints are checked (:func:`~lienewton.models.mjcf_check.
    check_urdf`: mimic targets and coefficients, limit order) and the model's size is capped
    (:func:`~lienewton.models.mjcf_check.check_size`, on MuJoCo's parsed spec, so that a
    huge file is refused before the compile that would take minutes); after it, the
    compiled numbers are checked (:func:`~lienewton.models.mjcf_check.check_numbers`).
    ``MjSpec.from_file(...).compile()`` gives the same ``MjModel`` as
    ``MjModel.from_xml_path`` (every array equal on the bundled and robot models).

    Raises:
        ModelError: a missing, unparsable, too large or invalid file (one line naming it).
    """
    if isinstance(source, str) and source.lstrip().startswith("<"):
        urdf = _is_urdf_text(source)
        where = "<URDF string>" if urdf else "<MJCF string>"
        kind = "URDF" if urdf else "MJCF"
        try:
            mimics = check_urdf(source, where) if urdf else 0
            m, notes = _compile_spec(mujoco.MjSpec.from_string(source), where, urdf, mimics)
        except ValueError as e:
            text = _one_line(e)
            raise ModelError(f"{where}: MuJoCo could not parse the {kind}: {text}") from None
        return Compiled(m, where, None, source, tuple(notes))
    path = Path(source)
    if not path.is_file():
        raise ModelError(f"{path}: MJCF file not found")
    urdf = is_urdf_file(path)
    kind = "URDF" if urdf else "MJCF"
    try:
        mimics = check_urdf(path.read_text(encoding="utf-8"), str(path)) if urdf else 0
        m, notes = _compile_spec(mujoco.MjSpec.from_file(str(path)), str(path), urdf, mimics)
    except (ValueError, OSError) as e:  # UnicodeDecodeError is a ValueError
        raise ModelError(f"{path}: MuJoCo could not parse the {kind}: {_one_line(e)}") from None
    return Compiled(m, str(path), str(path), None, tuple(notes))
