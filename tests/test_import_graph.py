# SPDX-License-Identifier: GPL-3.0-or-later
"""The import graph of core/ and addon/, read from the source (tests/import_graph.py's AST scan, nothing imported):
no cycle between modules, no import from a lower layer of core to a higher one, no absolute self-import. Imports
inside functions count: a lazy import is still a dependency."""

from __future__ import annotations

import ast

from import_graph import cycles, describe, edges_of, imports, modules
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


def _graph(*packages: str) -> dict[str, dict[str, int]]:
    """``{module: {imported module: line}}`` of the packages (tests/import_graph.py's scan)."""
    return edges_of(*(ROOT / p for p in packages))


def _layer(module: str) -> int:
    best, level = -1, None
    for i, (_, prefixes) in enumerate(CORE_LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best:
                best, level = len(p), i
    assert level is not None, f"{module} is in no layer of CORE_LAYERS: add it"
    return level


def test_the_scan_sees_lazy_and_relative_imports():
    """The scanner itself, on known lines: a function-level import, a ``from . import x``, a parent package."""
    g = _graph("core")
    assert "core.solver.targets" in g["core.solver.pipeline"]            # a top-level relative import
    assert "core.curve" in g["core.motion"]                             # inside load_motion (lazy)
    assert "core.cli.solve" in g["core.cli"]                            # from . import capture, sample, solve
    assert "core.errors" in g["core.formats.registry"]                  # from ..errors import ...


def test_core_has_no_cycle():
    g = _graph("core")
    assert not cycles(g), "\n".join(describe(g, c) for c in cycles(g))


def _upward(graph: dict) -> list[str]:
    return [f"{a} ({CORE_LAYERS[_layer(a)][0]}) imports {b} ({CORE_LAYERS[_layer(b)][0]}), line {line}"
            for a, targets in graph.items() for b, line in targets.items() if _layer(b) > _layer(a)]


def test_the_checks_catch_a_cycle_and_an_upward_import():
    g = {"core.names": {"core.solver.pipeline": 3}, "core.solver.pipeline": {"core.solver.targets": 1},
         "core.solver.targets": {"core.solver.pipeline": 9}, "core.data": {"core.names": 2}}
    assert cycles(g) == [["core.solver.pipeline", "core.solver.targets"]]
    assert _upward(g) == ["core.names (foundation) imports core.solver.pipeline (solver), line 3"]


def test_core_imports_only_downwards():
    bad = _upward(_graph("core"))
    assert not bad, "\n".join(bad)


def _foreign(graph: dict) -> dict:
    """``{module: [(imported core/addon module, line)]}``: the imports of our packages, known or not."""
    return {m: sorted((t, line) for t, line, _ in found if t.split(".")[0] in ("core", "addon"))
            for m, found in graph.items()}


def test_core_never_imports_the_addon_and_nothing_imports_itself_absolutely():
    mods = modules(ROOT / "core", ROOT / "addon")
    ours = _foreign(imports(mods))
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
            bad += [f"{name} imports {t}" for t, _ in ours[name] if t.startswith("addon")]
    assert not bad, "\n".join(bad)


def test_every_import_names_a_module_that_exists():
    """A relative import of a module that is not there (left behind by a move) fails here, not only when the line
    runs (function-level imports run late)."""
    mods = modules(ROOT / "core", ROOT / "addon")
    bad = [f"{name}: imports {t}, line {line}" for name, found in _foreign(imports(mods)).items()
           for t, line in found if t not in mods]
    assert not bad, "\n".join(bad)


def test_addon_has_no_cycle():
    """The whole add-on, front ends included, with this scanner too (tests/test_addon_layers.py checks its layers)."""
    g = _graph("addon")
    assert not cycles(g), "\n".join(describe(g, c) for c in cycles(g))
