# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender cameras that see what calibrated OpenCV cameras see (both features put calibrated cameras in the scene)."""

from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix

SENSOR_MM = 36.0
"""Sensor size (mm) along the fitted image side; the lens follows from it and the focal length in pixels."""

# OpenCV camera axes (x right, y down, z forward) -> Blender camera axes (x right, y up, looking along -z):
# a 180 degree turn about x.
CV_TO_BLENDER_CAMERA = np.diag([1.0, -1.0, -1.0, 1.0])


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
