"""The project's own exception types.

Every error raised on bad input derives from :class:`LieNewtonError`, so a
caller (the CLI, a sweep worker) can tell a user mistake from a bug.
Messages name the file, key, element, joint or time sample at fault and
what was expected.
"""

from __future__ import annotations

import unicodedata

# Unicode categories a message shows escaped: control, format (zero-width space U+200B,
# bidi marks), surrogate, private-use and unassigned characters, line and paragraph
# separators.  Tab and line ends are left as they are (the CLI joins lines with "; ").
_INVISIBLE = {"Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"}


def escaped(text: str) -> str:
    """``text`` with its invisible characters written as ``repr`` writes them (``\\u200b``,
    ``\\x00``), so that a name such as ``"elbow\\u200b"`` does not print as ``elbow``
    (and a NUL byte does not reach the terminal); other text, non-ASCII letters and
    symbols included, is unchanged."""
    if text.isprintable():
        return text
    out = []
    for ch in text:
        if ch in "\t\n\r" or unicodedata.category(ch) not in _INVISIBLE:
            out.append(ch)
        else:
            out.append(repr(ch)[1:-1])
    return "".join(out)


class LieNewtonError(Exception):
    """Base class of every error this project raises on purpose.  Its text arguments are
    :func:`escaped`: a message names what the user wrote, visibly."""

    def __init__(self, *args) -> None:
        super().__init__(*(escaped(a) if isinstance(a, str) else a for a in args))


class ModelError(LieNewtonError):
    """A model file or model description is invalid or unsupported."""


class InputError(LieNewtonError):
    """An array argument has the wrong shape, dtype or non-finite values."""


class ProblemError(LieNewtonError):
    """A problem definition (TOML file or Python object) is invalid."""


class LoopClosureError(LieNewtonError):
    """A closed-chain constraint could not be solved or became singular."""
