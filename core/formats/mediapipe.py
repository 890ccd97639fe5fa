# SPDX-License-Identifier: GPL-3.0-or-later
"""MediaPipe Pose landmarks (33 per frame, normalised image coordinates) as CSV or JSON -> Tracks2D."""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path

import numpy as np

from ..data import Tracks2D
from ..errors import FormatError, InputError
from ..names import EFFECTORS
from ..fileio import MAX_FRAME, MAX_PIXELS, canonical, check_magnitude, load_json, read_text

LANDMARKS = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye", "right_eye_outer",
    "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder", "right_shoulder", "left_elbow",
    "right_elbow", "left_wrist", "right_wrist", "left_pinky", "right_pinky", "left_index", "right_index",
    "left_thumb", "right_thumb", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
    "left_heel", "right_heel", "left_foot_index", "right_foot_index",
)
"""The 33 MediaPipe Pose landmarks in index order (``mediapipe.solutions.pose.PoseLandmark``)."""

EFFECTOR_LANDMARKS = {"Head": (0, 7, 8), "LeftHand": (15,), "RightHand": (16,), "LeftFoot": (27,),
                      "RightFoot": (28,)}
"""Landmarks of each effector: the Head is the mean of the nose and both ears (the ears bracket the
head's centre from the sides, the nose pulls it forward a little, as the OpenPose BODY_25 head does);
the hands are the wrists, the feet the ankles. A Head landmark that is missing or has zero visibility is
left out of the mean."""

_INDEX_COLS = ("landmark", "landmark_index", "landmark_id", "id", "index", "idx", "joint", "keypoint", "name")
_FRAME_COLS = ("frame", "frame_index", "frame_idx", "frame_number", "frame_no", "image", "index_frame")


def _frame_array(frames: list, path) -> np.ndarray:
    """Frame numbers -> int64 array; beyond +-MAX_FRAME -> FormatError (not an OverflowError)."""
    big = [f for f in frames if abs(f) > MAX_FRAME]
    if big:
        raise FormatError(f"frame number {big[0]:g} is out of range (at most {MAX_FRAME:g})", path=str(path))
    return np.array(frames, dtype=np.int64)


def _effectors(xyv: np.ndarray, w: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(F, 33, 3) normalised x, y, visibility -> points (F, 5, 2) pixels, confidence (F, 5)."""
    F = xyv.shape[0]
    pts = np.full((F, 5, 2), np.nan)
    conf = np.zeros((F, 5))
    for k, e in enumerate(EFFECTORS):
        sel = xyv[:, EFFECTOR_LANDMARKS[e]]                        # (F, n, 3)
        ok = np.all(np.isfinite(sel[..., :2]), axis=-1) & (np.nan_to_num(sel[..., 2], nan=1.0) > 0)
        n = ok.sum(1)
        with np.errstate(invalid="ignore"):
            mean = np.where(ok[..., None], sel[..., :2], 0.0).sum(1) / n[:, None]
            vis = np.where(ok, np.nan_to_num(sel[..., 2], nan=1.0), 0.0).sum(1) / np.maximum(n, 1)
        has = n > 0
        pts[has, k, 0] = mean[has, 0] * w
        pts[has, k, 1] = mean[has, 1] * h
        conf[has, k] = np.clip(vis[has], 0.0, 1.0)
    return pts, conf


def _landmark_index(value: str, path, lineno: int) -> int:
    s = str(value).strip()
    try:
        i = int(float(s))
    except ValueError:
        key = canonical(s.split(".")[-1])   # "PoseLandmark.LEFT_WRIST" -> "leftwrist"
        names = {canonical(n): k for k, n in enumerate(LANDMARKS)}
        if key not in names:
            raise FormatError(f"unknown landmark {s!r} (MediaPipe Pose has 33: nose, left_eye_inner, ...)",
                              path=str(path), where=f"line {lineno}") from None
        return names[key]
    if not 0 <= i < len(LANDMARKS):
        raise FormatError(f"landmark index {i} is out of range 0..32", path=str(path), where=f"line {lineno}")
    return i


def _wide_columns(cols: list) -> dict | None:
    """{(landmark, 'x'|'y'|'v'): column} for the wide layout (one row per frame), or None."""
    names = {canonical(n): k for k, n in enumerate(LANDMARKS)}
    out = {}
    nums = []
    for j, c in enumerate(cols):
        cc = c.strip().lower()
        m = re.fullmatch(r"(?:landmark_?)?(\d+)_?(x|y|z|v|vis|visibility|presence)", cc) or \
            re.fullmatch(r"(x|y|z|v|vis|visibility|presence)_?(\d+)", cc)
        if m:
            a, b = m.groups()
            num, ax = (int(a), b) if a.isdigit() else (int(b), a)
            nums.append(num)
            out[(num, ax[0])] = j
            continue
        m = re.fullmatch(r"(.+?)_(x|y|z|v|vis|visibility|presence)", cc)
        if m and canonical(m.group(1)) in names:
            out[(names[canonical(m.group(1))], m.group(2)[0])] = j
    if not out:
        return None
    if nums and min(nums) == 1 and max(nums) >= 33 and 0 not in nums:   # x1..x33: one-based
        out = {(k - 1 if isinstance(k, int) else k, a): j for (k, a), j in out.items()}
    return {(k, a): j for (k, a), j in out.items() if 0 <= k < 33 and a in "xyv"}


def read_mediapipe_csv(path, image_size) -> tuple[np.ndarray, np.ndarray]:
    """A MediaPipe Pose CSV -> frame numbers (F,) and (F, 33, 3) normalised x, y, visibility.

    Two layouts are read. Long: one row per (frame, landmark) with columns ``frame``, a landmark column
    (``landmark``, ``landmark_index``, ``id``, ``index`` or ``name``: an index 0..32 or a name such as
    ``left_wrist`` / ``LEFT_WRIST``), ``x``, ``y`` (normalised [0, 1]), optional ``z``, ``visibility``.
    Wide: one row per frame with ``frame`` (optional: else the row number) and columns per landmark:
    ``x_0, y_0, visibility_0`` (or ``x0``, ``landmark_0_x``; ``x1..x33`` are read as one-based) or by
    name ``nose_x, nose_y, nose_visibility``. A missing visibility counts as 1.
    """
    p = Path(path)
    text = read_text(p)
    rows = [r for r in csv.reader(io.StringIO(text)) if r and any(s.strip() for s in r)]
    if not rows:
        raise FormatError("empty file: expected a header such as frame,landmark,x,y,z,visibility", path=str(p))
    cols = [c.strip().lower() for c in rows[0]]
    body = rows[1:]
    fcol = next((cols.index(c) for c in _FRAME_COLS if c in cols), None)
    icol = next((cols.index(c) for c in _INDEX_COLS if c in cols), None)

    def num(r, j, lineno, what):
        s = r[j].strip() if j < len(r) else ""
        if s == "" or s.lower() == "nan":
            return np.nan
        try:
            return float(s)
        except ValueError:
            raise FormatError(f"{what} is not a number: got {s!r}", path=str(p), where=f"line {lineno}") from None

    if icol is not None and "x" in cols and "y" in cols:
        if fcol is None:
            raise FormatError("a landmark-per-row CSV needs a frame column (frame, landmark, x, y[, z, visibility])",
                              path=str(p), where="line 1")
        jx, jy = cols.index("x"), cols.index("y")
        jv = cols.index("visibility") if "visibility" in cols else None
        recs = {}
        for n, r in enumerate(body, start=2):
            f = num(r, fcol, n, "frame")
            if not np.isfinite(f) or f != int(f):
                raise FormatError(f"frame must be a whole number, got {r[fcol]!r}", path=str(p), where=f"line {n}")
            i = _landmark_index(r[icol], p, n)
            if (int(f), i) in recs:
                raise FormatError(f"landmark {LANDMARKS[i]} of frame {int(f)} appears twice (several people? keep "
                                  "one)", path=str(p), where=f"line {n}")
            recs[(int(f), i)] = (num(r, jx, n, "x"), num(r, jy, n, "y"), num(r, jv, n, "visibility") if jv is not None
                                 else 1.0)
        frames = _frame_array(sorted({f for f, _ in recs}), p)
        pos = {f: k for k, f in enumerate(frames.tolist())}
        out = np.full((frames.size, 33, 3), np.nan)
        for (f, i), v in recs.items():
            out[pos[f], i] = v
        return frames, out
    wide = _wide_columns(cols)
    if not wide or not any(a == "x" for _, a in wide):
        raise FormatError("unknown MediaPipe CSV header: expected frame,landmark,x,y,z,visibility (one row per "
                          "landmark) or per-frame columns x_0,y_0,visibility_0,... / nose_x,nose_y,...",
                          path=str(p), where="line 1")
    frames = []
    out = np.full((len(body), 33, 3), np.nan)
    out[..., 2] = 1.0
    for k, r in enumerate(body):
        n = k + 2
        f = num(r, fcol, n, "frame") if fcol is not None else float(k)
        if not np.isfinite(f) or f != int(f):
            raise FormatError("frame must be a whole number", path=str(p), where=f"line {n}")
        frames.append(int(f))
        for (i, a), j in wide.items():
            out[k, i, "xyv".index(a)] = num(r, j, n, f"{LANDMARKS[i]} {a}")
    frames = _frame_array(frames, p)
    if np.any(np.diff(frames) <= 0):
        raise FormatError("frame numbers must increase from row to row", path=str(p))
    return frames, out


def _lm_list(obj, where: str, path) -> np.ndarray:
    """A list of 33 landmark dicts (or [x, y, z, visibility] lists) -> (33, 3) x, y, visibility."""
    if isinstance(obj, dict):
        for k in ("landmark", "landmarks", "pose_landmarks", "keypoints"):
            if k in obj:
                return _lm_list(obj[k], where, path)
    if not isinstance(obj, list):
        raise FormatError(f"expected a list of 33 landmarks, got {type(obj).__name__}", path=str(path), where=where)
    if obj and isinstance(obj[0], list) and obj[0] and isinstance(obj[0][0], (dict, list)):
        obj = obj[0]                                             # several people: the first one
    if len(obj) != 33:
        raise FormatError(f"expected 33 landmarks (MediaPipe Pose), got {len(obj)}", path=str(path), where=where)
    out = np.full((33, 3), np.nan)
    for i, lm in enumerate(obj):
        try:
            if isinstance(lm, dict):
                out[i] = (float(lm["x"]), float(lm["y"]), float(lm.get("visibility", 1.0)))
            else:
                out[i] = (float(lm[0]), float(lm[1]), float(lm[3]) if len(lm) > 3 else 1.0)
        except (KeyError, TypeError, ValueError, IndexError):
            raise FormatError(f"landmark {i} needs numbers x, y (and visibility)", path=str(path), where=where) from None
    return out


def read_mediapipe_json(path) -> tuple[np.ndarray, np.ndarray]:
    """A MediaPipe Pose JSON -> frame numbers (F,) and (F, 33, 3) normalised x, y, visibility.

    Accepted: a list with one entry per frame (or ``{"frames": [...]}``); an entry is a list of 33 landmarks
    ``{"x", "y", "z", "visibility"}`` or a dict with ``frame`` (else the entry's position) and
    ``landmarks`` / ``pose_landmarks`` / ``landmark`` (33 landmarks, or a list of people: the first is
    used). An entry that is ``null`` or has no landmarks is a frame with no detection.
    """
    p = Path(path)
    doc = load_json(p)
    if isinstance(doc, dict):
        doc = doc.get("frames", doc.get("results"))
    if not isinstance(doc, list):
        raise FormatError("expected a list with one entry per frame (or {\"frames\": [...]})", path=str(p))
    frames, out = [], []
    for k, ent in enumerate(doc):
        where = f"frame entry {k}"
        f = k
        if isinstance(ent, dict):
            for key in ("frame", "frame_index", "frame_idx"):
                if key in ent:
                    try:
                        f = int(ent[key])
                    except (TypeError, ValueError, OverflowError):
                        raise FormatError(f"{key} must be a whole number", path=str(p), where=where) from None
                    break
        lms = None
        if ent is not None and not (isinstance(ent, dict) and not any(
                ent.get(k) for k in ("landmark", "landmarks", "pose_landmarks", "keypoints"))) and ent != []:
            lms = _lm_list(ent, where, p)
        frames.append(f)
        out.append(lms if lms is not None else np.full((33, 3), np.nan))
    frames = _frame_array(frames, p)
    if np.any(np.diff(frames) <= 0):
        raise FormatError("frame numbers must increase from entry to entry", path=str(p))
    return frames, np.array(out).reshape(-1, 33, 3)


def read_mediapipe(files, image_size, fps: float | None = None) -> Tracks2D:
    """MediaPipe Pose landmarks of one file per camera -> Tracks2D (pixels).

    Parameters
    ----------
    files : dict camera name -> path (``.csv`` or ``.json``), or a single path (one camera, named after the file)
    image_size : (width, height) pixels, or dict camera name -> (width, height)
        MediaPipe writes normalised coordinates: x * width, y * height gives pixels.
    fps : float, optional

    Returns
    -------
    Tracks2D
        The five effectors (:data:`EFFECTOR_LANDMARKS`), confidence = visibility (mean over the Head's
        landmarks); frames = the union over cameras.
    """
    if isinstance(files, (str, Path)):
        files = {Path(files).stem: files}
    if not files:
        raise InputError("no MediaPipe file given")
    per = []
    for name, f in files.items():
        size = image_size.get(name) if isinstance(image_size, dict) else image_size
        if size is None or len(size) != 2 or not all(np.isfinite(s) and s > 0 for s in size):
            raise InputError("MediaPipe coordinates are normalised: the image size (width, height) in pixels is "
                             f"needed, got {size!r}", where=f"camera '{name}'")
        suffix = Path(f).suffix.lower()
        if suffix == ".csv":
            fr, xyv = read_mediapipe_csv(f, size)
        elif suffix == ".json":
            fr, xyv = read_mediapipe_json(f)
        else:
            raise FormatError("unknown MediaPipe file: expected .csv or .json", path=str(f))
        if fr.size == 0:
            raise FormatError("no frames in this file: the take is empty", path=str(f))
        pts, conf = _effectors(xyv, float(size[0]), float(size[1]))
        check_magnitude(pts, MAX_PIXELS, "landmark position (pixels)", f,
                        lambda i: f"frame {int(fr[i // 10])}")
        per.append((fr, pts, conf))
    return _merge(list(files), per, fps, ", ".join(str(f) for f in files.values()), "mediapipe")


def _merge(names: list, per: list, fps, source: str, fmt: str) -> Tracks2D:
    """Per-camera (frames, points (F, 5, 2), conf (F, 5)) -> one Tracks2D on the union of frames."""
    frames = np.array(sorted({int(f) for fr, _, _ in per for f in fr}), dtype=np.int64)
    pos = {f: i for i, f in enumerate(frames.tolist())}
    pts = np.full((len(names), frames.size, 5, 2), np.nan)
    conf = np.zeros((len(names), frames.size, 5))
    for c, (fr, p, k) in enumerate(per):
        idx = np.array([pos[int(f)] for f in fr], dtype=np.int64)
        pts[c, idx] = p
        conf[c, idx] = k
    return Tracks2D(cameras=tuple(names), frames=frames, points=pts, confidence=conf, fps=fps, source=source,
                    meta={"format": fmt})
