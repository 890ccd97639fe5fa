# SPDX-License-Identifier: GPL-3.0-or-later
"""Frame synchronisation: a constant time offset between cameras from the tracks (effector image speeds)."""

from __future__ import annotations

import numpy as np

from ..data import Tracks2D
from ..errors import CaptureError, InputError

MIN_OVERLAP = 20
"""A lag is scored only when at least this many (frame, effector) speed pairs overlap."""


def image_speeds(tracks: Tracks2D) -> tuple[np.ndarray, np.ndarray]:
    """Speed of every effector in every camera, pixels per frame, on the consecutive frame range.

    Returns
    -------
    frames : array of int, shape (F,), frames[0]..frames[-1]
    speed : array, shape (C, F, 5); NaN where the effector is not seen in the frame or the one before
    """
    f = np.asarray(tracks.frames)
    full = np.arange(f[0], f[-1] + 1) if f.size else f
    P = np.full((len(tracks.cameras), full.size, 5, 2), np.nan)
    P[:, f - (f[0] if f.size else 0)] = np.where(tracks.confidence[..., None] > 0, tracks.points, np.nan)
    sp = np.full(P.shape[:3], np.nan)
    sp[:, 1:] = np.linalg.norm(np.diff(P, axis=1), axis=-1)
    return full, sp


def _score(a: np.ndarray, b: np.ndarray, lag: int) -> tuple[float, int]:
    """Mean over effectors of the Pearson correlation of a[t] and b[t + lag] (shape (F, 5) each), and the
    number of pairs used; NaN when fewer than MIN_OVERLAP."""
    F = a.shape[0]
    if lag >= 0:
        x, y = a[: F - lag], b[lag:]
    else:
        x, y = a[-lag:], b[: F + lag]
    rs, ws = [], []
    for e in range(a.shape[1]):
        ok = np.isfinite(x[:, e]) & np.isfinite(y[:, e])
        n = int(ok.sum())
        if n < 3:
            continue
        u, v = x[ok, e] - x[ok, e].mean(), y[ok, e] - y[ok, e].mean()
        den = np.sqrt((u * u).sum() * (v * v).sum())
        if den <= 0:
            continue
        rs.append(float((u * v).sum() / den))
        ws.append(n)
    n = int(sum(ws))
    if n < MIN_OVERLAP:
        return float("nan"), n
    return float(np.average(rs, weights=ws)), n


def estimate_offsets(tracks: Tracks2D, reference: int | str = 0, max_lag: int | None = None) -> dict:
    """Constant frame offset of every camera against a reference camera.

    For each lag in [-max_lag, max_lag] the effector image speeds of the camera are correlated with the
    reference's (:func:`_score`: Pearson correlation per effector over the frames both see, averaged
    weighted by the number of frames); the best integer lag is refined to a sub-frame value by fitting a
    parabola through the scores at lag - 1, lag, lag + 1. Image speeds are used (not positions) because
    they do not depend much on where the camera stands.

    Parameters
    ----------
    tracks : Tracks2D
    reference : int or str, camera index or name
    max_lag : int, optional, frames; default a quarter of the take (at most 300)

    Returns
    -------
    dict camera name -> {``offset``: float frames, ``lag``: int frames, ``score``: correlation at the
    peak (1 = identical speed profiles), ``n``: pairs used}. ``offset = d`` means that an event the
    reference shows at frame f appears in that camera at frame f + d (its frame numbers run d ahead:
    it started recording d frames earlier); the reference itself has 0.

    Raises
    ------
    CaptureError
        Too few frames, or no lag where the camera and the reference overlap.
    """
    names = list(tracks.cameras)
    ref = names.index(reference) if isinstance(reference, str) and reference in names else reference
    if not isinstance(ref, (int, np.integer)) or not 0 <= ref < len(names):
        raise InputError(f"reference camera {reference!r} is not one of {', '.join(names)}")
    frames, sp = image_speeds(tracks)
    F = frames.size
    if F < 2 * MIN_OVERLAP:
        raise CaptureError(f"too few frames ({F}) to estimate a time offset (need {2 * MIN_OVERLAP})",
                           path=tracks.source)
    L = int(min(300, F // 4)) if max_lag is None else int(max_lag)
    if L < 1 or L >= F - MIN_OVERLAP:
        raise InputError(f"max_lag must be between 1 and {F - MIN_OVERLAP - 1} frames here, got {max_lag!r}")
    out = {}
    for c, name in enumerate(names):
        if c == ref:
            out[name] = {"offset": 0.0, "lag": 0, "score": 1.0, "n": int(np.isfinite(sp[c]).sum())}
            continue
        lags = np.arange(-L, L + 1)
        sc = np.array([_score(sp[ref], sp[c], int(lag))[0] for lag in lags])
        if not np.isfinite(sc).any():
            raise CaptureError(f"camera '{name}' and the reference '{names[ref]}' never see the same effectors "
                               f"within {L} frames of each other: cannot synchronise", path=tracks.source)
        i = int(np.nanargmax(sc))
        off = float(lags[i])
        if 0 < i < lags.size - 1 and np.isfinite(sc[i - 1]) and np.isfinite(sc[i + 1]):
            a, b, cc = sc[i - 1], sc[i], sc[i + 1]
            den = a - 2 * b + cc
            if den < 0:
                off += float(np.clip(0.5 * (a - cc) / den, -0.5, 0.5))
        out[name] = {"offset": off, "lag": int(lags[i]), "score": float(sc[i]),
                     "n": _score(sp[ref], sp[c], int(lags[i]))[1]}
    return out


def apply_offsets(tracks: Tracks2D, offsets: dict) -> Tracks2D:
    """Shift frame numbers so that one frame number is one instant in every camera.

    Camera n is moved by ``-(round(offset_n) - min_m round(offset_m))``: the cameras whose frame numbers
    run ahead (the "later" ones) are shifted back onto the one that runs least ahead, which is not moved.
    Frames recorded before that camera started get negative numbers. The result spans the union of the
    shifted frames (NaN / 0 where a camera has none); the sub-frame part of each offset is reported,
    not applied.

    Parameters
    ----------
    tracks : Tracks2D
    offsets : dict camera name -> float (frames) or the dict of :func:`estimate_offsets`

    Returns
    -------
    Tracks2D with ``meta["sync"]`` = {camera: {``shift``: int frames applied, ``offset``: float,
    ``subframe``: the part not applied}}.
    """
    names = list(tracks.cameras)
    off = {}
    for n in names:
        v = offsets.get(n, 0.0)
        off[n] = float(v["offset"] if isinstance(v, dict) else v)
    for n in offsets:
        if n not in names:
            raise InputError(f"offset given for camera '{n}', which has no tracks (cameras: {', '.join(names)})")
    r = {n: int(np.round(o)) for n, o in off.items()}
    base = min(r.values())
    shift = {n: -(r[n] - base) for n in names}
    f = np.asarray(tracks.frames)
    new_f = sorted({int(x) + shift[n] for n in names for x in f})
    pos = {x: i for i, x in enumerate(new_f)}
    C, F = len(names), len(new_f)
    pts = np.full((C, F, 5, 2), np.nan)
    conf = np.zeros((C, F, 5))
    for c, n in enumerate(names):
        idx = np.array([pos[int(x) + shift[n]] for x in f], dtype=np.int64)
        pts[c, idx] = tracks.points[c]
        conf[c, idx] = tracks.confidence[c]
    seen = np.any(conf > 0, axis=(0, 2)) | np.any(np.isfinite(pts[..., 0]), axis=(0, 2))
    keep = seen if seen.any() else np.ones(F, dtype=bool)
    meta = dict(tracks.meta)
    meta["sync"] = {n: {"shift": shift[n], "offset": off[n], "subframe": off[n] - r[n]} for n in names}
    return Tracks2D(cameras=tracks.cameras, frames=np.array(new_f)[keep], points=pts[:, keep],
                    confidence=conf[:, keep], fps=tracks.fps, source=tracks.source, meta=meta)


def format_offsets(offsets: dict, reference: str) -> str:
    """One line per camera for the terminal."""
    lines = []
    for n, o in offsets.items():
        if n == reference:
            continue
        lines.append(f"camera '{n}' runs {o['offset']:+.2f} frames against '{reference}' (correlation "
                     f"{o['score']:.2f}; shifted by {o['lag']:+d}, sub-frame part {o['offset'] - o['lag']:+.2f} "
                     "not applied)")
    return "\n".join(lines)
