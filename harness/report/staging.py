"""A report folder written whole: staged in a temporary sibling, then swapped in at once.

``report`` and ``paper`` write a dozen files; before this module each was renamed into the
folder on its own, so a SIGKILL during ``report --force`` left the new ``results.csv``
beside the old summary and plots, and nothing marked the folder incomplete.  Now
(:class:`Staging`):

1. every file is written into ``.<name>.tmp-<pid>-<random>``, a hidden sibling of the
   report folder (same parent, so the same file system);
2. with ``--force``, the entries of the old folder that the old manifest does not list
   (the user's own files) are hard-linked into the new one (copied where links are not
   possible), so they survive the swap;
3. ``manifest.json`` (:data:`MANIFEST`, schema :data:`MANIFEST_SCHEMA`) is written last,
   listing every file the command wrote with its SHA-256;
4. the staged folder replaces the old one in one step: on Linux ``renameat2`` with
   ``RENAME_EXCHANGE`` (kernel ≥ 3.15; ext4, xfs, btrfs, tmpfs), on macOS ``renamex_np``
   with ``RENAME_SWAP``, both atomic; a new folder is a plain ``rename``.  Then the old
   folder, now under the temporary name, is deleted: only what the old manifest listed is
   lost, since the user's entries are linked into the new one.

So a SIGKILL at any point leaves the old report whole (before the swap) or the new one
whole (after it); at worst a hidden ``.<name>.tmp-<pid>-…`` sibling remains, which the
next write into that folder removes once its pid is gone.  Where neither atomic exchange
exists (another OS, a file system without it), the swap is two renames (old away, new in)
and a kill between them leaves the folder missing, with both versions whole under their
temporary names; :func:`exchange` says which path was taken.

``--force`` deletes only files the command wrote: those the old folder's manifest lists
whose content is still what it wrote (a regular file whose SHA-256 is the manifest's).  A
file in the way that no manifest lists (``results.csv`` written by hand, or by a version
before manifests) is refused before any work starts (:func:`check_target`), naming it; so
is a listed entry that is no longer what the report wrote (:func:`changed`: edited since,
replaced by a folder or a link, or listed by a forged manifest with another hash), again
at :meth:`Staging.commit` before anything changes, since the user may edit it meanwhile.

Paths: the folder is resolved first (:func:`target_of`: ``..`` and symbolic links taken
as the OS takes them), so ``--out a/../dd`` writes ``dd`` and creates no stray ``a``; the
working directory and the folders above it are refused as report folders (the swap would
move them).  A folder that cannot be written (read-only, not a directory) is refused when
the command starts, not after the solving (:func:`check_target` creates and removes a
probe folder in the nearest existing ancestor).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import json
import os
import re
import shutil
import sys
import tempfile
import uuid
from collections.abc import Iterable
from pathlib import Path

from lienewton.models.errors import LieNewtonError

MANIFEST = "manifest.json"
MANIFEST_SCHEMA = "lienewton.report-manifest/1"
TMP_MARK = ".tmp-"  # temporary files and folders are ".<name>.tmp-<...>"


class ReportExistsError(LieNewtonError):
    """The report folder already exists and ``force`` was not given."""


class ReportFolderError(LieNewtonError):
    """The report folder cannot be written as asked (not writable, not a folder, files in
    the way that no manifest lists, the working directory)."""


def target_of(folder: str | os.PathLike) -> Path:
    """The folder as the OS resolves it (absolute, ``..`` and symbolic links followed)."""
    return Path(folder).resolve()


def _manifest(folder: Path) -> dict[str, object] | None:
    """name → SHA-256 (as given: checked by :func:`changed`) of the files the folder's
    manifest lists, or None without a valid manifest."""
    try:
        data = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(data, dict) or data.get("schema") != MANIFEST_SCHEMA:
        return None
    files = data.get("files")
    if not isinstance(files, dict):
        return None
    return {n: h for n, h in files.items()
            if isinstance(n, str) and "/" not in n and n not in (".", "..", MANIFEST)}  # fmt: skip


def listed(folder: Path) -> set[str] | None:
    """The file names the folder's manifest lists, or None without a valid manifest."""
    files = _manifest(folder)
    return None if files is None else set(files)


def changed(folder: Path) -> list[str]:
    """The entries of ``folder`` that its manifest lists but that are not what the report
    wrote: not a regular file (a folder, a symbolic link) or a file whose SHA-256 is not the
    manifest's (edited since; a forged manifest's); sorted.  A listed name that is absent
    is not among them (nothing to delete)."""
    files = _manifest(folder) or {}
    out = []
    for name, digest in sorted(files.items()):
        entry = folder / name
        if not (entry.exists() or entry.is_symlink()):
            continue
        if entry.is_symlink() or not entry.is_file():
            out.append(name)
            continue
        try:
            same = _sha256(entry) == digest
        except OSError:
            same = False
        if not same:
            out.append(name)
    return out


def _check_unchanged(folder: Path) -> None:
    """ReportFolderError naming the first listed entry that is not what the report wrote
    (:func:`changed`): ``--force`` would delete the user's content."""
    bad = changed(folder)
    if bad:
        more = f" (and {len(bad) - 1} more: {', '.join(bad[1:])})" if len(bad) > 1 else ""
        raise ReportFolderError(
            f"report folder {folder}: {bad[0]}{more} changed since the report wrote it (not "
            f"the SHA-256 its {MANIFEST} lists); --force deletes only the files the command "
            "wrote, and the folder is left as it was: move it or delete it yourself, or "
            "choose another --out"
        )


def _probe(folder: Path) -> None:
    """ReportFolderError unless a folder can be created inside the nearest existing
    ancestor of ``folder`` (created and removed again)."""
    base = folder
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        raise ReportFolderError(f"report folder {folder}: {base} is not a folder; expected "
                                "a folder path")  # fmt: skip
    try:
        os.rmdir(tempfile.mkdtemp(prefix=f".{folder.name}{TMP_MARK}probe-", dir=base))
    except OSError as e:
        raise ReportFolderError(
            f"report folder {folder}: cannot write in {base} ({e.strerror or e}); expected a "
            "writable folder"
        ) from None


def check_exists(folder: Path, force: bool) -> None:
    """ReportExistsError if ``folder`` is a file, or a folder that exists while ``force``
    is false (the command line's ``--force``, the API's ``force=True``)."""
    if folder.exists() and not folder.is_dir():  # --force never replaces a file
        raise ReportExistsError(f"report folder {folder} exists and is not a folder; expected "
                                "a folder (or a path that does not exist yet)")  # fmt: skip
    if folder.exists() and not force:
        raise ReportExistsError(
            f"report folder {folder} already exists; expected a new folder, or force to "
            "replace it (--force on the command line, force=True from Python)"
        )


def check_target(folder: Path, force: bool, fixed: Iterable[str]) -> None:
    """Refuse, before any work, a report folder that cannot be written as asked.

    Args:
        folder: the resolved folder (:func:`target_of`).
        force: whether an existing folder may be replaced.
        fixed: the names the report always writes (an unlisted file of such a name would
            be replaced); the names that depend on the problems (plots) are checked when
            they are known, at :meth:`Staging.commit`.
    Raises:
        ReportExistsError: it exists and ``force`` is false.
        ReportFolderError: not a folder, the working directory or above it, files in the
            way that no manifest lists, listed files changed since the report wrote them
            (:func:`changed`), or not writable.
    """
    check_exists(folder, force)
    cwd = Path.cwd().resolve()
    if folder == cwd or folder in cwd.parents or folder == folder.parent:
        raise ReportFolderError(
            f"report folder {folder}: it holds the working directory {cwd}; expected a "
            "folder of its own (e.g. --out reports/NAME)"
        )
    if folder.is_dir():
        ours = listed(folder)
        mine = set() if ours is None else ours | {MANIFEST}
        taken = set(fixed) | {MANIFEST}
        foreign = sorted(e.name for e in folder.iterdir() if e.name in taken - mine)
        if foreign:
            raise ReportFolderError(
                f"report folder {folder}: {', '.join(foreign)} would be replaced but no "
                f"lienewton {MANIFEST} there lists {'it' if len(foreign) == 1 else 'them'} "
                "(written by hand, or by a version before manifests); --force replaces only "
                "files the command wrote: move them, or choose another --out"
            )
        _check_unchanged(folder)
    _probe(folder)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def _stale(folder: Path) -> list[Path]:
    """Temporary siblings of ``folder`` left by a process that is gone."""
    pattern = re.compile(rf"^\.{re.escape(folder.name)}{re.escape(TMP_MARK)}(\d+)-[0-9a-f]+$")
    out = []
    if folder.parent.is_dir():
        for e in folder.parent.iterdir():
            match = pattern.match(e.name)
            if match and e.is_dir() and not e.is_symlink() and not _alive(int(match[1])):
                out.append(e)
    return out


def _remove_tree(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)


def _link(src: Path, dst: Path) -> None:
    """``dst`` becomes ``src`` again: a hard link (a copy where links fail), a symbolic
    link as a symbolic link, a folder by linking its files."""
    if src.is_symlink():
        os.symlink(os.readlink(src), dst)
    elif src.is_dir():
        shutil.copytree(src, dst, symlinks=True, copy_function=_link_or_copy)
    else:
        _link_or_copy(src, dst)


def _link_or_copy(src, dst) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _sha256(path: Path) -> str:
    import hashlib

    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def write_manifest(folder: Path, names: Iterable[str]) -> Path:
    """``manifest.json`` in ``folder``: the schema and each written file's SHA-256."""
    files = {n: _sha256(folder / n) for n in sorted(set(names))}
    path = folder / MANIFEST
    with open(path, "w", encoding="utf-8") as f:
        json.dump({"schema": MANIFEST_SCHEMA, "files": files}, f, indent=1, sort_keys=True)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    return path


def _libc():
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    except OSError:
        return None


def _atomic_exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step; False when the OS or file system cannot."""
    libc = _libc()
    fa, fb = os.fsencode(a), os.fsencode(b)
    # glibc >= 2.28 exports renameat2; macOS >= 10.12 renamex_np (None: not this libc)
    linux = getattr(libc, "renameat2", None) if sys.platform.startswith("linux") else None
    mac = getattr(libc, "renamex_np", None) if sys.platform == "darwin" else None
    if linux is not None:
        linux.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                          ctypes.c_uint]  # fmt: skip
        at_fdcwd, rename_exchange = -100, 2
        result = linux(at_fdcwd, fa, at_fdcwd, fb, rename_exchange)
    elif mac is not None:
        mac.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_uint]
        result = mac(fa, fb, 0x2)  # RENAME_SWAP
    else:
        return False
    if result == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(a))


def exchange(staged: Path, target: Path) -> str:
    """Put ``staged`` at ``target``; an existing ``target`` ends up at ``staged``'s name.

    Returns:
        "rename" (no old folder), "exchange" (atomic swap) or "two renames" (no atomic
        swap available: old away, then new in).
    """
    if not target.exists():
        os.rename(staged, target)
        return "rename"
    if _atomic_exchange(staged, target):
        return "exchange"
    aside = staged.with_name(staged.name + "-old")
    os.rename(target, aside)
    os.rename(staged, target)
    os.rename(aside, staged)
    return "two renames"


class Staging:
    """The temporary sibling a report is written into, then swapped in (module docstring).

    Use as a context manager: files go to :meth:`path`; :meth:`commit` carries the user's
    entries over, writes the manifest and swaps; leaving the block without committing (an
    exception) deletes the staged folder and leaves the old one untouched.
    """

    def __init__(self, target: Path):
        self.target = target
        self.folder = target.with_name(
            f".{target.name}{TMP_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}"
        )
        self.committed = False
        self.how = ""

    def __enter__(self) -> Staging:
        self.target.parent.mkdir(parents=True, exist_ok=True)
        for old in _stale(self.target):
            _remove_tree(old)
        self.folder.mkdir()
        return self

    def __exit__(self, *exc) -> None:
        if not self.committed:
            _remove_tree(self.folder)

    def path(self, name: str) -> Path:
        return self.folder / name

    def commit(self, names: Iterable[str]) -> None:
        """Carry the old folder's unlisted entries over, write the manifest, swap."""
        names = list(names)
        if self.target.is_dir():
            _check_unchanged(self.target)  # edited while this report ran: still refused
            ours = listed(self.target) or set()
            for e in sorted(self.target.iterdir()):
                if e.name in ours or e.name == MANIFEST:
                    continue
                if e.name in names:  # the user's file: never replaced
                    raise ReportFolderError(
                        f"report folder {self.target}: {e.name} is in the way of this report's "
                        f"file of that name and no {MANIFEST} lists it; the folder is left as "
                        "it was: move the file, or choose another --out"
                    )
                _link(e, self.folder / e.name)
        write_manifest(self.folder, names)
        self.how = exchange(self.folder, self.target)
        self.committed = True
        if self.how != "rename":
            _remove_tree(self.folder)  # the old report, now under the temporary name
