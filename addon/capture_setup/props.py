# SPDX-License-Identifier: GPL-3.0-or-later
"""Capture Setup's settings stored in the file (Scene.effector_retarget.capture_setup) and the camera rows' sources."""

from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty,
                       IntVectorProperty, StringProperty)
from bpy.types import PropertyGroup

from ...core.names import EFFECTORS
from ..common.messages import register_fields, unregister_fields
from .work import BOARD_DICTIONARY, DICTIONARIES, MARKER_DICTIONARY, MARKER_IDS, input_error, is_video

_DICT_ITEMS = tuple((d, d, f"ArUco dictionary {d}") for d in DICTIONARIES)


class ER_CaptureCamera(PropertyGroup):
    """One camera of the capture: its name, the board images or video it calibrates from, its take video."""

    camera: StringProperty(name="Camera", description="Camera name, as written to the calibration and the tracks",
                           default="")
    board_source: StringProperty(
        name="Board Images", description="The calibration board seen by this camera: a video, a folder of images "
                                         "or a glob pattern such as //shots/left*.jpg", default="",
        subtype="FILE_PATH")
    video: StringProperty(name="Take Video", description="The video of the take (the actor wearing the markers); "
                                                         "empty = the board video", default="", subtype="FILE_PATH")


class ER_CaptureSetup(PropertyGroup):
    """The cameras, the calibration board and the effector markers of a capture made from video."""

    cameras: CollectionProperty(type=ER_CaptureCamera, name="Cameras", description="One row per camera")
    active_index: IntProperty(name="Active Camera", description="Selected camera row", default=0, min=0)
    board_kind: EnumProperty(
        name="Board", description="The calibration target",
        items=(("charuco", "ChArUco", "A chessboard with ArUco markers in its white squares (partial views count)"),
               ("chessboard", "Chessboard", "A plain chessboard (the whole board must be in view)")),
        default="charuco")
    board_cols: IntProperty(name="Columns", description="Chessboard: inner corners per row; ChArUco: squares "
                                                        "along x", default=7, min=2, max=100, soft_max=30)
    board_rows: IntProperty(name="Rows", description="Chessboard: inner corners per column; ChArUco: squares "
                                                     "along y", default=5, min=2, max=100, soft_max=30)
    square_mm: FloatProperty(name="Square (mm)", description="Side of one board square, millimetres (measure the "
                                                             "print)", default=40.0, min=0.1, max=5000.0,
                             soft_min=5.0, soft_max=500.0, precision=2)
    marker_mm: FloatProperty(name="Marker (mm)", description="ChArUco: side of the ArUco markers, millimetres "
                                                             "(smaller than the square)", default=30.0, min=0.1,
                             max=5000.0, soft_min=5.0, soft_max=500.0, precision=2)
    board_dictionary: EnumProperty(name="Dictionary", description="ChArUco: the ArUco dictionary of the board",
                                   items=_DICT_ITEMS, default=BOARD_DICTIONARY)
    legacy: BoolProperty(name="Legacy Layout", description="ChArUco: a board made with OpenCV older than 4.6",
                         default=False)
    every: IntProperty(name="Every N-th Frame", description="Use every N-th image or video frame for the "
                                                            "calibration", default=1, min=1, max=10000, soft_max=100)
    origin: EnumProperty(
        name="World", description="Where the calibration puts the world",
        items=(("board", "Board", "The board in the frame most cameras see defines the floor (Z up)"),
               ("camera", "First Camera", "The first camera is the world; the solver aligns the capture")),
        default="board")
    fix_k3: BoolProperty(name="Fix k3", description="Fit k1, k2, p1, p2 only (advisable with few images or a "
                                                    "narrow lens)", default=False)
    shared_intrinsics: BoolProperty(name="Shared Intrinsics", description="One lens and sensor for all cameras "
                                                                          "(identical cameras)", default=False)
    max_image_error: FloatProperty(name="Max Image Error", description="Drop images whose RMS reprojection error "
                                                                       "is above this many pixels, then calibrate "
                                                                       "again (0 = keep every image)",
                                   default=0.0, min=0.0, max=100.0, soft_max=5.0, precision=2)
    output_dir: StringProperty(name="Output Folder", description="Where calibration.toml, its report and "
                                                                 "tracks2d.csv are written (empty = next to the "
                                                                 "first camera's video or images)",
                               default="", subtype="DIR_PATH")
    backgrounds: BoolProperty(name="Video Backgrounds", description="Show each camera's video behind its view "
                                                                    "to check the calibration by eye",
                              default=True)
    undistort: BoolProperty(name="Undistort Backgrounds", description="Show the videos with the calibrated lens "
                                                                       "distortion removed, as the Blender cameras "
                                                                       "(which have none) see them", default=True)
    collection: StringProperty(name="Camera Collection", description="Collection the last calibration put its "
                                                                     "cameras in", default="")
    marker_dictionary: EnumProperty(name="Marker Dictionary", description="ArUco dictionary of the five "
                                                                          "effector markers", items=_DICT_ITEMS,
                                    default=MARKER_DICTIONARY)
    marker_ids: IntVectorProperty(name="Marker Ids", description="Marker id of each effector: "
                                                                 + ", ".join(EFFECTORS),
                                  size=len(EFFECTORS), default=MARKER_IDS, min=0, max=4999)
    track_every: IntProperty(name="Every N-th Frame", description="Track every N-th video frame (frame numbers "
                                                                  "stay the video's)", default=1, min=1, max=1000,
                             soft_max=10)
    sync: BoolProperty(name="Synchronise", description="Estimate the constant time offset between the cameras "
                                                       "from the tracks and apply it", default=False)
    max_lag: IntProperty(name="Max Offset", description="Largest time offset searched, frames (0 = a quarter of "
                                                        "the take, at most 300)", default=0, min=0, max=100000,
                         soft_max=600)
    summary: StringProperty(name="Summary", description="What the last calibration / tracking found", default="")


def capture_settings(context):
    """The scene's Capture Setup settings (Scene.effector_retarget.capture_setup)."""
    return context.scene.effector_retarget.capture_setup


def camera_sources(settings, field_name: str, what: str) -> dict:
    """{camera name: absolute path} of the camera rows (``field_name`` = board_source or video)."""
    out = {}
    for i, row in enumerate(settings.cameras):
        name = row.camera.strip() or f"cam{i + 1}"
        if name in out:
            raise input_error(f"camera '{name}' is in two rows: give each camera its own name")
        p = getattr(row, field_name)
        if not p and field_name == "video" and is_video(bpy.path.abspath(row.board_source)):
            p = row.board_source  # one video per camera: the board at the start, then the take
        if not p:
            raise input_error(f"camera '{name}' has no {what}: set it in Retarget > Capture Setup")
        out[name] = bpy.path.abspath(p)
    if not out:
        raise input_error("no camera: add one row per camera in Retarget > Capture Setup")
    return out


OPTION_FIELDS = {"cols": "board_cols", "rows": "board_rows", "square_mm": "square_mm", "marker_mm": "marker_mm",
                 "dictionary": "board_dictionary", "legacy": "legacy", "every": "every", "origin": "origin",
                 "fix_k3": "fix_k3", "shared_intrinsics": "shared_intrinsics", "max_image_error": "max_image_error",
                 "sync": "sync", "max_lag": "max_lag", "ids": "marker_ids", "camera": (None, "a camera row")}
"""The field of ER_CaptureSetup that holds each capture option a core error may name (the option's name is its
``python -m core calibrate|track`` flag without the dashes: ``{opt:cols}`` is ``--cols`` there, Columns here)."""

CLASSES = (ER_CaptureCamera, ER_CaptureSetup)
"""Registered before the Retarget settings, whose Scene.effector_retarget holds ER_CaptureSetup."""
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(CLASSES)


def register():
    _register_classes()
    register_fields("capture_setup", OPTION_FIELDS)


def unregister():
    unregister_fields(OPTION_FIELDS)
    _unregister_classes()
