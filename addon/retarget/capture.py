# SPDX-License-Identifier: GPL-3.0-or-later
"""Which files make a take, and reading them: the add-on's door to the core's reader registry (bpy-free).

Every front end goes through here, and every format question goes on to core.formats.registry (the formats, their
file-browser filter, what a chosen file holds, take-folder discovery, reading): the Import Capture file browser
(capture_glob, files_from_choice), the sidebar's Retarget (read_capture) and the batch CLI (files_from_arguments,
discover_takes). A format added to the registry is offered by all three without a change here.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ...core.errors import InputError, option_ref
from ...core.formats import registry


@dataclass(frozen=True)
class CaptureFiles:
    """The files of one take: a calibration and 2-D tracks (a file, a folder, or a list of per-camera files), or
    3-D tracks; ``bodyparts``: DeepLabCut's effector -> body part mapping (core.formats.registry.load_capture),
    None = the common names. Absolute paths or None; read_capture checks them."""

    calibration: str | None = None
    tracks2d: str | tuple | None = None
    tracks3d: str | None = None
    bodyparts: str | None = None

    def sources(self) -> dict:
        """The paths that are set, ``{"calibration", "tracks2d", "tracks3d"}`` order (for reports)."""
        return {k: list(v) if isinstance(v, tuple) else v
                for k, v in (("calibration", self.calibration), ("tracks2d", self.tracks2d),
                             ("tracks3d", self.tracks3d)) if v}

    def stem(self) -> str:
        """A name for what the take creates: the tracks file's (or folder's) stem, the per-camera files' folder,
        else "Capture"."""
        src = self.tracks3d or self.tracks2d or "Capture"
        if isinstance(src, tuple):
            return Path(src[0]).parent.name or "Capture"
        return Path(str(src).rstrip("/\\")).stem or "Capture"


@dataclass(frozen=True)
class Take:
    """One take of a batch: its name and files, or the problem that keeps it from running."""

    name: str
    files: CaptureFiles | None
    problem: str | None = None


def capture_glob() -> str:
    """The Import Capture file browser's filter: every registered format's extensions (Blender's filter_glob)."""
    return registry.file_glob()


def source_items() -> tuple:
    """The Import Capture dialog's "what the chosen file is" choices: Auto, then one per kind of capture file, each
    described with the registry's formats of that kind."""
    auto = ("AUTO", "Auto", "Recognised from the file's content: a calibration pairs with the 2-D tracks below, 2-D "
                            "tracks with the calibration below, 3-D tracks stand alone")
    return (auto,) + tuple((k.upper(), registry.KIND_LABELS[k][:1].upper() + registry.KIND_LABELS[k][1:],
                            f"The chosen file(s): {registry.help_text(k)}") for k in registry.KINDS)


def _paths(paths) -> str | tuple:
    """One path as it is, several as a tuple (one per camera)."""
    paths = [str(p) for p in ([paths] if isinstance(paths, (str, Path)) else paths)]
    return paths[0] if len(paths) == 1 else tuple(paths)


def chosen_kind(chosen, source: str = "AUTO", calibration: str = "") -> str:
    """What the chosen file(s) hold: ``source`` when it names a kind ("CALIBRATION", "TRACKS2D", "TRACKS3D"), else
    what the registry's formats recognise; a file no format recognises goes by its extension (a CSV is 2-D tracks
    next to a calibration, 3-D tracks otherwise) so that its reader names what is wrong."""
    if source != "AUTO":
        return source.lower()
    kind = registry.kind_of(chosen)
    if kind is not None:
        return kind
    p = Path(chosen if isinstance(chosen, (str, Path)) else list(chosen)[0])
    kinds = {f.kind for f in registry.formats() if f.fallback and f.claims(p)}
    if len(kinds) == 1:
        return kinds.pop()
    if kinds:
        return "tracks2d" if calibration and "tracks2d" in kinds else "tracks3d"
    raise InputError(f"not a capture file ({p.name}): expected a calibration ({registry.help_text('calibration')}), "
                     f"2-D tracks ({registry.help_text('tracks2d')}) or 3-D tracks "
                     f"({registry.help_text('tracks3d')})", path=str(p))


def files_from_choice(chosen, source: str, calibration: str, tracks2d: str, bodyparts: str = "") -> CaptureFiles:
    """The capture of the Import Capture dialog: the file(s) chosen in the browser (one path, or one per camera)
    read as ``source`` ("AUTO" = recognised by the registry, or a kind in capitals) with the calibration, 2-D tracks
    and body-part mapping of the side panel (absolute paths or "")."""
    if not chosen:
        if calibration and tracks2d:
            return CaptureFiles(calibration=calibration, tracks2d=tracks2d, bodyparts=bodyparts or None)
        raise InputError("choose a capture file (a calibration, 2-D tracks or 3-D tracks)")
    kind = chosen_kind(chosen, source, calibration)
    chosen = _paths(chosen)
    if kind == "tracks3d":
        return CaptureFiles(tracks3d=chosen if isinstance(chosen, str) else chosen[0])
    if kind == "calibration":
        if not tracks2d:
            raise InputError(f"the chosen file is a calibration: set {option_ref('tracks2d')} in the side panel",
                             option="tracks2d")
        return CaptureFiles(calibration=chosen, tracks2d=tracks2d, bodyparts=bodyparts or None)
    if not calibration:
        fmt = registry.reader_for(chosen, "tracks2d").label if registry.kind_of(chosen) else "2-D tracks"
        raise InputError(f"the chosen file is 2-D tracks ({fmt}): they need a calibration, set "
                         f"{option_ref('calibration')} in the side panel", option="calibration")
    return CaptureFiles(calibration=calibration, tracks2d=chosen or tracks2d, bodyparts=bodyparts or None)


def files_from_arguments(files: list, where: str, bodyparts: str | None = None) -> CaptureFiles:
    """The capture of the batch's ``--take FILE...``: TRACKS3D, or CALIBRATION TRACKS2D [TRACKS2D ...] (one 2-D
    tracks file or folder, or one file per camera), made absolute."""
    paths = [str(Path(f).resolve()) for f in files]
    if len(paths) == 1:
        kind = registry.kind_of(paths[0])
        if kind in ("calibration", "tracks2d"):
            what = "a calibration: give its 2-D tracks after it" if kind == "calibration" else \
                "2-D tracks: give the calibration before them"
            raise InputError(f"{where}: {paths[0]} is {what} (--take CALIBRATION TRACKS2D)")
        return CaptureFiles(tracks3d=paths[0])
    if not paths:
        raise InputError(f"{where}: give CALIBRATION TRACKS2D or TRACKS3D")
    return CaptureFiles(calibration=paths[0], tracks2d=_paths(paths[1:]), bodyparts=bodyparts)


def take_from_folder(folder, bodyparts: str | None = None) -> tuple[CaptureFiles | None, str | None]:
    """``(files, None)`` of one take folder (core.formats.registry.discover_take), or ``(None, problem)``."""
    t = registry.discover_take(folder)
    if t.problem:
        return None, t.problem
    t2 = t.tracks2d if t.tracks2d is None or isinstance(t.tracks2d, str) else tuple(t.tracks2d)
    return CaptureFiles(calibration=t.calibration, tracks2d=t2, tracks3d=t.tracks3d,
                        bodyparts=bodyparts if t.tracks2d else None), None


def discover_takes(folder, bodyparts: str | None = None) -> list[Take]:
    """The take folders directly inside ``folder``, sorted by name (what a take folder holds:
    core.formats.registry.discover_take). A sub-folder that is not a take is listed with its problem (the batch
    reports it as a failed take and goes on)."""
    root = Path(folder)
    if not root.is_dir():
        raise InputError("the takes folder does not exist", path=str(root))
    return [Take(d.name, *take_from_folder(d, bodyparts))
            for d in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))]


def read_capture(files: CaptureFiles):
    """core.formats.registry.load_capture on a take's files (3-D tracks win when set; the frame rate, when the files
    carry none, is SolveOptions.fps). The registry's errors name what to choose ({opt:calibration}, ...)."""
    if files.tracks3d:
        return registry.load_capture(tracks3d=files.tracks3d)
    t2 = list(files.tracks2d) if isinstance(files.tracks2d, tuple) else files.tracks2d or None
    return registry.load_capture(files.calibration or None, t2, bodyparts=files.bodyparts or None)
