# SPDX-License-Identifier: GPL-3.0-or-later
"""Readers and writers of every capture file format (docs/formats.md); the registry (core.formats.registry)
picks the reader for a path, for every front end."""

from __future__ import annotations

from pathlib import Path

from ..errors import FormatError
from .calibration import (read_calibration_opencv, read_calibration_toml, write_calibration_opencv,
                          write_calibration_toml)
from .caliscope import read_calibration_caliscope
from .openpose import LAYOUTS, camera_folders, detect_layout, read_openpose
from .registry import (FORMATS, KINDS, Format, TakeFiles, discover_take, file_glob, formats, get_format, help_text,
                       load_capture, read_calibration, read_tracks2d, read_tracks3d, reader_for)
from .tracks2d import read_tracks2d_csv, write_tracks2d_csv
from .tracks3d import read_trc, read_tracks3d_csv, write_trc, write_tracks3d_csv

__all__ = [
    "FORMATS", "KINDS", "LAYOUTS", "Format", "TakeFiles", "camera_folders", "detect_layout", "discover_take",
    "file_glob", "formats", "get_format", "help_text", "load_capture", "read_calibration",
    "read_calibration_caliscope", "read_calibration_opencv", "read_calibration_toml", "read_openpose",
    "read_tracks2d", "read_tracks2d_csv", "read_tracks3d", "read_trc", "read_tracks3d_csv", "reader_for",
    "write_calibration_opencv", "write_calibration_toml", "write_tracks2d_csv", "write_trc", "write_tracks3d",
    "write_tracks3d_csv",
]


def write_tracks3d(tracks, path) -> None:
    """Write 3-D tracks by extension: ``.csv`` or ``.trc``."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".csv":
        return write_tracks3d_csv(tracks, p)
    if suffix == ".trc":
        return write_trc(tracks, p)
    raise FormatError(f"unknown 3-D tracks format {suffix or '(no extension)'!r}: expected .csv or .trc",
                      path=str(p))
