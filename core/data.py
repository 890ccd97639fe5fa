# SPDX-License-Identifier: GPL-3.0-or-later
"""Plain containers that cross the seams between readers, pipeline stages and the Blender layer."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import CaptureError
from .names import EFFECTORS


@dataclass
class Tracks2D:
    """2-D observations of the five effectors in every camera.

    Attributes
    ----------
    cameras : tuple of str
        Camera names, the first axis of ``points``; each must match a calibration camera.
    frames : array of int, shape (F,)
        Frame numbers, strictly increasing (gaps allowed: a frame no camera saw may be absent).
    points : array, shape (C, F, 5, 2), pixels (distorted image coordinates); NaN = not seen
    confidence : array, shape (C, F, 5), in [0, 1]; 0 where not seen
    fps : float or None
        Frame rate when the format carries one.
    source : str
        Where the tracks came from (a path), for messages.
    """

    cameras: tuple
    frames: np.ndarray
    points: np.ndarray
    confidence: np.ndarray
    fps: float | None = None
    source: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.frames = np.asarray(self.frames, dtype=np.int64)
        self.points = np.asarray(self.points, dtype=np.float64)
        self.confidence = np.asarray(self.confidence, dtype=np.float64)
        C, F = len(self.cameras), self.frames.size
        if self.points.shape != (C, F, len(EFFECTORS), 2):
            raise CaptureError(f"points must have shape {(C, F, 5, 2)}, got {self.points.shape}", path=self.source)
        if self.confidence.shape != (C, F, len(EFFECTORS)):
            raise CaptureError(f"confidence must have shape {(C, F, 5)}, got {self.confidence.shape}",
                               path=self.source)
        if F and np.any(np.diff(self.frames) <= 0):
            raise CaptureError("frame numbers must increase strictly", path=self.source)


@dataclass
class Tracks3D:
    """3-D positions of the five effectors.

    Attributes
    ----------
    frames : array of int, shape (F,)
    points : array, shape (F, 5, 3), metres; NaN = missing
    fps : float or None
    source : str
    """

    frames: np.ndarray
    points: np.ndarray
    fps: float | None = None
    source: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.frames = np.asarray(self.frames, dtype=np.int64)
        self.points = np.asarray(self.points, dtype=np.float64)
        if self.points.shape != (self.frames.size, len(EFFECTORS), 3):
            raise CaptureError(f"points must have shape {(self.frames.size, 5, 3)}, got {self.points.shape}",
                               path=self.source)
        if self.frames.size and np.any(np.diff(self.frames) <= 0):
            raise CaptureError("frame numbers must increase strictly", path=self.source)


@dataclass
class Capture:
    """What the solve starts from: cameras + 2-D tracks, or 3-D tracks (core.formats.load_capture reads one).

    Attributes
    ----------
    cameras : list of core.cameras.Camera or None
        The calibration (with ``tracks2d``).
    tracks2d : Tracks2D or None
    tracks3d : Tracks3D or None
    fps : float or None
        The input's own frame rate (None when its files carry none: SolveOptions.fps is then used).
    sources : dict
        ``{"calibration" | "tracks2d" | "tracks3d": path}``, for messages and reports.
    """

    cameras: list | None = None
    tracks2d: Tracks2D | None = None
    tracks3d: Tracks3D | None = None
    fps: float | None = None
    sources: dict = field(default_factory=dict)
