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


FACADE = r"""
import sys, json
import core
heavy = sorted(m for m in ("numpy", "scipy", "cv2") if m in sys.modules)
import core.solver.kinematics, core.formats.registry, core.motion   # sub-packages imported first, as the add-on does
out = {"heavy": heavy, "all": core.__all__, "missing": [n for n in core.__all__ if not hasattr(core, n)],
       "where": {n: getattr(getattr(core, n), "__module__", None) for n in core.__all__}}
out["solve_is_the_function"] = callable(core.solve) and core.solve is core.solver.pipeline.solve
help_text = __import__("pydoc").render_doc(core)
out["help_names"] = [n for n in ("load_capture", "solve", "SolveOptions", "Motion", "read_calibration") if n in help_text]
print(json.dumps(out))
"""


def test_the_facade_is_the_api_and_costs_no_numpy():
    import json

    r = subprocess.run([sys.executable, "-c", FACADE], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["heavy"] == [] and out["missing"] == [] and out["solve_is_the_function"]
    where = out["where"]
    assert where["solve"] == "core.solver.pipeline" and where["load_capture"] == "core.formats.registry"
    assert where["SolveOptions"] == "core.solver.options" and where["Motion"] == "core.motion"
    assert where["InputError"] == "core.errors" and where["JointLimits"] == "core.solver.kinematics"
    assert {"load_capture", "solve", "SolveOptions", "Motion", "load_motion", "Body", "default_body", "load_body",
            "read_calibration", "read_tracks2d", "read_tracks3d", "JointLimits", "CHANNELS", "EFFECTORS",
            "InputError", "FormatError", "CalibrationError", "CaptureError", "BodyError", "Cancelled"} <= set(out["all"])
    assert out["help_names"] == ["load_capture", "solve", "SolveOptions", "Motion", "read_calibration"]
