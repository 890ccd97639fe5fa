# SPDX-License-Identifier: GPL-3.0-or-later
"""BVH writer for the solved 15-DOF skeleton: a head root with position channels, two joints per limb.

The file is Y-up (the BVH custom; Blender's importer converts it with its default axes, forward -Z,
up Y, back to this model frame): BVH (x, y, z) = model (X, Z, -Y), so +x is the character's left
and it faces +z. Lengths are in metres by default (``units="cm"`` multiplies them by 100).

The rest pose is a T-pose with the legs straight down: arms along +-x, legs along -y. In it every
joint's rotation is a simple function of the model's angles (docs/model.md, "BVH export"):

==============  ============================  ========================  =====================
limb            shoulder / hip channels       values                    elbow / knee values
==============  ============================  ========================  =====================
LeftArm         Zrotation Yrotation Xrotation (t1, -t2, 0)              (0, -t3, 0)
RightArm        Zrotation Yrotation Xrotation (t1 - 180, t2, 0)         (0, t3, 0)
LeftLeg         Zrotation Xrotation Yrotation (t1 + 90, -t2, 0)         (0, t3, 0)
RightLeg        Zrotation Xrotation Yrotation (t1 - 270, -t2, 0)        (0, t3, 0)
==============  ============================  ========================  =====================

Rotations are intrinsic in the order the channels are listed (BVH's rule: the local rotation is
R = R_first R_second R_third), which reproduces core.solver.kinematics.forward_kinematics exactly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..body import Body
from ..errors import InputError
from ..names import CHANNELS, LIMB_ROOTS

MIDDLE_JOINTS = ("LeftElbow", "RightElbow", "LeftKnee", "RightKnee")
"""BVH joint names of the elbows and knees (LIMBS order); the shoulders and hips are LIMB_ROOTS."""

_ORDER = ("Zrotation Yrotation Xrotation",) * 2 + ("Zrotation Xrotation Yrotation",) * 2
_REST = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, -1.0, 0.0]])  # BVH axes
# per limb: root channel values = (t1 * a + b, t2 * c, 0), middle = (0, t3 * e, 0)
_T1_SHIFT = np.array([0.0, -180.0, 90.0, -270.0])
_T2_SIGN = np.array([-1.0, 1.0, -1.0, -1.0])
_T3_SIGN = np.array([-1.0, 1.0, 1.0, 1.0])
_UNITS = {"m": 1.0, "cm": 100.0}


def bvh_from_model(v: np.ndarray) -> np.ndarray:
    """Model-frame vectors (..., 3) (Z up, facing -Y) to BVH axes (Y up, facing +Z): (X, Z, -Y)."""
    v = np.asarray(v, dtype=np.float64)
    return np.stack([v[..., 0], v[..., 2], -v[..., 1]], axis=-1)


def model_from_bvh(v: np.ndarray) -> np.ndarray:
    """BVH-axes vectors (..., 3) back to the model frame: (x, -z, y)."""
    v = np.asarray(v, dtype=np.float64)
    return np.stack([v[..., 0], -v[..., 2], v[..., 1]], axis=-1)


def bvh_motion(channels: np.ndarray) -> np.ndarray:
    """The BVH MOTION values, shape (F, 27), for 15-DOF channels (F, 15); positions still in metres.

    Column order: Head Xposition Yposition Zposition, then per limb (LIMBS order) the three
    rotations of the shoulder/hip and of the elbow/knee in the order of their CHANNELS lines.
    """
    ch = np.asarray(channels, dtype=np.float64)
    F = ch.shape[0]
    out = np.zeros((F, 27))
    out[:, 0:3] = bvh_from_model(ch[:, 0:3])
    for i in range(4):
        t1, t2, t3 = ch[:, 3 + 3 * i], ch[:, 4 + 3 * i], ch[:, 5 + 3 * i]
        c = 3 + 6 * i
        out[:, c] = t1 + _T1_SHIFT[i]
        out[:, c + 1] = _T2_SIGN[i] * t2
        out[:, c + 4] = _T3_SIGN[i] * t3
    return out


def _hierarchy(body: Body, scale: float) -> str:
    fmt = "{:.8f} {:.8f} {:.8f}".format
    offs = bvh_from_model(body.limb_root_offsets()) * scale
    L = body.limb_lengths() * scale
    lines = ["HIERARCHY", "ROOT Head", "{", "\tOFFSET 0.00000000 0.00000000 0.00000000",
             "\tCHANNELS 3 Xposition Yposition Zposition"]
    for i in range(4):
        lines += [f"\tJOINT {LIMB_ROOTS[i]}", "\t{", "\t\tOFFSET " + fmt(*offs[i]),
                  f"\t\tCHANNELS 3 {_ORDER[i]}",
                  f"\t\tJOINT {MIDDLE_JOINTS[i]}", "\t\t{", "\t\t\tOFFSET " + fmt(*(_REST[i] * L[i, 0])),
                  f"\t\t\tCHANNELS 3 {_ORDER[i]}",
                  "\t\t\tEnd Site", "\t\t\t{", "\t\t\t\tOFFSET " + fmt(*(_REST[i] * L[i, 1])), "\t\t\t}",
                  "\t\t}", "\t}"]
    lines.append("}")
    return "\n".join(lines) + "\n"


def write_bvh(path: str | Path, channels: np.ndarray, body: Body, fps: float, frame_start: int = 0,
              units: str = "m") -> None:
    """Write solved 15-DOF channels as a BVH file any animation package can import.

    Parameters
    ----------
    path : str or Path
        The .bvh file to write (overwritten).
    channels : array, shape (F, 15)
        CHANNELS order (metres, degrees), F >= 1, all finite (fit or fill gaps first).
    body : Body
        The skeleton's offsets and segment lengths (the same body the channels were solved for).
    fps : float
        Frames per second; ``Frame Time`` is 1 / fps.
    frame_start : int
        Scene frame number of ``channels[0]``. BVH has no field for it (an importer starts the
        motion where it is told, e.g. Blender's "Start Frame"); it is used to name frames in errors.
    units : {"m", "cm"}
        Length unit of OFFSET and position values in the file.
    """
    ch = np.asarray(channels, dtype=np.float64)
    if ch.ndim != 2 or ch.shape[1] != 15 or ch.shape[0] < 1:
        raise InputError(f"BVH export needs channels of shape (F >= 1, 15), got {ch.shape}", path=str(path))
    if not (isinstance(fps, (int, float)) and np.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive number, got {fps!r}", path=str(path))
    if units not in _UNITS:
        raise InputError(f"units must be one of {sorted(_UNITS)}, got {units!r}", path=str(path))
    bad = ~np.isfinite(ch)
    if bad.any():
        f, c = np.argwhere(bad)[0]
        raise InputError(f"channel {CHANNELS[c]} is not finite at frame {frame_start + int(f)} "
                         f"({int(bad.any(axis=1).sum())} frames have missing values): BVH cannot store gaps; "
                         "fit the channels or fill the gaps before exporting", path=str(path))
    scale = _UNITS[units]
    motion = bvh_motion(ch)
    motion[:, 0:3] *= scale
    p = Path(path)
    try:
        with p.open("w", encoding="ascii", newline="\n") as fh:
            fh.write(_hierarchy(body, scale))
            fh.write(f"MOTION\nFrames: {ch.shape[0]}\nFrame Time: {1.0 / fps:.10f}\n")
            np.savetxt(fh, motion, fmt="%.7f", delimiter=" ")
    except OSError as e:
        raise InputError(f"cannot write: {e.strerror}", path=str(p)) from None
