# SPDX-License-Identifier: GPL-3.0-or-later
"""The body: head height, head->shoulder/hip offsets and eight segment lengths (docs/model.md)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import BodyError
from .names import LIMB_ROOTS, LIMB_SEGMENTS

SEGMENTS = tuple(s for pair in LIMB_SEGMENTS for s in pair)

# Segment proportions of body height H, from Drillis & Contini (1966) as tabulated in
# D. A. Winter, "Biomechanics and Motor Control of Human Movement", 4th ed., Wiley 2009, Fig. 4.1:
# top of head 1.000 H, chin 0.870 H, shoulder 0.818 H, elbow 0.630 H, wrist 0.485 H,
# hip (greater trochanter) 0.530 H, knee 0.285 H, ankle 0.039 H, shoulder width 0.259 H, hip width 0.191 H.
WINTER = {
    "head_centre": (1.000 + 0.870) / 2,   # the Head effector: the middle of the head
    "shoulder": 0.818,
    "elbow": 0.630,
    "wrist": 0.485,
    "hip": 0.530,
    "knee": 0.285,
    "ankle": 0.039,
    "shoulder_width": 0.259,
    "hip_width": 0.191,
}


MAX_BODY_M = 1e4
"""Largest body length accepted (metres): larger values are a corrupt file or a unit mistake."""


def _positive_metres(v) -> bool:
    """A real number (not a bool), finite, in (0, MAX_BODY_M]."""
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        return False
    try:
        x = float(v)
    except OverflowError:
        return False
    return math.isfinite(x) and 0 < x <= MAX_BODY_M


@dataclass(frozen=True)
class Body:
    """A character's (or an actor's) proportions, metres, in the model frame (Z up, facing -Y, +X = its left).

    Attributes
    ----------
    head_height : float
        Height of the Head effector above the floor when standing upright.
    offsets : dict of str -> array, shape (3,)
        Vector from the Head effector to each of LeftShoulder, RightShoulder, LeftHip, RightHip.
    lengths : dict of str -> float
        LeftUpperArm, LeftForearm, RightUpperArm, RightForearm, LeftThigh, LeftShin, RightThigh, RightShin.
    """

    head_height: float
    offsets: dict
    lengths: dict

    def __post_init__(self) -> None:
        if not _positive_metres(self.head_height):
            raise BodyError(f"head_height must be a positive number of metres (at most {MAX_BODY_M:g}), "
                            f"got {self.head_height!r}")
        offs = {}
        for k in LIMB_ROOTS:
            if k not in self.offsets:
                raise BodyError(f"offsets needs '{k}'")
            raw = self.offsets[k]
            try:
                v = np.asarray(raw, dtype=np.float64)
            except (TypeError, ValueError, OverflowError):
                v = np.full(0, np.nan)
            if (v.shape != (3,) or not np.all(np.isfinite(v)) or np.abs(v).max() > MAX_BODY_M
                    or any(isinstance(x, bool) for x in np.ravel(np.asarray(raw, dtype=object)))):
                raise BodyError(f"offsets.{k} must be 3 finite numbers [x, y, z] of metres (at most "
                                f"{MAX_BODY_M:g}), got {raw!r}")
            offs[k] = v
        lens = {}
        for k in SEGMENTS:
            if k not in self.lengths:
                raise BodyError(f"lengths needs '{k}'")
            v = self.lengths[k]
            if not _positive_metres(v):
                raise BodyError(f"lengths.{k} must be a positive number of metres (at most {MAX_BODY_M:g}), "
                                f"got {v!r}")
            lens[k] = float(v)
        extra = set(self.offsets) - set(LIMB_ROOTS)
        if extra:
            raise BodyError(f"unknown offsets: {', '.join(sorted(extra))}")
        extra = set(self.lengths) - set(SEGMENTS)
        if extra:
            raise BodyError(f"unknown lengths: {', '.join(sorted(extra))}")
        object.__setattr__(self, "head_height", float(self.head_height))
        object.__setattr__(self, "offsets", offs)
        object.__setattr__(self, "lengths", lens)

    # -- derived quantities -------------------------------------------------------------------
    def limb_root_offsets(self) -> np.ndarray:
        """Offsets head -> LeftShoulder, RightShoulder, LeftHip, RightHip, shape (4, 3)."""
        return np.array([self.offsets[k] for k in LIMB_ROOTS])

    def limb_lengths(self) -> np.ndarray:
        """(proximal, distal) segment lengths per limb, shape (4, 2), in LIMBS order."""
        return np.array([[self.lengths[a], self.lengths[b]] for a, b in LIMB_SEGMENTS])

    def scaled(self, factor: float) -> "Body":
        """The same body with every length multiplied by ``factor``."""
        return Body(self.head_height * factor, {k: v * factor for k, v in self.offsets.items()},
                    {k: v * factor for k, v in self.lengths.items()})

    def to_dict(self) -> dict:
        return {"head_height": self.head_height,
                "offsets": {k: [float(x) for x in self.offsets[k]] for k in LIMB_ROOTS},
                "lengths": {k: self.lengths[k] for k in SEGMENTS}}

    @classmethod
    def from_dict(cls, d: dict, path: str | None = None) -> "Body":
        if not isinstance(d, dict):
            raise BodyError("a body must be a JSON object", path=path)
        for key in ("head_height", "offsets", "lengths"):
            if key not in d:
                raise BodyError(f"missing key '{key}'", path=path)
        if not isinstance(d["offsets"], dict) or not isinstance(d["lengths"], dict):
            raise BodyError("'offsets' and 'lengths' must be JSON objects", path=path)
        try:
            return cls(d["head_height"], d["offsets"], d["lengths"])
        except BodyError as e:
            raise BodyError(e.message, path=path) from None
        except (TypeError, ValueError) as e:
            raise BodyError(f"wrong value type: {e}", path=path) from None


DEFAULT_HEIGHT_M = 1.75
"""The standing height of the default character (the command line's ``--height`` when none is given), metres."""


def default_body(height: float) -> Body:
    """A body of standing height ``height`` (metres, top of head) from Winter's proportions.

    The Head effector is the centre of the head (midway between chin and top of head); hands are
    the wrists and feet the ankles, as the trackers in this product see them. The hip joint centres
    sit at the greater-trochanter height, half a hip width either side of the mid-line.
    """
    if not (isinstance(height, (int, float)) and math.isfinite(height) and 0.3 < height < 3.5):
        raise BodyError(f"height must be a person's standing height in metres (0.3 .. 3.5), got {height!r}")
    H = float(height)
    w = WINTER
    head = w["head_centre"] * H
    sx = w["shoulder_width"] / 2 * H
    hx = w["hip_width"] / 2 * H
    upper = (w["shoulder"] - w["elbow"]) * H
    fore = (w["elbow"] - w["wrist"]) * H
    thigh = (w["hip"] - w["knee"]) * H
    shin = (w["knee"] - w["ankle"]) * H
    offsets = {
        "LeftShoulder": [sx, 0.0, w["shoulder"] * H - head],
        "RightShoulder": [-sx, 0.0, w["shoulder"] * H - head],
        "LeftHip": [hx, 0.0, w["hip"] * H - head],
        "RightHip": [-hx, 0.0, w["hip"] * H - head],
    }
    lengths = {"LeftUpperArm": upper, "LeftForearm": fore, "RightUpperArm": upper, "RightForearm": fore,
               "LeftThigh": thigh, "LeftShin": shin, "RightThigh": thigh, "RightShin": shin}
    return Body(head, offsets, lengths)


def standing_foot_height(body: Body) -> float:
    """Height of the foot effectors above the floor when the body stands with straight legs."""
    return float(np.mean([body.head_height + body.offsets[h][2] - body.lengths[t] - body.lengths[s]
                          for h, t, s in (("LeftHip", "LeftThigh", "LeftShin"),
                                          ("RightHip", "RightThigh", "RightShin"))]))


def load_body(path: str | Path) -> Body:
    """Read a body JSON file (docs/formats.md)."""
    from .fileio import load_json

    p = Path(path)
    d = load_json(p, error=BodyError)
    return Body.from_dict(d, path=str(p))


def save_body(body: Body, path: str | Path) -> None:
    Path(path).write_text(json.dumps(body.to_dict(), indent=2) + "\n", encoding="utf-8")
