# SPDX-License-Identifier: GPL-3.0-or-later
"""Retarget's operators: thin adapters that gather the settings, call one function of the work, report."""

from __future__ import annotations

import time
from pathlib import Path

import bpy
from bpy.props import BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy.types import Operator, OperatorFileListElement
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ..common.guard import run_guarded
from ..common.progress import wm_progress
from .capture import capture_glob, source_items
from .props import (SOLVE_OPTIONS, capture_from_settings, option_property, options_from_settings, reset_limits,
                    store_summary, target_armature)


class ER_OT_import_capture(Operator, ImportHelper):
    """Import a stereo capture: cameras from the calibration and animated empties at the filtered effectors"""

    bl_idname = "er.import_capture"
    bl_label = "Import Stereo Capture"
    bl_options = {"REGISTER", "UNDO", "PRESET"}

    filter_glob: StringProperty(default=capture_glob(), options={"HIDDEN"})
    files: CollectionProperty(type=OperatorFileListElement, options={"HIDDEN", "SKIP_SAVE"})
    directory: StringProperty(subtype="DIR_PATH", options={"HIDDEN", "SKIP_SAVE"})
    source: EnumProperty(name="Source", description="What the chosen file is", items=source_items(), default="AUTO")
    calibration: StringProperty(name="Calibration", description="Calibration file, used when the chosen file is "
                                                                "2-D tracks", default="", subtype="FILE_PATH")
    tracks2d: StringProperty(name="2-D Tracks", description="2-D tracks (a file, or a folder of per-camera files or "
                                                            "folders), used when the chosen file is the calibration",
                             default="", subtype="FILE_PATH")
    bodyparts: StringProperty(name="Body Parts", description="DeepLabCut: the body part(s) of each effector (empty "
                                                             "= the common names; see the Retarget panel's field)",
                              default="")
    fps: option_property(SOLVE_OPTIONS["fps"])
    height: FloatProperty(name="Actor Height", description="Standing height of the body the targets are filtered "
                                                           "for when no target armature is set",
                          default=1.75, min=0.3, max=3.5, subtype="DISTANCE", unit="LENGTH")
    import_raw: BoolProperty(name="Raw Points", description="Also import the raw triangulated points as empties",
                             default=True)
    import_markers: BoolProperty(name="Markers", description="Timeline markers where effectors were dropped or "
                                                             "joint limits clamped", default=True)
    use_armature: BoolProperty(name="Use Target Armature", description="Filter the targets for the scene's "
                                                                       "target armature (measured) when one is set",
                               default=True)

    def invoke(self, context, event):
        s = context.scene.effector_retarget
        self.calibration = self.calibration or s.calibration_path
        self.tracks2d = self.tracks2d or s.tracks2d_path
        self.bodyparts = self.bodyparts or s.bodyparts
        self.fps = self.fps or s.fps
        return ImportHelper.invoke(self, context, event)

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        header, body = layout.panel("ER_import_capture_source", default_closed=False)
        header.label(text="Capture")
        if body:
            body.prop(self, "source")
            body.prop(self, "calibration")
            body.prop(self, "tracks2d")
            body.prop(self, "bodyparts")
            body.prop(self, "fps")
        header, body = layout.panel("ER_import_capture_scene", default_closed=False)
        header.label(text="Scene")
        if body:
            body.prop(self, "import_raw")
            body.prop(self, "import_markers")
            body.prop(self, "use_armature")
            body.prop(self, "height")

    def capture_files(self):
        """The chosen file(s) read with the dialog's Source, Calibration, 2-D Tracks and Body Parts: a
        capture.CaptureFiles (several files chosen at once: one per camera)."""
        from .capture import files_from_choice

        def path(p):
            return bpy.path.abspath(p) if p else ""

        names = [f.name for f in self.files if f.name]
        chosen = [str(Path(path(self.directory)) / n) for n in names] if len(names) > 1 else path(self.filepath)
        return files_from_choice(chosen, self.source, path(self.calibration), path(self.tracks2d),
                                 self.bodyparts.strip())

    def execute(self, context):
        return run_guarded(self, context, lambda: self._execute(context))

    def _execute(self, context):
        from .importer import import_capture

        files = self.capture_files()
        s = context.scene.effector_retarget
        arm = target_armature(context) if self.use_armature else None
        with wm_progress(context.window_manager) as progress:
            res = import_capture(context.scene, files, options_from_settings(s, fps=self.fps), armature_obj=arm,
                                 height=self.height, raw=self.import_raw, markers=self.import_markers,
                                 progress=progress, report=lambda m: self.report({"INFO"}, m))
        s.calibration_path = files.calibration or ""
        s.tracks2d_path = _one_path(files.tracks2d)
        s.tracks3d_path = files.tracks3d or ""
        s.bodyparts = files.bodyparts or ""
        self.report({"INFO"}, f"Imported capture into '{res.collection}': {len(res.cameras)} camera(s), "
                              f"frames {res.frames[0]}-{res.frames[1]}")
        return {"FINISHED"}


def _one_path(tracks2d) -> str:
    """The panel's 2-D Tracks field for the tracks of an import: one path, or the folder of per-camera files."""
    if isinstance(tracks2d, tuple):
        return str(Path(tracks2d[0]).parent)
    return tracks2d or ""


def menu_import_capture(self, context):
    self.layout.operator(ER_OT_import_capture.bl_idname, text="Stereo Capture")


class _ArmatureOperator:
    @classmethod
    def poll(cls, context):
        if target_armature(context) is None:
            cls.poll_message_set("Set a target armature in Retarget > Rig (or make an armature active)")
            return False
        return True


class ER_OT_detect_mapping(_ArmatureOperator, Operator):
    """Find the bone for every role of the target armature from its names and hierarchy"""

    bl_idname = "er.detect_mapping"
    bl_label = "Detect Bone Mapping"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        return run_guarded(self, context, lambda: self._execute(context))

    def _execute(self, context):
        from . import bonemap
        from .mapping import detect, store_mapping

        arm = target_armature(context)
        det = detect(arm)
        store_mapping(arm, det.mapping, bonemap.ALL_ROLES, det.preset, det.confidence)
        if det.missing or det.problems:
            missing = f"no bone for {', '.join(det.missing)}" if det.missing else ""
            probs = "; ".join(det.problems)
            self.report({"WARNING"}, f"'{arm.name}' ({det.preset}): " + "; ".join(x for x in (missing, probs) if x)
                        + " - pick the bones by hand")
        else:
            self.report({"INFO"}, f"'{arm.name}': {det.preset} mapping, {len(det.mapping)} roles "
                                  f"(confidence {det.confidence:.2f})")
        return {"FINISHED"}


class ER_OT_load_mapping(_ArmatureOperator, Operator, ImportHelper):
    """Load a bone mapping file (JSON) onto the target armature"""

    bl_idname = "er.load_mapping"
    bl_label = "Load Bone Mapping"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})

    def execute(self, context):
        return run_guarded(self, context, lambda: self._execute(context))

    def _execute(self, context):
        import json

        from . import bonemap
        from .mapping import check_mapping, store_mapping

        arm = target_armature(context)
        path = bpy.path.abspath(self.filepath)
        mapping = bonemap.load_mapping(path)
        try:
            preset = json.loads(Path(path).read_text(encoding="utf-8")).get("preset", "custom")
        except (OSError, ValueError, AttributeError):
            preset = "custom"
        check_mapping(arm, mapping)  # refuse a file that does not fit this rig; the stored mapping stays
        store_mapping(arm, mapping, bonemap.ALL_ROLES, preset, 1.0)
        self.report({"INFO"}, f"Loaded {len(mapping)} roles onto '{arm.name}' from {Path(path).name}")
        return {"FINISHED"}


class ER_OT_save_mapping(_ArmatureOperator, Operator, ExportHelper):
    """Save the target armature's bone mapping to a JSON file"""

    bl_idname = "er.save_mapping"
    bl_label = "Save Bone Mapping"

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})

    def execute(self, context):
        return run_guarded(self, context, lambda: self._execute(context))

    def _execute(self, context):
        from . import bonemap
        from .mapping import MappingError, mapping_dict

        arm = target_armature(context)
        mapping = mapping_dict(arm)
        if not mapping:
            raise MappingError(f"'{arm.name}' has no bone mapping yet: run Detect or pick the bones first")
        path = bpy.path.abspath(self.filepath)
        bonemap.save_mapping(mapping, path, arm.effector_retarget.preset or "custom")
        self.report({"INFO"}, f"Saved {len(mapping)} roles of '{arm.name}' to {Path(path).name}")
        return {"FINISHED"}


class ER_OT_retarget(_ArmatureOperator, Operator):
    """Solve the capture for the target armature and write the motion as keyframes on it"""

    bl_idname = "er.retarget"
    bl_label = "Retarget"
    bl_options = {"REGISTER", "UNDO"}

    action_name: StringProperty(name="Action", description="Name of the action to write (empty = from the take)",
                                default="")

    def execute(self, context):
        return run_guarded(self, context, lambda: self._execute(context))

    def _execute(self, context):
        from .take import retarget_take

        arm = target_armature(context)
        s = context.scene.effector_retarget
        t = time.perf_counter()
        with wm_progress(context.window_manager) as progress:
            res = retarget_take(arm, capture_from_settings(s), options_from_settings(s),
                                action_name=self.action_name or None, progress=progress,
                                report=lambda m: self.report({"INFO"}, m))
        self._finished(self, context, res, time.perf_counter() - t)
        return {"FINISHED"}

    @staticmethod
    def _finished(op, context, res, seconds):
        store_summary(context.scene.effector_retarget, res, seconds)
        op.report({"INFO"}, f"'{res.armature}': {res.frames} frames, {res.keys} keys in '{res.action}', "
                              f"{res.dropped_samples} dropped, {res.clamped_frames} clamped frames, largest "
                              f"effector error {res.max_effector_error * 100:.1f} cm, key deviation "
                              f"{res.max_rig_deviation * 1000:.1f} mm")

    # -- modal: the UI stays alive, Esc cancels ------------------------------------------------------
    def invoke(self, context, event):
        """Start the job and step it from a timer (modal); Esc or right-click cancels and changes nothing."""
        self._modal = RetargetModal(self, self.action_name or None)
        ret = self._modal.start(context)
        if ret == {"RUNNING_MODAL"}:
            context.window_manager.modal_handler_add(self)
        return ret

    def modal(self, context, event):
        m = self._modal
        if event.type in {"ESC", "RIGHTMOUSE"} and event.value == "PRESS":
            return m.cancel(context)
        if event.type == "TIMER" and m.timer is not None and event.timer == m.timer:
            return m.step(context)
        return {"RUNNING_MODAL"}  # the scene stays as it is while the job runs

    def cancel(self, context):
        """Blender ends the operator (window closed, file loaded): stop the solver (the data may be replaced
        already, so nothing is rolled back)."""
        m = getattr(self, "_modal", None)
        if m is not None:
            m.cancel(context, quiet=True)


class RetargetModal:
    """The modal Retarget's logic, apart from the operator so that it can be driven without window events:
    ``start`` (job, progress bar, timer), ``step`` (one timer tick), ``cancel`` (Esc: stop, roll back).

    ``op`` gives ``report(type, message)`` (the operator, or any stand-in in tests).
    """

    TIMER_S = 0.05
    """Seconds between timer ticks."""
    STEP_BUDGET_S = 0.1
    """Seconds a tick lets the solver thread run at most (the UI is busy that long)."""

    def __init__(self, op, action_name: str | None = None):
        self.op = op
        self.action_name = action_name
        self.job = None
        self.timer = None
        self.t_start = 0.0

    def start(self, context):
        """Create the stepped job (take.RetargetJob), the progress bar and the timer; ``{'RUNNING_MODAL'}``."""
        def work():
            from .take import RetargetJob

            s = context.scene.effector_retarget
            self.job = RetargetJob(target_armature(context), capture_from_settings(s), options_from_settings(s),
                                   action_name=self.action_name, report=lambda m: self.op.report({"INFO"}, m))
            self.t_start = time.perf_counter()
            wm = context.window_manager
            wm.progress_begin(0, 1000)
            if context.window is not None:
                self.timer = wm.event_timer_add(self.TIMER_S, window=context.window)
            self._status(context, "Retarget: preparing (Esc to cancel)")
            return {"RUNNING_MODAL"}

        return run_guarded(self.op, context, work)

    def step(self, context):
        """One timer tick: advance the job; ``{'RUNNING_MODAL'}``, ``{'FINISHED'}`` or ``{'CANCELLED'}`` (an error,
        reported; the scene is rolled back)."""
        job = self.job

        def work():
            if not job.step(self.STEP_BUDGET_S):
                context.window_manager.progress_update(int(1000 * job.fraction))
                self._status(context, f"Retarget: {job.stage} {100 * job.fraction:.0f}% (Esc to cancel)")
                return {"RUNNING_MODAL"}
            ER_OT_retarget._finished(self.op, context, job.result, time.perf_counter() - self.t_start)
            return {"FINISHED"}

        if job is None:
            return {"CANCELLED"}
        ret = run_guarded(self.op, context, work)
        if ret != {"RUNNING_MODAL"}:
            self._end(context)
        return ret

    def cancel(self, context, quiet: bool = False):
        """Esc: stop the solver and put the scene back as it was; ``{'CANCELLED'}``. ``quiet``: Blender ends the
        operator itself, the worker is only stopped (no report, no rollback)."""
        if self.job is not None:
            self.job.cancel(rollback=not quiet)
            if not quiet:
                self.op.report({"WARNING"}, "Retarget cancelled: nothing was changed")
        self._end(context)
        return {"CANCELLED"}

    def _end(self, context):
        wm = context.window_manager
        timer, self.timer = self.timer, None
        if timer is not None:
            wm.event_timer_remove(timer)
        if self.job is not None:
            wm.progress_end()
        self.job = None
        self._status(context, None)

    @staticmethod
    def _status(context, text):
        try:
            context.workspace.status_text_set(text)
        except (AttributeError, RuntimeError, TypeError):
            pass


class ER_OT_reset_limits(Operator):
    """Put the paper's joint-limit table back"""

    bl_idname = "er.reset_limits"
    bl_label = "Reset Joint Limits"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        reset_limits(context.scene.effector_retarget.limits)
        return {"FINISHED"}


class ER_OT_render_contact_sheet(_ArmatureOperator, Operator):
    """Render a few frames of the target armature's animation into one PNG"""

    bl_idname = "er.render_contact_sheet"
    bl_label = "Render Contact Sheet"

    count: IntProperty(name="Frames", description="How many frames to render", default=6, min=1, max=36)
    engine: EnumProperty(name="Engine", description="Render engine",
                         items=(("BLENDER_WORKBENCH", "Workbench", "Fast solid shading"),
                                ("CYCLES", "Cycles (CPU)", "Path tracing on the CPU, slow")),
                         default="BLENDER_WORKBENCH")

    def execute(self, context):
        return run_guarded(self, context, lambda: self._execute(context))

    def _execute(self, context):
        from .report import render_contact_sheet

        s = context.scene.effector_retarget
        path = bpy.path.abspath(s.contact_sheet_path or "//contact_sheet.png")
        if path.startswith("//") or not Path(path).parent.is_absolute():
            import tempfile

            path = str(Path(tempfile.gettempdir()) / "contact_sheet.png")
        out = render_contact_sheet(context.scene, target_armature(context), path, count=self.count,
                                   engine=self.engine, report=lambda m: self.report({"INFO"}, m))
        self.report({"INFO"}, f"Contact sheet written to {out}")
        return {"FINISHED"}


CLASSES = (ER_OT_import_capture, ER_OT_detect_mapping, ER_OT_load_mapping, ER_OT_save_mapping, ER_OT_retarget,
           ER_OT_reset_limits, ER_OT_render_contact_sheet)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(CLASSES)


def register():
    _register_classes()
    bpy.types.TOPBAR_MT_file_import.append(menu_import_capture)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(menu_import_capture)
    _unregister_classes()
