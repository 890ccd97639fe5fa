# SPDX-License-Identifier: GPL-3.0-or-later
"""What the solver dropped and clamped, and its effector error, counted from a Motion's diagnostics (bpy-free)."""

from __future__ import annotations

import numpy as np


def dropped_mask(removed, n_frames: int):
    """(F, 5) bool: samples the pipeline removed (large error, spike, speed, out of reach), from the
    ``diagnostics["removed"]`` reason codes; samples that were never seen (MISSING) are not drops."""
    from ...core.solver.outliers import KEPT, MISSING

    r = np.asarray(removed if removed is not None else np.zeros((n_frames, 5)))
    r = r.reshape(n_frames, -1) if r.size else np.zeros((n_frames, 5))
    return (r != KEPT) & (r != MISSING)


def clamped_mask(flags, n_frames: int):
    """(F, 4) bool: limbs whose IK target was out of reach or hit a joint limit, from the solve_ik bitmasks
    in ``diagnostics["clamped"]`` (a resolved ambiguity is not a clamp)."""
    from ...core.solver.ik import LIMIT_CLAMPED, REACH_CLAMPED

    f = np.asarray(flags if flags is not None else np.zeros((n_frames, 4)))
    f = f.reshape(n_frames, -1).astype(np.int64) if f.size else np.zeros((n_frames, 4), np.int64)
    return (f & (REACH_CLAMPED | LIMIT_CLAMPED)) != 0


def motion_counts(motion) -> dict:
    """Dropped samples/frames, clamped frames and the solver's effector error (filtered targets against the
    character's FK, metres) of a Motion."""
    F = len(motion.frames)
    removed = dropped_mask(motion.diagnostics.get("removed"), F)
    clamped = clamped_mask(motion.diagnostics.get("clamped"), F)
    err = motion.diagnostics.get("effector_error_m")
    if err is None:
        err = np.linalg.norm(np.asarray(motion.effectors) - np.asarray(motion.targets), axis=-1)
    err = np.asarray(err, dtype=np.float64)
    fin = err[np.isfinite(err)]
    return {"dropped_samples": int(removed.sum()), "dropped_frames": int(removed.any(1).sum()),
            "clamped_frames": int(clamped.any(1).sum()),
            "max_effector_error": float(fin.max()) if fin.size else 0.0,
            "rms_effector_error": float(np.sqrt(np.mean(fin ** 2))) if fin.size else 0.0}
