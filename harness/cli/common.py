"""What every ``lienewton`` subcommand module shares: the command registry, the exit codes
and the usage error.

A subcommand is one function decorated with :func:`command`; the decorator records its
name, help text and arguments in :data:`COMMANDS`, and ``lienewton.harness.cli.app`` builds the
parser from that list.  This module imports no command module, so imports go one way:
``cli`` → each ``*_cmd`` module → ``cli_common``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from lienewton.models.errors import LieNewtonError

PROG = "lienewton"
ERROR_EXIT = 2
NOT_CONVERGED_EXIT = 1
INTERRUPTED_EXIT = 130  # 128 + SIGINT, the status a shell gives a command stopped by Ctrl-C


class UsageError(LieNewtonError):
    """A command-line option has an invalid value (unknown solver, negative time, ...)."""


Handler = Callable[[argparse.Namespace], int]


@contextlib.contextmanager
def stdout_to_stderr(enabled: bool = True) -> Iterator[None]:
    """Python's and the C libraries' stdout (file descriptor 1) go to stderr inside: a
    ``--json`` command's stdout carries its one JSON object, and a compiled solver (IPOPT's
    ``print_level``) or MuJoCo writes to the descriptor, past ``sys.stdout``.  Where the
    descriptors cannot be moved (stdout not a real file), only ``sys.stdout`` is."""
    if not enabled:
        yield
        return
    with contextlib.redirect_stdout(sys.stderr):
        try:
            sys.__stdout__.flush() if sys.__stdout__ is not None else None
            saved = os.dup(1)
        except (OSError, ValueError):
            yield
            return
        try:
            os.dup2(2, 1)
            yield
        finally:
            try:
                sys.stderr.flush()
                _flush_c_stdio()  # what C buffered for descriptor 1 goes to stderr too
            finally:
                os.dup2(saved, 1)
                os.close(saved)


def _flush_c_stdio() -> None:
    """fflush(NULL): the C library's buffered streams, written before descriptor 1 moves."""
    import ctypes

    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C library to ask (not on this platform)
        pass


@dataclass(frozen=True)
class Arg:
    """One ``add_argument`` call: its flags and keyword arguments."""

    flags: tuple[str, ...]
    kwargs: dict[str, Any]


def arg(*flags: str, **kwargs: Any) -> Arg:
    """One ``add_argument`` call for :func:`command`, e.g. ``arg("--out", type=Path)``."""
    return Arg(flags, kwargs)


@dataclass(frozen=True)
class Command:
    """One registered subcommand."""

    name: str
    help: str
    args: tuple[Arg, ...]
    handler: Handler


# Every registered subcommand, in registration order (the order ``--help`` lists them).
COMMANDS: list[Command] = []


def command(name: str, help: str, *args: Arg) -> Callable[[Handler], Handler]:
    """Register ``fn`` as subcommand ``name``; ``args`` are its arguments."""

    def register(fn: Handler) -> Handler:
        COMMANDS.append(Command(name, help, args, fn))
        return fn

    return register


def unknown_solver_error(name: str, extra: str = "") -> UsageError:
    """The error of a solver name that is not a method: a plugin that is installed but
    failed to load says so, with its entry point and error; any other name is unknown.
    ``extra`` is appended to the list of valid names (e.g. ", or all")."""
    from lienewton import solvers

    valid = f"valid solvers: {', '.join(solvers.METHODS)}{extra}"
    failure = solvers.registry.load_failure(name, "solver")  # the registry's own line
    if failure is not None:
        return UsageError(f"{failure}; {valid}")
    return UsageError(f"unknown solver {name!r}; {valid}")


def split_names(option: str, text: str) -> list[str]:
    """A comma-separated list of names (``--solvers``, ``--ignore``), stripped; an empty
    entry (``newton,,bfgs``, a trailing comma) is refused rather than dropped, since it is
    most likely a name lost in typing."""
    names = [s.strip() for s in text.split(",")]
    for i, name in enumerate(names):
        if not name and len(names) > 1:
            raise UsageError(f"{option}: entry {i + 1} of {text!r} is empty; expected "
                             "comma-separated names")  # fmt: skip
    return [n for n in names if n]


def check_once(names) -> None:
    """UsageError if ``--solvers`` names a solver twice (it would run twice, or once)."""
    names = list(names)
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise UsageError(f"--solvers: {', '.join(map(repr, twice))} given more than once; "
                         "expected each solver once")  # fmt: skip


def check_starts(starts: int, seed: int | None) -> int:
    """The seed of the starts (0 when not given): UsageError unless 1 <= ``starts`` <=
    MAX_STARTS, and ``seed`` >= 0 given only with starts > 1 (it seeds their bumps; one
    start is the problem's guess, which it would not touch)."""
    from lienewton.harness import multistart

    if not 1 <= starts <= multistart.MAX_STARTS:
        raise UsageError(f"--starts: got {starts}, expected an integer from 1 to "
                         f"{multistart.MAX_STARTS}")  # fmt: skip
    if seed is None:
        return 0
    if seed < 0:
        raise UsageError(f"--seed: got {seed}, expected an integer >= 0")
    if starts == 1:
        raise UsageError(f"--seed {seed}: given with one start, which is the problem's own "
                         "guess and uses no seed; expected --starts K > 1 with it")  # fmt: skip
    return seed


def plan_warnings(built, x) -> list[str]:
    """The warnings on a plan ``x`` of ``built`` that ``solve`` and ``report`` print, one
    line each: its joints that swing beyond their start–end interval by more than the
    threshold (:func:`lienewton.harness.swing.swings`), then a closed chain's soft ranges
    it leaves beyond the tolerance (:func:`lienewton.harness.soft_ranges.left`)."""
    from lienewton.harness import soft_ranges, swing

    return ([s.line() for s in swing.swings(built, x)]
            + [e.line() for e in soft_ranges.left(built, x)])  # fmt: skip
