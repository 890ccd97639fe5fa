# SPDX-License-Identifier: GPL-3.0-or-later
"""The add-on's import graph (addon/, read with ast, nothing imported): no cycle, and no import from a lower layer
to a higher one (docs/addon_architecture.md).

Every module of addon/ has a place (feature, layer):

* features, lowest first: ``common`` (shared by both), ``capture_setup``, ``retarget``, then the front ends
  (``addon/__init__.py`` = the registration order, ``cli``, ``batch``);
* layers inside a feature, lowest first: ``work`` (every module that is not one of the three below),
  ``props`` (the settings stored in the file and the one function each that reads them), ``ops``, ``panels``.

A module may import a module of a lower or the same feature, at a lower or the same layer (so ``retarget.props``
may use ``capture_setup.props``, never the reverse; ``ops`` may use ``props`` and the work, never ``panels``).
Function-level (lazy) imports count as much as module-level ones; ``addon/__init__.py``'s ``_MODULES`` tuple
(importlib) counts as its imports. The bpy-free modules (BPY_FREE) import no Blender module at all. The scan is
tests/import_graph.py's (the one tests/test_import_graph.py uses for core/).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from import_graph import cycles, imports, internal_edges, modules

ROOT = Path(__file__).resolve().parents[1]
ADDON = ROOT / "addon"

FEATURES = ("common", "capture_setup", "retarget", "front")
"""Features, lowest first; ``front`` = addon/__init__.py, cli.py, batch.py."""
LAYERS = ("work", "props", "ops", "panels", "front")
"""Layers inside a feature, lowest first (common and the front ends each sit in one layer)."""
FRONT = ("addon", "addon.cli", "addon.batch")
BPY_FREE = ("addon.retarget.bonemap", "addon.retarget.rigmath", "addon.retarget.capture",
            "addon.retarget.diagnostics", "addon.retarget.options")
"""Modules that run without Blender (plain Python + numpy + the core)."""
BLENDER_MODULES = ("bpy", "mathutils", "bpy_extras", "bmesh", "addon_utils")


def place(module: str) -> tuple[int, int]:
    """(feature rank, layer rank) of an addon module (dotted, e.g. ``addon.retarget.ops``)."""
    if module in FRONT:
        return FEATURES.index("front"), LAYERS.index("front")
    parts = module.split(".")
    if len(parts) == 2 and parts[1] in FEATURES[:-1]:  # a feature package's __init__
        return FEATURES.index(parts[1]), LAYERS.index("work")
    if len(parts) < 3 or parts[1] not in FEATURES[:-1]:
        raise AssertionError(f"{module}: not in a feature package; put it in addon/common, addon/capture_setup or "
                             "addon/retarget (or declare it a front end here)")
    feature = FEATURES.index(parts[1])
    if parts[1] == "common":
        return feature, LAYERS.index("work")
    return feature, LAYERS.index(parts[-1]) if parts[-1] in LAYERS[1:-1] else LAYERS.index("work")


def upward(edges: dict) -> list:
    """Imports against the order: ``(importer, imported, line)`` where the imported module sits in a higher
    feature or a higher layer."""
    bad = []
    for m, targets in edges.items():
        fm, lm = place(m)
        for t, line in targets.items():
            ft, lt = place(t)
            if ft > fm or lt > lm:
                bad.append((m, t, line))
    return sorted(bad)


# -- the checker itself, on a package made for it ------------------------------------------------------

def _write(root: Path, files: dict) -> Path:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text, encoding="utf-8")
    return root / "addon"


def test_checker_finds_a_cycle_through_lazy_imports_and_an_upward_import(tmp_path):
    pkg = _write(tmp_path, {
        "addon/__init__.py": '_MODULES = ("retarget.props",)\n',
        "addon/common/__init__.py": "", "addon/retarget/__init__.py": "",
        "addon/common/progress.py": "def f():\n    from ..retarget import ops\n",        # lower -> higher
        "addon/retarget/props.py": "from . import take\n",
        "addon/retarget/take.py": "def g():\n    from .importer import x\n",
        "addon/retarget/importer.py": "from .take import y\nfrom ...core.errors import E\n",  # take <-> importer
        "addon/retarget/ops.py": "from .props import z\n",
    })
    known = modules(pkg)
    edges = internal_edges(imports(known), known)
    assert cycles(edges) == [["addon.retarget.importer", "addon.retarget.take"]]
    assert upward(edges) == [("addon.common.progress", "addon.retarget.ops", 2)]
    assert "core.errors" in {t for t, _, _ in imports(known)["addon.retarget.importer"]}
    assert edges["addon"] == {"addon.retarget.props": 1}


def test_checker_places_modules_by_feature_and_layer():
    assert place("addon.retarget.ops") > place("addon.retarget.props") > place("addon.retarget.keyframes")
    assert place("addon.common.anim") < place("addon.capture_setup.work") < place("addon.retarget.take")
    assert place("addon.cli") == place("addon") == (3, 4)
    with pytest.raises(AssertionError, match="not in a feature package"):
        place("addon.helpers")


# -- the add-on -------------------------------------------------------------------------------------------

KNOWN = modules(ADDON)
GRAPH = imports(KNOWN)
EDGES = internal_edges(GRAPH, KNOWN)


def test_every_module_has_a_place():
    for m in KNOWN:
        place(m)


def test_no_import_cycle():
    assert cycles(EDGES) == []


def test_no_import_against_the_layer_order():
    bad = [f"{m} (line {line}) imports {t}: {FEATURES[place(t)[0]]}/{LAYERS[place(t)[1]]} is above "
           f"{FEATURES[place(m)[0]]}/{LAYERS[place(m)[1]]}" for m, t, line in upward(EDGES)]
    assert bad == []


def test_bpy_free_modules_import_no_blender():
    for m in BPY_FREE:
        assert m in KNOWN, m
        hits = sorted((t, line) for t, line, _ in GRAPH[m] if t.split(".")[0] in BLENDER_MODULES)
        assert hits == [], f"{m} imports {hits}"
        reach = {t for t in EDGES[m]}
        assert reach <= set(BPY_FREE), f"{m} imports {sorted(reach - set(BPY_FREE))}, which are not bpy-free"


def documented_modules(text: str) -> set:
    """The modules the Layout block of docs/addon_architecture.md lists (``addon/x/`` heads, indented files)."""
    block = text.split("## Layout", 1)[1].split("```")[1]
    out, package = set(), None
    for line in block.splitlines():
        name = line.split()[0] if line.strip() else ""
        if not line.startswith(" ") and name.startswith("addon/"):
            package = name.rstrip("/").replace("/", ".")
            if name.endswith(".py"):
                out.add(package[:-3].removesuffix(".__init__"))
                package = None
            else:
                out.add(package)
        elif line.startswith(" ") and name.endswith(".py") and package:
            out.add(f"{package}.{name[:-3]}")
    return out


def test_the_layout_is_the_one_documented():
    """docs/addon_architecture.md lists every module of addon/ and no other."""
    assert documented_modules((ROOT / "docs" / "addon_architecture.md").read_text(encoding="utf-8")) == set(KNOWN)
