# SPDX-License-Identifier: GPL-3.0-or-later
"""Capture Setup's sidebar (Retarget tab): the camera rows, the calibration board, the marker tracking."""

from __future__ import annotations

import bpy
from bpy.types import Panel, UIList

from ...core.names import EFFECTORS
from .props import capture_settings


class ER_UL_capture_cameras(UIList):
    """Camera rows: name, and whether its board source and take video are set."""

    bl_idname = "ER_UL_capture_cameras"

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        row = layout.row(align=True)
        row.prop(item, "camera", text="", emboss=False, icon="CAMERA_DATA")
        sub = row.row(align=True)
        sub.alert = not item.board_source
        sub.label(text="", icon="CHECKMARK" if item.board_source else "ERROR")
        sub = row.row(align=True)
        sub.label(text="", icon="FILE_MOVIE" if (item.video or item.board_source) else "BLANK1")


class _CaptureSetupPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Retarget"


class VIEW3D_PT_er_capture_setup(_CaptureSetupPanel, Panel):
    """The cameras of a capture made from video: calibrate them, track the markers."""

    bl_label = "Capture Setup"
    bl_parent_id = "VIEW3D_PT_er_retarget"
    bl_order = -1  # the first step: before the capture files it writes
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        s = capture_settings(context)
        layout = self.layout
        row = layout.row()
        row.template_list("ER_UL_capture_cameras", "", s, "cameras", s, "active_index", rows=3)
        col = row.column(align=True)
        col.operator("er.capture_camera_add", text="", icon="ADD")
        col.operator("er.capture_camera_remove", text="", icon="REMOVE")
        if 0 <= s.active_index < len(s.cameras):
            item = s.cameras[s.active_index]
            col = layout.column()
            col.use_property_split = True
            col.use_property_decorate = False
            col.prop(item, "camera")
            col.prop(item, "board_source")
            col.prop(item, "video")
        col = layout.column()
        col.use_property_split = True
        col.use_property_decorate = False
        col.prop(s, "output_dir")
        col.prop(s, "backgrounds")
        sub = col.column()
        sub.active = s.backgrounds
        sub.prop(s, "undistort")
        if s.summary:
            box = layout.box()
            for line in s.summary.splitlines():
                box.label(text=line)


class VIEW3D_PT_er_calibrate(_CaptureSetupPanel, Panel):
    """The calibration board and the Calibrate Cameras button."""

    bl_label = "Calibration"
    bl_parent_id = "VIEW3D_PT_er_capture_setup"

    def draw(self, context):
        s = capture_settings(context)
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(s, "board_kind")
        col = layout.column(align=True)
        col.prop(s, "board_cols")
        col.prop(s, "board_rows")
        col = layout.column(align=True)
        col.prop(s, "square_mm")
        if s.board_kind == "charuco":
            col.prop(s, "marker_mm")
            layout.prop(s, "board_dictionary")
            layout.prop(s, "legacy")
        header, body = layout.panel("ER_calibration_options", default_closed=True)
        header.label(text="Options")
        if body:
            for prop in ("origin", "every", "fix_k3", "shared_intrinsics", "max_image_error"):
                body.prop(s, prop)
        col = layout.column()
        col.scale_y = 1.3
        col.operator("er.calibrate_cameras", icon="CAMERA_DATA")


class VIEW3D_PT_er_track(_CaptureSetupPanel, Panel):
    """The effector markers and the Track Markers button."""

    bl_label = "Marker Tracking"
    bl_parent_id = "VIEW3D_PT_er_capture_setup"

    def draw(self, context):
        s = capture_settings(context)
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(s, "marker_dictionary", text="Dictionary")
        col = layout.column(align=True)
        for k, eff in enumerate(EFFECTORS):
            col.prop(s, "marker_ids", index=k, text=f"{eff} Id")
        layout.prop(s, "track_every")
        layout.prop(s, "sync")
        if s.sync:
            layout.prop(s, "max_lag")
        col = layout.column()
        col.scale_y = 1.3
        col.operator("er.track_markers", icon="TRACKER")


CLASSES = (ER_UL_capture_cameras, VIEW3D_PT_er_capture_setup, VIEW3D_PT_er_calibrate, VIEW3D_PT_er_track)
register, unregister = bpy.utils.register_classes_factory(CLASSES)
