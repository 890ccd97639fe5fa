# SPDX-License-Identifier: GPL-3.0-or-later
"""Bad rigs and selections in Blender: each works or fails with a clear message, a failure leaves the file as
it was (compared datablock by datablock, F-curve keys byte for byte: er_helpers.blend_state), and the user's
own actions are never modified."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from blender_env import ext_module
from er_helpers import action_fcurves, basic_rig, blend_state, fcurve_bytes, user_action


def files(**paths):
    return ext_module("addon.retarget.capture").CaptureFiles(**paths)


@pytest.fixture
def take(ext, tmp_path):
    """A 1 s, 30 fps 3-D take of the procedural actor, as the CaptureFiles of take.retarget_take."""
    t3 = ext_module("core.sample").make_motion(1.0, 30.0, 1)
    path = tmp_path / "take.csv"
    ext_module("core.formats").write_tracks3d(ext_module("core.data").Tracks3D(t3.frames, t3.points, 30.0), path)
    return files(tracks3d=str(path))


def retarget(ob, capture, **kw):
    return ext_module("addon.retarget.take").retarget_take(ob, capture, report=lambda m: None, **kw)


def errors():
    return ext_module("core.errors")


def assert_fails_and_changes_nothing(ob, capture, error, pattern, **kw):
    before = blend_state()
    with pytest.raises(error, match=pattern):
        retarget(ob, capture, **kw)
    assert blend_state() == before


def _user_keys(act) -> list:
    return sorted(fcurve_bytes(fc) for fc in action_fcurves(act))


# -------------------------------------------------------------------------------------------------- the rig
def test_missing_mapped_bones(take):
    ob = basic_rig()
    act = user_action(ob)
    mapping = {r: r for r in ext_module("addon.retarget.bonemap").ROLES}
    mapping.update(root="Root", head="Head", LeftHand="NoSuchBone")
    assert_fails_and_changes_nothing(ob, take, errors().RetargetError, r"LeftHand.*NoSuchBone|NoSuchBone.*LeftHand",
                                     mapping=mapping)
    assert ob.animation_data.action == act


def test_non_armature_selection(ext, take):
    import bpy

    mesh = bpy.data.objects.new("Box", bpy.data.meshes.new("Box"))
    bpy.context.scene.collection.objects.link(mesh)
    bpy.context.view_layer.objects.active = mesh
    assert_fails_and_changes_nothing(mesh, take, errors().InputError,
                                     r"choose an armature object as the target rig .*got 'Box' \(mesh\)")
    assert_fails_and_changes_nothing(None, take, errors().InputError, r"got nothing")
    # the operator: its poll names what to do, and nothing runs
    assert bpy.context.scene.effector_retarget.armature is None
    before = blend_state()
    assert not bpy.ops.er.retarget.poll()
    with pytest.raises(RuntimeError, match="Set a target armature"):
        bpy.ops.er.retarget()
    assert blend_state() == before


def _library(tmp_path: Path) -> Path:
    """A library .blend holding the basic rig 'LibRig' with a user action 'LibWalk'."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    ob = basic_rig()
    ob.name = "LibRig"
    user_action(ob, "LibWalk").use_fake_user = True
    lib = tmp_path / "characters.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(lib))
    bpy.ops.wm.read_homefile(use_empty=True)
    return lib


def _link(lib: Path):
    import bpy

    with bpy.data.libraries.load(str(lib), link=True) as (src, dst):
        dst.objects = ["LibRig"]
    ob = dst.objects[0]
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    return ob


def test_linked_armature_is_refused(take, tmp_path):
    lib = _library(tmp_path)
    stamp = lib.stat().st_mtime_ns, lib.read_bytes()
    ob = _link(lib)
    assert ob.library is not None
    assert_fails_and_changes_nothing(ob, take, errors().InputError,
                                     r"armature 'LibRig' is linked from the library .*characters\.blend.*make a "
                                     r"library override")
    assert (lib.stat().st_mtime_ns, lib.read_bytes()) == stamp  # the library file is never written


def test_library_override_armature_works(take, tmp_path):
    import bpy

    lib = _library(tmp_path)
    linked = _link(lib)
    lib_keys = _user_keys(bpy.data.actions["LibWalk"])
    ov = linked.override_create(remap_local_usages=True)
    if ov.name not in bpy.context.scene.collection.objects:
        bpy.context.scene.collection.objects.link(ov)
    bpy.context.view_layer.objects.active = ov
    assert ov.override_library is not None and ov.library is None
    res = retarget(ov, take)
    act = ov.animation_data.action
    assert act.name == res.action and act.library is None and action_fcurves(act)
    assert res.frames == 30
    assert _user_keys(bpy.data.actions["LibWalk"]) == lib_keys  # the library's action is untouched


def test_edit_mode_is_refused(take):
    import bpy

    ob = basic_rig()
    user_action(ob)
    bpy.ops.object.mode_set(mode="EDIT")
    assert_fails_and_changes_nothing(ob, take, errors().InputError,
                                     r"armature 'basic_model' is in Edit Mode.*leave Edit Mode \(Tab\)")
    assert ob.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    # and the operator reports the same, leaving the mode as it was
    bpy.context.scene.effector_retarget.armature = ob
    bpy.context.scene.effector_retarget.tracks3d_path = take.tracks3d
    bpy.ops.object.mode_set(mode="EDIT")
    before = blend_state()
    with pytest.raises(RuntimeError, match="is in Edit Mode"):
        bpy.ops.er.retarget()
    assert blend_state() == before and ob.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")


def test_existing_action_is_kept_byte_for_byte(take):
    """A retarget writes a new action; the user's is kept (fake user, so it survives saving) and unchanged;
    a failing retarget leaves it assigned and unchanged too."""
    ob = basic_rig()
    act = user_action(ob)
    keys = _user_keys(act)
    assert len(keys) == 12 and all(len(k[-1][0]) == 4 * 2 * 4 for k in keys)  # 2 bones x (loc, rot) x 3; 4 keys
    res = retarget(ob, take)
    assert ob.animation_data.action.name == res.action != "UserWalk"
    assert _user_keys(act) == keys
    assert act.use_fake_user, "the replaced action must keep a user, or saving the file would drop it"
    ob.animation_data.action = act
    bad = files(tracks3d=take.tracks3d + ".missing.csv")
    assert_fails_and_changes_nothing(ob, bad, errors().InputError, r"missing\.csv: no such file or folder")
    assert ob.animation_data.action == act and _user_keys(act) == keys


def test_failure_inside_the_solve_changes_nothing(take, tmp_path):
    """A capture that the core refuses (an effector never seen), after the rig was measured: all rolled back."""
    import bpy

    ob = basic_rig()
    user_action(ob)
    bpy.context.scene.timeline_markers.new("mine", frame=4)
    text = Path(take.tracks3d).read_text().splitlines()
    header = text[[i for i, s in enumerate(text) if s.startswith("frame")][0]].split(",")
    j = [header.index(c) for c in ("RightFootX", "RightFootY", "RightFootZ")]
    rows = []
    for line in text:
        cells = line.split(",")
        if cells[0].strip().lstrip("-").isdigit():
            for k in j:
                cells[k] = ""
        rows.append(",".join(cells))
    p = tmp_path / "never_seen.csv"
    p.write_text("\n".join(rows) + "\n")
    assert_fails_and_changes_nothing(ob, files(tracks3d=str(p)), errors().CaptureError,
                                     "effector 'RightFoot' is never seen")


def test_zero_length_bone(take):
    """Blender deletes a zero-length bone when Edit Mode ends: the mapping then names the missing role. Two roles
    on one bone (a zero-length segment) are refused too."""
    import bpy

    ob = basic_rig()
    bpy.ops.object.mode_set(mode="EDIT")
    eb = ob.data.edit_bones["LeftForearm"]
    eb.tail = eb.head.copy()
    bpy.ops.object.mode_set(mode="OBJECT")
    gone = "LeftForearm" not in ob.data.bones
    if gone:
        assert_fails_and_changes_nothing(ob, take, errors().RetargetError, r"LeftForearm")
    mapping = {r: r for r in ext_module("addon.retarget.bonemap").ROLES}
    mapping.update(root="Root", head="Head", LeftForearm="LeftUpperArm")
    if gone:
        mapping["LeftForearm"] = "LeftUpperArm"
    assert_fails_and_changes_nothing(ob, take, errors().RetargetError, r"LeftUpperArm", mapping=mapping)


def test_non_uniform_scale_works_with_a_warning(take):
    ob = basic_rig()
    ob.scale = (1.0, 1.6, 1.0)
    messages = []
    res = ext_module("addon.retarget.take").retarget_take(ob, take, report=messages.append)
    assert any("non-uniform object scale" in m and "apply the scale" in m for m in messages)
    assert res.frames == 30 and ob.animation_data.action.name == res.action
    assert np.isfinite(res.max_rig_deviation)


def test_operator_failure_leaves_the_blend_unchanged(take, tmp_path):
    """Through the operator: a wrong bone mapping on a rig with a user action and markers; the saved file is the
    same before and after (saved and compared again after reload)."""
    import bpy

    ob = basic_rig()
    act = user_action(ob)
    bpy.context.scene.timeline_markers.new("cue", frame=9)
    s = bpy.context.scene.effector_retarget
    s.armature = ob
    s.tracks3d_path = take.tracks3d
    bpy.ops.er.detect_mapping()
    ob.effector_retarget.mapping[4].bone = "NoSuchBone"
    path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    before = blend_state()
    with pytest.raises(RuntimeError, match="NoSuchBone"):
        bpy.ops.er.retarget()
    assert blend_state() == before
    assert ob.animation_data.action == act
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "after.blend"))
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "after.blend"))
    after = blend_state()
    bpy.ops.wm.open_mainfile(filepath=str(path))
    assert blend_state() == after
