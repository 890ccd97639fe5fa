# SPDX-License-Identifier: GPL-3.0-or-later
"""Calibration: OpenCV's real stereo chessboard set against its reference answer, synthetic ChArUco rigs of
two and three cameras with known cameras, the board checks, the world frame, the files and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from support import shared_data
from scipy.spatial.transform import Rotation

from core.capture.boards import Board, render_view
from core.capture.calibrate import calibrate, list_images, write_calibration
from core.cameras import Camera
from core.cli.common import message
from core.errors import CalibrationError, InputError
from core.formats import read_calibration
from core.sample import look_at

CHARUCO = Board("charuco", 7, 5, 0.05, 0.037, "DICT_5X5_100")
FACING = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])   # board x = world X, board y = world -Z: faces -Y


# ---------------------------------------------------------------------------------------------- real data
@pytest.fixture(scope="module")
def opencv_pairs():
    d = shared_data("stereo", "opencv_chessboard")
    res = calibrate({"left": str(d / "left*.jpg"), "right": str(d / "right*.jpg")}, Board("chessboard", 9, 6, 0.025))
    return d, res


def test_real_chessboard_against_opencv_reference(opencv_pairs):
    import cv2

    d, res = opencv_pairs
    fs = cv2.FileStorage(str(d / "left_intrinsics.yml"), cv2.FILE_STORAGE_READ)
    K_ref = fs.getNode("camera_matrix").mat()
    fs.release()
    left, right = res.cameras
    assert np.abs(left.K[[0, 1, 0, 1], [0, 1, 2, 2]] - K_ref[[0, 1, 0, 1], [0, 1, 2, 2]]).max() < 3.0
    rep = res.report
    for name in ("left", "right"):
        assert rep["cameras"][name]["intrinsic_rms_px"] < 0.5
        assert rep["cameras"][name]["rms_px"] < 0.5
        assert rep["cameras"][name]["images_used"] == 13
        assert len(rep["cameras"][name]["images"]) == 13
        assert 0.3 < rep["cameras"][name]["coverage"] <= 1.0
    # stereo: baseline ~83.6 mm, relative rotation ~0.3 degrees
    assert abs(rep["baseline_m"] * 1000 - 83.6) < 1.0
    R_rel = right.R @ left.R.T
    assert abs(np.degrees(np.linalg.norm(Rotation.from_matrix(R_rel).as_rotvec())) - 0.3) < 0.2
    # the metric check: neighbouring corners 25 mm apart
    m = rep["metric_check"]
    assert m["n_pairs"] > 1000 and abs(m["mean_mm"] - 25.0) < 0.2 and m["rms_error_mm"] < 1.0


def test_real_world_frame_is_the_board(opencv_pairs):
    import cv2

    d, res = opencv_pairs
    frame = res.report["origin"]["frame"]
    img = cv2.imread(str(d / f"left{frame:02d}.jpg"), cv2.IMREAD_GRAYSCALE)
    det = Board("chessboard", 9, 6, 0.025).detect(img)
    left = res.cameras[0]
    # the board corners of the origin frame lie on z = 0 of the world, x along the rows
    P = Board("chessboard", 9, 6, 0.025).object_points() * [1, -1, 1]      # Y = -board y (Z flipped to the camera)
    uv = left.project(P)
    assert np.median(np.linalg.norm(uv - det.corners, axis=1)) < 1.0
    assert all(c.center[2] > 0.2 for c in res.cameras)                     # cameras above the "floor"


def test_files_written_and_read_back(opencv_pairs, tmp_path):
    _, res = opencv_pairs
    write_calibration(res, tmp_path / "cal.toml", tmp_path / "cal.yml", tmp_path / "report.json")
    text = (tmp_path / "cal.toml").read_text()
    assert text.count("rms_px = ") == 2
    for path in ("cal.toml", "cal.yml"):
        back = read_calibration(tmp_path / path)
        assert [c.name for c in back] == ["left", "right"]
        for a, b in zip(back, res.cameras):
            np.testing.assert_allclose(a.K, b.K, atol=1e-9)
            np.testing.assert_allclose(a.R @ b.R.T, np.eye(3), atol=1e-9) if path == "cal.toml" else None
    base = [np.linalg.norm(c.center - back[0].center) for c in back][1]
    assert abs(base - res.report["baseline_m"]) < 1e-9
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["cameras"]["left"]["images"][0]["image"].startswith("left")


def test_chessboard_size_mismatch_is_said_plainly():
    d = shared_data("stereo", "opencv_chessboard")
    with pytest.raises(CalibrationError, match=r"no chessboard of 10x7 .* 13 images of camera 'left'.*9x6 inner corners"):
        calibrate({"left": str(d / "left*.jpg")}, Board("chessboard", 10, 7, 0.025))
    with pytest.raises(CalibrationError, match=r"more inner corners than option cols 8 option rows 6.*9x6") as e:
        calibrate({"left": str(d / "left*.jpg")}, Board("chessboard", 8, 6, 0.025))
    # the message names the options, each front end words them: the command line as its flags
    assert e.value.options == ("cols", "rows") and e.value.option == "cols"
    assert "more inner corners than --cols 8 --rows 6" in message(e.value)
    assert "give the full count (--cols 9 --rows 6)" in message(e.value)


def test_images_pair_by_number(tmp_path):
    for n in ("a03.png", "a01.png", "a10.png"):
        (tmp_path / n).write_bytes(b"")
    assert [k for k, _ in list_images(tmp_path)] == [1, 3, 10]
    with pytest.raises(InputError, match="no file matches"):
        list_images(str(tmp_path / "zz*.png"))
    with pytest.raises(InputError, match="no such file"):
        list_images(tmp_path / "missing")


# ---------------------------------------------------------------------------------------------- synthetic
def _rig(n: int, height: float = 0.55, target=(0, 0, 0.5)) -> list:
    cams = []
    for i, x in enumerate(np.linspace(-0.3, 0.3, n)):
        R, t = look_at([x, -1.0, height + 0.05 * (i % 2)], target, roll_deg=2 * i - 1)
        f = 560 + 15 * i
        K = np.array([[f, 0, 320 + 5 * i], [0, f, 240 - 4 * i], [0, 0, 1.0]])
        cams.append(Camera(f"cam{i}", (640, 480), K, [-0.12, 0.05, 0, 0, 0], R, t))
    return cams


def _scene(tmp, cams, n_frames, hidden, seed, floor_frame=None):
    """Render the board in random poses; (frame, camera) in ``hidden`` shows no board. Returns sources, poses."""
    import cv2

    rng = np.random.default_rng(seed)
    src = {c.name: [] for c in cams}
    poses = []
    for k in range(n_frames):
        if k == floor_frame:   # flat on a "floor" at z = 0.2, rows along +X: board y = world -Y
            R = np.diag([1.0, -1.0, -1.0])
            t = np.array([-0.15, 0.0, 0.2])
        else:
            R = Rotation.from_rotvec(rng.uniform(-0.6, 0.6, 3)).as_matrix() @ FACING
            t = np.array([0, -0.25, 0.5]) + rng.uniform([-0.3, -0.15, -0.2], [0.3, 0.15, 0.2]) - R @ [0.15, 0.1, 0]
        poses.append((R, t))
        for ci, c in enumerate(cams):
            img = (np.full((480, 640), 128, np.uint8) if (k, ci) in hidden else render_view(CHARUCO, c, R, t, rng=rng))
            p = tmp / f"{c.name}_{k:02d}.png"
            cv2.imwrite(str(p), img)
            src[c.name].append(str(p))
    return src, poses


@pytest.mark.parametrize("n", [2, 3])
def test_synthetic_charuco_recovers_the_cameras(n, tmp_path):
    cams = _rig(n)
    # camera 0 misses the board in frames 0-2, the last camera in frames 3-4: those frames still count
    hidden = {(k, 0) for k in range(3)} | {(k, n - 1) for k in range(3, 5)}
    src, _ = _scene(tmp_path, cams, 18, hidden, seed=3)
    res = calibrate(src, CHARUCO, origin="camera", fix_k3=True)
    ref_R, ref_t = cams[0].R, cams[0].t
    for got, true in zip(res.cameras, cams):
        assert abs(got.K[0, 0] / true.K[0, 0] - 1) < 0.01
        assert abs(got.K[1, 1] / true.K[1, 1] - 1) < 0.01
        centre_in_cam0 = ref_R @ true.center + ref_t
        assert np.linalg.norm(got.center - centre_in_cam0) < 0.01
        assert res.report["cameras"][got.name]["rms_px"] < 0.5
    assert res.report["cameras"]["cam0"]["images_used"] <= 15
    m = res.report["metric_check"]
    assert abs(m["mean_mm"] - 50.0) < 0.3
    if n == 3:
        assert "bundle adjustment" in res.report["extrinsics"]["method"]
        assert len(res.report["extrinsics"]["pairs"]) == 2


def test_board_origin_gives_floor_z_up(tmp_path):
    cams = _rig(2, height=1.0, target=(0, -0.1, 0.3))   # looking down at the floor board
    src, poses = _scene(tmp_path, cams, 14, set(), seed=5, floor_frame=4)
    res = calibrate(src, CHARUCO, origin="board", origin_frame=4, fix_k3=True)
    R_b, t_b = poses[4]
    assert res.report["origin"] == {**res.report["origin"], "kind": "board", "frame": 4}
    for got, true in zip(res.cameras, cams):
        # world = the floor board of frame 4: origin at its corner 0 (t_b), X along the board rows (= world X),
        # Z up (towards the cameras): the true world shifted by t_b
        assert np.linalg.norm(got.center - (true.center - t_b)) < 0.02
        cos = np.clip(got.R[2] @ true.R[2], -1, 1)                       # optical axes in world coordinates
        assert np.degrees(np.arccos(cos)) < 2.0                           # one oblique view sets the floor
        assert got.center[2] > 0.5
    with pytest.raises(InputError, match="origin frame 99 has no board"):
        calibrate(src, CHARUCO, origin="board", origin_frame=99, fix_k3=True)


def test_charuco_wrong_dictionary_and_size_are_said_plainly(tmp_path):
    cams = _rig(2)[:1]
    src, _ = _scene(tmp_path, cams, 3, set(), seed=7)
    wrong_dict = Board("charuco", 7, 5, 0.05, 0.037, "DICT_4X4_50")
    with pytest.raises(CalibrationError, match=r"no marker of DICT_4X4_50 .* DICT_5X5.*option dictionary") as e:
        calibrate(src, wrong_dict)
    assert e.value.option == "dictionary" and "use --dictionary DICT_5X5" in message(e.value)
    small = Board("charuco", 5, 4, 0.05, 0.037, "DICT_5X5_100")   # 10 markers; the real board has 17
    with pytest.raises(CalibrationError, match=r"ids .* out of this board's range 0\.\.9: wrong dictionary or board"):
        calibrate(src, small)


def test_board_and_option_validation(tmp_path):
    with pytest.raises(InputError, match="inner corners"):
        Board("chessboard", 1, 6, 0.025)
    with pytest.raises(InputError, match="smaller than the square") as e:
        Board("charuco", 7, 5, 0.04, 0.05)
    assert message(e.value).startswith("ChArUco --marker-mm must be positive")
    with pytest.raises(InputError, match="unknown ArUco dictionary 'DICT_9X9'"):
        Board("charuco", 7, 5, 0.04, 0.03, "DICT_9X9")
    with pytest.raises(InputError, match="needs 17 markers but DICT_4X4_50 holds only 50|holds only"):
        Board("charuco", 12, 10, 0.04, 0.03, "DICT_4X4_50")
    with pytest.raises(InputError, match="board kind"):
        Board("circles", 7, 5, 0.04)
    with pytest.raises(InputError, match="origin must be"):
        calibrate({"a": str(tmp_path)}, CHARUCO, origin="floor")


def test_cli_calibrate_and_one_line_errors(tmp_path, capsys):
    from core.cli import main

    d = shared_data("stereo", "opencv_chessboard")
    out = tmp_path / "cal.toml"
    rc = main(["calibrate", "--camera", "left", str(d / "left*.jpg"), "--camera", "right", str(d / "right*.jpg"),
               "--board", "chessboard", "--cols", "9", "--rows", "6", "--square-mm", "25", "--out", str(out),
               "--report", str(tmp_path / "r.json")])
    assert rc == 0
    assert "baseline left-right: 83." in capsys.readouterr().out
    assert len(read_calibration(out)) == 2
    rc = main(["calibrate", "--camera", "left", str(tmp_path / "nothing"), "--board", "chessboard", "--cols", "9",
               "--rows", "6", "--square-mm", "25", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and "no such file or folder" in err and err.count("\n") == 1
    rc = main(["calibrate", "--camera", "a", str(d), "--board", "charuco", "--cols", "9", "--rows", "6",
               "--square-mm", "25", "--out", str(out)])
    assert rc == 2 and "needs --marker-mm" in capsys.readouterr().err
