# SPDX-License-Identifier: GPL-3.0-or-later
"""Retarget onto hand-built armatures: the depsgraph-evaluated rig follows core FK within 2 mm at EVERY frame.

Rigs: a T-pose with random bone rolls (quaternions), an A-pose with bent rest limbs (Euler orders), and a
Mixamo-like rig (Y-up armature data in cm, object rotated 90 deg about X and scaled 0.01, a top bone above
the hips, root location in parent space). Channels are smooth random curves inside the paper's joint limits,
fitted by a cubic B-spline with a knot every 8 frames (scipy), wrapped in core.solver.spline.Spline.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import make_lsq_spline

from blender_env import ext_module

FPS = 60.0


# -- rigs --------------------------------------------------------------------------------------------

def rot_z(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


def rot_x(deg):
    a = np.radians(deg)
    return np.array([[1.0, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def plane_dir(t1, phi):
    from core.solver.kinematics import plane_direction

    return plane_direction(np.float64(t1), np.float64(phi))


def model_skeleton(body, pose):
    """Joint positions in the model frame (metres) for a T- or A-pose; bones as (name, parent, head, tail, connect)."""
    hh = body.head_height
    head = np.array([0.0, 0.0, hh])
    sh = {s: head + body.offsets[f"{s}Shoulder"] for s in ("Left", "Right")}
    hp = {s: head + body.offsets[f"{s}Hip"] for s in ("Left", "Right")}
    pelvis = 0.5 * (hp["Left"] + hp["Right"])
    chest = np.array([0.0, 0.0, sh["Left"][2] + 0.02])
    bones = [("Hips", None, pelvis, pelvis + [0, 0, 0.1], False),
             ("Spine", "Hips", pelvis + [0, 0, 0.1], chest, True),
             ("Neck", "Spine", chest, head - [0, 0, 0.12], True),
             ("Head", "Neck", head - [0, 0, 0.12], head + [0, 0, 0.12], True)]
    for side, t1_0 in (("Left", 0.0), ("Right", 180.0)):
        up, fo = body.lengths[f"{side}UpperArm"], body.lengths[f"{side}Forearm"]
        th, sn = body.lengths[f"{side}Thigh"], body.lengths[f"{side}Shin"]
        if pose == "T":
            arm, leg = (t1_0, 0.0, 0.0), (-90.0, 0.0, 0.0)
        else:   # A-pose: arms 45 deg down, elbows bent 12 deg, legs spread 8 deg, knees bent 4 deg
            arm = (-45.0 if side == "Left" else 225.0, 5.0, 12.0)
            leg = (-82.0 if side == "Left" else 262.0, 3.0, 4.0)
        elbow = sh[side] + up * plane_dir(arm[0], arm[1])
        wrist = elbow + fo * plane_dir(arm[0], arm[1] + arm[2])
        hand_tip = wrist + 0.08 * plane_dir(arm[0], arm[1] + arm[2])
        knee = hp[side] + th * plane_dir(leg[0], leg[1])
        ankle = knee + sn * plane_dir(leg[0], leg[1] - leg[2])
        toe = np.array([ankle[0], ankle[1] - 0.15, 0.0])
        bones += [(f"Shoulder.{side[0]}", "Spine", chest, sh[side], False),
                  (f"UpperArm.{side[0]}", f"Shoulder.{side[0]}", sh[side], elbow, True),
                  (f"Forearm.{side[0]}", f"UpperArm.{side[0]}", elbow, wrist, True),
                  (f"Hand.{side[0]}", f"Forearm.{side[0]}", wrist, hand_tip, True),
                  (f"Thigh.{side[0]}", "Hips", hp[side], knee, False),
                  (f"Shin.{side[0]}", f"Thigh.{side[0]}", knee, ankle, True),
                  (f"Foot.{side[0]}", f"Shin.{side[0]}", ankle, toe, True)]
    return bones


MAPPING = {"root": "Hips", "head": "Head"}
for _s, _n in (("Left", "L"), ("Right", "R")):
    MAPPING.update({f"{_s}UpperArm": f"UpperArm.{_n}", f"{_s}Forearm": f"Forearm.{_n}", f"{_s}Hand": f"Hand.{_n}",
                    f"{_s}Thigh": f"Thigh.{_n}", f"{_s}Shin": f"Shin.{_n}", f"{_s}Foot": f"Foot.{_n}"})


def build_rig(bpy, rng, name, pose, obj_matrix, yaw=0.0, offset=(0.0, 0.0, 0.0), top_bone=False,
              rotation_modes=("QUATERNION",), root_local_location=True):
    from core.body import default_body

    body = default_body(1.8)
    arm = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, arm)
    bpy.context.scene.collection.objects.link(obj)
    obj.matrix_world = [list(r) for r in obj_matrix]
    bpy.context.view_layer.objects.active = obj
    bpy.context.view_layer.update()
    m = np.array(obj.matrix_world)
    w = rot_z(yaw)

    def to_arm(p_model):
        p_w = w @ np.asarray(p_model) + np.asarray(offset)
        return np.linalg.solve(m[:3, :3], p_w - m[:3, 3])

    bpy.ops.object.mode_set(mode="EDIT")
    ebs = arm.edit_bones
    skel = model_skeleton(body, pose)
    if top_bone:
        eb = ebs.new("RootTop")
        eb.head, eb.tail = to_arm([0, 0, 0]), to_arm([0, 0.3, 0])
        eb.roll = 0.7
    for bname, parent, head, tail, connect in skel:
        eb = ebs.new(bname)
        eb.head, eb.tail = to_arm(head), to_arm(tail)
        eb.roll = float(rng.uniform(-np.pi, np.pi))
        if parent:
            eb.parent = ebs[parent]
            eb.use_connect = connect
        elif top_bone:
            eb.parent = ebs["RootTop"]
    bpy.ops.object.mode_set(mode="OBJECT")
    arm.bones["Hips"].use_local_location = root_local_location
    for i, pb in enumerate(obj.pose.bones):
        pb.rotation_mode = rotation_modes[i % len(rotation_modes)]
    bpy.context.view_layer.update()
    return obj


def mixamo_matrix():
    m = np.eye(4)
    m[:3, :3] = rot_x(90.0) * 0.01
    m[:3, 3] = [0.4, -0.2, 0.0]
    return m


def moved(yaw, offset):
    m = np.eye(4)
    m[:3, :3] = rot_z(yaw)
    m[:3, 3] = offset
    return m


# -- motion ------------------------------------------------------------------------------------------

def random_motion(rng, body, seconds=3.0, knot_step=8, frame_start=1):
    from core.solver.kinematics import JointLimits, forward_kinematics
    from core.motion import Motion
    from core.curve import Spline

    n = int(seconds * FPS)
    frames = np.arange(frame_start, frame_start + n)
    t = (frames - frame_start) / FPS
    ch = np.empty((n, 15))
    ch[:, 0] = 0.25 * np.sin(2 * np.pi * 0.3 * t + rng.uniform(0, 6))
    ch[:, 1] = 0.2 * np.sin(2 * np.pi * 0.25 * t + rng.uniform(0, 6))
    ch[:, 2] = body.head_height - 0.05 + 0.04 * np.sin(2 * np.pi * 0.7 * t + rng.uniform(0, 6))
    tab = JointLimits.paper().table
    for limb in range(4):
        for a in range(3):
            lo, hi = tab[limb, a]
            mid, half = 0.5 * (lo + hi), 0.4 * (hi - lo)
            s = sum(rng.uniform(0.3, 0.6) * np.sin(2 * np.pi * rng.uniform(0.2, 1.0) * t + rng.uniform(0, 6))
                    for _ in range(2))
            ch[:, 3 + 3 * limb + a] = mid + half * s / 1.2
    inner = np.arange(frames[0] + knot_step, frames[-1] - knot_step / 2, knot_step, dtype=float)
    knots = np.concatenate([[frames[0]] * 4, inner, [frames[-1]] * 4]).astype(float)
    bs = make_lsq_spline(frames.astype(float), ch, knots, k=3)
    spline = Spline(bs.t, bs.c, 3)
    fk = forward_kinematics(spline(frames), body)
    return Motion(FPS, frames, spline(frames), spline, fk["effectors"], fk["effectors"], body)


# -- evaluation --------------------------------------------------------------------------------------

def evaluated_effectors(bpy, obj, frames):
    """Head (midpoint of the head bone), hands and feet (bone heads), world, from the depsgraph per frame."""
    names = ("Head", "Hand.L", "Hand.R", "Foot.L", "Foot.R")
    out = np.empty((len(frames), 5, 3))
    scene = bpy.context.scene
    for i, f in enumerate(frames):
        scene.frame_set(int(f))
        ob = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        mw = np.array(ob.matrix_world)
        for j, n in enumerate(names):
            pb = ob.pose.bones[n]
            p = 0.5 * (np.array(pb.head) + np.array(pb.tail)) if n == "Head" else np.array(pb.head)
            out[i, j] = mw[:3, :3] @ p + mw[:3, 3]
    return out


def expected_effectors(meas, motion):
    from core.solver.kinematics import forward_kinematics

    fk = forward_kinematics(motion.spline(motion.frames), meas.body)
    return meas.model_to_world_points(fk["effectors"])


RIGS = {
    "tpose_quat": dict(pose="T", obj_matrix=moved(0.0, (0.0, 0.0, 0.0)), rotation_modes=("QUATERNION",)),
    "apose_euler": dict(pose="A", obj_matrix=moved(35.0, (1.0, -2.0, 0.0)), yaw=35.0, offset=(1.0, -2.0, 0.0),
                        rotation_modes=("XYZ", "ZXY", "YZX", "XZY", "QUATERNION", "ZYX", "YXZ")),
    "mixamo_cm": dict(pose="T", obj_matrix=mixamo_matrix(), offset=(0.4, -0.2, 0.0), top_bone=True,
                      root_local_location=False, rotation_modes=("QUATERNION", "YZX")),
}


@pytest.mark.parametrize("rig", list(RIGS))
def test_rig_follows_core_fk_at_every_frame(ext, rig):
    import bpy

    rt = ext_module("addon.retarget.keyframes")
    measure = ext_module("addon.retarget.measure")
    rng = np.random.default_rng(sum(map(ord, rig)))
    obj = build_rig(bpy, rng, rig, **RIGS[rig])
    meas = measure.measure_rig(obj, MAPPING, compute_rest_channels=False)
    motion = random_motion(rng, meas.body)
    for name in ("Spine", "Shoulder.L", "Hips", "Neck", "Forearm.R", "Hand.L"):   # a stale pose the keys must undo
        pb = obj.pose.bones[name]
        pb.location = (0.05, -0.02, 0.03)
        pb.rotation_quaternion = (0.9, 0.3, 0.2, 0.1)
        pb.rotation_euler = (0.3, -0.2, 0.4)
    logs, fractions = [], []
    res = rt.retarget(obj, motion, MAPPING, meas, report=logs.append, progress=fractions.append)
    assert fractions[-1] == 1.0 and np.all(np.diff(fractions) >= 0)
    assert obj.animation_data.action.name == res.action_name
    assert res.keyframes == len(motion.keyframes)
    got = evaluated_effectors(bpy, obj, motion.frames)
    want = expected_effectors(meas, motion)
    err_mm = np.linalg.norm(got - want, axis=2) * 1e3
    assert err_mm.max() < 2.0, f"max {err_mm.max():.3f} mm at frame {motion.frames[np.argmax(err_mm.max(1))]}"
    # the reported figure is the one the depsgraph shows
    assert abs(res.max_deviation_mm - err_mm.max()) < 0.02
    assert res.max_deviation_mm <= rt.DEFAULT_TOLERANCE_MM + 0.02
    assert res.per_effector_max_mm["Head"] < 0.01     # the root location is exactly the spline
    assert res.timings["total"] > 0 and logs and res.action_name in logs[-1]
    print(rig, res.summary(), res.keys_added, res.timings)


def _fcurves(bpy, action, obj):
    from bpy_extras import anim_utils

    if hasattr(action, "fcurves") and "slots" not in bpy.types.Action.bl_rna.properties:
        return list(action.fcurves)
    return list(anim_utils.action_get_channelbag_for_slot(action, obj.animation_data.action_slot).fcurves)


def _fc(bpy, action, obj, bone, prop, index):
    path = f'pose.bones["{bone}"].{prop}'
    for fc in _fcurves(bpy, action, obj):
        if fc.data_path == path and fc.array_index == index:
            return fc
    raise KeyError(path)


def test_keys_are_the_mapped_values_and_the_poses_at_keys(ext):
    """At each key the F-curve value is the channel of the exact pose: the rig's joints equal FK at key frames,
    and the stored bases equal Blender's own conversion of the model's world rotation (convert_space)."""
    import bpy
    from mathutils import Matrix

    rt = ext_module("addon.retarget.keyframes")
    measure = ext_module("addon.retarget.measure")
    rng = np.random.default_rng(7)
    obj = build_rig(bpy, rng, "keys", pose="A", obj_matrix=mixamo_matrix(), offset=(0.4, -0.2, 0.0))
    meas = measure.measure_rig(obj, MAPPING, compute_rest_channels=False)
    motion = random_motion(rng, meas.body, seconds=1.5)
    res = rt.retarget(obj, motion, MAPPING, meas, report=lambda s: None)
    action = obj.animation_data.action
    keys = motion.keyframes
    # every channel curve: Bezier keys, FREE handles at t -+ h/3
    fc = _fc(bpy, action, obj, "UpperArm.L", "rotation_quaternion", 0)
    n = len(fc.keyframe_points)
    co = np.empty(2 * n, np.float32)
    fc.keyframe_points.foreach_get("co", co)
    hl = np.empty(2 * n, np.float32)
    fc.keyframe_points.foreach_get("handle_left", hl)
    t = co[0::2].astype(float)
    np.testing.assert_allclose(t[1:] - hl[2::2], np.diff(t) / 3, atol=1e-4)
    assert all(k.interpolation == "BEZIER" and k.handle_left_type == "FREE" for k in fc.keyframe_points)
    assert np.all(np.isin(keys, t))
    # world rotation of the model, converted by Blender: Delta_p = W A(t) A(r)^-1 W^-1 (the docs' formula)
    w = meas.model_to_world
    sh, el = meas.joints["LeftShoulder"], meas.joints["LeftElbow"]
    v = w.T @ (el - sh) / np.linalg.norm(el - sh)
    t1r, t2r = np.degrees(np.arctan2(v[2], v[0])), np.degrees(np.arcsin(-v[1]))

    def a_mat(t1, phi):
        ry = np.array([[np.cos(-t1), 0, np.sin(-t1)], [0, 1, 0], [-np.sin(-t1), 0, np.cos(-t1)]])
        rz = np.array([[np.cos(-phi), -np.sin(-phi), 0], [np.sin(-phi), np.cos(-phi), 0], [0, 0, 1]])
        return ry @ rz

    bone = obj.data.bones["UpperArm.L"]
    mw = np.array(obj.matrix_world)
    rest_world = mw @ np.array(bone.matrix_local)
    for k in keys[1:-1:3]:
        bpy.context.scene.frame_set(int(k))
        t1, t2 = np.radians(motion.spline([k])[0, 3:5])
        delta = w @ a_mat(t1, t2) @ a_mat(np.radians(t1r), np.radians(t2r)).T @ w.T
        target = rest_world.copy()
        target[:3, :3] = delta @ rest_world[:3, :3]
        local = obj.convert_space(pose_bone=obj.pose.bones["UpperArm.L"], matrix=Matrix(target.tolist()),
                                  from_space="WORLD", to_space="LOCAL")
        q_ref = np.array(local.to_quaternion())
        q = np.array([_fc(bpy, action, obj, "UpperArm.L", "rotation_quaternion", j).evaluate(k) for j in range(4)])
        assert min(np.abs(q - q_ref).max(), np.abs(q + q_ref).max()) < 2e-6
    # joints at the key frames: FK to float32 precision (no interpolation error at keys)
    got = evaluated_effectors(bpy, obj, keys)
    from core.solver.kinematics import forward_kinematics

    want = meas.model_to_world_points(forward_kinematics(motion.spline(keys), meas.body)["effectors"])
    assert np.abs(got - want).max() < 2e-5
    assert res.keys_written >= 15 * len(keys)


def _action_data(bpy, action, obj):
    out = {}
    for fc in _fcurves(bpy, action, obj):
        n = len(fc.keyframe_points)
        co = np.empty(2 * n, np.float32)
        fc.keyframe_points.foreach_get("co", co)
        out[(fc.data_path, fc.array_index)] = co
    return out


def test_existing_action_untouched_and_keys_are_the_animation(ext):
    import bpy

    rt = ext_module("addon.retarget.keyframes")
    measure = ext_module("addon.retarget.measure")
    rng = np.random.default_rng(11)
    obj = build_rig(bpy, rng, "existing", pose="T", obj_matrix=moved(0.0, (0.0, 0.0, 0.0)))
    pb = obj.pose.bones["UpperArm.L"]
    for f, ang in ((1, 0.0), (20, 0.5), (40, -0.3)):
        pb.rotation_quaternion = (np.cos(ang), np.sin(ang), 0.0, 0.0)
        pb.keyframe_insert("rotation_quaternion", frame=f)
    old = obj.animation_data.action
    old_name = old.name
    before = _action_data(bpy, old, obj)
    meas = measure.measure_rig(obj, MAPPING, compute_rest_channels=False)
    motion = random_motion(rng, meas.body, seconds=2.0)
    res = rt.retarget(obj, motion, MAPPING, meas, report=lambda s: None)
    assert obj.animation_data.action.name == res.action_name != old_name
    assert bpy.data.actions.get(old_name) is not None
    old = bpy.data.actions[old_name]
    assert res.protected_previous == old_name and old.use_fake_user
    if "slots" in bpy.types.Action.bl_rna.properties:
        from bpy_extras import anim_utils

        after = {}
        for fc in anim_utils.action_get_channelbag_for_slot(old, old.slots[0]).fcurves:
            co = np.empty(2 * len(fc.keyframe_points), np.float32)
            fc.keyframe_points.foreach_get("co", co)
            after[(fc.data_path, fc.array_index)] = co
    else:
        after = {(fc.data_path, fc.array_index): np.array([c for k in fc.keyframe_points for c in k.co], np.float32)
                 for fc in old.fcurves}
    assert before.keys() == after.keys()
    for k in before:
        np.testing.assert_array_equal(before[k], after[k])

    # moving one key moves the pose around it, and only there
    action = obj.animation_data.action
    fc = _fc(bpy, action, obj, "UpperArm.L", "rotation_quaternion", 1)
    kps = fc.keyframe_points
    j = len(kps) // 2
    kf = kps[j].co[0]
    probe = [int(kf), int(kps[j - 2].co[0]) - 1]
    ref = evaluated_effectors(bpy, obj, probe)
    for attr in ("co", "handle_left", "handle_right"):
        p = getattr(kps[j], attr)
        p[1] = p[1] + 0.3
    fc.update()
    moved_pose = evaluated_effectors(bpy, obj, probe)
    assert np.linalg.norm(moved_pose[0, 1] - ref[0, 1]) > 0.02      # the left hand moved at the key
    np.testing.assert_allclose(moved_pose[1], ref[1], atol=1e-6)    # two keys away: unchanged


def test_failure_changes_nothing(ext, monkeypatch):
    import bpy

    rt = ext_module("addon.retarget.keyframes")
    anim = ext_module("addon.common.anim")
    measure = ext_module("addon.retarget.measure")
    rng = np.random.default_rng(3)
    obj = build_rig(bpy, rng, "fail", pose="T", obj_matrix=moved(0.0, (0.0, 0.0, 0.0)), rotation_modes=("XYZ",))
    meas = measure.measure_rig(obj, MAPPING, compute_rest_channels=False)
    motion = random_motion(rng, meas.body, seconds=1.0)
    actions = set(bpy.data.actions.keys())
    with pytest.raises(rt.RetargetError, match="bone 'Nope' \\(role 'LeftHand'\\)"):
        rt.retarget(obj, motion, {**MAPPING, "LeftHand": "Nope"}, meas)
    with pytest.raises(rt.RetargetError, match="rotation_mode"):
        rt.retarget(obj, motion, MAPPING, meas, rotation_mode="EULER")
    calls = []

    def broken(*a, **k):
        calls.append(1)
        if len(calls) > 10:
            raise RuntimeError("disk full")
        return real(*a, **k)

    real = anim.write_bezier
    monkeypatch.setattr(anim, "write_bezier", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        rt.retarget(obj, motion, MAPPING, meas, rotation_mode="QUATERNION")
    assert set(bpy.data.actions.keys()) == actions
    assert obj.animation_data is None
    assert all(pb.rotation_mode == "XYZ" for pb in obj.pose.bones)
    with pytest.raises(rt.RetargetError, match="axis-angle"):
        obj.pose.bones["Forearm.R"].rotation_mode = "AXIS_ANGLE"
        rt.retarget(obj, motion, MAPPING, meas)
    assert set(bpy.data.actions.keys()) == actions


def test_rotation_mode_override_and_nonuniform_scale_reported(ext):
    """rotation_mode sets the limb bones' mode; a non-uniformly scaled object is warned about and its deviation
    is reported as the depsgraph measures it."""
    import bpy

    rt = ext_module("addon.retarget.keyframes")
    measure = ext_module("addon.retarget.measure")
    rng = np.random.default_rng(5)
    m = moved(10.0, (0.0, 0.0, 0.0))
    m[:3, :3] = m[:3, :3] @ np.diag([1.0, 1.0, 1.15])
    obj = build_rig(bpy, rng, "aniso", pose="T", obj_matrix=m, yaw=10.0, rotation_modes=("XYZ",))
    meas = measure.measure_rig(obj, MAPPING, compute_rest_channels=False)
    motion = random_motion(rng, meas.body, seconds=1.0)
    obj.pose.bones["Hand.L"].constraints.new("COPY_LOCATION")   # no target: no effect, but it is named
    logs = []
    res = rt.retarget(obj, motion, MAPPING, meas, rotation_mode="QUATERNION", report=logs.append)
    assert any("'Hand.L' has active constraints" in w for w in res.warnings)
    assert obj.pose.bones["UpperArm.L"].rotation_mode == "QUATERNION"
    assert obj.pose.bones["Spine"].rotation_mode == "XYZ"
    assert any("non-uniform" in w for w in res.warnings) and any("non-uniform" in s for s in logs)
    got = evaluated_effectors(bpy, obj, motion.frames)
    err_mm = np.linalg.norm(got - expected_effectors(meas, motion), axis=2) * 1e3
    assert err_mm.max() > 2.0          # a 15 % stretch cannot be followed by rotations ...
    assert abs(res.max_deviation_mm - err_mm.max()) < 0.05   # ... and the report says so
