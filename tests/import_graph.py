# SPDX-License-Identifier: GPL-3.0-or-later
"""The one import-graph scanner of the layer tests (tests/test_import_graph.py for core/, tests/test_addon_layers.py
for addon/): every import statement of a package read with ``ast`` (nothing is imported), wherever it is (a
function-level import is a dependency too), relative imports resolved against the extension root, and cycles found
with Tarjan's strongly connected components."""

from __future__ import annotations

import ast
from pathlib import Path


def modules(*roots: Path) -> dict[str, Path]:
    """``{dotted module name: path}`` of the packages at ``roots`` (each named ``root.name``, relative to its parent:
    the extension root, where core/ and addon/ sit side by side)."""
    out = {}
    for root in roots:
        for p in sorted(root.rglob("*.py")):
            if "__pycache__" in p.parts:
                continue
            parts = list(p.relative_to(root.parent).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


def _package(module: str, path: Path) -> str:
    return module if path.name == "__init__.py" else module.rpartition(".")[0]


def _resolve(module: str, path: Path, node: ast.ImportFrom, known: dict) -> list:
    """Modules a ``from ... import ...`` names: ``from pkg import x`` is ``pkg.x`` when that is a module, else
    ``pkg``; relative imports resolved (above the top package is the extension root, where ``core`` is)."""
    if node.level == 0:
        target = node.module or ""
    else:
        parts = _package(module, path).split(".")
        drop = node.level - 1
        base = parts[:len(parts) - drop] if drop < len(parts) else []
        target = ".".join(base + ([node.module] if node.module else []))
    out = []
    for alias in node.names:
        sub = f"{target}.{alias.name}" if target else alias.name
        out.append(sub if sub in known else target)
    return out


def imports(known: dict) -> dict:
    """``{module: {(imported module, line, lazy)}}`` of every import statement of every module in ``known``
    (``lazy``: not at the module's top level). A ``_MODULES = ("x", ...)`` tuple (addon/__init__.py's registration
    order, imported with importlib) counts as imports of those modules of its package."""
    graph = {}
    for module, path in known.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        found = set()
        toplevel = {id(n) for n in tree.body}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                found |= {(a.name, node.lineno, id(node) not in toplevel) for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                found |= {(m, node.lineno, id(node) not in toplevel) for m in _resolve(module, path, node, known)}
            elif isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "_MODULES"
                                                      for t in node.targets):
                names = ast.literal_eval(node.value)
                found |= {(f"{_package(module, path)}.{n}", node.lineno, True) for n in names}
        graph[module] = found
    return graph


def internal_edges(graph: dict, known: dict) -> dict:
    """``{module: {imported module of known: first line}}`` (imports of anything else left out)."""
    out = {}
    for m, found in graph.items():
        edges = {}
        for target, line, _ in sorted(found, key=lambda x: x[1]):
            if target in known and target != m:
                edges.setdefault(target, line)
        out[m] = edges
    return out


def edges_of(*roots: Path) -> dict:
    """The internal import graph of the packages at ``roots``: ``internal_edges(imports(known), known)``."""
    known = modules(*roots)
    return internal_edges(imports(known), known)


def cycles(edges: dict) -> list:
    """Every import cycle, each as the sorted list of modules around it (Tarjan's strongly connected components of
    more than one module, iterative)."""
    index, low, on, stack, out = {}, {}, set(), [], []
    for root in sorted(edges):
        if root in index:
            continue
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        work = [(root, iter(sorted(edges.get(root, {}))))]
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges.get(w, {})))))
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


def describe(edges: dict, comp: list) -> str:
    """One cycle in words: every edge inside it with its line."""
    return "cycle: " + "; ".join(f"{a} -> {b} (line {edges[a][b]})" for a in comp for b in sorted(edges[a])
                                 if b in comp)
