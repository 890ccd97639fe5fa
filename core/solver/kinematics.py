# SPDX-License-Identifier: GPL-3.0-or-later
"""Forward kinematics of the paper's 15-DOF model (8 joints) and the joint-limit table (docs/model.md).

Model frame: Z up, the character faces -Y, +X is its left. Limb i (LIMBS order) hangs from
``head + body.offsets[LIMB_ROOTS[i]]`` (the trunk does not rotate: the paper's model has no root
rotation). Angles in degrees:

* theta1 chooses the limb's plane: the plane through the shoulder (hip) that contains the forward
  axis -Y and the unit vector ``u(theta1) = (cos theta1, 0, sin theta1)``. theta1 = 0 points the
  plane out to +X (the left side), -90 straight down, 180 to -X.
* theta2 swings the proximal segment (upper arm, thigh) forward inside that plane:
  ``d(theta1, phi) = cos(phi) u(theta1) - sin(phi) e_y``; the upper arm points along
  ``d(theta1, theta2)``. theta2 > 0 is forward (-Y).
* theta3 bends the distal segment in the same plane: elbows flex forward, knees flex backward,
  as anatomy does. Forearm along ``d(theta1, theta2 + theta3)``, shin along ``d(theta1, theta2 - theta3)``.
  theta3 = 0 is a straight limb.

Left/right mirroring (x -> -x) maps (theta1, theta2, theta3) to (180 - theta1, theta2, theta3), which
is how the paper's right-arm row follows from its left-arm row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..body import Body
from ..names import LIMBS

BEND_SIGN = np.array([+1.0, +1.0, -1.0, -1.0])
"""Sign with which theta3 enters the distal segment's in-plane angle, per limb (arms +, legs -)."""


@dataclass(frozen=True)
class JointLimits:
    """Per-limb limits in degrees, shape (4, 3, 2): [limb, angle, (low, high)].

    theta1 ranges are stored in a continuous form: the right side's paper range
    [-180, -45] U [135, 180] is [135, 315] here (the same directions, mod 360), so that channels
    never jump by 360 degrees. ``low <= theta <= high`` with theta taken in that continuous form.
    """

    table: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.table, dtype=np.float64)
        if t.shape != (4, 3, 2) or not np.all(np.isfinite(t)) or np.any(t[..., 0] > t[..., 1]):
            raise ValueError("joint limits must have shape (4, 3, 2) with low <= high")
        object.__setattr__(self, "table", t)

    @classmethod
    def paper(cls) -> "JointLimits":
        """The paper's table: left arm -135..45, -90..90, 0..180; right arm mirrored; legs likewise."""
        left = [[-135.0, 45.0], [-90.0, 90.0], [0.0, 180.0]]
        right = [[135.0, 315.0], [-90.0, 90.0], [0.0, 180.0]]
        return cls(np.array([left, right, left, right]))

    @classmethod
    def from_dict(cls, d: dict) -> "JointLimits":
        """``{"LeftArm": [[lo, hi], [lo, hi], [lo, hi]], ...}`` for the four LIMBS."""
        return cls(np.array([d[name] for name in LIMBS], dtype=np.float64))

    def to_dict(self) -> dict:
        return {name: self.table[i].tolist() for i, name in enumerate(LIMBS)}


def plane_direction(theta1: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``d(theta1, phi) = cos(phi) u(theta1) - sin(phi) e_y``, angles in degrees, shape (..., 3)."""
    t1 = np.radians(theta1)
    p = np.radians(phi)
    cp = np.cos(p)
    return np.stack([cp * np.cos(t1), -np.sin(p), cp * np.sin(t1)], axis=-1)


def limb_fk(angles: np.ndarray, lengths: np.ndarray, bend_sign: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions of the middle joint and the end of one limb relative to its root.

    Parameters
    ----------
    angles : array, shape (..., 3), degrees (theta1, theta2, theta3)
    lengths : array, shape (2,), metres (proximal, distal)
    bend_sign : +1 for arms (elbow flexes forward), -1 for legs (knee flexes backward)

    Returns
    -------
    mid, end : arrays, shape (..., 3), metres, relative to the limb root
    """
    a = np.asarray(angles, dtype=np.float64)
    mid = lengths[0] * plane_direction(a[..., 0], a[..., 1])
    end = mid + lengths[1] * plane_direction(a[..., 0], a[..., 1] + bend_sign * a[..., 2])
    return mid, end


def forward_kinematics(channels: np.ndarray, body: Body) -> dict:
    """World positions of every joint from the 15 channels.

    Parameters
    ----------
    channels : array, shape (F, 15) in CHANNELS order (metres, degrees)
    body : Body

    Returns
    -------
    dict with
      ``effectors`` : array (F, 5, 3), EFFECTORS order (head, hands, feet)
      ``roots`` : array (F, 4, 3), shoulders and hips (LIMB_ROOTS order)
      ``mids`` : array (F, 4, 3), elbows and knees (LIMBS order)
    """
    ch = np.asarray(channels, dtype=np.float64)
    if ch.ndim != 2 or ch.shape[1] != 15:
        raise ValueError(f"channels must have shape (F, 15), got {ch.shape}")
    head = ch[:, 0:3]
    roots = head[:, None, :] + body.limb_root_offsets()[None]
    L = body.limb_lengths()
    mids = np.empty_like(roots)
    ends = np.empty_like(roots)
    for i in range(4):
        m, e = limb_fk(ch[:, 3 + 3 * i: 6 + 3 * i], L[i], BEND_SIGN[i])
        mids[:, i] = roots[:, i] + m
        ends[:, i] = roots[:, i] + e
    eff = np.concatenate([head[:, None, :], ends], axis=1)
    return {"effectors": eff, "roots": roots, "mids": mids}
