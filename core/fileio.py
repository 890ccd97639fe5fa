# SPDX-License-Identifier: GPL-3.0-or-later
"""Helpers shared by the readers: reading text, key=value comments, marker-name canonicalisation."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from .errors import FormatError, InputError

UNIT_SCALE = {"m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0,
              "cm": 0.01, "centimeter": 0.01, "centimeters": 0.01, "centimetre": 0.01, "centimetres": 0.01,
              "mm": 0.001, "millimeter": 0.001, "millimeters": 0.001, "millimetre": 0.001, "millimetres": 0.001}
"""Length unit name (lower case) -> metres per unit."""


def unit_scale(unit: str, path: str | Path | None = None, where: str | None = None,
               error: type[InputError] = FormatError) -> float:
    """Metres per ``unit`` ("m", "cm", "mm" and their spelled-out forms, any case)."""
    key = str(unit).strip().lower()
    if key not in UNIT_SCALE:
        raise error(f"unknown length unit {unit!r} (accepted: m, cm, mm)", path=_p(path), where=where)
    return UNIT_SCALE[key]


def read_text(path: str | Path, error: type[InputError] = FormatError) -> str:
    """The whole file as text (UTF-8, a BOM is dropped); a missing/unreadable file raises ``error``."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise error(f"cannot read: {e.strerror or e}", path=str(p)) from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise error(f"not UTF-8 text (byte {e.start})", path=str(p)) from None
    return text


MAX_PIXELS = 1e6
"""Largest image coordinate magnitude a reader accepts (pixels): no camera image is a million pixels wide."""
MAX_METRES = 1e5
"""Largest position magnitude a reader accepts (metres, after unit conversion): 100 km from the origin."""
MAX_FRAME = 10 ** 9
"""Largest frame-number magnitude a reader accepts (about 190 days at 60 fps)."""


def _json_int(text: str):
    """JSON integers: Python ints up to 18 digits, longer ones as floats (inf when too large: finite checks reject
    them with the file's own error instead of an OverflowError deep in numpy)."""
    return int(text) if len(text.lstrip("-")) <= 18 else float(text)


def _json_constant(name: str):
    raise ValueError(f"{name} is not allowed (JSON has no NaN or Infinity)")


def load_json(path: str | Path, error: type[InputError] = FormatError, text: str | None = None):
    """Parse a JSON file strictly: not UTF-8, invalid JSON, NaN/Infinity, too deep nesting -> ``error`` naming it.

    Parameters
    ----------
    path : str or Path
        The file (read unless ``text`` is given; always named in errors).
    error : subclass of InputError
    text : str, optional
        The file's text, already read.

    Returns
    -------
    The parsed document (dict, list, str, int, float, bool or None); integers of more than 18 digits
    become floats (``inf`` when out of float range).
    """
    p = Path(path)
    if text is None:
        text = read_text(p, error=error)
    try:
        return json.loads(text, parse_constant=_json_constant, parse_int=_json_int)
    except json.JSONDecodeError as e:
        raise error(f"not valid JSON: {e.msg}", path=str(p), where=f"line {e.lineno}") from None
    except RecursionError:
        raise error("not usable JSON: nested too deeply", path=str(p)) from None
    except ValueError as e:
        raise error(f"not valid JSON: {e}", path=str(p)) from None


def check_magnitude(values: np.ndarray, limit: float, what: str, path: str | Path | None, where_of,
                    error: type[InputError] = FormatError) -> None:
    """Raise ``error`` when a finite value exceeds ``limit`` in magnitude.

    ``where_of(i)`` gives the place (``"line 12"``) of flat index ``i`` of the first offending value.
    """
    v = np.asarray(values, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        big = np.abs(v) > limit
    if big.any():
        i = int(np.argmax(big.ravel()))
        raise error(f"{what} {v.ravel()[i]:g} is out of range (magnitude at most {limit:g})", path=_p(path),
                    where=where_of(i))


def canonical(name: str) -> str:
    """Lower-case ``name`` without separators (``"L_Wrist"`` -> ``"lwrist"``, ``"wrist.L"`` -> ``"wristl"``)."""
    return re.sub(r"[\s_\-.:|]+", "", str(name)).lower()


def parse_comment_settings(line: str) -> dict:
    """``"# fps=60, up=Z"`` -> ``{"fps": "60", "up": "Z"}`` (keys lower-case; separators: spaces, commas, ';')."""
    body = line.lstrip("#").strip()
    out = {}
    for tok in re.split(r"[\s,;]+", body):
        if "=" in tok:
            k, v = tok.split("=", 1)
            out[k.strip().lower()] = v.strip()
    return out


def parse_fps(value: str, path: str | Path | None, where: str) -> float:
    """A positive finite frame rate from text, else FormatError."""
    try:
        fps = float(value)
    except ValueError:
        raise FormatError(f"frame rate {value!r} is not a number", path=_p(path), where=where) from None
    if not np.isfinite(fps) or fps <= 0:
        raise FormatError(f"frame rate must be a positive number, got {value!r}", path=_p(path), where=where)
    return fps


def fps_from_times(frames: np.ndarray, times: np.ndarray, path: str | Path | None, where: str) -> float | None:
    """Frame rate from a time column: median of d(frame)/d(time) over consecutive rows; None if < 2 rows."""
    ok = np.isfinite(times)
    f, t = frames[ok].astype(np.float64), times[ok]
    if f.size < 2:
        return None
    dt = np.diff(t)
    if np.any(dt <= 0):
        raise FormatError("the time column must increase with the frame number", path=_p(path), where=where)
    return float(np.median(np.diff(f) / dt))


def _p(path: str | Path | None) -> str | None:
    return None if path is None else str(path)


def fmt_float(x: float) -> str:
    """Shortest text that reads back to the same float64 (``repr``), '' for NaN."""
    x = float(x)
    return "" if x != x else repr(x)
