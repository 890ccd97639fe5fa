# SPDX-License-Identifier: GPL-3.0-or-later
"""Camera calibration from images or videos of a board: intrinsics, extrinsics (stereo / bundle adjustment), report."""

from __future__ import annotations

import glob as _glob
import json
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .boards import Board, Detection, check_chessboard_size, diagnose
from ..cameras import Camera, check_rig, distort_normalized
from ..errors import CalibrationError, InputError, option_ref

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm")
COVERAGE_GRID = 10
"""Board coverage is the fraction of cells of a COVERAGE_GRID x COVERAGE_GRID grid over the image that hold
at least one detected corner, over all the camera's images."""
BA_LOSS_SCALE_PX = 1.0
"""Soft-L1 scale of the bundle adjustment: residuals beyond about this many pixels count linearly."""


# ---------------------------------------------------------------------------------------------- sources
@dataclass
class CameraViews:
    """The board detections of one camera.

    Attributes
    ----------
    name : str
    size : (int, int), image (width, height), pixels
    keys : list of int
        Frame key of each detection: the video frame number, or the image's number (see :func:`list_images`).
    labels : list of str
        Image file name or ``"frame N"``, for the report.
    detections : list of boards.Detection
    n_searched : int
        How many images / sampled frames were searched.
    source : str
    """

    name: str
    size: tuple
    keys: list = field(default_factory=list)
    labels: list = field(default_factory=list)
    detections: list = field(default_factory=list)
    n_searched: int = 0
    source: str = ""


def list_images(path) -> list[tuple[int, Path]]:
    """Images of one camera as (key, path), sorted: a folder, a glob pattern, one image, or a list of images.

    The key is the last number in the file name (``left07.jpg`` -> 7) when every file has a distinct one
    (so the images of different cameras pair by number), else the position in the sorted list.
    Returns [] when ``path`` is a video (any existing file that is not an image).
    """
    if isinstance(path, (list, tuple)):
        files = [Path(p) for p in path]
    else:
        s = str(path)
        p = Path(s)
        if any(ch in s for ch in "*?["):
            files = [Path(f) for f in sorted(_glob.glob(s))]
            if not files:
                raise InputError("no file matches this pattern", path=s)
        elif p.is_dir():
            files = sorted(q for q in p.iterdir() if q.suffix.lower() in IMAGE_SUFFIXES)
            if not files:
                raise InputError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in this folder", path=s)
        elif p.is_file():
            if p.suffix.lower() not in IMAGE_SUFFIXES:
                return []
            files = [p]
        else:
            raise InputError("no such file or folder", path=s)
    files = [f for f in files if f.suffix.lower() in IMAGE_SUFFIXES] or files
    files = sorted(files)
    nums = []
    for f in files:
        m = re.findall(r"\d+", f.stem)
        nums.append(int(m[-1]) if m else None)
    if None not in nums and len(set(nums)) == len(nums):
        return sorted(zip(nums, files))
    return list(enumerate(files))


def _read_gray(path: Path, camera: str) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InputError("cannot read this image (missing, unreadable or not an image)", path=str(path),
                         where=f"camera '{camera}'")
    return img


def _frames_of(source, camera: str, every: int):
    """Yield (key, label, grey image, fraction done) for an image set or a video, every ``every``-th."""
    import cv2

    from .track import read_frames

    images = list_images(source)
    if images:
        sel = images[::every]
        for i, (key, f) in enumerate(sel):
            yield key, f.name, _read_gray(f, camera), (i + 1) / len(sel)
        return
    for idx, frame, frac in read_frames(source, every=every):
        yield idx, f"frame {idx}", cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame, frac


def collect_views(sources: dict, board: Board, every: int = 1, progress=None) -> list[CameraViews]:
    """Detect the board in every camera's images or video.

    Parameters
    ----------
    sources : dict camera name -> path
        A folder of images, a glob pattern (``"data/left*.jpg"``), a list of image files, or a video file.
    board : Board
    every : int
        Use every ``every``-th image / video frame.
    progress : callable(fraction), optional

    Returns
    -------
    list of CameraViews, in ``sources`` order.

    Raises
    ------
    InputError / CalibrationError
        Unreadable input, images of different sizes within a camera, or no board found in any image of a
        camera (the message says which parameter is probably wrong, see :func:`core.capture.boards.diagnose`).
    """
    if not isinstance(every, int) or every < 1:
        raise InputError(f"every must be a whole number >= 1, got {every!r}")
    if not sources:
        raise InputError(f"no camera given: give at least one camera and its images ({option_ref('camera')} NAME "
                         "PATH)")
    out = []
    n = len(sources)
    for ci, (name, src) in enumerate(sources.items()):
        v = CameraViews(name=str(name), size=None, source=str(src))
        samples = []
        checked = 0
        for key, label, gray, frac in _frames_of(src, name, every):
            size = (gray.shape[1], gray.shape[0])
            if v.size is None:
                v.size = size
            elif size != v.size:
                raise InputError(f"image size {size[0]}x{size[1]} differs from the camera's first image "
                                 f"({v.size[0]}x{v.size[1]})", path=label, where=f"camera '{name}'")
            v.n_searched += 1
            if len(samples) < 3 and (v.n_searched - 1) % 4 == 0:
                samples.append(gray)
            det = board.detect(gray)
            if det is not None:
                if board.kind == "chessboard" and checked < 2:
                    check_chessboard_size(board, gray, name, label)
                    checked += 1
                v.keys.append(int(key))
                v.labels.append(label)
                v.detections.append(det)
            if progress is not None:
                progress((ci + frac) / n)
        if v.n_searched == 0:
            raise InputError("no image or video frame to read", path=str(src), where=f"camera '{name}'")
        if not v.detections:
            raise CalibrationError(diagnose(board, samples, name, v.n_searched), path=str(src))
        if len(set(v.keys)) != len(v.keys):
            raise InputError("two images have the same frame key", path=str(src), where=f"camera '{name}'")
        out.append(v)
    return out


# ---------------------------------------------------------------------------------------------- intrinsics
def _obj_img(board: Board, views: CameraViews, idx=None):
    P = board.object_points().astype(np.float32)
    idx = range(len(views.detections)) if idx is None else idx
    obj = [P[views.detections[i].ids].reshape(-1, 1, 3) for i in idx]
    img = [views.detections[i].corners.astype(np.float32).reshape(-1, 1, 2) for i in idx]
    return obj, img


def _crit(n=100, eps=1e-9):
    import cv2

    return (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, n, eps)


def calibrate_intrinsics(board: Board, views: list, flags: int = 0, fixed: Camera | None = None) -> dict:
    """Intrinsics of one camera from its views (``cv2.calibrateCameraExtended``), or the board poses only
    (``cv2.solvePnP``) when ``fixed`` intrinsics are given.

    Parameters
    ----------
    board : Board
    views : list of CameraViews
        One entry normally; several (same image size) to fit one shared set of intrinsics to all of them.
    flags : int
        ``cv2.CALIB_*`` flags of ``calibrateCamera``.
    fixed : Camera, optional
        Intrinsics to keep (K, dist); only the per-view poses and errors are computed.

    Returns
    -------
    dict with ``K`` (3, 3), ``dist`` (n,), ``rms`` px, and per camera lists ``per_view`` px, ``rvecs``, ``tvecs``.
    """
    import cv2

    objs, imgs, owner = [], [], []
    for k, v in enumerate(views):
        o, i = _obj_img(board, v)
        objs += o
        imgs += i
        owner += [k] * len(o)
    size = views[0].size
    names = ", ".join(f"'{v.name}'" for v in views)
    if fixed is not None:
        K, dist = fixed.K.copy(), fixed.dist.copy()
        if tuple(fixed.size) != tuple(size):
            raise CalibrationError(f"the fixed intrinsics are for {fixed.size[0]}x{fixed.size[1]} images but the "
                                   f"images are {size[0]}x{size[1]}", where=f"camera {names}")
        rvecs, tvecs, errs = [], [], []
        for o, i in zip(objs, imgs):
            ok, r, t = cv2.solvePnP(o, i, K, dist)
            if ok:
                r, t = cv2.solvePnPRefineLM(o, i, K, dist, r, t)
            proj, _ = cv2.projectPoints(o, r, t, K, dist)
            errs.append(float(np.sqrt(np.mean(np.sum((proj - i).reshape(-1, 2) ** 2, axis=1)))))
            rvecs.append(r)
            tvecs.append(t)
        n = np.array([len(o) for o in objs])
        rms = float(np.sqrt(np.sum(np.array(errs) ** 2 * n) / n.sum()))
    else:
        if len(objs) < 3:
            raise CalibrationError(f"the board was found in only {len(objs)} image(s): calibrating intrinsics "
                                   "needs at least 3 views of the board at different angles (10-20 is good)",
                                   where=f"camera {names}")
        try:
            rms, K, dist, rvecs, tvecs, _, _, errs = cv2.calibrateCameraExtended(
                objs, imgs, size, None, None, flags=flags, criteria=_crit())
        except cv2.error as e:
            raise CalibrationError(f"OpenCV could not calibrate: {e.err}", where=f"camera {names}") from None
        errs = np.asarray(errs).ravel().tolist()
        dist = np.asarray(dist).ravel()
    out = {"K": np.asarray(K, dtype=np.float64), "dist": np.asarray(dist, dtype=np.float64).ravel(),
           "rms": float(rms), "per_view": [], "rvecs": [], "tvecs": []}
    for k in range(len(views)):
        sel = [j for j, o in enumerate(owner) if o == k]
        out["per_view"].append([float(errs[j]) for j in sel])
        out["rvecs"].append([np.asarray(rvecs[j]).ravel() for j in sel])
        out["tvecs"].append([np.asarray(tvecs[j]).ravel() for j in sel])
    return out


# ---------------------------------------------------------------------------------------------- extrinsics
def _common(board: Board, va: CameraViews, vb: CameraViews, min_points: int = 6):
    """Object points and both cameras' image points of the frames both see (corner ids intersected)."""
    P = board.object_points().astype(np.float32)
    ib = {k: i for i, k in enumerate(vb.keys)}
    objs, ia, ibs = [], [], []
    for i, k in enumerate(va.keys):
        if k not in ib:
            continue
        da, db = va.detections[i], vb.detections[ib[k]]
        ids, xa, xb = np.intersect1d(da.ids, db.ids, return_indices=True)
        if ids.size < min_points:
            continue
        objs.append(P[ids].reshape(-1, 1, 3))
        ia.append(da.corners[xa].astype(np.float32).reshape(-1, 1, 2))
        ibs.append(db.corners[xb].astype(np.float32).reshape(-1, 1, 2))
    return objs, ia, ibs


def stereo_pair(board: Board, va: CameraViews, vb: CameraViews, ia: dict, ib: dict) -> dict:
    """Pose of camera b relative to camera a by ``cv2.stereoCalibrate`` with ``CALIB_FIX_INTRINSIC``.

    Returns
    -------
    dict with ``R`` (3, 3), ``T`` (3,) metres (``x_b = R x_a + T``), ``rms`` px, ``n_frames``.
    """
    import cv2

    objs, pa, pb = _common(board, va, vb)
    if not objs:
        raise CalibrationError(f"cameras '{va.name}' and '{vb.name}' never see the board in the same frame: "
                               "show the board to both at once (or name the images so that they pair by number)")
    rms, _, _, _, _, R, T, _, _ = cv2.stereoCalibrate(
        objs, pa, pb, ia["K"], ia["dist"], ib["K"], ib["dist"], va.size, flags=cv2.CALIB_FIX_INTRINSIC,
        criteria=_crit(200, 1e-10))
    return {"R": np.asarray(R, dtype=np.float64), "T": np.asarray(T, dtype=np.float64).ravel(), "rms": float(rms),
            "n_frames": len(objs)}


def _rotmats(rvecs: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rvecs.reshape(-1, 3)).as_matrix()


def _rotvec(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


def _observations(board: Board, views: list):
    """Stacked observations: camera index, frame index, object points, pixels; and the sorted frame keys."""
    keys = sorted({k for v in views for k in v.keys})
    kidx = {k: i for i, k in enumerate(keys)}
    P = board.object_points()
    cam, frm, obj, uv = [], [], [], []
    for c, v in enumerate(views):
        for k, d in zip(v.keys, v.detections):
            cam.append(np.full(d.ids.size, c))
            frm.append(np.full(d.ids.size, kidx[k]))
            obj.append(P[d.ids])
            uv.append(d.corners)
    return np.concatenate(cam), np.concatenate(frm), np.vstack(obj), np.vstack(uv), keys


def _project(K: np.ndarray, dist: np.ndarray, Xc: np.ndarray) -> np.ndarray:
    z = Xc[:, 2]
    x, y = Xc[:, 0] / z, Xc[:, 1] / z
    xd, yd = distort_normalized(x, y, dist)
    return np.stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=1)


def bundle_adjust(board: Board, views: list, intr: list, cam_poses: list, board_poses: np.ndarray,
                  fix_cameras: bool = False) -> dict:
    """Joint refinement of camera extrinsics and board poses (scipy ``least_squares``, soft-L1 loss).

    The first camera is the reference (identity pose). Intrinsics stay fixed.

    Parameters
    ----------
    board : Board
    views : list of CameraViews
    intr : list of dict with ``K``, ``dist`` per camera
    cam_poses : list of (R (3, 3), t (3,)) per camera, reference camera -> camera
    board_poses : array, shape (K, 6), rotation vector + translation (metres) of the board in the reference
        camera, one per frame key (sorted keys of all views)
    fix_cameras : bool
        Refine only the board poses (to measure the per-camera error of a fixed rig).

    Returns
    -------
    dict with ``cam_poses`` list of (R, t), ``board_poses`` (K, 6), ``keys``, ``residuals`` (n, 2) px,
    ``cam`` (n,) camera index, ``frame`` (n,) frame index of each observation.
    """
    from scipy.optimize import least_squares
    from scipy.sparse import coo_matrix

    cam, frm, obj, uv, keys = _observations(board, views)
    C, K = len(views), len(keys)
    free = 0 if fix_cameras else C - 1
    cam0 = np.array([np.r_[_rotvec(R), t] for R, t in cam_poses[1:]]).reshape(-1)
    Kmat = np.array([i["K"] for i in intr])
    dists = [i["dist"] for i in intr]

    def unpack(x):
        cp = np.vstack([np.zeros((1, 6)), (x[:6 * free] if free else cam0).reshape(-1, 6)])
        bp = x[6 * free:].reshape(K, 6)
        return cp, bp

    def residuals(x):
        cp, bp = unpack(x)
        Rb, Rc = _rotmats(bp[:, :3]), _rotmats(cp[:, :3])
        X0 = np.einsum("nij,nj->ni", Rb[frm], obj) + bp[frm, 3:]
        Xc = np.einsum("nij,nj->ni", Rc[cam], X0) + cp[cam, 3:]
        out = np.empty_like(uv)
        for c in range(C):
            sel = cam == c
            out[sel] = _project(Kmat[c], dists[c], Xc[sel]) - uv[sel]
        return out.ravel()

    n = cam.size
    rows, cols = [], []
    for axis in (0, 1):
        r = 2 * np.arange(n) + axis
        for j in range(6):
            rows.append(r)
            cols.append(6 * free + 6 * frm + j)
            if free:
                m = cam > 0
                rows.append(r[m])
                cols.append(6 * (cam[m] - 1) + j)
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    S = coo_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(2 * n, 6 * (free + K))).tocsr()
    x0 = np.r_[cam0 if free else np.zeros(0), np.asarray(board_poses, dtype=np.float64).ravel()]
    res = least_squares(residuals, x0, jac_sparsity=S, loss="soft_l1", f_scale=BA_LOSS_SCALE_PX, x_scale="jac",
                        method="trf", max_nfev=200)
    cp, bp = unpack(res.x)
    Rc = _rotmats(cp[:, :3])
    return {"cam_poses": [(Rc[c], cp[c, 3:].copy()) for c in range(C)], "board_poses": bp, "keys": keys,
            "residuals": residuals(res.x).reshape(-1, 2), "cam": cam, "frame": frm}


def _pose_inverse(R, t):
    return R.T, -R.T @ t


def _chain_poses(board: Board, views: list, intr: list) -> tuple[list, list]:
    """Reference camera -> camera poses from pairwise stereo calibrations along a spanning tree (most shared
    frames first) rooted at the first camera; and the pairwise results."""
    C = len(views)
    shared = np.zeros((C, C), dtype=int)
    for a in range(C):
        for b in range(a + 1, C):
            shared[a, b] = shared[b, a] = len(_common(board, views[a], views[b])[0])
    poses = {0: (np.eye(3), np.zeros(3))}
    pairs = []
    while len(poses) < C:
        best = None
        for a in poses:
            for b in range(C):
                if b not in poses and shared[a, b] and (best is None or shared[a, b] > shared[best[0], best[1]]):
                    best = (a, b)
        if best is None:
            lost = [views[b].name for b in range(C) if b not in poses]
            raise CalibrationError(f"camera(s) {', '.join(repr(n) for n in lost)} never see the board in a frame "
                                   "another camera sees it: the rig cannot be linked")
        a, b = best
        st = stereo_pair(board, views[a], views[b], intr[a], intr[b])
        Ra, ta = poses[a]
        poses[b] = (st["R"] @ Ra, st["R"] @ ta + st["T"])
        pairs.append({"cameras": [views[a].name, views[b].name], "rms_px": st["rms"], "n_frames": st["n_frames"],
                      "baseline_m": float(np.linalg.norm(st["T"]))})
    return [poses[c] for c in range(C)], pairs


def _initial_board_poses(board: Board, views: list, intr: list, cam_poses: list, keys: list) -> np.ndarray:
    """Board pose in the reference camera per frame key, from the camera that sees the most corners (PnP)."""
    import cv2

    P = board.object_points()
    out = np.zeros((len(keys), 6))
    for j, k in enumerate(keys):
        best = None
        for c, v in enumerate(views):
            if k in v.keys:
                d = v.detections[v.keys.index(k)]
                if best is None or d.ids.size > best[1].ids.size:
                    best = (c, d)
        c, d = best
        ok, r, t = cv2.solvePnP(P[d.ids], d.corners, intr[c]["K"], intr[c]["dist"])
        Rbc, _ = cv2.Rodrigues(r)
        Rc, tc = cam_poses[c]
        R0, t0 = Rc.T @ Rbc, Rc.T @ (t.ravel() - tc)
        out[j] = np.r_[_rotvec(R0), t0]
    return out


# ---------------------------------------------------------------------------------------------- main entry
@dataclass
class CalibrationResult:
    """Cameras (world -> camera, metres) and the report (a JSON-ready dict, see :func:`calibrate`)."""

    cameras: list
    report: dict


def calibrate(sources: dict, board: Board, *, every: int = 1, origin: str = "board", origin_frame: int | None = None,
              fixed_intrinsics: dict | None = None, shared_intrinsics: bool = False, fix_k3: bool = False,
              max_image_error_px: float | None = None, progress=None) -> CalibrationResult:
    """Calibrate a rig of one or more cameras from images or videos of a board.

    Steps: detect the board in every image (:func:`collect_views`); intrinsics per camera
    (``cv2.calibrateCameraExtended``; or kept from ``fixed_intrinsics``; or one set ``shared`` by all
    cameras); with ``max_image_error_px``, images whose RMS error is above it are dropped and the
    intrinsics fitted again; extrinsics: ``cv2.stereoCalibrate`` (fixed intrinsics) for two cameras,
    pairwise stereo calibrations along a spanning tree refined by a joint bundle adjustment
    (:func:`bundle_adjust`, soft-L1) for three or more (frames where the board is seen by only some of
    the cameras count). Then the world frame: ``origin="board"`` puts it on the board in frame
    ``origin_frame`` (default: the first frame seen by the most cameras, with the most corners): origin
    at board corner 0, X along the board's rows (corner 0 -> 1), Z the board normal pointing towards the
    cameras, Y = Z x X. So a board lying on the floor makes the floor z = 0 with Z up. ``origin="camera"``
    keeps the first camera as the world (the solver's capture-based alignment then applies).

    Parameters
    ----------
    sources : dict camera name -> path (see :func:`collect_views`)
    board : Board
    every : int, use every n-th image / frame
    origin : {"board", "camera"}
    origin_frame : int, optional, a frame key (video frame number or image number)
    fixed_intrinsics : dict camera name -> Camera, optional (their K and dist are kept)
    shared_intrinsics : bool, one K and dist for all cameras (same image size)
    fix_k3 : bool, fit k1, k2, p1, p2 only (k3 = 0); advisable with few images or a narrow lens
    max_image_error_px : float, optional
    progress : callable(fraction), optional (detection is 90 % of the work)

    Returns
    -------
    CalibrationResult
        ``report``: ``board``; ``cameras`` {name: {``rms_px`` (rig reprojection RMS), ``intrinsic_rms_px``,
        ``images_searched``, ``images_used``, ``images`` [{``image``, ``frame``, ``corners``, ``rms_px``,
        ``dropped``}], ``coverage`` (fraction of a 10x10 image grid holding a corner), ``size``, ``K``,
        ``dist``}}; ``extrinsics`` (method, pairs, rms); ``baselines_m`` {"a-b": metres};
        ``baseline_m`` (first two cameras); ``metric_check`` {``square_mm``, ``n_pairs``, ``mean_mm``,
        ``rms_error_mm``, ``max_error_mm``} (neighbouring corners triangulated in every frame two or more
        cameras see); ``origin``; ``time_s``.
    """
    import cv2

    t0 = time.perf_counter()
    if origin not in ("board", "camera"):
        raise InputError(f"origin must be 'board' or 'camera', got {origin!r}")
    if max_image_error_px is not None and not max_image_error_px > 0:
        raise InputError(f"max_image_error_px must be positive, got {max_image_error_px!r}")
    sub = (lambda a, b: (lambda f: progress(a + (b - a) * f))) if progress else (lambda a, b: None)
    views = collect_views(sources, board, every=every, progress=sub(0.0, 0.9))
    names = [v.name for v in views]
    fixed = fixed_intrinsics or {}
    for n in fixed:
        if n not in names:
            raise InputError(f"fixed intrinsics given for camera '{n}', which is not calibrated here "
                             f"(cameras: {', '.join(names)})")
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    dropped = {v.name: [] for v in views}

    def fit():
        if shared_intrinsics:
            if len({v.size for v in views}) != 1:
                raise CalibrationError("shared intrinsics need images of one size in every camera, got "
                                       + ", ".join(f"'{v.name}' {v.size[0]}x{v.size[1]}" for v in views))
            r = calibrate_intrinsics(board, views, flags)
            return [{"K": r["K"], "dist": r["dist"], "rms": r["rms"], "per_view": r["per_view"][k]}
                    for k in range(len(views))]
        out = []
        for v in views:
            r = calibrate_intrinsics(board, [v], flags, fixed.get(v.name))
            out.append({"K": r["K"], "dist": r["dist"], "rms": r["rms"], "per_view": r["per_view"][0]})
        return out

    intr = fit()
    if max_image_error_px is not None:
        changed = False
        for v, i in zip(views, intr):
            bad = [j for j, e in enumerate(i["per_view"]) if e > max_image_error_px]
            if bad and len(bad) < len(v.keys):
                changed = True
                for j in reversed(bad):
                    dropped[v.name].append({"image": v.labels[j], "frame": v.keys[j], "corners": int(v.detections[j].ids.size),
                                            "rms_px": i["per_view"][j], "dropped": True})
                    del v.keys[j], v.labels[j], v.detections[j]
        if changed:
            intr = fit()
    if progress:
        progress(0.92)

    # extrinsics
    C = len(views)
    ext = {"method": "none (one camera)", "pairs": []}
    if C == 2:
        st = stereo_pair(board, views[0], views[1], intr[0], intr[1])
        cam_poses = [(np.eye(3), np.zeros(3)), (st["R"], st["T"])]
        ext = {"method": "cv2.stereoCalibrate (CALIB_FIX_INTRINSIC)", "rms_px": st["rms"],
               "pairs": [{"cameras": names, "rms_px": st["rms"], "n_frames": st["n_frames"],
                          "baseline_m": float(np.linalg.norm(st["T"]))}]}
    elif C > 2:
        cam_poses, pairs = _chain_poses(board, views, intr)
        ext = {"method": "pairwise cv2.stereoCalibrate + bundle adjustment (soft-L1)", "pairs": pairs}
    else:
        cam_poses = [(np.eye(3), np.zeros(3))]
    keys = sorted({k for v in views for k in v.keys})
    bp0 = _initial_board_poses(board, views, intr, cam_poses, keys)
    ba = bundle_adjust(board, views, intr, cam_poses, bp0, fix_cameras=C <= 2)
    cam_poses = ba["cam_poses"]
    if C > 2:
        ext["rms_px"] = float(np.sqrt(np.mean(np.sum(ba["residuals"] ** 2, axis=1))))
    if progress:
        progress(0.97)

    # world frame
    if origin == "board":
        seen = {k: [c for c, v in enumerate(views) if k in v.keys] for k in keys}
        if origin_frame is None:
            ncorn = {k: sum(views[c].detections[views[c].keys.index(k)].ids.size for c in seen[k]) for k in keys}
            origin_frame = min(keys, key=lambda k: (-len(seen[k]), -ncorn[k], k))
        if origin_frame not in seen:
            raise InputError(f"origin frame {origin_frame} has no board detection (frames with the board: "
                             f"{', '.join(map(str, keys[:20]))}{' ...' if len(keys) > 20 else ''})")
        j = keys.index(origin_frame)
        Rb, tb = _rotmats(ba["board_poses"][j, :3])[0], ba["board_poses"][j, 3:]
        centres = np.array([_pose_inverse(R, t)[1] for R, t in cam_poses])
        M = np.eye(3) if Rb[:, 2] @ (centres.mean(0) - tb) > 0 else np.diag([1.0, -1.0, -1.0])
        world = [(R @ Rb @ M, R @ tb + t) for R, t in cam_poses]
        origin_info = {"kind": "board", "frame": int(origin_frame),
                       "cameras_seeing_it": [names[c] for c in seen[origin_frame]],
                       "axes": "X = board rows (corner 0 -> 1), Z = board normal towards the cameras, Y = Z x X"}
    else:
        world = cam_poses
        origin_info = {"kind": "camera", "camera": names[0], "axes": "OpenCV camera axes (x right, y down, z forward)"}
    cams = [Camera(name=v.name, size=v.size, K=i["K"], dist=i["dist"], R=R, t=t)
            for v, i, (R, t) in zip(views, intr, world)]
    if C >= 2:
        check_rig(cams)
    report = _report(board, views, intr, ext, ba, cams, dropped, origin_info)
    report["time_s"] = time.perf_counter() - t0
    if progress:
        progress(1.0)
    return CalibrationResult(cameras=cams, report=report)


def _coverage(v: CameraViews) -> float:
    w, h = v.size
    g = np.zeros((COVERAGE_GRID, COVERAGE_GRID), dtype=bool)
    for d in v.detections:
        ix = np.clip((d.corners[:, 0] / w * COVERAGE_GRID).astype(int), 0, COVERAGE_GRID - 1)
        iy = np.clip((d.corners[:, 1] / h * COVERAGE_GRID).astype(int), 0, COVERAGE_GRID - 1)
        g[iy, ix] = True
    return float(g.mean())


def metric_check(board: Board, views: list, cameras: list) -> dict:
    """Triangulate the corners of every frame two or more cameras see and compare the distances between
    neighbouring corners with the square size.

    Returns
    -------
    dict with ``square_mm``, ``n_pairs``, ``mean_mm``, ``rms_error_mm``, ``max_error_mm`` (None values
    when no frame is seen by two cameras).
    """
    from ..solver.triangulate import triangulate_points

    keys = sorted({k for v in views for k in v.keys})
    nb = board.neighbours()
    d = []
    for k in keys:
        uv = np.full((len(views), board.n_corners, 2), np.nan)
        n = 0
        for c, v in enumerate(views):
            if k in v.keys:
                det = v.detections[v.keys.index(k)]
                uv[c, det.ids] = det.corners
                n += 1
        if n < 2:
            continue
        X, _, _ = triangulate_points(cameras, uv, max_error_px=1e9, min_angle_deg=0.0)
        dd = np.linalg.norm(X[nb[:, 0]] - X[nb[:, 1]], axis=1)
        d.append(dd[np.isfinite(dd)])
    out = {"square_mm": board.square * 1000, "n_pairs": 0, "mean_mm": None, "rms_error_mm": None,
           "max_error_mm": None}
    if d:
        dd = np.concatenate(d) * 1000
        if dd.size:
            e = dd - board.square * 1000
            out.update(n_pairs=int(dd.size), mean_mm=float(dd.mean()), rms_error_mm=float(np.sqrt(np.mean(e**2))),
                       max_error_mm=float(np.abs(e).max()))
    return out


def _report(board, views, intr, ext, ba, cams, dropped, origin_info) -> dict:
    res = ba["residuals"]
    cam_rep = {}
    for c, (v, i) in enumerate(zip(views, intr)):
        sel = ba["cam"] == c
        rig = float(np.sqrt(np.mean(np.sum(res[sel] ** 2, axis=1)))) if sel.any() else None
        imgs = [{"image": lab, "frame": int(k), "corners": int(d.ids.size), "rms_px": float(e), "dropped": False}
                for lab, k, d, e in zip(v.labels, v.keys, v.detections, i["per_view"])]
        imgs += dropped[v.name]
        cam_rep[v.name] = {"rms_px": rig, "intrinsic_rms_px": float(i["rms"]), "images_searched": v.n_searched,
                           "images_used": len(v.keys), "images": sorted(imgs, key=lambda r: r["frame"]),
                           "coverage": _coverage(v), "size": list(v.size), "K": i["K"].tolist(),
                           "dist": i["dist"].tolist(), "source": v.source}
    base = {}
    for a in range(len(cams)):
        for b in range(a + 1, len(cams)):
            base[f"{cams[a].name}-{cams[b].name}"] = float(np.linalg.norm(cams[a].center - cams[b].center))
    return {"board": {"kind": board.kind, "cols": board.cols, "rows": board.rows, "square_mm": board.square * 1000,
                      "marker_mm": board.marker * 1000 if board.kind == "charuco" else None,
                      "dictionary": board.dictionary if board.kind == "charuco" else None,
                      "description": board.describe()},
            "cameras": cam_rep, "extrinsics": ext, "baselines_m": base,
            "baseline_m": next(iter(base.values())) if base else None,
            "metric_check": metric_check(board, views, cams) if len(cams) >= 2 else None,
            "origin": origin_info}


# ---------------------------------------------------------------------------------------------- output
def format_report(report: dict) -> str:
    """The report as a few lines of text for the terminal."""
    lines = [f"board: {report['board']['description']}"]
    for name, r in report["cameras"].items():
        worst = sorted((im for im in r["images"] if not im["dropped"]), key=lambda im: -im["rms_px"])[:3]
        rig = f"{r['rms_px']:.3f} px" if r["rms_px"] is not None else "-"
        lines.append(f"camera '{name}': RMS {rig} (intrinsics {r['intrinsic_rms_px']:.3f} px), board in "
                     f"{r['images_used']}/{r['images_searched']} images, coverage {100 * r['coverage']:.0f} %, "
                     f"fx {r['K'][0][0]:.1f} fy {r['K'][1][1]:.1f} cx {r['K'][0][2]:.1f} cy {r['K'][1][2]:.1f}")
        if worst:
            lines.append("  worst images: " + ", ".join(f"{im['image']} {im['rms_px']:.2f} px" for im in worst))
        nd = sum(im["dropped"] for im in r["images"])
        if nd:
            lines.append(f"  dropped {nd} image(s) above the error limit")
        if r["coverage"] < 0.5:
            lines.append("  low coverage: move the board nearer the image corners and edges")
    ext = report["extrinsics"]
    if ext.get("rms_px") is not None:
        lines.append(f"extrinsics: {ext['method']}, RMS {ext['rms_px']:.3f} px")
    for k, b in report["baselines_m"].items():
        lines.append(f"baseline {k}: {b * 1000:.1f} mm")
    m = report.get("metric_check")
    if m and m["n_pairs"]:
        lines.append(f"metric check: {m['n_pairs']} neighbouring corners triangulated, mean {m['mean_mm']:.2f} mm "
                     f"(square {m['square_mm']:g} mm), RMS error {m['rms_error_mm']:.2f} mm, max "
                     f"{m['max_error_mm']:.2f} mm")
    o = report["origin"]
    lines.append(f"world: board in frame {o['frame']}, floor = board plane, Z towards the cameras" if o["kind"] == "board"
                 else f"world: camera '{o['camera']}' (the solver aligns the capture)")
    return "\n".join(lines)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def write_report(report: dict, path) -> None:
    """The report as JSON (indented)."""
    try:
        Path(path).write_text(json.dumps(_jsonable(report), indent=2) + "\n", encoding="utf-8")
    except OSError as e:
        raise InputError(f"cannot write: {e.strerror or e}", path=str(path)) from None


def write_calibration(result: CalibrationResult, toml_path, yaml_path=None, report_path=None) -> None:
    """Write the calibration TOML (:func:`core.formats.write_calibration_toml`, plus ``rms_px`` per camera
    table and ``error`` = the rig RMS in ``[metadata]``), the OpenCV YAML (two cameras) and the JSON report."""
    from ..formats.calibration import write_calibration_opencv, write_calibration_toml

    write_calibration_toml(result.cameras, toml_path)
    p = Path(toml_path)
    rms = [result.report["cameras"][c.name]["rms_px"] for c in result.cameras]
    lines, k = [], 0
    for line in p.read_text(encoding="utf-8").splitlines():
        lines.append(line)
        if line.strip() == "fisheye = false" and k < len(rms):
            if rms[k] is not None:
                lines.append(f"rms_px = {float(rms[k])!r}")
            k += 1
    allr = [r for r in rms if r is not None]
    text = "\n".join(lines) + "\n"
    if allr:
        text = text.replace("error = 0.0", f"error = {float(np.sqrt(np.mean(np.square(allr))))!r}", 1)
    p.write_text(text, encoding="utf-8")
    if yaml_path is not None:
        if len(result.cameras) != 2:
            raise InputError(f"the OpenCV YAML holds exactly two cameras, this rig has {len(result.cameras)}: "
                             "use the TOML", path=str(yaml_path))
        write_calibration_opencv(result.cameras, yaml_path)
    if report_path is not None:
        write_report(result.report, report_path)
