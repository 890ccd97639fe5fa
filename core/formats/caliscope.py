# SPDX-License-Identifier: GPL-3.0-or-later
"""caliscope's project ``config.toml`` -> list of core.cameras.Camera (its ``[cam_N]`` tables)."""

from __future__ import annotations

import re
from pathlib import Path

from ..cameras import Camera
from ..errors import CalibrationError
from ..fileio import read_text
from .calibration import DIST_SHAPES, DIST_WHAT, _checked_rig, _intrinsics, _numbers, _rotation, _size

CAMERA_TABLE = re.compile(r"cam_(\d+)")
"""The tables of config.toml that are cameras: ``[cam_0]``, ``[cam_1]``, ... (every other table is not)."""

_SNIFF_CAMERA = re.compile(r"^\s*\[cam_\d+\]", re.M)
_SNIFF_CALISCOPE = re.compile(r"^\s*(\[(charuco|capture_volume)\]|(port|rotation_count|grid_count|fps_recording|"
                              r"CreationDate)\s*=)", re.M)


def looks_like_caliscope(text: str) -> bool:
    """True when TOML text has ``[cam_N]`` tables and something only caliscope writes (``[charuco]``,
    ``[capture_volume]``, ``port =``, ``rotation_count =``, ``fps_recording =``, ...)."""
    return bool(_SNIFF_CAMERA.search(text) and _SNIFF_CALISCOPE.search(text))


def read_calibration_caliscope(path: str | Path) -> list[Camera]:
    """Read the cameras of a caliscope project ``config.toml``.

    Every table named ``cam_<N>`` is a camera (named after its table), in file order; ``[charuco]``,
    ``[capture_volume]``, ``[metadata]`` and any other table or top-level key are not cameras and are
    ignored. A camera table has ``size`` = [width, height] pixels, ``matrix`` (3x3 K), ``distortions``
    (OpenCV order k1, k2, p1, p2, k3), ``rotation`` (a 3x3 matrix, or a Rodrigues 3-vector in the versions
    that store one) and ``translation`` (3, metres), world -> camera: ``x_cam = R X + t`` (the convention
    caliscope projects with and exports to anipose unchanged). A table with ``ignore = true`` is left out;
    ``fisheye = true`` is refused; ``rotation_count`` (caliscope's display rotation) is kept in ``meta``.

    Returns
    -------
    list of Camera

    Raises
    ------
    CalibrationError
        Naming the file and the table/key at fault (e.g. a camera not yet posed by caliscope's extrinsic
        calibration: no ``rotation``/``translation``).
    """
    import tomllib

    p = Path(path)
    text = read_text(p, error=CalibrationError)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise CalibrationError(f"not valid TOML: {e}", path=str(p)) from None
    cams = []
    for key, table in doc.items():
        if not (isinstance(table, dict) and CAMERA_TABLE.fullmatch(key)) or table.get("ignore") is True:
            continue
        cams.append(_camera(key, table, p))
    if not cams:
        raise CalibrationError("no camera tables ([cam_0], [cam_1], ... with size, matrix, distortions, rotation, "
                               "translation): calibrate the cameras in caliscope first", path=str(p))
    return _checked_rig(cams, p)


def _camera(key: str, table: dict, path: Path) -> Camera:
    where = f"[{key}]"
    for k in ("size", "matrix", "distortions"):
        if k not in table:
            raise CalibrationError(f"missing key '{k}' (the camera's intrinsics are not calibrated)", path=str(path),
                                   where=where)
    for k in ("rotation", "translation"):
        if k not in table:
            raise CalibrationError(f"missing key '{k}': the camera is not posed yet (run caliscope's extrinsic "
                                   "calibration, or set ignore = true)", path=str(path), where=where)
    if table.get("fisheye", False) is not False:
        raise CalibrationError("fisheye cameras are not supported (fisheye = true): calibrate with the standard "
                               "camera model", path=str(path), where=f"{where}.fisheye")
    size = _size(table["size"], path, f"{where}.size")
    K = _intrinsics(_numbers(table["matrix"], ((3, 3),), path, f"{where}.matrix", "3x3 numbers"), path,
                    f"{where}.matrix")
    dist = _numbers(table["distortions"], DIST_SHAPES, path, f"{where}.distortions", DIST_WHAT).ravel()
    rot = _numbers(table["rotation"], ((3,), (3, 1), (3, 3)), path, f"{where}.rotation",
                   "a 3x3 rotation matrix or a Rodrigues 3-vector")
    R = _rotation(rot, path, f"{where}.rotation")
    t = _numbers(table["translation"], ((3,), (3, 1)), path, f"{where}.translation", "3 numbers (metres)").ravel()
    turns = table.get("rotation_count", 0)
    meta = {"source": str(path), "table": key, "format": "caliscope",
            "rotation_count": turns if isinstance(turns, int) and not isinstance(turns, bool) else 0}
    return Camera(name=key, size=size, K=K, dist=dist, R=R, t=t, meta=meta)
