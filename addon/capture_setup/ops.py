# SPDX-License-Identifier: GPL-3.0-or-later
"""Capture Setup's operators: thin adapters that gather the settings, call one function of work.py and report."""

from __future__ import annotations

from pathlib import Path

import bpy
from bpy.props import BoolProperty, CollectionProperty, StringProperty
from bpy.types import Operator, OperatorFileListElement

from ..common.guard import run_guarded
from ..common.progress import wm_progress
from .props import camera_sources, capture_settings
from .work import TRACKS_FILE, calibrate_cameras, image_suffixes, input_error, make_board, track_markers


class ER_OT_calibrate_cameras(Operator):
    """Calibrate the cameras from their board videos or images and put them in the scene with the videos behind"""

    bl_idname = "er.calibrate_cameras"
    bl_label = "Calibrate Cameras"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        return run_guarded(self, context, lambda: self._execute(context))

    def _execute(self, context):
        s = capture_settings(context)
        sources = camera_sources(s, "board_source", "board video or images")
        board = make_board(s.board_kind, s.board_cols, s.board_rows, s.square_mm, s.marker_mm, s.board_dictionary,
                           s.legacy)
        with wm_progress(context.window_manager) as progress:
            res = calibrate_cameras(context.scene, sources, board, out_dir=bpy.path.abspath(s.output_dir) or None,
                                    every=s.every, origin=s.origin, fix_k3=s.fix_k3,
                                    shared_intrinsics=s.shared_intrinsics,
                                    max_image_error_px=s.max_image_error or None, backgrounds=s.backgrounds,
                                    undistort=s.undistort, progress=progress, report=lambda m: None)
        s.collection = res.collection
        s.summary = res.summary
        context.scene.effector_retarget.calibration_path = res.calibration
        rms = ", ".join(f"{n} {v:.2f} px" for n, v in res.rms_px.items() if v is not None)
        base = ", ".join(f"{k} {b * 1000:.1f} mm" for k, b in res.baselines_m.items())
        msg = f"Calibrated {len(res.cameras)} camera(s): RMS {rms}" + (f"; baseline {base}" if base else "")
        self.report({"INFO"}, f"{msg}; written to {res.calibration}")
        return {"FINISHED"}


class ER_OT_track_markers(Operator):
    """Track the five effector markers in every camera's take video and set the capture's 2-D tracks"""

    bl_idname = "er.track_markers"
    bl_label = "Track Markers"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        return run_guarded(self, context, lambda: self._execute(context))

    def _execute(self, context):
        from ...core.capture.markers import MarkerSet

        s = capture_settings(context)
        er = context.scene.effector_retarget
        videos = camera_sources(s, "video", "take video")
        markers = MarkerSet(dictionary=s.marker_dictionary, ids=tuple(s.marker_ids))
        out = (Path(bpy.path.abspath(s.output_dir)) / TRACKS_FILE) if s.output_dir else None
        with wm_progress(context.window_manager) as progress:
            res = track_markers(context.scene, videos, markers, out_path=out,
                                calibration=bpy.path.abspath(er.calibration_path) if er.calibration_path else None,
                                every=s.track_every, sync=s.sync, max_lag=s.max_lag or None,
                                camera_collection=s.collection, backgrounds=s.backgrounds, undistort=s.undistort,
                                progress=progress, report=lambda m: None)
        s.summary = res.summary
        worst = min((min(r.values()), n) for n, r in res.detection_rate.items())
        shifts = ", ".join(f"{n} shifted {v['shift']:+d} frames" for n, v in res.sync.items() if v["shift"])
        sync = f"; {shifts or 'no shift needed'}" if res.sync else ""
        self.report({"INFO"}, f"Tracked {res.frames} frames in {len(videos)} camera(s) (lowest detection rate "
                              f"{100 * worst[0]:.0f} % in {worst[1]}){sync}; 2-D tracks: {res.tracks2d}")
        return {"FINISHED"}


class ER_OT_capture_camera_add(Operator):
    """Add camera rows: pick one video per camera (several at once), or a folder of board images"""

    bl_idname = "er.capture_camera_add"
    bl_label = "Add Cameras"
    bl_options = {"REGISTER", "UNDO", "INTERNAL"}

    files: CollectionProperty(type=OperatorFileListElement, options={"HIDDEN", "SKIP_SAVE"})
    directory: StringProperty(subtype="DIR_PATH", options={"HIDDEN", "SKIP_SAVE"})
    filter_movie: BoolProperty(default=True, options={"HIDDEN"})
    filter_image: BoolProperty(default=True, options={"HIDDEN"})
    filter_folder: BoolProperty(default=True, options={"HIDDEN"})

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        return run_guarded(self, context, lambda: self._execute(context))

    def _execute(self, context):
        s = capture_settings(context)
        names = [f.name for f in self.files if f.name]
        d = Path(bpy.path.abspath(self.directory)) if self.directory else None
        if d is None:
            raise input_error("pick videos or a folder of board images")
        taken = {r.camera for r in s.cameras}
        added = []
        if not names or all(Path(n).suffix.lower() in image_suffixes() for n in names):
            # a folder of images (or images picked in it): one camera calibrating from the folder
            entries = [(d.name, str(d), "")]
        else:
            entries = [(Path(n).stem, str(d / n), str(d / n)) for n in sorted(names)]
        for stem, board, video in entries:
            name, k = stem, 2
            while name in taken:
                name, k = f"{stem}.{k}", k + 1
            row = s.cameras.add()
            row.camera, row.board_source, row.video = name, board, video
            taken.add(name)
            added.append(name)
        s.active_index = len(s.cameras) - 1
        self.report({"INFO"}, f"Added camera(s) {', '.join(added)}")
        return {"FINISHED"}


class ER_OT_capture_camera_remove(Operator):
    """Remove the selected camera row"""

    bl_idname = "er.capture_camera_remove"
    bl_label = "Remove Camera"
    bl_options = {"REGISTER", "UNDO", "INTERNAL"}

    @classmethod
    def poll(cls, context):
        return len(capture_settings(context).cameras) > 0

    def execute(self, context):
        s = capture_settings(context)
        i = min(s.active_index, len(s.cameras) - 1)
        s.cameras.remove(i)
        s.active_index = max(0, min(i, len(s.cameras) - 1))
        return {"FINISHED"}


CLASSES = (ER_OT_calibrate_cameras, ER_OT_track_markers, ER_OT_capture_camera_add, ER_OT_capture_camera_remove)
register, unregister = bpy.utils.register_classes_factory(CLASSES)
