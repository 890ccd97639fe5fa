# SPDX-License-Identifier: GPL-3.0-or-later
"""addon.common.anim on this track's action API: new action + slot, grouped F-curves, bulk Bezier keys that evaluate to
the B-spline they came from (float32 precision), handle types that survive update(), and a clean discard."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline

from blender_env import ext_module


def _empty(bpy, name="E"):
    obj = bpy.data.objects.new(name, None)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _channel_fcurves(bpy, obj):
    ad = obj.animation_data
    if "slots" in bpy.types.Action.bl_rna.properties:
        from bpy_extras import anim_utils

        bag = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)
        return list(bag.fcurves)
    return list(ad.action.fcurves)


def _random_spline(rng, n_knots=14):
    inner = np.cumsum(rng.uniform(4.0, 11.0, n_knots))
    t = np.concatenate([[0.0] * 4, inner[:-1], [inner[-1]] * 4]) + 1.0
    c = rng.normal(size=len(t) - 4) * 2.0
    return BSpline(t, c, 3)


def test_enum_values_come_from_rna(ext):
    import bpy

    anim = ext_module("addon.common.anim")
    items = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items
    assert anim.keyframe_enum("interpolation", "BEZIER") == items["BEZIER"].value
    assert anim.keyframe_enum("handle_left_type", "FREE") != anim.keyframe_enum("handle_left_type", "AUTO")
    with pytest.raises(KeyError):
        anim.keyframe_enum("interpolation", "NOPE")


@pytest.mark.parametrize("handle", ["FREE", "ALIGNED"])
def test_bezier_keys_evaluate_to_the_spline(ext, rng, handle):
    import bpy

    anim = ext_module("addon.common.anim")
    rm = ext_module("addon.retarget.rigmath")
    obj = _empty(bpy)
    w = anim.ActionWriter(obj, "spline_test")
    assert obj.animation_data.action == w.action
    if anim.has_slots():
        assert obj.animation_data.action_slot == w.slot
    bs = _random_spline(rng)
    kf = np.unique(bs.t)
    fcs = []
    for idx in range(3):
        fc = w.fcurve("location", idx, "Object Transforms")
        v, m = bs(kf) * (idx + 1), bs.derivative()(kf) * (idx + 1)
        left, right = rm.bezier_handles(kf, v, m)
        assert anim.write_bezier(fc, kf, v, left, right, handle_type=handle) == len(kf)
        fcs.append(fc)
    listed = _channel_fcurves(bpy, obj)
    assert sorted((fc.data_path, fc.array_index) for fc in listed) == [("location", i) for i in range(3)]
    assert all(fc.group is not None and fc.group.name == "Object Transforms" for fc in listed)
    fc = fcs[0]
    kps = fc.keyframe_points
    assert all(k.handle_left_type == handle and k.handle_right_type == handle and k.interpolation == "BEZIER"
               for k in kps)
    hl = np.empty(2 * len(kps), np.float32)
    kps.foreach_get("handle_left", hl)
    np.testing.assert_allclose(hl[2::2], kf[1:] - np.diff(kf) / 3, atol=1e-4)   # not recomputed by update()
    x = np.linspace(kf[0], kf[-1], 613)
    got = anim.evaluate(fc, x)
    scale = np.max(np.abs(bs(x)))
    err = np.max(np.abs(got - bs(x))) / max(1.0, scale)
    assert err < 1e-5                                   # float32 storage
    # the depsgraph animates the object with the same values at sub-frames
    for f in (kf[3] + 0.25, kf[7] + 2.5):
        bpy.context.scene.frame_set(int(f), subframe=float(f - int(f)))
        assert abs(obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).location[1] - 2 * bs(f)) < 5e-5


def test_constant_key_holds(ext):
    import bpy

    anim = ext_module("addon.common.anim")
    obj = _empty(bpy)
    w = anim.ActionWriter(obj, "hold")
    fc = w.fcurve("rotation_euler", 2, "Object Transforms")
    anim.write_constant(fc, 5.0, 0.75)
    assert np.allclose(anim.evaluate(fc, [-100.0, 5.0, 1e4]), 0.75)


def test_discard_restores_the_previous_state(ext):
    import bpy

    anim = ext_module("addon.common.anim")
    obj = _empty(bpy, "fresh")
    w = anim.ActionWriter(obj, "gone")
    w.fcurve("location", 0, "G")
    w.discard()
    assert obj.animation_data is None and "gone" not in bpy.data.actions

    obj2 = _empty(bpy, "animated")
    obj2.keyframe_insert("location", index=0, frame=1)
    prev = obj2.animation_data.action
    prev_slot = getattr(obj2.animation_data, "action_slot", None)
    w2 = anim.ActionWriter(obj2, "new")
    assert w2.protected_previous and prev.use_fake_user      # kept from being dropped on save
    assert obj2.animation_data.action.name == w2.action.name
    w2.discard()
    assert obj2.animation_data.action == prev and not prev.use_fake_user
    if prev_slot is not None:
        assert obj2.animation_data.action_slot == prev_slot
    assert "new" not in bpy.data.actions
