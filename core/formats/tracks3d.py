# SPDX-License-Identifier: GPL-3.0-or-later
"""3-D tracks: the paper's CSV layout (frame, HeadX ... RightFootZ) and OpenSim TRC <-> Tracks3D."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from ..data import Tracks3D
from ..errors import FormatError
from ..names import EFFECTORS, TRACK3D_COLUMNS
from ..fileio import (MAX_FRAME, MAX_METRES, canonical, check_magnitude, fmt_float, fps_from_times,
                     parse_comment_settings, parse_fps, read_text, unit_scale)

UP_AXES = ("X", "Y", "Z", "-X", "-Y", "-Z", "+X", "+Y", "+Z")

TRC_ALIASES = {
    "Head": ("head", "headcenter", "headcentre"),
    "LeftHand": ("lefthand", "leftwrist", "lwrist", "lhand", "wristl", "handl", "lwri"),
    "RightHand": ("righthand", "rightwrist", "rwrist", "rhand", "wristr", "handr", "rwri"),
    "LeftFoot": ("leftfoot", "leftankle", "lankle", "lfoot", "anklel", "footl", "lank"),
    "RightFoot": ("rightfoot", "rightankle", "rankle", "rfoot", "ankler", "footr", "rank"),
}
"""Marker names (canonical: lower case, no separators) that a TRC reader takes for each effector, in
order of preference."""


def _cell_floats(col: list, name: str, lines: np.ndarray, path: Path) -> np.ndarray:
    """Text cells -> float64; empty or 'nan' -> NaN (missing); inf or text -> FormatError naming the line."""
    out = np.empty(len(col))
    for i, s in enumerate(col):
        s = s.strip()
        if not s:
            out[i] = np.nan
            continue
        try:
            v = float(s)
        except ValueError:
            raise FormatError(f"{name} is not a number: got {s!r}", path=str(path), where=f"line {lines[i]}") from None
        if np.isinf(v):
            raise FormatError(f"{name} must be finite, got {s}", path=str(path), where=f"line {lines[i]}")
        out[i] = v
    return out


def _frames(col: list, lines: np.ndarray, path: Path, name: str = "frame") -> np.ndarray:
    if not col:
        raise FormatError("no data rows after the header: the take is empty", path=str(path))
    f = _cell_floats(col, name, lines, path)
    check_magnitude(f, MAX_FRAME, name, path, lambda i: f"line {lines[i]}")
    bad = np.flatnonzero(~np.isfinite(f) | (f != np.round(f)))
    if bad.size:
        i = int(bad[0])
        raise FormatError(f"{name} must be a whole number, got {col[i].strip() or 'an empty cell'}", path=str(path),
                          where=f"line {lines[i]}")
    frames = f.astype(np.int64)
    back = np.flatnonzero(np.diff(frames) <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise FormatError(f"frame numbers must increase, got {frames[i]} after {frames[i - 1]}", path=str(path),
                          where=f"line {lines[i]}")
    return frames


def _check_positions(pts: np.ndarray, lines: np.ndarray, path: Path) -> None:
    """Positions (F, 5, 3), metres, within +-MAX_METRES (a 1e300 position is a corrupt file, not a capture)."""
    check_magnitude(pts, MAX_METRES, "position (metres)", path, lambda i: f"line {lines[i // 15]}")


def _complete_points(pts: np.ndarray, lines: np.ndarray, path: Path) -> None:
    """A point is all three coordinates or none (pts (F, 5, 3))."""
    n = np.isnan(pts).sum(-1)
    bad = np.argwhere((n > 0) & (n < 3))
    if bad.size:
        f, e = bad[0]
        have = [a for a, v in zip("XYZ", pts[f, e]) if np.isfinite(v)]
        miss = [a for a, v in zip("XYZ", pts[f, e]) if not np.isfinite(v)]
        raise FormatError(f"{EFFECTORS[e]} has {', '.join(EFFECTORS[e] + a for a in have)} but not "
                          f"{', '.join(EFFECTORS[e] + a for a in miss)}: give all three or leave all empty",
                          path=str(path), where=f"line {lines[f]}")


# --------------------------------------------------------------------------------------------- CSV
def read_tracks3d_csv(path: str | Path) -> Tracks3D:
    """Read the paper's 3-D tracks CSV.

    Header: ``frame``, the 15 columns of core.names.TRACK3D_COLUMNS (HeadX, HeadY, HeadZ, LeftHandX,
    ..., RightFootZ; any order, case-sensitive) and optionally ``time`` (seconds). Metres. An empty
    cell (or ``nan``) is missing; a point is all three coordinates or none. Leading ``#`` lines may
    hold ``key=value`` settings: ``fps=60`` (frame rate), ``up=Z`` (stored in ``meta["up"]``),
    ``units=mm`` (m, cm or mm; default m). Without ``fps``, a ``time`` column gives the frame rate.

    Returns
    -------
    Tracks3D
        ``points`` (F, 5, 3) metres, NaN = missing.

    Raises
    ------
    FormatError
        Naming the line: bad header, no data rows, text or inf in a cell, partial point, position
        beyond +-1e5 m (common.MAX_METRES), non-integer, non-increasing or out-of-range frame numbers.
    """
    p = Path(path)
    lines_all = read_text(p).splitlines()
    settings: dict = {}
    h = 0
    while h < len(lines_all) and (not lines_all[h].strip() or lines_all[h].lstrip().startswith("#")):
        if lines_all[h].lstrip().startswith("#"):
            for k, v in parse_comment_settings(lines_all[h]).items():
                settings[k] = (v, h + 1)
        h += 1
    if h == len(lines_all):
        raise FormatError("empty file: expected the header frame," + ",".join(TRACK3D_COLUMNS), path=str(p))
    header = [c.strip() for c in next(csv.reader([lines_all[h]]))]
    allowed = ("frame", "time") + TRACK3D_COLUMNS
    missing = [c for c in ("frame",) + TRACK3D_COLUMNS if c not in header]
    unknown = [c for c in header if c not in allowed]
    dup = sorted({c for c in header if header.count(c) > 1})
    if missing or unknown or dup:
        what = ([f"missing {', '.join(missing)}"] if missing else []) + (
            [f"unknown {', '.join(repr(c) for c in unknown)}"] if unknown else []) + (
            [f"repeated {', '.join(dup)}"] if dup else [])
        raise FormatError(f"bad header ({'; '.join(what)}): expected frame[,time],HeadX,HeadY,HeadZ,...,RightFootZ",
                          path=str(p), where=f"line {h + 1}")
    body = [(i + h + 2, s) for i, s in enumerate(lines_all[h + 1:]) if s.strip() and not s.lstrip().startswith("#")]
    lines = np.array([i for i, _ in body], dtype=np.int64)
    rows = list(csv.reader(io.StringIO("\n".join(s for _, s in body))))
    for i, r in enumerate(rows):
        if len(r) != len(header):
            raise FormatError(f"expected {len(header)} fields as in the header, got {len(r)}", path=str(p),
                              where=f"line {lines[i]}")
    cols = {name: [r[j] for r in rows] for j, name in enumerate(header)}
    frames = _frames(cols["frame"], lines, p)
    pts = np.stack([_cell_floats(cols[c], c, lines, p) for c in TRACK3D_COLUMNS], axis=-1).reshape(-1, 5, 3)
    _complete_points(pts, lines, p)
    meta: dict = {"format": "tracks3d_csv"}
    if "units" in settings:
        v, ln = settings["units"]
        pts = pts * unit_scale(v, p, f"line {ln}")
        meta["units"] = v
    _check_positions(pts, lines, p)
    if "up" in settings:
        v, ln = settings["up"]
        if v.upper() not in UP_AXES:
            raise FormatError(f"up must be one of X, Y, Z (optionally signed), got {v!r}", path=str(p),
                              where=f"line {ln}")
        meta["up"] = v.upper().lstrip("+")
    fps = None
    if "fps" in settings:
        v, ln = settings["fps"]
        fps = parse_fps(v, p, f"line {ln}")
    if "time" in cols:
        t = _cell_floats(cols["time"], "time", lines, p)
        from_time = fps_from_times(frames, t, p, "column time")
        if fps is None:
            fps = from_time
        elif from_time is not None and abs(from_time - fps) > 0.01 * fps:
            raise FormatError(f"the time column gives {from_time:.6g} frames per second but the header says "
                              f"fps={fps:g}", path=str(p))
    return Tracks3D(frames=frames, points=pts, fps=fps, source=str(p), meta=meta)


def write_tracks3d_csv(tracks: Tracks3D, path: str | Path) -> None:
    """Write Tracks3D as the 3-D tracks CSV (metres, empty cell = missing).

    ``# fps=...`` and ``# up=...`` comment lines come first when ``tracks.fps`` / ``tracks.meta["up"]``
    are set. Floats are written with the shortest text that reads back exactly.
    """
    lines = []
    if tracks.fps:
        lines.append(f"# fps={fmt_float(tracks.fps)}")
    if tracks.meta.get("up"):
        lines.append(f"# up={tracks.meta['up']}")
    lines.append(",".join(("frame",) + TRACK3D_COLUMNS))
    flat = np.asarray(tracks.points, dtype=np.float64).reshape(-1, 15)
    for f, row in zip(np.asarray(tracks.frames).tolist(), flat.tolist()):
        lines.append(f"{f}," + ",".join("" if v != v else repr(v) for v in row))
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


# --------------------------------------------------------------------------------------------- TRC
def _trc_markers(names: list[str], markers: dict | None, path: Path) -> list[int]:
    """Column index (marker number) of each effector."""
    out = []
    canon = [canonical(n) for n in names]
    for eff in EFFECTORS:
        if markers and eff in markers:
            if markers[eff] not in names:
                raise FormatError(f"marker {markers[eff]!r} (given for {eff}) is not in the file (markers: "
                                  f"{', '.join(names)})", path=str(path))
            out.append(names.index(markers[eff]))
            continue
        found = None
        for alias in TRC_ALIASES[eff]:
            hits = [i for i, c in enumerate(canon) if c == alias]
            if len(hits) > 1:
                raise FormatError(f"markers {', '.join(repr(names[i]) for i in hits)} could all be {eff}: pass "
                                  f"markers={{'{eff}': name}}", path=str(path))
            if hits:
                found = hits[0]
                break
        if found is None:
            raise FormatError(f"no marker for {eff} (looked for {', '.join(TRC_ALIASES[eff])}, any case and "
                              f"separators; markers in the file: {', '.join(names)}); pass markers={{'{eff}': name}}",
                              path=str(path))
        out.append(found)
    return out


def read_trc(path: str | Path, markers: dict | None = None) -> Tracks3D:
    """Read an OpenSim TRC marker file, keeping the five effector markers.

    Header: ``PathFileType 4 (X/Y/Z) <file>``, then the keys line ``DataRate CameraRate NumFrames
    NumMarkers Units ...`` and its values line, then ``Frame# Time <marker> ...`` and ``X1 Y1 Z1 ...``;
    tab-separated data rows follow. The effectors are the markers named as in ``TRC_ALIASES``
    (case and separators ignored: Head; LWrist/LeftWrist/LeftHand; LAnkle/LeftAnkle/LeftFoot; ...)
    unless ``markers`` maps an effector to a marker name. Units mm, cm or m become metres; DataRate
    (else CameraRate) is the frame rate. An empty or ``nan`` coordinate makes that point missing.

    The axes are not rotated. TRC files do not state their axes; OpenSim's convention (and
    Pose2Sim's output) is Y up, recorded as ``meta["up"] = "Y"``.

    Parameters
    ----------
    path : str or Path
    markers : dict of effector name -> marker name, optional

    Returns
    -------
    Tracks3D

    Raises
    ------
    FormatError
    """
    p = Path(path)
    text = read_text(p)
    lines = text.splitlines()
    if not lines or not lines[0].startswith("PathFileType"):
        raise FormatError("not a TRC file: the first line must start with PathFileType", path=str(p), where="line 1")
    if len(lines) < 5:
        raise FormatError("a TRC file needs 5 header lines (PathFileType, keys, values, Frame# Time markers, "
                          "X1 Y1 Z1 ...)", path=str(p))
    keys = lines[1].split("\t") if "\t" in lines[1] else lines[1].split()
    vals = lines[2].split("\t") if "\t" in lines[2] else lines[2].split()
    keys = [k.strip() for k in keys]
    vals = [v.strip() for v in vals]
    vals += [""] * max(0, len(keys) - len(vals))
    info = dict(zip(keys, vals))
    for k in ("NumMarkers", "Units"):
        if k not in info or not info[k]:
            raise FormatError(f"missing {k} in the header", path=str(p), where="lines 2-3")
    try:
        n_markers = int(float(info["NumMarkers"]))
    except (ValueError, OverflowError):
        raise FormatError(f"NumMarkers is not a number: {info['NumMarkers']!r}", path=str(p), where="line 3") from None
    scale = unit_scale(info["Units"], p, "line 3 (Units)")
    rate = info.get("DataRate") or info.get("CameraRate")
    fps = parse_fps(rate, p, "line 3 (DataRate)") if rate else None
    names_line = lines[3].split("\t")
    if len(names_line) < 2 or names_line[0].strip() != "Frame#":
        raise FormatError("expected 'Frame#<tab>Time<tab>marker names...'", path=str(p), where="line 4")
    names = [n.strip() for n in names_line[2:] if n.strip()]
    if len(names) != n_markers:
        raise FormatError(f"NumMarkers says {n_markers} but line 4 names {len(names)} markers", path=str(p),
                          where="line 4")
    idx = _trc_markers(names, markers, p)
    width = 2 + 3 * n_markers
    body = [(i + 6, s) for i, s in enumerate(lines[5:]) if s.strip()]
    line_no = np.array([i for i, _ in body], dtype=np.int64)
    rows = []
    for ln, s in body:
        r = s.split("\t")
        if len(r) > width and any(x.strip() for x in r[width:]):
            raise FormatError(f"expected at most {width} fields (Frame#, Time, 3 x {n_markers}), got {len(r)}",
                              path=str(p), where=f"line {ln}")
        rows.append(r[:width] + [""] * (width - len(r)))
    frames = _frames([r[0] for r in rows], line_no, p, "Frame#")
    pts = np.full((len(rows), 5, 3), np.nan)
    for e, m in enumerate(idx):
        for a, axis in enumerate("XYZ"):
            pts[:, e, a] = _cell_floats([r[2 + 3 * m + a] for r in rows], f"{names[m]} {axis}", line_no, p)
    pts[np.isnan(pts).any(-1)] = np.nan
    _check_positions(pts * scale, line_no, p)
    meta = {"format": "trc", "up": "Y", "up_source": "TRC convention (OpenSim, Pose2Sim: Y up); not in the file",
            "units": info["Units"], "markers": {eff: names[m] for eff, m in zip(EFFECTORS, idx)}}
    return Tracks3D(frames=frames, points=pts * scale, fps=fps, source=str(p), meta=meta)


def write_trc(tracks: Tracks3D, path: str | Path, fps: float | None = None) -> None:
    """Write Tracks3D as an OpenSim TRC file: markers named as the effectors, metres, tab-separated.

    Parameters
    ----------
    tracks : Tracks3D
    path : str or Path
    fps : float, optional
        Frame rate (DataRate); default ``tracks.fps``. A TRC file needs one.

    Notes
    -----
    Axes are written as they are (no rotation). Time = (frame - first frame) / fps. Missing points
    are empty cells.
    """
    rate = fps if fps is not None else tracks.fps
    if not rate or not np.isfinite(rate) or rate <= 0:
        raise FormatError("a TRC file needs a frame rate: pass fps= or set tracks.fps", path=str(path))
    frames = np.asarray(tracks.frames)
    F = frames.size
    start = int(frames[0]) if F else 1
    r = fmt_float(rate)
    lines = [f"PathFileType\t4\t(X/Y/Z)\t{Path(path).name}",
             "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
             f"{r}\t{r}\t{F}\t{len(EFFECTORS)}\tm\t{r}\t{start}\t{F}",
             "Frame#\tTime\t" + "\t\t\t".join(EFFECTORS) + "\t\t",
             "\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(len(EFFECTORS))),
             ""]
    flat = np.asarray(tracks.points, dtype=np.float64).reshape(-1, 15)
    for f, row in zip(frames.tolist(), flat.tolist()):
        t = (f - start) / rate
        lines.append(f"{f}\t{t!r}\t" + "\t".join("" if v != v else repr(v) for v in row))
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
