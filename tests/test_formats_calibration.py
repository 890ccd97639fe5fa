# SPDX-License-Identifier: GPL-3.0-or-later
"""Calibration readers/writers: the real Pose2Sim TOML, round trips, OpenCV FileStorage, every rejection."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from support import shared_data
from core.cameras import Camera
from core.errors import CalibrationError
from core.formats import (read_calibration, read_calibration_opencv, read_calibration_toml, write_calibration_opencv,
                          write_calibration_toml)


def random_rig(rng, n=3, dist_len=5):
    """n cameras on a circle of radius ~3 m, 1.5 m up, looking at the origin (world Z up)."""
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + rng.uniform(-0.2, 0.2)
        C = np.array([3 * np.cos(a), 3 * np.sin(a), 1.5 + rng.uniform(-0.3, 0.3)])
        z = -C / np.linalg.norm(C)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        K = np.array([[rng.uniform(800, 1600), rng.uniform(-1, 1), rng.uniform(300, 700)],
                      [0, rng.uniform(800, 1600), rng.uniform(200, 500)], [0, 0, 1]])
        cams.append(Camera(f"cam_{i + 1:02d}", (1280, 720), K, rng.normal(0, 0.05, dist_len), R, -R @ C))
    return cams


def assert_same_cameras(a, b, tol=1e-12):
    assert [c.name for c in a] == [c.name for c in b]
    for ca, cb in zip(a, b):
        assert ca.size == cb.size
        for attr in ("K", "dist", "R", "t"):
            np.testing.assert_allclose(getattr(cb, attr), getattr(ca, attr), rtol=0, atol=tol, err_msg=attr)


# ------------------------------------------------------------------------------------------ real TOML
def test_real_pose2sim_toml(tmp_path):
    path = shared_data("multiview", "pose2sim_balancing") / "Calib_qualisys.toml"
    cams = read_calibration(path)
    assert [c.name for c in cams] == ["cam_01", "cam_02", "cam_03", "cam_04"]
    c1 = cams[0]
    assert c1.size == (1088, 1920)
    np.testing.assert_allclose(c1.K, [[1681.244873046875, 0, 532.97369384375],
                                      [0, 1681.075439453125, 948.137390140625], [0, 0, 1]], rtol=0, atol=0)
    # the distortions are read as they are (64x too small: a known converter defect, not fixed here)
    np.testing.assert_array_equal(c1.dist, [-0.000721609375, 0.002187234375, 9.5e-06, 1.078125e-05])
    R_ref, _ = cv2.Rodrigues(np.array([1.6882754799999993, 1.0483220499999997, -0.41955852000000016]))
    np.testing.assert_allclose(c1.R, R_ref, atol=1e-15)
    for c in cams:
        d = np.linalg.norm(c.center[:2])
        assert 2.0 < d < 6.0, (c.name, c.center)          # a few metres from the capture area
        assert 1.0 < c.center[2] < 3.0, (c.name, c.center)  # world Z up: cameras on tripods
        # every camera looks roughly towards the capture area (the origin is in front of it)
        assert (c.R @ np.zeros(3) + c.t)[2] > 1.0
    # the round trip through our writer
    write_calibration_toml(cams, tmp_path / path.name)
    assert_same_cameras(cams, read_calibration_toml(tmp_path / path.name), tol=1e-12)


def test_toml_round_trip(tmp_path, rng):
    cams = random_rig(rng, 4)
    cams[1] = Camera('left "A"', cams[1].size, cams[1].K, rng.normal(0, 0.05, 8), cams[1].R, cams[1].t)
    p = tmp_path / "rig.toml"
    write_calibration_toml(cams, p)
    back = read_calibration(p)
    assert_same_cameras(cams, back)
    assert back[1].name == 'left "A"'
    assert '["left \\"A\\""]' in p.read_text()   # a name that is not a bare TOML key is quoted


def test_toml_rotation_matrix_and_defaults(tmp_path, rng):
    cams = random_rig(rng, 2)
    rows = []
    for i, c in enumerate(cams):
        rows += [f"[cam_{i}]", f"size = [{c.size[0]}, {c.size[1]}]",
                 "matrix = " + str(c.K.tolist()), "distortions = [0.0, 0.0, 0.0, 0.0, 0.0]",
                 "rotation = " + str(c.R.tolist()), "translation = " + str(c.t.tolist()), ""]
    rows += ["[metadata]", "adjusted = false", "error = 0.0"]
    p = tmp_path / "anipose.toml"
    p.write_text("\n".join(rows))
    back = read_calibration(p)
    assert [c.name for c in back] == ["cam_0", "cam_1"]   # no `name` key: the table name
    for a, b in zip(cams, back):
        np.testing.assert_allclose(b.R, a.R, atol=1e-14)
        np.testing.assert_allclose(b.t, a.t, atol=0)


def _toml_with(tmp_path, rng, **overrides):
    cams = random_rig(rng, 2)
    p = tmp_path / "c.toml"
    write_calibration_toml(cams, p)
    text = p.read_text().split("\n")
    # overrides apply to the second camera's table: key -> replacement text (None = delete the line)
    start = text.index("[cam_02]")
    for key, val in overrides.items():
        i = next(i for i in range(start, len(text)) if text[i].startswith(key + " ="))
        if val is None:
            del text[i]
        else:
            text[i] = f"{key} = {val}"
    p.write_text("\n".join(text))
    return p


@pytest.mark.parametrize("key,val,match", [
    ("matrix", "[[1000.0, 0.0], [0.0, 1000.0], [0.0, 0.0]]", r"\[cam_02\]\.matrix: expected 3x3 numbers, got 3x2"),
    ("matrix", "[[1000.0, 0.0, 500.0], [0.0, nan, 300.0], [0.0, 0.0, 1.0]]", r"\[cam_02\]\.matrix: holds NaN or inf"),
    ("matrix", "[[0.0, 0.0, 500.0], [0.0, 0.0, 300.0], [0.0, 0.0, 1.0]]", r"\[cam_02\]\.matrix: intrinsic matrix is singular"),
    ("matrix", '[[1000.0, 0.0, 500.0], [0.0, "a", 300.0], [0.0, 0.0, 1.0]]', r"\[cam_02\]\.matrix: .*not all numbers"),
    ("translation", "[0.0, inf, 1.0]", r"\[cam_02\]\.translation: holds NaN or inf"),
    ("translation", "[0.0, 1.0]", r"\[cam_02\]\.translation: expected 3 numbers \(metres\), got 2"),
    ("rotation", "[[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0]]", r"\[cam_02\]\.rotation: not a rotation matrix"),
    ("rotation", "[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]", r"\[cam_02\]\.rotation: not a rotation matrix"),
    ("rotation", "[1.0, 2.0]", r"\[cam_02\]\.rotation: expected a Rodrigues 3-vector or 3x3 numbers, got 2"),
    ("distortions", "[0.1, 0.2, 0.3]", r"\[cam_02\]\.distortions: expected 4, 5, 8, 12 or 14"),
    ("size", "[1280.5, 720]", r"\[cam_02\]\.size: image size must be two positive whole numbers"),
    ("size", "[0, 720]", r"\[cam_02\]\.size: image size must be two positive whole numbers"),
    ("fisheye", "true", r"\[cam_02\]\.fisheye: fisheye cameras are not supported"),
    ("fisheye", '"no"', r"\[cam_02\]\.fisheye: expected true or false"),
    ("name", "3", r"\[cam_02\]\.name: expected a non-empty string"),
    ("matrix", None, r"\[cam_02\]: missing key 'matrix'"),
    ("translation", None, r"\[cam_02\]: missing key 'translation'"),
])
def test_toml_rejects(tmp_path, rng, key, val, match):
    p = _toml_with(tmp_path, rng, **{key: val})
    with pytest.raises(CalibrationError, match=match) as e:
        read_calibration(p)
    assert str(p) in str(e.value)


def test_toml_rejects_whole_file(tmp_path, rng):
    p = tmp_path / "bad.toml"
    p.write_text("[cam_1]\nsize = [1, 2\n")
    with pytest.raises(CalibrationError, match="not valid TOML"):
        read_calibration(p)
    p.write_text("[metadata]\nadjusted = false\n")
    with pytest.raises(CalibrationError, match="no camera tables"):
        read_calibration(p)
    with pytest.raises(CalibrationError, match="absent.toml: no such file or folder"):
        read_calibration(tmp_path / "absent.toml")
    # the rig check: two cameras at one place
    cams = random_rig(rng, 2)
    same = [cams[0], Camera("other", cams[0].size, cams[0].K, cams[0].dist, cams[0].R, cams[0].t)]
    write_calibration_toml(same, p)
    with pytest.raises(CalibrationError, match=r"bad\.toml: .*same place"):
        read_calibration(p)
    # duplicate camera names inside two tables
    p.write_text(p.read_text().replace('name = "other"', 'name = "cam_01"').replace("[other]", "[x]"))
    with pytest.raises(CalibrationError, match="unique, repeated: cam_01"):
        read_calibration(p)


def test_dispatch_by_content(tmp_path, rng):
    cams = random_rig(rng, 2)
    t = tmp_path / "calib.txt"
    write_calibration_toml(cams, tmp_path / "a.toml")
    t.write_text((tmp_path / "a.toml").read_text())
    assert_same_cameras(cams, read_calibration(t))
    y = tmp_path / "calib.dat"
    write_calibration_opencv(cams, tmp_path / "a.yml")
    y.write_text((tmp_path / "a.yml").read_text())
    assert [c.name for c in read_calibration(y)] == ["cam_01", "cam_02"]


# ------------------------------------------------------------------------------------------ OpenCV
def _stereo_calibrate(rng):
    """A genuine cv2.stereoCalibrate result on synthetic chessboard views of a known rig (units: mm)."""
    K = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    D = np.array([-0.1, 0.05, 0.001, -0.001, 0.0])
    R_true, _ = cv2.Rodrigues(np.array([0.02, -0.15, 0.01]))
    T_true = np.array([-120.0, 2.0, 5.0])  # mm
    board = np.array([[x * 25.0, y * 25.0, 0.0] for y in range(6) for x in range(9)], np.float32)
    obj, p1, p2 = [], [], []
    for _ in range(12):
        rv = rng.uniform(-0.4, 0.4, 3)
        tv = np.array([rng.uniform(-150, 50), rng.uniform(-100, 0), rng.uniform(600, 900)])
        R1, _ = cv2.Rodrigues(rv)
        R2 = R_true @ R1
        t2 = R_true @ tv + T_true
        a = cv2.projectPoints(board, rv, tv, K, D)[0]
        b = cv2.projectPoints(board, cv2.Rodrigues(R2)[0], t2, K, D)[0]
        obj.append(board)
        p1.append(a.astype(np.float32))
        p2.append(b.astype(np.float32))
    rms, K1, D1, K2, D2, R, T, E, F = cv2.stereoCalibrate(
        obj, p1, p2, K.copy(), D.copy(), K.copy(), D.copy(), (640, 480), flags=cv2.CALIB_FIX_INTRINSIC)
    assert rms < 1e-3
    return K1, D1, K2, D2, R, T, R_true, T_true


@pytest.mark.parametrize("ext", ["yml", "xml"])
def test_opencv_stereo_calibrate_output(tmp_path, rng, ext):
    K1, D1, K2, D2, R, T, R_true, T_true = _stereo_calibrate(rng)
    p = tmp_path / f"stereo.{ext}"
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    fs.write("M1", K1)   # the OpenCV stereo_calib sample's names
    fs.write("D1", D1)
    fs.write("M2", K2)
    fs.write("D2", D2)
    fs.write("R", R)
    fs.write("T", T)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("unit", "mm")
    fs.release()
    left, right = read_calibration(p)
    assert (left.name, right.name) == ("cam1", "cam2")
    assert left.size == right.size == (640, 480)
    np.testing.assert_allclose(left.R, np.eye(3), atol=0)
    np.testing.assert_allclose(left.t, 0, atol=0)
    np.testing.assert_allclose(right.K, K2, atol=1e-12)
    np.testing.assert_allclose(right.dist, D2.ravel(), atol=1e-12)
    np.testing.assert_allclose(right.R, R_true, atol=1e-6)
    np.testing.assert_allclose(right.t, T_true / 1000.0, atol=1e-6)   # mm -> metres
    # the camera model projects as OpenCV does
    X = rng.uniform([-0.3, -0.2, 0.8], [0.3, 0.2, 1.5], (20, 3))
    ref = cv2.projectPoints(X, cv2.Rodrigues(R)[0], T / 1000.0, K2, D2)[0].reshape(-1, 2)
    np.testing.assert_allclose(right.project(X), ref, atol=1e-6)


def test_opencv_names_sizes_and_units(tmp_path, rng):
    K1, D1, K2, D2, R, T, _, T_true = _stereo_calibrate(rng)
    p = tmp_path / "s.yaml"
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    for k, v in (("K1", K1), ("D1", D1), ("K2", K2), ("D2", D2), ("R", R), ("T", T / 1000.0)):
        fs.write(k, v)
    fs.write("imageSize", np.array([640, 480]))
    fs.write("image_size2", np.array([800, 600]))
    fs.startWriteStruct("names", cv2.FileNode_SEQ)
    fs.write("", "left")
    fs.write("", "right")
    fs.endWriteStruct()
    fs.release()
    a, b = read_calibration_opencv(p)
    assert (a.name, b.name, a.size, b.size) == ("left", "right", (640, 480), (800, 600))
    np.testing.assert_allclose(b.t, T_true / 1000.0, atol=1e-6)   # no unit node: metres as written


def test_opencv_writer_round_trip(tmp_path, rng):
    cams = random_rig(rng, 2, dist_len=5)
    for ext in ("yml", "xml", "json"):
        p = tmp_path / f"w.{ext}"
        write_calibration_opencv(cams, p)
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)   # plain OpenCV reads it back
        R = fs.getNode("R").mat()
        T = fs.getNode("T").mat().ravel()
        K2 = fs.getNode("K2").mat()
        assert fs.getNode("unit").string() == "m"
        fs.release()
        R_rel = cams[1].R @ cams[0].R.T
        np.testing.assert_allclose(R, R_rel, atol=1e-14)
        np.testing.assert_allclose(T, cams[1].t - R_rel @ cams[0].t, atol=1e-14)
        np.testing.assert_allclose(K2, cams[1].K, atol=1e-12)
        a, b = read_calibration(p)
        assert (a.name, b.name) == ("cam_01", "cam_02")
        # the world frame became camera 1's: relative geometry and projections are kept
        X = rng.uniform(-0.5, 0.5, (10, 3))
        X_cam1 = X @ cams[0].R.T + cams[0].t
        np.testing.assert_allclose(b.project(X_cam1), cams[1].project(X), atol=1e-8)
        np.testing.assert_allclose(a.project(X_cam1), cams[0].project(X), atol=1e-8)
    with pytest.raises(CalibrationError, match="exactly two cameras, got 3"):
        write_calibration_opencv(random_rig(rng, 3), tmp_path / "x.yml")


def _opencv_file(tmp_path, skip=(), **extra):
    p = tmp_path / "bad.yml"
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    R, _ = cv2.Rodrigues(np.array([0.0, 0.1, 0.0]))
    nodes = {"K1": np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]]), "D1": np.zeros((1, 5)),
             "K2": np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]]), "D2": np.zeros((1, 5)),
             "R": R, "T": np.array([[-0.1], [0.0], [0.0]]), "image_size": np.array([640, 480])}
    nodes.update(extra)
    for k, v in nodes.items():
        if k not in skip:
            fs.write(k, v)
    fs.release()
    return p


@pytest.mark.parametrize("skip,extra,match", [
    (("K2",), {}, r"bad\.yml: missing node 'K2' or 'M2'"),
    (("T",), {}, r"missing node 'T'"),
    (("image_size",), {}, r"missing image size"),
    ((), {"K1": np.array([[800.0, 0], [0, 800], [0, 0]])}, r"node 'K1': expected 3x3 numbers, got 3x2"),
    ((), {"K2": np.array([[800.0, 0, 320], [0, np.nan, 240], [0, 0, 1]])}, r"node 'K2': holds NaN or inf"),
    ((), {"K1": np.zeros((3, 3))}, r"node 'K1': intrinsic matrix is singular"),
    ((), {"R": np.diag([1.0, 1.0, -1.0])}, r"node 'R': not a rotation matrix"),
    ((), {"T": np.array([[0.0], [0.0], [0.0]])}, r"same place"),
    ((), {"D1": np.zeros((1, 3))}, r"node 'D1': expected 4, 5, 8, 12 or 14"),
    ((), {"unit": "inch"}, r"node 'unit': unknown length unit 'inch'"),
    ((), {"image_size": np.array([640.5, 480])}, r"node 'image_size': image size must be two positive whole"),
])
def test_opencv_rejects(tmp_path, skip, extra, match):
    p = _opencv_file(tmp_path, skip, **extra)
    with pytest.raises(CalibrationError, match=match):
        read_calibration(p)


def test_opencv_rejects_files(tmp_path):
    p = tmp_path / "junk.yml"
    p.write_text("%YAML:1.0\n---\nK1: [1, 2\n")
    with pytest.raises(CalibrationError, match=r"junk\.yml: not a readable OpenCV FileStorage file"):
        read_calibration(p)
    with pytest.raises(CalibrationError, match="no such file"):
        read_calibration(tmp_path / "absent.xml")
    p = _opencv_file(tmp_path)
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_APPEND)
    fs.startWriteStruct("camera_names", cv2.FileNode_SEQ)
    fs.write("", "only_one")
    fs.endWriteStruct()
    fs.release()
    with pytest.raises(CalibrationError, match=r"node 'camera_names': expected a sequence of two camera names"):
        read_calibration(p)
