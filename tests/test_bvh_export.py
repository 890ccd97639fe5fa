# SPDX-License-Identifier: GPL-3.0-or-later
"""BVH export: an independent BVH parser + FK (from the format's spec) must land on the model's joints."""

from __future__ import annotations

import numpy as np
import pytest

from core.body import default_body
from core.errors import InputError
from core.formats.bvh_export import write_bvh
from core.solver.kinematics import JointLimits, forward_kinematics

BODY = default_body(1.8)
LIM = JointLimits.paper().table


def _rot(axis, deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    if axis == "X":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "Y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _parse_bvh(text):
    """Tiny BVH reader: joints (name, parent, offset, channels) in file order, frame time, motion."""
    tok = text.split()
    joints, stack, i = [], [], 0
    while tok[i] != "MOTION":
        t = tok[i]
        if t in ("ROOT", "JOINT"):
            joints.append({"name": tok[i + 1], "parent": stack[-1] if stack else None, "channels": []})
            i += 2
        elif t == "End":                                        # End Site
            joints.append({"name": joints[stack[-1]]["name"] + "_End", "parent": stack[-1], "channels": []})
            i += 2
        elif t == "{":
            stack.append(len(joints) - 1)
            i += 1
        elif t == "}":
            stack.pop()
            i += 1
        elif t == "OFFSET":
            joints[stack[-1]]["offset"] = np.array([float(x) for x in tok[i + 1:i + 4]])
            i += 4
        elif t == "CHANNELS":
            n = int(tok[i + 1])
            joints[stack[-1]]["channels"] = tok[i + 2:i + 2 + n]
            i += 2 + n
        else:
            i += 1
    assert tok[i + 1] == "Frames:" and tok[i + 3] == "Frame" and tok[i + 4] == "Time:"
    frames, frame_time = int(tok[i + 2]), float(tok[i + 5])
    motion = np.array([float(x) for x in tok[i + 6:]]).reshape(frames, -1)
    return joints, frame_time, motion


def _bvh_fk(joints, motion):
    """World positions (F, J, 3): position channels translate, rotations apply in the listed order."""
    F = motion.shape[0]
    pos = np.zeros((F, len(joints), 3))
    col = 0
    for f in range(F):
        col = 0
        R = [None] * len(joints)
        for j, jt in enumerate(joints):
            local_t = jt["offset"].copy()
            local_r = np.eye(3)
            for c in jt["channels"]:
                v = motion[f, col]
                col += 1
                if c.endswith("position"):
                    local_t = local_t + v * np.eye(3)["XYZ".index(c[0])]
                else:
                    local_r = local_r @ _rot(c[0], v)
            if jt["parent"] is None:
                pos[f, j], R[j] = local_t, local_r
            else:
                pa = jt["parent"]
                pos[f, j] = pos[f, pa] + R[pa] @ local_t
                R[j] = R[pa] @ local_r
    assert col == motion.shape[1]
    return pos


def _model(v):
    return np.stack([v[..., 0], -v[..., 2], v[..., 1]], axis=-1)


def _random_channels(rng, F):
    ch = np.zeros((F, 15))
    ch[:, :3] = rng.normal(scale=0.4, size=(F, 3)) + [0.0, 0.0, BODY.head_height]
    for i in range(4):
        ch[:, 3 + 3 * i: 6 + 3 * i] = rng.uniform(LIM[i][:, 0], LIM[i][:, 1], size=(F, 3))
    return ch


@pytest.mark.parametrize("units, scale", [("m", 1.0), ("cm", 100.0)])
def test_bvh_reproduces_forward_kinematics(tmp_path, rng, units, scale):
    ch = _random_channels(rng, 200)
    path = tmp_path / "take.bvh"
    write_bvh(path, ch, BODY, fps=60.0, units=units)
    joints, frame_time, motion = _parse_bvh(path.read_text())
    assert frame_time == pytest.approx(1 / 60, abs=1e-9)
    names = [j["name"] for j in joints]
    pos = _model(_bvh_fk(joints, motion)) / scale
    fk = forward_kinematics(ch, BODY)
    np.testing.assert_allclose(pos[:, names.index("Head")], fk["effectors"][:, 0], atol=1e-6)
    for i, (root, mid) in enumerate([("LeftShoulder", "LeftElbow"), ("RightShoulder", "RightElbow"),
                                     ("LeftHip", "LeftKnee"), ("RightHip", "RightKnee")]):
        np.testing.assert_allclose(pos[:, names.index(root)], fk["roots"][:, i], atol=1e-6)
        np.testing.assert_allclose(pos[:, names.index(mid)], fk["mids"][:, i], atol=1e-6)
        np.testing.assert_allclose(pos[:, names.index(mid + "_End")], fk["effectors"][:, i + 1], atol=1e-6)
    # the root has position channels only, every other joint three rotations
    assert joints[0]["channels"] == ["Xposition", "Yposition", "Zposition"]
    assert all(len(j["channels"]) == 3 and all(c.endswith("rotation") for c in j["channels"])
               for j in joints[1:] if not j["name"].endswith("_End"))


def test_rest_pose_is_a_t_pose_with_legs_down(tmp_path):
    path = tmp_path / "rest.bvh"
    write_bvh(path, np.zeros((1, 15)), BODY, fps=30)
    joints, _, _ = _parse_bvh(path.read_text())
    off = {j["name"]: j["offset"] for j in joints}
    L = BODY.lengths
    np.testing.assert_allclose(off["LeftElbow"], [L["LeftUpperArm"], 0, 0], atol=1e-8)    # +x = its left
    np.testing.assert_allclose(off["RightElbow"], [-L["RightUpperArm"], 0, 0], atol=1e-8)
    np.testing.assert_allclose(off["LeftKnee"], [0, -L["LeftThigh"], 0], atol=1e-8)       # Y up
    np.testing.assert_allclose(off["LeftShoulder"][1], BODY.offsets["LeftShoulder"][2], atol=1e-8)


def test_bvh_validation(tmp_path):
    ch = np.zeros((5, 15))
    with pytest.raises(InputError, match=r"shape \(F >= 1, 15\)"):
        write_bvh(tmp_path / "a.bvh", np.zeros((5, 14)), BODY, 60)
    with pytest.raises(InputError, match="fps"):
        write_bvh(tmp_path / "a.bvh", ch, BODY, 0)
    with pytest.raises(InputError, match="units"):
        write_bvh(tmp_path / "a.bvh", ch, BODY, 60, units="mm")
    ch[3, 7] = np.nan
    with pytest.raises(InputError, match="Right_Shoulder_Angle2 is not finite at frame 103"):
        write_bvh(tmp_path / "a.bvh", ch, BODY, 60, frame_start=100)
    with pytest.raises(InputError, match="cannot write"):
        write_bvh(tmp_path / "no" / "such" / "dir.bvh", np.zeros((2, 15)), BODY, 60)


def test_blender_importer_reproduces_forward_kinematics(tmp_path, rng):
    """Blender's own BVH importer (default axes: forward -Z, up Y) puts the joints on the model's FK."""
    bpy = pytest.importorskip("bpy")
    ch = _random_channels(rng, 6)
    path = tmp_path / "take.bvh"
    write_bvh(path, ch, BODY, fps=60.0)
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.import_anim.bvh(filepath=str(path), frame_start=1)
    ob = bpy.context.view_layer.objects.active
    fk = forward_kinematics(ch, BODY)
    for f in range(ch.shape[0]):
        bpy.context.scene.frame_set(1 + f)
        M, pb = ob.matrix_world, ob.pose.bones
        np.testing.assert_allclose(np.array(M @ pb["Head"].head), fk["effectors"][f, 0], atol=1e-5)
        for i, mid in enumerate(("LeftElbow", "RightElbow", "LeftKnee", "RightKnee")):
            np.testing.assert_allclose(np.array(M @ pb[mid].head), fk["mids"][f, i], atol=1e-5)
            np.testing.assert_allclose(np.array(M @ pb[mid].tail), fk["effectors"][f, i + 1], atol=1e-5)
    bpy.ops.wm.read_homefile(use_empty=True)
