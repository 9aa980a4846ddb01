"""Kernel warm-up: compile every kernel a solve uses, or load it from the cache, up front.

:func:`warm_up` runs each kernel's ``warm_signatures`` (the exact argument types its
wrappers pass, :mod:`lienewton.dynamics.fast`, :mod:`lienewton.dynamics.loop_kernel`,
:mod:`lienewton.dynamics.assembly`) through numba before any timer or budget starts, so
no timing ever sees a compilation.  The first time it prints one line on stderr
(:data:`lienewton.dynamics.compiled.MESSAGE`).  It lives apart from
:mod:`lienewton.dynamics.compiled`, which every kernel module imports for its
configuration: the warm-up imports the kernel modules, so sharing a module with the
configuration made an import cycle.

``build`` calls it before its first evaluation with the groups its problem's solve needs
(:func:`kernels_for_structure`), so the notice precedes a cold run's first compile.  By
default it compiles every group of :data:`KERNEL_GROUPS`; a caller that knows what it
will call can name fewer (:func:`kernels_for` a built problem: ``solve``, ``compare`` and
``validate`` of a tree compile no loop kernels).  What the objectives call (measured on
the two-link): a tree's ``fun`` calls ``tau``, ``grad`` ``first``, ``hess`` ``second`` and
``assembly`` (``gauss_newton``: ``first`` and ``assembly``); a closed chain's stage adds ``loops``
(and ``tau`` for its torques).  ``newton`` on a tree calls ``fun`` and ``hess`` only, so it
needs ``tau``, ``second`` and ``assembly``; ``bfgs`` and ``steepest_descent`` call ``grad``
as well.  Compile CPU per group, in this order in a fresh cache (2 idle cores, AMD EPYC,
this session's machine): ``tau`` 3.3 s (with numba's one-off costs), ``first`` 1.9 s,
``second`` 2.2 s, ``loops`` 7.6 s, ``assembly`` 0.6 s; all of them 15–17 s in one process
(11.2–12.5 s CPU on the earlier machine of the previous measurement, at load 3–4; the same
code, A/B against the split's commit).

**Two processes.** Where two cores are ours (:func:`compile_jobs`; ``LIENEWTON_COMPILE_JOBS
=1`` turns it off) and the loop kernels are among the missing groups, a child process
compiles them into the on-disk cache while this one compiles the tree's, and this one then
loads them: all groups in 9.9–10.8 s wall instead of 16.1–17.3 s (three interleaved pairs,
idle; the child costs 2–3 s more CPU: its own start and numba's one-off costs).  A tree's
groups are compiled here alone: with a child they measured no faster.  With two busy loops
on the 2 cores: 19.4 s against 27.6 s (one pair).  Should the child fail, this process
compiles what it did not cache, so the result never depends on it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from typing import Protocol, TextIO

from lienewton.dynamics import assembly, fast, loop_kernel
from lienewton.dynamics.compiled import MESSAGE, resolve_threads
from lienewton.models.errors import InputError
from lienewton.solvers import gram_kernel
from lienewton.solvers.jit import cache_dir


class Structured(Protocol):
    """What :func:`kernels_for` reads of a built problem
    (:class:`lienewton.dynamics.build.BuiltProblem`, which imports this module)."""

    @property
    def loop(self) -> object | None: ...


# The kernels by what calls them: the tree's three levels (dynamics.fast.run_kernel's
# ``want`` 0, 1, 2), the closed chains' loop kernels, the assembly of ∇J and ∇²J.
KERNEL_GROUPS = ("tau", "first", "second", "loops", "assembly")

# (group, parallel) pairs already warmed up in this process.
_WARM: set[tuple[str, bool]] = set()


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


def _jobs(parallel: bool, groups: Iterable[str] = KERNEL_GROUPS) -> list[tuple[Callable, tuple]]:
    """(dispatcher, argument types) of every kernel of ``groups`` (see :data:`KERNEL_GROUPS`)."""
    out: list[tuple[Callable, tuple]] = []
    for group in groups:
        if group in ("tau", "first", "second"):
            out += fast.warm_signatures(parallel, (KERNEL_GROUPS.index(group),))
        elif group == "loops":
            out += loop_kernel.warm_signatures(parallel)
        else:  # ∇²J's assembly and the constrained solvers' Jcᵀ D Jc
            out += assembly.warm_signatures() + gram_kernel.warm_signatures()
    return out


def kernels_for(built: Structured) -> tuple[str, ...]:
    """The groups of :data:`KERNEL_GROUPS` a solve and a validation of ``built`` call: all
    of them for a closed chain, all but ``loops`` (5.5–6.1 s of the 11.2–12.5 s) for a tree,
    coupled or not (its stage never builds a :class:`~lienewton.dynamics.loops.LoopClosure`).
    """
    return kernels_for_structure(built.loop is not None)


def kernels_for_structure(closed_chain: bool) -> tuple[str, ...]:
    """:func:`kernels_for` before the problem is built (``build`` warms them up before its
    first evaluation, so that the notice comes before the first compile)."""
    return KERNEL_GROUPS if closed_chain else tuple(g for g in KERNEL_GROUPS if g != "loops")


# The environment variable that caps the compiling processes (default: 2 where two cores
# are available to us, else 1); 1 compiles everything in this process, as before.
JOBS_ENV = "LIENEWTON_COMPILE_JOBS"


def compile_jobs() -> int:
    """Processes :func:`warm_up` compiles in: ``$LIENEWTON_COMPILE_JOBS`` (1 or 2), else 2
    when at least two cores are available to this process, else 1."""
    value = os.environ.get(JOBS_ENV)
    if value is not None:
        if value.strip() not in ("1", "2"):
            raise InputError(f"${JOBS_ENV}: got {value!r}, expected 1 or 2")
        return int(value)
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return 2 if cores >= 2 else 1


def _child_main(argv: list[str]) -> None:
    """The child's entry (``python -c``): argv = [parallel 0/1, group, ...]; compiles into the
    on-disk cache, which the parent then loads."""
    for dispatcher, sig in _jobs(argv[0] == "1", argv[1:]):
        dispatcher.compile(sig)


def _start_child(parallel: bool, groups: tuple[str, ...]) -> subprocess.Popen | None:
    """A child process compiling ``groups`` into the cache (its output discarded), or None
    when it cannot be started; the parent compiles whatever the child did not cache."""
    code = "import sys; from lienewton.dynamics import warmup; warmup._child_main(sys.argv[1:])"
    env = dict(os.environ, **{JOBS_ENV: "1"})
    try:
        return subprocess.Popen([sys.executable, "-c", code, "1" if parallel else "0", *groups],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, env=env)  # fmt: skip
    except OSError:
        return None


def warm_up(threads: int | None = None, stream: TextIO | None = None,
            kernels: Iterable[str] | None = None) -> float:  # fmt: skip
    """Compile every kernel, or load it from the cache, before any timer starts.

    Args:
        threads: as for the kernels (None:
            :func:`lienewton.dynamics.compiled.default_threads`); above one, the
            multithreaded variants are compiled too.
        stream: where the one-line notice goes (default stderr); printed only when
            something will actually be compiled.
        kernels: the groups of :data:`KERNEL_GROUPS` to compile; None (the default) for
            all of them.
    Returns:
        The seconds spent (0.0 when already warm in this process).
    """
    parallel = resolve_threads(threads) > 1
    compile_jobs()  # $LIENEWTON_COMPILE_JOBS checked on every call, not only when compiling
    groups = KERNEL_GROUPS if kernels is None else tuple(kernels)
    for group in groups:
        if group not in KERNEL_GROUPS:
            raise InputError(f"warm_up kernels: got {group!r}, expected some of {KERNEL_GROUPS}")
    groups = tuple(g for g in groups if (g, parallel) not in _WARM)
    if not groups:
        return 0.0
    start = time.perf_counter()
    jobs = _jobs(parallel, groups)
    missing = [(d, sig) for d, sig in jobs if not _is_cached(d, sig)]
    out = sys.stderr if stream is None else stream
    child = None
    if missing:
        where = cache_dir() or "__pycache__ next to the sources"
        print(f"{MESSAGE} (cached in {where}) ...", end="", file=out, flush=True)
        # Two cores: a child compiles the closed chains' loop kernels (half of the compile)
        # into the on-disk cache while this process compiles the tree's (module docstring).
        # Only with a cache on disk, which the child shares; a tree compiles here alone
        # (measured no faster with a child: its start and numba's one-off costs).
        todo = tuple(g for g in groups
                     if any(not _is_cached(d, sig) for d, sig in _jobs(parallel, (g,))))
        here = tuple(g for g in todo if g != "loops")
        if "loops" in todo and here and compile_jobs() > 1 and cache_dir() is not None:
            child = _start_child(parallel, ("loops",))
        if child is not None:
            for dispatcher, sig in _jobs(parallel, here):
                dispatcher.compile(sig)
            try:
                child.wait()
            except BaseException:  # Ctrl-C: leave no compiling child behind
                child.kill()
                child.wait()
                raise
    for dispatcher, sig in jobs:
        dispatcher.compile(sig)  # loads from the cache when it can (the child's, here)
    elapsed = time.perf_counter() - start
    if missing:
        print(f" {elapsed:.0f} s", file=out, flush=True)
    for group in groups:
        _WARM.add((group, parallel))
        if parallel:
            _WARM.add((group, False))  # the serial kernels are part of the parallel set
    return elapsed
