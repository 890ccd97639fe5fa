# SPDX-License-Identifier: GPL-3.0-or-later
"""A Rigify rig left in IK mode is retargeted onto its FK controls with a warning that says what to switch; the
check is the Rigify FK preset's own (addon.retarget.bonemap.PRESET_SWITCHES)."""

from pathlib import Path

from blender_env import ext_module

ROOT = Path(__file__).resolve().parents[2]
TAKE = {"calibration": str(ROOT / "samples" / "studio_take" / "calibration.toml"),
        "tracks2d": str(ROOT / "samples" / "studio_take" / "tracks2d.csv")}


def _rig(bpy):
    bpy.ops.wm.open_mainfile(filepath=str(ROOT / "sample_rigs" / "rigify_generated.blend"))
    return next(o for o in bpy.data.objects if o.type == "ARMATURE")


def test_ik_mode_rigify_is_warned_fk_mode_is_not(ext, bpy_module):
    take = ext_module("addon.retarget.take")
    files = ext_module("addon.retarget.capture").CaptureFiles(**TAKE)
    ob = _rig(bpy_module)
    res = take.retarget_take(ob, files, report=lambda *a, **k: None)
    assert res.preset == "rigify_fk"
    assert not any("IK mode" in w for w in res.warnings), res.warnings   # the sample rig is switched to FK
    ob = _rig(bpy_module)
    ob.pose.bones["upper_arm_parent.L"]["IK_FK"] = 0.0
    res = take.retarget_take(ob, files, report=lambda *a, **k: None)
    w = [x for x in res.warnings if "IK mode" in x]
    assert len(w) == 1 and "upper_arm_parent.L" in w[0] and "IK_FK to 1" in w[0]
    assert "upper_arm_parent.R" not in w[0]          # only the switch that is in IK mode is named


def test_switch_check_is_the_presets_and_bpy_free(ext):
    """The Rigify FK preset's switch check on plain data: it names the switches below 0.5 when the mapping keys
    the preset's FK controls, and says nothing for a mapping of other bones (the DEF bones) or a rig in FK."""
    bonemap = ext_module("addon.retarget.bonemap")
    fk = dict(bonemap.PRESETS["rigify_fk"])
    switches = {"upper_arm_parent.L": {"IK_FK": 0.0}, "thigh_parent.R": {"IK_FK": 0.3},
                "upper_arm_parent.R": {"IK_FK": 1.0}, "thigh_parent.L": {"IK_FK": 0.5}}
    (w,) = bonemap.switch_warnings(fk, switches)
    assert "thigh_parent.R, upper_arm_parent.L" in w and "upper_arm_parent.R" not in w and "thigh_parent.L" not in w
    assert bonemap.switch_warnings(dict(bonemap.PRESETS["rigify_def"]), switches) == []
    assert bonemap.switch_warnings(fk, {k: {"IK_FK": 1.0} for k in switches}) == []
    assert bonemap.switch_warnings(fk, {}) == []
