"""Validation of the built-in methods' option values: one rule per option, one message.

Each method module declares a rule for every option it takes (its loop's and its
``prepare``'s; the augmented Lagrangian's are
:data:`lienewton.solvers.augmented_lagrangian.AL_RULES`), and
:func:`lienewton.solvers.method.make_method` checks them all, given or default, before the
run evaluates anything. Values come from Python or from the CLI's ``--option KEY=VALUE``
(a TOML scalar, a bare word a string), so a rule first checks the type (a real number is
neither a bool nor a str: ``True > 0`` and ``"abc" > 0`` must not decide anything), then
the range. A refusal is one line::

    method 'newton': c1 must be a real number in (0, 1), got 2

A bound may name another option (Wolfe's c2 in (c1, 1)); such bounds are checked after
every option has passed its own rule, so the message is about the option given.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Iterable, Mapping
from typing import Any, NoReturn

import numpy as np

from lienewton.solvers.errors import SolverError

Bound = float | str | None  # a number, the name of another option, or none


def _is_bool(value: Any) -> bool:
    return isinstance(value, bool | np.bool_)


def is_real(value: Any) -> bool:
    """A real number that is neither a bool nor a string (numpy scalars included)."""
    return isinstance(value, numbers.Real) and not _is_bool(value)


def as_float(value: numbers.Real) -> float | None:
    """``float(value)``, None for an integer beyond the float range (10**400 from the CLI's
    TOML would raise OverflowError)."""
    try:
        return float(value)
    except OverflowError:
        return None


def digits(n: int) -> int:
    """The number of decimal digits of ``n`` (without ``str``, which refuses > 4300)."""
    n = abs(int(n))
    d = max(1, int(n.bit_length() * math.log10(2)))  # d or d + 1 is right
    return d + (n >= 10**d)


SHOWN = 80  # characters of a refused value echoed in a message


def shown(value: Any) -> str:
    """A refused value for a one-line message: a huge integer by its size ("an integer of
    401 digits (beyond the float range)"), a long repr cut to :data:`SHOWN` characters."""
    if isinstance(value, numbers.Integral) and not _is_bool(value) and digits(value) > 20:
        sign = "a negative " if value < 0 else "an "
        beyond = " (beyond the float range)" if as_float(value) is None else ""
        return f"{sign}integer of {digits(value)} digits{beyond}"
    try:
        text = repr(value)
    except ValueError:  # an integer of more than 4300 digits inside a list
        text = f"a {type(value).__name__} holding an integer too large to print"
    return text if len(text) <= SHOWN else text[: SHOWN - 1] + "…"


@dataclasses.dataclass(frozen=True)
class Real:
    """A real number in an interval; open ends unless ``closed_low`` / ``closed_high``.

    ``low`` / ``high`` are numbers, None for unbounded, or another option's name.
    """

    low: Bound = None
    high: Bound = None
    closed_low: bool = False
    closed_high: bool = False
    finite: bool = True
    optional: bool = False  # None accepted (it means "the method's own choice")

    def _interval(self, values: Mapping[str, Any] | None) -> str:
        def end(b: Bound, inf: str) -> str:
            if b is None:
                return inf
            if isinstance(b, str):
                return b if values is None else f"{b} = {values[b]!r}"
            return f"{b:g}"

        lo, hi = end(self.low, "-inf"), end(self.high, "inf")
        return f"{'[' if self.closed_low else '('}{lo}, {hi}{']' if self.closed_high else ')'}"

    def describe(self, values: Mapping[str, Any] | None = None) -> str:
        """The rule in words, e.g. "a real number in (0, 1)"."""
        if self.low == 0 and self.high is None and not self.closed_low:
            what = "a positive finite real number" if self.finite else "a positive real number"
        else:
            what = f"a {'finite ' if self.finite and self.high is None else ''}real number in "
            what += self._interval(values)
        return what + (", or None" if self.optional else "")

    def _inside(self, x: float, low: float | None, high: float | None) -> bool:
        if self.finite and not math.isfinite(x):
            return False
        if low is not None and not (x >= low if self.closed_low else x > low):
            return False
        return high is None or (x <= high if self.closed_high else x < high)

    def check(self, value: Any) -> bool:
        """The type and the numeric bounds (bounds naming options: :meth:`check_related`)."""
        if value is None:
            return self.optional
        if not is_real(value):
            return False
        low = self.low if not isinstance(self.low, str) else None
        high = self.high if not isinstance(self.high, str) else None
        x = as_float(value)  # an integer beyond the float range fits no rule
        return x is not None and self._inside(x, low, high)  # NaN fails every comparison

    def related(self) -> tuple[str, ...]:
        """The options this rule's bounds name."""
        return tuple(b for b in (self.low, self.high) if isinstance(b, str))

    def check_related(self, value: Any, values: Mapping[str, Any]) -> bool:
        """The bounds that name other options, given the (already checked) values."""
        if value is None or not self.related():
            return True
        low = as_float(values[self.low]) if isinstance(self.low, str) else None
        high = as_float(values[self.high]) if isinstance(self.high, str) else None
        x = as_float(value)
        return x is not None and self._inside(x, low, high)


@dataclasses.dataclass(frozen=True)
class Count:
    """An integer (not a bool; 3.0 is refused, a loop would take it for a count) ≥ ``low``,
    and ≤ ``high`` when given (a count handed to C code, e.g. a 32-bit int)."""

    low: int = 1
    high: int | None = None

    def describe(self, values: Mapping[str, Any] | None = None) -> str:
        if self.high is not None:
            return f"an integer in [{self.low}, {self.high}]"
        return "a positive integer" if self.low == 1 else f"an integer >= {self.low}"

    def check(self, value: Any) -> bool:
        if not isinstance(value, numbers.Integral) or _is_bool(value):
            return False
        return value >= self.low and (self.high is None or value <= self.high)


@dataclasses.dataclass(frozen=True)
class Flag:
    """True or False (a bool, not a truthy value such as "maybe" or 1)."""

    optional: bool = False  # None accepted (the method's own choice)

    def describe(self, values: Mapping[str, Any] | None = None) -> str:
        return "True or False" + (", or None" if self.optional else "")

    def check(self, value: Any) -> bool:
        return _is_bool(value) or (self.optional and value is None)


@dataclasses.dataclass(frozen=True)
class Choice:
    """One of a few strings."""

    choices: tuple[str, ...]

    def describe(self, values: Mapping[str, Any] | None = None) -> str:
        return f"one of {self.choices}"

    def check(self, value: Any) -> bool:
        return isinstance(value, str) and value in self.choices


@dataclasses.dataclass(frozen=True)
class RealArray:
    """None, or an array of finite real numbers (its shape is the caller's to check)."""

    what: str = "an array of finite real numbers, or None"

    def describe(self, values: Mapping[str, Any] | None = None) -> str:
        return self.what

    def check(self, value: Any) -> bool:
        if value is None:
            return True
        if isinstance(value, str | bytes) or _is_bool(value):
            return False
        try:
            array = np.asarray(value)
        except (TypeError, ValueError):  # ragged nesting
            return False
        return array.dtype.kind in "iuf" and bool(np.isfinite(array).all())


Rule = Real | Count | Flag | Choice | RealArray


def _refuse(method: str, name: str, rule: Rule, value: Any, values: Mapping | None) -> NoReturn:
    raise SolverError(f"method {method!r}: {name} must be {rule.describe(values)}, "
                      f"got {shown(value)}")  # fmt: skip


def check_options(
    method: str,
    rules: Mapping[str, Rule],
    values: Mapping[str, Any],
    given: Iterable[str] = (),
) -> None:
    """Check every option in ``values`` against its rule in ``rules``.

    Args:
        method: The method's name, for the message.
        rules: Option name -> rule; every key of ``values`` must have one.
        values: The options' values (the defaults with the given ones over them).
        given: The options the caller gave: checked first, so that an inconsistent pair
            (c1 given above the default c2) is reported under the option given.

    Raises:
        SolverError: the first value that breaks its rule, one line naming the method, the
            option, the value and what was expected.
    """
    given = [k for k in given if k in values]
    order = given + [k for k in values if k not in given]
    for name in order:
        if not rules[name].check(values[name]):
            _refuse(method, name, rules[name], values[name], None)
    for name in order:
        rule = rules[name]
        if isinstance(rule, Real) and not rule.check_related(values[name], values):
            _refuse(method, name, rule, values[name], values)


def missing_rules(rules: Mapping[str, Rule], options: Iterable[str]) -> list[str]:
    """The options without a rule (a method must declare one for each: none is unchecked)."""
    return sorted(set(options) - set(rules))
