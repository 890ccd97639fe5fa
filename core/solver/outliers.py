# SPDX-License-Identifier: GPL-3.0-or-later
"""Stage 3: remove the rare large errors (bad reprojection, spikes, impossible speeds) before fitting."""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from ..errors import InputError
from ..names import EFFECTORS
from .options import default

KEPT = 0
"""Reason code: the sample is kept."""
MISSING = 1
"""Reason code: the sample was already missing (NaN); not part of the removal mask."""
REPROJECTION = 2
"""Reason code: its reprojection error is above ``max_error_px``."""
SPIKE = 3
"""Reason code: it deviates from the running median by more than the local threshold."""
SPEED = 4
"""Reason code: reaching it and leaving it both need a speed above the physical limit."""

REACH_CODE = 5
"""Reason code reserved for stage 5 (core.solver.constraints): farther from its shoulder/hip than the limb reaches.
This module never sets it; the pipeline does, so that one (F, 5) array tells why each sample went."""

REASONS = {KEPT: "kept", MISSING: "missing", REPROJECTION: "reprojection error", SPIKE: "spike", SPEED: "speed",
           REACH_CODE: "out of reach"}
"""Reason code -> label, for reports."""

REASON_CODES = {label: code for code, label in REASONS.items()}
"""Label -> reason code."""
WINDOW_S = 0.1
"""Default running-median window, seconds (at least 5 samples)."""
SCALE_WINDOW_S = 0.5
"""Default window of the local robust scale (median of the deviations), seconds (at least 11 samples)."""
K_SCALE = 6.0
"""Default multiple of the local scale a deviation must exceed to be a spike."""
MIN_DEVIATION_M = 0.05
"""Default absolute floor: deviations below this are never spikes, metres."""
MAX_SPEED_MPS = (8.0, 15.0, 15.0, 15.0, 15.0)
"""Default physical speed limits per effector (EFFECTORS order), metres per second."""
_MIN_IN_WINDOW = 3


def _nanmedian_last(win: np.ndarray) -> np.ndarray:
    """Median along the last axis ignoring NaN (NaN where fewer than 3 finite values), vectorised."""
    win = np.sort(win, axis=-1)                                              # NaN sorts last
    n = np.isfinite(win).sum(axis=-1)
    lo = np.take_along_axis(win, np.maximum((n - 1) // 2, 0)[..., None], axis=-1)[..., 0]
    hi = np.take_along_axis(win, np.maximum(n // 2, 0)[..., None], axis=-1)[..., 0]
    med = 0.5 * (lo + hi)
    med[n < _MIN_IN_WINDOW] = np.nan
    return med


def _windows(x: np.ndarray, width: int) -> np.ndarray:
    """Centred windows along axis 0 of x (L, ...), NaN past the ends: shape (L, ..., width)."""
    h = width // 2
    pad = np.full((h,) + x.shape[1:], np.nan)
    return sliding_window_view(np.concatenate([pad, x, pad], axis=0), width, axis=0)


def _running_nanmedian(x: np.ndarray, width: int, idx: np.ndarray | None = None) -> np.ndarray:
    """Centred running median along axis 0 of x (L, ...) ignoring NaN; ``width`` odd; only at the
    rows ``idx`` when given (shape (len(idx), ...))."""
    win = _windows(x, width)
    return _nanmedian_last(win if idx is None else win[idx])


def _symmetric_running_median(p: np.ndarray, width: int, idx: np.ndarray | None = None) -> np.ndarray:
    """Running median of points p (L, 3) per coordinate over the samples ``i`` and the pairs
    ``(i - j, i + j)`` whose two members are both present (symmetric deletion).

    A plain running median of a fast monotonic motion shifts by a whole sample step when one side
    of the window lacks a sample; with symmetric deletion a linear motion gives its exact value.
    Where fewer than 3 values remain (next to gaps or removed spikes) the window is widened to
    ``2 width - 1``; where that is still too few (one-sided: a gap's edge, the ends of the take) the centre is
    predicted by a least-squares line through its neighbours (a one-sided median lags fast motion).
    NaN where p is missing. Only at the rows ``idx`` when given.
    """
    def sym_median(win):                                                     # win (n, 3, W)
        ok = np.isfinite(win).all(axis=1)                                    # (n, W)
        return _nanmedian_last(np.where((ok & ok[:, ::-1])[:, None, :], win, np.nan))

    rows = np.arange(p.shape[0]) if idx is None else np.asarray(idx)
    win = _windows(p, width)[rows]
    med = sym_median(win)
    present = np.isfinite(p[rows]).all(axis=1)
    med[~present] = np.nan
    redo = np.flatnonzero(np.isnan(med[:, 0]) & present)
    if redo.size:
        med[redo] = sym_median(_windows(p, 2 * width - 1)[rows[redo]])
        still = redo[np.isnan(med[redo, 0])]
        if still.size:
            med[still] = _one_sided_prediction(_windows(p, 2 * width - 1)[rows[still]])
    return med


def _one_sided_prediction(win: np.ndarray) -> np.ndarray:
    """Where a window has samples on one side only (a gap's edge, an end of the take), predict the centre sample
    from its neighbours by a least-squares line through them (the centre itself left out): a one-sided median
    lags a fast motion by half a window and would call the first samples after a gap spikes.

    win : (n, 3, W) windows, NaN = missing. Returns (n, 3): of the line and the plain median of the window, the
    one nearer the centre sample (the median where fewer than 2 neighbours)."""
    n, _, W = win.shape
    c = W // 2
    t = np.arange(W, dtype=np.float64) - c
    ok = np.isfinite(win).all(axis=1)                                         # (n, W)
    ok[:, c] = False
    cnt = ok.sum(axis=1)
    wt = ok.astype(np.float64)
    st = (wt * t).sum(1)
    stt = (wt * t * t).sum(1)
    z = np.where(ok[:, None, :], win, 0.0)
    sy = z.sum(axis=2)                                                        # (n, 3)
    sty = (z * t).sum(axis=2)
    den = cnt * stt - st * st
    with np.errstate(invalid="ignore", divide="ignore"):
        slope = (cnt[:, None] * sty - st[:, None] * sy) / den[:, None]
        icpt = (sy - slope * st[:, None]) / cnt[:, None]                     # the line's value at the centre
    line = np.where(((cnt >= 2) & (den > 0))[:, None], icpt, np.nan)
    med = _nanmedian_last(win)
    # of the line and the plain median, the one nearer the sample: a sample is a spike only when it is far from
    # both (the line follows fast motion, the median stays put when a neighbour is itself a spike)
    centre = win[:, :, c]
    d_line = np.linalg.norm(line - centre, axis=1)
    d_med = np.linalg.norm(med - centre, axis=1)
    use_line = np.isfinite(d_line) & ~(d_med <= d_line)                       # also where the median is NaN
    return np.where(use_line[:, None], line, med)


def _odd(seconds: float, fps: float, minimum: int) -> int:
    n = int(round(seconds * fps))
    return max(minimum, n + 1 - n % 2)


def _check(frames, points, error_px, fps, max_speed_mps):
    frames = np.asarray(frames)
    points = np.asarray(points, dtype=np.float64)
    E = len(EFFECTORS)
    if frames.ndim != 1 or not np.issubdtype(frames.dtype, np.integer):
        raise InputError(f"frames must be a 1-D array of integers, got shape {frames.shape} dtype {frames.dtype}")
    F = frames.size
    if F and np.any(np.diff(frames) <= 0):
        i = int(np.argmax(np.diff(frames) <= 0))
        raise InputError(f"frame numbers must increase strictly (frame {frames[i]} then {frames[i + 1]})")
    if points.shape != (F, E, 3):
        raise InputError(f"points must have shape {(F, E, 3)} (frames, effectors, xyz), got {points.shape}")
    if error_px is not None:
        error_px = np.asarray(error_px, dtype=np.float64)
        if error_px.shape != (F, E):
            raise InputError(f"error_px must have shape {(F, E)}, got {error_px.shape}")
    if fps is None or not np.isfinite(fps) or fps <= 0:
        raise InputError(f"fps must be a positive frame rate, got {fps!r}")
    vmax = np.broadcast_to(np.asarray(max_speed_mps, dtype=np.float64), (E,)).copy()
    if np.any(~(vmax > 0)):
        raise InputError(f"max_speed_mps must be positive (one value, or one per effector {EFFECTORS}), "
                         f"got {max_speed_mps!r}")
    if F and frames[-1] - frames[0] + 1 > 20 * F + 10000:
        raise InputError(f"frame numbers are too sparse ({F} frames spread over {frames[-1] - frames[0] + 1}): "
                         "renumber the take")
    return frames.astype(np.int64), points, error_px, float(fps), vmax


def _speed_flags(t: np.ndarray, p: np.ndarray, ok: np.ndarray, vmax: float) -> np.ndarray:
    """Samples (among ``ok``) that both arrive and leave faster than vmax.

    The first (last) kept sample is flagged when leaving it (arriving at it) is too fast while the
    next step is not (else the neighbour is the culprit). With fewer than 3 samples nothing is.
    """
    out = np.zeros(ok.shape, dtype=bool)
    idx = np.flatnonzero(ok)
    if idx.size < 3:
        return out
    fast = np.linalg.norm(np.diff(p[idx], axis=0), axis=1) > vmax * np.diff(t[idx])   # (m - 1,)
    hit = np.zeros(idx.size, dtype=bool)
    hit[1:-1] = fast[:-1] & fast[1:]
    hit[0] = fast[0] and not fast[1]
    hit[-1] = fast[-1] and not fast[-2]
    out[idx[hit]] = True
    return out


def _spikes(p: np.ndarray, kept: np.ndarray, w: int, ws: int, k: float, floor: float, passes: int = 6) -> None:
    """Clear ``kept`` (L,) at the spikes of p (L, 3) on the dense frame grid.

    Each pass removes, among samples whose deviation from the symmetric running median exceeds
    ``max(k * scale, floor)``, those that are the largest (relative to the threshold) within the
    half window: a spike drags its neighbours' medians, so they are judged again once it is gone.
    """
    from scipy.ndimage import maximum_filter1d

    q = np.where(kept[:, None], p, np.nan)
    dev = np.linalg.norm(q - _symmetric_running_median(q, w), axis=1)        # NaN where unknown
    scale = np.nan_to_num(_running_nanmedian(dev[:, None], ws)[:, 0], nan=0.0)
    for _ in range(passes):
        ratio = np.nan_to_num(dev / np.maximum(k * scale, floor), nan=0.0)
        cand = ratio > 1.0
        if not cand.any():
            return
        gone = cand & (ratio >= maximum_filter1d(ratio, size=w, mode="constant", cval=0.0))
        kept[gone] = False
        q[gone] = np.nan
        # only the samples whose windows hold a removed one change: recompute there
        near = np.flatnonzero(maximum_filter1d(gone.astype(np.uint8), size=2 * w - 1, mode="constant"))
        dev[near] = np.linalg.norm(q[near] - _symmetric_running_median(q, w, near), axis=1)
        wide = np.zeros(dev.shape, dtype=np.uint8)
        wide[near] = 1
        near_s = np.flatnonzero(maximum_filter1d(wide, size=ws, mode="constant"))
        scale[near_s] = np.nan_to_num(_running_nanmedian(dev[:, None], ws, near_s)[:, 0], nan=0.0)


def remove_large_errors(
    frames: np.ndarray,
    points: np.ndarray,
    error_px: np.ndarray | None,
    fps: float,
    *,
    max_error_px: float = default("max_reprojection_px"),
    window_s: float = WINDOW_S,
    scale_window_s: float = SCALE_WINDOW_S,
    k: float = K_SCALE,
    min_deviation_m: float = MIN_DEVIATION_M,
    max_speed_mps=MAX_SPEED_MPS,
) -> tuple[np.ndarray, np.ndarray]:
    """Find the samples to remove before fitting (the paper: small jitter stays, large errors go).

    Three tests, in this order (a sample gets the code of the first that removes it):

    1. ``REPROJECTION``: ``error_px > max_error_px`` (default: the triangulation's own threshold,
       so the two-view points it kept with a large error go here).
    2. ``SPIKE``: with ``m`` the centred running median (per coordinate, ``window_s``, at least 5
       samples, NaN ignored) of the samples still kept and ``d = |p - m|``, a spike has
       ``d > max(k * s, min_deviation_m)`` where ``s`` is the running median of ``d`` over
       ``scale_window_s`` (the local robust scale). A smooth motion's deviation from its running
       median is bounded by ``a T^2 / 8`` (acceleration a, half-window T): 3 cm for 100 m/s^2 with
       the default 0.1 s window, below the 5 cm floor, so fast swings and kicks stay.
    3. ``SPEED``: among the samples still kept, one whose speed from the previous kept sample AND to
       the next one both exceed ``max_speed_mps`` (at either end of the take: the one side).

    Time is ``frames / fps``, so gaps in ``frames`` are honoured; windows are in frames of the
    dense frame range.

    Parameters
    ----------
    frames : array of int, shape (F,), strictly increasing
    points : array, shape (F, 5, 3), metres; NaN = missing
    error_px : array, shape (F, 5), pixels, or None
        Reprojection error (e.g. ``Triangulation.error``); None skips test 1. NaN = unknown (kept).
    fps : float
    max_error_px, window_s, scale_window_s, k, min_deviation_m : float
    max_speed_mps : float or sequence of 5 floats, metres per second (EFFECTORS order)

    Returns
    -------
    mask : array of bool, shape (F, 5)
        True for the samples this stage removes (missing samples are not in it).
    reasons : array of int8, shape (F, 5)
        ``KEPT``, ``MISSING``, ``REPROJECTION``, ``SPIKE`` or ``SPEED`` per sample.
    """
    frames, points, error_px, fps, vmax = _check(frames, points, error_px, fps, max_speed_mps)
    F, E = points.shape[:2]
    reasons = np.zeros((F, E), dtype=np.int8)
    missing = ~np.isfinite(points).all(axis=-1)
    reasons[missing] = MISSING
    if error_px is not None:
        reasons[~missing & (error_px > max_error_px)] = REPROJECTION
    if F == 0:
        return np.zeros((0, E), dtype=bool), reasons

    L = int(frames[-1] - frames[0] + 1)
    pos = frames - frames[0]
    t = frames / fps
    w = _odd(window_s, fps, 5)
    ws = _odd(scale_window_s, fps, 11)
    dense = np.full((L, E, 3), np.nan)
    dense[pos] = points
    for e in range(E):
        kept = np.zeros(L, dtype=bool)
        kept[pos] = reasons[:, e] == KEPT
        _spikes(dense[:, e], kept, w, ws, k, min_deviation_m)                # clears kept at spikes
        spike = ~kept[pos] & (reasons[:, e] == KEPT)
        reasons[spike, e] = SPIKE
        fast = _speed_flags(t, points[:, e], reasons[:, e] == KEPT, vmax[e])
        reasons[fast, e] = SPEED
    return reasons >= REPROJECTION, reasons


def removal_summary(reasons: np.ndarray) -> dict:
    """Counts per effector and reason label, ``{"Head": {"kept": n, "missing": n, ...}, ...}``."""
    r = np.asarray(reasons)
    return {name: {label: int(np.sum(r[:, e] == code)) for code, label in REASONS.items()}
            for e, name in enumerate(EFFECTORS)}
