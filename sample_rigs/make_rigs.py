# SPDX-License-Identifier: CC0-1.0
"""Build the sample rigs (armature + a simple skinned mesh each) and save them as compressed .blend files.

Run with the bpy module (use the Blender 4.2 track so that every supported Blender opens the files):

    .venv/bin/python sample_rigs/make_rigs.py                 # all four rigs into sample_rigs/
    .venv/bin/python sample_rigs/make_rigs.py --only mixamo_style --out /tmp/rigs
    .venv/bin/python sample_rigs/make_rigs.py --dump-json tests/data/rigs   # bone lists for bpy-free tests

This is a tool, not part of the extension: it puts the repository root on sys.path to use core.body.
The builders (basic_model, mixamo_style, rigify_metarig, rigify_generated) are also imported by
tests/blender/ to build variants (T-pose, no object transform) in memory.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import bpy  # noqa: E402
import numpy as np  # noqa: E402

from core.body import Body, default_body  # noqa: E402

RIGS = ("basic_model", "rigify_metarig", "rigify_generated", "mixamo_style")
BASIC_HEIGHT = 1.75
MIXAMO_HEIGHT = 1.80

# Fractions of standing height H (Winter / Drillis & Contini, as core.body): chin, hand and foot length.
CHIN = 0.870
HAND = 0.108
FOOT_FORWARD = 0.10   # ankle -> toe tip, forward


# -- generic helpers -----------------------------------------------------------------------------

def reset_scene() -> None:
    """An empty scene (add-ons stay enabled)."""
    bpy.ops.wm.read_homefile(use_empty=True)


def _activate(ob) -> None:
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    bpy.context.view_layer.objects.active = ob
    ob.select_set(True)


def new_armature(name: str, bones: list, matrix_world=None):
    """An armature object from ``[(bone, head, tail, parent or None, connected), ...]`` (armature space)."""
    arm = bpy.data.armatures.new(name)
    ob = bpy.data.objects.new(name, arm)
    bpy.context.scene.collection.objects.link(ob)
    _activate(ob)
    bpy.ops.object.mode_set(mode="EDIT")
    for bname, head, tail, parent, connect in bones:
        eb = arm.edit_bones.new(bname)
        eb.head = head
        eb.tail = tail
        eb.roll = 0.0
        if parent:
            eb.parent = arm.edit_bones[parent]
            eb.use_connect = connect
    bpy.ops.object.mode_set(mode="OBJECT")
    if matrix_world is not None:
        ob.matrix_world = matrix_world
    arm.display_type = "OCTAHEDRAL"
    ob.show_in_front = True
    return ob


def add_skin(arm_ob, radii: dict, name: str = "Body"):
    """A tapered box around each bone in ``radii`` ({bone: (radius at head, radius at tail)}, armature
    units), one vertex group per bone with weight 1, parented to the armature with an Armature modifier."""
    verts, faces, groups = [], [], {}
    quads = ((0, 1, 2, 3), (7, 6, 5, 4), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3), (3, 7, 4, 0))
    for bname, (r0, r1) in radii.items():
        b = arm_ob.data.bones[bname]
        m = b.matrix_local
        x = m.col[0].xyz
        z = m.col[2].xyz
        start = len(verts)
        for end, r in ((b.head_local, r0), (b.tail_local, r1)):
            for sx, sz in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
                verts.append(tuple(end + r * (sx * x + sz * z)))
        faces += [tuple(start + i for i in q) for q in quads]
        groups[bname] = list(range(start, start + 8))
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    for bname, idx in groups.items():
        ob.vertex_groups.new(name=bname).add(idx, 1.0, "REPLACE")
    ob.parent = arm_ob  # mesh coordinates are armature space: identity parent inverse
    mod = ob.modifiers.new("Armature", "ARMATURE")
    mod.object = arm_ob
    return ob


def _v(*c, s=1.0):
    return tuple(float(s * x) for x in c)


# -- the paper's basic model ---------------------------------------------------------------------

def basic_model_bones(body: Body, height: float) -> list:
    """Bones of the 8-joint / 15-DOF model in the model frame (Z up, facing -Y, +X = its left), T-pose.

    Root (the hips, carries the translation) -> Trunk -> Neck -> Head; Root -> Left/RightPelvis ->
    thigh -> shin -> foot; Trunk -> Left/RightClavicle -> upper arm -> forearm -> hand. Joints sit
    exactly where ``body`` puts them with the Head effector (the middle of the Head bone) at
    ``body.head_height`` above the floor (z = 0).
    """
    H = height
    head = body.head_height
    bones = []
    ls, lh = body.offsets["LeftShoulder"], body.offsets["LeftHip"]
    hip_z = head + lh[2]
    sh_z = head + ls[2]
    bones.append(("Root", _v(0, 0, hip_z), _v(0, 0, hip_z + 0.07 * H), None, False))
    bones.append(("Trunk", _v(0, 0, hip_z + 0.07 * H), _v(0, 0, sh_z), "Root", True))
    bones.append(("Neck", _v(0, 0, sh_z), _v(0, 0, CHIN * H), "Trunk", True))
    # The Head bone spans chin .. top of head: its midpoint is the Head effector.
    bones.append(("Head", _v(0, 0, CHIN * H), _v(0, 0, 2 * head - CHIN * H), "Neck", True))
    for side, sgn in (("Left", 1.0), ("Right", -1.0)):
        sh = body.offsets[side + "Shoulder"] + [0.0, 0.0, head]
        hp = body.offsets[side + "Hip"] + [0.0, 0.0, head]
        ua, fa = body.lengths[side + "UpperArm"], body.lengths[side + "Forearm"]
        th, sn = body.lengths[side + "Thigh"], body.lengths[side + "Shin"]
        elbow = sh + [sgn * ua, 0, 0]
        wrist = elbow + [sgn * fa, 0, 0]
        knee = hp - [0, 0, th]
        ankle = knee - [0, 0, sn]
        bones += [
            (side + "Clavicle", _v(0, 0, sh_z), _v(*sh), "Trunk", False),
            (side + "UpperArm", _v(*sh), _v(*elbow), side + "Clavicle", True),
            (side + "Forearm", _v(*elbow), _v(*wrist), side + "UpperArm", True),
            (side + "Hand", _v(*wrist), _v(*(wrist + [sgn * HAND * H, 0, 0])), side + "Forearm", True),
            (side + "Pelvis", _v(0, 0, hip_z), _v(*hp), "Root", False),
            (side + "Thigh", _v(*hp), _v(*knee), side + "Pelvis", True),
            (side + "Shin", _v(*knee), _v(*ankle), side + "Thigh", True),
            (side + "Foot", _v(*ankle), _v(ankle[0], -FOOT_FORWARD * H, 0.0), side + "Shin", True),
        ]
    return bones


def basic_model(height: float = BASIC_HEIGHT):
    """The paper's basic model as a skinned armature object named "basic_model"."""
    body = default_body(height)
    ob = new_armature("basic_model", basic_model_bones(body, height))
    radii = {"Root": (0.10, 0.10), "Trunk": (0.12, 0.14), "Neck": (0.04, 0.04), "Head": (0.08, 0.09)}
    for s in ("Left", "Right"):
        radii.update({s + "Clavicle": (0.04, 0.045), s + "UpperArm": (0.045, 0.038),
                      s + "Forearm": (0.038, 0.03), s + "Hand": (0.03, 0.02), s + "Pelvis": (0.07, 0.07),
                      s + "Thigh": (0.07, 0.05), s + "Shin": (0.05, 0.035), s + "Foot": (0.035, 0.02)})
    add_skin(ob, {k: (a * height / 1.75, b * height / 1.75) for k, (a, b) in radii.items()})
    return ob


# -- a Mixamo-style rig ----------------------------------------------------------------------------

FINGERS = ("Thumb", "Index", "Middle", "Ring", "Pinky")


def mixamo_bones(body: Body, height: float, arm_down_deg: float = 45.0) -> list:
    """Mixamo's skeleton (names without the namespace) in the model frame, metres, arms
    ``arm_down_deg`` below horizontal. Head spans chin .. 95 % of the height and HeadTop_End marks the
    top of the head (as after an FBX import, the Head bone's tail is not the head top)."""
    H = height
    head = body.head_height
    top = 2 * head - CHIN * H
    hip_z = head + body.offsets["LeftHip"][2]
    sh_z = head + body.offsets["LeftShoulder"][2]
    spine = [hip_z, hip_z + 0.05 * H, hip_z + 0.12 * H, hip_z + 0.19 * H, sh_z - 0.02 * H]
    b = [("Hips", _v(0, 0, spine[0]), _v(0, 0, spine[1]), None, False)]
    for i, nm in enumerate(("Spine", "Spine1", "Spine2")):
        b.append((nm, _v(0, 0, spine[i + 1]), _v(0, 0, spine[i + 2]), ("Hips", "Spine", "Spine1")[i], True))
    b += [("Neck", _v(0, 0, spine[4]), _v(0, 0, CHIN * H), "Spine2", True),
          ("Head", _v(0, 0, CHIN * H), _v(0, 0, 0.95 * H), "Neck", True),
          ("HeadTop_End", _v(0, 0, top), _v(0, 0, top + 0.05 * H), "Head", False)]
    a = math.radians(arm_down_deg)
    for side, sgn in (("Left", 1.0), ("Right", -1.0)):
        b.append((side + "Eye", _v(sgn * 0.03 * H, -0.05 * H, 0.94 * H), _v(sgn * 0.03 * H, -0.07 * H, 0.94 * H),
                  "Head", False))
        sh = body.offsets[side + "Shoulder"] + [0.0, 0.0, head]
        d = np.array([sgn * math.cos(a), 0.0, -math.sin(a)])
        elbow = sh + body.lengths[side + "UpperArm"] * d
        wrist = elbow + body.lengths[side + "Forearm"] * d
        palm = wrist + 0.05 * H * d
        b += [(side + "Shoulder", _v(sgn * 0.02 * H, 0, spine[4] - 0.01 * H), _v(*sh), "Spine2", False),
              (side + "Arm", _v(*sh), _v(*elbow), side + "Shoulder", True),
              (side + "ForeArm", _v(*elbow), _v(*wrist), side + "Arm", True),
              (side + "Hand", _v(*wrist), _v(*palm), side + "ForeArm", True)]
        for k, f in enumerate(FINGERS):
            y = (-0.03 + 0.015 * k) * H          # thumb in front (-Y), pinky behind
            start = (wrist + 0.02 * H * d) if f == "Thumb" else palm
            p = start + [0.0, y, 0.0]
            parent = side + "Hand"
            for j in range(1, 5):
                q = p + 0.02 * H * d
                nm = f"{side}Hand{f}{j}"
                b.append((nm, _v(*p), _v(*q), parent, j > 1))
                parent, p = nm, q
        hp = body.offsets[side + "Hip"] + [0.0, 0.0, head]
        knee = hp - [0, 0, body.lengths[side + "Thigh"]]
        ankle = knee - [0, 0, body.lengths[side + "Shin"]]
        ball = [ankle[0], -0.07 * H, 0.012 * H]
        toe = [ankle[0], -FOOT_FORWARD * H, 0.0]
        b += [(side + "UpLeg", _v(*hp), _v(*knee), "Hips", False),
              (side + "Leg", _v(*knee), _v(*ankle), side + "UpLeg", True),
              (side + "Foot", _v(*ankle), _v(*ball), side + "Leg", True),
              (side + "ToeBase", _v(*ball), _v(*toe), side + "Foot", True),
              (side + "Toe_End", _v(*toe), _v(toe[0], toe[1] - 0.02 * H, 0.0), side + "ToeBase", True)]
    return b


def mixamo_style(height: float = MIXAMO_HEIGHT, arm_down_deg: float = 45.0, fbx_transform: bool = True,
                 prefix: str = "mixamorig:"):
    """A Mixamo-style rig as Blender's FBX importer leaves it: armature object "Armature" rotated 90 deg
    about X and scaled 0.01, bones in centimetres with Y up and the character facing +Z (armature
    space), which the object transform turns into metres, Z up, facing -Y. ``fbx_transform=False``
    builds the same rig with bones in metres and no object transform."""
    from mathutils import Matrix

    body = default_body(height)
    bones = mixamo_bones(body, height, arm_down_deg)
    if fbx_transform:
        def conv(p):  # model frame (x, y, z) m -> FBX armature space (x, z, -y) cm
            return (100.0 * p[0], 100.0 * p[2], -100.0 * p[1])
        unit = 100.0
        mw = Matrix.Rotation(math.radians(90.0), 4, "X") @ Matrix.Scale(0.01, 4)
    else:
        def conv(p):
            return p
        unit = 1.0
        mw = None
    bones = [(prefix + n, conv(h), conv(t), (prefix + p) if p else None, c) for n, h, t, p, c in bones]
    ob = new_armature("Armature", bones, mw)
    radii = {"Hips": (0.1, 0.1), "Spine": (0.1, 0.11), "Spine1": (0.11, 0.12), "Spine2": (0.12, 0.13),
             "Neck": (0.04, 0.04), "Head": (0.08, 0.09)}
    for s in ("Left", "Right"):
        radii.update({s + "Shoulder": (0.04, 0.045), s + "Arm": (0.045, 0.038), s + "ForeArm": (0.038, 0.03),
                      s + "Hand": (0.03, 0.03), s + "UpLeg": (0.07, 0.05), s + "Leg": (0.05, 0.035),
                      s + "Foot": (0.035, 0.03), s + "ToeBase": (0.03, 0.02)})
    add_skin(ob, {prefix + k: (a * unit, b_ * unit) for k, (a, b_) in radii.items()})
    return ob


# -- Rigify --------------------------------------------------------------------------------------

RIGIFY_SKIN = {"spine": (0.10, 0.10), "spine.001": (0.10, 0.11), "spine.002": (0.11, 0.12),
               "spine.003": (0.12, 0.12), "spine.004": (0.04, 0.04), "spine.005": (0.04, 0.04),
               "spine.006": (0.08, 0.09)}
for _s in ("L", "R"):
    RIGIFY_SKIN.update({f"shoulder.{_s}": (0.04, 0.045), f"upper_arm.{_s}": (0.045, 0.038),
                        f"forearm.{_s}": (0.038, 0.03), f"hand.{_s}": (0.03, 0.02),
                        f"thigh.{_s}": (0.07, 0.05), f"shin.{_s}": (0.05, 0.035),
                        f"foot.{_s}": (0.035, 0.03), f"toe.{_s}": (0.03, 0.02)})


def enable_rigify() -> None:
    import addon_utils

    addon_utils.enable("rigify", default_set=True, handle_error=None)
    if not hasattr(bpy.ops.pose, "rigify_generate") or not addon_utils.check("rigify")[1]:
        raise RuntimeError("the bundled add-on 'rigify' could not be enabled")


def rigify_metarig():
    """Rigify's human metarig (as Rigify adds it, arms slightly down), object "metarig", skinned."""
    enable_rigify()
    bpy.ops.object.armature_human_metarig_add()
    ob = bpy.context.view_layer.objects.active
    ob.name = "metarig"
    add_skin(ob, RIGIFY_SKIN)
    return ob


def rigify_generated():
    """The rig Rigify generates from its human metarig, object "rig", skinned to its DEF- bones, limbs in FK.

    The metarig is removed afterwards (rigify_metarig.blend has it). Slow (5-15 s); the caller should
    leave the interpreter with os._exit (Blender 4.2 crashes at exit after rigify_generate).
    """
    enable_rigify()
    bpy.ops.object.armature_human_metarig_add()
    meta = bpy.context.view_layer.objects.active
    _activate(meta)
    bpy.ops.pose.rigify_generate()
    rig = bpy.data.objects["rig"]
    bpy.data.objects.remove(meta)
    # Rigify limbs start in IK (IK_FK = 0); the retarget keys the FK controls, so switch the limbs to FK.
    for pb in rig.pose.bones:
        if pb.name.split(".")[0] in ("upper_arm_parent", "thigh_parent") and "IK_FK" in pb.keys():
            pb["IK_FK"] = 1.0
    skin = {}
    for k, r in RIGIFY_SKIN.items():
        for name in ("DEF-" + k, "DEF-" + k + ".001"):
            if name in rig.data.bones:
                skin[name] = r
    add_skin(rig, skin)
    return rig


# -- saving, JSON dumps, main ----------------------------------------------------------------------

BUILDERS = {"basic_model": basic_model, "rigify_metarig": rigify_metarig,
            "rigify_generated": rigify_generated, "mixamo_style": mixamo_style}


def save(path: Path) -> int:
    """Save the current file compressed, without orphan data; returns the size in bytes."""
    bpy.data.orphans_purge(do_local_ids=True, do_linked_ids=True, do_recursive=True)
    bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=True, relative_remap=False)
    for extra in (Path(str(path) + "1"),):
        if extra.exists():
            extra.unlink()
    return path.stat().st_size


def bone_dump(ob, source: str) -> dict:
    """{"source", "bones": {bone: parent}, "heads": {bone: [x, y, z]} (armature space, rest)}."""
    return {"source": source,
            "bones": {b.name: (b.parent.name if b.parent else None) for b in ob.data.bones},
            "heads": {b.name: [round(float(c), 4) for c in b.head_local] for b in ob.data.bones}}


def write_dump(d: dict, path: Path) -> None:
    """One bone per line: small diffs when a rig changes."""
    lines = ["{", f'  "source": {json.dumps(d["source"])},', '  "bones": {']
    items = list(d["bones"].items())
    lines += [f"    {json.dumps(k)}: {json.dumps(v)}" + ("," if i < len(items) - 1 else "")
              for i, (k, v) in enumerate(items)]
    lines += ["  },", '  "heads": {']
    items = list(d["heads"].items())
    lines += [f"    {json.dumps(k)}: {json.dumps(v)}" + ("," if i < len(items) - 1 else "")
              for i, (k, v) in enumerate(items)]
    lines += ["  }", "}"]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def main(argv: list | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=RIGS, action="append", help="build only this rig (repeatable)")
    ap.add_argument("--out", type=Path, default=HERE, help="folder for the .blend files (default: sample_rigs/)")
    ap.add_argument("--dump-json", type=Path, help="also write each rig's bone list as JSON into this folder")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    ver = bpy.app.version_string
    for name in args.only or RIGS:
        reset_scene()
        ob = BUILDERS[name]()
        size = save(args.out / f"{name}.blend")
        print(f"{name}.blend: {len(ob.data.bones)} bones, {size / 1024:.0f} KiB (Blender {ver})")
        if args.dump_json:
            args.dump_json.mkdir(parents=True, exist_ok=True)
            write_dump(bone_dump(ob, f"sample_rigs/make_rigs.py {name}, Blender {ver}"),
                       args.dump_json / f"{name}.json")
    return 0


if __name__ == "__main__":
    rc = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)  # bpy can hang or crash at exit after rigify_generate (docs/blender_notes.md)
