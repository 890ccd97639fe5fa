# SPDX-License-Identifier: GPL-3.0-or-later
"""Retarget's settings in the file (Scene.effector_retarget, Object.effector_retarget) and what is read from them."""

from __future__ import annotations

import math

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty,
                       PointerProperty, StringProperty)
from bpy.types import PropertyGroup

from ...core.names import LIMBS
from ..capture_setup.props import ER_CaptureSetup

# The paper's joint-limit table, degrees, [limb][angle] = (low, high); theta1 of the right limbs in the
# continuous form of core.solver.kinematics.JointLimits (the paper's [-180, -45] U [135, 180] is [135, 315]).
# Kept here as plain numbers so that registering does not import numpy; a test checks it against
# JointLimits.paper().
PAPER_LIMITS_DEG = {
    "LeftArm": ((-135.0, 45.0), (-90.0, 90.0), (0.0, 180.0)),
    "RightArm": ((135.0, 315.0), (-90.0, 90.0), (0.0, 180.0)),
    "LeftLeg": ((-135.0, 45.0), (-90.0, 90.0), (0.0, 180.0)),
    "RightLeg": ((135.0, 315.0), (-90.0, 90.0), (0.0, 180.0)),
}
_ANGLE_LABEL = ("Plane (theta1)", "Swing (theta2)", "Bend (theta3)")
_ANGLE_HELP = (
    "the plane the limb moves in, measured from the character's left (+X) towards up",
    "the forward swing of the upper arm / thigh inside that plane",
    "the bend of the elbow / knee (0 = straight)",
)


def limit_prop_name(limb: str, angle: int, bound: str) -> str:
    """Property name of one bound: ``limit_prop_name("LeftArm", 0, "min") == "left_arm_theta1_min"``."""
    snake = "".join("_" + c.lower() if c.isupper() else c for c in limb).lstrip("_")
    return f"{snake}_theta{angle + 1}_{bound}"


def _limit_annotations() -> dict:
    ann = {}
    for limb in LIMBS:
        for j in range(3):
            lo, hi = PAPER_LIMITS_DEG[limb][j]
            for bound, deg in (("min", lo), ("max", hi)):
                ann[limit_prop_name(limb, j, bound)] = FloatProperty(
                    name=f"{limb} {_ANGLE_LABEL[j]} {bound}",
                    description=f"{'Lowest' if bound == 'min' else 'Highest'} value of {_ANGLE_HELP[j]} "
                                f"({limb}); the paper's default is {deg:g} degrees",
                    default=math.radians(deg), min=math.radians(-360.0), max=math.radians(360.0),
                    subtype="ANGLE", unit="ROTATION", precision=1,
                )
    return ann


ER_JointLimits = type("ER_JointLimits", (PropertyGroup,), {
    "__doc__": "The IK's joint-limit table: low and high bound of three angles for each of the four limbs.",
    "__annotations__": _limit_annotations(),
    "__module__": __name__,
})


def limits_degrees(limits) -> dict:
    """The table as ``{"LeftArm": [[lo, hi], [lo, hi], [lo, hi]], ...}`` in degrees (JointLimits.from_dict).

    Rounded to 1e-4 degrees: the properties hold float32 radians, so 180 degrees reads back as 180.000005,
    which the solver's range check would refuse."""
    return {limb: [[round(math.degrees(getattr(limits, limit_prop_name(limb, j, b))), 4) for b in ("min", "max")]
                   for j in range(3)] for limb in LIMBS}


def reset_limits(limits) -> None:
    """Put the paper's table back."""
    for limb in LIMBS:
        for j in range(3):
            for k, b in enumerate(("min", "max")):
                setattr(limits, limit_prop_name(limb, j, b), math.radians(PAPER_LIMITS_DEG[limb][j][k]))


class ER_ResultSummary(PropertyGroup):
    """What the last retarget did, shown in the sidebar."""

    valid: BoolProperty(name="Valid", description="A retarget has run in this file", default=False)
    armature: StringProperty(name="Armature", description="Armature object the motion went to", default="")
    action: StringProperty(name="Action", description="Action the keys were written to", default="")
    frames: IntProperty(name="Frames", description="Frames in the take", default=0, min=0)
    keys: IntProperty(name="Keys", description="Keyframes per channel written", default=0, min=0)
    dropped: IntProperty(name="Dropped", description="Effector samples removed as large errors or out of reach",
                         default=0, min=0)
    clamps: IntProperty(name="Clamps", description="Frames where a joint limit clamped a limb", default=0, min=0)
    max_error: FloatProperty(name="Largest Effector Error",
                             description="Largest distance between a filtered target and the character's effector "
                                         "(joint limits and reach included)",
                             default=0.0, min=0.0, subtype="DISTANCE", unit="LENGTH")
    max_deviation: FloatProperty(name="Largest Key Deviation",
                                 description="Largest distance between the keyed rig's effectors and the solved "
                                             "character's (what the keyframe reduction lost)",
                                 default=0.0, min=0.0, subtype="DISTANCE", unit="LENGTH")
    seconds: FloatProperty(name="Time", description="Wall-clock time of the last retarget", default=0.0, min=0.0,
                           subtype="TIME_ABSOLUTE", unit="TIME_ABSOLUTE")


def _is_armature(_self, obj) -> bool:
    return obj is not None and obj.type == "ARMATURE"


class ER_SceneSettings(PropertyGroup):
    """The capture to retarget, the target armature and the solver options of this scene."""

    calibration_path: StringProperty(
        name="Calibration", description="Camera calibration: anipose/Pose2Sim TOML or OpenCV YAML/XML",
        default="", subtype="FILE_PATH")
    tracks2d_path: StringProperty(
        name="2-D Tracks", description="2-D effector tracks: a CSV file or a folder of OpenPose JSON folders",
        default="", subtype="FILE_PATH")
    tracks3d_path: StringProperty(
        name="3-D Tracks", description="3-D effector tracks (CSV HeadX..RightFootZ or OpenSim TRC); used instead "
                                       "of calibration + 2-D tracks when set", default="", subtype="FILE_PATH")
    fps: FloatProperty(
        name="Frame Rate", description="Frame rate of the capture when its files carry none (0 = the scene's)",
        default=0.0, min=0.0, max=1000.0, soft_max=240.0, precision=3)
    armature: PointerProperty(
        name="Armature", description="The character rig the motion is written to", type=bpy.types.Object,
        poll=_is_armature)
    error_bound: FloatProperty(
        name="Keyframe Error Bound", description="Keyframe density: the fitted curves stay within this distance "
                                                 "of the de-noised targets (smaller = more keys)",
        default=0.005, min=0.0005, max=0.5, soft_max=0.1, subtype="DISTANCE", unit="LENGTH", precision=4)
    filter_strength: FloatProperty(
        name="Filter Strength", description="Robust weighting of the curve fits: 0 = plain least squares, "
                                            "1 = twice the paper's windows", default=0.5, min=0.0, max=1.0,
        subtype="FACTOR")
    ik_every_frame: BoolProperty(
        name="IK Every Frame", description="Solve the IK at every frame instead of only at the keyframes "
                                           "(slower, follows the targets more closely)", default=False)
    reach_tolerance: FloatProperty(
        name="Reach Tolerance", description="Fraction of a limb's length a target may lie beyond full reach "
                                            "before the sample is dropped", default=0.15, min=0.0, max=2.0,
        soft_max=0.5, subtype="FACTOR")
    align: EnumProperty(
        name="World Alignment", description="How the capture's world is put upright on the floor",
        items=(("auto", "Auto", "Keep an upright calibration world, estimate the floor otherwise"),
               ("keep", "Keep", "Use the calibration's world as it is"),
               ("estimate", "Estimate", "Estimate up and floor from the motion")),
        default="auto")
    scale_mode: EnumProperty(
        name="Scale", description="How the actor's motion is scaled to the character",
        items=(("head_height", "Head Height", "Scale by the ratio of the character's and actor's head heights "
                                              "(the paper)"),
               ("none", "None", "Keep the actor's positions unchanged")),
        default="head_height")
    limits: PointerProperty(type=ER_JointLimits, name="Joint Limits",
                            description="The IK's joint-limit table (defaults: the paper's)")
    show_limits: BoolProperty(name="Show Joint Limits", description="Show the joint-limit table", default=False)
    contact_sheet_path: StringProperty(
        name="Contact Sheet", description="Where Render Contact Sheet writes its PNG", default="//contact_sheet.png",
        subtype="FILE_PATH")
    result: PointerProperty(type=ER_ResultSummary, name="Last Result",
                            description="Summary of the last retarget in this scene")
    capture_setup: PointerProperty(type=ER_CaptureSetup, name="Capture Setup",
                                   description="Cameras, board and markers of a capture made from video")


class ER_BoneMapItem(PropertyGroup):
    """One role of the effector model mapped to a bone of the armature."""

    role: StringProperty(name="Role", description="Role in the effector model (e.g. LeftForearm)", default="")
    bone: StringProperty(name="Bone", description="Name of the armature bone that plays this role", default="")


class ER_ObjectSettings(PropertyGroup):
    """The bone mapping of an armature, saved with it."""

    mapping: CollectionProperty(type=ER_BoneMapItem, name="Bone Mapping",
                                description="Role -> bone name, one entry per role")
    active_index: IntProperty(name="Active Role", description="Selected row of the bone mapping", default=0, min=0)
    preset: StringProperty(name="Preset", description="Rig family the auto-detection recognised", default="")
    confidence: FloatProperty(name="Confidence", description="How sure the auto-detection was", default=0.0,
                              min=0.0, max=1.0, subtype="FACTOR")


# -- what the operators read from the settings (one function each) -------------------------------------

def scene_fps(scene) -> float:
    """The scene's frame rate, frames per second (``render.fps / render.fps_base``)."""
    return scene.render.fps / scene.render.fps_base


def options_from_settings(settings, fps: float = 0.0):
    """Scene.effector_retarget -> the checked core.solver.pipeline.SolveOptions of the panel's fields.

    The panel's Frame Rate is the rate when the capture's files carry none: 0 = the scene's (``fps``, an
    operator's own Frame Rate, wins when it is not 0). The joint limits go as the degrees table.
    """
    from .options import make_solve_options

    rate = fps or settings.fps or scene_fps(settings.id_data)
    return make_solve_options({
        "fps": float(rate),
        "error_bound": float(settings.error_bound),
        "filter_strength": float(settings.filter_strength),
        "ik_every_frame": bool(settings.ik_every_frame),
        "reach_tolerance": float(settings.reach_tolerance),
        "align": settings.align,
        "scale_mode": settings.scale_mode,
        "limits": limits_degrees(settings.limits),
    })


def capture_from_settings(settings):
    """Scene.effector_retarget -> the capture.CaptureFiles of its paths (absolute; empty fields are None)."""
    from .capture import CaptureFiles

    def path(p):
        return bpy.path.abspath(p) if p else None

    return CaptureFiles(calibration=path(settings.calibration_path), tracks2d=path(settings.tracks2d_path),
                        tracks3d=path(settings.tracks3d_path))


def target_armature(context):
    """The scene's target armature, else the active object when it is an armature, else None."""
    arm = context.scene.effector_retarget.armature
    if arm is None:
        obj = context.active_object
        arm = obj if obj is not None and obj.type == "ARMATURE" else None
    return arm


def store_summary(settings, result, seconds: float = 0.0) -> None:
    """Copy a take.TakeResult into ``settings.result`` (Scene.effector_retarget) for the sidebar."""
    r = settings.result
    r.valid = True
    r.armature = result.armature
    r.action = result.action
    r.frames = result.frames
    r.keys = result.keys
    r.dropped = result.dropped_samples
    r.clamps = result.clamped_frames
    r.max_error = result.max_effector_error
    r.max_deviation = result.max_rig_deviation
    r.seconds = seconds


CLASSES = (ER_JointLimits, ER_ResultSummary, ER_SceneSettings, ER_BoneMapItem, ER_ObjectSettings)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(CLASSES)


def register():
    _register_classes()
    bpy.types.Scene.effector_retarget = PointerProperty(type=ER_SceneSettings, name="Effector Retarget",
                                                        description="Effector Retarget settings of this scene")
    bpy.types.Object.effector_retarget = PointerProperty(type=ER_ObjectSettings, name="Effector Retarget",
                                                         description="Effector Retarget bone mapping")


def unregister():
    del bpy.types.Object.effector_retarget
    del bpy.types.Scene.effector_retarget
    _unregister_classes()
