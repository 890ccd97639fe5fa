# SPDX-License-Identifier: GPL-3.0-or-later
"""Stage 1: confidence-weighted linear triangulation with worst-view rejection (docs/pipeline_stages_1_3.md)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..cameras import Camera
from ..data import Tracks2D
from ..errors import CaptureError, InputError
from ..names import EFFECTORS
from .options import default

MIN_ANGLE_DEG = 0.5
"""Default smallest triangulation angle: the widest pair of used rays must open at least this much."""

MIN_CONFIDENCE = 0.0
"""Default confidence a view must exceed to take part (0: every detection with a positive confidence)."""


@dataclass
class Triangulation:
    """The result of stage 1 for a whole take.

    Attributes
    ----------
    frames : array of int, shape (F,)
    points : array, shape (F, 5, 3), metres, calibration world; NaN where fewer than two views agree
    error : array, shape (F, 5), pixels
        RMS reprojection error over the views used; NaN where ``points`` is NaN. A point left with two
        views whose error is still above ``max_error_px`` is kept: stage 3 (core.solver.outliers) removes it.
    view_error : array, shape (C, F, 5), pixels
        Reprojection error of ``points`` in every camera that saw the effector, used or not (NaN where
        not seen or where ``points`` is NaN).
    views : array of bool, shape (C, F, 5)
        The views used for each point.
    n_views : array of int, shape (F, 5)
        ``views.sum(0)``.
    cameras : tuple of Camera
        The calibration cameras in the order of ``single_view.cameras``.
    single_view : Tracks2D
        The 2-D observations the points were made from, unchanged, so that later stages can use
        observations no second camera confirms (e.g. a hand seen by one camera constrains a ray).
    max_error_px, min_confidence : float
        The settings used.
    """

    frames: np.ndarray
    points: np.ndarray
    error: np.ndarray
    view_error: np.ndarray
    views: np.ndarray
    n_views: np.ndarray
    cameras: tuple
    single_view: Tracks2D
    max_error_px: float = default("max_reprojection_px")
    min_confidence: float = MIN_CONFIDENCE


def _check_inputs(cameras, uv, confidence) -> tuple[list, np.ndarray, np.ndarray]:
    cams = list(cameras)
    for i, c in enumerate(cams):
        if not isinstance(c, Camera):
            raise InputError(f"cameras[{i}] must be a core.cameras.Camera, got {type(c).__name__}")
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim != 3 or uv.shape[0] != len(cams) or uv.shape[2] != 2:
        raise InputError(f"uv must have shape (C={len(cams)}, N, 2), got {uv.shape}")
    if confidence is None:
        conf = np.where(np.all(np.isfinite(uv), axis=-1), 1.0, 0.0)
    else:
        conf = np.asarray(confidence, dtype=np.float64)
        if conf.shape != uv.shape[:2]:
            raise InputError(f"confidence must have shape {uv.shape[:2]} (C, N), got {conf.shape}")
        conf = np.where(np.isfinite(conf), conf, 0.0)
        bad = (conf < 0) | (conf > 1 + 1e-9)
        if bad.any():
            c, n = np.argwhere(bad)[0]
            raise InputError(f"confidence must lie in [0, 1], got {float(conf[c, n])!r} at point {int(n)}",
                             where=f"camera '{cams[c].name}'")
    return cams, uv, conf


def _solve(Pn: np.ndarray, xn: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted linear triangulation, batched, in closed form.

    Pn (C, 3, 4) normalised projections [R|t]; xn (C, N, 2) normalised coords; w (C, N) row weights
    (0 = view unused). Each view gives the DLT rows ``x P3 - P1`` and ``y P3 - P2``; with X = (X, 1)
    the weighted sum ``sum_c w_c^2 |rows_c . (X, 1)|^2`` is minimised (the inhomogeneous DLT: the 3x3
    normal equations, solved by the adjugate). For normalised cameras each row residual is
    depth * (x - x_projected), so the solution does not depend on the choice of world frame.
    Returns (N, 3); NaN where the normal matrix is singular.
    """
    N = w.shape[1]
    S = np.zeros((6, N))        # m00 m11 m22 m01 m02 m12
    b = np.zeros((3, N))
    for c in range(Pn.shape[0]):
        w2 = w[c] ** 2
        for k in (0, 1):
            coord = np.where(w[c] > 0, xn[c, :, k], 0.0)
            a = coord * Pn[c, 2, :3, None] - Pn[c, k, :3, None]       # (3, N)
            a0 = coord * Pn[c, 2, 3] - Pn[c, k, 3]
            wa = a * w2
            S[0] += wa[0] * a[0]
            S[1] += wa[1] * a[1]
            S[2] += wa[2] * a[2]
            S[3] += wa[0] * a[1]
            S[4] += wa[0] * a[2]
            S[5] += wa[1] * a[2]
            b -= wa * a0
    m00, m11, m22, m01, m02, m12 = S
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    det = m00 * c00 + m01 * c01 + m02 * c02
    scale = ((m00 + m11 + m22) / 3.0) ** 3
    ok = det > 1e-14 * scale
    d = np.where(ok, det, 1.0)
    X = np.stack([(c00 * b[0] + c01 * b[1] + c02 * b[2]) / d,
                  (c01 * b[0] + c11 * b[1] + c12 * b[2]) / d,
                  (c02 * b[0] + c12 * b[1] + c22 * b[2]) / d], axis=1)
    X[~ok] = np.nan
    return X


def _view_errors(cams: list, X: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel reprojection error (C, N) of X in every camera (NaN where uv is NaN) and depth (C, N)."""
    err = np.empty(uv.shape[:2])
    depth = np.empty(uv.shape[:2])
    for c, cam in enumerate(cams):
        err[c] = np.linalg.norm(cam.project(X) - uv[c], axis=-1)
        depth[c] = X @ cam.R[2] + cam.t[2]
    return err, depth


def _solve_refined(Pn, xn, w, cams, refine: int) -> np.ndarray:
    """DLT, then ``refine`` passes reweighting each view's rows by f_c / depth_c (Hartley-Sturm
    iterative linear method): the algebraic residual then approximates the pixel residual."""
    X = _solve(Pn, xn, w)
    if refine:
        f = np.array([0.5 * (c.K[0, 0] + c.K[1, 1]) for c in cams])[:, None]
        for _ in range(refine):
            depth = np.einsum("ck,nk->cn", Pn[:, 2, :3], np.nan_to_num(X)) + Pn[:, 2, 3][:, None]
            ok = np.isfinite(X).all(axis=1) & np.all((depth > 1e-6) | (w == 0), axis=0)
            scale = np.where(depth > 1e-6, f / np.where(depth > 1e-6, depth, 1.0), 0.0)
            X2 = _solve(Pn, xn, w * scale)
            X = np.where(ok[:, None] & np.isfinite(X2).all(axis=1)[:, None], X2, X)
    return X


def _degenerate(cams: list, X: np.ndarray, used: np.ndarray, depth: np.ndarray, min_angle_deg: float) -> np.ndarray:
    """Points behind a used camera, or whose widest pair of used rays opens less than min_angle_deg."""
    behind = np.any(used & ~(depth > 0), axis=0)
    rays = np.stack([X - cam.center for cam in cams])                     # (C, N, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    min_cos = np.full(X.shape[0], 1.0)
    C = len(cams)
    for i in range(C):
        for j in range(i + 1, C):
            cij = np.einsum("nk,nk->n", rays[i], rays[j])
            both = used[i] & used[j] & np.isfinite(cij)
            min_cos = np.where(both, np.minimum(min_cos, cij), min_cos)
    narrow = min_cos > np.cos(np.radians(min_angle_deg))
    return behind | narrow | ~np.isfinite(X).all(axis=1)


def triangulate_points(
    cameras,
    uv: np.ndarray,
    confidence: np.ndarray | None = None,
    *,
    max_error_px: float = default("max_reprojection_px"),
    min_confidence: float = MIN_CONFIDENCE,
    min_angle_deg: float = MIN_ANGLE_DEG,
    refine: int = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangulate N points seen by C calibrated cameras.

    Parameters
    ----------
    cameras : sequence of Camera, length C
    uv : array, shape (C, N, 2), pixels (distorted image coordinates); NaN = not seen
    confidence : array, shape (C, N), in [0, 1], optional
        Detection confidence; each view's two DLT rows are multiplied by it (weighted least squares
        with weights confidence**2). NaN counts as 0. Default: 1 for every seen point.
    max_error_px : float
        With 3 or more views, while the largest per-view reprojection error of a point exceeds this,
        the view whose removal leaves the smallest largest error is dropped and the point solved
        again. With 2 views left the point is kept (its error tells stage 3 to remove it).
        ``inf`` never drops a view.
    min_confidence : float
        A view takes part only when its confidence is above this.
    min_angle_deg : float
        A point whose widest pair of used rays opens less than this (near-parallel rays: depth is
        ill-conditioned), or that lies behind a used camera, is NaN.
    refine : int
        Reweighting passes of the iterative linear method (0 = plain DLT, as cv2.triangulatePoints
        computes it in normalised coordinates).

    Returns
    -------
    X : array, shape (N, 3), metres; NaN where fewer than 2 views remain or the point is degenerate
    err : array, shape (N,), pixels
        RMS reprojection error over the views used; NaN where X is NaN.
    used : array of bool, shape (C, N)
        The views used (all False where X is NaN).
    """
    X, rms, used, _ = _triangulate(cameras, uv, confidence, max_error_px, min_confidence, min_angle_deg, refine)
    return X, rms, used


def _triangulate(cameras, uv, confidence, max_error_px, min_confidence, min_angle_deg, refine):
    """triangulate_points, also returning the final per-view pixel error (C, N) of every seen view."""
    cams, uv, conf = _check_inputs(cameras, uv, confidence)
    if not max_error_px > 0:
        raise InputError(f"max_error_px must be a positive number of pixels (inf: never drop a view), "
                         f"got {max_error_px!r}")
    if not (np.isfinite(min_confidence) and 0 <= min_confidence < 1):
        raise InputError(f"min_confidence must be in [0, 1), got {min_confidence!r}")
    if not (np.isfinite(min_angle_deg) and 0 <= min_angle_deg < 90):
        raise InputError(f"min_angle_deg must be in [0, 90) degrees, got {min_angle_deg!r}")
    C, N = uv.shape[:2]
    xn = np.stack([cam.undistort(uv[c]) for c, cam in enumerate(cams)]) if N else np.zeros((C, 0, 2))
    Pn = np.stack([np.hstack([cam.R, cam.t[:, None]]) for cam in cams])          # (C, 3, 4)
    seen = np.all(np.isfinite(uv), axis=-1) & np.all(np.isfinite(xn), axis=-1)
    used = seen & (conf > min_confidence) & (conf > 0)
    w = np.where(used, conf, 0.0)

    X = np.full((N, 3), np.nan)
    solvable = used.sum(0) >= 2
    idx = np.flatnonzero(solvable)
    if idx.size:
        X[idx] = _solve_refined(Pn, xn[:, idx], w[:, idx], cams, refine)
    err, depth = _view_errors(cams, X, uv)
    err = np.where(used & ~(depth > 0), np.inf, err)       # a view the point lies behind is the worst

    # worst-view rejection: among points with >= 3 views and a view above the threshold, try every
    # leave-one-out solution and keep the one with the smallest largest error (a loop over cameras)
    for _ in range(max(0, C - 2)):
        e_used = np.where(used, err, -np.inf)
        todo = np.flatnonzero((used.sum(0) >= 3) & (e_used.max(0) > max_error_px) & solvable)
        if not todo.size:
            break
        best_max = np.full(todo.size, np.inf)
        best_c = np.argmax(e_used[:, todo], axis=0)           # fallback: the worst view
        best_X = np.full((todo.size, 3), np.nan)
        for c in range(C):
            cand = used[c, todo]
            if not cand.any():
                continue
            sub = todo[cand]
            w_c = w[:, sub].copy()
            w_c[c] = 0.0
            Xc = _solve_refined(Pn, xn[:, sub], w_c, cams, refine)
            ec, dc = _view_errors(cams, Xc, uv[:, sub])
            u_c = used[:, sub].copy()
            u_c[c] = False
            ec = np.where(u_c & ~(dc > 0), np.inf, ec)
            mx = np.where(u_c, ec, -np.inf).max(0)
            mx = np.where(np.isfinite(Xc).all(axis=1), mx, np.inf)
            k = np.flatnonzero(cand)
            better = mx < best_max[k]
            kb = k[better]
            best_max[kb] = mx[better]
            best_c[kb] = c
            best_X[kb] = Xc[better]
        used[best_c, todo] = False
        w[best_c, todo] = 0.0
        X[todo] = best_X
        e2, d2 = _view_errors(cams, X[todo], uv[:, todo])
        err[:, todo] = np.where(used[:, todo] & ~(d2 > 0), np.inf, e2)
        depth[:, todo] = d2

    bad = ~solvable | _degenerate(cams, X, used, depth, min_angle_deg)
    X[bad] = np.nan
    used[:, bad] = False
    n = used.sum(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(np.where(used, err**2, 0.0).sum(0) / n)
    rms[bad] = np.nan
    err[:, bad] = np.nan
    return X, rms, used, err


def triangulate(
    cameras,
    tracks2d: Tracks2D,
    *,
    max_error_px: float = default("max_reprojection_px"),
    min_confidence: float = MIN_CONFIDENCE,
    min_angle_deg: float = MIN_ANGLE_DEG,
    refine: int = 1,
) -> Triangulation:
    """Triangulate the five effectors of a take (stage 1).

    Parameters
    ----------
    cameras : sequence of Camera
        The calibration; matched to ``tracks2d.cameras`` by name. Calibration cameras without tracks
        are ignored.
    tracks2d : Tracks2D
    max_error_px, min_confidence, min_angle_deg, refine
        See :func:`triangulate_points`.

    Returns
    -------
    Triangulation

    Raises
    ------
    CaptureError
        A track camera missing from the calibration, or fewer than two cameras with tracks.
    """
    if not isinstance(tracks2d, Tracks2D):
        raise InputError(f"tracks2d must be a core.data.Tracks2D, got {type(tracks2d).__name__}")
    by_name = {c.name: c for c in cameras}
    missing = [n for n in tracks2d.cameras if n not in by_name]
    if missing:
        raise CaptureError(
            f"camera(s) {', '.join(repr(m) for m in missing)} have tracks but are not in the calibration "
            f"(calibration cameras: {', '.join(repr(n) for n in by_name) or 'none'})", path=tracks2d.source)
    if len(tracks2d.cameras) < 2:
        raise CaptureError(f"triangulation needs tracks from at least two cameras, got {len(tracks2d.cameras)}",
                           path=tracks2d.source)
    cams = [by_name[n] for n in tracks2d.cameras]
    C, F = len(cams), tracks2d.frames.size
    E = len(EFFECTORS)
    X, err, used, view_err = _triangulate(cams, tracks2d.points.reshape(C, F * E, 2),
                                          tracks2d.confidence.reshape(C, F * E), max_error_px, min_confidence,
                                          min_angle_deg, refine)
    return Triangulation(
        frames=tracks2d.frames.copy(),
        points=X.reshape(F, E, 3),
        error=err.reshape(F, E),
        view_error=view_err.reshape(C, F, E),
        views=used.reshape(C, F, E),
        n_views=used.sum(0).reshape(F, E),
        cameras=tuple(cams),
        single_view=tracks2d,
        max_error_px=float(max_error_px),
        min_confidence=float(min_confidence),
    )
