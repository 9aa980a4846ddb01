"""IPOPT's options, read from the installed IPOPT, and the check of the options given.

IPOPT refuses an unknown option or a bad value only after printing its own complaint
(and the option's documentation) to the process's stdout, whatever ``print_level`` says.
So the ``ipopt`` adapter checks every option it was given here first and refuses a bad one
with one line of our own; IPOPT then only sees options it accepts, and prints nothing.

The table (:func:`option_table`: name, type, range or settings) is IPOPT's own
documentation of the installed version (``print_options_documentation`` in doxygen form,
advanced options included), read once per process from a child Python whose stdout is
a pipe, so that nothing reaches ours; it is read only when options are given.

Refused whatever their value (:data:`REFUSED`): the options that make IPOPT read or write
a file (``output_file`` and its ``file_print_level`` / ``file_append``,
``option_file_name``, the linear-solver libraries ``hsllib`` / ``pardisolib``, any other
option whose name says "file" or ends in "lib"), and ``linear_solver=ma77`` (out of core,
it writes temporary files): lienewton reports IPOPT's iterations itself and writes files
only under an output folder. The adapter also sets ``option_file_name`` to "" so that an
``ipopt.opt`` in the working directory is not read.

IPOPT's printing options (``print_level``, ``print_timing_statistics``, ...) are allowed:
IPOPT's log then goes to the process's stdout (docs/solvers.md).
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import html
import math
import numbers
import re
import subprocess
import sys
from typing import Any

from lienewton.solvers.errors import SolverError
from lienewton.solvers.options_check import as_float, is_real, shown

INT_MAX = 2**31 - 1  # IPOPT's Index is a C int
WHY = ("lienewton reports IPOPT's iterations itself (the result's history) and writes files "
       "only under an output folder")  # fmt: skip
REFUSED: dict[str, str] = {
    "output_file": "IPOPT would write its log to that file",
    "file_print_level": "it is the level of output_file's log",
    "file_append": "it appends output_file's log",
    "option_file_name": "IPOPT would read options from that file",
    "hsllib": "IPOPT would load that library file",
    "pardisolib": "IPOPT would load that library file",
}
REFUSED_SETTINGS: dict[tuple[str, str], str] = {
    ("linear_solver", "ma77"): "HSL_MA77 works out of core, writing temporary files",
}
_SCRIPT = """
import numpy as np, cyipopt
class P:
    def objective(self, x): return float(x @ x)
    def gradient(self, x): return 2 * x
    def constraints(self, x): return np.zeros(0)
    def jacobian(self, x): return np.zeros(0)
nlp = cyipopt.Problem(n=1, m=0, problem_obj=P(), lb=[-1.0], ub=[1.0])
for k, v in (("option_file_name", ""), ("sb", "yes"),
             ("print_options_documentation", "yes"), ("print_options_mode", "doxygen"),
             ("print_advanced_options", "yes"), ("hessian_approximation", "limited-memory"),
             ("max_iter", 0)):
    nlp.add_option(k, v)
nlp.solve(np.array([0.5]))
"""


@dataclasses.dataclass(frozen=True)
class Option:
    """One IPOPT option: ``kind`` "real", "integer" or "string"; a number's range (None
    for unbounded, ``*_closed`` for ≤), a string's settings (None: any string)."""

    name: str
    kind: str
    low: float | None = None
    high: float | None = None
    low_closed: bool = False
    high_closed: bool = False
    settings: tuple[str, ...] | None = None

    def describe(self, label: str | None = None) -> str:
        """What a value must be, e.g. "an integer with 0 <= print_level <= 12" (the option
        named ``label``, default its name)."""
        if self.kind == "string":
            return "a string" if self.settings is None else f"one of {', '.join(self.settings)}"
        what = "a real number" if self.kind == "real" else "an integer"
        lo = "" if self.low is None else f"{self.low:g} {'<=' if self.low_closed else '<'} "
        hi = "" if self.high is None else f" {'<=' if self.high_closed else '<'} {self.high:g}"
        return f"{what} with {lo}{label or self.name}{hi}" if lo or hi else what

    def inside(self, x: float) -> bool:
        if self.low is not None and not (x >= self.low if self.low_closed else x > self.low):
            return False
        return self.high is None or (x <= self.high if self.high_closed else x < self.high)


# Undocumented options IPOPT takes (``sb``: suppress the banner).
HIDDEN: dict[str, Option] = {"sb": Option("sb", "string", settings=("yes", "no"))}


def _number(text: str) -> float:
    """A number as IPOPT's doxygen prints it: "0.5", "10<sup>-08</sup>",
    "5 &middot; 10<sup>+06</sup>", "-10<sup>+19</sup>", "+inf"."""
    text = text.strip()
    m = re.fullmatch(r"(?:(-?[\d.]+) &middot; )?(-?)10<sup>([+-]\d+)</sup>", text)
    if m:
        mantissa = float(m[1]) if m[1] else 1.0
        return (-1.0 if m[2] else 1.0) * mantissa * 10.0 ** int(m[3])
    return float(text)


_OP = r"(&le;|<)"


def parse(doc: str) -> dict[str, Option]:
    """The options of IPOPT's doxygen documentation (:data:`_SCRIPT`'s output).

    Raises:
        SolverError: an entry whose type or range is not understood.
    """
    table: dict[str, Option] = {}
    for block in doc.split("\\anchor OPT_")[1:]:
        name_m = re.search(r"<strong>([A-Za-z0-9_]+)</strong>", block)
        if name_m is None:
            continue
        name = name_m[1]
        num = re.search(r"The valid range for this (real|integer) option is (.*?) and its "
                        r"default value is", block, re.S)  # fmt: skip
        if num:
            kind, span = num[1], " ".join(num[2].split())
            if span == "unrestricted":
                table[name] = Option(name, kind)
                continue
            m = re.fullmatch(rf"(?:(.+?) {_OP} )?{re.escape(name)}(?: {_OP} (.+))?", span)
            if m is None:
                raise SolverError(f"IPOPT's documentation of {name}: range {span!r} not understood")
            lo, lop, hop, hi = m.groups()
            table[name] = Option(
                name, kind,
                low=None if lo is None else _number(lo), high=None if hi is None else _number(hi),
                low_closed=lop == "&le;", high_closed=hop == "&le;",
            )  # fmt: skip
            continue
        inline = re.search(r"^Possible values: (.+)$", block, re.M)  # "yes, no"
        values = inline[1].split(", ") if inline else re.findall(r"^ - ([^:\n]+):", block, re.M)
        if not values:
            raise SolverError(f"IPOPT's documentation of {name}: its type is not understood")
        values = [html.unescape(v.strip()) for v in values]
        table[name] = Option(name, "string", settings=None if "*" in values else tuple(values))
    return table


@functools.cache
def option_table() -> dict[str, Option]:
    """The installed IPOPT's options (module docstring), read once per process.

    Raises:
        SolverError: the child Python failed or printed no documentation.
    """
    try:
        done = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True,
                              text=True, timeout=120, stdin=subprocess.DEVNULL)  # fmt: skip
    except (OSError, subprocess.SubprocessError) as err:
        raise SolverError(f"method 'ipopt': could not read IPOPT's option list to check the "
                          f"options given: {err}") from None  # fmt: skip
    table = parse(done.stdout)
    if not table:
        tail = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise SolverError(f"method 'ipopt': could not read IPOPT's option list to check the "
                          f"options given (exit {done.returncode}: {tail})")  # fmt: skip
    return {**table, **HIDDEN}


def refusal(name: str, table: dict[str, Option]) -> str | None:
    """Why option ``name`` is refused whatever its value (module docstring), None if not."""
    if name in REFUSED:
        return REFUSED[name]
    if name in table and ("file" in name or name.endswith("lib")):
        return "it concerns a file IPOPT reads or writes"
    return None


def checked(given: dict[str, Any], shown_as: dict[str, str] | None = None) -> dict[str, Any]:
    """The options given, checked against :func:`option_table` and converted to the type
    IPOPT takes (an integer for a real option becomes a float; True/False "yes"/"no").

    Args:
        given: IPOPT option name -> value.
        shown_as: How to name an option in a message (``tol`` is given as ``ipopt_tol``).

    Raises:
        SolverError: one line naming the option: refused (a file), unknown, or a value of
            the wrong type or out of IPOPT's range.
    """
    if not given:
        return {}
    table = option_table()
    shown_as = shown_as or {}
    out: dict[str, Any] = {}
    for name, value in given.items():
        label = shown_as.get(name, name)
        why = refusal(name, table)
        if why is not None:
            raise SolverError(f"method 'ipopt': option {label} is refused ({why}): {WHY}")
        option = table.get(name)
        if option is None:
            near = difflib.get_close_matches(name, list(table), n=3, cutoff=0.75)
            hint = f"; did you mean {', '.join(near)}?" if near else ""
            raise SolverError(f"method 'ipopt': {label} is not an option of the installed "
                              f"IPOPT (its options reference lists them){hint}")  # fmt: skip
        out[name] = _value(option, label, value)
    return out


def _value(option: Option, label: str, value: Any) -> Any:
    def refuse() -> SolverError:
        return SolverError(f"method 'ipopt': IPOPT option {label} must be "
                           f"{option.describe(label)}, got {shown(value)}")  # fmt: skip

    if option.kind == "string":
        if isinstance(value, bool) and option.settings == ("yes", "no"):
            value = "yes" if value else "no"
        if not isinstance(value, str):
            raise refuse()
        if option.settings is not None and value.lower() not in option.settings:
            raise refuse()
        why = REFUSED_SETTINGS.get((option.name, value.lower()))
        if why is not None:
            raise SolverError(f"method 'ipopt': {label}={value} is refused ({why}): {WHY}")
        return value
    if option.kind == "integer":
        if not isinstance(value, numbers.Integral) or isinstance(value, bool) or \
                not -INT_MAX - 1 <= value <= INT_MAX or not option.inside(int(value)):  # fmt: skip
            raise refuse()
        return int(value)
    x = as_float(value) if is_real(value) else None
    if x is None or math.isnan(x) or not option.inside(x):
        raise refuse()
    return x
