# SPDX-License-Identifier: GPL-3.0-or-later
"""Marker tracking: the five effectors' ArUco markers found in every frame of every camera's video -> Tracks2D."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..data import Tracks2D
from ..errors import InputError, option_ref
from .markers import MarkerSet
from ..names import EFFECTORS

SIDE_MIN_PX = 8.0
"""Markers whose shortest side is this many pixels or fewer get confidence 0 from the size term."""
SIDE_FULL_PX = 32.0
"""... and a full size term (1) from this many pixels on (linear in between)."""
SHAPE_TOL = 0.15
"""The shape term falls linearly to 0 when the corners' RMS distance from the best parallelogram reaches this
fraction of the shortest side (a sharp, near-frontal marker is close to a parallelogram)."""
DUPLICATE_FACTOR = 0.5
"""An id seen twice in one frame: the larger detection is kept, its confidence multiplied by this."""


# ---------------------------------------------------------------------------------------------- video
def video_info(path) -> dict:
    """``fps``, ``frames`` (as the container says; may be approximate) and ``size`` (w, h) of a video."""
    import cv2

    p = Path(path)
    if not p.is_file():
        raise InputError("no such video file", path=str(p))
    cap = cv2.VideoCapture(str(p))
    try:
        if not cap.isOpened():
            raise InputError("cannot open this video (unknown format or codec)", path=str(p))
        fps = float(cap.get(cv2.CAP_PROP_FPS)) or None
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    finally:
        cap.release()
    return {"fps": fps if fps and np.isfinite(fps) and fps > 0 else None, "frames": max(n, 0), "size": size}


def read_frames(path, every: int = 1):
    """Yield ``(frame number, BGR image, fraction done)`` for every ``every``-th frame of a video (from 0).

    Skipped frames are grabbed, not decoded. Raises InputError for a file that is not a readable video.
    """
    import cv2

    info = video_info(path)
    cap = cv2.VideoCapture(str(path))
    n = info["frames"]
    i = 0
    got_any = False
    try:
        while True:
            if i % every:
                if not cap.grab():
                    break
            else:
                ok, frame = cap.read()
                if not ok:
                    break
                got_any = True
                yield i, frame, min(1.0, (i + 1) / n) if n else 0.0
            i += 1
    finally:
        cap.release()
    if not got_any:
        raise InputError("no frame could be read from this video", path=str(path))


# ---------------------------------------------------------------------------------------------- detection
def make_detector(markers: MarkerSet):
    """An ``cv2.aruco.ArucoDetector`` for the marker dictionary with sub-pixel corner refinement."""
    import cv2

    from .boards import get_dictionary

    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    p.cornerRefinementWinSize = 5
    p.cornerRefinementMaxIterations = 50
    p.cornerRefinementMinAccuracy = 0.01
    return cv2.aruco.ArucoDetector(get_dictionary(markers.dictionary), p)


def marker_centre(corners: np.ndarray) -> np.ndarray:
    """Centre of a projected square: the intersection of its diagonals (exact under perspective).

    corners : array, shape (4, 2), in order around the square. Returns shape (2,).
    """
    a, b, c, d = corners
    r, s = c - a, d - b
    den = r[0] * s[1] - r[1] * s[0]
    if abs(den) < 1e-12:
        return corners.mean(0)
    u = ((b - a)[0] * s[1] - (b - a)[1] * s[0]) / den
    return a + u * r


def detection_confidence(corners: np.ndarray) -> float:
    """Confidence in [0, 1] of one marker detection from its four refined corners (shape (4, 2)).

    The product of a size term (shortest side: 0 at :data:`SIDE_MIN_PX`, 1 from :data:`SIDE_FULL_PX`) and
    a shape term ``1 - rms / (SHAPE_TOL * side)``, clipped to [0, 1], where ``rms`` is the corners' RMS
    distance from the best-fitting parallelogram (affine image of the square; least squares): blurred,
    partly hidden or badly refined corners break the shape, a small near-frontal marker keeps it.
    """
    side = float(np.min(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)))
    c_size = float(np.clip((side - SIDE_MIN_PX) / (SIDE_FULL_PX - SIDE_MIN_PX), 0.0, 1.0))
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    A = np.hstack([sq, np.ones((4, 1))])
    coef, *_ = np.linalg.lstsq(A, corners, rcond=None)
    rms = float(np.sqrt(np.mean(np.sum((A @ coef - corners) ** 2, axis=1))))
    c_shape = float(np.clip(1.0 - rms / (SHAPE_TOL * max(side, 1e-9)), 0.0, 1.0))
    return c_size * c_shape


def detect_markers(image: np.ndarray, markers: MarkerSet, detector=None) -> tuple[np.ndarray, np.ndarray, dict]:
    """The five effectors' 2-D points in one image.

    Parameters
    ----------
    image : array (H, W) or (H, W, 3), uint8
    markers : MarkerSet
    detector : from :func:`make_detector`, optional (reuse it across frames)

    Returns
    -------
    points : array, shape (5, 2), pixels: marker centres (:func:`marker_centre`); NaN = not seen
    confidence : array, shape (5,), :func:`detection_confidence`; 0 = not seen
    corners : dict effector index -> (4, 2) corners
    """
    import cv2

    det = detector or make_detector(markers)
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    corners, ids, _ = det.detectMarkers(gray)
    pts = np.full((len(EFFECTORS), 2), np.nan)
    conf = np.zeros(len(EFFECTORS))
    out = {}
    if ids is None:
        return pts, conf, out
    lut = markers.effector_of()
    best: dict = {}
    for c, i in zip(corners, ids.ravel().tolist()):
        if i not in lut:
            continue
        c = c.reshape(4, 2).astype(np.float64)
        d1, d2 = c[2] - c[0], c[3] - c[1]
        area = 0.5 * abs(d1[0] * d2[1] - d1[1] * d2[0])
        best.setdefault(lut[i], []).append((area, c))
    for k, found in best.items():
        found.sort(key=lambda t: -t[0])
        c = found[0][1]
        pts[k] = marker_centre(c)
        conf[k] = detection_confidence(c) * (DUPLICATE_FACTOR if len(found) > 1 else 1.0)
        out[k] = c
    return pts, conf, out


def track_videos(videos: dict, markers: MarkerSet | None = None, every: int = 1, fps: float | None = None,
                 progress=None) -> Tracks2D:
    """Track the five markers in one video per camera.

    Parameters
    ----------
    videos : dict camera name -> video path
    markers : MarkerSet, optional (the defaults of core.capture.markers)
    every : int, track every n-th frame (frame numbers stay the video's)
    fps : float, optional; default the first video's frame rate
    progress : callable(fraction), optional; one call sequence for all cameras together

    Returns
    -------
    Tracks2D
        Frames = the union of the frame numbers read; points in pixels (distorted image coordinates);
        ``meta``: ``detection_rate`` {camera: {effector: fraction of frames seen}}, ``videos``, ``markers``,
        ``sizes`` {camera: (w, h)}.
    """
    markers = markers or MarkerSet()
    if not videos:
        raise InputError(f"no video given: give at least one camera and its video ({option_ref('camera')} NAME "
                         "VIDEO)")
    if not isinstance(every, int) or every < 1:
        raise InputError(f"every must be a whole number >= 1, got {every!r}")
    infos = {n: video_info(p) for n, p in videos.items()}
    total = sum(max(1, i["frames"] // every) for i in infos.values())
    det = make_detector(markers)
    per_cam = []
    done = 0
    for name, path in videos.items():
        rows = {}
        for idx, frame, _ in read_frames(path, every=every):
            rows[idx] = detect_markers(frame, markers, det)[:2]
            done += 1
            if progress is not None:
                progress(min(done / total, 0.999))
        per_cam.append(rows)
    frames = np.array(sorted({f for rows in per_cam for f in rows}), dtype=np.int64)
    C, F, E = len(videos), frames.size, len(EFFECTORS)
    pts = np.full((C, F, E, 2), np.nan)
    conf = np.zeros((C, F, E))
    pos = {f: i for i, f in enumerate(frames.tolist())}
    rate = {}
    for c, (name, rows) in enumerate(zip(videos, per_cam)):
        for f, (p, k) in rows.items():
            pts[c, pos[f]] = p
            conf[c, pos[f]] = k
        seen = np.all(np.isfinite(pts[c]), axis=-1)
        n = max(1, len(rows))
        rate[name] = {e: float(seen[:, j].sum() / n) for j, e in enumerate(EFFECTORS)}
    if progress is not None:
        progress(1.0)
    fps = fps or next((i["fps"] for i in infos.values() if i["fps"]), None)
    return Tracks2D(cameras=tuple(videos), frames=frames, points=pts, confidence=conf, fps=fps,
                    source=", ".join(str(p) for p in videos.values()),
                    meta={"detection_rate": rate, "videos": {n: str(p) for n, p in videos.items()},
                          "markers": markers.describe(), "sizes": {n: i["size"] for n, i in infos.items()}})
