# SPDX-License-Identifier: GPL-3.0-or-later
"""Helpers for Blender tests: the extension is installed and enabled the way Blender does it,
as ``bl_ext.user_default.effector_retarget``, in a temporary user-resources folder."""

from __future__ import annotations

import importlib
import os
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXT_ID = "effector_retarget"
EXT_MODULE = f"bl_ext.user_default.{EXT_ID}"

_state: dict = {}


def _install() -> str:
    """Link the repository into <user resources>/extensions/user_default/<id> (once per process)."""
    if "res" not in _state:
        res = os.environ.get("BLENDER_USER_RESOURCES")
        if not res or not Path(res).is_dir():
            res = tempfile.mkdtemp(prefix="er_blender_")
            os.environ["BLENDER_USER_RESOURCES"] = res
        _state["res"] = res
    return _state["res"]


def _import_bpy():
    _install()  # BLENDER_USER_RESOURCES must be set before bpy is first imported
    return pytest.importorskip("bpy")


def _enable(bpy):
    import addon_utils

    ext_dir = Path(bpy.utils.user_resource("EXTENSIONS", path="user_default", create=True))
    link = ext_dir / EXT_ID
    if not link.exists():
        link.symlink_to(ROOT, target_is_directory=True)
    bpy.ops.extensions.repo_refresh_all()
    addon_utils.enable(EXT_MODULE, default_set=True, handle_error=None)
    if EXT_MODULE not in sys.modules:
        raise RuntimeError(f"enabling {EXT_MODULE} failed")
    return sys.modules[EXT_MODULE]


def _disable():
    import addon_utils

    addon_utils.disable(EXT_MODULE, default_set=True)




def ext_module(name: str):
    """Import a submodule of the enabled extension, e.g. ext_module("addon.retarget.bonemap")."""
    return importlib.import_module(f"{EXT_MODULE}.{name}")
