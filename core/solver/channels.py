# SPDX-License-Identifier: GPL-3.0-or-later
"""Stages 7 and 8: where the IK is solved (the keyframes, or every frame) and the robust B-spline of the 15
channels on the targets' keyframes, kept inside the joint limits."""

from __future__ import annotations

import numpy as np

from ..curve import Spline
from .kinematics import JointLimits
from .spline import fit_lsq, paper_weights, strength_weights


def ik_sample_times(frames: np.ndarray, knots: np.ndarray, fps: float, every_frame: bool) -> tuple[np.ndarray, float]:
    """The times the IK is solved at, and their rate.

    Parameters
    ----------
    frames : array, shape (F,), frames
    knots : array, shape (K,), frames: the keyframes of the target fit
    fps : float
    every_frame : bool (SolveOptions.ik_every_frame)

    Returns
    -------
    times : array, frames: every frame, or the keyframes plus two evenly spaced samples inside each span
    rate : float, samples per second (for the paper's weight windows)
    """
    ft = frames.astype(np.float64)
    if every_frame:
        return ft, fps
    spans = np.diff(knots)
    t = np.sort(np.concatenate([knots, knots[:-1] + spans / 3, knots[:-1] + 2 * spans / 3]))
    return t, len(t) / max(t[-1] - t[0], 1.0) * fps


def fit_channels(times: np.ndarray, channels: np.ndarray, knots: np.ndarray, rate: float, filter_strength: float,
                 limits: JointLimits) -> Spline:
    """Robust weighted cubic B-spline of the IK channels on the given keyframes, inside the joint limits.

    Parameters
    ----------
    times : array, shape (N,), frames (:func:`ik_sample_times`)
    channels : array, shape (N, 15): the IK solution at ``times`` (metres, degrees); NaN rows are left out
    knots : array, shape (K,), frames: the keyframes
    rate : float, samples per second
    filter_strength : float, 0..1 (SolveOptions.filter_strength)
    limits : JointLimits

    Returns
    -------
    core.curve.Spline with 15 dimensions
    """
    valid = np.isfinite(channels).all(axis=1)
    w = strength_weights(paper_weights(channels, valid, rate), valid, filter_strength)
    return clip_to_limits(fit_lsq(times, channels, w, knots), limits)


def clip_to_limits(spline, limits: JointLimits):
    """Clip the angle channels' B-spline coefficients into the joint-limit box.

    A B-spline lies in the convex hull of its coefficients, so with every coefficient inside [low, high] the
    channel never leaves its limits at any time, between keys included; the least-squares fit can overshoot a
    limit when the IK samples sit on it (a straight knee, an arm at its highest)."""
    c = np.array(spline.c, dtype=np.float64, copy=True)
    lo = limits.table[..., 0].reshape(-1)
    hi = limits.table[..., 1].reshape(-1)
    c[:, 3:] = np.clip(c[:, 3:], lo[None, :], hi[None, :])
    return Spline(spline.t, c, spline.k)
