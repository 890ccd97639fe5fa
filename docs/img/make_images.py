# SPDX-License-Identifier: GPL-3.0-or-later
"""Render the user guide's pictures headless from the product itself (the bpy module, no window):

    .venv/bin/python docs/img/make_images.py        # writes docs/img/*.png (each < 200 KB)

capture.png       the bundled sample imported with File > Import > Stereo Capture (the same workflow function):
                  calibrated cameras, the five filtered effector targets and their paths, rendered with Workbench
                  from a viewpoint camera. Cameras and empties do not render, so they are drawn as stand-in meshes.
retarget.png      the contact sheet of the sample retargeted onto sample_rigs/mixamo_style.blend
graph_editor.png  the retargeted action's F-curves (LeftArm rotation, LeftForeArm bend) with their Bezier keys and
                  handles, drawn from fcurve.evaluate and the keyframe points (the Graph Editor itself cannot be
                  drawn without a window)
"""

from __future__ import annotations

import importlib
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
OUT = Path(__file__).resolve().parent
TAKE = {"calibration": str(ROOT / "samples/studio_take/calibration.toml"),
        "tracks2d": str(ROOT / "samples/studio_take/tracks2d.csv")}
COLORS = {"Head": (0.95, 0.75, 0.2), "LeftHand": (0.2, 0.6, 0.95), "RightHand": (0.95, 0.35, 0.3),
          "LeftFoot": (0.3, 0.8, 0.45), "RightFoot": (0.75, 0.45, 0.9)}


def enable():
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="er_img_"))
    sys.path.insert(0, str(ROOT / "tests" / "blender"))
    import bpy
    from blender_env import _enable

    bpy.ops.wm.read_homefile(use_empty=True)
    _enable(bpy)
    return bpy


def ext(name):
    return importlib.import_module(f"bl_ext.user_default.effector_retarget.{name}")


def save_png(img_bgr, path: Path, max_bytes: int = 200_000):
    """Write with the strongest PNG compression, reducing colours (then size) until it fits ``max_bytes``."""
    import cv2

    img = img_bgr
    for levels in (None, 64, 32, 16):
        q = img if levels is None else (np.round(img.astype(np.float32) / 255 * (levels - 1)) * (255 / (levels - 1))
                                        ).astype(np.uint8)
        cv2.imwrite(str(path), q, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        if path.stat().st_size <= max_bytes:
            return path
    raise SystemExit(f"{path} stays over {max_bytes} bytes")


def material(bpy, name, rgb):
    m = bpy.data.materials.new(name)
    m.diffuse_color = (*rgb, 1.0)
    return m


def capture_png(bpy, path: Path):
    """The imported sample: cameras (pyramids), targets (spheres) and their paths (tubes), a floor grid."""
    import bmesh
    from mathutils import Vector

    files = ext("addon.retarget.capture").CaptureFiles(**TAKE)
    scene = bpy.context.scene
    res = ext("addon.retarget.importer").import_capture(scene, files, height=1.75, report=lambda m: None)
    frame = (res.frames[0] + res.frames[1]) // 2 + 40
    scene.frame_set(frame)
    col = bpy.data.collections.new("Standins")
    scene.collection.children.link(col)

    def link(name, mesh, mat):
        ob = bpy.data.objects.new(name, mesh)
        ob.data.materials.append(mat)
        col.objects.link(ob)
        return ob

    # targets at this frame, and their paths over the take
    for name in res.targets:
        eff = name.split(".")[-1]
        mat = material(bpy, eff, COLORS[eff])
        bm = bmesh.new()
        bmesh.ops.create_uvsphere(bm, u_segments=24, v_segments=12, radius=0.06)
        me = bpy.data.meshes.new(eff)
        bm.to_mesh(me)
        bm.free()
        link(eff + ".ball", me, mat).location = bpy.data.objects[name].matrix_world.translation
        pts = []
        for f in range(res.frames[0], res.frames[1] + 1, 2):
            scene.frame_set(f)
            pts.append(bpy.data.objects[name].matrix_world.translation.copy())
        cu = bpy.data.curves.new(eff + ".path", "CURVE")
        cu.dimensions = "3D"
        cu.bevel_depth = 0.01
        sp = cu.splines.new("POLY")
        sp.points.add(len(pts) - 1)
        for p, v in zip(sp.points, pts):
            p.co = (*v, 1.0)
        link(eff + ".path", cu, mat)
    scene.frame_set(frame)
    # cameras as pyramids (apex at the centre, base towards the view direction)
    grey = material(bpy, "camera", (0.25, 0.25, 0.28))
    for name in res.cameras:
        cam = bpy.data.objects[name]
        bm = bmesh.new()
        s = 0.25
        apex = bm.verts.new((0, 0, 0))
        base = [bm.verts.new((x * s * 0.8, y * s * 0.45, -s)) for x, y in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        for i in range(4):
            bm.faces.new((apex, base[i], base[(i + 1) % 4]))
        bm.faces.new(base[::-1])
        me = bpy.data.meshes.new(name + ".pyr")
        bm.to_mesh(me)
        bm.free()
        link(name + ".pyr", me, grey).matrix_world = cam.matrix_world.copy()
    # floor grid
    floor = material(bpy, "floor", (0.95, 0.95, 0.92))
    bm = bmesh.new()
    bmesh.ops.create_grid(bm, x_segments=10, y_segments=10, size=2.0)
    me = bpy.data.meshes.new("floor")
    bm.to_mesh(me)
    bm.free()
    floor_ob = link("floor", me, floor)
    # the viewpoint: behind and above the cameras, looking at the actor
    targets = np.array([bpy.data.objects[n].matrix_world.translation for n in res.targets])
    centre = Vector(targets.mean(axis=0))
    centre.z = 0.9
    cams = np.array([bpy.data.objects[n].matrix_world.translation for n in res.cameras])
    cam_mid = Vector(cams.mean(axis=0))
    back = cam_mid - centre
    back.z = 0.0
    back.normalize()
    side = Vector((0, 0, 1)).cross(back)
    look = centre.lerp(cam_mid, 0.45)
    look.z = 0.7
    floor_ob.location = (look.x, look.y, 0.0)
    floor_ob.rotation_euler = (0.0, 0.0, math.atan2(back.y, back.x))
    floor_ob.scale = ((cam_mid - centre).length / 3.2 + 0.3, 1.0, 1.0)
    eye = look + side * 5.2 - back * 0.8 + Vector((0, 0, 2.4))
    view = bpy.data.objects.new("View", bpy.data.cameras.new("View"))
    scene.collection.objects.link(view)
    view.location = eye
    view.rotation_euler = (look - eye).to_track_quat("-Z", "Y").to_euler()
    view.data.lens = 24
    scene.camera = view
    r = scene.render
    r.engine = "BLENDER_WORKBENCH"
    r.resolution_x, r.resolution_y, r.resolution_percentage = 800, 450, 100
    scene.display.shading.light = "STUDIO"
    scene.display.shading.color_type = "MATERIAL"
    scene.display.shading.show_shadows = True
    scene.display.shading.show_cavity = True
    r.film_transparent = False
    world = bpy.data.worlds.new("W")
    world.color = (0.93, 0.93, 0.93)
    scene.world = world
    tmp = Path(tempfile.mkdtemp()) / "capture.png"
    r.filepath = str(tmp)
    r.image_settings.file_format = "PNG"
    bpy.ops.render.render(write_still=True)
    import cv2

    img = cv2.imread(str(tmp))
    label = f"frame {frame}: {len(res.cameras)} calibrated cameras, 5 filtered effector targets and their paths"
    cv2.putText(img, label, (12, 440), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (60, 60, 60), 1, cv2.LINE_AA)
    return save_png(img, path)


def retarget_png(bpy, path: Path):
    """Retarget the sample onto the Mixamo-style rig and render its contact sheet."""
    bpy.ops.wm.open_mainfile(filepath=str(ROOT / "sample_rigs" / "mixamo_style.blend"))
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    files = ext("addon.retarget.capture").CaptureFiles(**TAKE)
    res = ext("addon.retarget.take").retarget_take(arm, files, action_name="studio_take", report=lambda m: None)
    import cv2

    tmp = Path(tempfile.mkdtemp()) / "sheet.png"
    ext("addon.retarget.report").render_contact_sheet(bpy.context.scene, arm, str(tmp), count=6, columns=3,
                                                      tile=(240, 270), report=lambda m: None)
    save_png(cv2.imread(str(tmp)), path)
    return arm, res


ROLES = ("LeftUpperArm", "LeftForearm", "RightThigh", "RightShin")
"""Bone-map roles whose rotation channels may be drawn (the four that move most are)."""
PALETTE = [(70, 70, 230), (80, 200, 80), (230, 140, 60), (60, 200, 230)]


def graph_png(bpy, arm, mapping: dict, path: Path, size=(900, 420)):
    """The action's F-curves drawn like the Graph Editor: grid, frame ruler, curves, keys and handles."""
    import cv2

    act = arm.animation_data.action
    fcurves = _fcurves(act, arm)
    cand = []
    for role in ROLES:
        bone = mapping[role]
        for fc in fcurves:
            prop = fc.data_path.rsplit(".", 1)[-1]
            if fc.data_path.startswith(f'pose.bones["{bone}"].rotation') and not (
                    prop == "rotation_quaternion" and fc.array_index == 0):
                keys = np.array([k.co[1] for k in fc.keyframe_points])
                axis = "WXYZ"[fc.array_index] if prop == "rotation_quaternion" else "XYZ"[fc.array_index]
                label = f"{bone.split(':')[-1]} {'quat' if prop == 'rotation_quaternion' else 'euler'} {axis}"
                cand.append((float(np.ptp(keys)) if keys.size else 0.0, fc, label))
    cand.sort(key=lambda c: -c[0])
    chosen = [(fc, PALETTE[i], label) for i, (_, fc, label) in enumerate(cand[:4])]
    if not chosen:
        raise SystemExit("no F-curves found to draw")
    f0, f1 = (int(x) for x in act.frame_range)
    f1 = min(f1, f0 + 240)
    t = np.linspace(f0, f1, 1200)
    vals = [np.array([fc.evaluate(x) for x in t]) for fc, _, _ in chosen]
    lo, hi = min(v.min() for v in vals), max(v.max() for v in vals)
    pad = 0.08 * (hi - lo or 1.0)
    lo, hi = lo - pad, hi + pad
    W, H = size
    L, R, T, B = 60, 16, 16, 40
    img = np.full((H, W, 3), (46, 46, 46), np.uint8)   # the Graph Editor's dark background

    def px(frame, v):
        return (int(round(L + (frame - f0) / (f1 - f0) * (W - L - R))),
                int(round(T + (hi - v) / (hi - lo) * (H - T - B))))

    for fr in range(f0 - f0 % 20, f1 + 1, 20):
        if fr < f0:
            continue
        x, _ = px(fr, lo)
        cv2.line(img, (x, T), (x, H - B), (58, 58, 58), 1)
        cv2.putText(img, str(fr), (x - 10, H - B + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (170, 170, 170), 1,
                    cv2.LINE_AA)
    for v in np.linspace(lo, hi, 7):
        _, y = px(f0, v)
        cv2.line(img, (L, y), (W - R, y), (58, 58, 58), 1)
        cv2.putText(img, f"{v:.2f}", (6, y + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (170, 170, 170), 1, cv2.LINE_AA)
    for (fc, color, label), v in zip(chosen, vals):
        pts = np.array([px(a, b) for a, b in zip(t, v)], np.int32)
        cv2.polylines(img, [pts], False, color, 2, cv2.LINE_AA)
        for k in fc.keyframe_points:
            if not (f0 <= k.co[0] <= f1):
                continue
            c = px(*k.co)
            for h in (k.handle_left, k.handle_right):
                if f0 <= h[0] <= f1:
                    cv2.line(img, c, px(*h), (120, 120, 120), 1, cv2.LINE_AA)
                    cv2.circle(img, px(*h), 2, (200, 200, 200), -1, cv2.LINE_AA)
            cv2.circle(img, c, 4, (255, 255, 255), -1, cv2.LINE_AA)
            cv2.circle(img, c, 4, (20, 20, 20), 1, cv2.LINE_AA)
    y = T + 14
    cv2.rectangle(img, (L + 6, T + 2), (L + 200, T + 8 + 18 * len(chosen)), (36, 36, 36), -1)
    for _, color, label in chosen:
        cv2.rectangle(img, (L + 12, y - 9), (L + 24, y + 1), color, -1)
        cv2.putText(img, label, (L + 30, y), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (220, 220, 220), 1, cv2.LINE_AA)
        y += 18
    cv2.putText(img, f"action '{act.name}': one Bezier key per keyframe of the fit", (L, H - 6),
                cv2.FONT_HERSHEY_SIMPLEX, 0.42, (200, 200, 200), 1, cv2.LINE_AA)
    return save_png(img, path)


def _fcurves(act, arm):
    """The action's F-curves on any Blender version (legacy list, or the slot's channelbag)."""
    if hasattr(act, "fcurves"):
        try:
            return list(act.fcurves)
        except (AttributeError, RuntimeError):
            pass
    from bpy_extras import anim_utils

    slot = arm.animation_data.action_slot
    return list(anim_utils.action_get_channelbag_for_slot(act, slot).fcurves)


def main():
    bpy = enable()
    print(capture_png(bpy, OUT / "capture.png"))
    arm, res = retarget_png(bpy, OUT / "retarget.png")
    print(OUT / "retarget.png")
    print(graph_png(bpy, arm, res.mapping, OUT / "graph_editor.png"))
    for p in sorted(OUT.glob("*.png")):
        print(p.name, p.stat().st_size, "bytes")
        assert p.stat().st_size < 200_000, p
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
