# SPDX-License-Identifier: GPL-3.0-or-later
"""DeepLabCut CSV (header rows scorer / [individuals] / bodyparts / coords x, y, likelihood) -> Tracks2D."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from ..errors import FormatError, InputError, option_ref
from ..names import EFFECTORS
from ..fileio import MAX_FRAME, MAX_PIXELS, canonical, check_magnitude, read_text
from .mediapipe import _merge

DEFAULT_BODYPARTS = {
    "Head": ("head", "head_top", "headtop", "nose", "snout", "crown"),
    "LeftHand": ("left_wrist", "wrist_left", "l_wrist", "lwrist", "left_hand", "hand_left", "l_hand", "lhand"),
    "RightHand": ("right_wrist", "wrist_right", "r_wrist", "rwrist", "right_hand", "hand_right", "r_hand", "rhand"),
    "LeftFoot": ("left_ankle", "ankle_left", "l_ankle", "lankle", "left_foot", "foot_left", "l_foot", "lfoot"),
    "RightFoot": ("right_ankle", "ankle_right", "r_ankle", "rankle", "right_foot", "foot_right", "r_foot", "rfoot"),
}
"""Body-part names tried for each effector, in order (compared without case and separators: ``LeftWrist`` =
``left_wrist``); the first present is used. Override with ``mapping``."""


def _parse_mapping(mapping) -> dict:
    """({effector: candidate groups of names (a group is averaged: 'a+b')}, effectors the user named)."""
    out = {e: tuple((c,) for c in DEFAULT_BODYPARTS[e]) for e in EFFECTORS}
    if not mapping:
        return out, set()
    if isinstance(mapping, str):
        items = {}
        for part in mapping.split(","):
            if not part.strip():
                continue
            if "=" not in part:
                raise InputError(f"DLC mapping entries are Effector=bodypart[+bodypart...], got {part.strip()!r}")
            k, v = (s.strip() for s in part.split("=", 1))
            items[k] = v
        mapping = items
    lower = {e.lower(): e for e in EFFECTORS}
    for k, v in mapping.items():
        if str(k).lower() not in lower:
            raise InputError(f"unknown effector {k!r} in the DLC mapping (effectors: {', '.join(EFFECTORS)})")
        names = tuple(v) if isinstance(v, (list, tuple)) else tuple(s.strip() for s in str(v).split("+"))
        out[lower[str(k).lower()]] = (names,)
    return out, {lower[str(k).lower()] for k in mapping}


def read_dlc_csv(path, mapping=None, individual: str | None = None, min_likelihood: float = 0.0):
    """One DeepLabCut CSV -> frames (F,), points (F, 5, 2) pixels, confidence (F, 5).

    Layout (DeepLabCut's ``*.csv`` next to the ``.h5``): header rows ``scorer,<net>,...``, optionally
    ``individuals,<id>,...`` (multi-animal), ``bodyparts,<part>,<part>,<part>,...``, ``coords,x,y,likelihood,
    ...``; then one row per frame, the first cell the frame index (or an image path: then the row number).
    Empty or NaN cells are not seen.

    Parameters
    ----------
    path : str or Path
    mapping : dict effector -> body part (or list of parts, averaged), or ``"Head=nose,LeftHand=l_wrist"``
        (``a+b`` averages), optional; defaults :data:`DEFAULT_BODYPARTS`.
    individual : str, optional; multi-animal files: which individual (default the first).
    min_likelihood : float, points below it are not seen.
    """
    p = Path(path)
    rows = list(csv.reader(io.StringIO(read_text(p))))
    rows = [r for r in rows if r and any(s.strip() for s in r)]
    head = {}
    n = 0
    while n < len(rows) and rows[n] and rows[n][0].strip().lower() in ("scorer", "individuals", "bodyparts", "coords"):
        head[rows[n][0].strip().lower()] = [s.strip() for s in rows[n][1:]]
        n += 1
    if "bodyparts" not in head or "coords" not in head:
        raise FormatError("not a DeepLabCut CSV: expected header rows 'scorer', 'bodyparts', 'coords' "
                          "(x, y, likelihood per body part)", path=str(p), where="line 1")
    parts, coords = head["bodyparts"], head["coords"]
    inds = head.get("individuals", [""] * len(parts))
    if len(coords) != len(parts) or len(inds) != len(parts):
        raise FormatError("the header rows have different lengths", path=str(p), where=f"line {n}")
    if individual is None:
        individual = next((i for i in inds if i != "single"), inds[0] if inds else "")
    elif individual not in inds:
        raise InputError(f"individual {individual!r} is not in the file (individuals: "
                         f"{', '.join(dict.fromkeys(inds))})", path=str(p))
    cols = {}
    for j, (ind, bp, co) in enumerate(zip(inds, parts, coords)):
        if ind == individual or (ind == "single" and individual != "single"):
            cols.setdefault(canonical(bp), {})[co.lower()] = j + 1
    for bp, d in cols.items():
        if "x" not in d or "y" not in d:
            raise FormatError(f"body part {bp!r} lacks an x or y column", path=str(p), where=f"line {n}")
    chosen = {}
    options_of, explicit = _parse_mapping(mapping)
    for e, options in options_of.items():
        for group in options:
            keys = [canonical(g) for g in group]
            if all(k in cols for k in keys):
                chosen[e] = keys
                break
        else:
            if e in explicit:
                raise FormatError(f"body part(s) {'+'.join(options[0])} of {e} not in the file (body parts: "
                                  f"{', '.join(dict.fromkeys(parts))})", path=str(p))
    if not chosen:
        raise FormatError("no body part matches an effector (tried e.g. head/nose, left_wrist, left_ankle); give a "
                          f"mapping in {option_ref('bodyparts')} (body parts here: "
                          f"{', '.join(list(dict.fromkeys(parts))[:12])})", path=str(p), option="bodyparts")
    body = rows[n:]
    F = len(body)
    if F == 0:
        raise FormatError("no data rows after the header: the take is empty", path=str(p))
    frames = np.empty(F, dtype=np.int64)
    data = np.full((F, max([len(r) for r in body] + [len(parts) + 1])), np.nan)  # short rows: the rest unseen
    for k, r in enumerate(body):
        try:
            fk = float(r[0])
        except ValueError:
            fk = float(k)  # an image path: the row number
        if not np.isfinite(fk) or abs(fk) > MAX_FRAME:
            raise FormatError(f"frame index {r[0].strip()!r} is out of range (at most {MAX_FRAME:g})", path=str(p),
                              where=f"line {n + k + 1}")
        frames[k] = int(fk)
        for j in range(1, len(r)):
            s = r[j].strip()
            if s and s.lower() != "nan":
                try:
                    data[k, j] = float(s)
                except ValueError:
                    raise FormatError(f"not a number: {s!r} ({parts[j - 1]} {coords[j - 1]})", path=str(p),
                                      where=f"line {n + k + 1}") from None
    if F and np.any(np.diff(frames) <= 0):
        raise FormatError("frame indices must increase from row to row", path=str(p))
    check_magnitude(data, MAX_PIXELS, "value", p, lambda i: f"line {n + i // max(data.shape[1], 1) + 1}")
    pts = np.full((F, 5, 2), np.nan)
    conf = np.zeros((F, 5))
    for ei, e in enumerate(EFFECTORS):
        if e not in chosen:
            continue
        xs = np.stack([data[:, cols[k]["x"]] for k in chosen[e]], axis=1)
        ys = np.stack([data[:, cols[k]["y"]] for k in chosen[e]], axis=1)
        ls = np.stack([data[:, cols[k]["likelihood"]] if "likelihood" in cols[k] else np.ones(F)
                       for k in chosen[e]], axis=1)
        ok = np.isfinite(xs) & np.isfinite(ys) & (np.nan_to_num(ls, nan=0.0) >= min_likelihood) & \
            (np.nan_to_num(ls, nan=0.0) > 0)
        cnt = ok.sum(1)
        has = cnt > 0
        with np.errstate(invalid="ignore"):
            pts[has, ei, 0] = np.where(ok, xs, 0).sum(1)[has] / cnt[has]
            pts[has, ei, 1] = np.where(ok, ys, 0).sum(1)[has] / cnt[has]
            conf[has, ei] = np.clip(np.where(ok, ls, 0).sum(1)[has] / cnt[has], 0.0, 1.0)
    return frames, pts, conf, {"bodyparts": {e: "+".join(chosen[e]) for e in chosen}, "individual": individual}


def read_dlc(files, mapping=None, individual: str | None = None, min_likelihood: float = 0.0,
             fps: float | None = None):
    """DeepLabCut CSVs, one per camera -> Tracks2D (see :func:`read_dlc_csv`).

    Parameters
    ----------
    files : dict camera name -> path, or a single path (one camera named after the file)
    mapping, individual, min_likelihood : see :func:`read_dlc_csv`
    fps : float, optional

    Returns
    -------
    Tracks2D with ``meta["bodyparts"]`` {camera: {effector: body part(s) used}}
    """
    if isinstance(files, (str, Path)):
        files = {Path(files).stem: files}
    if not files:
        raise InputError("no DeepLabCut file given")
    per, used = [], {}
    for name, f in files.items():
        fr, p, c, info = read_dlc_csv(f, mapping, individual, min_likelihood)
        per.append((fr, p, c))
        used[name] = info["bodyparts"]
    t = _merge(list(files), per, fps, ", ".join(str(f) for f in files.values()), "deeplabcut")
    t.meta["bodyparts"] = used
    return t
