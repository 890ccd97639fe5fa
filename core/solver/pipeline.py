# SPDX-License-Identifier: GPL-3.0-or-later
"""The solve as a declared list of stages: capture -> triangulate -> align -> remove large errors -> scale ->
reach constraints -> robust B-spline of the targets -> IK at the keyframes -> robust B-spline of the 15 channels
-> result (docs/pipeline.md, docs/architecture.md)."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..body import Body, standing_foot_height
from ..cameras import check_rig
from ..data import Capture, Tracks2D, Tracks3D
from ..errors import CalibrationError, CaptureError, InputError, option_ref
from ..fileio import MAX_METRES, MAX_PIXELS
from ..motion import Motion
from ..names import EFFECTORS
from .align import align, align_cameras, apply_alignment
from .channels import fit_channels, ik_sample_times
from .constraints import actor_head_height, reach_constraints, scale_factor
from .ik import solve_ik
from .options import SolveOptions
from .outliers import REACH_CODE, remove_large_errors
from .result import effector_diagnostics
from .targets import fit_targets, single_view_rays, transform_rays
from .triangulate import triangulate


@dataclass(frozen=True)
class Stage:
    """One step of the solve.

    Attributes
    ----------
    name : str
        Its name in ``Motion.info["timings_s"]`` and in the docs.
    run : callable(state, progress)
        Reads what it needs from the SolveState, calls the stage's algorithm with plain arrays and numbers,
        writes what it produced back; ``progress(fraction of this stage)`` for long stages.
    weight : int
        Its share of the progress bar (relative, from the stage times of a one-hour take).
    """

    name: str
    run: Callable
    weight: int


@dataclass
class SolveState:
    """What the stages hand on to each other during one solve (arrays have the frame axis first).

    Filled in stage order: ``frames`` (F,), ``raw`` (F, 5, 3) calibration world, ``error`` (F, 5) px, ``tri``
    (core.solver.triangulate.Triangulation or None), ``cameras``; ``alignment``, ``points`` (F, 5, 3) model
    frame; ``reasons`` (F, 5) removal codes, ``clean``; ``scale``, ``character`` (character scale); ``fit``
    (after the reach constraints); ``splines``, ``knots``, ``targets`` (F, 5, 3); ``ik_times``, ``ik_rate``,
    ``ik_channels``; ``channel_spline``, ``channels`` (F, 15); ``motion``.
    """

    capture: Capture
    body: Body
    options: SolveOptions
    fps: float
    diag: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    frames: np.ndarray | None = None
    raw: np.ndarray | None = None
    error: np.ndarray | None = None
    tri: object = None
    cameras: list | None = None
    alignment: object = None
    points: np.ndarray | None = None
    reasons: np.ndarray | None = None
    clean: np.ndarray | None = None
    scale: float = 1.0
    character: np.ndarray | None = None
    fit: np.ndarray | None = None
    splines: list | None = None
    knots: np.ndarray | None = None
    targets: np.ndarray | None = None
    ik_times: np.ndarray | None = None
    ik_rate: float = 0.0
    ik_channels: np.ndarray | None = None
    channel_spline: object = None
    channels: np.ndarray | None = None
    motion: Motion | None = None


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


# -- the stages -------------------------------------------------------------------------------------------------

def _triangulate(st: SolveState, progress) -> None:
    """1. Triangulation of the 2-D tracks (or the 3-D tracks as they are), on consecutive frames."""
    cap = st.capture
    if cap.tracks3d is not None:
        st.frames, (st.raw, st.error) = _consecutive(cap.tracks3d.frames, [
            cap.tracks3d.points, np.full(cap.tracks3d.points.shape[:2], np.nan)])
        st.diag["n_views"] = None
    else:
        if cap.cameras is None or cap.tracks2d is None:
            raise InputError("the capture has neither 3-D tracks nor cameras + 2-D tracks")
        st.tri = triangulate_chunked(cap.cameras, cap.tracks2d, st.options.max_reprojection_px, progress=progress)
        views = np.moveaxis(st.tri.views, 0, -1)  # (F, 5, C)
        st.frames, (st.raw, st.error, views) = _consecutive(st.tri.frames, [st.tri.points, st.tri.error,
                                                                             views.astype(np.int8)])
        st.cameras = list(cap.cameras)
        st.diag["views"] = views.sum(axis=-1)
        st.diag["reprojection_px"] = st.error
        st.info["cameras_used"] = [c.name for c in st.cameras]
    if st.frames.size < 4:
        raise CaptureError(f"the take has {st.frames.size} frame(s): at least 4 are needed")
    for j, name in enumerate(EFFECTORS):
        if not np.any(np.isfinite(st.raw[:, j, 0])):
            raise CaptureError(f"effector '{name}' is never seen (in at least two cameras) in the whole take")


def _align(st: SolveState, progress) -> None:
    """2. World alignment: the capture's world -> the model frame (Z up, floor z = 0, facing -Y)."""
    foot_ratio = standing_foot_height(st.body) / st.body.head_height
    st.alignment = align(st.raw, mode=st.options.align, up=st.options.up, foot_height_ratio=foot_ratio,
                         cameras=st.cameras)
    st.points = apply_alignment(st.alignment, st.raw)
    if st.cameras is not None:
        st.cameras = align_cameras(st.alignment, st.cameras)
    st.info["alignment"] = st.alignment.to_dict()


def _outliers(st: SolveState, progress) -> None:
    """3. Large-error removal (reprojection, spikes, speed)."""
    removed, st.reasons = remove_large_errors(st.frames, st.points, st.error, st.fps,
                                              max_error_px=st.options.max_reprojection_px)
    st.clean = np.where(removed[..., None], np.nan, st.points)


def _scale(st: SolveState, progress) -> None:
    """4. Scaling by the ratio of head heights (the paper)."""
    h_actor, hinfo = actor_head_height(st.clean)
    st.scale = scale_factor(h_actor, st.body) if st.options.scale_mode == "head_height" else 1.0
    st.character = st.clean / st.scale
    st.info["scale"] = {"actor_head_height": h_actor, "character_head_height": st.body.head_height,
                        "factor": st.scale, **hinfo}


def _reach(st: SolveState, progress) -> None:
    """5. Body-length constraints: hands and feet out of reach for a moment are dropped."""
    dropped, reach_ratio = reach_constraints(st.character, st.body, st.options.reach_tolerance, fps=st.fps)
    st.reasons = np.where(dropped & (st.reasons == 0), REACH_CODE, st.reasons)
    st.fit = np.where(dropped[..., None], np.nan, st.character)
    st.diag["removed"] = st.reasons
    st.diag["reach_ratio"] = reach_ratio


def _fit_targets(st: SolveState, progress) -> None:
    """6. Robust weighted B-spline of the targets on adaptive keyframes (fills removed frames; one-camera rays)."""
    rays = None
    if st.tri is not None:
        rays = single_view_rays(st.tri, st.capture.cameras)
        fidx = np.searchsorted(st.frames, st.tri.frames)[rays["frame_index"]]
        rays = transform_rays(dict(rays, frame_index=fidx), st.alignment.rotation, st.alignment.translation,
                              st.scale)
    st.splines, st.knots, st.info["fit_targets"] = fit_targets(
        st.frames, st.fit, st.fps, st.options.error_bound, st.options.filter_strength, rays, progress=progress)
    ft = st.frames.astype(np.float64)
    st.targets = np.stack([sp(ft) for sp in st.splines], axis=1)


def _ik(st: SolveState, progress) -> None:
    """7. IK at the keyframes (plus two samples per span), or at every frame."""
    st.ik_times, st.ik_rate = ik_sample_times(st.frames, st.knots, st.fps, st.options.ik_every_frame)
    st.ik_channels, _ = solve_ik(np.stack([sp(st.ik_times) for sp in st.splines], axis=1), st.body,
                                 st.options.limits)


def _fit_channels(st: SolveState, progress) -> None:
    """8. Robust weighted B-spline of the 15 channels on the same keyframes, inside the joint limits."""
    st.channel_spline = fit_channels(st.ik_times, st.ik_channels, st.knots, st.ik_rate,
                                     st.options.filter_strength, st.options.limits)
    st.channels = st.channel_spline(st.frames.astype(np.float64))


def _result(st: SolveState, progress) -> None:
    """9. The Motion and its diagnostics (FK of the channels, distance to the targets, IK clamps)."""
    effectors, d = effector_diagnostics(st.channels, st.targets, st.body, st.options.limits)
    st.diag.update(d)
    st.info["raw"] = st.points / st.scale
    st.info["cameras"] = st.cameras
    st.info["timings_s"] = st.timings
    st.info["keys"] = int(st.knots.size)
    st.motion = Motion(st.fps, st.frames, st.channels, st.channel_spline, st.targets, effectors, st.body,
                       st.diag, st.info)


STAGES = (
    Stage("triangulate", _triangulate, 130),
    Stage("align", _align, 15),
    Stage("outliers", _outliers, 105),
    Stage("scale", _scale, 5),
    Stage("reach", _reach, 5),
    Stage("fit_targets", _fit_targets, 620),
    Stage("ik", _ik, 50),
    Stage("fit_channels", _fit_channels, 15),
    Stage("result", _result, 55),
)
"""The solve, in order. Weights: the stage times of a one-hour take (benchmarks/bench_core.py), per mille."""


def stage_ranges(stages=STAGES) -> dict[str, tuple[float, float]]:
    """``{name: (start, end)}``: each stage's share of the progress bar, from the weights of ``stages``."""
    total = float(sum(s.weight for s in stages))
    out, acc = {}, 0
    for s in stages:
        out[s.name] = (acc / total, (acc + s.weight) / total)
        acc += s.weight
    return out


STAGE_END = {name: end for name, (_, end) in stage_ranges().items()}
"""Progress fraction at the end of each stage (computed from STAGES)."""


def frame_rate(capture: Capture, options: SolveOptions) -> tuple[float, str]:
    """The take's frame rate and where it came from: the input's own rate wins ("input"); else the fps option
    ("option"); neither -> InputError naming the option."""
    if capture.fps:
        return float(capture.fps), "input"
    if options.fps:
        return float(options.fps), "option"
    raise InputError(f"the input has no frame rate: set the frame rate ({option_ref('fps')})", option="fps")


def solve(capture: Capture, body: Body, options: SolveOptions | None = None, progress=None) -> Motion:
    """Run the STAGES on a capture for a character body.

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
    Motion, with ``info["timings_s"]`` {stage name: seconds} and ``info["fps_source"]`` "input" or "option"
    (plus ``info["fps_option_unused"]`` when the option was set but the input had its own rate).
    """
    opt = options or SolveOptions()
    opt.check()
    report = monotonic_progress(progress)
    t0 = time.perf_counter()
    fps, source = frame_rate(capture, opt)
    check_capture(capture, fps)
    st = SolveState(capture, body, opt, fps, info={"fps_source": source})
    if source == "input" and opt.fps and float(opt.fps) != fps:
        st.info["fps_option_unused"] = float(opt.fps)
    for stage, (lo, hi) in zip(STAGES, stage_ranges().values()):
        stage.run(st, _range(report, lo, hi))
        t1 = time.perf_counter()
        st.timings[stage.name] = round(t1 - t0, 4)
        t0 = t1
        report(hi)
    return st.motion


TRIANGULATE_CHUNK_FRAMES = 10000
"""Frames triangulated per call (a progress report after each; the points are independent per frame)."""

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
    """core.solver.triangulate.triangulate over ``chunk_frames`` frames at a time (default TRIANGULATE_CHUNK_FRAMES),
    calling ``progress(fraction done)`` after each chunk; the result equals one call on the whole take."""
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
    core.fileio); a valid rig (core.cameras.check_rig); frame numbers whose range is at most
    ``MAX_GAP_FACTOR * F + MAX_GAP_FRAMES`` frames (a take with F frames numbered 0 and 10^12 would
    otherwise fill a terabyte-long timeline).
    """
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
