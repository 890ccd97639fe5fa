# SPDX-License-Identifier: GPL-3.0-or-later
"""BVH reader: parsing, forward kinematics against an independent scipy reference, CMU effectors."""

from __future__ import annotations

import numpy as np
import pytest
from support import shared_data
from scipy.spatial.transform import Rotation

from core.errors import FormatError
from core.formats.bvh import (CMU_SCALE, Y_UP_TO_Z_UP, bvh_world_positions, mocap_effectors, read_bvh)
from core.names import EFFECTORS

TINY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Arm
  {
    OFFSET 1 0 0
    CHANNELS 2 Yrotation Xrotation
    End Site
    {
      OFFSET 0 1 0
    }
  }
  JOINT Leg
  {
    OFFSET 0 -2 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 -1 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.04
0 0 0 0 0 0 0 0 0 0 0
1 2 3 90 0 0 0 0 0 0 0
0 0 0 0 0 0 90 90 0 0 90
"""


def write(tmp_path, text, name="t.bvh"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_tiny_bvh_parses(tmp_path):
    b = read_bvh(write(tmp_path, TINY))
    assert b.names == ("Hips", "Arm", "Arm_End", "Leg", "Leg_End")
    assert b.parents.tolist() == [-1, 0, 1, 0, 3]
    assert b.end_site == (False, False, True, False, True)
    assert b.channels[1] == ("Yrotation", "Xrotation")
    assert b.channel_start.tolist() == [0, 6, 8, 8, 11]
    assert b.motion.shape == (3, 11)
    assert b.frame_time == 0.04 and b.fps == 25.0
    np.testing.assert_array_equal(b.offsets[3], [0, -2, 0])


def test_tiny_bvh_hand_checked_positions(tmp_path):
    P = bvh_world_positions(read_bvh(write(tmp_path, TINY)))
    # frame 0: rest pose, offsets add up
    np.testing.assert_allclose(P[0], [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, -2, 0], [0, -3, 0]], atol=1e-12)
    # frame 1: root at (1, 2, 3) turned 90 deg about Z: x -> y, y -> -x
    np.testing.assert_allclose(P[1], [[1, 2, 3], [1, 3, 3], [0, 3, 3], [3, 2, 3], [4, 2, 3]], atol=1e-12)
    # frame 2: Arm "Yrotation Xrotation" = Ry(90) @ Rx(90): (0,1,0) -> Rx -> (0,0,1) -> Ry -> (1,0,0);
    # the other order would give (0,0,1). Leg "X Y Z" with (0, 0, 90) = Rz(90): (0,-1,0) -> (1,0,0)
    np.testing.assert_allclose(P[2, 2], [2, 0, 0], atol=1e-12)
    np.testing.assert_allclose(P[2, 4], [1, -2, 0], atol=1e-12)
    sub = bvh_world_positions(read_bvh(write(tmp_path, TINY)), joints=["Leg_End", "Arm"])
    np.testing.assert_allclose(sub, P[:, [4, 1]])


def reference_positions(bvh):
    """Independent per-frame FK: 4x4 matrices, scipy intrinsic (upper-case) Euler sequences."""
    F, J = bvh.n_frames, len(bvh.names)
    out = np.zeros((F, J, 3))
    for f in range(F):
        world = [None] * J
        for j in range(J):
            chans = bvh.channels[j]
            vals = bvh.motion[f, bvh.channel_start[j]: bvh.channel_start[j] + len(chans)]
            M = np.eye(4)
            M[:3, 3] = bvh.offsets[j]
            rot_axes = "".join(c[0] for c in chans if c.endswith("rotation"))
            rot_vals = [v for c, v in zip(chans, vals) if c.endswith("rotation")]
            for c, v in zip(chans, vals):
                if c.endswith("position"):
                    M[:3, 3]["XYZ".index(c[0])] += v
            if rot_axes:
                M[:3, :3] = Rotation.from_euler(rot_axes, rot_vals, degrees=True).as_matrix()
            p = bvh.parents[j]
            world[j] = M if p < 0 else world[p] @ M
            out[f, j] = world[j][:3, 3]
    return out


def test_fk_matches_scipy_reference_on_cmu_frames():
    b = read_bvh(shared_data("mocap", "cmu", "131_01.bvh"))   # arms are "Z X Y", the rest "Z Y X"
    assert b.channels[b.index("LeftShoulder")] == ("Zrotation", "Xrotation", "Yrotation")
    assert b.channels[b.index("LeftHip")] == ("Zrotation", "Yrotation", "Xrotation")
    sub = type(b)(b.names, b.parents, b.offsets, b.channels, b.channel_start, b.end_site,
                  b.motion[::97], b.frame_time, b.source)
    np.testing.assert_allclose(bvh_world_positions(sub), reference_positions(sub), atol=1e-9)


def test_fk_matches_scipy_reference_with_random_angles_and_orders(tmp_path, rng):
    orders = ["Zrotation Yrotation Xrotation", "Xrotation Zrotation Yrotation", "Yrotation Xrotation Zrotation",
              "Xrotation Yrotation"]
    lines = ["HIERARCHY", "ROOT a", "{", "OFFSET 0.5 0 0", "CHANNELS 6 Xposition Yposition Zposition " + orders[1]]
    n_ch = 6
    depth = 1
    for k in range(5):
        o = orders[k % len(orders)]
        off = rng.normal(size=3)
        lines += [f"JOINT j{k}", "{", "OFFSET " + " ".join(f"{v:.6f}" for v in off),
                  f"CHANNELS {len(o.split())} {o}"]
        n_ch += len(o.split())
        depth += 1
    lines += ["End Site", "{", "OFFSET 0 0.3 -0.2", "}"] + ["}"] * depth
    F = 6
    motion = rng.uniform(-180, 180, (F, n_ch))
    lines += ["MOTION", f"Frames: {F}", "Frame Time: 0.01"] + [" ".join(f"{v:.6f}" for v in row) for row in motion]
    b = read_bvh(write(tmp_path, "\n".join(lines) + "\n"))
    assert b.motion.shape == (F, n_ch)
    np.testing.assert_allclose(bvh_world_positions(b), reference_positions(b), atol=1e-9)


@pytest.mark.parametrize("edit, match", [
    (lambda s: s.replace("OFFSET 1 0 0", "OFFSET 1 zero 0"), r"line 8: OFFSET of 'Arm': 'zero' is not a number"),
    (lambda s: s.replace("CHANNELS 2 Yrotation Xrotation", "CHANNELS 2 Yrotation Wrotation"),
     r"line 9: CHANNELS of 'Arm': unknown channel 'Wrotation'"),
    (lambda s: s.replace("CHANNELS 2 Yrotation", "CHANNELS two Yrotation"), r"line 9: .*count 'two'"),
    (lambda s: s.replace("1 2 3 90 0 0 0 0 0 0 0\n", "1 2 3 90 0 0 0 0 0 0\n"),
     r"line 29: motion row 1 has 10 values, the hierarchy has 11 channels"),
    (lambda s: s.replace("0 0 0 0 0 0 90 90 0 0 90\n", "0 0 0 0 0 0 90 x 0 0 90\n"),
     r"line 30: motion row 2: 'x' is not a number"),
    (lambda s: s.replace("Frames: 3", "Frames: 4"), r"'Frames: 4' but the file holds 3 motion rows"),
    (lambda s: s.replace("Frames: 3", "Frames: 2"), r"line 30: more motion rows"),
    (lambda s: s.replace("Frame Time: 0.04", "Frame Time: 0"), r"line 27: frame time must be a positive"),
    (lambda s: s.replace("MOTION", "MOTON"), r"no MOTION section"),
    (lambda s: s.replace("HIERARCHY", "HIERARCHIES"), r"line 1: expected 'HIERARCHY'"),
    (lambda s: s.replace("JOINT Leg", "JIONT Leg"), r"line 15: unexpected 'JIONT' inside joint 'Hips'"),
    (lambda s: s.replace("JOINT Leg", "JOINT Arm"), r"joint names must be unique, repeated: Arm"),
])
def test_malformed_bvh_names_the_line(tmp_path, edit, match):
    p = write(tmp_path, edit(TINY))
    with pytest.raises(FormatError, match=match) as e:
        read_bvh(p)
    assert str(p) in str(e.value)


def test_missing_file_is_a_format_error(tmp_path):
    with pytest.raises(FormatError, match="cannot read"):
        read_bvh(tmp_path / "nope.bvh")


def test_unknown_joint_is_named(tmp_path):
    b = read_bvh(write(tmp_path, TINY))
    with pytest.raises(FormatError, match="no joint named 'Spine'"):
        bvh_world_positions(b, joints=["Spine"])


# ------------------------------------------------------------------------------------- CMU clips

CLIPS = {"131_01": 994, "131_03": 1102, "01_01": 2751}


@pytest.mark.parametrize("clip", sorted(CLIPS))
def test_mocap_effectors_are_plausible(clip):
    path = shared_data("mocap", "cmu", f"{clip}.bvh")
    tr = mocap_effectors(path)
    P = tr.points
    assert tr.fps == 120.0
    assert P.shape == (CLIPS[clip], 5, 3) and np.all(np.isfinite(P))
    assert tr.frames[0] == (1 if clip == "01_01" else 0)          # 01_01's T-pose frame 0 is dropped
    head = P[:, 0, 2]
    feet = P[:, 3:, 2]
    # The Head joint is the base of the skull: 1.33 m for CMU subject 131, 1.40 m for subject 01
    assert 1.25 < np.median(head) < 1.9
    # feet near the floor: a planted ankle is a few cm up, never far below the floor
    assert 0.0 < np.percentile(feet, 10) < 0.15
    assert feet.min() > -0.05
    # proportions: hands between the feet and the head most of the time, shoulder-wide apart at rest
    hands = P[:, 1:3, 2]
    assert np.median(hands) < np.median(head) and np.median(hands) > np.median(feet)
    span = np.linalg.norm(P[:, 1] - P[:, 2], axis=1)
    assert 0.2 < np.median(span) < 1.9
    # every clip moves forward: the actor faces -Y at the start, and walks / jumps that way
    assert P[-1, 0, 1] - P[0, 0, 1] < -1.5


@pytest.mark.parametrize("clip", ["131_01", "01_01"])
def test_cmu_model_frame_is_the_documented_transform(clip):
    """Rebuild the effectors from the FK in file units with meta's floor and yaw; check the facing
    with an independent joint pair (the hips)."""
    path = shared_data("mocap", "cmu", f"{clip}.bvh")
    tr = mocap_effectors(path)
    b = read_bvh(path)
    j = [tr.meta["joints"][e] for e in EFFECTORS]
    hips = ("LeftHip", "RightHip") if "LeftHip" in b.names and "LeftUpLeg" not in b.names else ("LeftUpLeg",
                                                                                                 "RightUpLeg")
    P = bvh_world_positions(b, j + list(hips))[tr.frames] @ Y_UP_TO_Z_UP.T * CMU_SCALE
    P[..., 2] -= tr.meta["floor"]
    yaw = np.radians(tr.meta["yaw_deg"])
    Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    P = P @ Rz.T
    np.testing.assert_allclose(P[:, :5], tr.points, atol=1e-9)
    # axis change is a proper rotation (no mirror): Y up becomes Z up
    assert np.isclose(np.linalg.det(Y_UP_TO_Z_UP), 1.0)
    np.testing.assert_allclose(Y_UP_TO_Z_UP @ [0, 1, 0], [0, 0, 1])
    left = P[:120, 5, :2] - P[:120, 6, :2]
    ang = np.degrees(np.arctan2(left[:, 1], left[:, 0]))
    assert abs(np.median(ang)) < 25.0              # the hips agree: +X is the actor's left


def test_cmu_drop_first_override():
    path = shared_data("mocap", "cmu", "01_01.bvh")
    assert mocap_effectors(path, drop_first=False).points.shape[0] == 2752


# ------------------------------------------------------------------------------------- SFU clips, units, rates

SFU = ("0005_2FeetJump001", "0005_JumpRope001", "0005_Jogging001", "0005_SideSkip001", "0007_Cartwheel001")


@pytest.mark.parametrize("clip", SFU)
def test_sfu_effectors_are_in_inches_and_plausible(clip):
    path = shared_data("mocap", "sfu", f"{clip}.bvh")
    tr = mocap_effectors(path)
    assert tr.meta["unit"] == "inch" and tr.meta["scale"] == 0.0254
    P = tr.points
    assert tr.fps == 120.0 and np.all(np.isfinite(P))
    # an adult: the head joint (base of the skull) well above the floor for most of the take, ankles near it
    assert 1.2 < np.percentile(P[:, 0, 2], 75) < 1.9
    assert 0.0 < np.percentile(P[:, 3:, 2], 10) < 0.2
    # the true joints come along in the same frame: hands hang within an arm's length of their shoulders
    body = tr.meta["body"]
    for side in ("Left", "Right"):
        arm = np.linalg.norm(P[:, 1 if side == "Left" else 2] - body[f"{side}Shoulder"], axis=1)
        leg = np.linalg.norm(P[:, 3 if side == "Left" else 4] - body[f"{side}Hip"], axis=1)
        assert arm.max() < 0.75 and 0.25 < np.median(arm)
        assert leg.max() < 1.0 and 0.6 < np.median(leg)
    # toes and heels: the foot points never go far below the floor
    assert tr.meta["foot_points"][..., 2].min() > -0.05


def test_cmu_units_are_detected():
    tr = mocap_effectors(shared_data("mocap", "cmu", "131_01.bvh"))
    assert tr.meta["unit"] == "CMU unit" and tr.meta["scale"] == CMU_SCALE
    # the 131 naming trap: LeftShoulder is the upper-arm joint there (no LeftArm), LeftHip the thigh joint
    assert {"LeftShoulder", "LeftHip", "LeftKnee", "LeftToe"} <= set(tr.meta["body"])


@pytest.mark.parametrize("fps", [60.0, 30.0, 24.0])
def test_subsampling_keeps_every_nth_frame(fps):
    path = shared_data("mocap", "sfu", "0005_JumpRope001.bvh")
    full = mocap_effectors(path)
    sub = mocap_effectors(path, fps=fps)
    step = int(120 / fps)
    assert sub.fps == fps and sub.meta["step"] == step
    np.testing.assert_array_equal(sub.frames, np.arange(sub.points.shape[0]))
    np.testing.assert_allclose(sub.points, full.points[::step], atol=1e-12)
    with pytest.raises(FormatError, match="subsample"):
        mocap_effectors(path, fps=50.0)
