# SPDX-License-Identifier: GPL-3.0-or-later
"""Script form of the batch CLI: ``blender -b rig.blend -P <extension>/addon/batch.py -- retarget ...``.

Uses the extension when it is enabled in that Blender; otherwise loads it from this file's folder (no
installation needed). ``python tools/retarget_batch.py ...`` does the same with only the bpy module.
"""

import importlib
import importlib.util
import os
import sys
from pathlib import Path

PACKAGE = "effector_retarget"


def extension_package():
    """The extension's top-level module: the enabled one (``bl_ext.<repo>.effector_retarget``), else this
    folder's parent loaded as the package ``effector_retarget`` and registered."""
    for name, mod in list(sys.modules.items()):
        if name.endswith("." + PACKAGE) and name.startswith("bl_ext.") and hasattr(mod, "register"):
            return mod
    if PACKAGE in sys.modules:
        return sys.modules[PACKAGE]
    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location(PACKAGE, root / "__init__.py",
                                                  submodule_search_locations=[str(root)])
    mod = importlib.util.module_from_spec(spec)
    sys.modules[PACKAGE] = mod
    try:
        spec.loader.exec_module(mod)
        mod.register()
    except Exception:
        del sys.modules[PACKAGE]
        raise
    return mod


def script_argv(argv=None):
    """The arguments after ``--`` (Blender's convention for scripts), else everything after the program."""
    argv = list(sys.argv if argv is None else argv)
    return argv[argv.index("--") + 1:] if "--" in argv else argv[1:]


def child_command() -> list:
    """How ``--jobs`` starts this same script for each take: ``blender -b -P batch.py --`` inside a Blender
    binary, ``python batch.py --`` with the bpy module."""
    import bpy

    me = str(Path(__file__).resolve())
    binary = getattr(bpy.app, "binary_path", "") or ""
    if binary and Path(binary).stem.lower().startswith("blender"):
        return [binary, "-b", "-P", me, "--"]
    return [sys.executable, me, "--"]


def main(argv=None, child_command_prefix=None) -> int:
    pkg = extension_package()
    cli = importlib.import_module(pkg.__name__ + ".addon.cli")
    return cli.main(script_argv(argv) if argv is None else list(argv),
                    child_command=child_command_prefix or child_command())


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    if "bpy" in sys.modules and not getattr(sys.modules["bpy"].app, "binary_path", ""):
        os._exit(code)  # the bpy module can hang or crash at interpreter exit (docs/blender_notes.md)
    if code:
        sys.exit(code)
