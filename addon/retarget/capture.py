# SPDX-License-Identifier: GPL-3.0-or-later
"""Which files make a take, and reading them: the add-on's one door to the core's capture readers (bpy-free).

Every front end goes through here: the Import Capture file browser (CAPTURE_GLOB, files_from_choice), the
sidebar's Retarget (read_capture), and the batch CLI (files_from_arguments, discover_takes).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ...core.errors import InputError

CAPTURE_GLOB = "*.toml;*.yaml;*.yml;*.xml;*.csv;*.trc;*.json"
"""The Import Capture file browser's filter: calibrations, 2-D/3-D track files, OpenPose JSON."""
CALIBRATION_EXT = (".toml", ".yaml", ".yml", ".xml")

CALIBRATION_NAMES = ("calibration.toml", "calibration.yaml", "calibration.yml", "calibration.xml")
TRACKS2D_NAMES = ("tracks2d.csv", "tracks2d")
TRACKS3D_NAMES = ("tracks3d.csv", "tracks3d.trc")
"""File names a take folder of the batch holds (discover_takes)."""


@dataclass(frozen=True)
class CaptureFiles:
    """The files of one take: a calibration and 2-D tracks (a CSV file or a folder of OpenPose folders), or
    3-D tracks (CSV or TRC). Absolute paths or None; read_capture checks them."""

    calibration: str | None = None
    tracks2d: str | None = None
    tracks3d: str | None = None

    def sources(self) -> dict:
        """The paths that are set, ``{"calibration", "tracks2d", "tracks3d"}`` order (for reports)."""
        return {k: v for k, v in (("calibration", self.calibration), ("tracks2d", self.tracks2d),
                                  ("tracks3d", self.tracks3d)) if v}

    def stem(self) -> str:
        """A name for what the take creates: the tracks file's (or folder's) stem, else "Capture"."""
        src = self.tracks3d or self.tracks2d or "Capture"
        return Path(str(src).rstrip("/\\")).stem or "Capture"


@dataclass(frozen=True)
class Take:
    """One take of a batch: its name and files, or the problem that keeps it from running."""

    name: str
    files: CaptureFiles | None
    problem: str | None = None


def files_from_choice(chosen: str, source: str, calibration: str, tracks2d: str) -> CaptureFiles:
    """The capture of the Import Capture dialog: the file chosen in the browser read as ``source`` ("AUTO",
    "TRACKS2D", "TRACKS3D") with the calibration and 2-D tracks of the side panel (absolute paths or "")."""
    ext = Path(chosen).suffix.lower()
    if source == "TRACKS3D" or (source == "AUTO" and (ext == ".trc" or (ext == ".csv" and not calibration))):
        return CaptureFiles(tracks3d=chosen)
    if source == "AUTO" and ext in CALIBRATION_EXT:
        if not tracks2d:
            raise InputError("the chosen file is a calibration: set 2-D Tracks in the side panel")
        return CaptureFiles(calibration=chosen, tracks2d=tracks2d)
    if not calibration:
        raise InputError("2-D tracks need a calibration: set Calibration in the side panel")
    return CaptureFiles(calibration=calibration, tracks2d=chosen or tracks2d)


def files_from_arguments(files: list, where: str) -> CaptureFiles:
    """The capture of the batch's ``--take FILE...``: CALIBRATION TRACKS2D or TRACKS3D (made absolute)."""
    if len(files) == 1:
        return CaptureFiles(tracks3d=str(Path(files[0]).resolve()))
    if len(files) == 2:
        return CaptureFiles(calibration=str(Path(files[0]).resolve()), tracks2d=str(Path(files[1]).resolve()))
    raise InputError(f"{where}: give CALIBRATION TRACKS2D or TRACKS3D, got {len(files)} files")


def take_from_folder(folder) -> tuple[CaptureFiles | None, str | None]:
    """``(files, None)`` of one take folder (see discover_takes), or ``(None, problem)``."""
    d = Path(folder)
    if not d.is_dir():
        return None, f"{d}: the take folder does not exist"
    cal = next((d / n for n in CALIBRATION_NAMES if (d / n).is_file()), None)
    t2 = next((d / n for n in TRACKS2D_NAMES if (d / n).exists()), None)
    t3 = next((d / n for n in TRACKS3D_NAMES if (d / n).is_file()), None)
    trcs = sorted(d.glob("*.trc"))
    if t3 is None and len(trcs) == 1:
        t3 = trcs[0]
    if cal is not None and t2 is not None:
        return CaptureFiles(calibration=str(cal.resolve()), tracks2d=str(t2.resolve())), None
    if t3 is not None:
        return CaptureFiles(tracks3d=str(t3.resolve())), None
    return None, f"{d}: no calibration.toml + tracks2d.csv and no tracks3d.csv/.trc in it"


def discover_takes(folder) -> list[Take]:
    """The take folders directly inside ``folder``, sorted by name.

    A take folder holds a calibration (``calibration.toml|yaml|yml|xml``) and 2-D tracks (``tracks2d.csv`` or a
    ``tracks2d`` folder), or 3-D tracks (``tracks3d.csv``, ``tracks3d.trc`` or a single ``*.trc``). A sub-folder
    with none of these is listed with its problem (the batch reports it as a failed take and goes on).
    """
    root = Path(folder)
    if not root.is_dir():
        raise InputError("the takes folder does not exist", path=str(root))
    return [Take(d.name, *take_from_folder(d))
            for d in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))]


def tracks2d_argument(path: str):
    """A 2-D tracks path as load_capture takes it: a folder holding only per-camera OpenPose folders becomes
    the sorted list of those folders; anything else is passed on unchanged."""
    p = Path(path)
    if p.is_dir() and not any(p.glob("*.json")):
        subs = sorted(d for d in p.iterdir() if d.is_dir() and any(d.glob("*.json")))
        if subs:
            return [str(d) for d in subs]
    return str(p)


def read_capture(files: CaptureFiles):
    """core.formats.load_capture on a take's files (the frame rate, when the files carry none, is SolveOptions.fps).

    Raises InputError naming what to choose when the files are not a usable set or one does not exist.
    """
    from ...core.formats import load_capture

    t3, cal, t2 = files.tracks3d or None, files.calibration or None, files.tracks2d or None
    if t3 is None and (cal is None or t2 is None):
        raise InputError("choose a calibration and 2-D tracks, or a 3-D track file")
    for what, p in (("calibration", cal), ("2-D tracks", t2), ("3-D tracks", t3)):
        if p is not None and not Path(p).exists():
            raise InputError(f"the {what} file does not exist: {p}")
    if t3 is not None:
        return load_capture(tracks3d=t3)
    return load_capture(calibration=cal, tracks2d=tracks2d_argument(t2))
