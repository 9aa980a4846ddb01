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
