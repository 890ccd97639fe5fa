# SPDX-License-Identifier: GPL-3.0-or-later
"""Capture Setup's work: calibrate the cameras and track the effector markers from the videos (core front end)."""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import bpy

from ...core.names import EFFECTORS

# Defaults of the core, kept here as plain values so that registering imports neither numpy nor cv2
# (a test checks them against core.capture.markers and core.capture.boards).
MARKER_DICTIONARY = "DICT_4X4_50"
"""core.capture.markers.DEFAULT_DICTIONARY."""
MARKER_IDS = (0, 1, 2, 3, 4)
"""core.capture.markers.DEFAULT_IDS: Head, LeftHand, RightHand, LeftFoot, RightFoot."""
BOARD_DICTIONARY = "DICT_5X5_100"
"""The ChArUco default of ``python -m core calibrate`` (another family than the markers')."""
DICTIONARIES = tuple(
    [f"DICT_{n}X{n}_{k}" for n in (4, 5, 6, 7) for k in (50, 100, 250, 1000)]
    + ["DICT_ARUCO_ORIGINAL", "DICT_APRILTAG_16h5", "DICT_APRILTAG_25h9", "DICT_APRILTAG_36h10",
       "DICT_APRILTAG_36h11"])
"""Predefined ArUco dictionaries offered in the UI (all of them are in core.capture.boards.dictionary_names())."""

CALIBRATION_FILE = "calibration.toml"
REPORT_FILE = "calibration_report.json"
TRACKS_FILE = "tracks2d.csv"
COLLECTION = "Calibrated Cameras"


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


def input_error(message: str, **kw):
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
        raise input_error("the output folder does not exist", path=str(d))
    return d


def is_video(path) -> bool:
    """An existing file that is not an image (as core.capture.calibrate.list_images decides)."""
    from ...core.capture.calibrate import IMAGE_SUFFIXES

    p = Path(str(path))
    return p.is_file() and p.suffix.lower() not in IMAGE_SUFFIXES


def image_suffixes() -> tuple:
    from ...core.capture.calibrate import IMAGE_SUFFIXES

    return IMAGE_SUFFIXES


def make_board(kind: str, cols: int, rows: int, square_mm: float, marker_mm: float = 0.0,
               dictionary: str = BOARD_DICTIONARY, legacy: bool = False):
    """core.capture.boards.Board from the UI's units (millimetres)."""
    from ...core.capture.boards import Board

    return Board(kind, int(cols), int(rows), float(square_mm) / 1000.0,
                 float(marker_mm) / 1000.0 if kind == "charuco" else 0.0, dictionary, bool(legacy))


def _require_cv2() -> None:
    try:
        import cv2  # noqa: F401
    except ImportError:
        raise input_error("OpenCV (cv2) is not available in this Blender's Python: install the extension build "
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
    from ...core.capture.calibrate import list_images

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
    from ..common.cameras import SENSOR_MM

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
        None if is_video(source) else _first_file(source))
    path = first[0] if first else str(source)
    try:
        clip = bpy.data.movieclips.load(path, check_existing=True)
    except RuntimeError as e:
        raise input_error(f"Blender cannot open this video or image: {e}", path=path) from None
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
    """Calibrate the cameras (core.capture.calibrate), write the files, put the cameras in ``scene``.

    Parameters
    ----------
    scene : bpy.types.Scene
    sources : dict camera name -> path (str or list of str)
        The board video, image folder, glob pattern or image list of each camera (core.capture.calibrate.collect_views).
    board : core.capture.boards.Board
    out_dir : str or Path, optional
        Folder of ``calibration.toml`` and ``calibration_report.json``; default :func:`source_folder` of the
        first camera.
    every, origin, fix_k3, shared_intrinsics, max_image_error_px : see core.capture.calibrate.calibrate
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
    from ...core.capture.calibrate import calibrate, write_calibration
    from ..common import cameras
    from ..common.progress import sub_range

    _require_cv2()
    if not sources:
        raise input_error("no camera: add one row per camera with its board video or images")
    d = _output_dir(out_dir, sources)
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
            obj = cameras.add_camera(col, cam, f"{col.name}.{cam.name}")
            obj["er_camera"] = cam.name
            src = sources[cam.name]
            obj["er_source"] = str(src if not isinstance(src, (list, tuple)) else src[0])
            if backgrounds:
                set_background(obj, src, camera=cam, undistort=undistort)
            out.cameras.append(obj.name)
        cameras.set_scene_camera(scene, bpy.data.objects[out.cameras[0]])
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


def _check_against_calibration(videos: dict, calibration) -> dict:
    """{name: core Camera} of the calibration; raises when a video's camera is not in it or has another size."""
    from ...core.formats import read_calibration
    from ...core.capture.track import video_info

    cams = {c.name: c for c in read_calibration(calibration)}
    for name, v in videos.items():
        if name not in cams:
            raise input_error(f"camera '{name}' is not in the calibration (cameras: {', '.join(cams)}): name the "
                               "camera rows as in the calibration", path=str(calibration))
        size = video_info(v)["size"]
        if tuple(size) != tuple(cams[name].size):
            raise input_error(f"the video is {size[0]}x{size[1]} but camera '{name}' was calibrated at "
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
    """Track the five markers in every camera's video (core.capture.track), optionally synchronise, write the CSV and
    point the scene's capture (Scene.effector_retarget) at it.

    Parameters
    ----------
    scene : bpy.types.Scene
    videos : dict camera name -> video path
    markers : core.capture.markers.MarkerSet, optional (the defaults of core.capture.markers)
    out_path : str or Path, optional; default ``tracks2d.csv`` next to the first video
    calibration : str, optional
        Calibration the tracks go with: camera names and image sizes are checked against it, and it becomes
        the scene's calibration path.
    every, fps : see core.capture.track.track_videos
    sync : bool, estimate (core.capture.sync.estimate_offsets, reference = the first camera) and apply the offsets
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
    from ...core.capture.markers import MarkerSet
    from ...core.capture.track import track_videos
    from ..common.progress import sub_range

    _require_cv2()
    if not videos:
        raise input_error("no video: add one row per camera with its take video")
    for name, v in videos.items():
        if not Path(v).is_file():
            raise input_error("no such video file", path=str(v), where=f"camera '{name}'")
    markers = markers or MarkerSet()
    calibration = str(calibration) if calibration else ""
    if calibration:
        if not Path(calibration).is_file():
            raise input_error("the calibration file does not exist: calibrate first or set it in Retarget > "
                               "Capture", path=calibration)
        lenses = _check_against_calibration(videos, calibration)
    else:
        lenses = {}
    out = Path(out_path) if out_path else source_folder(next(iter(videos.values()))) / TRACKS_FILE
    if not out.parent.is_dir():
        raise input_error("the output folder does not exist", path=str(out.parent))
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
        from ...core.capture.sync import apply_offsets, estimate_offsets, format_offsets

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
