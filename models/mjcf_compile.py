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


def compile_model(source: str | os.PathLike) -> Compiled:
    """Compile MJCF or URDF (path or text) as the loader reads it."""
    if isinstance(source, str) and source.lstrip().startswith("<"):
        where = "<MJCF string>"
        try:
            if _is_urdf_text(source):
                where = "<URDF string>"
                spec = mujoco.MjSpec.from_string(source)
                notes = strip_missing_meshes(spec, where)
                m = spec.compile()
            else:
                m, notes = mujoco.MjModel.from_xml_string(source), []
        except ValueError as e:
            raise ModelError(f"{where}: MuJoCo could not parse the MJCF: {_one_line(e)}") from None
        return Compiled(m, where, None, source, tuple(notes))
    path = Path(source)
    if not path.is_file():
        raise ModelError(f"{path}: MJCF file not found")
    try:
        if path.suffix.lower() == ".urdf":
            spec = mujoco.MjSpec.from_file(str(path))
            notes = strip_missing_meshes(spec, str(path))
            m = spec.compile()
        else:
            m, notes = mujoco.MjModel.from_xml_path(str(path)), []
    except ValueError as e:
        kind = "URDF" if path.suffix.lower() == ".urdf" else "MJCF"
        raise ModelError(f"{path}: MuJoCo could not parse the {kind}: {_one_line(e)}") from None
    return Compiled(m, str(path), str(path), None, tuple(notes))
