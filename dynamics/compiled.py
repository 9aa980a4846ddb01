"""The compiled kernels' thread default, and the line the warm-up prints when it compiles.

The kernels in :mod:`lienewton.dynamics.fast_kernel`, :mod:`lienewton.dynamics.loop_kernel`
and :mod:`lienewton.dynamics.assembly` are compiled by numba on first use and cached on
disk, by :func:`lienewton.solvers.jit.kernel` (the decorator, its per-user cache folder and
the array normalisers live there, in the lowest layer, so that the solvers' kernels share
them).  This module imports none of the kernel modules (the warm-up, which imports them
all, is :mod:`lienewton.dynamics.warmup`):

- :func:`resolve_threads` gives the kernels' thread count: one, unless the caller passes
  ``threads=`` or sets :data:`THREADS_ENV`.  The multithreaded variants are compiled only
  when more than one thread is asked for.
"""

from __future__ import annotations

import numbers
import os

from lienewton.models.errors import InputError

THREADS_ENV = "LIENEWTON_THREADS"
# The one line :func:`lienewton.dynamics.warmup.warm_up` prints when it compiles.
MESSAGE = "lienewton: compiling kernels, first run only"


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
    """The thread count a kernel call uses: ``threads`` (an integer >= 1, not a bool; or
    ``"auto"``, numba's thread count, as :data:`THREADS_ENV` takes), or
    :func:`default_threads` for None.  Anything else (2.9, "2", True, nan) is InputError:
    nothing is truncated or parsed."""
    if threads is None:
        return default_threads()
    if isinstance(threads, str) and threads.strip().lower() == "auto":
        import numba

        return int(numba.get_num_threads())
    if not (isinstance(threads, numbers.Integral) and not isinstance(threads, bool)
            and threads >= 1):  # fmt: skip
        raise InputError(f"threads: got {threads!r}, expected a positive integer, 'auto' or "
                         "None")  # fmt: skip
    return int(threads)
