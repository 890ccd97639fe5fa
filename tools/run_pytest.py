# SPDX-License-Identifier: GPL-3.0-or-later
"""Run pytest and leave with os._exit: bpy can hang or crash at interpreter exit (docs/blender_notes.md)."""

import os
import sys

import pytest

rc = pytest.main(sys.argv[1:])
sys.stdout.flush()
sys.stderr.flush()
os._exit(int(rc))
