"""The one validator of the project's TOML files (problem files and sweep files).

Every check raises :class:`~lienewton.models.errors.ProblemError` with a one-line message
that names the file and the key, says what it got and what was expected:
``"<file>: key 'spline.degree': got 1.5, expected a positive integer"``.  The problem
loader (:mod:`lienewton.models.problem`) and the sweep loader
(``lienewton.harness.sweep.spec``) both use these functions, so a key of either file is
checked, and its error worded, in one place.

Two spellings of "got" are in use: the value's ``repr`` (problem files) and, where the
type matters to the reader (sweep files: ``1.0 (float)`` for an integer axis), the repr
with its type (:func:`described`).
"""

from __future__ import annotations

import math
import os
import sys
import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from lienewton.models.errors import ProblemError


def error(where: str, key: str, got: str, expected: str) -> ProblemError:
    """The error ``"<where>: key '<key>': got <got>, expected <expected>"`` (to raise)."""
    return ProblemError(f"{where}: key {key!r}: got {got}, expected {expected}")


def described(v: Any) -> str:
    """``repr(v)`` with its type, e.g. ``1.0 (float)``; an integer beyond floating point's
    range by its digits (:func:`shown`)."""
    if huge(v):
        return shown(v)
    return f"{v!r} ({type(v).__name__})"


def huge(v: Any) -> bool:
    """``v`` is an ``int`` beyond floating point's range (TOML integers are unbounded:
    ``float(v)`` and ``math.isfinite(v)`` raise OverflowError past ±1.8e308)."""
    return isinstance(v, int) and not isinstance(v, bool) and abs(v) > sys.float_info.max


def _digits(v: int) -> int:
    """The decimal digits of |v|, without ``str(v)`` (which Python refuses past 4300
    digits, and a hex TOML integer can have more)."""
    v = abs(v)
    k = int(v.bit_length() * math.log10(2))  # digits − 1 or digits
    return k + 1 if v >= 10**k else k


def shown(v: Any) -> str:
    """How a message shows a value: its ``repr``, or "a 401-digit integer ..." for an
    integer beyond floating point's range, inside lists too (its digits would fill the
    line; past 4300 of them ``repr`` raises ValueError)."""
    if huge(v):
        return f"a {_digits(v)}-digit integer (beyond floating point's ±{sys.float_info.max:.3g})"
    if isinstance(v, list) and any(huge(x) or isinstance(x, list) for x in v):
        return "[" + ", ".join(shown(x) for x in v) + "]"
    return repr(v)


def read_toml(path: str | os.PathLike, kind: str) -> dict[str, Any]:
    """The parsed TOML file; ``kind`` ("problem", "sweep") names it in messages.  A UTF-8
    byte-order mark at the start (Windows Notepad writes one) is dropped, as Python's
    ``utf-8-sig`` codec does."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except tomllib.TOMLDecodeError as e:
        raise ProblemError(f"{path}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:  # a ValueError too: before the integer case below
        raise ProblemError(f"{path}: cannot read the {kind} file: {e}") from None
    except ValueError as e:  # int(): a decimal integer of more digits than Python reads
        if "integer string conversion" not in str(e):
            raise
        raise ProblemError(
            f"{path}: an integer of more than {sys.get_int_max_str_digits()} digits, more "
            "than Python reads; expected a finite number (floating point reaches "
            f"±{sys.float_info.max:.3g})"
        ) from None
    except RecursionError:  # tomllib recurses per array or inline-table level (~500 deep)
        raise ProblemError(f"{path}: TOML nested too deeply (arrays or inline tables inside "
                           f"each other, past the parser's recursion limit); expected a {kind} "
                           "file, whose values nest a few levels at most") from None  # fmt: skip
    except OSError as e:
        raise ProblemError(f"{path}: cannot read the {kind} file: {e}") from None


def check_keys(where: str, table: dict, allowed: Iterable[str], section: str | None = None):
    """Unknown keys are errors, never ignored; ``section`` names the table (``[spline]``)."""
    allowed = set(allowed)
    extra = sorted(set(table) - allowed)
    if extra:
        inside = f" in [{section}]" if section is not None else ""
        raise ProblemError(
            f"{where}: unknown key {extra[0]!r}{inside}; expected one of {sorted(allowed)}"
        )


def require(where: str, table: dict, keys: Iterable[str], prefix: str = "") -> None:
    """Each of ``keys`` is in ``table`` (``prefix`` is the table's dotted name, e.g.
    ``"spline."``)."""
    for key in keys:
        if key not in table:
            raise ProblemError(f"{where}: missing key {prefix + key!r}")


def table(where: str, key: str, v: Any) -> dict:
    """``v`` is a TOML table."""
    if not isinstance(v, dict):
        raise error(where, key, type(v).__name__, "a table")
    return v


def number(where: str, key: str, v: Any, *, positive=False, integer=False, finite=True):
    """``v`` is a number (not a bool): finite unless ``finite=False``, > 0 if ``positive``,
    an ``int`` if ``integer``; never an integer beyond floating point's range (every
    reader converts to float, or compares with floats, further on).  Returns ``v``
    unchanged."""
    ok = isinstance(v, int | float) and not isinstance(v, bool) and not huge(v)
    if ok and integer:
        ok = isinstance(v, int)
    if ok and finite and not math.isfinite(v):
        ok = False
    if ok and positive and not v > 0:
        ok = False
    if not ok:
        what = "a positive " if positive else "a finite "
        what += "integer" if integer else "number"
        raise error(where, key, shown(v), what)
    return v


def boolean(where: str, key: str, v: Any) -> bool:
    """``v`` is ``true`` or ``false``."""
    if not isinstance(v, bool):
        raise error(where, key, shown(v), "true/false")
    return v


def strings(where: str, key: str, v: Any, expected: str) -> tuple[str, ...]:
    """``v`` is a (possibly empty) list of strings; ``expected`` words the message."""
    if not (isinstance(v, list) and all(isinstance(x, str) for x in v)):
        raise error(where, key, shown(v), expected)
    return tuple(v)


def number_table(where: str, key: str, v: Any, *, pair=False, vector=False) -> dict:
    """A table of name -> finite number (as float); with ``pair``, name -> ``[lo, hi]``
    (lo < hi, either may be ±inf); with ``vector``, name -> a non-empty list of numbers."""
    out = {}
    for name, val in table(where, key, v).items():
        k = f"{key}.{name}"
        if pair:
            if not (isinstance(val, list) and len(val) == 2):
                raise error(where, k, shown(val), "[lower, upper]")
            lo, hi = (number(where, k, x, finite=False) for x in val)
            if math.isnan(lo) or math.isnan(hi) or not lo < hi:
                raise error(where, k, repr(val), "lower < upper")
            out[name] = (float(lo), float(hi))
        elif vector:
            if not isinstance(val, list) or not val:
                raise error(where, k, shown(val), "a list of numbers")
            out[name] = [float(number(where, k, x)) for x in val]
        else:
            out[name] = float(number(where, k, val))
    return out


def limit_table(where: str, key: str, v: Any) -> dict[str, tuple[float, float]]:
    """A table of limits: name -> (lo, hi) from a number v > 0 (symmetric, ±v) or a pair
    ``[lo, hi]`` (lo < hi, either may be ±inf)."""
    out = {}
    for name, val in table(where, key, v).items():
        if isinstance(val, list):
            out.update(number_table(where, key, {name: val}, pair=True))
        else:
            number(where, f"{key}.{name}", val, positive=True)
            out[name] = (-float(val), float(val))
    return out


def numbers(where: str, key: str, v: Any, count: int) -> tuple[float, ...]:
    """``v`` is a list of ``count`` finite numbers (a position, a quaternion), as floats."""
    if not (isinstance(v, list) and len(v) == count):
        raise error(where, key, shown(v), f"a list of {count} numbers")
    return tuple(float(number(where, f"{key}[{i}]", x)) for i, x in enumerate(v))


def positive(where: str, key: str, v: Any, *, zero: bool = False) -> float:
    """``v`` is a finite number > 0 (>= 0 with ``zero``), returned as float."""
    ok = (isinstance(v, int | float) and not isinstance(v, bool) and not huge(v)
          and math.isfinite(v))  # fmt: skip
    if not ok or not (v >= 0 if zero else v > 0):
        what = "a finite number >= 0" if zero else "a finite number > 0"
        raise error(where, key, described(v), what)
    return float(v)


def integer(where: str, key: str, v: Any, minimum: int) -> int:
    """``v`` is an ``int`` (not a bool) >= ``minimum``, within floating point's range (a
    count or seed past 1.8e308 is a typo, and its digits would fill the message)."""
    if not isinstance(v, int) or isinstance(v, bool) or v < minimum or huge(v):
        raise error(where, key, described(v), f"an integer >= {minimum}")
    return v


def _nonempty_list(where: str, key: str, v: Any, expected: str) -> list:
    """``v`` is a non-empty list (a grid axis); its items are checked by the caller."""
    if not isinstance(v, list):
        raise error(where, key, described(v), expected)
    if not v:
        raise ProblemError(f"{where}: key {key!r}: empty list (no runs), expected {expected}")
    return v


def _no_repeats(where: str, key: str, v: list, expected: str) -> None:
    if len(set(v)) != len(v):
        raise ProblemError(f"{where}: key {key!r}: values repeat in {v}, expected {expected}")


def int_list(where: str, key: str, v: Any, minimum: int) -> tuple[int, ...]:
    """A grid axis of integers: a non-empty list of distinct integers >= ``minimum``."""
    expected = f"a non-empty list of distinct integers >= {minimum}"
    for i, x in enumerate(_nonempty_list(where, key, v, expected)):
        integer(where, f"{key}[{i}]", x, minimum)
    _no_repeats(where, key, v, expected)
    return tuple(v)


def str_list(where: str, key: str, v: Any) -> tuple[str, ...]:
    """A grid axis of names: a non-empty list of distinct non-empty strings."""
    expected = "a non-empty list of distinct strings"
    for i, x in enumerate(_nonempty_list(where, key, v, expected)):
        if not isinstance(x, str) or not x:
            raise error(where, f"{key}[{i}]", described(x), "a non-empty string")
    _no_repeats(where, key, v, expected)
    return tuple(v)
