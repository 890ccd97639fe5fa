# SPDX-License-Identifier: GPL-3.0-or-later
"""Import a capture into the scene: Blender cameras from the calibration, animated effector empties, diagnostics."""

from __future__ import annotations

from dataclasses import dataclass, field

import bpy
import numpy as np

from ...core.names import EFFECTORS, LIMBS
from ..common import anim
from ..common.cameras import add_camera, set_scene_camera
from ..common.progress import sub_range
from ..common.transaction import all_or_nothing
from .capture import CaptureFiles, read_capture
from .diagnostics import clamped_mask, dropped_mask
from .options import checked_options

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
    writer = anim.ActionWriter(obj, f"{obj.name}Action")
    return anim.key_vector(writer, "location", frames[ok], points[ok], interpolation, group="Location")


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the True runs of a 1-D mask."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _diagnostics(scene, collection, name: str, motion, markers: bool) -> tuple[str, int]:
    """An empty whose custom properties ``dropped``/``clamped`` are per-frame counts (constant curves), and a
    timeline marker at the start of every run of frames with a dropped effector or a clamped limb
    (diagnostics.dropped_mask / clamped_mask: never-seen samples and resolved ambiguities do not count)."""
    frames = np.asarray(motion.frames)
    F = frames.size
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
    writer = anim.ActionWriter(obj, f"{obj.name}Action")
    for prop, counts in (("dropped", removed.sum(1)), ("clamped", clamped.sum(1))):
        anim.write_keys(writer.fcurve(f'["{prop}"]', 0, "Diagnostics"), frames, counts.astype(np.float64),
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


def import_body(armature_obj=None, height: float = 1.75, report=print):
    """The body the imported targets are filtered for: the armature's measured body when it has a usable
    mapping, else the default body of ``height`` metres."""
    from ...core.body import default_body
    from .mapping import resolve_mapping
    from .measure import measure_rig

    if armature_obj is not None:
        used, _, _ = resolve_mapping(armature_obj, report=report)
        return measure_rig(armature_obj, used).body
    return default_body(height)


def import_capture(scene, capture: CaptureFiles, options=None, *, armature_obj=None, height: float = 1.75,
                   name: str | None = None, raw: bool = True, markers: bool = True, progress=None,
                   report=print) -> ImportResult:
    """Read, solve and build a capture in ``scene`` (build_capture); nothing changes when it raises.

    ``options`` is a core.solver.pipeline.SolveOptions (None = the defaults; its ``fps`` is the rate when the files
    carry none); ``name`` defaults to the tracks file's stem.
    """
    from ...core.solver.pipeline import solve

    prog = progress or (lambda f: None)
    opts = checked_options(options)
    body = import_body(armature_obj, height, report=report)
    cap = read_capture(capture)
    prog(0.1)
    motion = solve(cap, body, opts, progress=sub_range(prog, 0.1, 0.9))
    with all_or_nothing(scene):
        res = build_capture(scene, motion, name=name or capture.stem(), raw=raw, markers=markers, report=report)
    prog(1.0)
    return res
