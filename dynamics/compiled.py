"""Compiled-kernel configuration: numba's cache folder, the thread default, array normalisers.

The kernels in :mod:`lienewton.dynamics.fast_kernel`, :mod:`lienewton.dynamics.loop_kernel`
and :mod:`lienewton.dynamics.assembly` are compiled by numba on first use and cached on
disk.  This module holds what every kernel module needs and imports none of them (the
warm-up, which imports them all, is :mod:`lienewton.dynamics.warmup`):

- :func:`configure_cache` (run by ``dynamics/__init__.py`` before numba is imported)
  points ``NUMBA_CACHE_DIR`` at a per-user folder, unless the user has set it.
- :func:`as_f64`, :func:`as_i64`, :func:`as_bool` give every kernel argument one
  layout, so each kernel has one specialisation.
- :func:`resolve_threads` gives the kernels' thread count: one, unless the caller passes
  ``threads=`` or sets :data:`THREADS_ENV`.  The multithreaded variants are compiled only
  when more than one thread is asked for.

Why the per-user folder is safe (numba 0.68): a cached entry lives under
``<cache dir>/<folder>_<sha1 of the source folder's absolute path>/``, its index is
valid only while the sha256 of the source file's *contents* matches, and each entry is
keyed by the argument types, the CPU (name and features) and the function's bytecode.
So a re-install or ``git clean`` at the same path reuses the cache, an edited file
recompiles, and a second clone at another path compiles again (its own sub-folder)
but can never load another clone's entry.  Every kernel calls only kernels of its own
file, so an edit elsewhere cannot leave a stale entry behind.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from lienewton.models.errors import InputError

CACHE_ENV = "NUMBA_CACHE_DIR"
THREADS_ENV = "LIENEWTON_THREADS"
# The one line :func:`lienewton.dynamics.warmup.warm_up` prints when it compiles.
MESSAGE = "lienewton: compiling kernels, first run only"


def user_cache_dir() -> Path:
    """The per-user cache folder for numba's files, by the platform's convention.

    ``$XDG_CACHE_HOME`` or ``~/.cache`` on Linux, ``~/Library/Caches`` on macOS,
    ``%LOCALAPPDATA%`` on Windows; then ``lienewton/numba-<numba version>`` so that an
    upgrade of numba starts a fresh folder instead of leaving dead files among live ones.
    """
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    try:
        from importlib.metadata import version

        tag = f"numba-{version('numba')}"
    except Exception:  # numba not installed as a distribution: one folder for all versions
        tag = "numba"
    return base / "lienewton" / tag


def configure_cache() -> str | None:
    """Set ``NUMBA_CACHE_DIR`` to :func:`user_cache_dir` unless the user has set it.

    Must run before numba is imported (numba reads it once).  If numba is already
    imported, its config is set as well, which covers the kernels decorated from now on.
    When the folder cannot be created (read-only home), nothing is set and numba keeps
    its default (``__pycache__`` next to the sources).  Returns the folder in use, or
    None for numba's default.
    """
    if os.environ.get(CACHE_ENV):
        return os.environ[CACHE_ENV]
    try:
        path = user_cache_dir()
        path.mkdir(parents=True, exist_ok=True)
        if not os.access(path, os.W_OK):
            return None
    except (OSError, RuntimeError):  # RuntimeError: Path.home() without a home
        return None
    os.environ[CACHE_ENV] = str(path)
    numba_config = sys.modules.get("numba.core.config")
    if numba_config is not None and not numba_config.CACHE_DIR:
        numba_config.CACHE_DIR = str(path)
    return str(path)


def default_threads() -> int:
    """Threads of the compiled kernels when the caller passes ``threads=None``.

    1, unless :data:`THREADS_ENV` (``LIENEWTON_THREADS``) is a positive integer or
    ``auto`` (numba's thread count, normally the number of cores).  One thread is the
    default because the kernels are short: on a loaded machine numba's thread pool
    oversubscribes the cores and runs them several times slower.
    """
    text = os.environ.get(THREADS_ENV, "").strip()
    if not text:
        return 1
    if text.lower() == "auto":
        import numba

        return int(numba.get_num_threads())
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise InputError(f"{THREADS_ENV}: got {text!r}, expected a positive integer or 'auto'")
    return value


def resolve_threads(threads: int | None) -> int:
    """The thread count a kernel call uses: ``threads``, or :func:`default_threads` for None."""
    if threads is None:
        return default_threads()
    threads = int(threads)
    if threads < 1:
        raise InputError(f"threads: got {threads}, expected a positive integer or None")
    return threads


def as_f64(a) -> np.ndarray:
    """``a`` as a C-contiguous, writable float64 array (a copy only when it is not one).

    The kernels' wrappers pass every array through these three, so that each kernel has
    exactly one specialisation: the one :func:`lienewton.dynamics.warmup.warm_up` compiles.
    A strided or read-only array would otherwise compile another, about a minute each.
    """
    return np.require(a, dtype=np.float64, requirements=("C", "W", "A"))


def as_i64(a) -> np.ndarray:
    """``a`` as a C-contiguous, writable int64 array."""
    return np.require(a, dtype=np.int64, requirements=("C", "W", "A"))


def as_bool(a) -> np.ndarray:
    """``a`` as a C-contiguous, writable bool array."""
    return np.require(a, dtype=np.bool_, requirements=("C", "W", "A"))
