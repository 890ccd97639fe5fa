# SPDX-License-Identifier: GPL-3.0-or-later
"""Synthetic captures: the procedural actor, the rig, the noisy projections, the sample files, the CMU harness."""

from __future__ import annotations

import numpy as np
import pytest
from support import ROOT, shared_data

from core.body import default_body, standing_foot_height
from core.cameras import check_rig
from core.errors import InputError
from core.solver.kinematics import BEND_SIGN, JointLimits, forward_kinematics
from core.names import EFFECTORS
from core.sample import (KINDS, bump, mocap_stereo_capture, limb_ik, make_motion, project_capture, sample_capture,
                         smootherstep, stereo_rig, write_sample)

SAMPLE_DIR = ROOT / "samples" / "studio_take"


# --------------------------------------------------------------------------------- building blocks

def test_blends_are_c2_at_their_ends():
    h = 1e-5
    for f in (smootherstep, bump):
        for s0 in (0.0, 1.0):
            s = s0 + h * np.arange(-3, 4)
            y = f(s)
            d1 = np.gradient(y, h)
            d2 = np.gradient(d1, h)
            assert np.all(np.abs(d1) < 1e-6) and np.all(np.abs(d2) < 0.05), f.__name__   # smoothstep: d2 = 6
    assert smootherstep(np.array([0.5]))[0] == 0.5 and bump(np.array([0.5]))[0] == 1.0


def test_limb_ik_inverts_forward_kinematics(rng):
    body = default_body(1.75)
    ch = np.zeros((200, 15))
    lim = JointLimits.paper().table
    for i in range(4):
        lo, hi = lim[i, :, 0], lim[i, :, 1]
        ch[:, 3 + 3 * i: 6 + 3 * i] = rng.uniform(lo + [0, -80, 5], np.minimum(hi, lo + [180, 80, 170]), (200, 3))
    ch[:, 0:3] = rng.normal(size=(200, 3))
    fk = forward_kinematics(ch, body)
    for i in range(4):
        v = fk["effectors"][:, 1 + i] - fk["roots"][:, i]
        ang = limb_ik(v, body.limb_lengths()[i], BEND_SIGN[i], right=i % 2 == 1)
        ch2 = ch.copy()
        ch2[:, 3 + 3 * i: 6 + 3 * i] = ang
        np.testing.assert_allclose(forward_kinematics(ch2, body)["effectors"], fk["effectors"], atol=1e-9)


# --------------------------------------------------------------------------------- the actor

@pytest.mark.parametrize("seed", [0, 1, 2, 3, 7])
def test_motion_respects_the_joint_limits(seed):
    m = make_motion(8.0, 120, seed)
    lim = JointLimits.paper().table.reshape(12, 2)
    ang = m.meta["channels"][:, 3:]
    assert np.all(ang >= lim[:, 0] - 1e-9) and np.all(ang <= lim[:, 1] + 1e-9)
    np.testing.assert_allclose(forward_kinematics(m.meta["channels"], default_body(1.75))["effectors"], m.points)


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_respects_the_limits_and_keeps_feet_on_the_floor(kind):
    m = make_motion(9.0, 60, 5, kind=kind)   # 9 s: a second pass starts
    lim = JointLimits.paper().table.reshape(12, 2)
    ang = m.meta["channels"][:, 3:]
    assert np.all(ang >= lim[:, 0] - 1e-9) and np.all(ang <= lim[:, 1] + 1e-9)
    za = standing_foot_height(default_body(1.75))
    assert m.points[:, 3:, 2].min() >= za - 1e-9
    names = {e[0] for e in m.meta["events"]}
    assert names == ({"walk", "wave", "reach", "kick"} if kind == "mixed" else set() if kind == "idle" else {kind})


def _max_jerk(seconds, fps, seed):
    m = make_motion(seconds, fps, seed)
    dt = 1.0 / fps
    acc = np.diff(m.points, 2, axis=0) / dt ** 2
    jerk = np.diff(m.points, 3, axis=0) / dt ** 3
    return np.abs(acc).max(), np.abs(jerk).max(), np.abs(np.diff(m.meta["channels"], 3, axis=0)).max() / dt ** 3


def test_motion_is_c2_smooth():
    """Finite-difference acceleration is bounded and the third difference converges as the rate grows:
    a jump in acceleration (a C1-only blend) would make the jerk estimate grow with the frame rate (x4 here)."""
    a1, j1, c1 = _max_jerk(16.0, 240, 3)
    a4, j4, c4 = _max_jerk(16.0, 960, 3)
    assert a1 < 150.0 and a4 < 150.0                      # m/s^2 (the kick peaks near 70)
    assert abs(a4 - a1) < 0.05 * a1
    assert j4 < 1.5 * j1 and c4 < 1.5 * c1                # effector and channel jerk (incl. the 8 s pass seam)


def test_feet_are_planted_during_stance():
    m = make_motion(8.0, 120, 4)
    za = standing_foot_height(default_body(1.75))
    st = m.meta["stance"]
    feet = m.points[:, 3:]
    for k in range(2):
        s = st[:, k]
        assert 0.5 < s.mean() < 0.95
        np.testing.assert_allclose(feet[s, k, 2], za, atol=1e-9)
        # no sliding: consecutive stance frames hold the same place
        both = s[1:] & s[:-1]
        assert np.abs(np.diff(feet[:, k], axis=0)[both]).max() < 1e-9
        swings = np.count_nonzero(np.diff(s.astype(int)) == -1)
        assert swings >= 3                              # three steps for each foot (+ a kick for one)
        assert feet[~s, k, 2].max() > za + 0.05         # a swing lifts the foot


def test_programme_content():
    m = make_motion(8.0, 120, 0)
    body = default_body(1.75)
    ev = {e[0]: e[1:] for e in m.meta["events"]}
    t = m.frames / m.fps
    head_y = m.points[:, 0, 1]
    assert head_y.min() < -0.3 and abs(head_y[-1] - head_y[0]) < 0.1       # steps forward, then back
    # the reach: some arm is at its full nominal reach, elbow straight, arm pointing forward
    a, b = ev["reach"]
    w = (t >= a) & (t <= b)
    fk = forward_kinematics(m.meta["channels"], body)
    L = body.limb_lengths()[:2].sum(axis=1)
    d = np.linalg.norm(fk["effectors"][:, 1:3] - fk["roots"][:, :2], axis=-1)
    stretched = np.isclose(d[w], L, atol=1e-9, rtol=0).all(axis=0)
    assert stretched.any()
    arm = int(np.argmax(stretched))
    assert (fk["effectors"][w, 1 + arm, 1] - fk["roots"][w, arm, 1]).max() < -0.5 * L[arm]
    # the kick: fast (foot speed several m/s) and high (foot well above its stance height)
    a, b = ev["kick"]
    v = np.linalg.norm(np.diff(m.points[:, 3:], axis=0), axis=-1) * m.fps
    assert v.max() > 3.0
    assert m.points[:, 3:, 2].max() > 0.3
    # the wave: a hand above the shoulders, oscillating
    a, b = ev["wave"]
    w = (t >= a) & (t <= b)
    top = m.points[w, 1:3, 2].max(axis=0)
    assert top.max() > body.head_height + body.offsets["LeftShoulder"][2]


def test_motion_is_deterministic_per_seed():
    a, b, c = make_motion(3.0, 60, 11), make_motion(3.0, 60, 11), make_motion(3.0, 60, 12)
    # equal to round-off: numpy's SIMD loops may round the last bit differently with memory alignment
    np.testing.assert_allclose(a.points, b.points, rtol=0, atol=1e-12)
    assert np.abs(a.points - c.points).max() > 0.01
    assert a.points.shape == (180, 5, 3) and a.fps == 60.0 and a.frames[-1] == 179


@pytest.mark.parametrize("kwargs, match", [
    ({"kind": "dance"}, "kind must be one of"),
    ({"seconds": 0.0}, "seconds and fps must be positive"),
    ({"fps": float("nan")}, "seconds and fps must be positive"),
    ({"seed": -1}, "seed must be a non-negative integer"),
    ({"seed": 1.5}, "seed must be a non-negative integer"),
])
def test_make_motion_validates(kwargs, match):
    args = {"seconds": 1.0, "fps": 30.0, "seed": 0} | kwargs
    with pytest.raises(InputError, match=match):
        make_motion(**args)


# --------------------------------------------------------------------------------- the rig

def test_stereo_rig_front_converged():
    cams = stereo_rig()
    check_rig(cams)
    c = np.array([cam.center for cam in cams])
    np.testing.assert_allclose(c, [[-0.6, -4.0, 1.2], [0.6, -4.0, 1.2]], atol=1e-12)
    for cam in cams:
        np.testing.assert_allclose(cam.project(np.array([0.0, 0.0, 0.9])), cam.K[:2, 2], atol=1e-9)
        assert cam.size == (1920, 1080)
        assert np.isclose(cam.K[0, 0], 960 / np.tan(np.radians(30)))
        # up in the world is up in the image; the actor (at the origin) is in front
        assert cam.project(np.array([0.0, 0.0, 1.7]))[1] < cam.project(np.array([0.0, 0.0, 0.2]))[1]
        np.testing.assert_allclose(cam.dist, [-0.08, 0.02, 0, 0, 0])


def test_stereo_rig_many_cameras_and_jitter():
    cams = stereo_rig(4, distance=5.0, center=(1.0, 2.0, 1.0))
    check_rig(cams)
    c = np.array([cam.center for cam in cams])
    np.testing.assert_allclose(np.hypot(c[:, 0] - 1.0, c[:, 1] - 2.0), 5.0)
    az = np.sort(np.degrees(np.arctan2(c[:, 1] - 2.0, c[:, 0] - 1.0)))
    np.testing.assert_allclose(np.diff(az), 90.0)
    assert c[:2, 1].max() < 2.0                          # the first two are in front (-Y)
    j1, j2 = stereo_rig(seed=3), stereo_rig(seed=3)
    np.testing.assert_allclose(j1[0].K, j2[0].K, rtol=1e-14)
    assert not np.allclose(j1[0].K, cams[0].K)
    with pytest.raises(InputError, match="at least 2 cameras"):
        stereo_rig(1)
    with pytest.raises(InputError, match="distortion must be"):
        stereo_rig(distortion="strong")


# --------------------------------------------------------------------------------- projections

def test_noise_free_projection_equals_camera_project():
    m = make_motion(4.0, 30, 2)
    cams = stereo_rig()
    tr, truth = project_capture(cams, m, noise_px=0.0, outlier_rate=0.0, dropout_rate=0.0, n_gaps=0)
    for i, cam in enumerate(cams):
        ref = cam.project(m.points)
        assert np.all(truth["visible"][i])
        np.testing.assert_allclose(tr.points[i], ref, atol=1e-12)
    assert tr.cameras == ("cam_1", "cam_2") and tr.fps == 30.0
    np.testing.assert_array_equal(tr.frames, m.frames)
    assert tr.confidence.min() >= 0.6 and tr.confidence.max() <= 1.0


def test_points_outside_the_image_are_dropped():
    m = make_motion(1.0, 30, 0)
    pts = m.points.copy()
    pts[:, 1] += [3.0, 0.0, 0.0]                          # the left hand 3 m to the side: out of view
    m2 = type(m)(m.frames, pts, m.fps)
    tr, truth = project_capture(stereo_rig(), m2, noise_px=0.0, outlier_rate=0.0, dropout_rate=0.0, n_gaps=0)
    assert not truth["visible"][:, :, 1].any() and np.isnan(tr.points[:, :, 1]).all()
    assert np.all(tr.confidence[:, :, 1] == 0)
    assert np.isfinite(tr.points[:, :, 0]).all()


def test_error_rates_and_sizes_as_requested():
    m = make_motion(30.0, 60, 1)
    cams = stereo_rig(distance=5.0)
    tr, truth = project_capture(cams, m, noise_px=1.0, outlier_rate=0.02, outlier_px=40.0, dropout_rate=0.03,
                                n_gaps=3, gap_s=0.3, gap_camera=1, seed=9)
    vis, obs, out = truth["visible"], truth["observed"], truth["outlier"]
    assert vis.all()
    n = vis.sum()
    p_drop = truth["dropout"].sum() / n
    p_out = out.sum() / obs.sum()
    assert abs(p_drop - 0.03) < 4 * np.sqrt(0.03 * 0.97 / n)
    assert abs(p_out - 0.02) < 4 * np.sqrt(0.02 * 0.98 / obs.sum())
    err = np.linalg.norm(tr.points - truth["points"], axis=-1)
    inl = obs & ~out
    assert 0.95 < np.sqrt(np.mean(err[inl] ** 2) / 2) < 1.05            # 1 px per axis
    assert err[inl].max() < 7.0
    assert err[out].min() > 20.0 - 5.0 and err[out].max() < 40.0 + 5.0
    # gaps: three windows of 0.3 s in camera index 1, where it sees nothing
    gaps = truth["gaps"]
    assert len(gaps) == 3 and all(g[0] == 1 and g[2] == 0.3 for g in gaps)
    assert not truth["gap"][0].any()
    assert truth["gap"][1].sum() == 3 * 18 * 5
    assert not obs[truth["gap"]].any()
    # confidence does not give the outliers away
    c_in, c_out = tr.confidence[inl], tr.confidence[out]
    assert abs(c_in.mean() - c_out.mean()) < 0.05 and (c_out > 0.9).mean() > 0.15
    assert np.all(tr.confidence[~obs] == 0) and np.isnan(tr.points[~obs]).all()


def test_explicit_gaps_and_determinism():
    m = make_motion(2.0, 50, 0)
    cams = stereo_rig()
    gaps = [(0, 0.5, 0.2), (1, 1.0, 0.1, "RightFoot")]
    tr, truth = project_capture(cams, m, dropout_rate=0.0, outlier_rate=0.0, gaps=gaps, seed=4)
    assert truth["gap"][0].sum() == 10 * 5 and truth["gap"][1].sum() == 5
    assert truth["gap"][1, :, EFFECTORS.index("RightFoot")].sum() == 5
    tr2, t2b = project_capture(cams, m, dropout_rate=0.0, outlier_rate=0.0, gaps=gaps, seed=4)
    np.testing.assert_allclose(tr.points, tr2.points, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(truth["observed"], t2b["observed"])
    with pytest.raises(InputError, match="gap camera index 2 is out of range"):
        project_capture(cams, m, gaps=[(2, 0.0, 0.1)])
    with pytest.raises(InputError, match="'Nose' is not one of"):
        project_capture(cams, m, gaps=[(0, 0.0, 0.1, "Nose")])
    with pytest.raises(InputError, match="outlier_rate must be in"):
        project_capture(cams, m, outlier_rate=1.5)
    with pytest.raises(InputError, match="fps must be set"):
        project_capture(cams, type(m)(m.frames, m.points, None))


# --------------------------------------------------------------------------------- files

def test_write_sample_round_trips_through_the_readers(tmp_path):
    from core.formats.calibration import read_calibration_toml
    from core.formats.tracks2d import read_tracks2d_csv
    from core.formats.tracks3d import read_tracks3d_csv

    paths = write_sample(tmp_path / "s", seconds=3.0, fps=30, seed=2)
    assert set(paths) == {"calibration", "tracks2d", "truth3d"}
    cams, tr, truth3d, info = sample_capture(3.0, 30, 2)
    back = read_calibration_toml(paths["calibration"])
    assert [c.name for c in back] == [c.name for c in cams]
    for a, b in zip(cams, back):
        np.testing.assert_allclose(a.K, b.K, rtol=1e-12)
        np.testing.assert_allclose(a.R, b.R, atol=1e-12)
        np.testing.assert_allclose(a.t, b.t, atol=1e-12)
        np.testing.assert_allclose(a.dist, b.dist)
    t2 = read_tracks2d_csv(paths["tracks2d"], camera_names=[c.name for c in cams])
    assert t2.fps == 30.0
    np.testing.assert_array_equal(t2.frames[[0, -1]], [0, 89])
    obs = info["truth"]["observed"]
    np.testing.assert_array_equal(np.isfinite(t2.points[..., 0]), obs)
    np.testing.assert_allclose(t2.points[obs], tr.points[obs], atol=5e-4 + 1e-9)
    np.testing.assert_allclose(t2.confidence[obs], tr.confidence[obs], atol=5e-4 + 1e-9)
    header = [ln for ln in paths["truth3d"].read_text().splitlines() if not ln.startswith("#")][0]
    assert header.split(",")[:4] == ["frame", "HeadX", "HeadY", "HeadZ"] and header.endswith("RightFootZ")
    t3 = read_tracks3d_csv(paths["truth3d"])
    np.testing.assert_allclose(t3.points, truth3d.points, atol=5e-7 + 1e-12)
    assert t3.fps == 30.0 and t3.meta.get("up") == "Z"
    np.testing.assert_array_equal(t3.frames, truth3d.frames)


def test_cli_sample_writes_the_files(tmp_path, capsys):
    from core.cli import main

    assert main(["sample", "--out", str(tmp_path / "x"), "--seconds", "1", "--fps", "20", "--seed", "3",
                 "--cameras", "3"]) == 0
    assert "tracks2d:" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "x").iterdir()) == ["calibration.toml", "tracks2d.csv", "truth3d.csv"]
    # every argument took effect: the files are what the library writes for the same arguments
    write_sample(tmp_path / "ref", seconds=1.0, fps=20.0, seed=3, n_cameras=3)
    for name in ("calibration.toml", "tracks2d.csv", "truth3d.csv"):
        assert (tmp_path / "x" / name).read_bytes() == (tmp_path / "ref" / name).read_bytes(), name
    from core.formats import read_tracks2d_csv

    t2 = read_tracks2d_csv(tmp_path / "x" / "tracks2d.csv")
    assert t2.fps == 20.0 and t2.frames[-1] == 19 and len(t2.cameras) == 3
    assert main(["sample", "--out", str(tmp_path / "y"), "--cameras", "1"]) == 2
    assert "--cameras must be at least 2" in capsys.readouterr().err


def test_bundled_sample_is_what_the_generator_makes():
    """samples/studio_take was made by ``python -m core sample --out samples/studio_take`` (its README)."""
    from core.formats.calibration import read_calibration_toml
    from core.formats.tracks2d import read_tracks2d_csv

    if not SAMPLE_DIR.exists():
        pytest.skip("samples/studio_take is not generated yet")
    files = ["calibration.toml", "tracks2d.csv", "truth3d.csv", "README.md"]
    assert all((SAMPLE_DIR / f).exists() for f in files)
    assert sum((SAMPLE_DIR / f).stat().st_size for f in files) < 1_000_000
    assert "python -m core sample --out samples/studio_take" in (SAMPLE_DIR / "README.md").read_text()
    cams, tr, _, info = sample_capture(8.0, 60, 0, 2)
    back = read_calibration_toml(SAMPLE_DIR / "calibration.toml")
    for a, b in zip(cams, back):
        np.testing.assert_allclose(a.P, b.P, rtol=1e-9, atol=1e-9)
    t2 = read_tracks2d_csv(SAMPLE_DIR / "tracks2d.csv", camera_names=[c.name for c in cams])
    obs = info["truth"]["observed"]
    np.testing.assert_array_equal(np.isfinite(t2.points[..., 0]), obs)
    np.testing.assert_allclose(t2.points[obs], tr.points[obs], atol=2e-3)
    assert info["truth"]["outlier"].sum() > 0 and info["truth"]["gap"].sum() > 0


# --------------------------------------------------------------------------------- CMU harness

def test_mocap_stereo_capture_keeps_the_walk_in_view():
    path = shared_data("mocap", "cmu", "131_01.bvh")
    cams, tr, truth = mocap_stereo_capture(path, seed=1)
    check_rig(cams)
    t2 = tr.meta["truth"]
    assert t2["visible"].all()                            # the whole take is in view of both cameras
    rig = tr.meta["rig"]
    assert rig["distance"] >= 4.0
    c = np.array([cam.center for cam in cams])
    np.testing.assert_allclose(c[:, 1], rig["center"][1] - rig["distance"])
    np.testing.assert_allclose(np.linalg.norm(c[0] - c[1]), 1.2)
    assert tr.fps == 120.0 and tr.points.shape == (2, truth.points.shape[0], 5, 2)
    obs, out = t2["observed"], t2["outlier"]
    assert abs(out.sum() / obs.sum() - 0.02) < 0.01 and abs(t2["dropout"].mean() - 0.03) < 0.01
    assert len(t2["gaps"]) == 3 and {g[0] for g in t2["gaps"]} == {1}
    for i, cam in enumerate(cams):
        inl = obs[i] & ~out[i]
        err = np.linalg.norm(tr.points[i][inl] - cam.project(truth.points)[inl], axis=-1)
        assert np.median(err) < 2.0 and err.max() < 7.0
