# SPDX-License-Identifier: GPL-3.0-or-later
"""Capture setup in Blender: calibrate the cameras and track the effector markers from the videos (core front end)."""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty,
                       IntVectorProperty, StringProperty)
from bpy.types import Operator, OperatorFileListElement, Panel, PropertyGroup, UIList

from ...core.names import EFFECTORS

# Defaults of the core, kept here as plain values so that registering imports neither numpy nor cv2
# (a test checks them against core.markers and core.boards).
MARKER_DICTIONARY = "DICT_4X4_50"
"""core.markers.DEFAULT_DICTIONARY."""
MARKER_IDS = (0, 1, 2, 3, 4)
"""core.markers.DEFAULT_IDS: Head, LeftHand, RightHand, LeftFoot, RightFoot."""
BOARD_DICTIONARY = "DICT_5X5_100"
"""The ChArUco default of ``python -m core calibrate`` (another family than the markers')."""
DICTIONARIES = tuple(
    [f"DICT_{n}X{n}_{k}" for n in (4, 5, 6, 7) for k in (50, 100, 250, 1000)]
    + ["DICT_ARUCO_ORIGINAL", "DICT_APRILTAG_16h5", "DICT_APRILTAG_25h9", "DICT_APRILTAG_36h10",
       "DICT_APRILTAG_36h11"])
"""Predefined ArUco dictionaries offered in the UI (all of them are in core.boards.dictionary_names())."""

CALIBRATION_FILE = "calibration.toml"
REPORT_FILE = "calibration_report.json"
TRACKS_FILE = "tracks2d.csv"
COLLECTION = "Calibrated Cameras"
_DICT_ITEMS = tuple((d, d, f"ArUco dictionary {d}") for d in DICTIONARIES)


# ---------------------------------------------------------------------------------------------- settings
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


# ---------------------------------------------------------------------------------------------- the work
@dataclass
class CalibrateOutcome:
    """What Calibrate Cameras produced (names and paths, never bpy references)."""

    calibration: str
    report_path: str
    collection: str
    cameras: list = field(default_factory=list)
    rms_px: dict = field(default_factory=dict)
    baselines_m: dict = field(default_factory=dict)
    summary: str = ""


@dataclass
class TrackOutcome:
    """What Track Markers produced."""

    tracks2d: str
    calibration: str
    frames: int
    detection_rate: dict = field(default_factory=dict)
    sync: dict = field(default_factory=dict)
    backgrounds: list = field(default_factory=list)
    summary: str = ""


def _input_error(message: str, **kw):
    from ...core.errors import InputError

    return InputError(message, **kw)


def source_folder(source) -> Path:
    """The folder "next to the capture" of one camera's source: a video's or image's folder, an image folder's
    parent, a glob pattern's folder (the first entry of a list)."""
    if isinstance(source, (list, tuple)):
        source = source[0]
    return Path(str(source)).parent


def _output_dir(out_dir, sources: dict) -> Path:
    d = Path(out_dir) if out_dir else source_folder(next(iter(sources.values())))
    if not d.is_dir():
        raise _input_error("the output folder does not exist", path=str(d))
    return d


def _is_video(path) -> bool:
    """An existing file that is not an image (as core.calibrate.list_images decides)."""
    from ...core.calibrate import IMAGE_SUFFIXES

    p = Path(str(path))
    return p.is_file() and p.suffix.lower() not in IMAGE_SUFFIXES


def _image_suffixes() -> tuple:
    from ...core.calibrate import IMAGE_SUFFIXES

    return IMAGE_SUFFIXES


def make_board(kind: str, cols: int, rows: int, square_mm: float, marker_mm: float = 0.0,
               dictionary: str = BOARD_DICTIONARY, legacy: bool = False):
    """core.boards.Board from the UI's units (millimetres)."""
    from ...core.boards import Board

    return Board(kind, int(cols), int(rows), float(square_mm) / 1000.0,
                 float(marker_mm) / 1000.0 if kind == "charuco" else 0.0, dictionary, bool(legacy))


def _require_cv2() -> None:
    try:
        import cv2  # noqa: F401
    except ImportError:
        raise _input_error("OpenCV (cv2) is not available in this Blender's Python: install the extension build "
                           "that bundles it (see docs/capture.md)") from None


_LENS_PROPS = ("sensor_width", "units", "pixel_aspect", "focal_length_pixels", "principal_point_pixels",
               "distortion_model", "brown_k1", "brown_k2", "brown_k3", "brown_k4", "brown_p1", "brown_p2")


def _clip_state(clip) -> tuple:
    tc = clip.tracking.camera
    return clip.frame_start, {k: (tuple(v) if hasattr(v, "__len__") and not isinstance(v, str) else v)
                              for k in _LENS_PROPS for v in (getattr(tc, k),)}


def _restore_clip(clip, state) -> None:
    clip.frame_start = state[0]
    tc = clip.tracking.camera
    for k, v in state[1].items():
        setattr(tc, k, v)


@contextmanager
def _scene_transaction(scene, camera_objects=()):
    """all_or_nothing (transaction.py) plus what it does not watch: new movie clips are removed, the frame
    start and lens of the existing ones and the backgrounds of ``camera_objects`` are put back."""
    from ..common.transaction import all_or_nothing

    clips = {c.as_pointer(): _clip_state(c) for c in bpy.data.movieclips}
    backgrounds = {o.name: [(b.source, b.clip, b.clip_user.use_render_undistorted) for b in o.data.background_images]
                   for o in camera_objects}
    shown = {o.name: o.data.show_background_images for o in camera_objects}
    try:
        with all_or_nothing(scene) as snap:
            yield snap
    except BaseException:
        for name, saved in backgrounds.items():
            obj = bpy.data.objects.get(name)
            if obj is None:
                continue
            obj.data.background_images.clear()
            for source, clip, undistorted in saved:
                bg = obj.data.background_images.new()
                bg.source, bg.clip = source, clip
                bg.clip_user.use_render_undistorted = undistorted
            obj.data.show_background_images = shown[name]
        for c in list(bpy.data.movieclips):
            if c.as_pointer() not in clips:
                bpy.data.movieclips.remove(c)
            else:
                _restore_clip(c, clips[c.as_pointer()])
        raise


def _first_file(source) -> tuple[str, int] | None:
    """(first image path, its frame key) of an image set, or None for a video."""
    from ...core.calibrate import list_images

    images = list_images(source)
    if not images:
        return None
    key, path = images[0]
    return str(path), int(key)


def set_clip_lens(clip, cam) -> None:
    """Give a movie clip the lens of the calibrated camera ``cam`` (core.cameras.Camera), so that Blender can
    show it undistorted (``clip_user.use_render_undistorted``).

    Blender's Brown-Conrady model is OpenCV's (k1, k2, p1, p2, k3) in a frame whose y axis points up: the
    principal point becomes ``(cx + 0.5, h - 0.5 - cy)`` pixels (OpenCV puts pixel centres at whole numbers)
    and p1 changes sign; the pixel aspect is fy / fx. Rational terms (k4..k6) have no Blender counterpart and
    are left out. Checked against cv2.undistort through the compositor's Movie Distortion node (tests).
    """
    from ..retarget.importer import SENSOR_MM

    w, h = cam.size
    fx, fy = float(cam.K[0, 0]), float(cam.K[1, 1])
    k1, k2, p1, p2, k3 = (list(map(float, cam.dist)) + [0.0] * 5)[:5]
    tc = clip.tracking.camera
    tc.sensor_width = SENSOR_MM
    tc.units = "PIXELS"
    tc.pixel_aspect = max(0.1, fy / fx)
    tc.focal_length_pixels = fx
    tc.principal_point_pixels = (float(cam.K[0, 2]) + 0.5, h - 0.5 - float(cam.K[1, 2]))
    tc.distortion_model = "BROWN"
    tc.brown_k1, tc.brown_k2, tc.brown_k3, tc.brown_k4 = k1, k2, k3, 0.0
    tc.brown_p1, tc.brown_p2 = -p1, p2


def set_background(cam_obj, source, frame_start: int | None = None, camera=None, undistort: bool = True):
    """Show ``source`` (a video, or the images of an image set as a sequence) behind the camera's view.

    The movie clip is loaded (an existing clip of that file is reused) and placed so that scene frame ``f``
    shows video frame ``f`` (frame numbers from 0, as in the tracks) or image number ``f`` of a numbered
    image set; ``frame_start`` overrides the scene frame of the first video frame (a synchronisation shift).
    The image is stretched onto the camera frame, whose aspect is the calibrated image size. With the
    calibrated ``camera`` (core.cameras.Camera) the clip gets its lens (:func:`set_clip_lens`) and, with
    ``undistort``, is shown undistorted. Returns the clip.
    """
    first = _first_file(list(source)) if isinstance(source, (list, tuple)) else (
        None if _is_video(source) else _first_file(source))
    path = first[0] if first else str(source)
    try:
        clip = bpy.data.movieclips.load(path, check_existing=True)
    except RuntimeError as e:
        raise _input_error(f"Blender cannot open this video or image: {e}", path=path) from None
    clip.frame_start = int(frame_start if frame_start is not None else (first[1] if first else 0))
    data = cam_obj.data
    data.show_background_images = True
    bg = next((b for b in data.background_images if b.source == "MOVIE_CLIP"), None) or data.background_images.new()
    bg.source = "MOVIE_CLIP"
    bg.clip = clip
    bg.use_camera_clip = False
    bg.frame_method = "STRETCH"
    bg.alpha = 1.0
    bg.display_depth = "BACK"
    bg.show_background_image = True
    if camera is not None:
        set_clip_lens(clip, camera)
    bg.clip_user.use_render_undistorted = bool(undistort and camera is not None)
    return clip


def calibration_summary(report: dict) -> str:
    """One line per camera (rig RMS, intrinsic RMS, images used) and one per baseline."""
    lines = []
    for name, r in report["cameras"].items():
        rig = f"{r['rms_px']:.3f} px" if r["rms_px"] is not None else "-"
        lines.append(f"{name}: RMS {rig} (intrinsics {r['intrinsic_rms_px']:.3f} px), board in "
                     f"{r['images_used']}/{r['images_searched']} images")
    for k, b in report["baselines_m"].items():
        lines.append(f"baseline {k}: {b * 1000:.1f} mm")
    return "\n".join(lines)


def calibrate_cameras(scene, sources: dict, board, *, out_dir=None, every: int = 1, origin: str = "board",
                      fix_k3: bool = False, shared_intrinsics: bool = False, max_image_error_px: float | None = None,
                      backgrounds: bool = True, undistort: bool = True, collection: str = COLLECTION,
                      progress=None, report=print) -> CalibrateOutcome:
    """Calibrate the cameras (core.calibrate), write the files, put the cameras in ``scene``.

    Parameters
    ----------
    scene : bpy.types.Scene
    sources : dict camera name -> path (str or list of str)
        The board video, image folder, glob pattern or image list of each camera (core.calibrate.collect_views).
    board : core.boards.Board
    out_dir : str or Path, optional
        Folder of ``calibration.toml`` and ``calibration_report.json``; default :func:`source_folder` of the
        first camera.
    every, origin, fix_k3, shared_intrinsics, max_image_error_px : see core.calibrate.calibrate
    backgrounds : bool, show each camera's source behind its view (:func:`set_background`)
    undistort : bool, show the backgrounds with the calibrated lens distortion removed
    collection : str, name of the new collection of the cameras
    progress : callable(fraction), optional; report : callable(str)

    Returns
    -------
    CalibrateOutcome

    Raises
    ------
    core.errors.InputError (CalibrationError for a board that does not match, with the parameter to fix)
        The scene is left as it was; no file is written when the calibration fails.
    """
    from ...core.calibrate import calibrate, write_calibration
    from ..retarget import importer
    from ..common.progress import sub_range

    _require_cv2()
    if not sources:
        raise _input_error("no camera: add one row per camera with its board video or images")
    d = _output_dir(out_dir, sources)
    with _ui_words():
        res = calibrate(sources, board, every=every, origin=origin, fix_k3=fix_k3,
                        shared_intrinsics=shared_intrinsics, max_image_error_px=max_image_error_px,
                        progress=sub_range(progress, 0.0, 0.95))
    toml, rep = d / CALIBRATION_FILE, d / REPORT_FILE
    out = CalibrateOutcome(calibration=str(toml), report_path=str(rep), collection="",
                           rms_px={n: r["rms_px"] for n, r in res.report["cameras"].items()},
                           baselines_m=dict(res.report["baselines_m"]), summary=calibration_summary(res.report))
    with _scene_transaction(scene):
        col = bpy.data.collections.new(collection)
        scene.collection.children.link(col)
        out.collection = col.name
        for cam in res.cameras:
            obj = importer.add_camera(col, cam, f"{col.name}.{cam.name}")
            obj["er_camera"] = cam.name
            src = sources[cam.name]
            obj["er_source"] = str(src if not isinstance(src, (list, tuple)) else src[0])
            if backgrounds:
                set_background(obj, src, camera=cam, undistort=undistort)
            out.cameras.append(obj.name)
        importer.set_scene_camera(scene, bpy.data.objects[out.cameras[0]])
        o = res.report["origin"]
        if o["kind"] == "board":
            scene.frame_current = int(o["frame"])  # the board that defines the floor is in view
        write_calibration(res, toml, report_path=rep)  # last: a file that cannot be written undoes the scene
    if progress is not None:
        progress(1.0)
    for line in out.summary.splitlines():
        report(line)
    report(f"calibration written to {toml} (report {rep.name}); cameras in collection '{out.collection}'")
    return out


# The core's messages name the command line's options; in Blender the same settings have these labels.
_UI_WORDS = (("--cols", "Columns"), ("--rows", "Rows"), ("--square-mm", "Square (mm)"),
             ("--marker-mm", "Marker (mm)"), ("--dictionary", "Dictionary"), ("--legacy", "Legacy Layout"),
             ("--camera NAME PATH", "a camera row"), ("--camera", "a camera row"))


@contextmanager
def _ui_words():
    """Re-raise the core's InputError with the sidebar's labels in place of command-line options."""
    from ...core.errors import InputError

    try:
        yield
    except InputError as e:
        msg = e.message
        for flag, label in _UI_WORDS:
            msg = msg.replace(flag, label)
        if msg == e.message:
            raise
        raise type(e)(msg, path=e.path, where=e.where) from e


def _check_against_calibration(videos: dict, calibration) -> dict:
    """{name: core Camera} of the calibration; raises when a video's camera is not in it or has another size."""
    from ...core.formats import read_calibration
    from ...core.track import video_info

    cams = {c.name: c for c in read_calibration(calibration)}
    for name, v in videos.items():
        if name not in cams:
            raise _input_error(f"camera '{name}' is not in the calibration (cameras: {', '.join(cams)}): name the "
                               "camera rows as in the calibration", path=str(calibration))
        size = video_info(v)["size"]
        if tuple(size) != tuple(cams[name].size):
            raise _input_error(f"the video is {size[0]}x{size[1]} but camera '{name}' was calibrated at "
                               f"{cams[name].size[0]}x{cams[name].size[1]}", path=str(v))
    return cams


def _camera_objects(collection: str) -> dict:
    """{calibration camera name: camera object} of a collection made by :func:`calibrate_cameras`."""
    col = bpy.data.collections.get(collection) if collection else None
    if col is None:
        return {}
    return {o["er_camera"]: o for o in col.objects if o.type == "CAMERA" and "er_camera" in o}


def track_markers(scene, videos: dict, markers=None, *, out_path=None, calibration=None, every: int = 1,
                  fps: float | None = None, sync: bool = False, max_lag: int | None = None,
                  camera_collection: str = "", backgrounds: bool = True, undistort: bool = True,
                  progress=None, report=print) -> TrackOutcome:
    """Track the five markers in every camera's video (core.track), optionally synchronise, write the CSV and
    point the scene's capture (Scene.effector_retarget) at it.

    Parameters
    ----------
    scene : bpy.types.Scene
    videos : dict camera name -> video path
    markers : core.markers.MarkerSet, optional (the defaults of core.markers)
    out_path : str or Path, optional; default ``tracks2d.csv`` next to the first video
    calibration : str, optional
        Calibration the tracks go with: camera names and image sizes are checked against it, and it becomes
        the scene's calibration path.
    every, fps : see core.track.track_videos
    sync : bool, estimate (core.sync.estimate_offsets, reference = the first camera) and apply the offsets
    max_lag : int, optional, frames
    camera_collection : str
        Collection of calibrated cameras (:func:`calibrate_cameras`); with ``backgrounds`` their backgrounds
        become the take videos, each shifted by its synchronisation shift (undistorted with ``undistort`` when
        the calibration is given).
    progress : callable(fraction), optional; report : callable(str)

    Returns
    -------
    TrackOutcome
    """
    from ...core.formats.tracks2d import write_tracks2d_csv
    from ...core.markers import MarkerSet
    from ...core.track import track_videos
    from ..common.progress import sub_range

    _require_cv2()
    if not videos:
        raise _input_error("no video: add one row per camera with its take video")
    for name, v in videos.items():
        if not Path(v).is_file():
            raise _input_error("no such video file", path=str(v), where=f"camera '{name}'")
    markers = markers or MarkerSet()
    calibration = str(calibration) if calibration else ""
    if calibration:
        if not Path(calibration).is_file():
            raise _input_error("the calibration file does not exist: calibrate first or set it in Retarget > "
                               "Capture", path=calibration)
        lenses = _check_against_calibration(videos, calibration)
    else:
        lenses = {}
    out = Path(out_path) if out_path else source_folder(next(iter(videos.values()))) / TRACKS_FILE
    if not out.parent.is_dir():
        raise _input_error("the output folder does not exist", path=str(out.parent))
    with _ui_words():
        tracks = track_videos(videos, markers, every=every, fps=fps, progress=sub_range(progress, 0.0, 0.95))
    blind = [n for n, rate in tracks.meta["detection_rate"].items() if not any(rate.values())]
    if blind:
        from ...core.errors import CaptureError

        raise CaptureError(f"none of the markers {markers.describe()} was found in any frame of camera(s) "
                           f"{', '.join(repr(n) for n in blind)}: check the marker ids and dictionary in "
                           "Retarget > Capture Setup > Marker Tracking", path=str(videos[blind[0]]))
    lines = [f"markers: {markers.describe()}"]
    for name, rate in tracks.meta["detection_rate"].items():
        lines.append(f"{name}: " + ", ".join(f"{e} {100 * rate[e]:.0f} %" for e in EFFECTORS))
    sync_info = {}
    if sync:
        from ...core.sync import apply_offsets, estimate_offsets, format_offsets

        off = estimate_offsets(tracks, 0, max_lag or None)
        lines += format_offsets(off, tracks.cameras[0]).splitlines()
        tracks = apply_offsets(tracks, off)
        sync_info = {n: dict(v) for n, v in tracks.meta["sync"].items()}
    res = TrackOutcome(tracks2d=str(out), calibration=calibration, frames=int(tracks.frames.size),
                       detection_rate=tracks.meta["detection_rate"], sync=sync_info)
    objs = _camera_objects(camera_collection) if backgrounds else {}
    with _scene_transaction(scene, [objs[n] for n in videos if n in objs]):
        if backgrounds:
            for name, v in videos.items():
                if name in objs:
                    set_background(objs[name], v, frame_start=sync_info.get(name, {}).get("shift", 0),
                                   camera=lenses.get(name), undistort=undistort)
                    res.backgrounds.append(objs[name].name)
        write_tracks2d_csv(tracks, out)  # then the settings, which cannot fail (the snapshot does not hold them)
        s = scene.effector_retarget
        s.tracks2d_path = str(out)
        if calibration:
            s.calibration_path = calibration
        s.tracks3d_path = ""  # 3-D tracks would be used instead of calibration + 2-D tracks
    if progress is not None:
        progress(1.0)
    lines.append(f"2-D tracks written to {out} ({res.frames} frames)")
    res.summary = "\n".join(lines)
    for line in lines:
        report(line)
    return res


# ---------------------------------------------------------------------------------------------- operators
def _rows(settings, field_name: str, what: str) -> dict:
    """{camera name: absolute path} of the camera rows (``field_name`` = board_source or video)."""
    out = {}
    for i, row in enumerate(settings.cameras):
        name = row.camera.strip() or f"cam{i + 1}"
        if name in out:
            raise _input_error(f"camera '{name}' is in two rows: give each camera its own name")
        p = getattr(row, field_name)
        if not p and field_name == "video" and _is_video(bpy.path.abspath(row.board_source)):
            p = row.board_source  # one video per camera: the board at the start, then the take
        if not p:
            raise _input_error(f"camera '{name}' has no {what}: set it in Retarget > Capture Setup")
        out[name] = bpy.path.abspath(p)
    if not out:
        raise _input_error("no camera: add one row per camera in Retarget > Capture Setup")
    return out


def _settings(context):
    return context.scene.effector_retarget.capture_setup


def _run(op, context, work):
    from ..retarget.ops import run_guarded

    return run_guarded(op, context, work)


class ER_OT_calibrate_cameras(Operator):
    """Calibrate the cameras from their board videos or images and put them in the scene with the videos behind"""

    bl_idname = "er.calibrate_cameras"
    bl_label = "Calibrate Cameras"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        return _run(self, context, lambda: self._execute(context))

    def _execute(self, context):
        from ..common.progress import wm_progress

        s = _settings(context)
        sources = _rows(s, "board_source", "board video or images")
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
        return _run(self, context, lambda: self._execute(context))

    def _execute(self, context):
        from ...core.markers import MarkerSet
        from ..common.progress import wm_progress

        s = _settings(context)
        er = context.scene.effector_retarget
        videos = _rows(s, "video", "take video")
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
        return _run(self, context, lambda: self._execute(context))

    def _execute(self, context):
        s = _settings(context)
        names = [f.name for f in self.files if f.name]
        d = Path(bpy.path.abspath(self.directory)) if self.directory else None
        if d is None:
            raise _input_error("pick videos or a folder of board images")
        taken = {r.camera for r in s.cameras}
        added = []
        if not names or all(Path(n).suffix.lower() in _image_suffixes() for n in names):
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
        return len(_settings(context).cameras) > 0

    def execute(self, context):
        s = _settings(context)
        i = min(s.active_index, len(s.cameras) - 1)
        s.cameras.remove(i)
        s.active_index = max(0, min(i, len(s.cameras) - 1))
        return {"FINISHED"}


# ---------------------------------------------------------------------------------------------- sidebar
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
        s = _settings(context)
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
        s = _settings(context)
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
        s = _settings(context)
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


PROPERTY_CLASSES = (ER_CaptureCamera, ER_CaptureSetup)
"""Registered by properties.py (before the Scene settings that hold ER_CaptureSetup)."""

CLASSES = (ER_OT_calibrate_cameras, ER_OT_track_markers, ER_OT_capture_camera_add, ER_OT_capture_camera_remove,
           ER_UL_capture_cameras, VIEW3D_PT_er_capture_setup, VIEW3D_PT_er_calibrate, VIEW3D_PT_er_track)
register, unregister = bpy.utils.register_classes_factory(CLASSES)
