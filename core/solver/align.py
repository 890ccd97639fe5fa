# SPDX-License-Identifier: GPL-3.0-or-later
"""Stage 2: a rigid transform from the calibration world to the model frame (Z up, floor z = 0, facing -Y)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..errors import CaptureError, InputError
from ..names import EFFECTORS
from . import up_cues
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
STANDING_MAX_OFFSET = 0.25
"""A frame is standing when the head's horizontal distance from the mid-feet is at most this fraction of its
height above them (14 degrees of lean)."""
NO_STANDING_HEAD_M = 1.50
"""Standing head height (metres) assumed for the floor when no frame shows the actor standing (a short adult:
the floor is then off by foot_height_ratio x the difference, about 1 cm for a 1.9 m tall actor)."""
SNAP_MIN_DEG = 2.0
"""In auto mode an axis of the calibration's world this close to the estimated up (degrees) is up."""
MAX_SNAP_DEG = 10.0
"""In auto mode an axis of the calibration's world further than this from the estimate is never up
(unless it is +Z with the feet near z = 0: :func:`is_upright` allows 30 degrees)."""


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
        "given", "kept", "calibration world (+Z)" (or another axis of the calibration's world), or the
        cues that carry the estimate joined by " + ": "cameras", "floor plane", "floor line", "body",
        "image down" (:func:`estimate_up`).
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
    up_bound_deg : float
        About 95 % bound of the angle error of the up direction estimated from the take and the rig
        (NaN when up was given, or kept without an estimate).
    up_cues : tuple of dict
        Every cue to up (:func:`core.up_cues.cue_report`): name, its own up, its standard deviations,
        its angle to the estimate, its weight and share of the information.
    up_estimate : array, shape (3,)
        The up direction estimated from the take and the rig (capture coordinates; NaN when not
        estimated). Equal to ``up_capture`` unless a calibration axis, "keep" or "given" won.
    up_angle_deg : float
        Angle between ``up_capture`` and ``up_estimate``, degrees (NaN when not estimated).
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
    up_bound_deg: float = math.nan
    up_cues: tuple = ()
    up_estimate: np.ndarray = dataclasses.field(default_factory=lambda: np.full(3, np.nan))
    up_angle_deg: float = math.nan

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


def _mid_feet(P: np.ndarray) -> np.ndarray:
    """Per frame the mean of the seen feet, shape (F, 3); NaN where neither is seen."""
    f = P[:, [LFOOT, RFOOT]]
    seen = np.isfinite(f).all(axis=2)                                         # (F, 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(seen[..., None], f, 0.0).sum(axis=1) / seen.sum(axis=1)[:, None]


def _body_up(P: np.ndarray) -> np.ndarray | None:
    """Normalised mean of the unit head-over-feet vectors (mid-feet, else either foot); None if never seen."""
    v = P[:, HEAD] - _mid_feet(P)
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


def _band_normal(Q: np.ndarray, u0: np.ndarray) -> np.ndarray:
    """The normal of the band floor samples Q (n, 3) lie in: their plane's normal when they spread in 2-D,
    u0 made orthogonal to their line when in 1-D, u0 otherwise; oriented along u0."""
    X = Q - Q.mean(axis=0)
    w, V = np.linalg.eigh(X.T @ X / len(Q))                                 # ascending
    n_dirs = int(np.sum(np.sqrt(np.maximum(w, 0.0)) > MIN_SPREAD_M))
    if n_dirs >= 2:
        cand = V[:, 0]
    elif n_dirs == 1:
        cand = u0 - np.dot(u0, V[:, 2]) * V[:, 2]
    else:
        cand = u0
    cand = cand / np.linalg.norm(cand)
    return cand if np.dot(cand, u0) >= 0 else -cand


def _foot_samples(P: np.ndarray) -> np.ndarray:
    """Every seen foot position, shape (m, 3)."""
    f = P[:, [LFOOT, RFOOT]].reshape(-1, 3)
    return f[np.isfinite(f).all(axis=1)]


def _ransac_floor(C: np.ndarray, u0: np.ndarray, feet: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The floor plane (normal, point) through foot contact samples C (n, 3), or None.

    RANSAC (fixed seed, RANSAC_TRIALS triangles of at least MIN_TRIANGLE_M2, normals within
    MAX_FLOOR_TILT_DEG of u0) finds the plane holding the most samples within FLOOR_INLIER_M (among
    near-ties, the lowest) among the planes that at most 1 % of all foot samples ``feet`` (m, 3)
    lie more than FLOOR_INLIER_M below (feet do not go through the floor: this rejects a plane
    through a line of contacts and a raised, still foot).
    """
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
    if not len(n):
        return None
    offset = np.einsum("kj,kj->k", a, n)                                     # plane: x . n = offset
    count = (np.abs(S @ n.T - offset) < FLOOR_INLIER_M).sum(axis=0)
    Fs = feet if len(feet) <= 8000 else feet[rng.choice(len(feet), 8000, replace=False)]
    below = ((Fs @ n.T - offset) < -FLOOR_INLIER_M).mean(axis=0)
    ok = below <= 0.01
    if not ok.any():
        return None
    a, n, offset, count = a[ok], n[ok], offset[ok], count[ok]
    near = np.flatnonzero(count >= 0.95 * count.max())
    best = near[np.argmin(offset[near])]
    return n[best], a[best]


def _floor_inliers(C: np.ndarray, u0: np.ndarray, feet: np.ndarray) -> np.ndarray:
    """Which foot contact samples C (n, 3) lie on the floor: within FLOOR_INLIER_M of the plane
    :func:`_ransac_floor` finds, refined twice by :func:`_band_normal` of its inliers; when no plane
    qualifies (the contacts lie on a line or in one spot), those within 5 cm of the 10th percentile of
    their height along u0. Returns a boolean mask, shape (n,)."""
    plane = _ransac_floor(C, u0, feet)
    if plane is not None:
        u, c0 = plane
        for _ in range(3):
            inl = np.abs((C - c0) @ u) < FLOOR_INLIER_M
            if inl.sum() < 10:
                break
            u, c0 = _band_normal(C[inl], u0), C[inl].mean(axis=0)
        else:
            return inl
    h = C @ u0
    return np.abs(h - np.percentile(h, 10)) <= 0.05


@dataclass(frozen=True)
class UpEstimate:
    """The up direction from the take (and the rig), before the policy of :func:`align` picks one.

    Attributes
    ----------
    up : array, shape (3,), capture coordinates
    source : str
        The cues that carry the estimate (:func:`core.up_cues.source_name`), or "given" / "kept".
    bound_deg : float
        About 95 % bound of the angle error (NaN when up was given or kept).
    cues : tuple of dict
        :func:`core.up_cues.cue_report` of every cue.
    contacts : array, shape (n, 3)
        Foot contact samples.
    inliers : array of bool, shape (n,)
        The contacts on the floor.
    notes : tuple of str
    estimate : array, shape (3,) or None
        The estimate from the take and the rig (equal to ``up`` unless the policy chose another).
    """

    up: np.ndarray
    source: str
    bound_deg: float
    cues: tuple
    contacts: np.ndarray
    inliers: np.ndarray
    notes: tuple = ()
    estimate: np.ndarray | None = None


def _combine_with_floor(base: list, C: np.ndarray, feet: np.ndarray, sign: np.ndarray):
    """Combine the cues ``base`` with the floor the contacts C show, twice (the floor inliers depend on up)."""
    comb = up_cues.combine(base, sign)
    cues, inl = base, np.zeros(len(C), dtype=bool)
    if len(C) < 10:
        return comb, cues, inl
    for _ in range(2):
        inl = _floor_inliers(C, comb.up, feet)
        fc = up_cues.floor_cue(C[inl], comb.up, MIN_SPREAD_M) if inl.sum() >= 10 else None
        cues = base + ([fc] if fc is not None else [])
        comb = up_cues.combine(cues, sign)
    return comb, cues, inl


def estimate_up(points: np.ndarray, cameras=None) -> UpEstimate:
    """Up from every cue the capture holds, each weighted by its measured reliability.

    Cues (:mod:`core.up_cues`): the cameras (up is perpendicular to their image x-axes when mounted
    without roll; the roll spread is measured on the rig, and only the directions the axes fix count),
    the floor under the feet (the plane or line of the foot contact samples, see :func:`_floor_inliers`),
    the body (the mean head-over-feet direction, BODY_SIGMA_DEG) and, where nothing else fixes a
    direction, the cameras' mean image "down". They are combined by weighted least squares with
    outvoted cues down-weighted (:func:`core.up_cues.combine`).

    Parameters
    ----------
    points : array, shape (F, 5, 3), metres, capture world; NaN = missing
    cameras : list of Camera, optional
        The calibration (capture world), when the take was triangulated.

    Returns
    -------
    UpEstimate
    """
    P = _check_points(points)
    u_body = _body_up(P)
    cam, notes = up_cues.camera_cue(cameras, u_body)
    base = [c for c in (cam, up_cues.body_cue(u_body)) if c is not None]
    if not base:
        raise CaptureError("cannot estimate the up direction: the Head and a foot are never seen in the same "
                           "frame (give the up direction, or keep the calibration's world)")
    down = up_cues.image_down_cue(cameras)
    sign = u_body if u_body is not None else (cam.up if cam.up is not None else down.up)
    C = _contact_samples(P)
    if len(C) < 10:
        notes.append(f"only {len(C)} foot contact samples: no floor cue")
    comb, cues, inl = _combine_with_floor(base, C, _foot_samples(P), sign)
    if comb.sigma_deg > up_cues.IMAGE_DOWN_SIGMA_DEG and down is not None:
        comb, cues, inl = _combine_with_floor(base + [down], C, _foot_samples(P), sign)
    if not math.isfinite(comb.sigma_deg):
        raise CaptureError("cannot estimate the up direction: the cues fix it in one direction only (give the "
                           "up direction, or keep the calibration's world)")
    src = up_cues.source_name(cues, comb)
    report = up_cues.cue_report(cues, comb)
    notes.append(f"up from {src}: within {comb.bound_deg:.1f} degrees (95 %)")
    notes += [f"the {r['cue']} cue is {r['angle_deg']:.1f} degrees from the others: outvoted (weight {r['weight']:.2f})"
              for r in report if r["weight"] < 0.5]
    return UpEstimate(comb.up, src, comb.bound_deg, report, C, inl, tuple(notes), comb.up)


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
    cameras=None,
) -> Alignment:
    """Estimate the transform capture world -> model frame from the take itself.

    Parameters
    ----------
    points : array, shape (F, 5, 3), metres, capture world; NaN = missing
    foot_height : float
        Height of the foot effectors above the floor when standing (core.body.standing_foot_height).
    up : 3-vector, optional
        The up direction in capture coordinates. Estimated when None (:func:`estimate_up`: the
        cameras, the floor under the feet and the body, each weighted by its measured reliability);
        see docs/pipeline_stages_1_3.md.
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
    cameras : list of Camera, optional
        The calibration the points were triangulated with: a cue to up (:func:`estimate_up`).

    Returns
    -------
    Alignment
    """
    P = _check_points(points)
    est = _given_up(P, up, "given") if up is not None else estimate_up(P, cameras)
    return _alignment_from(P, est, mode, foot_height, facing, floor, foot_height_ratio, center)


def _given_up(P: np.ndarray, up, source: str, data: UpEstimate | None = None) -> UpEstimate:
    """An UpEstimate for an up direction decided elsewhere ("given", "kept", a calibration axis), holding
    the data estimate's cues and bound when there is one; every contact sample counts as floor."""
    u = _unit(up, "up")
    C = data.contacts if data is not None else _contact_samples(P)
    if data is None:
        return UpEstimate(u, source, math.nan, (), C, np.ones(len(C), dtype=bool))
    return UpEstimate(u, source, data.bound_deg, data.cues, C, np.ones(len(C), dtype=bool), data.notes,
                      data.estimate)


def _floor_level(P, u, est: UpEstimate, foot_height, foot_height_ratio) -> tuple:
    """(floor along u, source, contact level, RMS, n samples, notes) from the contacts of ``est``."""
    C, inl = est.contacts, est.inliers
    if len(C) == 0:
        raise CaptureError("cannot find the floor: the feet are never seen (give the floor height, or keep "
                           "the calibration's world)")
    h = C @ u
    lv = np.percentile(h, 10)
    sel = inl & (np.abs(h - lv) <= 0.05) if inl.any() else np.abs(h - lv) <= 0.05
    level = float(np.median(h[sel]))
    rms = float(np.sqrt(np.mean((h[sel] - level) ** 2)))
    if foot_height_ratio is None:
        return level - float(foot_height), "feet", level, rms, int(sel.sum()), []
    r = float(foot_height_ratio)
    if not (0.0 <= r < 0.5):
        raise InputError(f"foot_height_ratio must be in [0, 0.5), got {foot_height_ratio!r}")
    D, how = _head_over_feet(P, u, level)
    return (level - r * D / (1.0 - r), "feet + head ratio", level, rms, int(sel.sum()),
            [f"head {D:.3f} m above the feet's contact level ({how})"])


def _facing_heading(P: np.ndarray, R_up: np.ndarray, facing) -> tuple[float, str]:
    """Rotation about Z (degrees) after levelling by R_up, and its source."""
    if isinstance(facing, str):
        if facing != "keep":
            raise InputError(f"facing must be a 3-vector, 'keep' or None, got {facing!r}")
        return 0.0, "kept"
    if facing is not None:
        f = R_up @ _unit(facing, "facing")
        if np.linalg.norm(f[:2]) < 1e-6:
            raise InputError("facing is parallel to up: give a horizontal forward direction")
        left = np.cross([0.0, 0.0, 1.0], f)
        return -math.degrees(math.atan2(left[1], left[0])), "given"
    return _heading(P @ R_up.T)


def _alignment_from(P, est: UpEstimate, mode, foot_height, facing, floor, foot_height_ratio, center) -> Alignment:
    """The Alignment for the up direction ``est.up``: floor, heading, transform."""
    u = est.up
    notes: list = list(est.notes)
    floor_rms, n_floor, level = math.nan, 0, math.nan
    if floor is not None:
        z0, floor_src = float(floor), "given"
    else:
        z0, floor_src, level, floor_rms, n_floor, n = _floor_level(P, u, est, foot_height, foot_height_ratio)
        notes += n
    R_up = rotation_to_z(u)
    heading, face_src = _facing_heading(P, R_up, facing)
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
    data = np.full(3, np.nan) if est.estimate is None else np.asarray(est.estimate, dtype=np.float64)
    ang = up_cues.angle_deg(u, data) if est.estimate is not None else math.nan
    return Alignment(M, mode, u, est.source, float(z0), floor_src, level, float(heading), face_src,
                     floor_rms, n_floor, tuple(notes), est.bound_deg, est.cues, data, ang)


def _head_over_feet(P: np.ndarray, u: np.ndarray, level: float) -> tuple[float, str]:
    """The actor's standing head height above the feet's contact level, metres, and how it was found.

    The median over standing frames: both feet within 8 cm of the level and the head over them (its
    horizontal distance from the mid-feet at most STANDING_MAX_OFFSET of its height: a seated actor's
    feet are 0.4 m in front of the head). With fewer than 10 such frames, the 80th percentile of the
    head height over the take, but at least NO_STANDING_HEAD_M (a seated take shows no standing height).
    """
    head = P[:, HEAD] @ u - level
    feet = P[:, [LFOOT, RFOOT]] @ u - level
    v = P[:, HEAD] - _mid_feet(P)
    side = np.linalg.norm(v - np.outer(v @ u, u), axis=1)
    with np.errstate(invalid="ignore"):
        standing = (np.all(np.abs(feet) <= 0.08, axis=1) & np.isfinite(head)
                    & (side <= STANDING_MAX_OFFSET * np.abs(v @ u)))
    if standing.sum() >= 10:
        return float(np.median(head[standing])), f"median over {int(standing.sum())} standing frames"
    ok = np.isfinite(head)
    if not ok.any():
        raise CaptureError("the Head is never seen: the floor cannot be placed from the head height")
    p80 = float(np.percentile(head[ok], 80))
    if p80 < NO_STANDING_HEAD_M:
        return NO_STANDING_HEAD_M, (f"no standing frames (head at most {p80:.2f} m up, e.g. seated): "
                                    f"{NO_STANDING_HEAD_M} m assumed")
    return p80, "no standing frames: 80th percentile over the take"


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


def _nearest_axis(u: np.ndarray) -> tuple[np.ndarray, str, float]:
    """The axis of the capture world (+-X, +-Y, +-Z) nearest the unit vector u: (axis, name, angle in degrees)."""
    i = int(np.argmax(np.abs(u)))
    axis = np.zeros(3)
    axis[i] = 1.0 if u[i] > 0 else -1.0
    return axis, ("+" if u[i] > 0 else "-") + "XYZ"[i], up_cues.angle_deg(axis, u)


def _try_estimate_up(P: np.ndarray, cameras) -> UpEstimate | None:
    try:
        return estimate_up(P, cameras)
    except CaptureError:
        return None


def _auto_up(P: np.ndarray, cameras) -> tuple[str, UpEstimate, str]:
    """The auto policy: (mode, up, note). The calibration's own world wins where it is plausibly upright:
    its +Z with the feet near z = 0 (:func:`is_upright`) is kept when it lies within the estimate's
    bound (at least SNAP_MIN_DEG, at most the 30 degrees is_upright allows); any axis of it is used
    (the floor still from the feet) within that bound, at most MAX_SNAP_DEG; else the estimate."""
    upright = is_upright(P)
    data = _try_estimate_up(P, cameras)
    if data is None:
        if upright:
            return "keep", _given_up(P, (0.0, 0.0, 1.0), "kept"), "auto: no estimate of up; the capture world is " \
                "Z-up with the feet near z = 0: keep"
        data = estimate_up(P, cameras)                                     # raises the reason
    axis, name, ang = _nearest_axis(data.up)
    tol = max(SNAP_MIN_DEG, data.bound_deg)
    where = f"the calibration's {name} is {ang:.1f} degrees from the estimate (bound {data.bound_deg:.1f})"
    if name == "+Z" and upright and ang <= min(tol, 30.0):
        return "keep", _given_up(P, axis, "kept", data), f"auto: {where}, the feet near z = 0: keep"
    if ang <= min(tol, MAX_SNAP_DEG):
        return "estimate", _given_up(P, axis, f"calibration world ({name})", data), \
            f"auto: {where}: its {name} is up, the floor from the feet"
    return "estimate", data, f"auto: {where}: estimate"


def _disagreement(est: UpEstimate) -> tuple:
    """A note when an up that was given or kept lies outside the estimate's bound (at least SNAP_MIN_DEG)."""
    if est.estimate is None:
        return ()
    ang = up_cues.angle_deg(est.up, est.estimate)
    if ang <= max(SNAP_MIN_DEG, est.bound_deg):
        return ()
    return (f"the {est.source} up is {ang:.1f} degrees from the estimate from the take (bound {est.bound_deg:.1f}): "
            "check the calibration's world or the up option",)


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
    cameras=None,
) -> Alignment:
    """The alignment policy of the product.

    * ``"keep"``: the calibration defined the world (e.g. the board lay on the floor): +Z stays up
      and z = 0 stays the floor, exactly. Only the heading is estimated (a rotation about Z making
      the actor face -Y, which the trunk-less model needs); ``facing="keep"`` keeps even that, so
      ``align(P, "keep", facing="keep")`` is the identity. The estimate is still reported
      (``up_estimate``, ``up_angle_deg``) when the take allows one.
    * ``"estimate"``: up, floor and facing are all estimated from the take and the rig
      (:func:`estimate_up`, :func:`estimate_alignment`).
    * ``"auto"``: the calibration's own world where it is plausibly upright, the estimate otherwise
      (:func:`_auto_up`): "keep" when its +Z lies within the estimate's bound and the feet are near
      z = 0 (:func:`is_upright`); its nearest axis as up (floor from the feet) when that lies within
      the bound (at least SNAP_MIN_DEG, at most MAX_SNAP_DEG, e.g. CMU Panoptic's -Y); else "estimate".

    ``up``, ``floor`` and ``facing`` override the estimate in every mode. ``cameras`` (the
    calibration the points were triangulated with) is a cue to up. Other parameters: see
    :func:`estimate_alignment`.
    """
    if mode not in ("auto", "keep", "estimate"):
        raise InputError(f"align mode must be 'auto', 'keep' or 'estimate', got {mode!r}")
    P = _check_points(points)
    notes: tuple = ()
    if up is not None:
        if mode == "auto":
            mode = "keep" if is_upright(P) else "estimate"
            notes = (f"auto: the capture world {'is' if mode == 'keep' else 'is not'} Z-up with the feet near "
                     f"z = 0: {mode}",)
        est = _given_up(P, up, "given", _try_estimate_up(P, cameras))
    elif mode == "keep":
        est = _given_up(P, (0.0, 0.0, 1.0), "kept", _try_estimate_up(P, cameras))
    if mode == "keep" or up is not None:
        notes += _disagreement(est)
    elif mode == "estimate":
        est = estimate_up(P, cameras)
    else:
        mode, est, note = _auto_up(P, cameras)
        notes = (note,)
    if mode == "keep" and floor is None:
        a = _alignment_from(P, est, "keep", foot_height, facing, 0.0, None, center)
        return dataclasses.replace(a, floor_source="kept", notes=notes + a.notes)
    a = _alignment_from(P, est, mode, foot_height, facing, floor, foot_height_ratio, center)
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
