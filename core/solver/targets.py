# SPDX-License-Identifier: GPL-3.0-or-later
"""Stage 6, the target fit: one robust cubic B-spline per effector on one shared set of adaptive keyframes, with
the observations only one camera saw as rays (docs/spline.md)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .spline import estimate_noise, fit_lsq, paper_weights, strength_weights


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


def span_rms(b: np.ndarray, f: np.ndarray, r2: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted RMS residual per knot span, and the number of samples per span.

    Parameters
    ----------
    b : array, shape (K,), frames: the knots (span j is [b_j, b_{j+1}), the last one closed)
    f : array, shape (F,), frames, increasing
    r2 : array, shape (F,): squared residual norms
    w : array, shape (F,): weights (0 = not used)

    Returns
    -------
    rms : array, shape (K - 1,): ``sqrt(sum w r2 / sum w)`` over the used samples of each span; NaN where none
    count : array of int, shape (K - 1,): used samples per span
    """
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


def fit_targets(frames: np.ndarray, points: np.ndarray, fps: float, error_bound: float, filter_strength: float,
                rays: dict | None = None, min_spacing_s: float = 0.05, max_spacing_s: float = 2.5, max_rounds: int = 24,
                progress=None):
    """Robust weighted cubic B-spline of the five effectors on one shared set of adaptive keyframes.

    * Weights: the paper's 1 / (w_j + 1) per effector sample (core.solver.spline.paper_weights), raised to the
      filter-strength exponent (core.solver.spline.strength_weights).
    * Keyframes: start from uniform knots ``max_spacing_s`` apart; each round fits every effector
      (core.solver.spline.fit_lsq) and bisects, all at once, every span where some effector's weighted RMS residual
      exceeds ``sqrt(error_bound^2 + |sigma|^2 (1 + 2 sqrt(2 / n)))`` (sigma: that effector's noise level per
      axis, core.solver.spline.estimate_noise; n: the samples in the span; the bound is on the residual norm over
      x, y, z; the sqrt(2 / n) term is twice the scatter of a noise-only residual), unless a half would be
      shorter than ``min_spacing_s`` (0.05 s, at least 2 frames): closer keys would follow the noise. One knot set for all effectors: a keyframe is a whole pose.
    * Single-view observations (``rays``, see :func:`single_view_rays`): where no triangulated point exists but
      one camera saw the effector, the closest point of that camera's ray to the current fit is used as a
      pseudo-observation (weight RAY_WEIGHT), re-computed every round; observations farther off the fit than
      the round's gate (RAY_GATES_PX, pixels) are left out. This alternates towards the least-squares fit of
      points and rays together, and keeps one-camera stretches (a gap in the other camera) on the real motion
      instead of a blind bridge.

    Parameters
    ----------
    frames : array of int, shape (F,), consecutive
    points : array, shape (F, E, 3), metres (model frame, character scale); NaN = missing
    fps : float
    error_bound : float, metres (SolveOptions.error_bound)
    filter_strength : float, 0..1 (SolveOptions.filter_strength)
    rays : dict or None, see :func:`single_view_rays` (in the same frame as ``points``)
    min_spacing_s, max_spacing_s : float, seconds
    max_rounds : int

    ``progress(fraction)`` is called after every effector fit (the number of rounds is estimated from the
    bisection depth; the fraction reaches 1 at the end).

    Returns
    -------
    splines : list of E core.curve.Spline (3 dims each)
    keyframes : array (K,), frames
    info : dict (rounds, single-view observations used)
    """

    f = frames.astype(np.float64)
    min_spacing = max(2.0, round(min_spacing_s * fps))
    n_eff = points.shape[1]
    ok = np.isfinite(points).all(axis=2)                                        # (F, 5)
    W = np.stack([strength_weights(paper_weights(points[:, j], ok[:, j], fps, frames=frames), ok[:, j],
                                   filter_strength) for j in range(n_eff)], axis=1)
    sigma = np.array([np.sqrt(np.sum(estimate_noise(points[:, j], ok[:, j]) ** 2)) for j in range(n_eff)])
    sigma = np.maximum(sigma, 1e-4)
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
                rms, count = span_rms(b, f, r2, Wa[:, j])
                # the residual of a span of n noisy samples scatters around sigma by ~sqrt(2 / n): a span fails only
                # when its residual is above the bound by more than twice that scatter, so noise alone does not
                # split spans down to the minimum spacing
                margin = 1.0 + 2.0 * np.sqrt(2.0 / np.maximum(count, 1))
                bad |= rms ** 2 > error_bound ** 2 + sigma[j] ** 2 * margin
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
