# SPDX-License-Identifier: GPL-3.0-or-later
"""The import graph of core/ and addon/, read from the source (an AST scan, nothing imported): no cycle between
modules, no import from a lower layer of core to a higher one, no absolute self-import. Imports inside functions
count: a lazy import is still a dependency."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from support import ROOT

CORE_LAYERS = (
    ("foundation", ("core.names", "core.errors", "core.fileio")),
    ("model", ("core.data", "core.cameras", "core.body", "core.curve", "core.motion")),
    ("formats", ("core.formats",)),
    ("solver", ("core.solver",)),
    ("capture", ("core.capture",)),
    ("sample", ("core.sample",)),
    ("cli", ("core.cli", "core.__main__")),
    ("facade", ("core",)),
)
"""The layers of core/, lowest first (docs/architecture.md). A module may import its own layer and the ones below.
A module belongs to the layer of the longest prefix naming it (``core.solver.spline`` -> solve; ``core`` itself,
the package's ``__init__``, is the facade on top)."""


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules(*packages: str) -> dict[str, Path]:
    out = {}
    for pkg in packages:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            if "__pycache__" not in p.parts:
                out[_module_name(p)] = p
    return out


def _imports(name: str, path: Path, known: set) -> list[tuple[str, int]]:
    """(imported module, line) for every import in the file that names one of ``known`` (including imports inside
    functions); ``from pkg import x`` counts as an import of ``pkg.x`` when that is a module, else of ``pkg``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names if a.name.split(".")[0] in ("core", "addon")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                full = ".".join(base + ([node.module] if node.module else []))
            else:
                full = node.module or ""
                if full.split(".")[0] not in ("core", "addon"):
                    continue
            for a in node.names:
                sub = f"{full}.{a.name}"
                out.append((sub if sub in known else full, node.lineno))
    return [(m, line) for m, line in out if m in known or m.split(".")[0] in ("core", "addon")]


def _graph(*packages: str) -> dict[str, dict[str, int]]:
    mods = _modules(*packages)
    known = set(mods)
    graph = {}
    for name, path in mods.items():
        graph[name] = {}
        for target, line in _imports(name, path, known):
            if target != name and target in known:
                graph[name].setdefault(target, line)
    return graph


def _cycles(graph: dict) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return out


def _layer(module: str) -> int:
    best, level = -1, None
    for i, (_, prefixes) in enumerate(CORE_LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best:
                best, level = len(p), i
    assert level is not None, f"{module} is in no layer of CORE_LAYERS: add it"
    return level


def _describe(graph: dict, comp: list) -> str:
    edges = [f"{a} -> {b} (line {graph[a][b]})" for a in comp for b in sorted(graph[a]) if b in comp]
    return "cycle: " + "; ".join(edges)


def test_the_scan_sees_lazy_and_relative_imports():
    """The scanner itself, on known lines: a function-level import, a ``from . import x``, a parent package."""
    g = _graph("core")
    assert "core.solver.targets" in g["core.solver.pipeline"]            # a top-level relative import
    assert "core.curve" in g["core.motion"]                             # inside load_motion (lazy)
    assert "core.cli.solve" in g["core.cli"]                            # from . import capture, sample, solve
    assert "core.errors" in g["core.formats.registry"]                  # from ..errors import ...


def test_core_has_no_cycle():
    g = _graph("core")
    assert not _cycles(g), "\n".join(_describe(g, c) for c in _cycles(g))


def _upward(graph: dict) -> list[str]:
    return [f"{a} ({CORE_LAYERS[_layer(a)][0]}) imports {b} ({CORE_LAYERS[_layer(b)][0]}), line {line}"
            for a, targets in graph.items() for b, line in targets.items() if _layer(b) > _layer(a)]


def test_the_checks_catch_a_cycle_and_an_upward_import():
    g = {"core.names": {"core.solver.pipeline": 3}, "core.solver.pipeline": {"core.solver.targets": 1},
         "core.solver.targets": {"core.solver.pipeline": 9}, "core.data": {"core.names": 2}}
    assert _cycles(g) == [["core.solver.pipeline", "core.solver.targets"]]
    assert _upward(g) == ["core.names (foundation) imports core.solver.pipeline (solver), line 3"]


def test_core_imports_only_downwards():
    bad = _upward(_graph("core"))
    assert not bad, "\n".join(bad)


def test_core_never_imports_the_addon_and_nothing_imports_itself_absolutely():
    mods = _modules("core", "addon")
    bad = []
    for name, path in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else []
            for n in names:
                if n.split(".")[0] in ("core", "addon"):   # breaks as bl_ext.<repo>.<id>: relative imports only
                    bad.append(f"{name}: absolute import of {n}, line {node.lineno}")
        if name.startswith("core."):
            bad += [f"{name} imports {t}" for t, _ in _imports(name, path, set(mods)) if t.startswith("addon")]
    assert not bad, "\n".join(bad)


def test_every_import_names_a_module_that_exists():
    """A relative import of a module that is not there (left behind by a move) fails here, not only when the line
    runs (function-level imports run late)."""
    mods = _modules("core", "addon")
    bad = [f"{name}: imports {t}, line {line}" for name, path in mods.items()
           for t, line in _imports(name, path, set(mods)) if t not in mods]
    assert not bad, "\n".join(bad)


def test_addon_has_no_cycle():
    """The whole add-on, front ends included, with this scanner too (tests/test_addon_layers.py checks its layers)."""
    g = _graph("addon")
    assert not _cycles(g), "\n".join(_describe(g, c) for c in _cycles(g))
