# SPDX-License-Identifier: GPL-3.0-or-later
"""Retarget's settings in the file (Scene.effector_retarget, Object.effector_retarget) and what is read from them."""

from __future__ import annotations

import math

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, FloatVectorProperty,
                       IntProperty, PointerProperty, StringProperty)
from bpy.types import PropertyGroup

from ...core.formats.registry import help_text
from ...core.names import LIMBS
from ...core.solver.options import SolveOptions
from ..capture_setup.props import ER_CaptureSetup
from ..common.messages import register_fields, unregister_fields

SOLVE_OPTIONS = SolveOptions.specs()
"""Every solve option (core.solver.options): each is one property of ER_SceneSettings with its name, generated
from its spec by option_property (the one place a panel option is declared)."""

NOT_SET = {"fps": "0 = the scene's frame rate", "up": "(0, 0, 0) = estimated from the take"}
"""What the "not set" value of an optional option means on the panel (0 for a number, the zero vector)."""
DIRECTION_RANGE = 1.0
"""A vector3 option is a direction: each component within +-this (any direction has such a vector)."""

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


def default_limits_degrees() -> dict:
    """The limits option's default table (the paper's), ``{limb: [[lo, hi] x 3]}`` degrees."""
    return SOLVE_OPTIONS["limits"].default.to_dict()


def _limit_annotations() -> dict:
    ann, table = {}, default_limits_degrees()
    for limb in LIMBS:
        for j in range(3):
            lo, hi = table[limb][j]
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


def _sentence(text: str) -> str:
    return text[:1].upper() + text[1:]


def float_subtype(spec) -> tuple[str, str]:
    """``(subtype, unit)`` of a number option's property: metres -> DISTANCE/LENGTH, a 0..1 fraction -> FACTOR,
    anything else NONE (its unit is in the description)."""
    if spec.unit == "m":
        return "DISTANCE", "LENGTH"
    if not spec.unit and spec.min == 0.0 and spec.max == 1.0:
        return "FACTOR", "NONE"
    return "NONE", "NONE"


def option_property(spec):
    """The bpy property of one solve option, from its core OptionSpec: name = label, description = help (+ unit,
    range, what "not set" means), default, hard and soft limits, subtype; enum items = choices. An optional
    number stores 0 for "not set" (its hard and soft minimum include 0), an optional vector the zero vector."""
    facts = [f"range {spec.range_text()}"] if spec.range_text() else [spec.unit] if spec.unit else []
    if spec.optional:
        facts.append(NOT_SET.get(spec.name, "0 = not set"))
    desc = _sentence(spec.help) + (f" ({'; '.join(facts)})" if facts else "")
    kw = {"name": spec.label, "description": desc}
    if spec.kind == "bool":
        return BoolProperty(default=bool(spec.default), **kw)
    if spec.kind == "choice":
        return EnumProperty(items=tuple((i, label, _sentence(h)) for i, label, h in spec.choices),
                            default=spec.default, **kw)
    if spec.kind == "vector3":
        return FloatVectorProperty(size=3, default=tuple(spec.default or (0.0, 0.0, 0.0)), min=-DIRECTION_RANGE,
                                   max=DIRECTION_RANGE, subtype="XYZ", **kw)
    if spec.kind == "limits":
        return PointerProperty(type=ER_JointLimits, **kw)
    subtype, unit = float_subtype(spec)
    low = min(spec.min, 0.0) if spec.optional else spec.min
    soft_low = spec.soft_min if spec.soft_min is not None else spec.min
    return FloatProperty(default=0.0 if spec.default is None else spec.default, min=low, max=spec.max,
                         soft_min=min(soft_low, 0.0) if spec.optional else soft_low,
                         soft_max=spec.soft_max if spec.soft_max is not None else spec.max, subtype=subtype,
                         unit=unit, precision=4 if spec.unit == "m" else 3, **kw)


def limits_degrees(limits) -> dict:
    """The table as ``{"LeftArm": [[lo, hi], [lo, hi], [lo, hi]], ...}`` in degrees (JointLimits.from_dict).

    Rounded to 1e-4 degrees: the properties hold float32 radians, so 180 degrees reads back as 180.000005,
    which the solver's range check would refuse."""
    return {limb: [[round(math.degrees(getattr(limits, limit_prop_name(limb, j, b))), 4) for b in ("min", "max")]
                   for j in range(3)] for limb in LIMBS}


def reset_limits(limits) -> None:
    """Put the paper's table back (the limits option's default)."""
    table = default_limits_degrees()
    for limb in LIMBS:
        for j in range(3):
            for k, b in enumerate(("min", "max")):
                setattr(limits, limit_prop_name(limb, j, b), math.radians(table[limb][j][k]))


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
    """The capture to retarget, the target armature and the solver options of this scene (one property per solve
    option, generated from its spec and named after it: see SOLVE_OPTIONS)."""

    calibration_path: StringProperty(
        name="Calibration", description=_sentence(f"camera calibration: {help_text('calibration')}"),
        default="", subtype="FILE_PATH")
    tracks2d_path: StringProperty(
        name="2-D Tracks", description=_sentence(f"2-D tracks, a file, a folder of per-camera files or of per-camera "
                                                 f"folders: {help_text('tracks2d')}"),
        default="", subtype="FILE_PATH")
    tracks3d_path: StringProperty(
        name="3-D Tracks", description=_sentence(f"3-D tracks, used instead of calibration + 2-D tracks when set: "
                                                 f"{help_text('tracks3d')}"), default="", subtype="FILE_PATH")
    bodyparts: StringProperty(
        name="Body Parts", description="DeepLabCut: the body part(s) of each effector, a JSON file {effector: part "
                                       "or [parts]} or 'Head=nose,LeftHand=left_wrist' (empty = the common DLC / "
                                       "COCO names)", default="")
    armature: PointerProperty(
        name="Armature", description="The character rig the motion is written to", type=bpy.types.Object,
        poll=_is_armature)
    show_limits: BoolProperty(name="Show Joint Limits", description="Show the joint-limit table", default=False)
    contact_sheet_path: StringProperty(
        name="Contact Sheet", description="Where Render Contact Sheet writes its PNG", default="//contact_sheet.png",
        subtype="FILE_PATH")
    result: PointerProperty(type=ER_ResultSummary, name="Last Result",
                            description="Summary of the last retarget in this scene")
    capture_setup: PointerProperty(type=ER_CaptureSetup, name="Capture Setup",
                                   description="Cameras, board and markers of a capture made from video")


ER_SceneSettings.__annotations__.update({name: option_property(spec) for name, spec in SOLVE_OPTIONS.items()})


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


def option_value(settings, spec):
    """The plain value of one solve option in the panel (what SolveOptions.from_mapping takes): None for an
    optional option left at its "not set" value, the limits as the degrees table."""
    value = getattr(settings, spec.name)
    if spec.kind == "limits":
        return limits_degrees(value)
    if spec.kind == "vector3":
        value = tuple(float(v) for v in value)
        return None if spec.optional and not any(value) else value
    if spec.kind == "float":
        value = float(value)
        return None if spec.optional and value == 0.0 else value
    return bool(value) if spec.kind == "bool" else str(value)


def options_from_settings(settings, fps: float = 0.0):
    """Scene.effector_retarget -> the checked core.solver.options.SolveOptions of the panel's fields.

    The panel's Frame Rate is the rate when the capture's files carry none: 0 = the scene's (``fps``, an
    operator's own Frame Rate, wins when it is not 0).
    """
    values = {name: option_value(settings, spec) for name, spec in SOLVE_OPTIONS.items()}
    values["fps"] = float(fps or values["fps"] or scene_fps(settings.id_data))
    return SolveOptions.from_mapping(values)


def capture_from_settings(settings):
    """Scene.effector_retarget -> the capture.CaptureFiles of its paths (absolute; empty fields are None)."""
    from .capture import CaptureFiles

    def path(p):
        return bpy.path.abspath(p) if p else None

    return CaptureFiles(calibration=path(settings.calibration_path), tracks2d=path(settings.tracks2d_path),
                        tracks3d=path(settings.tracks3d_path), bodyparts=settings.bodyparts.strip() or None)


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


OPTION_FIELDS = {**{name: name for name in SOLVE_OPTIONS}, "calibration": "calibration_path",
                 "tracks2d": "tracks2d_path", "tracks3d": "tracks3d_path", "bodyparts": "bodyparts"}
"""The field of Scene.effector_retarget that holds each option a core error may name: every solve option (named
after it) and load_capture's inputs (messages.panel_message words them with these fields' labels)."""

CLASSES = (ER_JointLimits, ER_ResultSummary, ER_SceneSettings, ER_BoneMapItem, ER_ObjectSettings)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(CLASSES)


def register():
    _register_classes()
    register_fields(None, OPTION_FIELDS)
    bpy.types.Scene.effector_retarget = PointerProperty(type=ER_SceneSettings, name="Effector Retarget",
                                                        description="Effector Retarget settings of this scene")
    bpy.types.Object.effector_retarget = PointerProperty(type=ER_ObjectSettings, name="Effector Retarget",
                                                         description="Effector Retarget bone mapping")


def unregister():
    unregister_fields(OPTION_FIELDS)
    del bpy.types.Object.effector_retarget
    del bpy.types.Scene.effector_retarget
    _unregister_classes()
