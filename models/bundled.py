"""The MJCF models shipped inside the installed ``lienewton.models`` package.

A bundled model is a ``*.xml`` file directly in the ``lienewton.models`` package
directory (e.g. ``models/two_link.xml``); its *name* is the file stem.
Files in sub-folders (meshes, included fragments, problem files) are
package data too, but are not listed as models.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from lienewton.models.errors import ModelError


def bundled_dir() -> Path:
    """Directory of the installed ``lienewton.models`` package (editable or not)."""
    return Path(str(files("lienewton.models")))


def bundled_models() -> list[Path]:
    """Paths of the bundled MJCF models, sorted by file name."""
    return sorted(p for p in bundled_dir().glob("*.xml") if p.is_file())


def bundled_names() -> list[str]:
    """Names (file stems) of the bundled models, sorted."""
    return [p.stem for p in bundled_models()]


def bundled_path(name: str) -> Path:
    """Resolve a bundled model name, with or without ``.xml``, to its path.

    Raises:
        ModelError: if no bundled model has that name; the message lists
            the available names.
    """
    stem = name[:-4] if name.endswith(".xml") else name
    for path in bundled_models():
        if path.stem == stem:
            return path
    available = ", ".join(bundled_names()) or "none"
    raise ModelError(
        f"unknown bundled model {name!r} (looked in {bundled_dir()}); available: {available}"
    )
