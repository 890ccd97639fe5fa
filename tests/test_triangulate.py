# SPDX-License-Identifier: GPL-3.0-or-later
"""Stage 1: linear triangulation against OpenCV, exact recovery, worst-view rejection, NaN semantics, real data."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from support import shared_data
from core.solver import triangulate as tri
from core.solver.options import default
from core.cameras import Camera
from core.data import Tracks2D
from core.errors import CaptureError, InputError
from core.solver.triangulate import Triangulation, triangulate, triangulate_points


def look_at(name, centre, target=(0.0, 0.0, 1.0), f=1000.0, size=(1280, 720), dist=None):
    """An OpenCV camera at ``centre`` looking at ``target`` (x right, y down, z forward), world Z up."""
    c = np.asarray(centre, float)
    z = np.asarray(target, float) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    K = np.array([[f, 0, size[0] / 2], [0, f * 1.01, size[1] / 2], [0, 0, 1.0]])
    return Camera(name, size, K, np.zeros(5) if dist is None else dist, R, -R @ c)


DIST = np.array([-0.25, 0.08, 0.001, -0.0015, -0.01])


def ring(n=4, radius=3.5, dist=None):
    """n cameras around the scene: 80 degrees apart for two, evenly spread otherwise."""
    angles = np.radians([0.0, 80.0]) if n == 2 else np.linspace(0, 2 * np.pi, n, endpoint=False)
    return [look_at(f"cam{i}", [radius * np.cos(a), radius * np.sin(a), 1.2 + 0.3 * (i % 2)],
                    dist=None if dist is None else dist * (1 + 0.1 * i))
            for i, a in enumerate(angles + 0.3)]


def points(rng, n):
    return rng.uniform([-0.7, -0.7, 0.1], [0.7, 0.7, 1.9], (n, 3))


def project_all(cams, X):
    return np.stack([c.project(X) for c in cams])


def test_matches_opencv_two_views(rng):
    cams = ring(2)
    X = points(rng, 500)
    uv = project_all(cams, X)
    P = [np.hstack([c.R, c.t[:, None]]) for c in cams]

    def cv_dlt(uv):
        xn = [c.undistort(uv[i]) for i, c in enumerate(cams)]
        h = cv2.triangulatePoints(P[0], P[1], xn[0].T.copy(), xn[1].T.copy())
        return (h[:3] / h[3]).T

    ours, err, used = triangulate_points(cams, uv, refine=0)
    np.testing.assert_allclose(ours, cv_dlt(uv), atol=1e-9)
    np.testing.assert_allclose(ours, X, atol=1e-9)
    assert used.all() and np.all(err < 1e-6)
    # with noise, OpenCV's homogeneous DLT and our inhomogeneous one minimise the same algebraic
    # error under different normalisations: they agree to O(noise^2), far below the noise itself
    noisy = uv + rng.normal(0, 0.1, uv.shape)
    ours, _, _ = triangulate_points(cams, noisy, refine=0)
    ref = cv_dlt(noisy)
    diff = np.abs(ours - ref).max()
    assert diff < 5e-6
    assert np.abs(ours - X).max() > 50 * diff


def test_exact_recovery_through_distorted_cameras(rng):
    cams = ring(4, dist=DIST)
    X = points(rng, 2000)
    uv = project_all(cams, X)
    conf = rng.uniform(0.2, 1.0, uv.shape[:2])
    Xt, err, used = triangulate_points(cams, uv, conf)
    assert np.abs(Xt - X).max() < 1e-6
    assert used.all() and np.nanmax(err) < 1e-4


def test_confidence_weighting_matches_a_per_point_weighted_least_squares(rng):
    cams = ring(3)
    X = points(rng, 40)
    uv = project_all(cams, X) + rng.normal(0, 2.0, (3, 40, 2))
    conf = rng.uniform(0.1, 1.0, (3, 40))
    ours, _, _ = triangulate_points(cams, uv, conf, refine=0, max_error_px=1e6)
    for n in range(40):                      # the naive reference: stacked rows, numpy lstsq
        rows, rhs = [], []
        for c, cam in enumerate(cams):
            x, y = cam.undistort(uv[c, n])
            P = np.hstack([cam.R, cam.t[:, None]])
            for coord, k in ((x, 0), (y, 1)):
                r = (coord * P[2] - P[k]) * conf[c, n]
                rows.append(r[:3])
                rhs.append(-r[3])
        ref = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
        np.testing.assert_allclose(ours[n], ref, atol=1e-9)
    unweighted, _, _ = triangulate_points(cams, uv, None, refine=0, max_error_px=1e6)
    assert np.abs(unweighted - ours).max() > 1e-4      # the weights do change the answer


def test_refinement_lowers_pixel_error_and_is_world_frame_invariant(rng):
    cams = ring(3, dist=DIST)
    X = points(rng, 3000)
    uv = project_all(cams, X) + rng.normal(0, 1.0, (3, 3000, 2))
    X0, e0, _ = triangulate_points(cams, uv, refine=0, max_error_px=1e6)
    X1, e1, _ = triangulate_points(cams, uv, refine=2, max_error_px=1e6)
    assert np.mean(e1) < np.mean(e0)
    # a rigid change of world frame moves the triangulated points with it
    from scipy.spatial.transform import Rotation
    Q = Rotation.from_rotvec([0.3, -1.1, 0.7]).as_matrix()
    T = np.array([5.0, -2.0, 1.0])
    moved = [Camera(c.name, c.size, c.K, c.dist, c.R @ Q.T, c.t - c.R @ Q.T @ T) for c in cams]
    X2, _, _ = triangulate_points(moved, uv, refine=2, max_error_px=1e6)
    np.testing.assert_allclose(X2, X1 @ Q.T + T, atol=1e-8)


def test_corrupted_third_view_is_dropped(rng):
    cams = ring(3, dist=DIST)
    X = points(rng, 300)
    uv = project_all(cams, X)
    bad = rng.random(300) < 0.3
    uv[1, bad] += rng.choice([-1, 1], (bad.sum(), 2)) * rng.uniform(40, 120, (bad.sum(), 2))
    Xt, err, used = triangulate_points(cams, uv, max_error_px=15.0)
    assert np.abs(Xt - X).max() < 1e-6
    np.testing.assert_array_equal(used[1], ~bad)
    assert used[[0, 2]].all()
    # without rejection the corrupted points are off by centimetres
    Xp, _, _ = triangulate_points(cams, uv, max_error_px=1e6)
    assert np.linalg.norm(Xp - X, axis=1)[bad].min() > 0.005


def test_rejection_picks_the_outlier_not_a_good_view_it_drags(rng):
    # with 4 views and one gross outlier, the all-view solution may show its largest error in a good
    # view; the leave-one-out choice still removes the outlier
    cams = ring(4, dist=DIST)
    X = points(rng, 400)
    uv = project_all(cams, X) + rng.normal(0, 0.5, (4, 400, 2))
    who = rng.integers(0, 4, 400)
    uv[who, np.arange(400)] += rng.uniform(80, 200, (400, 1)) * rng.choice([-1, 1], (400, 2))
    _, _, used = triangulate_points(cams, uv, max_error_px=8.0)
    assert np.mean(~used[who, np.arange(400)]) > 0.99
    assert np.mean(used.sum(0) == 3) > 0.97


def test_two_views_left_keep_the_point_with_its_error():
    cams = ring(2)
    X = np.array([[0.1, 0.2, 1.0]])
    uv = project_all(cams, X)
    uv[1, 0] += [0.0, 60.0]          # across the (near-horizontal) epipolar line
    Xt, err, used = triangulate_points(cams, uv, max_error_px=15.0)
    assert np.isfinite(Xt).all() and used.all()
    assert err[0] > 15.0


def test_nan_semantics():
    cams = ring(3)
    X = np.array([[0.0, 0.0, 1.0]] * 5)
    uv = project_all(cams, X)
    conf = np.ones((3, 5))
    uv[1:, 0] = np.nan                       # point 0: one view
    conf[1:, 1] = 0.0                        # point 1: one view with confidence > 0
    uv[2, 2, 0] = np.nan                     # point 2: half a NaN coordinate = not seen; two views left
    conf[0, 3] = np.nan                      # point 3: NaN confidence counts as 0
    uv[:, 4] = np.nan                        # point 4: not seen at all
    Xt, err, used = triangulate_points(cams, uv, conf)
    assert np.isnan(Xt[[0, 1, 4]]).all() and np.isnan(err[[0, 1, 4]]).all()
    assert not used[:, [0, 1, 4]].any()
    np.testing.assert_allclose(Xt[[2, 3]], X[[2, 3]], atol=1e-9)
    np.testing.assert_array_equal(used[:, 2], [True, True, False])
    np.testing.assert_array_equal(used[:, 3], [False, True, True])
    Xm, _, um = triangulate_points(cams, uv, np.where(np.isnan(conf), 0, conf), min_confidence=0.5)
    np.testing.assert_array_equal(um, used)


def test_near_parallel_rays_and_points_behind_a_camera_are_nan():
    a = look_at("a", [0.0, -3.0, 1.0])
    b = look_at("b", [0.01, -3.0, 1.0])      # 1 cm baseline at 4 m: a 0.14 degree ray angle
    c = look_at("c", [3.0, 0.0, 1.0])
    X = np.array([[0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    uv = project_all([a, b], X)
    Xt, err, used = triangulate_points([a, b], uv)
    assert np.isnan(Xt).all() and not used.any() and np.isnan(err).all()
    Xt, _, _ = triangulate_points([a, b], uv, min_angle_deg=0.05)
    np.testing.assert_allclose(Xt, X, atol=1e-6)
    # a point in front of camera a and behind camera c: c's pixel is where its (backward) line
    # through Q crosses the image, the two lines meet at Q, behind c
    Q = np.array([4.0, 0.3, 1.2])
    xc = c.R @ Q + c.t
    assert xc[2] < 0
    uv_c = (c.K @ (xc / xc[2]))[:2][None]
    Xt, _, used = triangulate_points([a, c], np.stack([a.project(Q[None]), uv_c]))
    assert np.isnan(Xt).all() and not used.any()
    Q2 = np.array([[1.0, 0.3, 1.2]])                       # control: in front of both
    Xt, _, _ = triangulate_points([a, c], np.stack([a.project(Q2), c.project(Q2)]))
    np.testing.assert_allclose(Xt, Q2, atol=1e-9)


def test_vectorised_number_of_solves_does_not_grow_with_n(rng, monkeypatch):
    calls = []
    real = tri._solve
    monkeypatch.setattr(tri, "_solve", lambda *a: calls.append(a[2].shape[1]) or real(*a))
    cams = ring(4)
    counts = []
    for n in (50, 20000):
        calls.clear()
        X = points(rng, n)
        uv = project_all(cams, X)
        uv[0, ::7] += 100.0                  # 1 in 7 points need a rejection round
        triangulate_points(cams, uv)
        counts.append(len(calls))
    assert counts[0] == counts[1] <= 2 * (1 + 4 * 2)


def test_input_validation():
    cams = ring(2)
    with pytest.raises(InputError, match=r"uv must have shape \(C=2, N, 2\)"):
        triangulate_points(cams, np.zeros((3, 4, 2)))
    with pytest.raises(InputError, match=r"confidence must have shape \(2, 4\)"):
        triangulate_points(cams, np.zeros((2, 4, 2)), np.ones((2, 5)))
    with pytest.raises(InputError, match=r"camera 'cam1'.*confidence must lie in \[0, 1\], got 1.5 at point 3"):
        triangulate_points(cams, np.zeros((2, 4, 2)), np.array([[1, 1, 1, 1], [1, 1, 1, 1.5]]))
    with pytest.raises(InputError, match="cameras\\[1\\] must be a core.cameras.Camera"):
        triangulate_points([cams[0], "b"], np.zeros((2, 1, 2)))
    with pytest.raises(InputError, match="max_error_px must be a positive"):
        triangulate_points(cams, np.zeros((2, 1, 2)), max_error_px=0)
    with pytest.raises(InputError, match="max_error_px must be a positive"):
        triangulate_points(cams, np.zeros((2, 1, 2)), max_error_px=float("nan"))
    with pytest.raises(InputError, match=r"min_confidence must be in \[0, 1\)"):
        triangulate_points(cams, np.zeros((2, 1, 2)), min_confidence=1.0)
    with pytest.raises(InputError, match=r"min_angle_deg must be in \[0, 90\)"):
        triangulate_points(cams, np.zeros((2, 1, 2)), min_angle_deg=-1)


def make_tracks(cams, X, rng, names=None):
    F = X.shape[0]
    uv = np.stack([c.project(X) for c in cams])                     # (C, F, 5, 2)
    conf = np.full(uv.shape[:3], 0.9)
    uv[0, ::10, 1] = np.nan
    conf[0, ::10, 1] = 0.0
    return Tracks2D(tuple(names or [c.name for c in cams]), np.arange(F) + 100, uv, conf, fps=60.0, source="t.csv")


def test_triangulate_tracks(rng):
    cams = ring(3, dist=DIST)
    X = rng.uniform([-0.5, -0.5, 0.1], [0.5, 0.5, 1.8], (30, 5, 3))
    tracks = make_tracks(cams[::-1], X, rng)            # track order differs from calibration order
    extra = look_at("unused", [0.0, 5.0, 2.0])
    res = triangulate(cams + [extra], tracks)
    assert isinstance(res, Triangulation)
    np.testing.assert_array_equal(res.frames, np.arange(30) + 100)
    assert res.points.shape == (30, 5, 3) and res.error.shape == (30, 5)
    assert res.views.shape == (3, 30, 5) and res.view_error.shape == (3, 30, 5)
    np.testing.assert_allclose(res.points, X, atol=1e-6)
    np.testing.assert_array_equal(res.n_views, res.views.sum(0))
    assert res.n_views[0, 1] == 2 and res.n_views[1, 1] == 3
    assert [c.name for c in res.cameras] == list(tracks.cameras)
    assert res.single_view is tracks
    assert np.isnan(res.view_error[0, ::10, 1]).all()


def test_triangulate_tracks_errors(rng):
    cams = ring(3)
    X = rng.uniform(-0.5, 0.5, (4, 5, 3)) + [0, 0, 1]
    tracks = make_tracks(cams, X, rng, names=["cam0", "camX", "cam2"])
    with pytest.raises(CaptureError, match=r"t.csv: camera\(s\) 'camX' have tracks but are not in the calibration"):
        triangulate(cams, tracks)
    one = Tracks2D(("cam0",), np.arange(4), np.zeros((1, 4, 5, 2)), np.ones((1, 4, 5)))
    with pytest.raises(CaptureError, match="at least two cameras"):
        triangulate(cams, one)
    with pytest.raises(InputError, match="tracks2d must be a core.data.Tracks2D"):
        triangulate(cams, np.zeros((3, 4, 5, 2)))


# --- real data: Pose2Sim's 4-camera balancing take ------------------------------------------------

def _load_pose2sim(root):
    """Tiny private loader (the official readers live in core/formats): cameras, uv (4, F, 25, 2), conf.

    cam01 and cam02 hold a spurious second person: the real one is the person nearest to the
    projection of the cam03 + cam04 triangulation (those two see one person)."""
    import tomllib

    cal = tomllib.loads((root / "Calib_qualisys.toml").read_text())
    cams = []
    for key in sorted(k for k in cal if k.startswith("cam_")):
        v = cal[key]
        R, _ = cv2.Rodrigues(np.array(v["rotation"], float))
        # the converter wrote distortions 64 times too small (data README)
        cams.append(Camera(v["name"], tuple(int(s) for s in v["size"]), np.array(v["matrix"]),
                           np.array(v["distortions"]) * 64, R, np.array(v["translation"])))
    people = []
    for c in range(1, 5):
        files = sorted((root / f"cam{c:02d}_json").glob("*.json"))
        people.append([[np.array(p["pose_keypoints_2d"], float).reshape(25, 3)
                        for p in json.loads(f.read_text())["people"]] for f in files])
    F = len(people[0])

    def split(k):
        uv = k[:, :2].copy()
        uv[k[:, 2] <= 0] = np.nan
        return uv, k[:, 2]

    uv = np.full((4, F, 25, 2), np.nan)
    conf = np.zeros((4, F, 25))
    for c in (2, 3):
        for f in range(F):
            uv[c, f], conf[c, f] = split(people[c][f][0])
    X, _, _ = triangulate_points(cams[2:], uv[2:].reshape(2, -1, 2), conf[2:].reshape(2, -1))
    X = X.reshape(F, 25, 3)
    for c in (0, 1):
        for f in range(F):
            pred = cams[c].project(X[f])
            best = min(people[c][f], key=lambda k: np.nanmedian(np.linalg.norm(split(k)[0] - pred, axis=1)))
            uv[c, f], conf[c, f] = split(best)
    return cams, uv, conf


@pytest.fixture(scope="module")
def pose2sim():
    return _load_pose2sim(shared_data("multiview", "pose2sim_balancing"))


def per_camera_median(cams, X, uv, used=None):
    out = []
    for c, cam in enumerate(cams):
        e = np.linalg.norm(cam.project(X) - uv[c], axis=-1)
        out.append(np.nanmedian(e if used is None else e[used[c]]))
    return np.array(out)


def test_real_capture_outlier_handling_beats_plain_dlt(pose2sim):
    cams, uv, conf = pose2sim
    C, F = uv.shape[:2]
    U, W = uv.reshape(C, -1, 2), conf.reshape(C, -1)
    Xp, _, _ = triangulate_points(cams, U, None, max_error_px=np.inf, refine=0)
    plain = per_camera_median(cams, Xp, U)
    assert np.all((plain > 8) & (plain < 21))                   # the data README: 9-19 px per camera
    for max_err, ratio in ((default("max_reprojection_px"), 0.75), (10.0, 0.5)):
        X, err, used = triangulate_points(cams, U, W, max_error_px=max_err)
        kept = used & (err <= max_err)                          # stage 3 removes the rest
        ours = per_camera_median(cams, X, U, kept)
        assert np.all(ours < ratio * plain), (max_err, ours, plain)
        assert np.mean(np.isfinite(X).all(1) & (err <= max_err)) > 0.98
        assert np.mean(used.sum(0)) > 2.4


def test_real_capture_effectors_triangulate(pose2sim):
    cams, uv, conf = pose2sim
    idx = [18, 9, 10, 15, 16]                                   # Head, LWrist, RWrist, LAnkle, RAnkle
    tracks = Tracks2D(tuple(c.name for c in cams), np.arange(uv.shape[1]), uv[:, :, idx], conf[:, :, idx], fps=60.0)
    res = triangulate(cams, tracks)
    assert np.isfinite(res.points).all()
    head, feet = res.points[:, 0], res.points[:, 3:]
    # the calibration world is Z up: the head is ~1.4-1.8 m above the ankles in every frame
    rise = head[:, 2] - feet[..., 2].min(axis=1)
    assert np.all((rise > 1.2) & (rise < 1.9))
    assert np.nanmedian(res.error) < default("max_reprojection_px")


def test_real_capture_world_is_kept_and_few_samples_are_large_errors(pose2sim):
    from core.solver.align import align, apply_alignment, is_upright
    from core.solver.outliers import remove_large_errors

    cams, uv, conf = pose2sim
    idx = [18, 9, 10, 15, 16]
    tracks = Tracks2D(tuple(c.name for c in cams), np.arange(uv.shape[1]), uv[:, :, idx], conf[:, :, idx], fps=60.0)
    res = triangulate(cams, tracks)
    # the calibration world is Z-up with the floor near z = 0 (the data README): auto keeps it
    assert is_upright(res.points)
    a = align(res.points, mode="auto")
    assert a.mode == "keep"
    np.testing.assert_array_equal(a.rotation[2], [0, 0, 1])
    P = apply_alignment(a, res.points)
    mask, reasons = remove_large_errors(res.frames, P, res.error, 60.0)
    assert 0 < mask.sum() < 0.05 * mask.size                    # a few glitches, not the motion
    assert mask[:, 3].sum() <= 2                                # the standing left foot is clean
