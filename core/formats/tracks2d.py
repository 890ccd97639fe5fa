# SPDX-License-Identifier: GPL-3.0-or-later
"""The 2-D tracks CSV (``frame,camera,effector,x,y[,confidence]``, one row per seen point) <-> Tracks2D."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from ..data import Tracks2D
from ..errors import FormatError
from ..names import EFFECTORS
from ..fileio import MAX_FRAME, MAX_PIXELS, check_magnitude, fmt_float, parse_comment_settings, parse_fps, read_text

COLUMNS = ("frame", "camera", "effector", "x", "y", "confidence")
REQUIRED = COLUMNS[:5]


def _header(line: str, path: Path, lineno: int) -> dict:
    cols = [c.strip().lower() for c in line.split(",")]
    expected = "frame,camera,effector,x,y[,confidence]"
    unknown = [c for c in cols if c not in COLUMNS]
    missing = [c for c in REQUIRED if c not in cols]
    dup = sorted({c for c in cols if cols.count(c) > 1})
    if unknown or missing or dup:
        what = []
        if missing:
            what.append("missing " + ", ".join(missing))
        if unknown:
            what.append("unknown " + ", ".join(repr(c) for c in unknown))
        if dup:
            what.append("repeated " + ", ".join(dup))
        raise FormatError(f"bad header ({'; '.join(what)}): expected {expected}", path=str(path),
                          where=f"line {lineno}")
    return {c: i for i, c in enumerate(cols)}


def _floats(col: list, name: str, lines: np.ndarray, path: Path, default: float | None = None) -> np.ndarray:
    """Parse a column of text to float64, FormatError naming the first bad line (empty -> default if given)."""
    try:
        out = np.fromiter(map(float, col), dtype=np.float64, count=len(col))
    except ValueError:
        out = np.empty(len(col))
        for i, s in enumerate(col):
            try:
                out[i] = float(s)
            except ValueError:
                if default is not None and not s.strip():
                    out[i] = default
                    continue
                got = "an empty cell" if not s.strip() else repr(s.strip())
                raise FormatError(f"{name} is not a number: got {got}", path=str(path),
                                  where=f"line {lines[i]}") from None
    bad = ~np.isfinite(out)
    if bad.any():
        i = int(np.argmax(bad))
        raise FormatError(f"{name} must be finite, got {col[i].strip()}", path=str(path), where=f"line {lines[i]}")
    return out


def _names(col: list, what: str, allowed: tuple | None, lines: np.ndarray, path: Path,
           allowed_label: str) -> tuple[list, np.ndarray]:
    """Distinct names in first-appearance order and per-row codes; names outside ``allowed`` -> FormatError."""
    raw = list(dict.fromkeys(col))
    clean = {r: r.strip() for r in raw}
    if allowed is not None:
        for r in raw:
            if clean[r] not in allowed:
                i = col.index(r)
                raise FormatError(f"{what} {clean[r]!r} is not {allowed_label} ({what}s: {', '.join(allowed)})",
                                  path=str(path), where=f"line {lines[i]}")
        order = list(allowed)
    else:
        order = list(dict.fromkeys(clean[r] for r in raw))
        if "" in order:
            i = next(i for i, s in enumerate(col) if not s.strip())
            raise FormatError(f"empty {what} name", path=str(path), where=f"line {lines[i]}")
    index = {n: k for k, n in enumerate(order)}
    lut = {r: index[clean[r]] for r in raw}
    codes = np.fromiter(map(lut.__getitem__, col), dtype=np.int64, count=len(col))
    return order, codes


CHUNK_ROWS = 250_000
"""Rows parsed at a time by read_tracks2d_csv (bounds the reader's memory on long takes)."""


def _parse_chunk(col: dict, lines: np.ndarray, p: Path, cam_allowed, cams: list) -> tuple:
    """One chunk of rows -> (frames, x, y, confidence, camera codes, effector codes); ``cams`` (the camera order
    of the whole file) grows with cameras seen for the first time when the calibration does not fix it."""
    frames_f = _floats(col["frame"], "frame", lines, p)
    check_magnitude(frames_f, MAX_FRAME, "frame", p, lambda i: f"line {lines[i]}")
    frames_i = np.round(frames_f).astype(np.int64)
    nonint = np.flatnonzero(frames_i != frames_f)
    if nonint.size:
        i = int(nonint[0])
        raise FormatError(f"frame must be a whole number, got {col['frame'][i].strip()}", path=str(p),
                          where=f"line {lines[i]}")
    x = _floats(col["x"], "x", lines, p)
    y = _floats(col["y"], "y", lines, p)
    check_magnitude(x, MAX_PIXELS, "x (pixels)", p, lambda i: f"line {lines[i]}")
    check_magnitude(y, MAX_PIXELS, "y (pixels)", p, lambda i: f"line {lines[i]}")
    if "confidence" in col:
        conf = _floats(col["confidence"], "confidence", lines, p, default=1.0)
        out = np.flatnonzero((conf < 0) | (conf > 1))
        if out.size:
            i = int(out[0])
            sign = "negative " if conf[i] < 0 else ""
            raise FormatError(f"{sign}confidence {conf[i]:g}: must be in [0, 1]", path=str(p),
                              where=f"line {lines[i]}")
    else:
        conf = np.ones(frames_i.size)
    local, cam_code = _names(col["camera"], "camera", cam_allowed, lines, p, "in the calibration")
    if cam_allowed is None:
        for name in local:
            if name not in cams:
                cams.append(name)
        cam_code = np.array([cams.index(nm) for nm in local], dtype=np.int64)[cam_code]
    _, eff_code = _names(col["effector"], "effector", EFFECTORS, lines, p, "an effector")
    return frames_i, x, y, conf, cam_code, eff_code


def read_tracks2d_csv(path: str | Path, camera_names: "list[str] | tuple[str, ...] | None" = None) -> Tracks2D:
    """Read a 2-D tracks CSV.

    Header ``frame,camera,effector,x,y[,confidence]`` (any order, case-insensitive), one row per
    point seen; points without a row are not seen (NaN, confidence 0). Leading lines starting with
    ``#`` are comments; ``# fps=60`` gives the frame rate. Blank lines are skipped.

    Parameters
    ----------
    path : str or Path
    camera_names : sequence of str, optional
        The calibration's camera names. When given, every ``camera`` must be one of them and the
        result holds all of them, in this order; otherwise cameras come in order of first appearance.

    Returns
    -------
    Tracks2D
        ``frames`` = sorted union of the frame numbers in the file; points in pixels; confidence
        from the column (1 when the column or the cell is absent).

    Raises
    ------
    FormatError
        Naming the line: bad header, no data rows, non-numeric or NaN/inf values, non-integer frame,
        frame beyond +-1e9 or pixel beyond +-1e6 (common.MAX_FRAME, MAX_PIXELS), unknown effector or
        camera, duplicated (frame, camera, effector), confidence outside [0, 1].
    """
    p = Path(path)
    text = read_text(p)
    all_lines = text.splitlines()
    fps = None
    h = 0
    while h < len(all_lines) and (not all_lines[h].strip() or all_lines[h].lstrip().startswith("#")):
        settings = parse_comment_settings(all_lines[h]) if all_lines[h].lstrip().startswith("#") else {}
        if "fps" in settings:
            fps = parse_fps(settings["fps"], p, f"line {h + 1}")
        h += 1
    if h == len(all_lines):
        raise FormatError("empty file: expected the header frame,camera,effector,x,y[,confidence]", path=str(p))
    cols = _header(all_lines[h], p, h + 1)
    ncol = len(cols)
    data = all_lines[h + 1:]
    lines = np.arange(h + 2, h + 2 + len(data))
    skip = [i for i, s in enumerate(data) if not s or s[0] == "#" or not s.strip()]
    if skip:
        keep = np.ones(len(data), dtype=bool)
        keep[skip] = False
        data = [s for s, k in zip(data, keep) if k]
        lines = lines[keep]
    n = len(data)
    if n == 0:
        raise FormatError("no data rows after the header: the take is empty", path=str(p), where=f"line {h + 1}")
    if '"' in text:
        rows = list(csv.reader(io.StringIO("\n".join(data))))
        counts = np.array([len(r) for r in rows], dtype=np.int64)
    else:
        rows = None
        counts = np.fromiter((s.count(",") for s in data), dtype=np.int64, count=n) + 1
    del text, all_lines
    bad = np.flatnonzero(counts != ncol)
    if bad.size:
        i = int(bad[0])
        raise FormatError(f"expected {ncol} comma-separated fields as in the header, got {int(counts[i])}",
                          path=str(p), where=f"line {lines[i]}")
    cam_allowed = None if camera_names is None else tuple(str(c) for c in camera_names)
    cams: list = list(cam_allowed) if cam_allowed is not None else []
    parts = []
    # parse in chunks of rows: splitting a whole one-hour file (millions of rows) into Python strings at once
    # costs several times the file's size in memory
    for s0 in range(0, n, CHUNK_ROWS):
        d = data[s0:s0 + CHUNK_ROWS]
        ln = lines[s0:s0 + CHUNK_ROWS]
        flat = ",".join(d).split(",") if rows is None else [x for r in rows[s0:s0 + CHUNK_ROWS] for x in r]
        col = {name: flat[j::ncol] for name, j in cols.items()}
        del flat
        parts.append(_parse_chunk(col, ln, p, cam_allowed, cams))
    frames_i, x, y, conf, cam_code, eff_code = (np.concatenate([q[k] for q in parts]) for k in range(6))
    del parts

    frames, f_code = np.unique(frames_i, return_inverse=True)
    f_code = f_code.ravel()
    F, C, E = frames.size, len(cams), len(EFFECTORS)
    key = (cam_code * F + f_code) * E + eff_code
    order = np.argsort(key, kind="stable")
    same = np.flatnonzero(key[order][1:] == key[order][:-1])
    if same.size:
        first, second = order[same], order[same + 1]
        k = int(np.argmin(np.maximum(first, second)))
        a, b = sorted((int(first[k]), int(second[k])))
        raise FormatError(f"duplicate point: frame {frames_i[b]}, camera {cams[cam_code[b]]!r}, effector "
                          f"{EFFECTORS[eff_code[b]]!r} is already on line {lines[a]}", path=str(p),
                          where=f"line {lines[b]}")
    points = np.full((C, F, E, 2), np.nan)
    confidence = np.zeros((C, F, E))
    points[cam_code, f_code, eff_code, 0] = x
    points[cam_code, f_code, eff_code, 1] = y
    confidence[cam_code, f_code, eff_code] = conf
    return Tracks2D(cameras=tuple(cams), frames=frames, points=points, confidence=confidence, fps=fps,
                    source=str(p), meta={"format": "tracks2d_csv", "rows": n})


def write_tracks2d_csv(tracks: Tracks2D, path: str | Path) -> None:
    """Write Tracks2D as the 2-D tracks CSV: one row per seen point (finite x and y), with confidence.

    Rows are sorted by frame, then camera (in ``tracks.cameras`` order), then effector. Floats are
    written with the shortest text that reads back exactly. ``# fps=...`` is written first when
    ``tracks.fps`` is set.

    Parameters
    ----------
    tracks : Tracks2D
    path : str or Path
    """
    pts = np.asarray(tracks.points)
    conf = np.asarray(tracks.confidence)
    seen = np.all(np.isfinite(pts), axis=-1)  # (C, F, E)
    f_idx, c_idx, e_idx = np.nonzero(seen.transpose(1, 0, 2))  # frame-major, then camera, then effector
    frames = np.asarray(tracks.frames)[f_idx].tolist()
    cams = [str(tracks.cameras[i]) for i in c_idx.tolist()]
    effs = [EFFECTORS[i] for i in e_idx.tolist()]
    xs = pts[c_idx, f_idx, e_idx, 0].tolist()
    ys = pts[c_idx, f_idx, e_idx, 1].tolist()
    cs = np.clip(conf[c_idx, f_idx, e_idx], 0.0, 1.0).tolist()
    for name in tracks.cameras:
        if "," in str(name) or '"' in str(name) or "\n" in str(name):
            raise FormatError(f"camera name {name!r} cannot hold commas, quotes or line breaks in this CSV",
                              path=str(path))
    out = []
    if tracks.fps:
        out.append(f"# fps={fmt_float(tracks.fps)}")
    out.append(",".join(COLUMNS))
    out.extend(f"{f},{c},{e},{x!r},{y!r},{k!r}" for f, c, e, x, y, k in zip(frames, cams, effs, xs, ys, cs))
    Path(path).write_text("\n".join(out) + "\n", encoding="utf-8")
