# SPDX-License-Identifier: GPL-3.0-or-later
"""caliscope's project ``config.toml`` -> list of core.cameras.Camera (its ``[cam_N]`` tables)."""

from __future__ import annotations

import re
from pathlib import Path

from ..cameras import Camera
from ..errors import CalibrationError
from .calibration import read_camera_tables, refuse_fisheye, table_geometry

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
    return read_camera_tables(
        path, lambda key, table: bool(CAMERA_TABLE.fullmatch(key)) and table.get("ignore") is not True, _camera,
        "no camera tables ([cam_0], [cam_1], ... with size, matrix, distortions, rotation, translation): calibrate "
        "the cameras in caliscope first")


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
    refuse_fisheye(table, path, where, "calibrate with the standard camera model")
    size, K, dist, R, t = table_geometry(table, path, where, rotation_shapes=((3,), (3, 1), (3, 3)),
                                         translation_shapes=((3,), (3, 1)))
    turns = table.get("rotation_count", 0)
    meta = {"source": str(path), "table": key, "format": "caliscope",
            "rotation_count": turns if isinstance(turns, int) and not isinstance(turns, bool) else 0}
    return Camera(name=key, size=size, K=K, dist=dist, R=R, t=t, meta=meta)
