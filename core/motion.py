# SPDX-License-Identifier: GPL-3.0-or-later
"""The pipeline's result (Motion) and its JSON form MOTION.json (docs/formats.md)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .body import Body
from .cameras import Camera
from .errors import FormatError, InputError
from .names import CHANNELS, EFFECTORS


@dataclass
class Motion:
    """What the core hands to the Blender layer and writes as MOTION.json.

    Attributes
    ----------
    fps : float
    frames : array of int, shape (F,)
        Frame numbers, consecutive from ``frame_start``.
    channels : array, shape (F, 15)
        The 15 channels (CHANNELS order) sampled per frame: metres for HeadX/Y/Z, degrees for the
        angles (theta1 in the continuous form of core.solver.kinematics.JointLimits).
    spline : core.curve.Spline
        The channels as a cubic B-spline over frame numbers (15 dimensions); its knots are the keyframes.
    targets : array, shape (F, 5, 3)
        The filtered effector targets the IK solved for (model frame, character scale, metres).
    effectors : array, shape (F, 5, 3)
        Forward kinematics of ``channels``: where the character's effectors are.
    body : Body
        The character body the channels are for.
    diagnostics : dict of str -> array or value
        Per-frame diagnostics (views used, reprojection error, removed samples and why, clamps).
    info : dict
        Take-level facts: scale, alignment, timings, sources.
    """

    fps: float
    frames: np.ndarray
    channels: np.ndarray
    spline: object
    targets: np.ndarray
    effectors: np.ndarray
    body: Body
    diagnostics: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    @property
    def frame_start(self) -> int:
        return int(self.frames[0]) if len(self.frames) else 0

    def to_capture_world(self, points: np.ndarray) -> np.ndarray:
        """Points of this motion (model frame, character scale, shape (..., 3)) back in the calibration's world:
        undo the head-height scale and the world alignment (``info["scale"]``, ``info["alignment"]``)."""
        s = float(self.info["scale"]["factor"])
        m = np.asarray(self.info["alignment"]["world_from_capture"], dtype=np.float64)
        return (np.asarray(points, dtype=np.float64) * s - m[:3, 3]) @ m[:3, :3]

    @property
    def keyframes(self) -> np.ndarray:
        """Frame times of the keys (the spline's distinct knots), float."""
        return np.asarray(self.spline.keyframes, dtype=np.float64)

    def to_dict(self) -> dict:
        def arr(a):
            a = np.asarray(a, dtype=np.float64)
            return np.where(np.isfinite(a), np.round(a, 6), np.nan).tolist()

        def clean(v):
            if isinstance(v, np.ndarray):
                if v.dtype.kind in "fc":
                    return [None if not np.isfinite(x) else float(x) for x in v.ravel()] if v.ndim == 1 else \
                        [clean(r) for r in v]
                return v.tolist()
            if isinstance(v, dict):
                return {str(k): clean(x) for k, x in v.items()}
            if isinstance(v, (list, tuple)):
                return [clean(x) for x in v]
            if isinstance(v, (np.floating, float)):
                return None if not np.isfinite(v) else float(v)
            if isinstance(v, np.integer):
                return int(v)
            if isinstance(v, Camera):
                return {"name": v.name, "size": list(v.size), "K": v.K.tolist(), "dist": v.dist.tolist(),
                        "R": v.R.tolist(), "t": v.t.tolist()}
            return v

        return clean({
            "format": "effector_retarget.motion",
            "version": 1,
            "fps": float(self.fps),
            "frame_start": self.frame_start,
            "frame_count": int(len(self.frames)),
            "channels": {name: np.asarray(self.channels[:, i]) for i, name in enumerate(CHANNELS)},
            "units": {name: ("m" if i < 3 else "deg") for i, name in enumerate(CHANNELS)},
            "keyframes": self.keyframes,
            "spline": self.spline.to_dict(),
            "targets": {name: np.asarray(self.targets[:, j]) for j, name in enumerate(EFFECTORS)},
            "effectors": {name: np.asarray(self.effectors[:, j]) for j, name in enumerate(EFFECTORS)},
            "body": self.body.to_dict(),
            "diagnostics": self.diagnostics,
            "info": self.info,
        })

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), allow_nan=False, separators=(",", ":")) + "\n",
                              encoding="utf-8")


def load_motion(path: str | Path) -> Motion:
    """Read MOTION.json back (the Blender layer's import of a solved take).

    Raises
    ------
    FormatError
        Naming the file and the key: not JSON, not a MOTION.json, a missing key, a column whose length
        is not ``frame_count``, a channel or effector value that is not a finite number, a frame rate
        outside (0, 10000], a frame number beyond +-1e9.
    """
    from .fileio import MAX_FRAME, load_json
    from .curve import Spline

    p = Path(path)
    d = load_json(p)
    if not isinstance(d, dict) or d.get("format") != "effector_retarget.motion":
        raise FormatError("not an Effector Retarget MOTION.json (missing \"format\")", path=str(p))

    def bad(msg: str, where: str) -> FormatError:
        return FormatError(msg, path=str(p), where=where)

    def integer(key: str, lo: int, hi: int) -> int:
        v = d.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise bad(f"expected a whole number in [{lo}, {hi}], got {v!r}", key)
        return v

    n = integer("frame_count", 1, MAX_FRAME)
    start = integer("frame_start", -MAX_FRAME, MAX_FRAME)
    fps = d.get("fps")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (0 < fps <= 10000):
        raise bad(f"expected a frame rate in (0, 10000], got {fps!r}", "fps")

    def column(group: str, name: str, width: int) -> np.ndarray:
        table = d.get(group)
        if not isinstance(table, dict) or name not in table:
            raise bad(f"missing '{name}'", f"{group}")
        v = table[name]
        if not isinstance(v, list) or len(v) != n:
            raise bad(f"expected a list of frame_count = {n} values, got "
                      f"{len(v) if isinstance(v, list) else type(v).__name__}", f"{group}.{name}")
        rows = v if width == 1 else [r if isinstance(r, list) and len(r) == width else None for r in v]
        flat = rows if width == 1 else [x for r in rows for x in (r if r is not None else [None] * width)]
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in flat):
            i = next(i for i, x in enumerate(flat) if isinstance(x, bool) or not isinstance(x, (int, float)))
            raise bad(f"expected finite numbers{'' if width == 1 else f' ({width} per frame)'}, got "
                      f"{flat[i]!r}", f"{group}.{name}[{i // width}]")
        a = np.array(flat, dtype=np.float64)
        if not np.all(np.isfinite(a)):
            raise bad("holds a value out of range (not finite)", f"{group}.{name}[{int(np.argmax(~np.isfinite(a))) // width}]")
        return a.reshape(n, width) if width > 1 else a

    channels = np.stack([column("channels", c, 1) for c in CHANNELS], axis=1)
    targets = np.stack([column("targets", e, 3) for e in EFFECTORS], axis=1)
    effectors = np.stack([column("effectors", e, 3) for e in EFFECTORS], axis=1)
    diagnostics, info = d.get("diagnostics", {}), d.get("info", {})
    if not isinstance(diagnostics, dict) or not isinstance(info, dict):
        raise bad("'diagnostics' and 'info' must be JSON objects", "diagnostics")
    if "spline" not in d:
        raise bad("missing 'spline'", "spline")
    try:
        spline = Spline.from_dict(d["spline"], source=str(p))
    except InputError as e:
        raise FormatError(e.message, path=str(p), where="spline") from None
    except (TypeError, ValueError, OverflowError, IndexError) as e:
        raise bad(f"malformed spline: {type(e).__name__}: {e}", "spline") from None
    if spline.dim != len(CHANNELS):
        raise bad(f"the spline must have {len(CHANNELS)} dimensions (the channels), got {spline.dim}", "spline.c")
    if "body" not in d:
        raise bad("missing 'body'", "body")
    body = Body.from_dict(d["body"], path=str(p))
    return Motion(float(fps), np.arange(start, start + n), channels, spline, targets, effectors, body,
                  diagnostics, info)
