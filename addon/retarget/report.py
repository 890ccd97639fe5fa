# SPDX-License-Identifier: GPL-3.0-or-later
"""What a run leaves for the user to look at: the JSON report and a contact sheet PNG of the animated rig."""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import bpy
import numpy as np
from mathutils import Vector

STANDIN_NAME = "ER_contact_sheet_standin"


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    return v


def write_json(path: str | Path, data: dict) -> Path:
    """Write ``data`` as UTF-8 JSON (numpy values converted, NaN -> null)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return p


# -- contact sheet ---------------------------------------------------------------------------------

def _deformed_by(arm) -> list:
    return [o for o in bpy.data.objects if o.type == "MESH" and any(
        m.type == "ARMATURE" and m.object == arm for m in o.modifiers)]


def _standin(arm):
    """A mesh of one octahedron per (deform) bone, skinned rigidly to that bone: armatures do not render."""
    bones = [b for b in arm.data.bones if b.use_deform] or list(arm.data.bones)
    verts, faces, groups = [], [], []
    for b in bones:
        h, t = Vector(b.head_local), Vector(b.tail_local)
        axis = t - h
        length = axis.length
        if length < 1e-6:
            continue
        d = axis / length
        side = d.orthogonal().normalized()
        up = d.cross(side)
        r = max(0.008, min(0.08, 0.12 * length))
        mid = h + axis * 0.2
        base = len(verts)
        verts += [h, mid + side * r, mid + up * r, mid - side * r, mid - up * r, t]
        faces += [(base, base + 1 + i, base + 1 + (i + 1) % 4) for i in range(4)]
        faces += [(base + 5, base + 1 + (i + 1) % 4, base + 1 + i) for i in range(4)]
        groups.append((b.name, list(range(base, base + 6))))
    mesh = bpy.data.meshes.new(STANDIN_NAME)
    mesh.from_pydata([tuple(v) for v in verts], [], faces)
    obj = bpy.data.objects.new(STANDIN_NAME, mesh)
    obj.matrix_world = arm.matrix_world.copy()
    for name, idx in groups:
        obj.vertex_groups.new(name=name).add(idx, 1.0, "REPLACE")
    mod = obj.modifiers.new("Armature", "ARMATURE")
    mod.object = arm
    obj.color = (0.85, 0.45, 0.15, 1.0)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _frames(scene, arm, count: int) -> list[int]:
    ad = arm.animation_data
    if ad is not None and ad.action is not None:
        a, b = ad.action.frame_range
    else:
        a, b = scene.frame_start, scene.frame_end
    return sorted({int(round(x)) for x in np.linspace(a, b, max(1, count))})


def _world_points(scene, arm, frames) -> np.ndarray:
    pts = []
    for f in frames:
        scene.frame_set(f)
        mw = arm.matrix_world
        for pb in arm.pose.bones:
            pts.append(tuple(mw @ pb.head))
            pts.append(tuple(mw @ pb.tail))
    return np.array(pts, dtype=np.float64)


def render_contact_sheet(scene, armature_obj, path: str | Path, frames=None, *, count: int = 6, columns: int = 3,
                         tile: tuple = (320, 360), engine: str = "BLENDER_WORKBENCH", azimuth_deg: float = 30.0,
                         report=print) -> Path:
    """Render ``frames`` (default ``count`` frames spread over the armature's action) of the rig into one PNG
    grid (frame numbers stamped), seen by an orthographic camera framing the whole motion, from the front
    turned ``azimuth_deg`` towards the character's left (0 = straight from the front).

    Works headless (Workbench through EGL, or ``engine="CYCLES"`` on the CPU). Everything it adds to the file
    (camera, stand-in mesh, render settings) is removed or restored before it returns.
    """
    if armature_obj is None or armature_obj.type != "ARMATURE":
        from ...core.errors import InputError

        raise InputError("the contact sheet needs an armature object")
    frames = list(frames) if frames is not None else _frames(scene, armature_obj, count)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    r = scene.render
    saved = {k: getattr(r, k) for k in r.bl_rna.properties.keys()
             if k.startswith("use_stamp") or k in ("engine", "resolution_x", "resolution_y", "resolution_percentage",
                                                    "filepath", "film_transparent", "pixel_aspect_x",
                                                    "pixel_aspect_y", "stamp_font_size")}
    saved_img = (r.image_settings.file_format, r.image_settings.color_mode)
    saved_scene = (scene.camera, scene.frame_current)
    shading = scene.display.shading
    saved_shading = (shading.color_type, shading.light)
    cycles_samples = getattr(getattr(scene, "cycles", None), "samples", None)
    temp_ids = []
    images = []
    had_render_result = any(i.type == "RENDER_RESULT" for i in bpy.data.images)
    tmpdir = Path(tempfile.mkdtemp(prefix="er_sheet_"))
    try:
        if not _deformed_by(armature_obj):
            st = _standin(armature_obj)
            temp_ids.append(("objects", st.name))
            temp_ids.append(("meshes", st.data.name))
        pts = _world_points(scene, armature_obj, frames)
        az = math.radians(azimuth_deg)
        right = np.array([math.cos(az), math.sin(az), 0.0])    # camera x in world
        view = np.array([-math.sin(az), math.cos(az), 0.0])    # looking direction (az = 0: along +Y)
        u, dpt, z = pts @ right, pts @ view, pts[:, 2]
        w, h = int(tile[0]), int(tile[1])
        width, height = u.max() - u.min(), z.max() - z.min()
        scale = max(width, height * w / h) * 1.15 + 0.05  # Blender's ortho_scale spans the longer side
        if h > w:
            scale = max(width * h / w, height) * 1.15 + 0.05
        cam_data = bpy.data.cameras.new("ER_contact_sheet_camera")
        cam_data.type = "ORTHO"
        cam_data.ortho_scale = float(scale)
        cam_data.clip_end = 10000.0
        cam = bpy.data.objects.new("ER_contact_sheet_camera", cam_data)
        temp_ids += [("objects", cam.name), ("cameras", cam_data.name)]
        scene.collection.objects.link(cam)
        cam.rotation_euler = (math.pi / 2, 0.0, az)  # az = 0 looks along +Y at the character's front (it faces -Y)
        centre = right * (u.max() + u.min()) / 2 + np.array([0, 0, (z.max() + z.min()) / 2])
        centre = centre + view * (dpt.min() - 5.0 - scale)
        cam.location = tuple(float(c) for c in centre)
        scene.camera = cam
        r.engine = engine
        if engine == "CYCLES" and cycles_samples is not None:
            scene.cycles.samples = 8
            scene.cycles.device = "CPU"
        shading.color_type = "OBJECT"
        shading.light = "STUDIO"
        r.resolution_x, r.resolution_y, r.resolution_percentage = w, h, 100
        r.pixel_aspect_x = r.pixel_aspect_y = 1.0
        r.film_transparent = False
        for k in saved:
            if k.startswith("use_stamp_"):
                setattr(r, k, k == "use_stamp_frame")
        r.use_stamp = True
        r.stamp_font_size = max(12, h // 14)
        r.image_settings.file_format = "PNG"
        r.image_settings.color_mode = "RGBA"
        tiles = []
        for i, f in enumerate(frames):
            scene.frame_set(f)
            r.filepath = str(tmpdir / f"frame_{i:03d}.png")
            bpy.ops.render.render(write_still=True)
            img = bpy.data.images.load(r.filepath)
            images.append(img)
            px = np.empty(img.size[0] * img.size[1] * 4, dtype=np.float32)
            img.pixels.foreach_get(px)
            tiles.append(px.reshape(img.size[1], img.size[0], 4))
        th, tw = tiles[0].shape[:2]
        cols = max(1, min(columns, len(tiles)))
        rows = math.ceil(len(tiles) / cols)
        sheet = np.ones((rows * th, cols * tw, 4), dtype=np.float32)
        for i, t in enumerate(tiles):
            rr, cc = divmod(i, cols)
            y0 = (rows - 1 - rr) * th  # Blender's pixel rows go bottom-up
            sheet[y0:y0 + th, cc * tw:(cc + 1) * tw] = t[:th, :tw]
        img = bpy.data.images.new("ER_contact_sheet", cols * tw, rows * th, alpha=True)
        images.append(img)
        img.pixels.foreach_set(sheet.ravel())
        img.filepath_raw = str(out)
        img.file_format = "PNG"
        img.save()
        report(f"contact sheet: {len(tiles)} frames ({', '.join(map(str, frames))}) -> {out}")
        return out
    finally:
        for img in images:
            bpy.data.images.remove(img)
        if not had_render_result:
            for img in [i for i in bpy.data.images if i.type == "RENDER_RESULT"]:
                bpy.data.images.remove(img)
        for coll, name in temp_ids:
            block = getattr(bpy.data, coll).get(name)
            if block is not None:
                getattr(bpy.data, coll).remove(block)
        for k, v in saved.items():
            try:
                setattr(r, k, v)
            except (AttributeError, TypeError):
                pass
        r.image_settings.file_format, r.image_settings.color_mode = saved_img
        shading.color_type, shading.light = saved_shading
        if cycles_samples is not None:
            scene.cycles.samples = cycles_samples
        cam_before, frame_before = saved_scene
        scene.camera = cam_before
        scene.frame_set(frame_before)
        for p in tmpdir.glob("*.png"):
            p.unlink()
        tmpdir.rmdir()
