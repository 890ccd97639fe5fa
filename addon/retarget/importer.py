# SPDX-License-Identifier: GPL-3.0-or-later
"""Build a capture in the scene: Blender cameras from the calibration, animated effector empties, diagnostics."""

from __future__ import annotations

from dataclasses import dataclass, field

import bpy
import numpy as np
from mathutils import Matrix

from ...core.names import EFFECTORS, LIMBS
from ..common import fcurves

SENSOR_MM = 36.0
"""Sensor size (mm) along the fitted image side; the lens follows from it and the focal length in pixels."""

# OpenCV camera axes (x right, y down, z forward) -> Blender camera axes (x right, y up, looking along -z):
# a 180 degree turn about x.
CV_TO_BLENDER_CAMERA = np.diag([1.0, -1.0, -1.0, 1.0])

MARKER_PREFIX = "ER "
MAX_MARKERS = 200


@dataclass
class ImportResult:
    """Names of what the import created (names, never bpy references)."""

    collection: str
    cameras: list = field(default_factory=list)
    targets: list = field(default_factory=list)
    raw: list = field(default_factory=list)
    diagnostics: str = ""
    markers: int = 0
    frames: tuple = (0, 0)


def camera_matrix_world(cam) -> np.ndarray:
    """4x4 world matrix of the Blender camera that sees what the OpenCV camera ``cam`` sees."""
    return cam.cam2world @ CV_TO_BLENDER_CAMERA


def camera_intrinsics(cam, sensor_mm: float = SENSOR_MM) -> dict:
    """Blender camera settings from K and the image size (no distortion: Blender cameras have none).

    The sensor is fitted to the longer image side; ``lens = f_px * sensor / side_px``. Blender's shift is in
    units of the fitted side: ``shift_x = (w/2 - cx) / side``, ``shift_y = (cy - h/2) / side`` (image y is down).
    Non-square pixels (fx != fy) become the scene's pixel aspect.
    """
    w, h = cam.size
    fx, fy = float(cam.K[0, 0]), float(cam.K[1, 1])
    cx, cy = float(cam.K[0, 2]), float(cam.K[1, 2])
    horizontal = w * fx >= h * fy  # the longer side once pixels are square
    if horizontal:
        side, lens, fit = float(w), fx * sensor_mm / w, "HORIZONTAL"
        shift_x, shift_y = (w / 2 - cx) / w, (cy - h / 2) / w * (fx / fy)
    else:
        side, lens, fit = float(h), fy * sensor_mm / h, "VERTICAL"
        shift_x, shift_y = (w / 2 - cx) / h * (fy / fx), (cy - h / 2) / h
    ratio = fx / fy  # pixel height / pixel width
    aspect = (1.0, ratio) if ratio >= 1.0 else (1.0 / ratio, 1.0)
    del side
    return {"sensor_fit": fit, "sensor_width": sensor_mm, "sensor_height": sensor_mm, "lens": lens,
            "shift_x": shift_x, "shift_y": shift_y, "pixel_aspect": aspect, "size": (int(w), int(h))}


def add_camera(collection, cam, name: str):
    """A Blender camera object in ``collection`` matching the calibrated camera ``cam``."""
    data = bpy.data.cameras.new(name)
    p = camera_intrinsics(cam)
    data.sensor_fit = p["sensor_fit"]
    data.sensor_width = p["sensor_width"]
    data.sensor_height = p["sensor_height"]
    data.lens = p["lens"]
    data.shift_x = p["shift_x"]
    data.shift_y = p["shift_y"]
    data.clip_start = 0.01
    data.clip_end = 1000.0
    obj = bpy.data.objects.new(name, data)
    obj.matrix_world = Matrix(camera_matrix_world(cam).tolist())
    obj["er_image_size"] = list(p["size"])
    obj["er_pixel_aspect"] = list(p["pixel_aspect"])
    collection.objects.link(obj)
    return obj


def set_scene_camera(scene, cam_obj) -> None:
    """Make ``cam_obj`` the scene camera and set the render size and pixel aspect it was calibrated for."""
    scene.camera = cam_obj
    w, h = cam_obj["er_image_size"]
    ax, ay = cam_obj["er_pixel_aspect"]
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = int(w), int(h), 100
    r.pixel_aspect_x, r.pixel_aspect_y = float(ax), float(ay)


def _empty(collection, name: str, display: str, size: float):
    obj = bpy.data.objects.new(name, None)
    obj.empty_display_type = display
    obj.empty_display_size = size
    collection.objects.link(obj)
    return obj


def _animate_point(obj, frames: np.ndarray, points: np.ndarray, interpolation: str) -> int:
    """Key ``location`` of ``obj`` at ``frames`` (points shape (F, 3)); frames where a point is NaN get no key."""
    ok = np.all(np.isfinite(points), axis=1)
    if ok.any():
        obj.location = points[np.argmax(ok)].tolist()
    writer = fcurves.new_action(obj, f"{obj.name}Action")
    return fcurves.key_vector(writer, "location", frames[ok], points[ok], interpolation, group="Location")


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the True runs of a 1-D mask."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _diagnostics(scene, collection, name: str, motion, markers: bool) -> tuple[str, int]:
    """An empty whose custom properties ``dropped``/``clamped`` are per-frame counts (constant curves), and a
    timeline marker at the start of every run of frames with a dropped effector or a clamped limb
    (workflow.dropped_mask / clamped_mask: never-seen samples and resolved ambiguities do not count)."""
    frames = np.asarray(motion.frames)
    F = frames.size
    from .take import clamped_mask, dropped_mask

    removed = dropped_mask(motion.diagnostics.get("removed"), F)
    clamped = clamped_mask(motion.diagnostics.get("clamped"), F)
    obj = _empty(collection, f"{name}.Diagnostics", "CUBE", 0.02)
    obj.hide_render = True
    obj["dropped"] = 0
    obj["clamped"] = 0
    ui = obj.id_properties_ui("dropped")
    ui.update(description="Effectors removed at this frame (large error or out of reach)", min=0, max=5)
    ui = obj.id_properties_ui("clamped")
    ui.update(description="Limbs whose joint limits clamped the IK at this frame", min=0, max=4)
    writer = fcurves.new_action(obj, f"{obj.name}Action")
    for prop, counts in (("dropped", removed.sum(1)), ("clamped", clamped.sum(1))):
        fcurves.write_keys(writer.fcurve(f'["{prop}"]', 0, "Diagnostics"), frames, counts.astype(np.float64),
                           "CONSTANT")
    n = 0
    if markers:
        for kind, mask, names in (("drop", removed, EFFECTORS), ("clamp", clamped, LIMBS)):
            for a, b in _runs(mask.any(axis=1)):
                if n >= MAX_MARKERS:
                    break
                who = sorted({names[j] for j in np.flatnonzero(mask[a:b].any(axis=0)) if j < len(names)})
                scene.timeline_markers.new(f"{MARKER_PREFIX}{kind}: {', '.join(who)}", frame=int(frames[a]))
                n += 1
    return obj.name, n


def build_capture(scene, motion, cameras=None, *, name: str = "Capture", raw: bool = True,
                  diagnostics: bool = True, markers: bool = True, set_frame_range: bool = True,
                  report=print) -> ImportResult:
    """Put a solved capture in ``scene``, inside a new collection ``name`` of its own.

    Parameters
    ----------
    scene : bpy.types.Scene
    motion : core.motion.Motion
        ``targets`` (F, 5, 3) become five animated sphere empties; ``info["raw"]`` (F, 5, 3, NaN = missing)
        the raw triangulated points when ``raw``; ``diagnostics["removed"]`` (F, 5) and ``["clamped"]`` (F, 4)
        a diagnostics empty and timeline markers.
    cameras : list of core.cameras.Camera, optional
        Calibrated cameras in the motion's world (default ``motion.info["cameras"]``); none for 3-D tracks.
    """
    cams = cameras if cameras is not None else (motion.info.get("cameras") or [])
    frames = np.asarray(motion.frames)
    col = bpy.data.collections.new(name)
    scene.collection.children.link(col)
    res = ImportResult(collection=col.name)
    for cam in cams:
        res.cameras.append(add_camera(col, cam, f"{name}.{cam.name}").name)
    if res.cameras:
        set_scene_camera(scene, bpy.data.objects[res.cameras[0]])
    targets = np.asarray(motion.targets, dtype=np.float64)
    for j, eff in enumerate(EFFECTORS):
        obj = _empty(col, f"{name}.{eff}", "SPHERE", 0.04)
        _animate_point(obj, frames, targets[:, j], "LINEAR")
        res.targets.append(obj.name)
    raw_pts = motion.info.get("raw")
    if raw and raw_pts is not None:
        raw_pts = np.asarray(raw_pts, dtype=np.float64)
        for j, eff in enumerate(EFFECTORS):
            obj = _empty(col, f"{name}.{eff}.raw", "PLAIN_AXES", 0.03)
            obj.hide_render = True
            _animate_point(obj, frames, raw_pts[:, j], "CONSTANT")
            res.raw.append(obj.name)
    if diagnostics:
        res.diagnostics, res.markers = _diagnostics(scene, col, name, motion, markers)
    if set_frame_range and frames.size:
        scene.frame_start, scene.frame_end = int(frames[0]), int(frames[-1])
        fps = float(motion.fps)
        scene.render.fps = max(1, int(round(fps)))
        scene.render.fps_base = scene.render.fps / fps
    res.frames = (int(frames[0]), int(frames[-1])) if frames.size else (0, 0)
    report(f"imported {len(res.cameras)} camera(s), {frames.size} frames into collection '{col.name}'"
           + (f", {res.markers} marker(s)" if res.markers else ""))
    return res
