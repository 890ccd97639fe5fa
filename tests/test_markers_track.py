# SPDX-License-Identifier: GPL-3.0-or-later
"""Markers and tracking: the id mapping, the printable sheet (read back by OpenCV), marker geometry, and end to
end on rendered video: calibrate (ChArUco frames) -> track -> triangulate / solve, against the known motion."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from core.capture.boards import Board, render_view
from core.capture.calibrate import calibrate
from core.errors import InputError
from core.formats import read_tracks2d_csv
from core.capture.markers import DEFAULT_IDS, MarkerSet, marker_sheet, parse_ids, write_marker_sheet, write_marker_video
from core.sample import fit_rig, make_motion
from core.capture.track import detect_markers, detection_confidence, marker_centre, track_videos

FPS = 30
SIDE = 0.16   # at 960x540 a 16 cm marker is as large in the image as an 8 cm one at 1920x1080


# ---------------------------------------------------------------------------------------------- mapping
def test_marker_ids_parse_and_validate():
    assert parse_ids(None) == DEFAULT_IDS == (0, 1, 2, 3, 4)
    assert parse_ids("5,6,7,8,9") == (5, 6, 7, 8, 9)
    assert parse_ids("Head=7, rightfoot=9") == (7, 1, 2, 3, 9)
    with pytest.raises(InputError, match="unknown effector 'Hat'"):
        parse_ids("Hat=3")
    with pytest.raises(InputError, match="whole numbers"):
        parse_ids("a,b")
    with pytest.raises(InputError, match="repeated: 1"):
        MarkerSet(ids=(1, 1, 2, 3, 4))
    with pytest.raises(InputError, match="not in DICT_4X4_50"):
        MarkerSet(ids=(0, 1, 2, 3, 50))
    with pytest.raises(InputError, match="one marker id per effector"):
        MarkerSet(ids=(0, 1))


def test_sheet_markers_are_read_back_at_the_printed_size(tmp_path):
    import cv2

    ms = MarkerSet(ids=(10, 11, 12, 13, 14))
    img, info = marker_sheet(ms, size_mm=50, dpi=150)
    assert info["page_mm"] == (210.0, 297.0)
    pts, conf, corners = detect_markers(img, ms)
    assert np.all(np.isfinite(pts)) and np.all(conf > 0.9)
    side_px = 50 / 25.4 * 150
    for k in range(5):
        sides = np.linalg.norm(corners[k] - np.roll(corners[k], -1, axis=0), axis=1)
        assert np.all(np.abs(sides - side_px) < 2.0)
    # a PNG with its dpi recorded (pHYs, pixels per metre)
    write_marker_sheet(tmp_path / "s.png", ms, 50, 150)
    data = (tmp_path / "s.png").read_bytes()
    i = data.index(b"pHYs")
    ppm_x, ppm_y, unit = struct.unpack(">IIB", data[i + 4:i + 13])
    assert unit == 1 and abs(ppm_x * 0.0254 - 150) < 0.5 and ppm_x == ppm_y
    assert cv2.imread(str(tmp_path / "s.png")).shape[:2] == img.shape
    with pytest.raises(InputError, match="between 10 and 500 mm"):
        marker_sheet(ms, size_mm=2)


def test_marker_centre_is_the_projected_centre(rng):
    import cv2

    for _ in range(20):
        sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float64)
        dst = np.array([[100, 100], [200, 100], [200, 200], [100, 200]], np.float64) + rng.uniform(-30, 30, (4, 2))
        H = cv2.getPerspectiveTransform(sq.astype(np.float32), dst.astype(np.float32))
        c = H @ [0.5, 0.5, 1.0]
        np.testing.assert_allclose(marker_centre(dst), c[:2] / c[2], atol=1e-9)


def test_confidence_falls_with_size_and_broken_shape():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float64)
    assert detection_confidence(sq * 60) == pytest.approx(1.0)
    assert detection_confidence(sq * 8) == 0.0
    assert 0.0 < detection_confidence(sq * 20) < 1.0
    broken = sq * 60
    broken[2] += [8.0, 8.0]
    assert detection_confidence(broken) < 0.8 * detection_confidence(sq * 60)


# ---------------------------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    """Two calibrated 960x540 cameras, a 2 s take at 30 fps rendered as MJPG videos, and ChArUco frames."""
    import cv2
    from scipy.spatial.transform import Rotation

    tmp = tmp_path_factory.mktemp("capture")
    truth = make_motion(2.0, FPS, seed=2)
    cams, _ = fit_rig(truth, size=(960, 540), seed=None)
    videos = {}
    for i, c in enumerate(cams):
        videos[c.name] = tmp / f"{c.name}.avi"
        write_marker_video(videos[c.name], c, truth.points, FPS, side_m=SIDE, seed=i)
    # the calibration take: a 7x5 ChArUco board of 12 cm squares waved in front of the rig
    board = Board("charuco", 7, 5, 0.12, 0.09, "DICT_5X5_100")
    rng = np.random.default_rng(4)
    facing = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    src = {c.name: [] for c in cams}
    for k in range(12):
        R = Rotation.from_rotvec(rng.uniform(-0.5, 0.5, 3)).as_matrix() @ facing
        t = np.array([0.0, -1.8, 0.9]) + rng.uniform([-0.6, -0.4, -0.4], [0.6, 0.4, 0.4]) - R @ [0.36, 0.24, 0]
        for c in cams:
            p = tmp / f"board_{c.name}_{k:02d}.png"
            cv2.imwrite(str(p), render_view(board, c, R, t, rng=rng))
            src[c.name].append(str(p))
    return {"truth": truth, "cams": cams, "videos": videos, "board": board, "board_images": src, "tmp": tmp}


@pytest.fixture(scope="module")
def tracked(capture):
    calls = []
    tracks = track_videos(capture["videos"], progress=calls.append)
    return tracks, calls


def test_tracking_finds_every_marker_at_subpixel_accuracy(capture, tracked):
    tracks, calls = tracked
    truth, cams = capture["truth"], capture["cams"]
    assert tracks.cameras == ("cam_1", "cam_2") and tracks.fps == pytest.approx(FPS)
    np.testing.assert_array_equal(tracks.frames, truth.frames)
    for name, rate in tracks.meta["detection_rate"].items():
        assert min(rate.values()) >= 0.95, (name, rate)
    true2d = np.stack([c.project(truth.points) for c in cams])
    err = np.linalg.norm(tracks.points - true2d, axis=-1)
    assert np.nanmedian(err) < 0.5 and np.nanpercentile(err, 99) < 1.5
    seen = np.isfinite(err)
    assert np.all(tracks.confidence[seen] > 0.5) and np.all(tracks.confidence[~seen] == 0)
    # progress: one increasing sequence for both cameras, ending at 1
    assert len(calls) > 2 * truth.frames.size - 5 and calls[-1] == 1.0 and np.all(np.diff(calls) >= 0)


def test_known_cameras_triangulate_the_markers_to_a_few_mm(capture, tracked):
    from core.solver.triangulate import triangulate

    tracks, _ = tracked
    tri = triangulate(capture["cams"], tracks)
    err = np.linalg.norm(tri.points - capture["truth"].points, axis=-1) * 1000
    assert np.nanmedian(err) < 8.0 and np.nanpercentile(err, 95) < 15.0


def test_calibrate_track_triangulate_end_to_end(capture, tracked):
    from core.solver.triangulate import triangulate

    tracks, _ = tracked
    res = calibrate(capture["board_images"], capture["board"], origin="camera", fix_k3=True)
    assert all(res.report["cameras"][c]["rms_px"] < 0.5 for c in ("cam_1", "cam_2"))
    tri = triangulate(res.cameras, tracks)
    c0 = capture["cams"][0]
    truth_cam1 = capture["truth"].points @ c0.R.T + c0.t     # the calibrated world is camera 1's frame
    err = np.linalg.norm(tri.points - truth_cam1, axis=-1) * 1000
    assert np.nanmedian(err) < 20.0 and np.nanpercentile(err, 95) < 40.0


def test_full_pipeline_on_tracked_markers(capture, tracked):
    from core.body import default_body
    from core.solver.pipeline import Capture, SolveOptions, solve

    tracks, _ = tracked
    motion = solve(Capture(cameras=capture["cams"], tracks2d=tracks, fps=FPS), default_body(1.75),
                   SolveOptions(scale_mode="none"))
    W = np.asarray(motion.info["alignment"]["world_from_capture"])
    truth = capture["truth"].points @ W[:3, :3].T + W[:3, 3]
    err = np.linalg.norm(motion.effectors - truth, axis=-1) * 1000
    assert np.median(err) < 10.0 and np.percentile(err, 95) < 30.0


def test_track_cli_writes_the_csv(capture, tracked, tmp_path, capsys):
    from core.cli import main
    from core.formats import write_calibration_toml

    tracks, _ = tracked
    cal = tmp_path / "cal.toml"
    write_calibration_toml(capture["cams"], cal)
    out = tmp_path / "t.csv"
    args = ["track", "--calibration", str(cal), "--out", str(out)]
    for n, v in capture["videos"].items():
        args += ["--camera", n, str(v)]
    assert main(args) == 0
    assert "Head 100 %" in capsys.readouterr().out
    back = read_tracks2d_csv(out, ["cam_1", "cam_2"])
    np.testing.assert_allclose(back.points, tracks.points, equal_nan=True)
    np.testing.assert_allclose(back.confidence, tracks.confidence)
    # a camera name the calibration does not have: one line, exit 2
    bad = ["track", "--calibration", str(cal), "--out", str(out), "--camera", "left", str(capture["videos"]["cam_1"])]
    assert main(bad) == 2 and "camera 'left' is not in the calibration" in capsys.readouterr().err
    assert main(["track", "--out", str(out), "--camera", "a", str(tmp_path / "none.avi")]) == 2
    assert "no such video file" in capsys.readouterr().err


def test_markers_cli(tmp_path, capsys):
    import cv2

    from core.cli import main

    assert main(["markers", "--out", str(tmp_path / "m.png"), "--size-mm", "60", "--dpi", "120",
                 "--ids", "Head=20"]) == 0
    img = cv2.imread(str(tmp_path / "m.png"), cv2.IMREAD_GRAYSCALE)
    pts, _, _ = detect_markers(img, MarkerSet(ids=(20, 1, 2, 3, 4)))
    assert np.all(np.isfinite(pts))
    # --dpi: an A4 page at 120 dpi; --size-mm: a 60 mm marker is 60 / 25.4 * 120 = 283.5 px a side
    assert abs(img.shape[0] - 297 / 25.4 * 120) <= 1 and abs(img.shape[1] - 210 / 25.4 * 120) <= 1
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    corners, ids, _ = det.detectMarkers(img)
    assert sorted(ids.ravel().tolist()) == [1, 2, 3, 4, 20]
    sides = np.linalg.norm(np.diff(np.concatenate(corners)[:, [0, 1, 2, 3, 0]], axis=1), axis=-1)
    assert np.all(np.abs(sides - 60 / 25.4 * 120) < 2.0)
    assert main(["markers", "--out", str(tmp_path / "m.png"), "--ids", "1,1,2,3,4"]) == 2
    assert "repeated" in capsys.readouterr().err
