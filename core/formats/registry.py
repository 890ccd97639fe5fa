# SPDX-License-Identifier: GPL-3.0-or-later
"""One entry per capture file format, and what every front end asks of them: which reader reads this path, the
file-browser glob and help text per kind, and which files of a take folder are its capture (docs/formats.md).

API (every front end uses these; nothing else should dispatch on file names):

* ``FORMATS``: the registered :class:`Format` entries (``name``, ``kind``, ``label``, ``extensions``,
  ``layout``, ``detect(path)``, ``read``, ``needs``, ``doc``); ``formats(kind)``, ``get_format(name)``.
* ``reader_for(source, kind) -> Format``: the format that reads ``source`` (a path, a list of paths or a
  dict camera -> path); FormatError listing the supported formats otherwise.
* ``kind_of(source) -> str | None``: what a file (or folder, or list of per-camera files) holds, from the formats
  that recognise it (a file chooser's "what did the user pick").
* ``file_glob(kind) -> "*.csv;*.json"``: Blender's ``filter_glob`` for a file browser of that kind.
* ``help_text(kind) -> str``: the supported formats in words (CLI ``--help``, tooltips).
* ``read_calibration(path)``, ``read_tracks2d(source, cameras=None, **options)``, ``read_tracks3d(path)``,
  ``load_capture(calibration=None, tracks2d=None, tracks3d=None, *, bodyparts=None) -> Capture``.
* ``discover_take(folder) -> TakeFiles``: the calibration / 2-D tracks / 3-D tracks found in a take folder.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..data import Capture
from ..errors import CalibrationError, FormatError, InputError, option_ref

KINDS = ("calibration", "tracks2d", "tracks3d")
"""What a capture file holds: a camera calibration, 2-D tracks (pixels, per camera) or 3-D tracks (metres)."""

KIND_LABELS = {"calibration": "calibration", "tracks2d": "2-D tracks", "tracks3d": "3-D tracks"}

SNIFF_BYTES = 65536
"""At most this much of a file is read to recognise its format."""


@dataclass(frozen=True)
class Format:
    """One capture file format.

    Attributes
    ----------
    name : str
        Its id ("anipose-toml", "openpose", ...).
    kind : str, one of KINDS
    label : str
        Its name for people ("OpenPose JSON folders").
    extensions : tuple of str
        File name endings, lower case with the dot (empty for a folder format).
    layout : str
        "file" (one file holds the take), "file per camera" (one file per camera: several paths, or a folder
        holding them) or "folder per camera" (a folder per camera, or a folder of such folders).
    detect : callable(Path) -> bool
        A cheap recognition from the name and at most SNIFF_BYTES of content (never a full parse).
    read : callable
        ``read(source, cameras=None, **options)`` -> list of Camera, Tracks2D or Tracks3D.
    fallback : bool
        Reads files of its extensions that no format recognised (so that its reader names the problem).
    needs : str
        What else reading it takes, in words ("" = nothing).
    doc : str
        One sentence: what the format is and where it comes from.
    """

    name: str
    kind: str
    label: str
    extensions: tuple
    layout: str
    detect: Callable
    read: Callable
    fallback: bool = False
    needs: str = ""
    doc: str = ""

    def claims(self, path: Path) -> bool:
        """True when the path has one of this format's extensions (folders: never)."""
        return path.suffix.lower() in self.extensions and not path.is_dir()


# -- sniffing ---------------------------------------------------------------------------------------------------

def _head(path: Path) -> str:
    """The first SNIFF_BYTES of a file as text ('' when unreadable or a folder)."""
    try:
        with open(path, "rb") as fh:
            return fh.read(SNIFF_BYTES).decode("utf-8-sig", errors="replace")
    except OSError:
        return ""


def _first_line(text: str) -> str:
    """The first line that is neither blank nor a ``#`` comment, lower case."""
    for line in text.splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            return line.strip().lower()
    return ""


def _csv_cells(text: str) -> list:
    return [c.strip().strip('"') for c in _first_line(text).split(",")]


def _is_file(path: Path, *suffixes: str) -> bool:
    return path.is_file() and path.suffix.lower() in suffixes


def _detect_caliscope(path: Path) -> bool:
    from .caliscope import looks_like_caliscope

    return path.is_file() and path.suffix.lower() in (".toml", "") and looks_like_caliscope(_head(path))


def _detect_toml(path: Path) -> bool:
    if not path.is_file():
        return False
    if path.suffix.lower() == ".toml":
        return True
    head = _head(path)
    return bool(re.search(r"^\s*\[[^\]]+\]", head, re.M) and re.search(r"^\s*matrix\s*=", head, re.M))


def _detect_opencv(path: Path) -> bool:
    if not path.is_file():
        return False
    head = _head(path).lstrip()
    return head[:64].startswith(("%YAML", "<?xml", "<opencv_storage")) or (
        head.startswith("{") and '"opencv-matrix"' in head)


def _detect_tracks2d_csv(path: Path) -> bool:
    return _is_file(path, ".csv") and {"frame", "camera", "effector", "x", "y"} <= set(_csv_cells(_head(path)))


def _detect_dlc(path: Path) -> bool:
    return _is_file(path, ".csv") and _first_line(_head(path)).startswith("scorer")


_MEDIAPIPE_CELL = re.compile(r"^(landmark_?\d+_?[xy]|[xy]_?\d+|nose_[xy]|left_wrist_[xy])$")


def _detect_mediapipe(path: Path) -> bool:
    if _is_file(path, ".csv"):
        cells = set(_csv_cells(_head(path)))
        long_form = bool(cells & {"landmark", "landmark_index", "landmark_id"}) and {"x", "y"} <= cells
        return long_form or any(_MEDIAPIPE_CELL.match(c) for c in cells)
    if _is_file(path, ".json"):
        head = _head(path)
        return bool(re.search(r'"(pose_landmarks|landmarks|landmark|visibility)"', head)) and '"people"' not in head
    return False


def _openpose_frame_files(folder: Path) -> bool:
    """A folder holding OpenPose per-frame JSON files (``*_keypoints.json`` or JSON with ``"people"``)."""
    try:
        jsons = [q for q in folder.iterdir() if q.suffix.lower() == ".json"]
    except OSError:
        return False
    return bool(jsons) and (any(q.name.endswith("_keypoints.json") for q in jsons) or '"people"' in _head(jsons[0]))


def _detect_openpose(path: Path) -> bool:
    if not path.is_dir():
        return False
    if _openpose_frame_files(path):
        return True
    return any(q.is_dir() and _openpose_frame_files(q) for q in path.iterdir())


def _detect_tracks3d_csv(path: Path) -> bool:
    cells = set(_csv_cells(_head(path))) if _is_file(path, ".csv") else set()
    return {"frame", "headx", "heady", "headz"} <= cells


def _detect_trc(path: Path) -> bool:
    return _is_file(path, ".trc") or (path.is_file() and _head(path).startswith("PathFileType"))


# -- readers with one signature ------------------------------------------------------------------------------

def _read_caliscope(path, cameras=None, **_):
    from .caliscope import read_calibration_caliscope

    return read_calibration_caliscope(path)


def _read_toml(path, cameras=None, **_):
    from .calibration import read_calibration_toml

    return read_calibration_toml(path)


def _read_opencv(path, cameras=None, **_):
    from .calibration import read_calibration_opencv

    return read_calibration_opencv(path)


def _read_tracks2d_csv(path, cameras=None, **_):
    from .tracks2d import read_tracks2d_csv

    return read_tracks2d_csv(_single(path, "the 2-D tracks CSV"), None if cameras is None else [c.name for c in cameras])


def _read_openpose(source, cameras=None, layout="auto", head="keypoint", fps=None, progress=None, **_):
    from .openpose import read_openpose

    if isinstance(source, (str, Path)):
        p = Path(source)
        source = [p] if _openpose_frame_files(p) else sorted(q for q in p.iterdir() if q.is_dir()
                                                             and _openpose_frame_files(q))
    return read_openpose(source, cameras, layout=layout, head=head, fps=fps, progress=progress)


def _read_mediapipe(source, cameras=None, fps=None, **_):
    from .mediapipe import read_mediapipe

    if cameras is None:
        raise InputError("MediaPipe coordinates are normalised to the image: the calibration's cameras are needed "
                         f"for the image size ({option_ref('calibration')})", option="calibration")
    files = _per_camera(source, cameras, _mediapipe_label)
    sizes = {c.name: c.size for c in cameras}
    return read_mediapipe(files, sizes, fps=fps)


def _read_dlc(source, cameras=None, bodyparts=None, individual=None, min_likelihood=0.0, fps=None, **_):
    from .dlc import read_dlc

    return read_dlc(_per_camera(source, cameras, _dlc_label), mapping=bodyparts_mapping(bodyparts),
                    individual=individual, min_likelihood=min_likelihood, fps=fps)


def _read_tracks3d_csv(path, cameras=None, **_):
    from .tracks3d import read_tracks3d_csv

    return read_tracks3d_csv(_single(path, "the 3-D tracks CSV"))


def _read_trc(path, cameras=None, **_):
    from .tracks3d import read_trc

    return read_trc(_single(path, "the TRC file"))


def _single(source, what: str) -> Path:
    if isinstance(source, (str, Path)):
        return Path(source)
    raise InputError(f"{what} is one file, got {len(source)} paths")


def _mediapipe_label(path: Path) -> str:
    return path.stem


def _dlc_label(path: Path) -> str:
    """A DeepLabCut output is named ``<video stem>DLC_<network>...``: the camera is the video stem."""
    return re.split(r"DLC_", path.stem, maxsplit=1)[0] or path.stem


def _per_camera(source, cameras, label) -> dict:
    """One file per camera -> ``{camera name: path}`` in calibration order (names matched as for OpenPose
    folders: equal, equal ignoring case and separators, or the same last number)."""
    from .openpose import camera_folders

    if isinstance(source, dict):
        pairs = camera_folders({k: Path(v) for k, v in source.items()}, cameras)
        return {name: path for name, path in pairs}
    paths = [Path(source)] if isinstance(source, (str, Path)) else [Path(s) for s in source]
    if len(paths) == 1 and paths[0].is_dir():
        paths = sorted(q for q in paths[0].iterdir() if q.is_file() and q.suffix.lower() in (".csv", ".json"))
    by_label = {}
    for p in paths:
        key = Path(label(p))
        if key in by_label:
            raise InputError(f"two files for one camera ({label(p)!r}): {by_label[key]} and {p}")
        by_label[key] = p
    pairs = camera_folders(list(by_label), cameras)
    return {name: by_label[key] for name, key in pairs}


def bodyparts_mapping(bodyparts):
    """A body-part mapping as given (a dict, a ``"Head=nose,LeftHand=l_wrist"`` string, or the path of a JSON
    file holding ``{effector: body part or [body parts averaged]}``) -> what core.formats.dlc.read_dlc takes."""
    if isinstance(bodyparts, (str, Path)) and str(bodyparts).lower().endswith(".json"):
        from ..fileio import load_json

        doc = load_json(bodyparts, error=InputError)
        if not isinstance(doc, dict):
            raise InputError("expected a JSON object {effector: body part, ...}", path=str(bodyparts),
                             option="bodyparts")
        return doc
    return bodyparts


# -- the registry ---------------------------------------------------------------------------------------------

FORMATS = (
    Format("caliscope", "calibration", "caliscope config.toml", (".toml",), "file", _detect_caliscope,
           _read_caliscope, doc="caliscope's project file: its [cam_N] tables (rotation a 3x3 matrix or a Rodrigues "
           "vector), every other table ignored"),
    Format("anipose-toml", "calibration", "anipose / Pose2Sim TOML", (".toml",), "file", _detect_toml, _read_toml,
           fallback=True, doc="one table per camera with size, matrix, distortions, rotation, translation "
           "(anipose, Pose2Sim, core.capture.calibrate)"),
    Format("opencv", "calibration", "OpenCV stereo YAML / XML / JSON", (".yml", ".yaml", ".xml", ".json"), "file",
           _detect_opencv, _read_opencv, fallback=True,
           doc="cv2.FileStorage after cv2.stereoCalibrate: K1, D1, K2, D2, R, T and the image size"),
    Format("deeplabcut", "tracks2d", "DeepLabCut CSV", (".csv",), "file per camera", _detect_dlc, _read_dlc,
           needs="the body parts of the five effectors: common DLC / COCO names are recognised (head or nose, "
           "left_wrist, left_ankle, ...), else a mapping (option bodyparts)",
           doc="DeepLabCut's per-video CSV (scorer / bodyparts / coords header rows), one per camera"),
    Format("mediapipe", "tracks2d", "MediaPipe Pose CSV / JSON", (".csv", ".json"), "file per camera",
           _detect_mediapipe, _read_mediapipe, needs="the calibration (each camera's image size)",
           doc="MediaPipe Pose's 33 landmarks in normalised image coordinates, one file per camera"),
    Format("tracks2d-csv", "tracks2d", "2-D tracks CSV", (".csv",), "file", _detect_tracks2d_csv,
           _read_tracks2d_csv, fallback=True,
           doc="frame,camera,effector,x,y[,confidence], every camera in one file (core.capture.track, "
           "python -m core sample)"),
    Format("openpose", "tracks2d", "OpenPose JSON folders", (), "folder per camera", _detect_openpose,
           _read_openpose, doc="one folder of per-frame *_keypoints.json per camera (BODY_25, BODY_25B, COCO), or "
           "a folder of such folders"),
    Format("tracks3d-csv", "tracks3d", "3-D tracks CSV", (".csv",), "file", _detect_tracks3d_csv,
           _read_tracks3d_csv, fallback=True, doc="frame, HeadX .. RightFootZ in metres (the paper's layout)"),
    Format("trc", "tracks3d", "OpenSim TRC", (".trc",), "file", _detect_trc, _read_trc, fallback=True,
           doc="OpenSim / Pose2Sim marker file (the effector markers by name)"),
)
"""Every capture format, in the order they are tried (specific recognitions first)."""


def formats(kind: str | None = None) -> tuple:
    """The registered formats of ``kind`` (all when None), in the order they are tried."""
    if kind is not None and kind not in KINDS:
        raise InputError(f"unknown kind {kind!r} (kinds: {', '.join(KINDS)})")
    return tuple(f for f in FORMATS if kind is None or f.kind == kind)


def get_format(name: str) -> Format:
    """The format named ``name``."""
    for f in FORMATS:
        if f.name == name:
            return f
    raise InputError(f"unknown format {name!r} (formats: {', '.join(f.name for f in FORMATS)})")


def help_text(kind: str) -> str:
    """The supported formats of ``kind`` in words: ``"anipose / Pose2Sim TOML (.toml), ..."``."""
    parts = []
    for f in formats(kind):
        where = ", ".join(f.extensions) if f.extensions else "folders"
        parts.append(f"{f.label} ({where}{'; ' + f.layout if f.layout != 'file' else ''})")
    return "; ".join(parts)


def file_glob(kind: str | None = None) -> str:
    """A file browser's filter for ``kind`` (every kind when None): ``"*.csv;*.json"`` (Blender's ``filter_glob``)."""
    exts = dict.fromkeys(e for f in formats(kind) for e in f.extensions)
    return ";".join(f"*{e}" for e in exts)


def _error(kind: str):
    return CalibrationError if kind == "calibration" else FormatError


def _paths(source) -> list:
    if isinstance(source, (str, Path)):
        return [Path(source)]
    if isinstance(source, dict):
        return [Path(v) for v in source.values()]
    return [Path(s) for s in source]


def reader_for(source, kind: str) -> Format:
    """The format that reads ``source`` (a path; for 2-D tracks also a list or a dict camera -> path).

    A format that recognises every path (``detect``) wins, in FORMATS order; else the fallback format of the
    paths' extension (its reader then names what is wrong). A folder of per-camera files reads as their format.

    Raises
    ------
    FormatError (CalibrationError for a calibration)
        The path does not exist, or no format of ``kind`` reads it (the message lists the supported ones).
    """
    paths = _paths(source)
    if not paths:
        raise InputError(f"no {KIND_LABELS[kind]} given")
    for p in paths:
        if not p.exists():
            raise _error(kind)("no such file or folder", path=str(p))
    cands = formats(kind)
    for f in cands:
        if all(f.detect(p) for p in paths):
            return f
    if kind == "tracks2d" and len(paths) == 1 and paths[0].is_dir():
        inner = [q for q in paths[0].iterdir() if q.is_file()]
        for f in cands:
            if f.layout == "file per camera" and sum(f.detect(q) for q in inner) >= 1:
                return f
    for f in cands:
        if f.fallback and all(f.claims(p) for p in paths):
            return f
    what = "folder" if paths[0].is_dir() else f"format {paths[0].suffix or '(no extension)'!r}"
    raise _error(kind)(f"unknown {KIND_LABELS[kind]} {what}: expected {help_text(kind)}", path=str(paths[0]))


def kind_of(source) -> str | None:
    """What ``source`` holds (one of KINDS), from the formats that recognise its content (``detect``, never the
    extension alone); None when none does or a path does not exist.

    ``source``: a path (a folder of per-camera files or OpenPose folders reads as 2-D tracks), a list of paths
    (one per camera) or a dict camera -> path."""
    paths = _paths(source)
    if not paths or not all(p.exists() for p in paths):
        return None
    for f in FORMATS:
        if all(f.detect(p) for p in paths):
            return f.kind
    if len(paths) == 1 and paths[0].is_dir():
        try:
            reader_for(paths[0], "tracks2d")
        except InputError:
            return None
        return "tracks2d"
    return None


# -- readers every front end uses -----------------------------------------------------------------------------

def read_calibration(path):
    """Read a calibration file in any registered format and check that the rig can triangulate.

    Returns
    -------
    list of core.cameras.Camera, in file order, world -> camera, metres.
    """
    return reader_for(path, "calibration").read(path)


def read_tracks2d(source, cameras=None, **options):
    """Read 2-D tracks in any registered format.

    Parameters
    ----------
    source : path, list of paths, or dict camera name -> path
        A 2-D tracks CSV; OpenPose folders (one per camera, or a folder of them); MediaPipe or DeepLabCut
        files (one per camera, or a folder of them), matched to the calibration's cameras by name.
    cameras : list of core.cameras.Camera, optional
        The calibration: camera names are checked against it; OpenPose chooses the actor by multi-view
        agreement; MediaPipe takes the image sizes from it (required there).
    **options
        Read by the formats they concern: ``layout``, ``head``, ``fps``, ``progress`` (OpenPose),
        ``bodyparts``, ``individual``, ``min_likelihood`` (DeepLabCut), ``fps`` (MediaPipe, DeepLabCut).

    Returns
    -------
    core.data.Tracks2D
    """
    return reader_for(source, "tracks2d").read(source, cameras, **options)


def read_tracks3d(path):
    """Read 3-D tracks in any registered format (3-D tracks CSV, OpenSim TRC).

    Returns
    -------
    core.data.Tracks3D
    """
    return reader_for(path, "tracks3d").read(path)


def load_capture(calibration=None, tracks2d=None, tracks3d=None, *, bodyparts=None) -> Capture:
    """Read a capture: a calibration and 2-D tracks, or 3-D tracks (any registered format).

    Parameters
    ----------
    calibration : path, optional
    tracks2d : path, list of paths or dict camera -> path, optional
    tracks3d : path, optional
    bodyparts : dict, str or path, optional
        DeepLabCut only: the body part(s) of each effector (see :func:`bodyparts_mapping`); default: common
        DLC / COCO names (core.formats.dlc.DEFAULT_BODYPARTS).

    Returns
    -------
    core.data.Capture
    """
    if tracks3d is not None:
        if tracks2d is not None:
            raise InputError(f"give either 3-D tracks ({option_ref('tracks3d')}) or a calibration + 2-D tracks, "
                             "not both", option="tracks3d")
        t3 = read_tracks3d(tracks3d)
        return Capture(tracks3d=t3, fps=t3.fps, sources={"tracks3d": str(tracks3d)})
    if calibration is None or tracks2d is None:
        raise InputError(f"a capture needs {option_ref('calibration')} and {option_ref('tracks2d')} (or "
                         f"{option_ref('tracks3d')})", option="calibration" if calibration is None else "tracks2d")
    cams = read_calibration(calibration)
    # OpenPose: the Head effector is the mean of nose, eyes and ears, the head centre the body model means
    # (BODY_25B's own "Head" keypoint is the top of the head, ~10 cm higher); the other readers ignore the option
    t2 = read_tracks2d(tracks2d, cameras=cams, head="face", bodyparts=bodyparts)
    return Capture(cameras=cams, tracks2d=t2, fps=t2.fps,
                   sources={"calibration": str(calibration), "tracks2d": str(tracks2d)})


# -- take folders ----------------------------------------------------------------------------------------------

CALIBRATION_NAMES = ("calibration.toml", "calibration.yaml", "calibration.yml", "calibration.xml", "config.toml")
"""Names a take folder's calibration goes by (first found wins), before any other calibration file."""
TRACKS2D_NAMES = ("tracks2d.csv", "tracks2d")
"""Names of a take folder's 2-D tracks (a file or a folder), before any other 2-D tracks."""
TRACKS3D_NAMES = ("tracks3d.csv", "tracks3d.trc")
"""Names of a take folder's 3-D tracks, before any other 3-D tracks file."""


@dataclass(frozen=True)
class TakeFiles:
    """The capture files of one take folder (absolute paths, None when absent).

    ``tracks2d`` is a path, or a list of paths (one per camera). ``problem`` says why the folder is not a take
    (None when it is)."""

    folder: str
    calibration: str | None = None
    tracks2d: str | list | None = None
    tracks3d: str | None = None
    formats: tuple = ()
    problem: str | None = None

    def as_dict(self) -> dict:
        """``{"calibration", "tracks2d", "tracks3d"}``: the arguments of :func:`load_capture`."""
        return {"calibration": self.calibration, "tracks2d": self.tracks2d, "tracks3d": self.tracks3d}


def _found(folder: Path, names: tuple, kind: str) -> Path | None:
    for n in names:
        p = folder / n
        if p.exists():
            return p
    hits = []
    for q in sorted(folder.iterdir()):
        if q.name.startswith("."):
            continue
        if any(f.detect(q) for f in formats(kind)):
            hits.append(q)
    return hits[0] if len(hits) == 1 else None


def discover_take(folder) -> TakeFiles:
    """The capture in a take folder: a calibration + 2-D tracks, or 3-D tracks.

    Known names first (``calibration.toml|yaml|yml|xml`` or caliscope's ``config.toml``; ``tracks2d.csv`` or a
    ``tracks2d/`` folder; ``tracks3d.csv`` / ``tracks3d.trc``), else the one file (or folder) of that kind the
    formats recognise; 2-D tracks may also be one file per camera (MediaPipe, DeepLabCut) or OpenPose folders
    directly in the take folder. Nothing found -> ``problem`` says what is missing.
    """
    d = Path(folder)
    if not d.is_dir():
        return TakeFiles(str(d), problem=f"{d}: the take folder does not exist")
    cal = _found(d, CALIBRATION_NAMES, "calibration")
    t2 = _found(d, TRACKS2D_NAMES, "tracks2d")
    if cal is not None and t2 is None:
        t2 = _per_camera_files(d, exclude={cal})
    t3 = _found(d, TRACKS3D_NAMES, "tracks3d")
    if cal is not None and t2 is not None:
        t2s = [str(p.resolve()) for p in t2] if isinstance(t2, list) else str(t2.resolve())
        return TakeFiles(str(d), calibration=str(cal.resolve()), tracks2d=t2s,
                         formats=(reader_for(cal, "calibration").name, reader_for(t2, "tracks2d").name))
    if t3 is not None:
        return TakeFiles(str(d), tracks3d=str(t3.resolve()), formats=(reader_for(t3, "tracks3d").name,))
    return TakeFiles(str(d), problem=f"{d}: no calibration + 2-D tracks and no 3-D tracks in it (formats: "
                                     f"calibration {help_text('calibration')}; 2-D tracks {help_text('tracks2d')}; "
                                     f"3-D tracks {help_text('tracks3d')})")


def _per_camera_files(folder: Path, exclude: set) -> list | Path | None:
    """2-D tracks spread over the take folder itself: per-camera files of one format, or OpenPose folders."""
    items = [q for q in sorted(folder.iterdir()) if q not in exclude and not q.name.startswith(".")]
    for f in formats("tracks2d"):
        if f.layout == "file per camera":
            hits = [q for q in items if q.is_file() and f.detect(q)]
            if len(hits) >= 2:
                return hits
    dirs = [q for q in items if q.is_dir() and _openpose_frame_files(q)]
    return dirs if len(dirs) >= 2 else None
