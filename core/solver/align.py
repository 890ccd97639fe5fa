# SPDX-License-Identifier: GPL-3.0-or-later
"""Stage 2: a rigid transform from the calibration world to the model frame (Z up, floor z = 0, facing -Y)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..errors import CaptureError, InputError
from ..names import EFFECTORS
from .options import default

HEAD, LHAND, RHAND, LFOOT, RFOOT = range(5)
STILL_QUANTILE = 30.0
"""Foot samples whose frame-to-frame speed is in the lowest 30 % are floor-contact candidates."""
RANSAC_TRIALS = 300
"""Random triangles of foot contact samples tried as floor planes."""
MIN_TRIANGLE_M2 = 0.01
"""Smallest area (square metres) of a triangle that defines a floor plane."""
FLOOR_INLIER_M = 0.03
"""Distance (metres) within which a contact sample lies on the floor plane."""
MIN_SPREAD_M = 0.075
"""A floor direction must spread the contact samples by at least this standard deviation (metres)."""
MAX_FLOOR_TILT_DEG = 30.0
"""A floor normal further than this from the head-over-feet direction is not trusted."""
MIN_LEFT_M = 0.02
"""Below this median left-right separation (metres) the facing cannot be told."""


@dataclass(frozen=True)
class Alignment:
    """A rigid transform capture (calibration) world -> model frame, and how it was found.

    Attributes
    ----------
    world_from_capture : array, shape (4, 4)
        ``X_model = R @ X_capture + t`` with R a rotation (no scale), metres.
    mode : str
        "keep" (the capture's up and floor kept) or "estimate".
    up_capture : array, shape (3,)
        The up direction in capture coordinates (becomes +Z).
    up_source : str
        "given", "kept", "floor plane", "floor line + body" or "body".
    floor_capture : float
        Height along ``up_capture`` (capture coordinates, metres) that becomes z = 0.
    floor_source : str
        "given", "kept", "feet" or "feet + head ratio".
    foot_level_capture : float
        Measured level of the feet in floor contact along ``up_capture`` (NaN when not measured).
    heading_deg : float
        Rotation about +Z applied after levelling, degrees.
    facing_source : str
        "given", "kept", "hands and feet" or "ambiguous (kept)".
    floor_rms_m : float
        RMS distance of the contact samples to the fitted floor level (NaN when not measured).
    n_floor_samples : int
    notes : tuple of str
        Why choices were made (auto mode, fall-backs).
    """

    world_from_capture: np.ndarray
    mode: str
    up_capture: np.ndarray
    up_source: str
    floor_capture: float
    floor_source: str
    foot_level_capture: float
    heading_deg: float
    facing_source: str
    floor_rms_m: float = math.nan
    n_floor_samples: int = 0
    notes: tuple = ()

    @property
    def rotation(self) -> np.ndarray:
        """R, shape (3, 3)."""
        return self.world_from_capture[:3, :3]

    @property
    def translation(self) -> np.ndarray:
        """t, shape (3,), metres."""
        return self.world_from_capture[:3, 3]

    def capture_from_world(self) -> np.ndarray:
        """The inverse transform, shape (4, 4)."""
        m = np.eye(4)
        m[:3, :3] = self.rotation.T
        m[:3, 3] = -self.rotation.T @ self.translation
        return m

    def to_dict(self) -> dict:
        """Plain JSON-friendly values."""
        d = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, tuple):
                v = list(v)
            elif isinstance(v, float) and not math.isfinite(v):
                v = None
            d[f.name] = v
        return d


def _check_points(points) -> np.ndarray:
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (len(EFFECTORS), 3):
        raise InputError(f"points must have shape (F, 5, 3) (frames, effectors {EFFECTORS}, xyz), got {P.shape}")
    return P


def _unit(v, what: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-9:
        raise InputError(f"{what} must be a non-zero 3-vector, got {v!r}")
    return a / np.linalg.norm(a)


def _body_up(P: np.ndarray) -> np.ndarray | None:
    """Normalised mean of the unit head-over-feet vectors (mid-feet, else either foot); None if never seen."""
    f = P[:, [LFOOT, RFOOT]]
    seen = np.isfinite(f).all(axis=2)                                         # (F, 2)
    n = seen.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        feet = np.where(seen[..., None], f, 0.0).sum(axis=1) / n[:, None]     # NaN where no foot
    v = P[:, HEAD] - feet
    ok = np.isfinite(v).all(axis=1)
    if not ok.any():
        return None
    n = np.linalg.norm(v[ok], axis=1, keepdims=True)
    m = (v[ok] / np.maximum(n, 1e-12)).mean(axis=0)
    return None if np.linalg.norm(m) < 1e-6 else m / np.linalg.norm(m)


def rotation_to_z(u: np.ndarray) -> np.ndarray:
    """The smallest rotation taking the unit vector u to +Z, shape (3, 3)."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(u, z))
    if c < -1 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    k = np.cross(u, z)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def _rot_z(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1.0]])


def _contact_samples(P: np.ndarray) -> np.ndarray:
    """Foot samples in the lowest STILL_QUANTILE % of their frame-to-frame speed, shape (n, 3)."""
    out = []
    for e in (LFOOT, RFOOT):
        p = P[:, e]
        if p.shape[0] < 2:
            continue
        d = np.linalg.norm(np.diff(p, axis=0), axis=1)
        speed = np.fmin(np.concatenate([d, [np.nan]]), np.concatenate([[np.nan], d]))   # NaN-ignoring min
        ok = np.isfinite(speed) & np.isfinite(p).all(axis=1)
        if ok.sum() < 3:
            continue
        out.append(p[ok & (speed <= np.percentile(speed[ok], STILL_QUANTILE))])
    return np.concatenate(out) if out else np.zeros((0, 3))


def _spread_up(Q: np.ndarray, u0: np.ndarray) -> tuple[np.ndarray, str]:
    """Up from floor samples Q (n, 3): their plane's normal when they spread in 2-D, the body up u0
    made orthogonal to their line when in 1-D, u0 otherwise; oriented along u0."""
    X = Q - Q.mean(axis=0)
    w, V = np.linalg.eigh(X.T @ X / len(Q))                                 # ascending
    n_dirs = int(np.sum(np.sqrt(np.maximum(w, 0.0)) > MIN_SPREAD_M))
    if n_dirs >= 2:
        cand, src = V[:, 0], "floor plane"
    elif n_dirs == 1:
        e1 = V[:, 2]
        cand, src = u0 - np.dot(u0, e1) * e1, "floor line + body"
    else:
        cand, src = u0, "body"
    cand = cand / np.linalg.norm(cand)
    return (cand if np.dot(cand, u0) >= 0 else -cand), src


def _foot_samples(P: np.ndarray) -> np.ndarray:
    """Every seen foot position, shape (m, 3)."""
    f = P[:, [LFOOT, RFOOT]].reshape(-1, 3)
    return f[np.isfinite(f).all(axis=1)]


def _fit_floor(C: np.ndarray, u0: np.ndarray, feet: np.ndarray) -> tuple[np.ndarray, str, np.ndarray, list]:
    """Refine the body up u0 from foot contact samples C (n, 3). Returns (up, source, inliers, notes).

    RANSAC (fixed seed, RANSAC_TRIALS triangles of at least MIN_TRIANGLE_M2, normals within
    MAX_FLOOR_TILT_DEG of u0) finds the plane holding the most samples within FLOOR_INLIER_M (among
    near-ties, the lowest) among the planes that at most 1 % of all foot samples ``feet`` (m, 3)
    lie more than FLOOR_INLIER_M below (feet do not go through the floor: this rejects a plane
    through a line of contacts and a raised, still foot), then :func:`_spread_up` on its inliers,
    twice. When no plane qualifies (the contacts lie on a line or in one spot) the samples within
    5 cm of the 10th percentile of their height along u0 go to :func:`_spread_up` instead.
    """
    notes: list = []
    if len(C) < 10:
        notes.append(f"only {len(C)} foot contact samples: up from the head-over-feet direction")
        return u0, "body", np.ones(len(C), dtype=bool), notes
    rng = np.random.default_rng(0)
    S = C if len(C) <= 4000 else C[rng.choice(len(C), 4000, replace=False)]
    tri = rng.integers(0, len(S), (RANSAC_TRIALS, 3))
    a = S[tri[:, 0]]
    n = np.cross(S[tri[:, 1]] - a, S[tri[:, 2]] - a)
    area2 = np.linalg.norm(n, axis=1)
    ok = area2 > 2 * MIN_TRIANGLE_M2
    n = n[ok] / area2[ok, None]
    n *= np.sign(n @ u0)[:, None]
    keep = n @ u0 >= math.cos(math.radians(MAX_FLOOR_TILT_DEG))
    a, n = a[ok][keep], n[keep]
    if len(n):
        offset = np.einsum("kj,kj->k", a, n)                                 # plane: x . n = offset
        count = (np.abs(S @ n.T - offset) < FLOOR_INLIER_M).sum(axis=0)
        Fs = feet if len(feet) <= 8000 else feet[rng.choice(len(feet), 8000, replace=False)]
        below = ((Fs @ n.T - offset) < -FLOOR_INLIER_M).mean(axis=0)
        a, n, offset, count = a[below <= 0.01], n[below <= 0.01], offset[below <= 0.01], count[below <= 0.01]
    if len(n):
        near = np.flatnonzero(count >= 0.95 * count.max())
        best = near[np.argmin(offset[near])]
        u, c0 = n[best], a[best]
        for _ in range(2):
            inl = np.abs((C - c0) @ u) < FLOOR_INLIER_M
            if inl.sum() < 10:
                break
            u, src = _spread_up(C[inl], u0)
            c0 = C[inl].mean(axis=0)
        else:
            inl = np.abs((C - c0) @ u) < FLOOR_INLIER_M
            return u, src, inl, notes
    h = C @ u0
    inl = np.abs(h - np.percentile(h, 10)) <= 0.05
    u, src = _spread_up(C[inl], u0)
    return u, src, inl, notes


def _heading(P_level: np.ndarray) -> tuple[float, str]:
    """Rotation about Z (degrees) that turns the median left direction (hands and feet) to +X."""
    left = np.zeros(2)
    for a, b in ((LHAND, RHAND), (LFOOT, RFOOT)):
        d = P_level[:, a, :2] - P_level[:, b, :2]
        ok = np.isfinite(d).all(axis=1)
        if ok.any():
            left += np.median(d[ok], axis=0)
    if np.linalg.norm(left) < MIN_LEFT_M:
        return 0.0, "ambiguous (kept)"
    return -math.degrees(math.atan2(left[1], left[0])), "hands and feet"


def estimate_alignment(
    points: np.ndarray,
    foot_height: float = 0.0,
    up=None,
    facing=None,
    *,
    floor: float | None = None,
    foot_height_ratio: float | None = None,
    center: bool = False,
    mode: str = "estimate",
) -> Alignment:
    """Estimate the transform capture world -> model frame from the take itself.

    Parameters
    ----------
    points : array, shape (F, 5, 3), metres, capture world; NaN = missing
    foot_height : float
        Height of the foot effectors above the floor when standing (core.body.standing_foot_height).
    up : 3-vector, optional
        The up direction in capture coordinates. Estimated when None: the mean head-over-feet
        direction, refined by the floor under the feet (samples where a foot is still, fitted by a
        plane in shrinking height bands); see docs/pipeline_stages_1_3.md.
    facing : 3-vector or "keep", optional
        The actor's forward direction in capture coordinates; "keep": no rotation about up. Estimated
        when None: the median of left-minus-right hands plus that of feet, projected on the floor,
        becomes +X (so forward is -Y = left x up).
    floor : float, optional
        Height along up (capture coordinates) that becomes z = 0. Estimated when None: the level of
        the feet in contact minus ``foot_height``.
    foot_height_ratio : float, optional
        Instead of ``foot_height``: the standing foot height as a fraction of the head height (the
        actor's size is not known yet). With D the median head height over the contact level in
        standing frames, the floor is ``level - ratio * D / (1 - ratio)``.
    center : bool
        Also move the median head position over the take to x = y = 0.
    mode : str
        Recorded in the result ("estimate"; :func:`align` passes "keep").

    Returns
    -------
    Alignment
    """
    P = _check_points(points)
    notes: list = []
    floor_rms, n_floor, level = math.nan, 0, math.nan
    u0 = _body_up(P)
    if up is not None:
        u, up_src = _unit(up, "up"), "given"
        C = _contact_samples(P)
        inl = np.ones(len(C), dtype=bool)
    else:
        if u0 is None:
            raise CaptureError("cannot estimate the up direction: the Head and a foot are never seen in the same "
                               "frame (give the up direction, or keep the calibration's world)")
        C = _contact_samples(P)
        u, up_src, inl, n = _fit_floor(C, u0, _foot_samples(P))
        notes += n
    if floor is not None:
        z0, floor_src = float(floor), "given"
    else:
        if len(C) == 0:
            raise CaptureError("cannot find the floor: the feet are never seen (give the floor height, or keep "
                               "the calibration's world)")
        h = C @ u
        lv = np.percentile(h, 10)
        sel = inl & (np.abs(h - lv) <= 0.05) if inl.any() else np.abs(h - lv) <= 0.05
        level = float(np.median(h[sel]))
        floor_rms = float(np.sqrt(np.mean((h[sel] - level) ** 2)))
        n_floor = int(sel.sum())
        if foot_height_ratio is not None:
            r = float(foot_height_ratio)
            if not (0.0 <= r < 0.5):
                raise InputError(f"foot_height_ratio must be in [0, 0.5), got {foot_height_ratio!r}")
            D, how = _head_over_feet(P, u, level)
            z0, floor_src = level - r * D / (1.0 - r), "feet + head ratio"
            notes.append(f"head {D:.3f} m above the feet's contact level ({how})")
        else:
            z0, floor_src = level - float(foot_height), "feet"
    R_up = rotation_to_z(u)
    if isinstance(facing, str):
        if facing != "keep":
            raise InputError(f"facing must be a 3-vector, 'keep' or None, got {facing!r}")
        heading, face_src = 0.0, "kept"
    elif facing is not None:
        f = R_up @ _unit(facing, "facing")
        if np.linalg.norm(f[:2]) < 1e-6:
            raise InputError("facing is parallel to up: give a horizontal forward direction")
        left = np.cross([0.0, 0.0, 1.0], f)
        heading, face_src = -math.degrees(math.atan2(left[1], left[0])), "given"
    else:
        heading, face_src = _heading(P @ R_up.T)
        if face_src.startswith("ambiguous"):
            notes.append("left and right hands/feet are not separated over the take: the heading is kept")
    R = _rot_z(heading) @ R_up
    t = np.array([0.0, 0.0, -z0])
    if center:
        head = P[:, HEAD] @ R.T
        ok = np.isfinite(head).all(axis=1)
        if ok.any():
            t[:2] = -np.median(head[ok, :2], axis=0)
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = t
    return Alignment(M, mode, u, up_src, float(z0), floor_src, level, float(heading), face_src,
                     floor_rms, n_floor, tuple(notes))


def _head_over_feet(P: np.ndarray, u: np.ndarray, level: float) -> tuple[float, str]:
    """Median head height above the contact level over frames where both feet are within 8 cm of it."""
    head = P[:, HEAD] @ u - level
    feet = P[:, [LFOOT, RFOOT]] @ u - level
    with np.errstate(invalid="ignore"):
        standing = np.all(np.abs(feet) <= 0.08, axis=1) & np.isfinite(head)
    if standing.sum() >= 10:
        return float(np.median(head[standing])), f"median over {int(standing.sum())} standing frames"
    ok = np.isfinite(head)
    if not ok.any():
        raise CaptureError("the Head is never seen: the floor cannot be placed from the head height")
    return float(np.percentile(head[ok], 80)), "80th percentile over the take"


def is_upright(points: np.ndarray, max_tilt_deg: float = 30.0, max_floor_offset_m: float = 0.3) -> bool:
    """Whether the capture world already looks like the model's: Z up and floor near z = 0.

    True when the head is above both feet in at least 95 % of the frames that see them, the mean
    head-over-feet direction is within ``max_tilt_deg`` of +Z (loose: an actor may lean for a whole
    take, e.g. balancing on one leg; a calibration world that is not Z-up is usually off by 90
    degrees or arbitrary), and the feet's 5th-percentile height lies within ``max_floor_offset_m``
    of 0 (ankles sit a few centimetres above the floor).
    """
    P = _check_points(points)
    hz, fz = P[:, HEAD, 2], P[:, [LFOOT, RFOOT], 2]
    ok = np.isfinite(hz) & np.isfinite(fz).any(axis=1)
    if ok.sum() < 3:
        return False
    above = np.mean(hz[ok] > np.fmax(fz[ok, 0], fz[ok, 1]))
    u0 = _body_up(P)
    if u0 is None or above < 0.95 or math.degrees(math.acos(min(1.0, u0[2]))) > max_tilt_deg:
        return False
    return bool(abs(np.nanpercentile(fz, 5)) <= max_floor_offset_m)


def align(
    points: np.ndarray,
    mode: str = default("align"),
    up=None,
    floor: float | None = None,
    facing=None,
    *,
    foot_height: float = 0.0,
    foot_height_ratio: float | None = None,
    center: bool = False,
) -> Alignment:
    """The alignment policy of the product.

    * ``"keep"``: the calibration defined the world (e.g. the board lay on the floor): +Z stays up
      and z = 0 stays the floor, exactly. Only the heading is estimated (a rotation about Z making
      the actor face -Y, which the trunk-less model needs); ``facing="keep"`` keeps even that, so
      ``align(P, "keep", facing="keep")`` is the identity.
    * ``"estimate"``: up, floor and facing are all estimated from the take
      (:func:`estimate_alignment`).
    * ``"auto"``: "keep" when :func:`is_upright` says the world already is Z-up with the feet near
      z = 0, else "estimate".

    ``up``, ``floor`` and ``facing`` override the estimate in every mode. Other parameters: see
    :func:`estimate_alignment`.
    """
    if mode not in ("auto", "keep", "estimate"):
        raise InputError(f"align mode must be 'auto', 'keep' or 'estimate', got {mode!r}")
    P = _check_points(points)
    notes: tuple = ()
    if mode == "auto":
        upright = is_upright(P)
        mode = "keep" if upright else "estimate"
        notes = (f"auto: the capture world {'is' if upright else 'is not'} Z-up with the feet near z = 0: {mode}",)
    if mode == "estimate":
        a = estimate_alignment(P, foot_height, up, facing, floor=floor, foot_height_ratio=foot_height_ratio,
                               center=center, mode="estimate")
    else:
        a = estimate_alignment(P, foot_height, (0.0, 0.0, 1.0) if up is None else up, facing,
                               floor=0.0 if floor is None else floor, center=center, mode="keep")
        a = dataclasses.replace(a, up_source="kept" if up is None else "given",
                                floor_source="kept" if floor is None else "given")
    return dataclasses.replace(a, notes=notes + a.notes)


def apply_alignment(alignment: Alignment, points: np.ndarray) -> np.ndarray:
    """Points (..., 3) in the capture world -> the model frame; NaN stays NaN."""
    P = np.asarray(points, dtype=np.float64)
    if P.shape[-1:] != (3,):
        raise InputError(f"points must have a last axis of 3 (x, y, z), got shape {P.shape}")
    return P @ alignment.rotation.T + alignment.translation


def align_cameras(alignment: Alignment, cameras) -> list:
    """Cameras re-expressed in the model frame: the same images of the same (moved) points.

    With ``X' = M X + T``: ``R' = R M^T`` and ``t' = t - R' T``.
    """
    M, T = alignment.rotation, alignment.translation
    out = []
    for c in cameras:
        R = c.R @ M.T
        out.append(dataclasses.replace(c, R=R, t=c.t - R @ T))
    return out
