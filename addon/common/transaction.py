# SPDX-License-Identifier: GPL-3.0-or-later
"""A failed operation leaves the file as it was: datablocks created since a snapshot are removed, state restored."""

from __future__ import annotations

from contextlib import contextmanager

import bpy

# bpy.data collections whose new members a failure removes (order: users before what they use).
WATCHED = ("objects", "collections", "cameras", "meshes", "armatures", "actions", "materials", "images",
           "lights", "curves", "node_groups", "texts")


def _pose_state(obj) -> dict:
    if obj is None or obj.type != "ARMATURE" or obj.pose is None:
        return {}
    return {pb.name: (tuple(pb.location), tuple(pb.rotation_quaternion), tuple(pb.rotation_euler),
                      pb.rotation_mode, tuple(pb.scale)) for pb in obj.pose.bones}


class Snapshot:
    """What exists now: datablock pointers, the scene's markers, frame range and render size, the armatures'
    assigned actions and poses."""

    def __init__(self, scene, objects=()):
        self.scene_name = scene.name
        self.ids = {c: {i.as_pointer() for i in getattr(bpy.data, c)} for c in WATCHED}
        self.markers = [(m.name, m.frame) for m in scene.timeline_markers]
        r = scene.render
        self.scene_values = {"frame_start": scene.frame_start, "frame_end": scene.frame_end,
                             "frame_current": scene.frame_current, "camera": scene.camera}
        self.render_values = {k: getattr(r, k) for k in ("fps", "fps_base", "resolution_x", "resolution_y",
                                                          "resolution_percentage", "pixel_aspect_x",
                                                          "pixel_aspect_y")}
        self.objects = {}
        for obj in objects:
            if obj is None:
                continue
            ad = obj.animation_data
            self.objects[obj.name] = {
                "has_ad": ad is not None,
                "action": ad.action if ad else None,
                "slot": getattr(ad, "action_slot", None) if ad else None,
                "pose": _pose_state(obj),
                "mode": obj.mode,
            }

    def rollback(self) -> None:
        scene = bpy.data.scenes.get(self.scene_name)
        for name, st in self.objects.items():
            obj = bpy.data.objects.get(name)
            if obj is None:
                continue
            if st["has_ad"]:
                ad = obj.animation_data or obj.animation_data_create()
                ad.action = st["action"]
                if st["slot"] is not None and hasattr(ad, "action_slot"):
                    try:
                        ad.action_slot = st["slot"]
                    except (TypeError, RuntimeError, AttributeError):
                        pass
            elif obj.animation_data is not None:
                obj.animation_data_clear()
            for bname, (loc, quat, eul, mode, scale) in st["pose"].items():
                pb = obj.pose.bones.get(bname)
                if pb is not None:
                    pb.rotation_mode = mode
                    pb.location, pb.rotation_quaternion, pb.rotation_euler, pb.scale = loc, quat, eul, scale
        for c in WATCHED:
            coll = getattr(bpy.data, c)
            new = [i for i in coll if i.as_pointer() not in self.ids[c]]
            for i in new:
                coll.remove(i)
        if scene is not None:
            scene.timeline_markers.clear()
            for n, f in self.markers:
                scene.timeline_markers.new(n, frame=f)
            for k, v in self.scene_values.items():
                if k == "camera" and v is not None and v.name not in bpy.data.objects:
                    continue
                setattr(scene, k, v)
            for k, v in self.render_values.items():
                setattr(scene.render, k, v)


@contextmanager
def all_or_nothing(scene, objects=()):
    """Run a block that changes ``scene``; on any exception undo its changes (see Snapshot) and re-raise."""
    snap = Snapshot(scene, objects)
    try:
        yield snap
    except BaseException:
        snap.rollback()
        raise
