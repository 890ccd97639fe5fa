#!/usr/bin/env python
# SPDX-License-Identifier: GPL-3.0-or-later
"""Run the extension's batch CLI with only the bpy module: ``python tools/retarget_batch.py retarget --rig R.blend
--take CAL.toml TRACKS.csv --report report.json`` (the same commands as ``blender -b -c effector_retarget``).

A studio batch: ``python tools/retarget_batch.py retarget --takes-dir TAKES --rig A.blend --rig B.blend --jobs 0
--out-dir OUT --report OUT/report.json`` runs every take folder in its own process on all local cores."""

import importlib.util
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    import bpy  # noqa: F401  (fails here, clearly, when the bpy module is not installed)

    spec = importlib.util.spec_from_file_location("er_batch", ROOT / "addon" / "batch.py")
    batch = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(batch)
    # --jobs starts every take as `python tools/retarget_batch.py retarget ...` (this same entry point)
    return batch.main(sys.argv[1:] if argv is None else argv,
                      child_command_prefix=[sys.executable, str(Path(__file__).resolve())])


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)  # bpy can hang or crash at interpreter exit (docs/blender_notes.md)
