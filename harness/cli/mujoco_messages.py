"""MuJoCo's warnings on the command line: one line each on stderr, and no MUJOCO_LOG.TXT.

MuJoCo's default warning handler prints a warning and appends it to ``MUJOCO_LOG.TXT`` in
the current folder, a file outside any output the user named. The command line installs
its own handler before a command that may touch MuJoCo runs (:func:`route_warnings`): each
distinct warning is kept, and printed once as ``lienewton: MuJoCo warning: …`` on stderr
when the command ends (:func:`flush`). A command that ends in an error prints that one
line alone (:func:`drop`): the error names what was wrong (e.g. a NaN in the MJCF, which
MuJoCo warns of and the loader refuses). The handler is the command's: :func:`routed`
puts the one it found back when the command returns, so a process that runs ``main()``
and then MuJoCo itself (a test, a notebook) keeps its own. The Python API leaves MuJoCo's
handler alone: it is the caller's process.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator

PREFIX = "lienewton: MuJoCo warning: "
_seen: set[str] = set()
_pending: list[str] = []


def route_warnings() -> None:
    """Install :func:`warn` as MuJoCo's warning handler (imports mujoco)."""
    import mujoco

    mujoco.set_mju_user_warning(warn)


@contextlib.contextmanager
def routed(enabled: bool = True) -> Iterator[None]:
    """:func:`route_warnings` inside, and the handler found before it back afterwards,
    with nothing kept (:func:`drop`'s and :func:`flush`'s lines belong to this command)."""
    if not enabled:
        yield
        return
    import mujoco

    before = mujoco.get_mju_user_warning()
    route_warnings()
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(before)
        _seen.clear()
        _pending.clear()


def warn(text: str) -> None:
    """Keep MuJoCo's warning ``text`` as one line, the first time it is seen."""
    line = " ".join(str(text).split())
    if line not in _seen:
        _seen.add(line)
        _pending.append(line)


def flush() -> None:
    """Print the kept warnings on stderr, one line each, and forget them."""
    for line in _pending:
        print(PREFIX + line, file=sys.stderr)
    _pending.clear()


def drop() -> None:
    """Forget the kept warnings (the command ends in an error, which is its one line)."""
    _pending.clear()
