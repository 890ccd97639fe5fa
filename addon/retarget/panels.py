# SPDX-License-Identifier: GPL-3.0-or-later
"""The 3D View sidebar tab "Retarget": capture, rig and bone mapping, options, the Retarget button, result."""

from __future__ import annotations

import bpy
from bpy.types import Panel, UIList

from ...core.names import LIMBS
from .props import SOLVE_OPTIONS, limit_prop_name, target_armature

OWN_PLACE = {"fps": "VIEW3D_PT_er_capture", "limits": "VIEW3D_PT_er_limits"}
"""Solve options drawn in a panel of their own (the frame rate with the capture, the limits as their table); the
Options panel draws every other one, in SolveOptions' order."""


class ER_UL_bone_map(UIList):
    """Role -> bone rows of the armature's bone mapping, each bone picked from the armature's bones."""

    bl_idname = "ER_UL_bone_map"

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        obj = data.id_data
        row = layout.row(align=True)
        row.alert = not item.bone or (obj.type == "ARMATURE" and item.bone not in obj.data.bones)
        row.label(text=item.role)
        if obj.type == "ARMATURE":
            row.prop_search(item, "bone", obj.data, "bones", text="")
        else:
            row.prop(item, "bone", text="")


class _RetargetPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Retarget"


class VIEW3D_PT_er_retarget(_RetargetPanel, Panel):
    """Effector Retarget: solve a capture and key it on a rig."""

    bl_label = "Effector Retarget"

    def draw(self, context):
        layout = self.layout
        arm = target_armature(context)
        col = layout.column()
        col.scale_y = 1.4
        col.operator("er.retarget", icon="ARMATURE_DATA")
        if arm is None:
            layout.label(text="Set a target armature below", icon="INFO")


class VIEW3D_PT_er_capture(_RetargetPanel, Panel):
    """The capture files."""

    bl_label = "Capture"
    bl_parent_id = "VIEW3D_PT_er_retarget"

    def draw(self, context):
        s = context.scene.effector_retarget
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(s, "calibration_path")
        layout.prop(s, "tracks2d_path")
        layout.prop(s, "tracks3d_path")
        layout.prop(s, "bodyparts")
        layout.prop(s, "fps")
        layout.operator("er.import_capture", text="Import Capture...", icon="IMPORT")


class VIEW3D_PT_er_rig(_RetargetPanel, Panel):
    """The target armature and its bone mapping."""

    bl_label = "Rig"
    bl_parent_id = "VIEW3D_PT_er_retarget"

    def draw(self, context):
        s = context.scene.effector_retarget
        layout = self.layout
        layout.prop(s, "armature")
        arm = target_armature(context)
        if arm is None:
            return
        m = arm.effector_retarget
        row = layout.row(align=True)
        row.operator("er.detect_mapping", text="Detect", icon="VIEWZOOM")
        row.operator("er.load_mapping", text="", icon="FILEBROWSER")
        row.operator("er.save_mapping", text="", icon="FILE_TICK")
        if m.preset:
            layout.label(text=f"Preset: {m.preset} ({m.confidence:.0%})")
        if len(m.mapping):
            layout.template_list("ER_UL_bone_map", "", m, "mapping", m, "active_index", rows=6)
        else:
            layout.label(text="No mapping yet: press Detect", icon="INFO")


class VIEW3D_PT_er_options(_RetargetPanel, Panel):
    """Solver options."""

    bl_label = "Options"
    bl_parent_id = "VIEW3D_PT_er_retarget"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        s = context.scene.effector_retarget
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        for name in SOLVE_OPTIONS:
            if name not in OWN_PLACE:
                layout.prop(s, name)


class VIEW3D_PT_er_limits(_RetargetPanel, Panel):
    """The joint-limit table."""

    bl_label = "Joint Limits"
    bl_parent_id = "VIEW3D_PT_er_options"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        lim = context.scene.effector_retarget.limits
        layout = self.layout
        for limb in LIMBS:
            box = layout.box()
            box.label(text=limb)
            for j in range(3):
                row = box.row(align=True)
                row.prop(lim, limit_prop_name(limb, j, "min"), text=f"theta{j + 1} min")
                row.prop(lim, limit_prop_name(limb, j, "max"), text="max")
        layout.operator("er.reset_limits", icon="LOOP_BACK")


class VIEW3D_PT_er_result(_RetargetPanel, Panel):
    """What the last retarget did."""

    bl_label = "Result"
    bl_parent_id = "VIEW3D_PT_er_retarget"

    def draw(self, context):
        s = context.scene.effector_retarget
        r = s.result
        layout = self.layout
        if not r.valid:
            layout.label(text="No retarget yet")
            return
        col = layout.column(align=True)
        col.label(text=f"{r.armature}: action '{r.action}'")
        col.label(text=f"Frames {r.frames}, keys {r.keys}")
        col.label(text=f"Dropped samples {r.dropped}, clamped frames {r.clamps}")
        col.label(text=f"Largest effector error {r.max_error * 100:.1f} cm")
        col.label(text=f"Largest key deviation {r.max_deviation * 1000:.1f} mm")
        layout.prop(s, "contact_sheet_path")
        layout.operator("er.render_contact_sheet", icon="RENDER_STILL")


CLASSES = (ER_UL_bone_map, VIEW3D_PT_er_retarget, VIEW3D_PT_er_capture, VIEW3D_PT_er_rig, VIEW3D_PT_er_options,
           VIEW3D_PT_er_limits, VIEW3D_PT_er_result)
register, unregister = bpy.utils.register_classes_factory(CLASSES)
