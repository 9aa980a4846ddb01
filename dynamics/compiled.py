"""Compiled-kernel set-up: numba's cache folder, the thread default, and the warm-up.

The kernels in :mod:`dynamics.fast`, :mod:`dynamics.loop_kernel` and
:mod:`dynamics.assembly` are compiled by numba on first use and cached on disk.
This module keeps that cost out of every timing:

- :func:`configure_cache` (run by ``dynamics/__init__.py`` before numba is imported)
  points ``NUMBA_CACHE_DIR`` at a per-user folder, unless the user has set it.
- :func:`warm_up` compiles every kernel a solve uses, or loads it from the cache, with
  exactly the argument types the wrappers pass, so no timer ever sees a compilation.
  The first time it prints one line on stderr.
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
import time
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

import numpy as np

from models.errors import InputError

CACHE_ENV = "NUMBA_CACHE_DIR"
THREADS_ENV = "LIENEWTON_THREADS"
MESSAGE = "lienewton: compiling kernels, first run only"

# Thread settings (False: one thread, True: the parallel variants too) already warmed up.
_WARM: set[bool] = set()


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
    exactly one specialisation: the one :func:`warm_up` compiles.  A strided or read-only
    array would otherwise compile another, about a minute each.
    """
    return np.require(a, dtype=np.float64, requirements=("C", "W", "A"))


def as_i64(a) -> np.ndarray:
    """``a`` as a C-contiguous, writable int64 array."""
    return np.require(a, dtype=np.int64, requirements=("C", "W", "A"))


def as_bool(a) -> np.ndarray:
    """``a`` as a C-contiguous, writable bool array."""
    return np.require(a, dtype=np.bool_, requirements=("C", "W", "A"))


def _is_cached(dispatcher, sig: tuple) -> bool:
    """Whether numba would load ``sig`` (in memory or in its on-disk cache) rather than compile.

    Reads numba's cache index with private calls; on any surprise it answers False, which
    at worst prints the "compiling" line when nothing compiles.
    """
    try:
        if sig in dispatcher.overloads:
            return True
        cache = dispatcher._cache
        key = cache._index_key(sig, dispatcher.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:
        return False


def _jobs(parallel: bool) -> list[tuple[Callable, tuple]]:
    """(dispatcher, argument types) of every kernel a solve calls."""
    from dynamics import assembly, fast, loop_kernel

    return [*fast.warm_signatures(parallel), *loop_kernel.warm_signatures(parallel),
            *assembly.warm_signatures()]  # fmt: skip


def warm_up(threads: int | None = None, stream: TextIO | None = None) -> float:
    """Compile every kernel, or load it from the cache, before any timer starts.

    Args:
        threads: as for the kernels (None: :func:`default_threads`); above one, the
            multithreaded variants are compiled too.
        stream: where the one-line notice goes (default stderr); printed only when
            something will actually be compiled.
    Returns:
        The seconds spent (0.0 when already warm in this process).
    """
    parallel = resolve_threads(threads) > 1
    if parallel in _WARM:
        return 0.0
    start = time.perf_counter()
    jobs = _jobs(parallel)
    missing = [(d, sig) for d, sig in jobs if not _is_cached(d, sig)]
    out = sys.stderr if stream is None else stream
    if missing:
        where = os.environ.get(CACHE_ENV) or "__pycache__ next to the sources"
        print(f"{MESSAGE} (cached in {where}) ...", end="", file=out, flush=True)
    for dispatcher, sig in jobs:
        dispatcher.compile(sig)  # loads from the cache when it can
    elapsed = time.perf_counter() - start
    if missing:
        print(f" {elapsed:.0f} s", file=out, flush=True)
    _WARM.add(parallel)
    if parallel:
        _WARM.add(False)  # the serial kernels are part of the parallel set
    return elapsed
