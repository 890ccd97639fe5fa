# SPDX-License-Identifier: GPL-3.0-or-later
"""Capture Setup in Blender: Calibrate Cameras and Track Markers on a tiny synthetic capture (rendered ChArUco
views and marker videos of two known 320x240 cameras): files, cameras and their video backgrounds, projection,
capture paths, synchronisation, and failures that leave the scene as it was."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from blender_env import _disable, _enable, ext_module
from er_helpers import scene_state

SIZE = (320, 240)
FPS = 30.0
N_TAKE = 60          # frames per take video (2 s): sync needs at least 40
SHIFT = 4            # the late camera's video starts this many frames after the first camera's
SIDE_M = 0.25        # marker side, metres: about 28 px at 3.5 m
BOARD = dict(kind="charuco", cols=5, rows=4, square_mm=120.0, marker_mm=90.0, dictionary="DICT_5X5_100")


# ---------------------------------------------------------------------------------------------- data
def _rig():
    """Two known cameras, 0.5 m apart, 3.5 m in front of the capture volume, no lens distortion."""
    from core.cameras import Camera
    from core.sample import look_at

    cams = []
    for i, x in enumerate((-0.25, 0.25)):
        R, t = look_at([x, -3.5, 1.0], [0.0, 0.0, 0.9])
        f = 400.0 + 10 * i
        K = np.array([[f, 0, 160.0 + 3 * i], [0, f, 120.0 - 2 * i], [0, 0, 1.0]])
        cams.append(Camera(f"cam{i + 1}", SIZE, K, np.zeros(5), R, t))
    return cams


def _effectors(n: int) -> np.ndarray:
    """(n, 5, 3) metres: five points far apart, each moving on its own smooth curve."""
    t = np.arange(n) / FPS
    base = np.array([[0.0, 0, 1.5], [0.55, 0, 1.0], [-0.55, 0, 1.0], [0.35, 0, 0.3], [-0.35, 0, 0.3]])
    freq = np.array([0.7, 1.3, 1.1, 0.9, 1.6])
    phase = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    amp = np.array([[0.08, 0.05, 0.04], [0.15, 0.1, 0.12], [0.12, 0.1, 0.15], [0.1, 0.08, 0.05], [0.1, 0.1, 0.06]])
    wave = np.sin(2 * np.pi * freq[None, :, None] * t[:, None, None] + phase[None, :, None]
                  + np.array([0.0, 0.8, 1.6])[None, None, :])
    return base[None] + amp[None] * wave


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    """Board views (camera 1: a folder of PNGs, camera 2: an MJPG video) and the take videos."""
    import cv2
    from scipy.spatial.transform import Rotation

    from core.capture.boards import Board, render_view
    from core.capture.markers import write_marker_video

    tmp = tmp_path_factory.mktemp("capture_setup")
    cams = _rig()
    board = Board("charuco", BOARD["cols"], BOARD["rows"], BOARD["square_mm"] / 1000, BOARD["marker_mm"] / 1000,
                  BOARD["dictionary"])
    rng = np.random.default_rng(1)
    facing = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])    # board x = world X, board y = world -Z
    (tmp / "board_cam1").mkdir()
    vw = cv2.VideoWriter(str(tmp / "board_cam2.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, SIZE)
    for k in range(10):
        R = Rotation.from_rotvec(rng.uniform(-0.5, 0.5, 3)).as_matrix() @ facing
        t = np.array([0, -2.0, 0.9]) + rng.uniform([-0.25, -0.2, -0.2], [0.25, 0.2, 0.2]) - R @ [0.24, 0.18, 0]
        cv2.imwrite(str(tmp / "board_cam1" / f"board_{k:02d}.png"), render_view(board, cams[0], R, t, rng=rng))
        vw.write(cv2.cvtColor(render_view(board, cams[1], R, t, rng=rng), cv2.COLOR_GRAY2BGR))
    vw.release()
    truth = _effectors(N_TAKE + SHIFT)
    take = {"cam1": tmp / "take_cam1.avi", "cam2": tmp / "take_cam2.avi"}
    write_marker_video(take["cam1"], cams[0], truth[:N_TAKE], FPS, side_m=SIDE_M, seed=1)
    write_marker_video(take["cam2"], cams[1], truth[:N_TAKE], FPS, side_m=SIDE_M, seed=2)
    late = tmp / "take_cam2_late.avi"
    write_marker_video(late, cams[1], truth[SHIFT:SHIFT + N_TAKE], FPS, side_m=SIDE_M, seed=3)
    return {"tmp": tmp, "cams": cams, "truth": truth, "take": take, "late": late,
            "board_sources": {"cam1": str(tmp / "board_cam1"), "cam2": str(tmp / "board_cam2.avi")}}


def _board():
    return ext_module("addon.capture_setup.work").make_board(BOARD["kind"], BOARD["cols"], BOARD["rows"],
                                                      BOARD["square_mm"], BOARD["marker_mm"], BOARD["dictionary"])


def _label(prop):
    """The label (RNA name) of a Capture Setup field: what the panel's messages say for its option."""
    import bpy

    settings = bpy.types.Scene.bl_rna.properties["effector_retarget"].fixed_type
    return settings.properties["capture_setup"].fixed_type.properties[prop].name


def _clips():
    import bpy

    return sorted(c.name for c in bpy.data.movieclips)


def _blender_pixels(scene, cam_obj, points):
    """Pixels (u right, v down) of world points through a Blender camera, as the importer's tests measure."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    w, h = scene.render.resolution_x, scene.render.resolution_y
    out = []
    for p in points:
        ndc = world_to_camera_view(scene, cam_obj, Vector(p))
        out.append((ndc.x * w, (1.0 - ndc.y) * h))
    return np.array(out)


def _points_in_view(cam, rng, n=30):
    """World points spread over the image of ``cam``, 2.5..4.5 m in front of it."""
    uv = rng.uniform([10, 10], np.array(cam.size) - 10, (n, 2))
    depth = rng.uniform(2.5, 4.5, n)
    xn = np.linalg.solve(cam.K, np.column_stack([uv, np.ones(n)]).T).T * depth[:, None]
    return (xn - cam.t) @ cam.R


def _set_rows(settings, rows):
    settings.cameras.clear()
    for name, board_source, video in rows:
        r = settings.cameras.add()
        r.camera, r.board_source, r.video = name, board_source, video


def _set_board(settings, **over):
    b = {**BOARD, **over}
    settings.board_kind, settings.board_cols, settings.board_rows = b["kind"], b["cols"], b["rows"]
    settings.square_mm, settings.marker_mm, settings.board_dictionary = b["square_mm"], b["marker_mm"], b["dictionary"]


# ---------------------------------------------------------------------------------------------- registration
OUR_TYPES = ("ER_CaptureCamera", "ER_CaptureSetup", "ER_OT_calibrate_cameras", "ER_OT_track_markers",
             "ER_OT_capture_camera_add", "ER_OT_capture_camera_remove", "ER_UL_capture_cameras",
             "VIEW3D_PT_er_capture_setup", "VIEW3D_PT_er_calibrate", "VIEW3D_PT_er_track")


def test_enable_disable_registers_and_removes_everything(bpy_module):
    bpy = bpy_module
    for _ in range(2):
        _enable(bpy)
        classes = [c for m in ("props", "ops", "panels") for c in ext_module(f"addon.capture_setup.{m}").CLASSES]
        assert sorted(c.__name__ for c in classes) == sorted(OUR_TYPES)
        assert all(c.is_registered for c in classes)
        assert {"calibrate_cameras", "track_markers", "capture_camera_add"} <= set(dir(bpy.ops.er))
        assert "capture_setup" in bpy.types.Scene.bl_rna.properties["effector_retarget"].fixed_type.properties
        assert (bpy.types.Scene.bl_rna.properties["effector_retarget"].fixed_type.properties["capture_setup"]
                .fixed_type.identifier == "ER_CaptureSetup")
        _disable()
        assert not any(c.is_registered for c in classes)
        assert not any(hasattr(bpy.types, n) for n in OUR_TYPES)


def test_defaults_are_the_cores(ext):
    import argparse

    import bpy

    co = ext_module("addon.capture_setup.work")
    markers = ext_module("core.capture.markers")
    boards = ext_module("core.capture.boards")
    s = bpy.context.scene.effector_retarget.capture_setup
    assert co.MARKER_DICTIONARY == markers.DEFAULT_DICTIONARY == s.marker_dictionary
    assert co.MARKER_IDS == markers.DEFAULT_IDS == tuple(s.marker_ids)
    assert set(co.DICTIONARIES) <= set(boards.dictionary_names())
    parser = argparse.ArgumentParser()
    ext_module("core.cli.capture").register(parser.add_subparsers())
    cal = parser.parse_args(["calibrate", "--camera", "a", "x", "--board", "charuco", "--cols", "5", "--rows", "4",
                             "--square-mm", "40", "--out", "c.toml"])
    assert co.BOARD_DICTIONARY == cal.dictionary == s.board_dictionary
    assert (s.every, s.origin, s.fix_k3, s.shared_intrinsics) == (cal.every, cal.origin, False, False)
    for cls in ext_module("addon.capture_setup.props").CLASSES:
        for p in cls.bl_rna.properties:
            if p.identifier not in ("rna_type", "name"):
                assert p.name and p.description, f"{cls.__name__}.{p.identifier}"


# ---------------------------------------------------------------------------------------------- calibrate
def test_calibrate_cameras_files_cameras_backgrounds_projection(ext, capture, tmp_path):
    import bpy

    co = ext_module("addon.capture_setup.work")
    read_calibration = ext_module("core.formats").read_calibration
    scene = bpy.context.scene
    calls, lines = [], []
    res = co.calibrate_cameras(scene, capture["board_sources"], _board(), out_dir=tmp_path, origin="camera",
                               fix_k3=True, progress=calls.append, report=lines.append)
    # files: the TOML the core reads and the JSON report
    assert res.calibration == str(tmp_path / "calibration.toml")
    cams = read_calibration(res.calibration)
    assert [c.name for c in cams] == ["cam1", "cam2"]
    rep = json.loads(Path(res.report_path).read_text())
    assert set(rep["cameras"]) == {"cam1", "cam2"} and rep["baseline_m"] == pytest.approx(res.baselines_m["cam1-cam2"])
    assert all(0 < v < 0.5 for v in res.rms_px.values()), res.rms_px
    assert abs(res.baselines_m["cam1-cam2"] - 0.5) < 0.01
    assert any("cam1: RMS" in x for x in lines) and any("baseline cam1-cam2" in x for x in lines)
    assert calls[-1] == 1.0 and np.all(np.diff(calls) >= 0)
    # the cameras in a collection of their own, the first one the scene camera at its image size
    col = bpy.data.collections[res.collection]
    assert col.name in scene.collection.children
    assert sorted(o.name for o in col.objects) == sorted(res.cameras) and len(res.cameras) == 2
    assert scene.camera.name == res.cameras[0]
    assert (scene.render.resolution_x, scene.render.resolution_y) == SIZE
    # the sources as camera backgrounds: an image sequence (first image) and a movie
    o1, o2 = (bpy.data.objects[n] for n in res.cameras)
    for obj in (o1, o2):
        assert obj.data.show_background_images and len(obj.data.background_images) == 1
        bg = obj.data.background_images[0]
        assert bg.source == "MOVIE_CLIP" and bg.clip is not None and bg.frame_method == "STRETCH"
    c1, c2 = o1.data.background_images[0].clip, o2.data.background_images[0].clip
    assert c1.source == "SEQUENCE" and Path(bpy.path.abspath(c1.filepath)) == Path(capture["board_sources"]["cam1"],
                                                                                   "board_00.png")
    assert c2.source == "MOVIE" and Path(bpy.path.abspath(c2.filepath)) == Path(capture["board_sources"]["cam2"])
    assert tuple(c1.size) == SIZE and tuple(c2.size) == SIZE and c1.frame_start == 0 and c2.frame_start == 0
    # ... shown undistorted with the calibrated lens
    for cam, obj in zip(cams, (o1, o2)):
        bg = obj.data.background_images[0]
        lens = bg.clip.tracking.camera
        assert bg.clip_user.use_render_undistorted and lens.distortion_model == "BROWN"
        assert lens.focal_length_pixels == pytest.approx(cam.K[0, 0], rel=1e-6)
        assert lens.brown_k1 == pytest.approx(cam.dist[0], rel=1e-5, abs=1e-7)
    # projection: the Blender camera = the calibrated pinhole (core Camera.project without the lens distortion,
    # which Blender cameras do not have), and close to the true camera that rendered the board
    rng = np.random.default_rng(7)
    Camera = ext_module("core.cameras").Camera
    true0 = capture["cams"][0]
    for cam, obj, true in zip(cams, (o1, o2), capture["cams"]):
        ext_module("addon.common.cameras").set_scene_camera(scene, obj)
        pinhole = Camera(cam.name, cam.size, cam.K, np.zeros(5), cam.R, cam.t)
        P = _points_in_view(cam, rng)
        got = _blender_pixels(scene, obj, P)
        np.testing.assert_allclose(got, pinhole.project(P), atol=0.02)
        assert np.abs(got - cam.project(P)).max() < 2.0          # the fitted distortion is small here
        # the calibrated world is camera 1's frame: truth world points seen in it
        Pw = _points_in_view(true, rng)
        in_cam1 = Pw @ true0.R.T + true0.t
        assert np.median(np.linalg.norm(_blender_pixels(scene, obj, in_cam1) - true.project(Pw), axis=1)) < 3.0


def test_calibrate_operator_sets_the_capture_and_reports(ext, capture, tmp_path):
    import bpy

    s = bpy.context.scene.effector_retarget
    cs = s.capture_setup
    _set_rows(cs, [("cam1", capture["board_sources"]["cam1"], ""), ("cam2", capture["board_sources"]["cam2"], "")])
    _set_board(cs)
    cs.output_dir = str(tmp_path)
    assert bpy.ops.er.calibrate_cameras() == {"FINISHED"}
    assert s.calibration_path == str(tmp_path / "calibration.toml") and (tmp_path / "calibration_report.json").is_file()
    assert cs.collection in bpy.data.collections and len(bpy.data.collections[cs.collection].objects) == 2
    assert "cam2: RMS" in cs.summary and "baseline cam1-cam2" in cs.summary
    # the default world is the board: the scene shows the frame whose board defines the floor, the cameras
    # stand above it
    rep = json.loads((tmp_path / "calibration_report.json").read_text())
    assert rep["origin"]["kind"] == "board" and bpy.context.scene.frame_current == rep["origin"]["frame"]
    assert all(o.matrix_world.translation.z > 0.3 for o in bpy.data.collections[cs.collection].objects)
    # no output folder: next to the capture (the first camera's image folder sits in the capture folder)
    cs.output_dir = ""
    assert bpy.ops.er.calibrate_cameras() == {"FINISHED"}
    assert s.calibration_path == str(capture["tmp"] / "calibration.toml") and Path(s.calibration_path).is_file()
    assert len([c for c in bpy.data.collections if c.name.startswith("Calibrated Cameras")]) == 2


def test_wrong_board_size_changes_nothing_and_names_the_board(ext, capture, tmp_path, capsys):
    import bpy

    s = bpy.context.scene.effector_retarget
    cs = s.capture_setup
    _set_rows(cs, [("cam1", capture["board_sources"]["cam1"], ""), ("cam2", capture["board_sources"]["cam2"], "")])
    _set_board(cs, cols=4, rows=3)
    cs.output_dir = str(tmp_path)
    before, clips, paths = scene_state(), _clips(), (s.calibration_path, cs.collection, cs.summary)
    with pytest.raises(RuntimeError, match=r"no ChArUco board of 4x3 squares \(120 mm, markers 90 mm, DICT_5X5_100\)"
                                           r".*camera 'cam1'.*board size \(Columns/Rows count SQUARES"):
        bpy.ops.er.calibrate_cameras()
    # the same diagnosis on the command line names the flags (one message in the core, each front end words it)
    assert f"{_label('board_cols')}/{_label('board_rows')}" == "Columns/Rows"
    rc = ext_module("core.cli").main(["calibrate", "--camera", "cam1", capture["board_sources"]["cam1"], "--board",
                                      "charuco", "--cols", "4", "--rows", "3", "--square-mm", "120", "--marker-mm",
                                      "90", "--dictionary", "DICT_5X5_100", "--out", str(tmp_path / "c.toml")])
    err = capsys.readouterr().err
    assert rc == 2 and "camera 'cam1'" in err and "board size (--cols/--rows count SQUARES" in err, err
    assert scene_state() == before and _clips() == clips
    assert (s.calibration_path, cs.collection, cs.summary) == paths
    assert not any(tmp_path.iterdir())
    # a chessboard that is not there: the message says what was looked for
    _set_board(cs, kind="chessboard", cols=9, rows=6)
    with pytest.raises(RuntimeError, match=r"no chessboard of 9x6 inner corners, 120 mm squares found .* "
                                           r"camera 'cam1'.*Columns/Rows count inner corners"):
        bpy.ops.er.calibrate_cameras()
    rc = ext_module("core.cli").main(["calibrate", "--camera", "cam1", capture["board_sources"]["cam1"], "--board",
                                      "chessboard", "--cols", "9", "--rows", "6", "--square-mm", "120", "--out",
                                      str(tmp_path / "c.toml")])
    assert rc == 2 and "--cols/--rows count inner corners" in capsys.readouterr().err
    assert scene_state() == before and _clips() == clips
    # preconditions: a row without a source, two rows with one name
    _set_rows(cs, [("cam1", "", "")])
    with pytest.raises(RuntimeError, match="camera 'cam1' has no board video or images"):
        bpy.ops.er.calibrate_cameras()
    _set_rows(cs, [("a", capture["board_sources"]["cam1"], ""), ("a", capture["board_sources"]["cam2"], "")])
    with pytest.raises(RuntimeError, match="camera 'a' is in two rows"):
        bpy.ops.er.calibrate_cameras()
    assert scene_state() == before and _clips() == clips


def test_failure_while_building_the_scene_rolls_back(ext, capture, tmp_path, monkeypatch):
    import bpy

    co = ext_module("addon.capture_setup.work")
    real = co.set_background
    done = []

    def flaky(obj, source, *args, **kw):
        if done:
            raise RuntimeError("background exploded")
        done.append(real(obj, source, *args, **kw))
        return done[-1]

    monkeypatch.setattr(co, "set_background", flaky)
    before, clips = scene_state(), _clips()
    with pytest.raises(RuntimeError, match="background exploded"):
        co.calibrate_cameras(bpy.context.scene, capture["board_sources"], _board(), out_dir=tmp_path,
                             report=lambda m: None)
    assert done, "the failure must come after a camera and its clip were made"
    assert scene_state() == before and _clips() == clips
    assert not (tmp_path / "calibration.toml").exists()


def test_clip_lens_undistorts_like_opencv(ext, tmp_path):
    """The clip's Blender lens removes the distortion as cv2.undistort does (compositor Movie Distortion node,
    the code the viewport's undistorted backgrounds use): a distorted noise image, undistorted both ways,
    compared by dense optical flow."""
    import bpy
    import cv2

    if "node_tree" not in bpy.types.Scene.bl_rna.properties:
        pytest.skip("Blender 5's compositor node groups: checked on the 4.2 track")
    co = ext_module("addon.capture_setup.work")
    Camera = ext_module("core.cameras").Camera
    w, h = SIZE
    K = np.array([[300.0, 0, 150.0], [0, 315.0, 130.0], [0, 0, 1]])
    cam = Camera("lens", SIZE, K, np.array([-0.25, 0.08, 0.004, -0.003, 0.01]), np.eye(3), np.zeros(3))
    rng = np.random.default_rng(0)
    ideal = np.clip(cv2.GaussianBlur(rng.uniform(0, 255, (h, w)), (0, 0), 2.0) * 4 - 384, 0, 255).astype(np.uint8)
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    und = cam.undistort(np.stack([uu, vv], -1).reshape(-1, 2))            # normalised, per distorted pixel
    src = (np.column_stack([und, np.ones(len(und))]) @ K.T)[:, :2].reshape(h, w, 2).astype(np.float32)
    distorted = cv2.remap(ideal, src[..., 0], src[..., 1], cv2.INTER_LINEAR)
    cv2.imwrite(str(tmp_path / "distorted.png"), distorted)
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = w, h, 100
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.view_settings.view_transform = "Standard"
    scene.render.image_settings.color_mode = "BW"
    scene.camera = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(scene.camera)
    clip = bpy.data.movieclips.load(str(tmp_path / "distorted.png"))
    co.set_clip_lens(clip, cam)
    scene.use_nodes = True
    tree = scene.node_tree
    for n in list(tree.nodes):
        tree.nodes.remove(n)
    node_in = tree.nodes.new("CompositorNodeMovieClip")
    node_in.clip = clip
    node_und = tree.nodes.new("CompositorNodeMovieDistortion")
    node_und.clip, node_und.distortion_type = clip, "UNDISTORT"
    node_out = tree.nodes.new("CompositorNodeComposite")
    tree.links.new(node_in.outputs["Image"], node_und.inputs["Image"])
    tree.links.new(node_und.outputs["Image"], node_out.inputs["Image"])
    scene.render.filepath = str(tmp_path / "undistorted.png")
    bpy.ops.render.render(write_still=True)
    got = cv2.imread(str(tmp_path / "undistorted.png"), cv2.IMREAD_GRAYSCALE)
    ref = cv2.undistort(distorted, K, cam.dist)
    flow = cv2.calcOpticalFlowFarneback(ref, got, None, 0.5, 3, 21, 5, 5, 1.1, 0)
    d = np.linalg.norm(flow, axis=-1)[30:-30, 30:-30]
    # y not flipped or p1 not negated: median 0.4-0.85 px; the distorted input itself is 2 px and more away
    assert np.median(d) < 0.15 and np.percentile(d, 95) < 0.45, (np.median(d), np.percentile(d, 95))


# ---------------------------------------------------------------------------------------------- track
def test_track_markers_sync_csv_backgrounds_and_capture_paths(ext, capture, tmp_path):
    import bpy

    co = ext_module("addon.capture_setup.work")
    fmt = ext_module("core.formats")
    props = ext_module("addon.retarget.props")
    read_capture = ext_module("addon.retarget.capture").read_capture
    scene = bpy.context.scene
    cal = co.calibrate_cameras(scene, capture["board_sources"], _board(), out_dir=tmp_path, origin="camera",
                               fix_k3=True, report=lambda m: None)
    scene.effector_retarget.tracks3d_path = "/old/take.trc"
    videos = {"cam1": str(capture["take"]["cam1"]), "cam2": str(capture["late"])}
    calls, lines = [], []
    res = co.track_markers(scene, videos, out_path=tmp_path / "tracks2d.csv", calibration=cal.calibration,
                           sync=True, camera_collection=cal.collection, progress=calls.append, report=lines.append)
    # the late camera: its frame f shows the first camera's frame f + SHIFT; the first camera is moved back
    assert {n: v["shift"] for n, v in res.sync.items()} == {"cam1": -SHIFT, "cam2": 0}
    assert any("runs" in x and "cam2" in x for x in lines)
    # the CSV: read back by the core, points where the true effectors project
    t2 = fmt.read_tracks2d_csv(res.tracks2d, ["cam1", "cam2"])
    assert t2.fps == pytest.approx(FPS) and res.frames == t2.frames.size == N_TAKE + SHIFT
    truth, cams = capture["truth"], capture["cams"]
    both = np.all(np.isfinite(t2.points[..., 0]), axis=(0, 2))
    assert both.sum() >= N_TAKE - SHIFT - 2
    idx = t2.frames[both] + SHIFT           # frame g (cam1's numbering minus SHIFT) shows truth[g + SHIFT]
    for c, cam in enumerate(cams):
        err = np.linalg.norm(t2.points[c, both] - cam.project(truth[idx].reshape(-1, 3)).reshape(-1, 5, 2), axis=-1)
        assert np.median(err) < 0.5 and err.max() < 2.0, cam.name
    assert min(min(r.values()) for r in res.detection_rate.values()) > 0.95
    assert calls[-1] == 1.0 and np.all(np.diff(calls) >= 0)
    # the calibrated cameras now show the take, each clip placed at its synchronisation shift
    assert sorted(res.backgrounds) == sorted(cal.cameras)
    for name in cal.cameras:
        obj = bpy.data.objects[name]
        assert len(obj.data.background_images) == 1
        clip = obj.data.background_images[0].clip
        assert Path(bpy.path.abspath(clip.filepath)) == Path(videos[obj["er_camera"]])
        assert clip.frame_start == res.sync[obj["er_camera"]]["shift"]
        assert obj.data.background_images[0].clip_user.use_render_undistorted
    # the capture paths: the existing import reads them (3-D tracks cleared, or they would win)
    s = scene.effector_retarget
    assert (s.calibration_path, s.tracks2d_path, s.tracks3d_path) == (cal.calibration, res.tracks2d, "")
    take = read_capture(props.capture_from_settings(s))
    assert [c.name for c in take.cameras] == ["cam1", "cam2"] and take.tracks2d.frames.size == res.frames


def test_failing_track_puts_the_backgrounds_back(ext, capture, tmp_path, monkeypatch):
    import bpy

    co = ext_module("addon.capture_setup.work")
    scene = bpy.context.scene
    cal = co.calibrate_cameras(scene, capture["board_sources"], _board(), out_dir=tmp_path, report=lambda m: None)

    def backgrounds():
        out = []
        for n in cal.cameras:
            bg = bpy.data.objects[n].data.background_images[0]
            lens = bg.clip.tracking.camera
            out.append((bg.clip.name, bg.clip.frame_start, bg.clip_user.use_render_undistorted,
                        round(lens.focal_length_pixels, 6), tuple(round(x, 6) for x in lens.principal_point_pixels)))
        return out

    def fail(tracks, path):
        raise OSError("disk full")

    monkeypatch.setattr(ext_module("core.formats.tracks2d"), "write_tracks2d_csv", fail)
    s = scene.effector_retarget
    before, clips, bgs, paths = scene_state(), _clips(), backgrounds(), (s.calibration_path, s.tracks2d_path)
    videos = {n: str(v) for n, v in capture["take"].items()}
    with pytest.raises(OSError, match="disk full"):
        co.track_markers(scene, videos, out_path=tmp_path / "t.csv", calibration=cal.calibration,
                         camera_collection=cal.collection, report=lambda m: None)
    assert scene_state() == before and _clips() == clips and backgrounds() == bgs
    assert (s.calibration_path, s.tracks2d_path) == paths


def test_track_operator_and_its_errors(ext, capture, tmp_path):
    import bpy

    s = bpy.context.scene.effector_retarget
    cs = s.capture_setup
    cams = capture["cams"]
    cal = tmp_path / "cal.toml"
    ext_module("core.formats").write_calibration_toml(
        [ext_module("core.cameras").Camera(c.name, c.size, c.K, c.dist, c.R, c.t) for c in cams], cal)
    s.calibration_path = str(cal)
    cs.output_dir = str(tmp_path)
    # a camera the calibration does not have: one message, nothing changes
    _set_rows(cs, [("left", "", str(capture["take"]["cam1"]))])
    before, clips = scene_state(), _clips()
    with pytest.raises(RuntimeError, match="camera 'left' is not in the calibration"):
        bpy.ops.er.track_markers()
    _set_rows(cs, [("cam1", "", str(tmp_path / "missing.avi"))])
    with pytest.raises(RuntimeError, match="no such video file"):
        bpy.ops.er.track_markers()
    assert scene_state() == before and _clips() == clips and s.tracks2d_path == ""
    assert not (tmp_path / "tracks2d.csv").exists()
    _set_rows(cs, [("cam1", "", str(capture["take"]["cam1"]))])
    cs.marker_ids = (1, 1, 2, 3, 4)
    with pytest.raises(RuntimeError, match="each effector needs its own marker id; repeated: 1"):
        bpy.ops.er.track_markers()
    cs.marker_ids = (0, 1, 2, 3, 4)
    # the take videos, no sync, the default markers
    _set_rows(cs, [("cam1", "", str(capture["take"]["cam1"])), ("cam2", "", str(capture["take"]["cam2"]))])
    assert bpy.ops.er.track_markers() == {"FINISHED"}
    assert s.tracks2d_path == str(tmp_path / "tracks2d.csv") and s.calibration_path == str(cal)
    t2 = ext_module("core.formats").read_tracks2d_csv(s.tracks2d_path, ["cam1", "cam2"])
    np.testing.assert_array_equal(t2.frames, np.arange(N_TAKE))
    assert "Head 100 %" in cs.summary
    # markers with other ids: none is in the videos; said plainly, the old CSV stays
    cs.marker_ids = (10, 11, 12, 13, 14)
    mtime = Path(s.tracks2d_path).stat().st_mtime_ns
    with pytest.raises(RuntimeError, match=r"none of the markers Head=10, .* \(DICT_4X4_50\) was found in any frame "
                                           r"of camera\(s\) 'cam1', 'cam2': check the marker ids"):
        bpy.ops.er.track_markers()
    assert Path(s.tracks2d_path).stat().st_mtime_ns == mtime


# ---------------------------------------------------------------------------------------------- rows and sidebar
def test_add_and_remove_camera_rows(ext, capture):
    import bpy

    cs = bpy.context.scene.effector_retarget.capture_setup
    d = capture["tmp"]
    bpy.ops.er.capture_camera_add(directory=str(d), files=[{"name": "take_cam1.avi"}, {"name": "take_cam2.avi"}])
    assert [(r.camera, r.board_source, r.video) for r in cs.cameras] == [
        ("take_cam1", str(d / "take_cam1.avi"), str(d / "take_cam1.avi")),
        ("take_cam2", str(d / "take_cam2.avi"), str(d / "take_cam2.avi"))]
    bpy.ops.er.capture_camera_add(directory=str(d / "board_cam1"), files=[{"name": ""}])
    assert (cs.cameras[2].camera, cs.cameras[2].board_source, cs.cameras[2].video) == (
        "board_cam1", str(d / "board_cam1"), "")
    bpy.ops.er.capture_camera_add(directory=str(d), files=[{"name": "take_cam1.avi"}])
    assert cs.cameras[3].camera == "take_cam1.2" and cs.active_index == 3
    cs.active_index = 0
    bpy.ops.er.capture_camera_remove()
    assert [r.camera for r in cs.cameras] == ["take_cam2", "board_cam1", "take_cam1.2"]


class _Layout:
    """Stands in for UILayout in draw(): records the properties, operators and lists a panel draws."""

    def __init__(self, log):
        object.__setattr__(self, "log", log)

    def __getattr__(self, name):
        if name in ("row", "column", "box", "split"):
            return lambda *a, **k: _Layout(self.log)
        if name == "panel":
            return lambda *a, **k: (_Layout(self.log), _Layout(self.log))
        if name == "prop":
            return lambda data, prop, **k: self.log["props"].append((data, prop))
        if name == "operator":
            return lambda idname, **k: self.log["ops"].append(idname)
        if name == "template_list":
            return lambda lst, lid, data, prop, adata, aprop, **k: self.log["lists"].append((lst, data, prop, aprop))
        return lambda *a, **k: None

    def __setattr__(self, name, value):
        object.__setattr__(self, name, value)


def test_sidebar_panels_draw_existing_properties_and_operators(ext, capture):
    import bpy

    co = ext_module("addon.capture_setup.panels")
    cs = bpy.context.scene.effector_retarget.capture_setup
    _set_rows(cs, [("cam1", capture["board_sources"]["cam1"], "")])
    cs.summary = "cam1: RMS 0.1 px"
    log = {"props": [], "ops": [], "lists": []}
    panels = [c for c in co.CLASSES if issubclass(c, bpy.types.Panel)]
    for kind in ("charuco", "chessboard"):
        cs.board_kind = kind
        for cls in panels:
            assert cls.bl_category == "Retarget" and cls.bl_space_type == "VIEW_3D"
            cls.draw(type("P", (), {"layout": _Layout(log)})(), bpy.context)
    assert co.VIEW3D_PT_er_capture_setup.bl_parent_id == "VIEW3D_PT_er_retarget"
    assert {c.bl_parent_id for c in panels} <= {"VIEW3D_PT_er_retarget", "VIEW3D_PT_er_capture_setup"}
    for data, prop in log["props"]:
        assert prop in data.bl_rna.properties, f"panel draws a missing property {prop}"
    for idname in log["ops"]:
        mod, name = idname.split(".")
        assert name in dir(getattr(bpy.ops, mod)), f"panel draws a missing operator {idname}"
    assert {"er.calibrate_cameras", "er.track_markers", "er.capture_camera_add"} <= set(log["ops"])
    assert {p for _, p in log["props"]} >= {"board_cols", "square_mm", "marker_mm", "marker_ids", "board_source",
                                            "video", "sync"}
    assert log["lists"][0][:3] == ("ER_UL_capture_cameras", cs, "cameras")
    row_log = {"props": [], "ops": [], "lists": []}
    co.ER_UL_capture_cameras.draw_item(None, bpy.context, _Layout(row_log), cs, cs.cameras[0], 0, None, "", 0)
    assert (cs.cameras[0], "camera") in row_log["props"]
