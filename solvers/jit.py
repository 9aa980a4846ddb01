"""numba's kernel decorator with the project's options and per-user cache, and the array
normalisers every kernel argument goes through.

Every compiled kernel of lienewton is made by :func:`kernel`: the dynamics'
(:mod:`lienewton.dynamics.fast_kernel`, :mod:`~lienewton.dynamics.loop_kernel`,
:mod:`~lienewton.dynamics.assembly`) and the solvers' (:mod:`lienewton.solvers.gram_kernel`).
It lives in the solvers layer because that is the lowest one both may import (docs/layout.md,
Layers), and it imports nothing of ours.  The thread default and the warm-up's message are
:mod:`lienewton.dynamics.compiled`'s; the warm-up is :mod:`lienewton.dynamics.warmup`.

- :func:`kernel` (and :func:`helper`, for functions only kernels call) is
  ``numba.njit`` with the project's options, cached in :func:`cache_dir`:
  ``NUMBA_CACHE_DIR`` if the user has set it, else a per-user folder.
- :func:`as_f64`, :func:`as_i64`, :func:`as_bool` give every kernel argument one
  layout, so each kernel has one specialisation.

How the cache folder is chosen without touching anyone else's numba: importing lienewton
sets no environment variable and no numba setting.  Each of our kernels gets its own
numba cache object (:func:`kernel`), whose file locator, tried before numba's own, puts
the files under :func:`user_cache_dir`.  When the user has set ``NUMBA_CACHE_DIR`` (numba
read it into ``numba.config.CACHE_DIR`` at its import) or
``NUMBA_CACHE_LOCATOR_CLASSES``, our kernels use numba's own cache, so they go where the
user said; when the per-user folder cannot be created or written (read-only home), numba's
own locators take over as well (``__pycache__`` next to the sources).  The user's own
``@njit(cache=True)`` functions are never affected.  numba's cache classes are reached
through private names (``numba.core.caching``, numba 0.68); if they move, :func:`kernel`
falls back to numba's own cache rather than failing.

Why the per-user folder is safe (numba 0.68): a cached entry lives under
``<cache dir>/<folder>_<sha1 of the source folder's absolute path>/``, its index is
valid only while the sha256 of the source file's *contents* matches, and each entry is
keyed by the argument types, the CPU (name and features) and the function's bytecode.
So a re-install or ``git clean`` at the same path reuses the cache, an edited file
recompiles, and a second clone at another path compiles again (its own sub-folder)
but can never load another clone's entry.  Every kernel calls only kernels of its own
file (and numba's), so an edit elsewhere cannot leave a stale entry behind.
"""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

import numpy as np

CACHE_ENV = "NUMBA_CACHE_DIR"
# numba.njit options of every kernel: IEEE arithmetic (results bit-for-bit repeatable),
# numpy's error model (division by zero gives inf, no exception checks), no bounds checks.
KERNEL_OPTIONS = dict(fastmath=False, error_model="numpy", boundscheck=False)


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


def _numba_decides() -> bool:
    """Whether the user has told numba where to cache (then our kernels follow numba)."""
    from numba.core import config

    return bool(config.CACHE_DIR or getattr(config, "CACHE_LOCATOR_CLASSES", ""))


@functools.cache
def _own_folder() -> str | None:
    """:func:`user_cache_dir`, created; None when it cannot be created or written."""
    try:
        path = user_cache_dir()
        path.mkdir(parents=True, exist_ok=True)
    except (OSError, RuntimeError):  # RuntimeError: Path.home() without a home
        return None
    return str(path) if os.access(path, os.W_OK) else None


def cache_dir() -> str | None:
    """The folder our kernels are cached in: ``NUMBA_CACHE_DIR`` if the user set it, else
    :func:`user_cache_dir`; None for numba's default (``__pycache__`` next to the sources)."""
    from numba.core import config

    if _numba_decides():
        return config.CACHE_DIR or None
    return _own_folder()


@functools.cache
def _cache_class():
    """A ``numba.core.caching.FunctionCache`` whose first locator is :func:`user_cache_dir`,
    or None when numba's private cache classes are not where numba 0.68 has them."""
    try:
        from numba.core.caching import (
            CompileResultCacheImpl,
            FunctionCache,
            _CacheLocator,
            _SourceFileBackedLocatorMixin,
        )
    except ImportError:
        return None

    class UserFolderLocator(_SourceFileBackedLocatorMixin, _CacheLocator):
        """numba's ``UserProvidedCacheLocator`` with :func:`user_cache_dir` for the folder
        (same sub-folder per source folder, same freshness check by content hash)."""

        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = os.path.join(_own_folder(), self.get_suitable_cache_subpath(py_file))

        def get_cache_path(self):
            return self._cache_path

        @classmethod
        def from_function(cls, py_func, py_file):
            if _own_folder() is None:
                return None  # numba's own locators next
            return super().from_function(py_func, py_file)

    class Impl(CompileResultCacheImpl):
        _locator_classes = [UserFolderLocator, *CompileResultCacheImpl._locator_classes]

    class KernelCache(FunctionCache):
        _impl_class = Impl

    return KernelCache


def kernel(fn=None, *, parallel: bool = False, entry: bool = True, inline: bool = False):
    """``numba.njit`` with :data:`KERNEL_OPTIONS`, cached on disk in :func:`cache_dir`.

    Use as ``@kernel`` or ``@kernel(parallel=True)`` for a kernel called from Python, and
    :func:`helper` for one called only from other kernels.  The dispatcher gets its own
    cache object (module docstring) instead of ``cache=True``, which would follow
    ``numba.config.CACHE_DIR`` and so need the environment changed for everyone.

    Args:
        parallel: numba's ``parallel=True`` (``prange``).
        entry: False leaves out the CPython and C wrappers numba builds so that a function
            can be called from Python (``no_cpython_wrapper``, ``no_cfunc_wrapper``), which
            kernels never use for their helpers: about 1 s of CPU less to compile every
            kernel (three interleaved pairs at load 5: 14.0–14.3 s against 14.8–15.6 s).
        inline: numba's ``forceinline`` (LLVM's ``alwaysinline``): LLVM inlines the function
            at every call, which it did not do by itself for the 6-vector helpers of
            :mod:`lienewton.dynamics.fast_kernel`; they are still typed and lowered once.
            Measured on the tree kernels, interleaved: the same compile time (6.4–8.7 s
            against 6.6–8.2 s of CPU) and 1.2–2.2× faster kernels.  numba's own
            ``inline="always"`` inlines its IR instead, typing the helper again at every
            call: the kernels as fast, but their compile 2.2× longer (10.1–11.6 s against
            4.6–5.1 s).
    """
    import numba

    opts = dict(KERNEL_OPTIONS, parallel=parallel)
    if not entry:
        opts.update(no_cpython_wrapper=True, no_cfunc_wrapper=True)
    if inline:
        opts.update(forceinline=True)

    def wrap(f):
        cls = None if _numba_decides() else _cache_class()
        if cls is None:
            return numba.njit(cache=True, **opts)(f)
        dispatcher = numba.njit(**opts)(f)
        # what Dispatcher.enable_caching() does (cache=True), with our cache class
        dispatcher._cache = cls(dispatcher.py_func)
        return dispatcher

    return wrap if fn is None else wrap(fn)


def helper(fn=None, *, inline: bool = False):
    """:func:`kernel` for a function that only other kernels call (``entry=False``); use as
    ``@helper`` or, for a small function LLVM should inline everywhere, ``@helper(inline=True)``."""
    return kernel(fn, entry=False, inline=inline)


def as_f64(a) -> np.ndarray:
    """``a`` as a C-contiguous, writable float64 array (a copy only when it is not one).

    The kernels' wrappers pass every array through these three, so that each kernel has
    exactly one specialisation: the one :func:`lienewton.dynamics.warmup.warm_up` compiles.
    A strided or read-only array would otherwise compile another, about a minute each.
    """
    if (
        type(a) is np.ndarray
        and a.dtype == np.float64
        and a.flags.c_contiguous
        and a.flags.writeable
        and a.flags.aligned
    ):
        return a  # the common case, without np.require's overhead (~2 µs a call)
    return np.require(a, dtype=np.float64, requirements=("C", "W", "A"))


def as_i64(a) -> np.ndarray:
    """``a`` as a C-contiguous, writable int64 array."""
    return np.require(a, dtype=np.int64, requirements=("C", "W", "A"))


def as_bool(a) -> np.ndarray:
    """``a`` as a C-contiguous, writable bool array."""
    return np.require(a, dtype=np.bool_, requirements=("C", "W", "A"))
