# SPDX-License-Identifier: GPL-3.0-or-later
"""The whole core pipeline: capture -> triangulate -> align -> remove large errors -> scale -> reach
constraints -> robust B-spline of the targets -> IK at the keyframes -> robust B-spline of the 15 channels."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .body import Body, standing_foot_height
from .data import Tracks2D, Tracks3D
from .errors import CaptureError, InputError
from .kinematics import JointLimits, forward_kinematics
from .motion import Motion
from .names import EFFECTORS


@dataclass
class Capture:
    """What the pipeline starts from: cameras + 2-D tracks, or 3-D tracks."""

    cameras: list | None = None
    tracks2d: Tracks2D | None = None
    tracks3d: Tracks3D | None = None
    fps: float | None = None
    sources: dict = field(default_factory=dict)


@dataclass
class SolveOptions:
    """Every knob of the pipeline, with the defaults the product ships.

    Attributes
    ----------
    fps : float or None
        Frame rate when the input has none (``--fps``); the input's own rate wins otherwise.
    error_bound : float
        Keyframe density, metres: per span between keys the fit of the targets stays within this bound of the
        de-noised data (docs/spline.md). Smaller = more keys.
    filter_strength : float, 0..1
        Scales the robust-weight windows of the B-spline fits (0 = plain least squares, 1 = the defaults x 2).
    ik_every_frame : bool
        Solve the IK at every frame instead of at the keyframes (plus two in-between samples per span).
    limits : JointLimits
    reach_tolerance : float
        Fraction of a limb's length a target may lie past full reach before the sample is dropped.
    max_reprojection_px : float
        Reprojection error above which a triangulated sample is a large error.
    align : str
        "auto" (keep an upright calibration world, estimate otherwise), "keep", or "estimate".
    up : tuple or None
        Override of the capture's up direction (in the calibration's world).
    scale_mode : str
        "head_height" (the paper) or "none" (the character gets the actor's positions unchanged).
    """

    fps: float | None = None
    error_bound: float = 0.005
    filter_strength: float = 0.5
    ik_every_frame: bool = False
    limits: JointLimits = field(default_factory=JointLimits.paper)
    reach_tolerance: float = 0.15
    max_reprojection_px: float = 15.0
    align: str = "auto"
    up: tuple | None = None
    scale_mode: str = "head_height"

    def check(self) -> None:
        if not (0.0005 <= self.error_bound <= 0.5):
            raise InputError(f"error_bound must be between 0.0005 and 0.5 m, got {self.error_bound}")
        if not (0.0 <= self.filter_strength <= 1.0):
            raise InputError(f"filter_strength must be in [0, 1], got {self.filter_strength}")
        if not (0.0 <= self.reach_tolerance <= 2.0):
            raise InputError(f"reach_tolerance must be in [0, 2], got {self.reach_tolerance}")
        if self.align not in ("auto", "keep", "estimate"):
            raise InputError(f"align must be auto, keep or estimate, got {self.align!r}")
        if self.scale_mode not in ("head_height", "none"):
            raise InputError(f"scale_mode must be head_height or none, got {self.scale_mode!r}")
        if self.fps is not None and not (0 < self.fps <= 10000):
            raise InputError(f"fps must be positive, got {self.fps}")


def load_capture(calibration=None, tracks2d=None, tracks3d=None, fps=None) -> Capture:
    """Read a capture from files: a calibration and 2-D tracks (CSV file or OpenPose folders), or 3-D tracks."""
    from .formats import read_calibration, read_tracks2d, read_tracks3d

    if tracks3d is not None:
        if tracks2d is not None:
            raise InputError("give either 3-D tracks or calibration + 2-D tracks, not both")
        t3 = read_tracks3d(tracks3d)
        return Capture(tracks3d=t3, fps=t3.fps or fps, sources={"tracks3d": str(tracks3d)})
    if calibration is None or tracks2d is None:
        raise InputError("a capture needs --calibration and --tracks2d (or --tracks3d)")
    cams = read_calibration(calibration)
    # OpenPose: the Head effector is the mean of nose, eyes and ears, the head centre the body model means
    # (BODY_25B's own "Head" keypoint is the top of the head, ~10 cm higher); the CSV reader ignores the option
    t2 = read_tracks2d(tracks2d, cameras=cams, head="face")
    return Capture(cameras=cams, tracks2d=t2, fps=t2.fps or fps,
                   sources={"calibration": str(calibration), "tracks2d": str(tracks2d)})


def _consecutive(frames: np.ndarray, arrays: list[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Put per-frame arrays (first axis = frames) on the consecutive range frames[0]..frames[-1], NaN-filled."""
    full = np.arange(frames[0], frames[-1] + 1)
    idx = frames - frames[0]
    out = []
    for a in arrays:
        b = np.full((full.size,) + a.shape[1:], np.nan if a.dtype.kind == "f" else 0, dtype=a.dtype)
        b[idx] = a
        out.append(b)
    return full, out


def solve(capture: Capture, body: Body, options: SolveOptions | None = None, progress=None) -> Motion:
    """Run the pipeline on a capture for a character body.

    Parameters
    ----------
    capture : Capture
    body : Body
        The character (its head height sets the paper's scale; its offsets and lengths drive the IK).
    options : SolveOptions
    progress : callable(fraction) or None
        Called with fractions that never decrease, at every stage's end and inside the long stages
        (triangulation every ``TRIANGULATE_CHUNK_FRAMES`` frames, the target fit at every effector fit), so a
        one-hour take reports every second or so. To cancel, the callback raises ``core.errors.Cancelled``:
        it propagates out of ``solve`` unchanged (the core holds no state: nothing to undo).

    Returns
    -------
    Motion
    """
    from . import align as align_mod
    from .constraints import actor_head_height, reach_constraints, scale_factor
    from .ik import solve_ik
    from .outliers import REACH_CODE, remove_large_errors
    from .spline import fit_lsq, paper_weights

    opt = options or SolveOptions()
    opt.check()
    report = monotonic_progress(progress)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()

    def lap(name: str, frac: float) -> None:
        nonlocal t0
        t1 = time.perf_counter()
        timings[name] = round(t1 - t0, 4)
        t0 = t1
        report(frac)

    fps = capture.fps or opt.fps
    if not fps:
        raise InputError("the input has no frame rate: give one with --fps")
    fps = float(fps)
    check_capture(capture, fps)
    diag: dict = {}
    info: dict = {"fps_source": "input" if capture.fps else "option"}

    # 1. triangulation ------------------------------------------------------------------------------
    if capture.tracks3d is not None:
        frames, (raw, err) = _consecutive(capture.tracks3d.frames, [
            capture.tracks3d.points, np.full(capture.tracks3d.points.shape[:2], np.nan)])
        cameras = None
        diag["n_views"] = None
    else:
        if capture.cameras is None or capture.tracks2d is None:
            raise InputError("the capture has neither 3-D tracks nor cameras + 2-D tracks")
        from .triangulate import triangulate

        tri = triangulate_chunked(capture.cameras, capture.tracks2d, opt.max_reprojection_px,
                                  progress=_range(report, 0.0, STAGE_END["triangulate"]))
        views = np.moveaxis(tri.views, 0, -1)  # (F, 5, C)
        frames, (raw, err, views) = _consecutive(tri.frames, [tri.points, tri.error, views.astype(np.int8)])
        cameras = list(capture.cameras)
        diag["views"] = views.sum(axis=-1)
        diag["reprojection_px"] = err
        info["cameras_used"] = [c.name for c in cameras]
    if frames.size < 4:
        raise CaptureError(f"the take has {frames.size} frame(s): at least 4 are needed")
    for j, name in enumerate(EFFECTORS):
        if not np.any(np.isfinite(raw[:, j, 0])):
            raise CaptureError(f"effector '{name}' is never seen (in at least two cameras) in the whole take")
    lap("triangulate", STAGE_END["triangulate"])

    # 2. world alignment ----------------------------------------------------------------------------
    foot_ratio = standing_foot_height(body) / body.head_height
    alignment = align_mod.align(raw, mode=opt.align, up=opt.up, foot_height_ratio=foot_ratio, cameras=cameras)
    P = align_mod.apply_alignment(alignment, raw)
    if cameras is not None:
        cameras = align_mod.align_cameras(alignment, cameras)
    info["alignment"] = alignment.to_dict()
    lap("align", STAGE_END["align"])

    # 3. large-error removal ------------------------------------------------------------------------
    removed, reasons = remove_large_errors(frames, P, err, fps, max_error_px=opt.max_reprojection_px)
    P_clean = np.where(removed[..., None], np.nan, P)
    lap("outliers", STAGE_END["outliers"])

    # 4. scaling by head height ---------------------------------------------------------------------
    h_actor, hinfo = actor_head_height(P_clean)
    s = scale_factor(h_actor, body) if opt.scale_mode == "head_height" else 1.0
    P_char = P_clean / s
    info["scale"] = {"actor_head_height": h_actor, "character_head_height": body.head_height, "factor": s, **hinfo}
    lap("scale", STAGE_END["scale"])

    # 5. body-length constraints --------------------------------------------------------------------
    dropped, reach_ratio = reach_constraints(P_char, body, opt.reach_tolerance, fps=fps)
    reasons = np.where(dropped & (reasons == 0), REACH_CODE, reasons)
    P_fit = np.where(dropped[..., None], np.nan, P_char)
    diag["removed"] = reasons
    diag["reach_ratio"] = reach_ratio
    lap("reach", STAGE_END["reach"])

    # 6. robust weighted B-spline of the targets (fills removed frames) ----------------------------
    rays = None
    if capture.tracks3d is None:
        R_a, t_a = alignment.rotation, alignment.translation
        rays = single_view_rays(tri, capture.cameras)
        fidx = np.searchsorted(frames, tri.frames)[rays["frame_index"]]
        rays = transform_rays(dict(rays, frame_index=fidx), R_a, t_a, s)
    pos_splines, knots, fit_info = fit_targets(frames, P_fit, fps, opt, rays,
                                               progress=_range(report, STAGE_END["reach"], STAGE_END["fit_targets"]))
    info["fit_targets"] = fit_info
    ft = frames.astype(np.float64)
    targets = np.stack([sp(ft) for sp in pos_splines], axis=1)
    lap("fit_targets", STAGE_END["fit_targets"])

    # 7. IK at the keyframes (or every frame) -------------------------------------------------------
    if opt.ik_every_frame:
        t_ik = ft
    else:
        spans = np.diff(knots)
        t_ik = np.sort(np.concatenate([knots, knots[:-1] + spans / 3, knots[:-1] + 2 * spans / 3]))
    ch_ik, _ = solve_ik(np.stack([sp(t_ik) for sp in pos_splines], axis=1), body, opt.limits)
    lap("ik", STAGE_END["ik"])

    # 8. robust weighted B-spline of the 15 channels, on the same keyframes ------------------------
    valid = np.isfinite(ch_ik).all(axis=1)
    rate = fps if opt.ik_every_frame else len(t_ik) / max(t_ik[-1] - t_ik[0], 1.0) * fps
    w = _strength(paper_weights(ch_ik, valid, rate), valid, opt.filter_strength)
    ch_spline = clip_to_limits(fit_lsq(t_ik, ch_ik, w, knots), opt.limits)
    channels = ch_spline(ft)
    lap("fit_channels", STAGE_END["fit_channels"])

    # 9. result -------------------------------------------------------------------------------------
    fk = forward_kinematics(channels, body)
    ch_frame, flags = solve_ik(targets, body, opt.limits)
    ik_err = np.linalg.norm(forward_kinematics(ch_frame, body)["effectors"] - targets, axis=-1)
    diag["clamped"] = report_clamps(flags, ik_err[:, 1:])
    diag["effector_error_m"] = np.linalg.norm(fk["effectors"] - targets, axis=-1)
    info["raw"] = P / s
    info["cameras"] = cameras
    info["timings_s"] = timings
    info["keys"] = int(knots.size)
    lap("result", 1.0)
    return Motion(fps, frames, channels, ch_spline, targets, fk["effectors"], body, diag, info)


TRIANGULATE_CHUNK_FRAMES = 10000
"""Frames triangulated per call (a progress report after each; the points are independent per frame)."""

STAGE_END = {"triangulate": 0.13, "align": 0.145, "outliers": 0.25, "scale": 0.255, "reach": 0.26,
             "fit_targets": 0.88, "ik": 0.93, "fit_channels": 0.945}
"""Progress fraction at the end of each stage of :func:`solve`, from the stage times of a one-hour take."""


def monotonic_progress(progress):
    """``progress`` clamped to [0, 1] and never decreasing (None: a no-op); exceptions it raises pass through."""
    if progress is None:
        return lambda f: None
    last = [0.0]

    def report(fraction: float) -> None:
        last[0] = max(last[0], min(1.0, max(0.0, float(fraction))))
        progress(last[0])

    return report


def _range(progress, lo: float, hi: float):
    return lambda f: progress(lo + (hi - lo) * min(1.0, max(0.0, float(f))))


def triangulate_chunked(cameras, tracks2d: Tracks2D, max_error_px: float, progress=None,
                        chunk_frames: int | None = None):
    """core.triangulate.triangulate over ``chunk_frames`` frames at a time (default TRIANGULATE_CHUNK_FRAMES),
    calling ``progress(fraction done)`` after each chunk; the result equals one call on the whole take."""
    import dataclasses

    from .triangulate import triangulate

    report = progress or (lambda f: None)
    n = int(chunk_frames or TRIANGULATE_CHUNK_FRAMES)
    F = tracks2d.frames.size
    if F <= n:
        tri = triangulate(cameras, tracks2d, max_error_px=max_error_px)
        report(1.0)
        return tri
    parts = []
    for a in range(0, F, n):
        b = min(a + n, F)
        part = Tracks2D(cameras=tracks2d.cameras, frames=tracks2d.frames[a:b], points=tracks2d.points[:, a:b],
                        confidence=tracks2d.confidence[:, a:b], fps=tracks2d.fps, source=tracks2d.source,
                        meta=tracks2d.meta)
        parts.append(triangulate(cameras, part, max_error_px=max_error_px))
        report(b / F)
    return dataclasses.replace(
        parts[0], frames=np.concatenate([t.frames for t in parts]),
        points=np.concatenate([t.points for t in parts]), error=np.concatenate([t.error for t in parts]),
        view_error=np.concatenate([t.view_error for t in parts], axis=1),
        views=np.concatenate([t.views for t in parts], axis=1),
        n_views=np.concatenate([t.n_views for t in parts]), single_view=tracks2d)


MAX_GAP_FACTOR = 10
"""A take's frame range may be at most MAX_GAP_FACTOR x its frame count + MAX_GAP_FRAMES frames long."""
MAX_GAP_FRAMES = 10000


def check_capture(capture: Capture, fps: float) -> None:
    """Reject a capture the pipeline cannot solve before any work, with a CaptureError saying why.

    Checks: a frame rate in (0, 10000]; tracks present and of the right type; at least one frame; no
    inf or out-of-range value (pixels beyond +-1e6, positions beyond +-1e5 m: the readers' limits in
    core.formats.common); a valid rig (core.cameras.check_rig); frame numbers whose range is at most
    ``MAX_GAP_FACTOR * F + MAX_GAP_FRAMES`` frames (a take with F frames numbered 0 and 10^12 would
    otherwise fill a terabyte-long timeline).
    """
    from .cameras import check_rig
    from .errors import CalibrationError
    from .formats.common import MAX_METRES, MAX_PIXELS

    if not (np.isfinite(fps) and 0 < fps <= 10000):
        raise InputError(f"the frame rate must be in (0, 10000] frames per second, got {fps:g}")
    if capture.tracks3d is not None:
        tracks, limit, unit = capture.tracks3d, MAX_METRES, "m"
        if not isinstance(tracks, Tracks3D):
            raise InputError(f"tracks3d must be a core.data.Tracks3D, got {type(tracks).__name__}")
    elif capture.tracks2d is not None and capture.cameras is not None:
        tracks, limit, unit = capture.tracks2d, MAX_PIXELS, "px"
        if not isinstance(tracks, Tracks2D):
            raise InputError(f"tracks2d must be a core.data.Tracks2D, got {type(tracks).__name__}")
        try:
            check_rig(capture.cameras)
        except CalibrationError as e:
            raise CalibrationError(e.message, path=capture.sources.get("calibration"), where=e.where) from None
    else:
        return  # solve() reports the missing input
    src = tracks.source or None
    if tracks.frames.size == 0:
        raise CaptureError("the take is empty (no frames)", path=src)
    pts = tracks.points
    if np.isinf(pts).any():
        raise CaptureError("the tracks hold inf (a missing point must be NaN)", path=src)
    with np.errstate(invalid="ignore"):
        big = np.abs(pts) > limit
    if big.any():
        idx = np.argwhere(big)[0]
        f = int(tracks.frames[idx[-3]])
        raise CaptureError(f"value {float(pts[tuple(idx)]):g} {unit} at frame {f} is out of range (at most "
                           f"{limit:g} {unit})", path=src)
    span = int(tracks.frames[-1]) - int(tracks.frames[0]) + 1
    if span > MAX_GAP_FACTOR * tracks.frames.size + MAX_GAP_FRAMES:
        jump = int(np.argmax(np.diff(tracks.frames))) if tracks.frames.size > 1 else 0
        raise CaptureError(f"the take's {tracks.frames.size} frames spread over {span} frame numbers (frame "
                           f"{int(tracks.frames[jump])} is followed by {int(tracks.frames[jump + 1])}): split the "
                           "take or renumber its frames", path=src)


def _strength(weights: np.ndarray, valid: np.ndarray, strength: float) -> np.ndarray:
    """Filter strength s in [0, 1] as an exponent on the paper's weights: ``weight ** (2 s)``.

    s = 0.5 is the paper exactly (1 / (w_j + 1)); s = 0 is plain least squares; s = 1 squares the weights."""
    w = np.where(valid, np.power(np.maximum(weights, 1e-12), 2.0 * strength), 0.0)
    return w


def merge_knots(knots: np.ndarray, min_spacing: float) -> np.ndarray:
    """Union of knot sets with knots closer than ``min_spacing`` frames merged (ends kept)."""
    k = np.unique(np.asarray(knots, dtype=np.float64))
    if k.size <= 2:
        return k
    keep = [k[0]]
    for x in k[1:-1]:
        if x - keep[-1] >= min_spacing:
            keep.append(x)
    if k[-1] - keep[-1] < min_spacing and len(keep) > 1:
        keep[-1] = k[-1]
    else:
        keep.append(k[-1])
    return np.array(keep)


def single_view_rays(tri, cameras) -> dict:
    """Rays of the observations no second camera confirmed: the effector lies somewhere on each ray.

    For every sample whose triangulated point is missing (fewer than two views) but that one camera saw, the
    undistorted observation gives a ray from the camera centre. Returned in the calibration's world.

    Returns
    -------
    dict with ``frame_index`` (N,), ``effector`` (N,), ``camera`` (N,), ``origin`` (N, 3), ``direction`` (N, 3)
    (unit), ``focal`` (N,) pixels (for converting distances off the ray into pixels).
    """
    sv = tri.single_view
    by_name = {c.name: c for c in cameras}
    seen = np.isfinite(sv.points).all(-1) & (sv.confidence > 0)          # (C, F, 5)
    missing = ~np.isfinite(tri.points).all(-1)                             # (F, 5)
    only = seen & missing[None] & (seen.sum(0) == 1)[None]
    out = {k: [] for k in ("frame_index", "effector", "camera", "origin", "direction", "focal")}
    for c, name in enumerate(sv.cameras):
        fi, ej = np.nonzero(only[c])
        if fi.size == 0:
            continue
        cam = by_name[name]
        xy = cam.undistort(sv.points[c, fi, ej])
        d = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1) @ cam.R   # R^T applied to each row
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        out["frame_index"].append(fi)
        out["effector"].append(ej)
        out["camera"].append(np.full(fi.size, c))
        out["origin"].append(np.broadcast_to(cam.center, (fi.size, 3)))
        out["direction"].append(d)
        out["focal"].append(np.full(fi.size, 0.5 * (cam.K[0, 0] + cam.K[1, 1])))
    if not out["frame_index"]:
        return {"frame_index": np.zeros(0, int), "effector": np.zeros(0, int), "camera": np.zeros(0, int),
                "origin": np.zeros((0, 3)), "direction": np.zeros((0, 3)), "focal": np.zeros(0)}
    return {k: np.concatenate(v) for k, v in out.items()}


def transform_rays(rays: dict, R: np.ndarray, t: np.ndarray, scale: float) -> dict:
    """Rays into the model frame at character scale: origin -> (R o + t) / scale, direction -> R d."""
    r = dict(rays)
    r["origin"] = (rays["origin"] @ R.T + t) / scale
    r["direction"] = rays["direction"] @ R.T
    r["scale"] = scale
    return r


PARALLEL_FIT_FRAMES = 20000
"""Takes at least this long (frames) fit the five effectors two at a time."""

RAY_GATES_PX = (40.0, 20.0, 12.0, 8.0)
"""Gate (pixels off the ray) for single-view observations in successive rounds of the target fit."""

RAY_WEIGHT = 0.5
"""Weight of a single-view pseudo-observation relative to a triangulated sample's paper weight."""


def _span_rms(b: np.ndarray, f: np.ndarray, r2: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted RMS of squared residual norms r2 (F,) over the spans of knots b (NaN where empty), and the
    number of samples per span."""
    use = w > 0
    fs, rs, ws = f[use], r2[use], w[use]
    start = np.searchsorted(fs, b[:-1], side="left")
    start[0] = 0
    stop = np.append(start[1:], fs.size)
    out = np.full(b.size - 1, np.nan)
    has = stop > start
    if np.any(has):
        idx = start[has]
        e = np.add.reduceat(ws * rs, idx)
        wsum = np.add.reduceat(ws, idx)
        out[has] = np.sqrt(e / np.where(wsum > 0, wsum, 1.0))
    return out, (stop - start)


def fit_targets(frames: np.ndarray, points: np.ndarray, fps: float, opt: SolveOptions, rays: dict | None = None,
                min_spacing_s: float = 0.05, max_spacing_s: float = 2.5, max_rounds: int = 24, progress=None):
    """Robust weighted cubic B-spline of the five effectors on one shared set of adaptive keyframes.

    * Weights: the paper's 1 / (w_j + 1) per effector sample (core.spline.paper_weights), raised to the
      filter-strength exponent (:func:`_strength`).
    * Keyframes: start from uniform knots ``max_spacing_s`` apart; each round fits every effector
      (core.spline.fit_lsq) and bisects, all at once, every span where some effector's weighted RMS residual
      exceeds ``sqrt(error_bound^2 + |sigma|^2 (1 + 2 sqrt(2 / n)))`` (sigma: that effector's noise level per
      axis, core.spline.estimate_noise; n: the samples in the span; the bound is on the residual norm over
      x, y, z; the sqrt(2 / n) term is twice the scatter of a noise-only residual), unless a half would be
      shorter than ``min_spacing_s`` (0.05 s, at least 2 frames): closer keys would follow the noise. One knot set for all effectors: a keyframe is a whole pose.
    * Single-view observations (``rays``, see :func:`single_view_rays`): where no triangulated point exists but
      one camera saw the effector, the closest point of that camera's ray to the current fit is used as a
      pseudo-observation (weight RAY_WEIGHT), re-computed every round; observations farther off the fit than
      the round's gate (RAY_GATES_PX, pixels) are left out. This alternates towards the least-squares fit of
      points and rays together, and keeps one-camera stretches (a gap in the other camera) on the real motion
      instead of a blind bridge.

    ``progress(fraction)`` is called after every effector fit (the number of rounds is estimated from the
    bisection depth; the fraction reaches 1 at the end).

    Returns
    -------
    splines : list of 5 core.spline.Spline (3 dims each)
    keyframes : array (K,), frames
    info : dict (rounds, single-view observations used)
    """
    from .spline import estimate_noise, fit_lsq, paper_weights

    f = frames.astype(np.float64)
    min_spacing = max(2.0, round(min_spacing_s * fps))
    n_eff = points.shape[1]
    ok = np.isfinite(points).all(axis=2)                                        # (F, 5)
    W = np.stack([_strength(paper_weights(points[:, j], ok[:, j], fps, frames=frames), ok[:, j],
                            opt.filter_strength) for j in range(n_eff)], axis=1)
    sigma = np.array([np.sqrt(np.sum(estimate_noise(points[:, j], ok[:, j]) ** 2)) for j in range(n_eff)])
    sigma = np.maximum(sigma, 1e-4)
    tol = np.sqrt(opt.error_bound ** 2 + sigma ** 2)
    step = max(max_spacing_s * fps, min_spacing)
    n = max(1, int(np.ceil((f[-1] - f[0]) / step)))
    b = np.unique(np.round(np.linspace(f[0], f[-1], n + 1)))
    X = np.where(ok[..., None], points, 0.0)
    Wa = W.copy()
    has_rays = rays is not None and rays["frame_index"].size > 0
    used_rays = 0
    report = progress or (lambda x: None)
    # fits expected: the first, one per round (the bisection depth, at least the ray gates), the ray settling;
    # linear up to 80 % of that, then approaching 1 (never stalls, a small jump at the end)
    depth = int(np.ceil(np.log2(max(step / max(min_spacing, 1.0), 2.0))))
    expected = n_eff * (1 + min(max_rounds, max(depth, len(RAY_GATES_PX) if has_rays else 0))
                        + (2 if has_rays else 0))
    done = [0]

    def fit_all(bk):
        # the five fits are independent and spend their time in numpy/LAPACK, which release the GIL: on long takes
        # they run two at a time (progress is still reported from this thread, in order)
        futures = None if pool is None else [pool.submit(fit_lsq, f, X[:, j], Wa[:, j], bk) for j in range(n_eff)]
        out = []
        for j in range(n_eff):
            out.append(futures[j].result() if futures else fit_lsq(f, X[:, j], Wa[:, j], bk))
            done[0] += 1
            x = done[0] / expected
            report(x if x <= 0.8 else 1.0 - 0.2 * np.exp(-(x - 0.8) / 0.2))
        return out

    def update_rays(splines, gate_px):
        nonlocal used_rays
        if not has_rays:
            return
        fi, ej = rays["frame_index"], rays["effector"]
        est = np.empty((fi.size, 3))
        for j in range(n_eff):
            m = ej == j
            if np.any(m):
                est[m] = splines[j](f[fi[m]])
        o, d = rays["origin"], rays["direction"]
        along = np.einsum("ij,ij->i", est - o, d)
        off_px = np.linalg.norm(est - (o + along[:, None] * d), axis=1) / np.maximum(along, 1e-6) * rays["focal"]
        foot = o + along[:, None] * d
        good = (along > 0) & (off_px <= gate_px)
        # clear the previous round's pseudo-observations, then set this round's
        Wa[fi, ej] = 0.0
        X[fi, ej] = 0.0
        X[fi[good], ej[good]] = foot[good]
        Wa[fi[good], ej[good]] = RAY_WEIGHT
        used_rays = int(good.sum())

    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="er-fit") if f.size >= PARALLEL_FIT_FRAMES else None
    try:
        splines = fit_all(b)
        rounds = 0
        for rounds in range(1, max_rounds + 1):
            update_rays(splines, RAY_GATES_PX[min(rounds - 1, len(RAY_GATES_PX) - 1)])
            splines = fit_all(b)
            bad = np.zeros(b.size - 1, dtype=bool)
            for j in range(n_eff):
                r2 = np.sum((X[:, j] - splines[j](f)) ** 2, axis=1)
                rms, count = _span_rms(b, f, r2, Wa[:, j])
                # the residual of a span of n noisy samples scatters around sigma by ~sqrt(2 / n): a span fails only
                # when its residual is above the bound by more than twice that scatter, so noise alone does not
                # split spans down to the minimum spacing
                margin = 1.0 + 2.0 * np.sqrt(2.0 / np.maximum(count, 1))
                bad |= rms ** 2 > opt.error_bound ** 2 + sigma[j] ** 2 * margin
            lo, hi = b[:-1][bad], b[1:][bad]
            mid = np.round((lo + hi) / 2)
            can = (mid - lo >= min_spacing) & (hi - mid >= min_spacing)
            if not np.any(can) and rounds >= len(RAY_GATES_PX):
                break
            b = np.union1d(b, mid[can])
        if has_rays:  # settle the pseudo-observations on the final knots
            for gate in RAY_GATES_PX[-1:] * 2:
                update_rays(splines, gate)
                splines = fit_all(b)
    finally:
        if pool is not None:
            pool.shutdown()
    report(1.0)
    return splines, b, {"rounds": rounds, "single_view_used": used_rays,
                        "single_view_available": int(rays["frame_index"].size) if has_rays else 0}


def clip_to_limits(spline, limits: JointLimits):
    """Clip the angle channels' B-spline coefficients into the joint-limit box.

    A B-spline lies in the convex hull of its coefficients, so with every coefficient inside [low, high] the
    channel never leaves its limits at any time, between keys included; the least-squares fit can overshoot a
    limit when the IK samples sit on it (a straight knee, an arm at its highest)."""
    from .spline import Spline

    c = np.array(spline.c, dtype=np.float64, copy=True)
    lo = limits.table[..., 0].reshape(-1)
    hi = limits.table[..., 1].reshape(-1)
    c[:, 3:] = np.clip(c[:, 3:], lo[None, :], hi[None, :])
    return Spline(spline.t, c, spline.k)


CLAMP_REPORT_M = 0.02
"""A reach or limit clamp is reported (diagnostics["clamped"]) only where the solved effector ends farther than this
from its target: after head-height scaling an actor's arms and legs are never exactly the character's, so a limb at
full stretch is "out of reach" by a centimetre or so in most frames, which tells the user nothing."""


def report_clamps(flags: np.ndarray, limb_error_m: np.ndarray) -> np.ndarray:
    """IK flags (F, 4) with REACH_CLAMPED / LIMIT_CLAMPED kept only where the limb's effector misses its target by
    more than CLAMP_REPORT_M (limb_error_m, shape (F, 4)); the other bits are kept as they are."""
    from .ik import LIMIT_CLAMPED, REACH_CLAMPED

    f = np.asarray(flags).astype(np.int64)
    clamp = REACH_CLAMPED | LIMIT_CLAMPED
    with np.errstate(invalid="ignore"):
        small = ~(np.asarray(limb_error_m) > CLAMP_REPORT_M)
    return np.where(small, f & ~clamp, f)
