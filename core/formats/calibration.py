# SPDX-License-Identifier: GPL-3.0-or-later
"""Calibration files -> list of core.cameras.Camera: anipose/Pose2Sim TOML and OpenCV stereo YAML/XML (and the
checks every calibration reader shares)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from ..cameras import Camera, check_rig
from ..errors import CalibrationError
from ..fileio import fmt_float, read_text, unit_scale

OPENCV_SUFFIXES = (".yml", ".yaml", ".xml", ".json")


# --------------------------------------------------------------------------------------------- checks
def _shape_text(value) -> str:
    """'3x2', '3', 'ragged', 'a string', ... for messages."""
    if isinstance(value, (list, tuple)):
        if value and all(isinstance(v, (list, tuple)) for v in value):
            lens = {len(v) for v in value}
            return f"{len(value)}x{lens.pop()}" if len(lens) == 1 else "rows of different lengths"
        return str(len(value))
    if isinstance(value, np.ndarray):
        return "x".join(str(s) for s in value.shape) or "a scalar"
    return f"a {type(value).__name__}"


def _numbers(value, shapes: tuple, path, where: str, what: str) -> np.ndarray:
    """``value`` as a float64 array of one of ``shapes``; finite; else CalibrationError naming ``where``."""
    def bad(got: str) -> CalibrationError:
        return CalibrationError(f"expected {what}, got {got}", path=str(path), where=where)

    if isinstance(value, np.ndarray):
        arr = value.astype(np.float64)
    else:
        flat = value
        while isinstance(flat, (list, tuple)) and flat and all(isinstance(r, (list, tuple)) for r in flat):
            flat = [x for row in flat for x in row]
        if not isinstance(flat, (list, tuple)) or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in flat):
            raise bad(_shape_text(value) + (" (not all numbers)" if isinstance(value, (list, tuple)) else ""))
        try:
            arr = np.array(value, dtype=np.float64)
        except ValueError:
            raise bad(_shape_text(value)) from None
        except OverflowError:  # an integer beyond float range
            raise CalibrationError(f"holds a number out of range: {what} must be finite", path=str(path),
                                   where=where) from None
    if arr.shape not in shapes:
        raise bad(_shape_text(value))
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(f"holds NaN or inf: {what} must be finite", path=str(path), where=where)
    return arr


def _intrinsics(K: np.ndarray, path, where: str) -> np.ndarray:
    if abs(np.linalg.det(K)) < 1e-9 or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CalibrationError("intrinsic matrix is singular or has a non-positive focal length "
                               f"(fx={K[0, 0]:g}, fy={K[1, 1]:g})", path=str(path), where=where)
    if not np.allclose(K[2], [0.0, 0.0, 1.0], atol=1e-9) or abs(K[1, 0]) > 1e-9:
        raise CalibrationError(f"intrinsic matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got last rows "
                               f"{K[1].tolist()}, {K[2].tolist()}", path=str(path), where=where)
    return K


def _rotation(value: np.ndarray, path, where: str) -> np.ndarray:
    """A Rodrigues 3-vector or a 3x3 matrix -> proper rotation matrix (3x3, projected onto SO(3))."""
    import cv2

    if value.shape in ((3,), (3, 1), (1, 3)):
        R, _ = cv2.Rodrigues(value.reshape(3, 1))
        return R
    err = np.abs(value @ value.T - np.eye(3)).max()
    if err > 1e-4 or np.linalg.det(value) < 0:
        raise CalibrationError(f"not a rotation matrix (max |R R^T - I| = {err:.3g}, det = "
                               f"{np.linalg.det(value):.3g})", path=str(path), where=where)
    u, _, vt = np.linalg.svd(value)
    return u @ vt


def _size(value, path, where: str) -> tuple[int, int]:
    arr = _numbers(value, ((2,), (2, 1), (1, 2)), path, where, "[width, height] in pixels").ravel()
    if np.any(arr <= 0) or np.any(arr != np.round(arr)):
        raise CalibrationError(f"image size must be two positive whole numbers of pixels, got {arr.tolist()}",
                               path=str(path), where=where)
    return int(arr[0]), int(arr[1])


def _checked_rig(cameras: list[Camera], path) -> list[Camera]:
    try:
        check_rig(cameras)
    except CalibrationError as e:
        raise CalibrationError(e.message, path=str(path), where=e.where) from None
    return cameras


DIST_SHAPES = tuple((n,) for n in (0, 4, 5, 8, 12, 14)) + tuple((n, 1) for n in (4, 5, 8, 12, 14)) + tuple(
    (1, n) for n in (4, 5, 8, 12, 14))
DIST_WHAT = "4, 5, 8, 12 or 14 distortion coefficients (k1, k2, p1, p2[, k3, ...])"


# --------------------------------------------------------------------------------------------- TOML
def read_calibration_toml(path: str | Path) -> list[Camera]:
    """Read an anipose / Pose2Sim calibration TOML.

    One table per camera (every top-level table except ``[metadata]``), in file order, with keys
    ``name`` (optional, else the table name), ``size`` = [width, height] pixels, ``matrix`` 3x3 K,
    ``distortions`` (OpenCV order), ``rotation`` (Rodrigues 3-vector or 3x3 matrix) and
    ``translation`` (3, metres), world -> camera (``x_cam = R X + t``). ``fisheye = true`` is refused.

    Returns
    -------
    list of Camera

    Raises
    ------
    CalibrationError
    """
    return read_camera_tables(path, lambda key, table: key != "metadata", _camera_from_table,
                              "no camera tables ([cam_1], [cam_2], ... with size, matrix, distortions, rotation, "
                              "translation)")


def read_camera_tables(path: str | Path, is_camera, build, none_found: str) -> list[Camera]:
    """The cameras of a calibration TOML: ``build(key, table, path)`` for every top-level table that
    ``is_camera(key, table)`` accepts, in file order, then the rig check (CalibrationError naming the file)."""
    import tomllib

    p = Path(path)
    text = read_text(p, error=CalibrationError)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise CalibrationError(f"not valid TOML: {e}", path=str(p)) from None
    cams = [build(key, table, p) for key, table in doc.items() if isinstance(table, dict) and is_camera(key, table)]
    if not cams:
        raise CalibrationError(none_found, path=str(p))
    return _checked_rig(cams, p)


def refuse_fisheye(table: dict, path: Path, where: str, advice: str) -> None:
    """CalibrationError when a camera table says ``fisheye = true`` (or anything but a boolean)."""
    fisheye = table.get("fisheye", False)
    if not isinstance(fisheye, bool):
        raise CalibrationError(f"expected true or false, got {fisheye!r}", path=str(path), where=f"{where}.fisheye")
    if fisheye:
        raise CalibrationError(f"fisheye cameras are not supported (fisheye = true): {advice}", path=str(path),
                               where=f"{where}.fisheye")


def table_geometry(table: dict, path: Path, where: str, rotation_shapes=((3,), (3, 3)),
                   translation_shapes=((3,),)) -> tuple:
    """``(size, K, dist, R, t)`` of a camera table (keys size, matrix, distortions, rotation, translation),
    each checked with the table and key named in the error."""
    size = _size(table["size"], path, f"{where}.size")
    K = _intrinsics(_numbers(table["matrix"], ((3, 3),), path, f"{where}.matrix", "3x3 numbers"), path,
                    f"{where}.matrix")
    dist = _numbers(table["distortions"], DIST_SHAPES, path, f"{where}.distortions", DIST_WHAT).ravel()
    rot = _numbers(table["rotation"], rotation_shapes, path, f"{where}.rotation",
                   "a Rodrigues 3-vector or 3x3 numbers")
    R = _rotation(rot, path, f"{where}.rotation")
    t = _numbers(table["translation"], translation_shapes, path, f"{where}.translation", "3 numbers (metres)").ravel()
    return size, K, dist, R, t


def _camera_from_table(key: str, table: dict, path: Path) -> Camera:
    where = f"[{key}]"
    for k in ("size", "matrix", "distortions", "rotation", "translation"):
        if k not in table:
            raise CalibrationError(f"missing key '{k}'", path=str(path), where=where)
    refuse_fisheye(table, path, where, "calibrate with the pinhole + distortion model (anipose: fisheye = false)")
    name = table.get("name", key)
    if not isinstance(name, str) or not name.strip():
        raise CalibrationError(f"expected a non-empty string, got {name!r}", path=str(path), where=f"{where}.name")
    size, K, dist, R, t = table_geometry(table, path, where)
    return Camera(name=name, size=size, K=K, dist=dist, R=R, t=t, meta={"source": str(path), "table": key})


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(name: str) -> str:
    return name if _BARE_KEY.match(name) else json.dumps(name)


def _toml_list(values) -> str:
    return "[ " + ", ".join(fmt_float(v) for v in values) + "]"


def write_calibration_toml(cameras: list[Camera], path: str | Path) -> None:
    """Write cameras as anipose / Pose2Sim TOML (one ``[name]`` table each, rotation as a Rodrigues vector).

    Floats are written with the shortest text that reads back exactly (``repr``); reading the file
    back with :func:`read_calibration_toml` gives the same cameras to ~1e-15 (the rotation goes
    through the Rodrigues vector).

    Parameters
    ----------
    cameras : list of Camera
    path : str or Path
    """
    import cv2

    cams = list(cameras)
    if not cams:
        raise CalibrationError("no cameras to write", path=str(path))
    tables = set()
    lines = []
    for c in cams:
        table = c.name if c.name != "metadata" else "cam_metadata"
        if table in tables:
            raise CalibrationError(f"camera names must be unique, repeated: {c.name}", path=str(path))
        tables.add(table)
        rvec, _ = cv2.Rodrigues(np.asarray(c.R, dtype=np.float64))
        lines += [f"[{_toml_key(table)}]",
                  f"name = {json.dumps(c.name)}",
                  f"size = [ {c.size[0]}, {c.size[1]}]",
                  "matrix = [ " + ", ".join(_toml_list(row) for row in c.K) + "]",
                  f"distortions = {_toml_list(c.dist)}",
                  f"rotation = {_toml_list(rvec.ravel())}",
                  f"translation = {_toml_list(c.t)}",
                  "fisheye = false",
                  ""]
    lines += ["[metadata]", "adjusted = false", "error = 0.0", ""]
    Path(path).write_text("\n".join(lines), encoding="utf-8")


# --------------------------------------------------------------------------------------------- OpenCV
def _fs_value(node):
    """A cv2.FileNode -> np.ndarray (matrix or sequence of numbers), str, float, or None when empty."""
    if node is None or node.empty() or node.isNone():
        return None
    if node.isString():
        return node.string()
    if node.isReal() or node.isInt():
        return float(node.real())
    if node.isSeq():
        items = [node.at(i) for i in range(node.size())]
        if all(it.isString() for it in items):
            return [it.string() for it in items]
        if all(it.isReal() or it.isInt() for it in items):
            return np.array([it.real() for it in items], dtype=np.float64)
        if all(it.isSeq() for it in items):
            return np.array([[it.at(j).real() for j in range(it.size())] for it in items], dtype=np.float64)
        return None
    mat = node.mat()
    return None if mat is None else np.asarray(mat, dtype=np.float64)


def read_calibration_opencv(path: str | Path) -> list[Camera]:
    """Read an OpenCV FileStorage stereo calibration (YAML, XML or JSON) as written after cv2.stereoCalibrate.

    Nodes: ``K1`` (or ``M1``), ``D1``, ``K2`` (or ``M2``), ``D2``, ``R`` (3x3 or Rodrigues 3-vector),
    ``T`` (3), an image size (``image_size`` / ``imageSize`` / ``size`` = [w, h], or ``image_width`` and
    ``image_height``; ``image_size1`` / ``image_size2`` override per camera), optional ``camera_names``
    (or ``names``, two strings; default ``cam1``, ``cam2``) and an optional length unit of T
    (``unit`` / ``units`` / ``square_size_units`` = m, cm or mm; default metres). Camera 1 is the
    world frame (R = I, t = 0); camera 2 has ``x_cam2 = R x_cam1 + T``.

    Returns
    -------
    list of two Camera

    Raises
    ------
    CalibrationError
    """
    import cv2

    p = Path(path)
    if not p.is_file():
        raise CalibrationError("cannot read: no such file", path=str(p))
    read_text(p, error=CalibrationError)  # not UTF-8 text: a clear error before OpenCV's parser sees it
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as e:  # cv2 raises SystemError for some YAML syntax errors
        cause = e.__cause__ or e.__context__ or e
        msg = str(cause).strip().splitlines()[-1] if str(cause).strip() else "parse error"
        raise CalibrationError(f"not a readable OpenCV FileStorage file: {msg}", path=str(p)) from None
    if not fs.isOpened():
        raise CalibrationError("not a readable OpenCV FileStorage file", path=str(p))
    try:
        def get(*names):
            for n in names:
                v = _fs_value(fs.getNode(n))
                if v is not None:
                    return n, v
            return None, None

        def need(*names, shapes, what):
            n, v = get(*names)
            if v is None:
                raise CalibrationError(f"missing node {' or '.join(repr(x) for x in names)} ({what})", path=str(p))
            if isinstance(v, (str, list)):
                raise CalibrationError(f"expected {what}, got text {v!r}", path=str(p), where=f"node '{n}'")
            return _numbers(np.atleast_1d(v), shapes, p, f"node '{n}'", what), n

        K1, n1 = need("K1", "M1", "cameraMatrix1", shapes=((3, 3),), what="3x3 numbers")
        K2, n2 = need("K2", "M2", "cameraMatrix2", shapes=((3, 3),), what="3x3 numbers")
        _intrinsics(K1, p, f"node '{n1}'")
        _intrinsics(K2, p, f"node '{n2}'")
        D1, _ = need("D1", "distCoeffs1", shapes=DIST_SHAPES, what=DIST_WHAT)
        D2, _ = need("D2", "distCoeffs2", shapes=DIST_SHAPES, what=DIST_WHAT)
        Rv, _ = need("R", shapes=((3, 3), (3, 1), (1, 3), (3,)), what="3x3 numbers or a Rodrigues 3-vector")
        R = _rotation(Rv if Rv.shape == (3, 3) else Rv.ravel(), p, "node 'R'")
        T, _ = need("T", shapes=((3, 1), (1, 3), (3,)), what="3 numbers")
        T = T.ravel()

        un, unit = get("unit", "units", "square_size_units")
        if unit is not None:
            if not isinstance(unit, str):
                raise CalibrationError(f"expected a unit name (m, cm, mm), got {unit!r}", path=str(p),
                                       where=f"node '{un}'")
            T = T * unit_scale(unit, p, f"node '{un}'", error=CalibrationError)

        sizes = []
        for i in (1, 2):
            n, v = get(f"image_size{i}", f"imageSize{i}")
            if v is None:
                n, v = get("image_size", "imageSize", "size")
            if v is None:
                wn, w = get(f"image_width{i}", "image_width")
                hn, h = get(f"image_height{i}", "image_height")
                if w is None or h is None:
                    raise CalibrationError("missing image size: add a node image_size: [width, height] (or "
                                           "image_width and image_height)", path=str(p))
                n, v = f"{wn}/{hn}", [w, h]
            if isinstance(v, (str, list)) and not (isinstance(v, list) and all(
                    isinstance(x, float) for x in v)):
                raise CalibrationError(f"expected [width, height], got {v!r}", path=str(p), where=f"node '{n}'")
            sizes.append(_size(np.asarray(v, dtype=np.float64).ravel(), p, f"node '{n}'"))

        nn, names = get("camera_names", "names")
        if names is None:
            names = ["cam1", "cam2"]
        elif not (isinstance(names, list) and len(names) == 2 and all(isinstance(s, str) and s for s in names)):
            raise CalibrationError(f"expected a sequence of two camera names, got {names!r}", path=str(p),
                                   where=f"node '{nn}'")
    except UnicodeDecodeError as e:
        raise CalibrationError(f"a text node is not UTF-8 (byte {e.start})", path=str(p)) from None
    except cv2.error as e:  # a malformed matrix node (rows/cols/dt missing or wrong)
        msg = str(e).strip().splitlines()[-1] if str(e).strip() else "parse error"
        raise CalibrationError(f"a node is not a readable OpenCV matrix: {msg}", path=str(p)) from None
    finally:
        fs.release()
    meta = {"source": str(p)}
    cams = [Camera(names[0], sizes[0], K1, D1.ravel(), np.eye(3), np.zeros(3), meta=dict(meta)),
            Camera(names[1], sizes[1], K2, D2.ravel(), R, T, meta=dict(meta))]
    return _checked_rig(cams, p)


def write_calibration_opencv(cameras: list[Camera], path: str | Path) -> None:
    """Write a two-camera rig as an OpenCV FileStorage file (``.yml``/``.yaml``, ``.xml`` or ``.json``).

    The file holds K1 D1 K2 D2 R T (the stereoCalibrate convention: camera 2 relative to camera 1),
    ``image_size`` (and ``image_size2`` when the second camera's differs), ``camera_names`` and
    ``unit: m``. The world frame of the file is camera 1's: a rig whose first camera is not at the
    world origin is re-expressed relative to it.

    Parameters
    ----------
    cameras : list of two Camera
    path : str or Path
    """
    import cv2

    cams = list(cameras)
    if len(cams) != 2:
        raise CalibrationError(f"the OpenCV stereo format holds exactly two cameras, got {len(cams)}",
                               path=str(path))
    a, b = cams
    R = b.R @ a.R.T
    T = b.t - R @ a.t
    p = Path(path)
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    if not fs.isOpened():
        raise CalibrationError("cannot write", path=str(p))
    try:
        fs.write("K1", a.K)
        fs.write("D1", a.dist.reshape(1, -1))
        fs.write("K2", b.K)
        fs.write("D2", b.dist.reshape(1, -1))
        fs.write("R", R)
        fs.write("T", T.reshape(3, 1))
        fs.write("image_size", np.array([a.size[0], a.size[1]], dtype=np.int32))
        if b.size != a.size:
            fs.write("image_size2", np.array([b.size[0], b.size[1]], dtype=np.int32))
        fs.startWriteStruct("camera_names", cv2.FileNode_SEQ)
        for c in cams:
            fs.write("", c.name)
        fs.endWriteStruct()
        fs.write("unit", "m")
    finally:
        fs.release()
