# SPDX-License-Identifier: GPL-3.0-or-later
"""File > Import > Stereo Capture: Blender cameras that project like the calibration, animated empties, markers."""

from __future__ import annotations

import numpy as np
import pytest

from blender_env import ROOT, ext_module
from er_helpers import core_solve, fake_stages, scene_state, shared_data, synthetic_motion, write_tracks3d_csv

STUDIO = ROOT / "samples" / "studio_take"


def _look_at_camera(name, size, K, centre, target):
    """An OpenCV camera at ``centre`` looking at ``target`` (world Z up), built with its own rotation."""
    Camera = ext_module("core.cameras").Camera
    z = np.asarray(target, float) - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in world -> world->camera rotation
    return Camera(name, size, np.asarray(K, float), np.zeros(5), R, -R @ np.asarray(centre, float))


def _blender_pixels(scene, cam_obj, points):
    """Pixels (u right, v down, OpenCV convention) of world points through the Blender camera."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    w = scene.render.resolution_x
    h = scene.render.resolution_y
    out = []
    for p in points:
        ndc = world_to_camera_view(scene, cam_obj, Vector(p))
        out.append((ndc.x * w, (1.0 - ndc.y) * h))
    return np.array(out)


def _cv_pixels(cam, points):
    import cv2

    rvec, _ = cv2.Rodrigues(cam.R)
    uv, _ = cv2.projectPoints(np.asarray(points, float).reshape(-1, 1, 3), rvec, cam.t, cam.K, np.zeros(5))
    return uv.reshape(-1, 2)


@pytest.mark.parametrize("size,K", [
    ((1280, 720), [[1000, 0, 660.5], [0, 1000, 350.25], [0, 0, 1]]),       # landscape, off-centre
    ((1088, 1920), [[1650, 0, 530.0], [0, 1650, 1000.0], [0, 0, 1]]),      # portrait (Pose2Sim-like)
    ((640, 480), [[520, 0, 300.0], [0, 560, 250.0], [0, 0, 1]]),           # non-square pixels
])
def test_blender_camera_projects_like_opencv(ext, rng, size, K):
    import bpy

    imp = ext_module("addon.common.cameras")
    cam = _look_at_camera("cam", size, K, np.array([0.7, -4.0, 1.4]), [0.1, 0.2, 1.0])
    scene = bpy.context.scene
    col = bpy.data.collections.new("test")
    scene.collection.children.link(col)
    obj = imp.add_camera(col, cam, "cam")
    imp.set_scene_camera(scene, obj)
    # points spread over the view, 2..6 m in front
    uv = rng.uniform([0, 0], size, (40, 2))
    depth = rng.uniform(2, 6, 40)
    xn = np.linalg.solve(cam.K, np.column_stack([uv, np.ones(40)]).T).T * depth[:, None]
    P = (xn - cam.t) @ cam.R  # camera -> world
    ref = _cv_pixels(cam, P)
    np.testing.assert_allclose(ref, uv, atol=1e-6)  # the reference itself
    got = _blender_pixels(scene, obj, P)
    np.testing.assert_allclose(got, ref, atol=0.02 * max(size) / 1000)  # < 0.04 px
    assert obj.data.lens == pytest.approx(
        (K[0][0] * 36 / size[0]) if obj.data.sensor_fit == "HORIZONTAL" else (K[1][1] * 36 / size[1]))


def test_real_calibration_cameras(ext):
    import bpy

    fmt = ext_module("core.formats")
    imp = ext_module("addon.common.cameras")
    cams = fmt.read_calibration(shared_data("multiview", "pose2sim_balancing", "Calib_qualisys.toml"))
    scene = bpy.context.scene
    col = bpy.data.collections.new("calib")
    scene.collection.children.link(col)
    # a point cloud in the capture volume (around the world origin, Z up, person height)
    rng = np.random.default_rng(3)
    P = rng.uniform([-0.5, -0.5, 0.2], [0.5, 0.5, 1.8], (30, 3))
    for cam in cams:
        obj = imp.add_camera(col, cam, cam.name)
        imp.set_scene_camera(scene, obj)
        ref = _cv_pixels(cam, P)
        inside = np.all((ref > 0) & (ref < cam.size), axis=1)
        assert inside.sum() > 10, cam.name
        np.testing.assert_allclose(_blender_pixels(scene, obj, P[inside]), ref[inside], atol=0.05)
        # the camera looks along its optical axis: -Z of the Blender camera is +z of OpenCV's
        fwd = np.array(obj.matrix_world.to_3x3()) @ [0, 0, -1]
        np.testing.assert_allclose(fwd, cam.R[2], atol=1e-6)
    assert (scene.render.resolution_x, scene.render.resolution_y) == tuple(cams[-1].size)


def test_build_capture_empties_markers_and_diagnostics(ext):
    import bpy

    imp = ext_module("addon.retarget.importer")
    cam = _look_at_camera("left", (1280, 720), [[1000, 0, 640], [0, 1000, 360], [0, 0, 1]],
                          np.array([-1.0, -4.0, 1.2]), [0, 0, 1])
    m = synthetic_motion(n_frames=40, start=11, fps=30.0)
    scene = bpy.context.scene
    res = imp.build_capture(scene, m, [cam], name="Take", report=lambda s: None)
    col = bpy.data.collections[res.collection]
    assert col.name in scene.collection.children
    assert {o.name for o in col.objects} == set(res.cameras + res.targets + res.raw + [res.diagnostics])
    assert len(res.targets) == 5 and len(res.raw) == 5 and res.frames == (11, 50)
    assert (scene.frame_start, scene.frame_end, scene.render.fps) == (11, 50, 30)
    raw = m.info["raw"]
    for i in (0, 1, 4, 6, 12, 13, 21, 25, 39):
        scene.frame_set(11 + i)
        for j in range(5):
            np.testing.assert_allclose(bpy.data.objects[res.targets[j]].matrix_world.translation, m.targets[i, j],
                                       atol=1e-5)
            k = i if np.isfinite(raw[i, j, 0]) else 4  # gap of LeftHand at 5..8: holds the last seen point
            np.testing.assert_allclose(bpy.data.objects[res.raw[j]].matrix_world.translation, raw[k, j], atol=1e-5)
        d = bpy.data.objects[res.diagnostics]
        rem, cl = m.diagnostics["removed"][i], m.diagnostics["clamped"][i]
        assert d["dropped"] == sum(1 for c in rem if c not in (0, 1))  # codes 0 kept, 1 never seen
        assert d["clamped"] == sum(1 for f in cl if f & 3)  # bits 1 reach, 2 limit (4 = ambiguity resolved)
    markers = sorted((mk.frame, mk.name) for mk in scene.timeline_markers)
    assert markers == [(16, "ER drop: LeftHand"), (23, "ER drop: RightFoot"), (31, "ER clamp: LeftArm, RightArm")]
    assert res.markers == 3


def test_import_operator_3d_tracks(ext, tmp_path, monkeypatch):
    import bpy

    m = synthetic_motion(n_frames=30)
    path = write_tracks3d_csv(tmp_path / "walk.csv", m)
    calls = fake_stages(monkeypatch, motion=m)
    assert bpy.ops.er.import_capture(filepath=str(path), import_raw=False) == {"FINISHED"}
    capture = calls["solve"][0][0]
    np.testing.assert_allclose(capture.tracks3d.points, m.targets, atol=1e-6)  # the file went through the reader
    assert calls["solve"][0][1].head_height == pytest.approx(
        ext_module("core.body").default_body(1.75).head_height)
    col = bpy.data.collections["walk"]
    assert sorted(o.name for o in col.objects) == sorted([f"walk.{e}" for e in ext_module("core.names").EFFECTORS]
                                                         + ["walk.Diagnostics"])
    s = bpy.context.scene.effector_retarget
    assert s.tracks3d_path == str(path) and s.calibration_path == ""


def test_import_operator_calibration_and_2d_tracks(ext, monkeypatch):
    import bpy

    calls = fake_stages(monkeypatch, motion=synthetic_motion(n_frames=30))
    cal, tracks = STUDIO / "calibration.toml", STUDIO / "tracks2d.csv"
    # the calibration chosen in the browser, the tracks in the side panel
    assert bpy.ops.er.import_capture(filepath=str(cal), tracks2d=str(tracks)) == {"FINISHED"}
    cap = calls["solve"][0][0]
    assert cap.cameras is not None and cap.tracks2d is not None
    names = [c.name for c in cap.cameras]
    col = bpy.data.collections["tracks2d"]
    cams = [o for o in col.objects if o.type == "CAMERA"]
    assert sorted(o.name for o in cams) == sorted(f"tracks2d.{n}" for n in names)
    assert bpy.context.scene.camera.name == f"tracks2d.{names[0]}"
    # the tracks chosen in the browser need the calibration in the side panel
    with pytest.raises(RuntimeError, match=r"the chosen file is 2-D tracks \(2-D tracks CSV\): they need a "
                                           r"calibration, set Calibration in the side panel"):
        bpy.ops.er.import_capture(filepath=str(tracks), source="TRACKS2D")
    # recognised by its content too (not read as 3-D tracks, which would say "bad header ... expected HeadX")
    bpy.context.scene.effector_retarget.calibration_path = ""
    with pytest.raises(RuntimeError, match=r"2-D tracks \(2-D tracks CSV\): they need a calibration, set Calibration"):
        bpy.ops.er.import_capture(filepath=str(tracks))
    with pytest.raises(RuntimeError, match="chosen file is a calibration: set 2-D Tracks"):
        bpy.ops.er.import_capture(filepath=str(cal))


def test_failed_import_changes_nothing(ext, tmp_path, monkeypatch):
    import bpy

    imp = ext_module("addon.retarget.importer")
    m = synthetic_motion(n_frames=30)
    path = write_tracks3d_csv(tmp_path / "walk.csv", m)
    fake_stages(monkeypatch, motion=m)

    def broken(*a, **k):
        raise ValueError("diagnostics broke")

    monkeypatch.setattr(imp, "_diagnostics", broken)
    before = scene_state()
    with pytest.raises(RuntimeError, match="diagnostics broke"):
        bpy.ops.er.import_capture(filepath=str(path))
    assert scene_state() == before


def test_import_sample_take_real_pipeline(ext):
    """The bundled sample through the real readers and pipeline (nothing faked): the target and raw empties hold
    what an independent run of the core solved, at every frame, and the imported cameras see the raw points
    where the 2-D tracks put them (to within each sample's own triangulation error)."""
    import bpy
    import cv2

    cal, tracks = STUDIO / "calibration.toml", STUDIO / "tracks2d.csv"
    assert bpy.ops.er.import_capture(filepath=str(cal), tracks2d=str(tracks), height=1.75) == {"FINISHED"}
    motion = core_solve(calibration=cal, tracks2d=tracks, body=ext_module("core.body").default_body(1.75))
    effectors = ext_module("core.names").EFFECTORS
    targets = [bpy.data.objects[f"tracks2d.{e}"] for e in effectors]
    raws = [bpy.data.objects[f"tracks2d.{e}.raw"] for e in effectors]
    scene = bpy.context.scene
    assert (scene.frame_start, scene.frame_end) == (int(motion.frames[0]), int(motion.frames[-1]))
    raw = np.asarray(motion.info["raw"])
    for i in range(0, len(motion.frames), 7):
        scene.frame_set(int(motion.frames[i]))
        for j in range(5):
            np.testing.assert_allclose(targets[j].matrix_world.translation, motion.targets[i, j], atol=2e-5)
            if np.isfinite(raw[i, j]).all():
                np.testing.assert_allclose(raws[j].matrix_world.translation, raw[i, j], atol=2e-5)
    # the cameras: each Blender camera is its aligned calibrated camera as a pinhole (OpenCV's projection of the
    # same points without the lens distortion, which Blender cameras do not have) ...
    t2 = ext_module("core.formats").read_tracks2d(str(tracks))
    s = motion.info["scale"]["factor"]
    err_px = np.asarray(motion.diagnostics["reprojection_px"])
    fi = np.searchsorted(t2.frames, motion.frames)
    checked = 0
    for cam in motion.info["cameras"]:
        obj = bpy.data.objects[f"tracks2d.{cam.name}"]
        scene.camera = obj
        ci = t2.cameras.index(cam.name)
        seen = np.isfinite(raw[..., 0]) & np.isfinite(t2.points[ci, fi, :, 0])
        P = raw[seen] * s                                   # the triangulated points in the aligned world
        rvec, _ = cv2.Rodrigues(cam.R)
        pinhole, _ = cv2.projectPoints(P.reshape(-1, 1, 3), rvec, cam.t, cam.K, np.zeros(5))
        some = np.linspace(0, len(P) - 1, 60).astype(int)
        np.testing.assert_allclose(_blender_pixels(scene, obj, P[some]), pinhole.reshape(-1, 2)[some], atol=0.05)
        # ... and with its distortion it puts the raw points on the 2-D tracks, to within the reprojection error
        # the triangulation reported for that sample (RMS over two views: each view's error is at most sqrt 2 x)
        uv, _ = cv2.projectPoints(P.reshape(-1, 1, 3), rvec, cam.t, cam.K, cam.dist)
        miss = np.linalg.norm(uv.reshape(-1, 2) - t2.points[ci, fi][seen], axis=1)
        assert np.all(miss <= np.sqrt(2.0) * err_px[seen] + 1e-3), (miss.max(), np.median(miss))
        checked += int(seen.sum())
    assert checked > 0.8 * 2 * 5 * len(motion.frames)
