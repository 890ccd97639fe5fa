# SPDX-License-Identifier: GPL-3.0-or-later
"""Measuring a character from its rig (addon/measure.py) on the sample rigs, in world space at rest."""

from __future__ import annotations

import importlib.util
import math
import sys

import numpy as np
import pytest

import blender_env
from blender_env import ROOT

SAMPLES = ROOT / "sample_rigs"
ARMATURES = {"basic_model": "basic_model", "rigify_metarig": "metarig", "rigify_generated": "rig",
             "mixamo_style": "Armature"}


def make_rigs():
    """sample_rigs/make_rigs.py as a module (its builders make variants of the sample rigs in memory)."""
    name = "er_make_rigs"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, SAMPLES / "make_rigs.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


@pytest.fixture
def mods(ext):
    return (blender_env.ext_module("addon.retarget.measure"), blender_env.ext_module("addon.retarget.bonemap"),
            blender_env.ext_module("core.body"), blender_env.ext_module("core.solver.kinematics"))


def open_rig(bpy, name):
    bpy.ops.wm.open_mainfile(filepath=str(SAMPLES / f"{name}.blend"))
    return bpy.data.objects[ARMATURES[name]]


def mapping_of(bonemap, ob):
    bones = {b.name: (b.parent.name if b.parent else None) for b in ob.data.bones}
    det = bonemap.detect_mapping(bones, {b.name: tuple(b.head_local) for b in ob.data.bones})
    assert det.complete, (det.missing, det.problems)
    return det.mapping


def assert_body_close(a, b, tol):
    assert a.head_height == pytest.approx(b.head_height, abs=tol)
    for k in a.offsets:
        np.testing.assert_allclose(a.offsets[k], b.offsets[k], atol=tol, err_msg=k)
    for k in a.lengths:
        assert a.lengths[k] == pytest.approx(b.lengths[k], abs=tol), k


def world_heads(ob):
    """Independent reference: rest heads through the object matrix, with mathutils."""
    return {b.name: np.array(ob.matrix_world @ b.head_local) for b in ob.data.bones}


def check_rest_channels(m, kin):
    """The rest channels put the model's effectors where the rig's are (FK of IK = the rest pose)."""
    assert m.rest_channels is not None and m.rest_channels.shape == (15,)
    fk = kin.forward_kinematics(m.rest_channels[None], m.body)
    np.testing.assert_allclose(fk["effectors"][0], m.rest_effectors_model(), atol=1e-6)
    np.testing.assert_allclose(m.rest_channels[:3], [0.0, 0.0, m.body.head_height], atol=1e-9)


def test_basic_model_is_the_default_body(bpy_module, mods):
    measure, bonemap, body_mod, kin = mods
    ob = open_rig(bpy_module, "basic_model")
    mapping = mapping_of(bonemap, ob)
    m = measure.measure_rig(ob, mapping)
    assert_body_close(m.body, body_mod.default_body(1.75), 1e-4)
    np.testing.assert_allclose(m.model_to_world, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(m.origin, [0.0, 0.0, 0.0], atol=1e-6)
    assert m.floor_z == pytest.approx(0.0, abs=1e-6)
    heads = world_heads(ob)
    for joint, role in measure.JOINT_ROLES.items():
        np.testing.assert_allclose(m.joints[joint], heads[mapping[role]], atol=1e-6)
    check_rest_channels(m, kin)
    # T-pose: arms straight out to the sides, legs straight down (theta1 = 0 / 180 / -90 / 270)
    expected = [0, 0, m.body.head_height, 0, 0, 0, 180, 0, 0, -90, 0, 0, 270, 0, 0]
    np.testing.assert_allclose(m.rest_channels, expected, atol=1e-3)


@pytest.mark.parametrize("name", ["rigify_metarig", "rigify_generated", "mixamo_style"])
def test_every_sample_rig_measures(bpy_module, mods, name):
    measure, bonemap, _, kin = mods
    ob = open_rig(bpy_module, name)
    m = measure.measure_rig(ob, mapping_of(bonemap, ob))
    b = m.body
    # A standing adult facing -Y, +X = its left (all samples follow Blender's convention)
    np.testing.assert_allclose(m.model_to_world, np.eye(3), atol=1e-3)
    assert 1.4 < b.head_height < 1.9
    for side, sgn in (("Left", 1), ("Right", -1)):
        assert sgn * b.offsets[side + "Shoulder"][0] > 0.1 and sgn * b.offsets[side + "Hip"][0] > 0.05
        assert b.offsets[side + "Hip"][2] < b.offsets[side + "Shoulder"][2] < 0
        assert 0.2 < b.lengths[side + "UpperArm"] < 0.4 and 0.35 < b.lengths[side + "Shin"] < 0.55
        assert b.lengths[side + "UpperArm"] == pytest.approx(b.lengths[("Right" if sgn > 0 else "Left") + "UpperArm"])
    check_rest_channels(m, kin)


def test_rigify_controls_deform_bones_and_metarig_agree(bpy_module, mods):
    measure, bonemap, _, _ = mods
    meta = open_rig(bpy_module, "rigify_metarig")
    mb = measure.measure_rig(meta, mapping_of(bonemap, meta)).body
    rig = open_rig(bpy_module, "rigify_generated")
    bones = {b.name: (b.parent.name if b.parent else None) for b in rig.data.bones}
    fk = measure.measure_rig(rig, bonemap.preset_mapping("rigify_fk", bones).mapping).body
    deform = measure.measure_rig(rig, bonemap.preset_mapping("rigify_def", bones).mapping).body
    assert_body_close(fk, deform, 1e-6)    # split DEF bones: segment ends at the next role's head
    for k in mb.lengths:
        assert fk.lengths[k] == pytest.approx(mb.lengths[k], abs=1e-5)
    for k in mb.offsets:
        np.testing.assert_allclose(fk.offsets[k], mb.offsets[k], atol=1e-5)
    # the floors differ by the metarig's heel bones (z = 0) vs the toes (1.7 cm): see measure.py
    assert fk.head_height == pytest.approx(mb.head_height, abs=0.02)


def test_mixamo_object_transform_is_measured_in_metres(bpy_module, mods):
    measure, bonemap, body_mod, kin = mods
    ob = open_rig(bpy_module, "mixamo_style")
    assert ob.scale[0] == pytest.approx(0.01) and ob.rotation_euler[0] == pytest.approx(math.pi / 2)
    mapping = mapping_of(bonemap, ob)
    assert mapping["HeadEnd"] == "mixamorig:HeadTop_End"
    m = measure.measure_rig(ob, mapping)
    # the same rig with the object transform applied to its bones (metres, Z up, identity object)
    flat = ob.copy()
    flat.data = ob.data.copy()
    bpy_module.context.scene.collection.objects.link(flat)
    for o in bpy_module.context.view_layer.objects:
        o.select_set(o is flat)
    bpy_module.context.view_layer.objects.active = flat
    bpy_module.ops.object.transform_apply(location=True, rotation=True, scale=True)
    assert np.allclose(np.array(flat.matrix_world), np.eye(4))
    mf = measure.measure_rig(flat, mapping)
    assert_body_close(m.body, mf.body, 1e-5)
    # and the builder's intent: Winter proportions for 1.80 m (A-pose, so this also checks the arms)
    assert_body_close(m.body, body_mod.default_body(1.80), 1e-4)
    # HeadEnd is used: the Head bone's tail (95 % of the height) is not the head top
    top = np.array(ob.matrix_world @ ob.data.bones["mixamorig:HeadTop_End"].head_local)
    np.testing.assert_allclose(m.joints["HeadTop"], top, atol=1e-6)
    check_rest_channels(m, kin)


def test_a_pose_and_t_pose_give_the_same_body(bpy_module, mods):
    measure, bonemap, _, _ = mods
    mr = make_rigs()
    bodies = []
    for down in (45.0, 0.0, 20.0):
        mr.reset_scene()
        ob = mr.mixamo_style(arm_down_deg=down)
        m = measure.measure_rig(ob, mapping_of(bonemap, ob), compute_rest_channels=False)
        bodies.append(m)
        elbow_drop = m.joints["LeftShoulder"][2] - m.joints["LeftElbow"][2]
        assert elbow_drop == pytest.approx(m.body.lengths["LeftUpperArm"] * math.sin(math.radians(down)),
                                           abs=1e-5)
    for other in bodies[1:]:
        assert_body_close(other.body, bodies[0].body, 1e-5)


def test_rotated_translated_and_non_uniformly_scaled_object(bpy_module, mods):
    measure, bonemap, _, kin = mods
    from mathutils import Euler, Matrix, Vector

    ob = open_rig(bpy_module, "basic_model")
    mapping = mapping_of(bonemap, ob)
    ref = measure.measure_rig(ob, mapping)
    # a rigid motion (turned 90 deg to face +X, moved) changes nothing but the frame
    ob.matrix_world = Matrix.Translation(Vector((3.0, -2.0, 0.5))) @ Euler((0, 0, math.pi / 2)).to_matrix().to_4x4()
    m = measure.measure_rig(ob, mapping)
    assert_body_close(m.body, ref.body, 1e-6)
    rz = np.array(Euler((0, 0, math.pi / 2)).to_matrix())
    np.testing.assert_allclose(m.model_to_world, rz, atol=1e-6)  # float32 matrices
    np.testing.assert_allclose(m.origin, [3.0, -2.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(m.rest_channels, ref.rest_channels, atol=1e-6)
    # a non-uniform scale is measured in world space: compare with independent world heads
    ob.matrix_world = Matrix.Diagonal((1.2, 0.8, 1.5, 1.0))
    m = measure.measure_rig(ob, mapping)
    heads = world_heads(ob)
    for seg, (a, b) in measure.SEGMENT_JOINTS.items():
        ra, rb = measure.JOINT_ROLES[a], measure.JOINT_ROLES[b]
        assert m.body.lengths[seg] == pytest.approx(np.linalg.norm(heads[mapping[rb]] - heads[mapping[ra]]))
    assert m.body.lengths["LeftUpperArm"] == pytest.approx(1.2 * ref.body.lengths["LeftUpperArm"])
    assert m.body.lengths["LeftShin"] == pytest.approx(1.5 * ref.body.lengths["LeftShin"])
    assert m.body.head_height == pytest.approx(1.5 * ref.body.head_height)
    check_rest_channels(m, kin)


def test_pose_is_ignored(bpy_module, mods):
    measure, bonemap, _, _ = mods
    ob = open_rig(bpy_module, "basic_model")
    mapping = mapping_of(bonemap, ob)
    ref = measure.measure_rig(ob, mapping)
    ob.pose.bones["LeftUpperArm"].rotation_quaternion = (0.7071, 0.0, 0.7071, 0.0)
    ob.pose.bones["Root"].location = (0.3, 0.2, 0.1)
    bpy_module.context.view_layer.update()
    assert_body_close(measure.measure_rig(ob, mapping).body, ref.body, 1e-9)


def test_missing_roles_and_bones_raise_naming_them(bpy_module, mods):
    measure, bonemap, _, _ = mods
    ob = open_rig(bpy_module, "basic_model")
    mapping = mapping_of(bonemap, ob)
    bad = dict(mapping)
    del bad["LeftShin"]
    with pytest.raises(measure.RigError, match="'basic_model': role 'LeftShin' has no bone"):
        measure.measure_rig(ob, bad)
    bad = dict(mapping, RightHand="RightPalm")
    with pytest.raises(measure.RigError, match="bone 'RightPalm' \\(role 'RightHand'\\) is not in the armature"):
        measure.measure_rig(ob, bad)
    with pytest.raises(measure.RigError, match="not an armature"):
        measure.measure_rig(bpy_module.data.objects["Body"], mapping)


def test_zero_length_segment_raises_naming_the_bones(bpy_module, mods):
    measure, bonemap, _, _ = mods
    ob = open_rig(bpy_module, "basic_model")
    mapping = mapping_of(bonemap, ob)
    bpy_module.context.view_layer.objects.active = ob
    bpy_module.ops.object.mode_set(mode="EDIT")
    eb = ob.data.edit_bones
    eb["LeftForearm"].use_connect = False
    eb["LeftHand"].use_connect = False
    eb["LeftHand"].head = eb["LeftForearm"].head        # the wrist on the elbow: no forearm
    bpy_module.ops.object.mode_set(mode="OBJECT")
    with pytest.raises(measure.RigError, match="segment LeftForearm has zero length: the heads of 'LeftForearm' "
                                               "\\(role 'LeftForearm'\\) and 'LeftHand' \\(role 'LeftHand'\\)"):
        measure.measure_rig(ob, mapping)
