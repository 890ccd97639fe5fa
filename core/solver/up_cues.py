# SPDX-License-Identifier: GPL-3.0-or-later
"""Cues to the up direction (cameras, floor under the feet, body) with their uncertainty, and their combination."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import f as f_dist

CAMERA_ROLL_PRIOR_DEG = 2.0
"""Typical roll of a camera mounted by hand (degrees): the prior of the roll spread estimated from the rig."""
CAMERA_ROLL_PRIOR_WEIGHT = 2.0
"""Degrees of freedom the prior roll counts for, against the n - 2 of the rig's own roll residuals."""
MIN_CAMERA_ROLL_DEG = 0.25
"""Smallest roll spread assumed (degrees): calibration error and mount play."""
MAX_CAMERA_ROLL_DEG = 30.0
"""A camera whose horizontal image axis is further than this from horizontal is not used (degrees)."""
MIN_AXIS_SPREAD = 0.35
"""The cameras fix a tilt direction of up only where their x-axes spread along it: the root of the sum of
squares of their components along it at least this (two cameras whose headings differ by 28 degrees). Below
it the direction is left to the other cues: the fix would hang on the difference of two rolls (a stereo
pair 1.2 m apart 4 m away, 17 degrees: a 1 degree roll difference tilts its pitch by 3.4)."""
BODY_SIGMA_DEG = 10.0
"""Standard deviation of the head-over-feet direction from up over a take (degrees): a standing actor leans a
few degrees, one balancing on a leg up to 18, a seated one 15-25 (the head is over the hips, the feet are in
front); where cameras or the floor say more, they outvote it."""
FOOT_LEVEL_BIAS_M = 0.02
"""Height difference (metres) two floor contacts of the feet may show on a flat floor: detector bias between
views, shoes, ankles. Over a lever of 2 x the contacts' spread it bounds the tilt of the floor cue."""
IMAGE_DOWN_SIGMA_DEG = 20.0
"""Standard deviation of the mean image "down" direction from gravity (degrees): cameras pitch toward the
actor by 5-40 degrees; a ring's pitches cancel, a pair's do not. Used only where no other cue constrains."""
OUTLIER_CHI2 = {1: 6.63, 2: 9.21}
"""99 % quantiles of chi-square with 1 and 2 degrees of freedom: a cue further than this from the rest is
down-weighted (by (quantile / chi2)^2); more constraints use the Wilson-Hilferty approximation."""
BOUND_SIGMAS = math.sqrt(-2.0 * math.log(0.05))
"""Radius (in standard deviations of the worst direction) holding 95 % of a 2-D Gaussian angle error."""


@dataclass(frozen=True)
class Cue:
    """Constraints ``up . a_i = 0`` (each with its own standard deviation) from one source.

    Attributes
    ----------
    name : str
        "cameras", "floor plane", "floor line", "body" or "image down".
    rows : array, shape (k, 3)
        Unit vectors the up direction is perpendicular to.
    sigma_deg : array, shape (k,)
        Standard deviation of each constraint, degrees (the angle ``asin(up . a_i)``).
    up : array, shape (3,) or None
        The cue's own estimate of up, when it constrains both directions.
    detail : str
        One line on what was measured.
    """

    name: str
    rows: np.ndarray
    sigma_deg: np.ndarray
    up: np.ndarray | None
    detail: str = ""

    def information(self) -> np.ndarray:
        """Sum of ``a a^T / sigma^2`` over the constraints, shape (3, 3), radians^-2."""
        s = np.radians(self.sigma_deg)
        return (self.rows / s[:, None]).T @ (self.rows / s[:, None])

    def chi2(self, u: np.ndarray) -> float:
        """Squared normalised distance of the unit vector u from this cue's constraints."""
        return float(np.sum((np.arcsin(np.clip(self.rows @ u, -1, 1)) / np.radians(self.sigma_deg)) ** 2))


def _perpendicular_pair(d: np.ndarray) -> np.ndarray:
    """Two unit vectors perpendicular to the unit vector d and to each other, shape (2, 3)."""
    a = np.eye(3)[np.argmin(np.abs(d))]
    e1 = np.cross(d, a)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(d, e1)])


def direction_cue(name: str, d: np.ndarray, sigma_deg: float, detail: str = "") -> Cue:
    """A cue that is a direction d (unit, shape (3,)) with an isotropic standard deviation, degrees."""
    return Cue(name, _perpendicular_pair(d), np.full(2, float(sigma_deg)), d, detail)


def _horizontal_axes(cameras, u_ref: np.ndarray | None) -> tuple[np.ndarray, list, list]:
    """Per camera the image axis (x, or y for a camera turned to portrait) nearest horizontal, in world
    coordinates, shape (n, 3); the cameras used; notes on the cameras left out."""
    rows, used, notes = [], [], []
    for c in cameras:
        x, y = c.R[0], c.R[1]
        if u_ref is None:
            rows.append(x)
            used.append(c)
            continue
        a = x if abs(x @ u_ref) <= abs(y @ u_ref) else y
        tilt = math.degrees(math.asin(min(1.0, abs(a @ u_ref))))
        if tilt > MAX_CAMERA_ROLL_DEG:
            notes.append(f"camera '{c.name}': no image axis within {MAX_CAMERA_ROLL_DEG:g} degrees of horizontal "
                         f"({tilt:.1f}): not used for up")
            continue
        rows.append(a)
        used.append(c)
    return np.asarray(rows, dtype=np.float64).reshape(-1, 3), used, notes


def camera_cue(cameras, u_ref: np.ndarray | None = None) -> tuple[Cue | None, list]:
    """Up from the rig: cameras mounted without roll have horizontal image x-axes, so up is the
    least-squares null vector of the stacked x-axes.

    The roll spread is estimated from the rig itself (the residual angles of the x-axes to the null
    vector, n - 2 degrees of freedom, shrunk toward CAMERA_ROLL_PRIOR_DEG) and widened for the
    uncertainty of that estimate (Student-like: the F distribution with 2 and nu degrees of freedom, so
    a 4-camera rig's bound is 1.5 x wider than a known spread would give); constraints are kept only
    in the directions the axes spread along (MIN_AXIS_SPREAD: two nearly parallel cameras fix the
    sideways tilt, not the pitch). ``u_ref`` (a rough up, e.g. the body's) picks x or y per camera
    (portrait cameras) and leaves out cameras rolled by more than MAX_CAMERA_ROLL_DEG.

    Returns
    -------
    (cue or None, notes)
    """
    A, used, notes = _horizontal_axes(list(cameras or []), u_ref)
    if len(A) < 2:
        return None, notes
    w, V = np.linalg.eigh(A.T @ A)
    u = V[:, 0]
    down = -np.mean([c.R[1] for c in used], axis=0)
    if u @ (u_ref if u_ref is not None else down) < 0:
        u = -u
    n = len(A)
    r = np.degrees(np.arcsin(np.clip(A @ u, -1, 1)))
    dof = max(n - 2, 0)
    roll = math.sqrt((CAMERA_ROLL_PRIOR_WEIGHT * CAMERA_ROLL_PRIOR_DEG ** 2 + float(np.sum(r ** 2)) * (dof > 0))
                     / (CAMERA_ROLL_PRIOR_WEIGHT + dof))
    roll = max(roll, MIN_CAMERA_ROLL_DEG)
    # the spread is itself estimated (nu degrees of freedom): widen it so that the Gaussian 95 % radius
    # BOUND_SIGMAS x sigma equals the F-distribution's sqrt(2 F(0.95; 2, nu)) x roll
    nu = CAMERA_ROLL_PRIOR_WEIGHT + dof
    roll_eff = roll * math.sqrt(2 * float(f_dist.ppf(0.95, 2, nu))) / BOUND_SIGMAS
    # the information of n rows of sigma = roll: sum a a^T / roll^2, kept in its principal directions
    # perpendicular to u along which the axes spread by MIN_AXIS_SPREAD
    T = V[:, 1:]
    spread = np.sqrt(np.maximum(w[1:], 0.0))
    sig = roll_eff / np.maximum(spread, 1e-6)
    keep = spread >= MIN_AXIS_SPREAD
    if not keep.any():
        return None, notes + ["the cameras' image axes do not fix the up direction"]
    detail = (f"{n} cameras, roll spread {roll:.2f} deg (largest residual {np.max(np.abs(r)):.1f}), axis "
              f"spread {spread[0]:.2f} / {spread[1]:.2f}" + ("" if keep.all() else
                                                             ": one direction only (axes nearly parallel)"))
    return Cue("cameras", T.T[keep], sig[keep], u if keep.all() else None, detail), notes


def image_down_cue(cameras) -> Cue | None:
    """The mean of the cameras' image "down" directions (negated): gravity to within their pitch."""
    if not cameras:
        return None
    d = -np.mean([c.R[1] for c in cameras], axis=0)
    if np.linalg.norm(d) < 1e-6:
        return None
    return direction_cue("image down", d / np.linalg.norm(d), IMAGE_DOWN_SIGMA_DEG,
                         f"mean image down of {len(cameras)} cameras")


def body_cue(u_body: np.ndarray | None) -> Cue | None:
    """The mean head-over-feet direction, with BODY_SIGMA_DEG."""
    if u_body is None:
        return None
    return direction_cue("body", u_body, BODY_SIGMA_DEG, "mean head-over-feet direction")


def floor_cue(Q: np.ndarray, u_ref: np.ndarray, min_spread_m: float) -> Cue | None:
    """Up from floor contacts Q (n, 3), metres: perpendicular to every direction they spread along by
    more than ``min_spread_m`` (standard deviation); each such constraint has the tilt a height error
    of FOOT_LEVEL_BIAS_M + their RMS off the plane gives over twice that spread. Two directions: a
    "floor plane" (its normal is the cue's up); one: a "floor line" (e.g. two planted feet)."""
    if len(Q) < 3:
        return None
    X = Q - Q.mean(axis=0)
    w, V = np.linalg.eigh(X.T @ X / len(Q))                                 # ascending
    s = np.sqrt(np.maximum(w, 0.0))
    spread = s[1:] > min_spread_m
    if not spread.any():
        return None
    rms = float(s[0]) if spread.all() else float(np.sqrt(np.mean((X @ u_ref) ** 2)))
    rows = V[:, 1:].T[spread]
    sig = np.degrees(np.arctan((FOOT_LEVEL_BIAS_M + rms) / (2 * s[1:][spread])))
    if spread.all():
        n = V[:, 0] if V[:, 0] @ u_ref >= 0 else -V[:, 0]
        return Cue("floor plane", rows, sig, n, f"{len(Q)} contacts spread {s[2]:.2f} x {s[1]:.2f} m, "
                                                  f"{1000 * rms:.0f} mm off the plane")
    return Cue("floor line", rows, sig, None, f"{len(Q)} contacts along {2 * s[2]:.2f} m")


@dataclass(frozen=True)
class Combined:
    """The up direction most consistent with a set of cues.

    Attributes
    ----------
    up : array, shape (3,)
    sigma_deg : float
        Standard deviation of the angle error in the worst-fixed direction (inflated when the cues
        disagree more than their own deviations say); inf when a direction is not fixed at all.
    bound_deg : float
        BOUND_SIGMAS x sigma_deg: the error is below it with about 95 % probability.
    weights : array, shape (n_cues,)
        1 for a cue consistent with the rest, less for one the rest outvote.
    shares : array, shape (n_cues, 2)
        Each cue's fraction of the information in the worst- and best-fixed directions.
    """

    up: np.ndarray
    sigma_deg: float
    bound_deg: float
    weights: np.ndarray
    shares: np.ndarray


def _chi2_99(k: int) -> float:
    if k in OUTLIER_CHI2:
        return OUTLIER_CHI2[k]
    z = 2.326                                                             # Wilson-Hilferty
    return k * (1 - 2 / (9 * k) + z * math.sqrt(2 / (9 * k))) ** 3


def _solve(cues: list, w: np.ndarray, sign_ref: np.ndarray) -> np.ndarray:
    M = sum(wi * c.information() for wi, c in zip(w, cues))
    u = np.linalg.eigh(M)[1][:, 0]
    return u if u @ sign_ref >= 0 else -u


def combine(cues: list, sign_ref: np.ndarray, iterations: int = 8) -> Combined:
    """Weighted least squares over all the cues' constraints (the smallest eigenvector of the summed
    information), iteratively down-weighting a cue whose chi-square exceeds its 99 % quantile, so
    a cue the others outvote (a seated actor's body, a foot biased between two views) stops pulling.
    ``sign_ref`` orients the result (head above the feet)."""
    w = np.ones(len(cues))
    for _ in range(iterations):
        u = _solve(cues, w, sign_ref)
        x2 = np.array([c.chi2(u) for c in cues])
        q = np.array([_chi2_99(len(c.rows)) for c in cues])
        w_new = (q / np.maximum(x2, q)) ** 2                              # 1 while x2 <= q
        if np.allclose(w_new, w, rtol=1e-3, atol=1e-4):
            break
        w = w_new
    u = _solve(cues, w, sign_ref)
    T = _perpendicular_pair(u).T                                          # (3, 2)
    Js = [T.T @ c.information() @ T for c in cues]
    Mt = sum(wi * J for wi, J in zip(w, Js))
    lam, E = np.linalg.eigh(Mt)
    k = sum(len(c.rows) for c in cues)
    x2 = sum(wi * c.chi2(u) for wi, c in zip(w, cues))
    birge = max(1.0, x2 / (k - 2)) if k > 2 else 1.0
    sigma = math.degrees(math.sqrt(birge / lam[0])) if lam[0] > 1e-12 else math.inf
    shares = np.array([[wi * (e @ J @ e) / max(l, 1e-300) for e, l in zip(E.T, lam)] for wi, J in zip(w, Js)])
    return Combined(u, sigma, BOUND_SIGMAS * sigma, w, shares)


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two unit vectors, degrees."""
    return math.degrees(math.acos(float(np.clip(a @ b, -1.0, 1.0))))


def cue_report(cues: list, comb: Combined) -> tuple:
    """Per cue a JSON-friendly dict: name, own up (or None), constraint deviations, angle to the
    combined up (its own up's, or its largest constraint residual), weight and information shares."""
    out = []
    for c, wi, sh in zip(cues, comb.weights, comb.shares):
        ang = angle_deg(c.up, comb.up) if c.up is not None else \
            float(np.max(np.degrees(np.abs(np.arcsin(np.clip(c.rows @ comb.up, -1, 1))))))
        out.append({"cue": c.name, "up": None if c.up is None else [float(v) for v in c.up],
                    "sigma_deg": [round(float(s), 3) for s in c.sigma_deg], "angle_deg": round(ang, 3),
                    "weight": round(float(wi), 3), "share": [round(float(s), 3) for s in sh],
                    "detail": c.detail})
    return tuple(out)


def source_name(cues: list, comb: Combined, min_share: float = 0.15) -> str:
    """The cues carrying at least ``min_share`` of the information in either principal direction."""
    order = ("cameras", "floor plane", "floor line", "body", "image down")
    names = {c.name for c, sh in zip(cues, comb.shares) if sh.max() >= min_share}
    return " + ".join(n for n in order if n in names) or "body"
