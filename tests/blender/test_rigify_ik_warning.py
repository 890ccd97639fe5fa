# SPDX-License-Identifier: GPL-3.0-or-later
"""A Rigify rig left in IK mode is retargeted onto its FK controls with a warning that says what to switch."""

from pathlib import Path

from blender_env import ext_module

ROOT = Path(__file__).resolve().parents[2]
TAKE = {"calibration": str(ROOT / "samples" / "studio_take" / "calibration.toml"),
        "tracks2d": str(ROOT / "samples" / "studio_take" / "tracks2d.csv")}


def _rig(bpy):
    bpy.ops.wm.open_mainfile(filepath=str(ROOT / "sample_rigs" / "rigify_generated.blend"))
    return next(o for o in bpy.data.objects if o.type == "ARMATURE")


def _warnings(res):
    r = getattr(res, "retarget", res)
    return list(getattr(r, "warnings", []) or getattr(res, "warnings", []))


def test_ik_mode_rigify_is_warned_fk_mode_is_not(ext, bpy_module):
    workflow = ext_module("addon.retarget.take")
    ob = _rig(bpy_module)
    res = workflow.retarget_take(ob, TAKE, report=lambda *a, **k: None)
    assert not any("IK mode" in w for w in _warnings(res)), _warnings(res)   # the sample rig is switched to FK
    ob = _rig(bpy_module)
    ob.pose.bones["upper_arm_parent.L"]["IK_FK"] = 0.0
    res = workflow.retarget_take(ob, TAKE, report=lambda *a, **k: None)
    w = [x for x in _warnings(res) if "IK mode" in x]
    assert w and "upper_arm_parent.L" in w[0] and "IK_FK to 1" in w[0]
