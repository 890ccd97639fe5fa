# SPDX-License-Identifier: GPL-3.0-or-later
"""Stage 9, the result's diagnostics: where the character's effectors end, how far from the targets, and which
frames the IK had to clamp."""

from __future__ import annotations

import numpy as np

from ..body import Body
from .ik import LIMIT_CLAMPED, REACH_CLAMPED, solve_ik
from .kinematics import JointLimits, forward_kinematics


def effector_diagnostics(channels: np.ndarray, targets: np.ndarray, body: Body,
                         limits: JointLimits) -> tuple[np.ndarray, dict]:
    """Forward kinematics of the fitted channels and the per-frame diagnostics of the result.

    Parameters
    ----------
    channels : array, shape (F, 15): the fitted channels per frame
    targets : array, shape (F, 5, 3), metres: the fitted targets per frame
    body : Body
    limits : JointLimits

    Returns
    -------
    effectors : array, shape (F, 5, 3), metres: FK of ``channels``
    diagnostics : dict with ``clamped`` (F, 4) IK flags of a per-frame solve of the targets (reach/limit clamps
        kept only where they matter, :func:`report_clamps`) and ``effector_error_m`` (F, 5), metres
    """
    fk = forward_kinematics(channels, body)
    ch_frame, flags = solve_ik(targets, body, limits)
    ik_err = np.linalg.norm(forward_kinematics(ch_frame, body)["effectors"] - targets, axis=-1)
    return fk["effectors"], {"clamped": report_clamps(flags, ik_err[:, 1:]),
                             "effector_error_m": np.linalg.norm(fk["effectors"] - targets, axis=-1)}


CLAMP_REPORT_M = 0.02
"""A reach or limit clamp is reported (diagnostics["clamped"]) only where the solved effector ends farther than this
from its target: after head-height scaling an actor's arms and legs are never exactly the character's, so a limb at
full stretch is "out of reach" by a centimetre or so in most frames, which tells the user nothing."""


def report_clamps(flags: np.ndarray, limb_error_m: np.ndarray) -> np.ndarray:
    """IK flags (F, 4) with REACH_CLAMPED / LIMIT_CLAMPED kept only where the limb's effector misses its target by
    more than CLAMP_REPORT_M (limb_error_m, shape (F, 4)); the other bits are kept as they are."""
    f = np.asarray(flags).astype(np.int64)
    clamp = REACH_CLAMPED | LIMIT_CLAMPED
    with np.errstate(invalid="ignore"):
        small = ~(np.asarray(limb_error_m) > CLAMP_REPORT_M)
    return np.where(small, f & ~clamp, f)
