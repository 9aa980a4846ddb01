"""The import layering of issue 14: each layer imports only those below it, no cycles.

Layers, bottom up (README, Layout): ``models`` and ``solvers`` import none of ours,
``dynamics`` imports only those two, ``harness`` is on top.  Every import statement
counts, including those inside functions (a lazy import is still a dependency).
"""

from __future__ import annotations

import ast
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"models": "models", "solvers": "solvers", "dynamics": "dynamics", "harness": "harness"}
ALLOWED = {
    "models": set(),
    "solvers": set(),
    "dynamics": {"models", "solvers"},
    "harness": {"models", "solvers", "dynamics"},
}


# Inside the harness, bottom up: the shared modules, validation, report folders, then sweeps
# and the benchmark; the command line on top imports any of them.
HARNESS_ALLOWED = {
    "output": set(),
    "refine": set(),
    "multistart": set(),
    "tolerance": set(),
    "swing": set(),
    "validation": {"output", "refine"},  # record.py: a refinement's status names
    # a closed chain's soft ranges: swing's sampling, the verdict's relative tolerance
    "soft_ranges": {"swing", "validation"},
    "report": {"output", "refine", "multistart", "tolerance", "swing", "validation"},
    "sweep": {"output", "refine", "multistart", "tolerance", "swing", "validation", "report"},
    "bench": {"output", "refine", "multistart", "tolerance", "swing", "validation", "report"},
    "cli": {"output", "refine", "multistart", "tolerance", "swing", "validation", "report",
            "sweep", "bench", "soft_ranges"},
}


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return "lienewton." + ".".join(parts)


def _imports(path: Path) -> set[str]:
    """The lienewton modules ``path`` imports (``from lienewton.x import y`` counts as
    ``lienewton.x.y`` when that is a module, else ``lienewton.x``)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("lienewton"))
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.startswith("lienewton"):
                for a in node.names:
                    sub = f"{node.module}.{a.name}"
                    found.add(sub if sub in MODULES else node.module)
            else:
                head = node.module.split(".")[0]
                assert head not in FOLDERS, f"{path}: bare import of {node.module!r}"
        elif isinstance(node, ast.ImportFrom) and node.level:
            raise AssertionError(f"{path}:{node.lineno}: relative import; use lienewton.*")
    return found


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in FOLDERS else None


FILES = [p for f in FOLDERS.values() for p in sorted((ROOT / f).rglob("*.py"))]
MODULES = {_module_name(p) for p in FILES} | {"lienewton"}
GRAPH = {_module_name(p): _imports(p) for p in FILES}


def test_every_layer_imports_only_those_below_it():
    bad = []
    for mod, deps in GRAPH.items():
        own = _layer(mod)
        for dep in deps:
            other = _layer(dep)
            if other is not None and other != own and other not in ALLOWED[own]:
                bad.append(f"{mod} imports {dep} ({own} may import {sorted(ALLOWED[own])})")
    assert not bad, "\n".join(sorted(bad))


def _harness_part(module: str) -> str | None:
    parts = module.split(".")
    return parts[2] if len(parts) > 2 and parts[1] == "harness" else None


def test_harness_subpackages_import_only_those_below_them():
    """validation ← report ← sweep, bench ← cli: each part of the harness imports only the
    parts below it (:data:`HARNESS_ALLOWED`), so a reader meets them in that order."""
    assert set(HARNESS_ALLOWED) == {
        p.stem if p.is_file() else p.name
        for p in (ROOT / "harness").iterdir()
        if (p.suffix == ".py" and p.stem != "__init__") or (p / "__init__.py").is_file()
    }
    bad = []
    for mod, deps in GRAPH.items():
        own = _harness_part(mod)
        if own is None:
            continue
        for dep in deps:
            other = _harness_part(dep)
            if other is not None and other != own and other not in HARNESS_ALLOWED[own]:
                bad.append(f"{mod} imports {dep} ({own} may import "
                           f"{sorted(HARNESS_ALLOWED[own])})")  # fmt: skip
    assert not bad, "\n".join(sorted(bad))


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles():
    # A package's __init__ importing its own submodules is not a cycle of jobs; leave it out
    # of the graph of edges *into* a package (module -> its parent package).
    graph = {
        m: {d for d in deps if not (m.startswith(d + ".") and d in GRAPH)}
        for m, deps in GRAPH.items()
    }
    cycles = _cycles(graph)
    assert not cycles, "\n".join(" <-> ".join(c) for c in cycles)


def test_the_graph_sees_every_module():
    assert "lienewton.dynamics.fast" in GRAPH
    assert "lienewton.models.model" in GRAPH["lienewton.dynamics.objective"] or any(
        d.startswith("lienewton.models") for d in GRAPH["lienewton.dynamics.objective"]
    )



def _bare_imports(tree: ast.AST, depth: int = 0) -> list[int]:
    """Line numbers of imports of a bare layer name in ``tree`` and in any string constant
    that parses as Python containing imports (code run with ``python -c``)."""
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            heads = [a.name.split(".")[0] for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            heads = [node.module.split(".")[0]]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and depth == 0:
            try:
                inner = ast.parse(textwrap.dedent(node.value))
            except SyntaxError:
                continue
            lines += [node.lineno] * len(_bare_imports(inner, depth + 1))
            continue
        else:
            continue
        lines += [node.lineno for h in heads if h in FOLDERS]
    return lines


def test_nothing_imports_a_bare_layer_name():
    """Only ``lienewton`` is installed; run from the repository root, ``import models`` would
    still find the folder and load a second copy of every module, so no code (nor code in a
    string run by a subprocess) may use the bare names."""
    bad = []
    for path in sorted(ROOT.glob("*/**/*.py")):
        if path.relative_to(ROOT).parts[0].startswith("."):
            continue
        tree = ast.parse(path.read_text(), filename=str(path))
        bad += [f"{path.relative_to(ROOT)}:{line}" for line in _bare_imports(tree)]
    assert not bad, "\n".join(bad)


def test_no_package_attribute_shadows_one_of_its_modules():
    """``import lienewton.solvers.newton as m`` must give the module, never a function the
    package re-exports under the module's name."""
    import importlib
    import pkgutil
    import types

    bad = []
    for pkg in ("lienewton.dynamics", "lienewton.models", "lienewton.solvers",
                "lienewton.harness", "lienewton.harness.bench", "lienewton.harness.cli",
                "lienewton.harness.report", "lienewton.harness.sweep",
                "lienewton.harness.validation"):  # fmt: skip
        package = importlib.import_module(pkg)
        for info in pkgutil.iter_modules(package.__path__):
            value = getattr(package, info.name, None)
            if value is not None and not isinstance(value, types.ModuleType):
                bad.append(f"{pkg}.{info.name} is a {type(value).__name__}, not the module")
    assert not bad, "\n".join(bad)
