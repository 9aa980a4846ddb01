"""The method registry: every method, built-in or plugin, is an entry point of one group.

A distribution offers methods by naming them in the entry-point group ``lienewton.solvers``
(as pytest finds plugins in ``pytest11``)::

    [project.entry-points."lienewton.solvers"]
    my_method = "my_package.my_module:SPEC"      # a MethodSpec, or a bare callable

The six built-in methods are registered the same way in lienewton's own pyproject.toml, so
there is one registry (:data:`BUILTINS` lists them; the registry falls back to it, with a
marked origin, only when lienewton's own entry points are not installed, e.g. a stale
editable install).

An entry point names either

* a :class:`MethodSpec`: the method function with its declared options, capabilities
  (``supports``, vocabulary :data:`SUPPORTS`) and needs of the objective (``needs``,
  vocabulary :data:`NEEDS`); or
* a bare callable with the method signature (:mod:`lienewton.solvers.driver`)::

      method(problem, x0, *, tol, criterion, max_time, callback, output, **options) -> Result

  Its options are its keyword-only parameters other than the common ones
  (:data:`COMMON`), or "everything" (``options=None``) if it takes ``**options``. It is
  assumed to support ``{"bounds", "banded_hessian", "dense_hessian"}`` (any unconstrained
  objective, as before the registry) and to need only ``fun``; register a MethodSpec to
  declare more (e.g. "constraints") or less.

Loading is lazy: importing :mod:`lienewton.solvers` reads no entry points. The first use
of the registry (:data:`lienewton.solvers.METHODS`, :func:`list_methods`, ``minimize`` with
a name) reads the group's metadata (a scan of the installed distributions, about 20 ms) and
imports only the plugin modules it needs: :func:`get` loads one entry, a listing loads all.
:func:`method_names` needs no imports at all (for help texts). A plugin that fails to load,
or names an object that is neither a MethodSpec nor callable, stays in the registry as an
entry with its error string; using it raises :class:`SolverError` with the reason, and it
is not in ``METHODS`` (the working methods only).

Order: the built-ins in :data:`BUILTINS` order, then every other name alphabetically. Two
entry points with one name: lienewton's wins, else the first found; the other is listed
with an error.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import inspect
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any

import numpy as np

from lienewton.solvers.constraints import constraints_of
from lienewton.solvers.errors import SolverError

GROUP = "lienewton.solvers"

# The built-in methods and their entry-point targets, in the registry's order. The same
# table is in pyproject.toml (tests/test_solvers_registry.py holds them equal).
BUILTINS: dict[str, str] = {
    "steepest_descent": "lienewton.solvers.steepest_descent:SPEC",
    "newton": "lienewton.solvers.newton:SPEC",
    "bfgs": "lienewton.solvers.bfgs:SPEC",
    "fd_newton": "lienewton.solvers.fd_newton:SPEC",
    "fd_newton_f": "lienewton.solvers.fd_newton:SPEC_F",
    "fd_bfgs": "lienewton.solvers.fd_bfgs:SPEC",
}

# What a method can take (``MethodSpec.supports``).
SUPPORTS: dict[str, str] = {
    "bounds": "honours the box bounds lower <= x <= upper",
    "constraints": "solves objectives with general constraints lower <= c(x) <= upper "
    "(objective.constraints; lienewton.solvers.constraints)",
    "banded_hessian": "uses a BandedHessian from hess in O(N b^2)",
    "dense_hessian": "accepts a dense (N, N) Hessian from hess",
    "gauss_newton": "accepts minimize(..., gauss_newton=True)",
    "gradient": "uses the objective's analytic gradient",
    "fun_only": "works from function values alone",
}
# What a method calls on the objective (``MethodSpec.needs``).
NEEDS = ("fun", "grad", "hess")
# minimize()'s own keywords: never a method option.
COMMON = frozenset(
    {"tol", "max_iter", "criterion", "max_time", "callback", "output", "gauss_newton"}
)
CALLABLE_SUPPORTS = frozenset({"bounds", "banded_hessian", "dense_hessian"})
CALLABLE_NEEDS = frozenset({"fun"})

Method = Callable[..., Any]


def _vocabulary(kind: str, values: Iterable[str], allowed: Iterable[str]) -> frozenset[str]:
    out = frozenset(values)
    unknown = sorted(out - set(allowed))
    if unknown:
        raise SolverError(
            f"MethodSpec {kind} {', '.join(map(repr, unknown))} unknown; "
            f"expected some of {', '.join(allowed)}"
        )
    return out


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """A registered method: the function and what it declares about itself.

    Attributes:
        name: The registry name (``minimize(problem, method=name)``).
        fn: The method, ``fn(problem, x0, *, tol, criterion, max_time, callback, output,
            [max_iter,] **options) -> Result``.
        origin: The distribution that provides it, "name version" (filled in from the
            entry point when empty).
        options: Names of its own options (keywords beyond :data:`COMMON`), or None if it
            takes ``**options``: every option is then passed through unchecked.
        supports: Capabilities, a subset of :data:`SUPPORTS`.
        needs: What it calls on the objective, a subset of :data:`NEEDS`.
        check_options: ``check_options(options)`` checks option values (name -> value,
            as ``fn`` would get them) with no problem at hand, and raises
            :class:`SolverError` naming the option and what was expected, exactly as
            ``fn`` would; a sweep calls it when its file is read, so a bad value is
            refused before any run.  None: values are checked only when ``fn`` runs.
    """

    name: str
    fn: Method
    origin: str = ""
    options: frozenset[str] | None = frozenset()
    supports: frozenset[str] = CALLABLE_SUPPORTS
    needs: frozenset[str] = CALLABLE_NEEDS
    check_options: Callable[[Mapping[str, Any]], None] | None = None

    def __post_init__(self) -> None:
        # Normalise iterables to frozensets at construction (the dataclass is frozen).
        if not callable(self.fn):
            raise SolverError(f"MethodSpec {self.name!r}: fn is not callable")
        if self.check_options is not None and not callable(self.check_options):
            raise SolverError(f"MethodSpec {self.name!r}: check_options is not callable")
        if self.options is not None:
            object.__setattr__(self, "options", frozenset(self.options) - COMMON)
        object.__setattr__(self, "supports", _vocabulary("supports", self.supports, SUPPORTS))
        object.__setattr__(self, "needs", _vocabulary("needs", self.needs, NEEDS))

    @classmethod
    def from_callable(cls, name: str, fn: Method, origin: str = "") -> MethodSpec:
        """The spec of a bare callable: options from its keyword-only parameters (None if
        it takes ``**options``), the default supports and needs (module docstring)."""
        return cls(name, fn, origin, callable_options(fn))


def callable_options(fn: Method) -> frozenset[str] | None:
    """A callable's options: its keyword-only parameters minus :data:`COMMON`, or None if
    it takes ``**options`` (or has no inspectable signature)."""
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return None
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        return None
    return frozenset(p.name for p in params if p.kind is inspect.Parameter.KEYWORD_ONLY) - COMMON


@dataclasses.dataclass(frozen=True)
class MethodEntry:
    """One entry of the registry, working or not.

    Attributes:
        name: The entry point's name.
        target: What it points at, "module:attribute".
        origin: "distribution version" that declares it ("" if unknown).
        spec: The loaded :class:`MethodSpec`, None if loading failed.
        error: Why it cannot be used ("" for a working entry).
    """

    name: str
    target: str
    origin: str
    spec: MethodSpec | None
    error: str = ""

    @property
    def working(self) -> bool:
        """True if the entry loaded and can be used."""
        return self.spec is not None and not self.error

    @property
    def options(self) -> tuple[str, ...] | None:
        """Sorted option names, None for "everything" (or an entry that did not load)."""
        if self.spec is None or self.spec.options is None:
            return None
        return tuple(sorted(self.spec.options))

    @property
    def supports(self) -> tuple[str, ...]:
        """Sorted capabilities (empty for an entry that did not load)."""
        return () if self.spec is None else tuple(sorted(self.spec.supports))

    @property
    def needs(self) -> tuple[str, ...]:
        """What it calls on the objective, in :data:`NEEDS` order."""
        return () if self.spec is None else tuple(n for n in NEEDS if n in self.spec.needs)


FALLBACK_ORIGIN = "lienewton (built-in fallback: its entry points are not installed)"


def _origin(ep: importlib.metadata.EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return FALLBACK_ORIGIN if BUILTINS.get(ep.name) == ep.value else ""
    return f"{dist.name} {dist.version}"


def _ours(origin: str) -> bool:
    return origin == FALLBACK_ORIGIN or origin.split(" ")[0] == "lienewton"


def is_ours(spec: MethodSpec) -> bool:
    """True for one of lienewton's own methods: its origin is ours, or (a callable given
    as the method) its function is lienewton's, read from its module without loading
    the registry's other entries."""
    return _ours(spec.origin) or getattr(spec.fn, "__module__", "").startswith("lienewton.")


def _load(ep: importlib.metadata.EntryPoint, origin: str) -> MethodEntry:
    """Import the entry point's object and make it a MethodSpec, or record why not."""
    try:
        obj = ep.load()
    except Exception as err:  # a plugin may fail in any way; keep the reason, never drop it
        return MethodEntry(ep.name, ep.value, origin, None, f"{type(err).__name__}: {err}")
    try:
        if isinstance(obj, MethodSpec):
            if obj.name != ep.name:
                raise SolverError(f"entry point {ep.name!r} names a MethodSpec called {obj.name!r}")
            spec = obj if obj.origin else dataclasses.replace(obj, origin=origin)
        elif callable(obj):
            spec = MethodSpec.from_callable(ep.name, obj, origin)
        else:
            raise SolverError(
                f"{ep.value} is a {type(obj).__name__}, neither a MethodSpec nor callable"
            )
    except SolverError as err:
        return MethodEntry(ep.name, ep.value, origin, None, str(err))
    return MethodEntry(ep.name, ep.value, spec.origin, spec)


class Registry:
    """The entries of a set of entry points, each loaded on first use.

    Args:
        entry_points: ``importlib.metadata.EntryPoint`` objects of the group (tests pass
            in-memory ones).
    """

    def __init__(self, entry_points: Iterable[importlib.metadata.EntryPoint]) -> None:
        groups: dict[str, list[tuple[importlib.metadata.EntryPoint, str]]] = {}
        for ep in entry_points:
            groups.setdefault(ep.name, []).append((ep, _origin(ep)))
        for eps in groups.values():
            # lienewton's own entry wins a clash (a plugin cannot shadow a built-in).
            eps.sort(key=lambda item: not _ours(item[1]))
        builtin = [name for name in BUILTINS if name in groups]
        others = sorted(set(groups) - set(BUILTINS))
        self._groups = {name: groups[name] for name in builtin + others}
        self._loaded: dict[str, tuple[MethodEntry, ...]] = {}

    def names(self) -> tuple[str, ...]:
        """Every registered name, in registry order, without importing anything."""
        return tuple(self._groups)

    def _entries_of(self, name: str) -> tuple[MethodEntry, ...]:
        if name not in self._loaded:
            (first, first_origin), *rest = self._groups[name]
            entry = _load(first, first_origin)
            shadowed = tuple(
                MethodEntry(
                    name, ep.value, origin, None,
                    f"duplicate name: {name!r} is provided by {entry.origin or entry.target}",
                )
                for ep, origin in rest
            )  # fmt: skip
            self._loaded[name] = (entry, *shadowed)
        return self._loaded[name]

    def entry(self, name: str) -> MethodEntry | None:
        """The entry that owns ``name`` (loaded now if need be), None if unregistered."""
        return self._entries_of(name)[0] if name in self._groups else None

    def entries(self) -> tuple[MethodEntry, ...]:
        """Every entry (working or not, duplicates included), loading them all."""
        return tuple(e for name in self._groups for e in self._entries_of(name))

    def working(self) -> tuple[MethodSpec, ...]:
        """The specs of the working entries, in registry order."""
        out = []
        for name in self._groups:
            entry = self.entry(name)
            if entry is not None and entry.working:
                out.append(entry.spec)
        return tuple(out)

    def spec(self, name: str) -> MethodSpec:
        """The working spec called ``name``.

        Raises:
            SolverError: unknown name (the valid ones listed) or a broken entry (its error).
        """
        entry = self.entry(name)
        if entry is None:
            valid = ", ".join(s.name for s in self.working())
            raise SolverError(
                f"unknown method {name!r}; valid methods: {valid}, "
                "or a callable with the same signature"
            )
        why = self.failure(name)
        if why is not None:
            raise SolverError(why)
        assert entry.spec is not None
        return entry.spec

    def failure(self, name: str, noun: str = "method") -> str | None:
        """Why a registered ``name`` cannot be used, one line: "method 'x' is registered
        (module:SPEC from dist 1.0) but broken: it failed to load, so it cannot be used:
        ModuleNotFoundError: ..." (``noun``: "solver" for the command line); None for a
        working entry or an unregistered name (that is an unknown one)."""
        entry = self.entry(name)
        if entry is None or entry.working:
            return None
        return (f"{noun} {name!r} is registered ({entry.target} from "
                f"{entry.origin or 'unknown origin'}) but broken: it failed to load, so it "
                f"cannot be used: {entry.error}")  # fmt: skip


def discover() -> list[importlib.metadata.EntryPoint]:
    """The group's entry points from the installed metadata, plus :data:`BUILTINS` as
    fallback entries (origin "lienewton (built-in fallback ...)") for built-in names that
    lienewton's own metadata lacks (an install older than the registry)."""
    found = list(importlib.metadata.entry_points(group=GROUP))
    ours = {ep.name for ep in found if _ours(_origin(ep))}
    missing = [name for name in BUILTINS if name not in ours]
    found += [importlib.metadata.EntryPoint(name, BUILTINS[name], GROUP) for name in missing]
    return found


class _Cache:
    """The process-wide registry, built on first use (:func:`registry`)."""

    def __init__(self) -> None:
        self.registry: Registry | None = None


_CACHE = _Cache()


def registry() -> Registry:
    """The registry of the installed entry points (built on first call)."""
    if _CACHE.registry is None:
        _CACHE.registry = Registry(discover())
    return _CACHE.registry


def reload() -> Registry:
    """Forget the registry and read the entry points again (after installing a plugin, or
    in tests that replace :func:`discover`)."""
    _CACHE.registry = None
    return registry()


def get(name: str) -> MethodSpec:
    """The working method ``name`` (loads only that entry).

    Raises:
        SolverError: unknown or broken (:meth:`Registry.spec`).
    """
    return registry().spec(name)


def load_failure(name: str, noun: str = "method") -> str | None:
    """Why the registered ``name`` failed to load (:meth:`Registry.failure`); None if it
    works or is not registered. The command line's "unknown solver" is for the latter."""
    return registry().failure(name, noun)


def list_methods() -> tuple[MethodEntry, ...]:
    """Every entry of the registry, working or not, with its origin, options, supports,
    needs and error: what ``lienewton solvers`` prints."""
    return registry().entries()


def method_names() -> tuple[str, ...]:
    """Every registered name without importing any plugin (for help texts); a name may
    belong to a broken entry."""
    return registry().names()


def fun_only_methods() -> tuple[str, ...]:
    """The working methods that work from ``fun`` alone ("fun_only" in supports)."""
    return tuple(s.name for s in registry().working() if "fun_only" in s.supports)


class MethodMapping(Mapping[str, Method]):
    """Read-only name → function of the working methods, loaded on first use
    (:data:`lienewton.solvers.METHODS`). ``name in METHODS`` loads only that entry."""

    def __getitem__(self, name: str) -> Method:
        if not isinstance(name, str):
            raise KeyError(name)
        entry = registry().entry(name)
        if entry is None or not entry.working:
            raise KeyError(name)
        assert entry.spec is not None
        return entry.spec.fn

    def __iter__(self) -> Iterator[str]:
        return iter([s.name for s in registry().working()])

    def __len__(self) -> int:
        return len(registry().working())

    def __repr__(self) -> str:
        return f"METHODS({', '.join(self)})"


METHODS = MethodMapping()


def _problem_gaps(spec: MethodSpec, problem: Any) -> tuple[list[str], str]:
    """(missing objective attributes, other reason) that keep ``spec`` from ``problem``."""
    from_needs = [a for a in NEEDS if a in spec.needs and a != "fun"]
    base = ["n", "x0", "lower", "upper", "bandwidth", "fun"]
    missing = [a for a in base + from_needs if not hasattr(problem, a)]
    if missing:
        return missing, ""
    cons = constraints_of(problem)
    if cons is not None and "constraints" not in spec.supports:
        return [], (
            f"the problem has {int(cons.m)} constraint rows and {spec.name!r} does not "
            "support constraints"
        )
    bounded = any(
        getattr(problem, side, None) is not None and _finite(getattr(problem, side))
        for side in ("lower", "upper")
    )
    if bounded and "bounds" not in spec.supports:
        return [], f"the problem has bounds and {spec.name!r} does not support bounds"
    if "hess" in spec.needs:
        banded = getattr(problem, "bandwidth", None) is not None
        kind = "banded_hessian" if banded else "dense_hessian"
        if kind not in spec.supports:
            what = "a banded" if banded else "a dense"
            return [], f"the problem has {what} Hessian and {spec.name!r} does not take one"
    return [], ""


def _finite(bounds: Any) -> bool:
    return bool(np.isfinite(np.asarray(bounds, dtype=float)).any())


def able(problem: Any) -> tuple[str, ...]:
    """The working methods that can take ``problem`` (supports and needs)."""
    return tuple(s.name for s in registry().working() if _problem_gaps(s, problem) == ([], ""))


def check_supports(method: str | MethodSpec, problem: Any) -> MethodSpec:
    """Check that a method can take ``problem``: the attributes it needs (``fun``, ``grad``,
    ``hess`` and the Objective fields), constraints, bounds and the Hessian's kind.

    Args:
        method: A registered name or a MethodSpec.
        problem: The objective.

    Returns:
        The method's spec.

    Raises:
        SolverError: one line naming what is missing and the methods that can take the
            problem, e.g. "method 'fd_bfgs' cannot take this problem (methods that can:
            steepest_descent, newton, bfgs): the problem has 3 constraint rows and
            'fd_bfgs' does not support constraints".
    """
    spec = get(method) if isinstance(method, str) else method
    missing, reason = _problem_gaps(spec, problem)
    if not missing and not reason:
        return spec
    can = ", ".join(able(problem)) or "none"
    head = f"method {spec.name!r} cannot take this problem (methods that can: {can})"
    if missing:
        raise SolverError(
            f"{head}: problem does not implement Objective; missing: {', '.join(missing)}"
        )
    raise SolverError(f"{head}: {reason}")
