# SPDX-License-Identifier: GPL-3.0-or-later
"""The core is bpy-free: it imports, and every module in it imports, with Blender's modules absent."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CODE = r"""
import sys, pkgutil, importlib
for m in ("bpy", "mathutils", "bpy_extras", "bmesh"):
    sys.modules[m] = None          # any import of these now raises ImportError
import core
names = [m.name for m in pkgutil.walk_packages(core.__path__, "core.") if m.name != "core.__main__"]
for n in names:
    importlib.import_module(n)
print(len(names))
"""


def test_core_imports_without_bpy():
    r = subprocess.run([sys.executable, "-c", CODE], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    files = [q for q in (ROOT / "core").rglob("*.py") if q.name != "__main__.py" and "__pycache__" not in q.parts]
    assert int(r.stdout.strip()) == len(files) - 1   # every module but core/__init__.py itself was imported


def test_core_never_names_blender_modules():
    bad = []
    for p in (ROOT / "core").rglob("*.py"):
        for i, line in enumerate(p.read_text().splitlines(), 1):
            s = line.strip()
            if s.startswith(("import ", "from ")) and any(
                    s.split()[1].split(".")[0] == m for m in ("bpy", "mathutils", "bpy_extras", "bmesh")):
                bad.append(f"{p.relative_to(ROOT)}:{i}: {s}")
    assert not bad, bad
