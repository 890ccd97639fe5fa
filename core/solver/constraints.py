# SPDX-License-Identifier: GPL-3.0-or-later
"""Stages 4 and 5: scaling by head height, and the body-length constraints (paper, steps 3 and 4)."""

from __future__ import annotations

import numpy as np

from ..body import Body, standing_foot_height
from ..errors import CaptureError, option_ref
from .options import default

HEAD, FEET = 0, (3, 4)


def actor_head_height(points: np.ndarray, foot_height_ratio: float = 0.0) -> tuple[float, dict]:
    """A robust estimate of the actor's head height over the take (head effector above the floor when standing).

    The floor is z = 0 (after world alignment). Standing frames are those where both feet are near their lowest
    level over the take (within 8 cm of the 5th percentile of each foot's height); the estimate is the median
    head height over those frames. Fewer than 10 such frames: the 80th percentile of head height over the take.

    Parameters
    ----------
    points : array, shape (F, 5, 3), metres, Z up, floor at z = 0; NaN = missing
    foot_height_ratio : float
        Unused here (kept for symmetry with :func:`scale_factor`).

    Returns
    -------
    height : float, metres
    info : dict with ``method`` and ``standing_frames``.
    """
    P = np.asarray(points, dtype=np.float64)
    hz = P[:, HEAD, 2]
    if not np.any(np.isfinite(hz)):
        raise CaptureError("the Head effector is never seen: the head height (and the scale) cannot be estimated")
    fz = P[:, FEET, 2]
    low = np.nanpercentile(fz, 5, axis=0) if np.any(np.isfinite(fz)) else np.array([np.nan, np.nan])
    with np.errstate(invalid="ignore"):
        standing = np.all(fz <= low + 0.08, axis=1) & np.isfinite(hz)
    if standing.sum() >= 10:
        return float(np.median(hz[standing])), {"method": "median over standing frames",
                                                  "standing_frames": int(standing.sum())}
    return float(np.nanpercentile(hz, 80)), {"method": "80th percentile of head height", "standing_frames": 0}


def scale_factor(actor_head_height_m: float, character: Body) -> float:
    """The paper's scale constant: actor's head height over the character's. Positions are divided by it."""
    if not (np.isfinite(actor_head_height_m) and actor_head_height_m > 0.2):
        raise CaptureError(f"the actor's head height came out as {actor_head_height_m:.3f} m: the capture's floor "
                           f"or up direction is wrong (check the calibration, or set {option_ref('up')}, or "
                           f"{option_ref('align')} keep)", option="up")
    return float(actor_head_height_m / character.head_height)


REACH_DROPPED = 1
"""Code in the ``reach`` diagnostic: the sample was farther from its shoulder/hip than the limb can reach."""


def reach_constraints(points: np.ndarray, body: Body, tolerance: float = default("reach_tolerance"),
                      fps: float | None = None, max_run_s: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    """Body-length constraints: drop hands (feet) clearly out of reach of their shoulders (hips) for a moment.

    Shoulders and hips are estimated from the head by the body's fixed offsets (the model has no trunk rotation).
    A sample is out of reach when ``|hand - shoulder| > (upper_arm + forearm) * (1 + tolerance)`` (likewise feet
    with the leg). Real actors stretch to full reach all the time and the character's proportions never match the
    actor's exactly, so samples only slightly past reach are kept (the IK clamps them to full reach).

    An effector cannot leave its limb's reach for an instant and come back: a run of out-of-reach samples no longer
    than ``max_run_s`` is a tracking error and is dropped (the B-spline fills it, as the paper does). A longer run
    is the character's proportions (e.g. arms shorter, relative to the head height, than the actor's): those samples
    are real motion and are kept, and the IK returns the closest reachable pose (flagged). Dropping them would
    replace whole stretches of motion with a blind bridge.

    Parameters
    ----------
    points : array, shape (F, 5, 3), character scale, metres
    body : Body
    tolerance : float
        Fraction of the limb length allowed past full reach.
    fps : float, optional
        Frame rate, to turn ``max_run_s`` into frames; None drops every out-of-reach sample (the paper's rule).
    max_run_s : float
        Longest run of out-of-reach samples treated as an error, seconds.

    Returns
    -------
    dropped : array of bool, shape (F, 5) (the Head column is always False)
    reach_ratio : array, shape (F, 4): distance over limb length per limb (NaN where unknown)
    """
    P = np.asarray(points, dtype=np.float64)
    roots = P[:, HEAD:HEAD + 1, :] + body.limb_root_offsets()[None]
    dist = np.linalg.norm(P[:, 1:5, :] - roots, axis=-1)
    ratio = dist / body.limb_lengths().sum(axis=1)[None]
    dropped = np.zeros(P.shape[:2], dtype=bool)
    with np.errstate(invalid="ignore"):
        out = ratio > 1.0 + tolerance
    if fps is not None:
        max_run = max(1, int(round(max_run_s * fps)))
        for i in range(out.shape[1]):
            out[:, i] &= _run_lengths(out[:, i]) <= max_run
    dropped[:, 1:] = out
    return dropped, ratio


def _run_lengths(mask: np.ndarray) -> np.ndarray:
    """For each True sample, the length of the run of consecutive True samples it belongs to (0 where False)."""
    m = np.asarray(mask, dtype=bool)
    if not m.any():
        return np.zeros(m.shape, dtype=np.int64)
    edges = np.diff(np.concatenate([[0], m.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    out = np.zeros(m.shape, dtype=np.int64)
    lengths = stops - starts
    run_id = np.cumsum(edges[:-1] == 1) - 1
    out[m] = lengths[run_id[m]]
    return out


__all__ = ["actor_head_height", "scale_factor", "reach_constraints", "standing_foot_height", "REACH_DROPPED"]
