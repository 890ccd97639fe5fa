# SPDX-License-Identifier: GPL-3.0-or-later
"""Stage 2: recovering a random rigid transform of a synthetic take, the keep/estimate policy, cameras."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from core.body import default_body, standing_foot_height
from core.solver.align import (Alignment, align, align_cameras, apply_alignment, estimate_alignment, is_upright,
                        rotation_to_z)
from core.cameras import Camera
from core.errors import CaptureError, InputError

ANKLE = 0.08


def walk_take(rng, fps=60.0, noise=0.005):
    """Model-frame take (Z up, facing -Y, +X left): 3 m walking forward at 1 m/s, then a 1.2 m sidestep
    to the left, facing -Y throughout. Feet alternate stance (held at ankle height 0.08 m) and swing
    (40 % of a 1 s cycle, 10 cm lift); hands swing +-0.2 m fore and aft; the head bobs 2 cm."""
    t1 = 3.0
    t = np.arange(0, 6.0, 1 / fps)

    def path(tt):
        tt = np.clip(tt, 0, t[-1])
        return np.where(tt[:, None] < t1, np.stack([0 * tt, -tt, 0 * tt], 1),
                        np.stack([0.4 * (tt - t1), -t1 + 0 * tt, 0 * tt], 1))

    P = np.zeros((t.size, 5, 3))
    for e, (side, phase) in enumerate(((+1, 0.0), (-1, 0.5))):
        cyc = (t + phase) % 1.0
        k = np.floor(t + phase)
        swing = cyc < 0.4
        s = np.clip(cyc / 0.4, 0, 1)
        prev, nxt = path(k - phase - 0.3), path(k - phase + 0.7)
        pos = np.where(swing[:, None], prev + (nxt - prev) * ((1 - np.cos(np.pi * s)) / 2)[:, None], nxt)
        pos = pos + [0.1 * side, 0, ANKLE]
        pos[:, 2] += np.where(swing, 0.1 * np.sin(np.pi * s), 0)
        P[:, 3 + e] = pos
    P[:, 0] = path(t) + [0, 0, 1.62] + 0.02 * np.sin(4 * np.pi * t)[:, None] * [0, 0, 1]
    sw = 0.2 * np.sin(2 * np.pi * t)[:, None] * [0, 1, 0]
    P[:, 1] = path(t) + [0.25, 0, 0.85] + sw
    P[:, 2] = path(t) + [-0.25, 0, 0.85] - sw
    return P + rng.normal(0, noise, P.shape)


def stand_take(rng, F=300, noise=0.003):
    """Model-frame take of a person standing still, feet 20 cm apart: floor contacts on a line only."""
    base = np.array([[0, 0, 1.62], [0.25, 0, 0.85], [-0.25, 0, 0.85], [0.1, 0, ANKLE], [-0.1, 0, ANKLE]])
    return base + rng.normal(0, noise, (F, 5, 3))


def random_rigid(seed):
    r = np.random.default_rng(seed)
    return Rotation.random(random_state=seed).as_matrix(), r.uniform(-3, 3, 3)


def recovered(alignment, Q, T):
    """The composite model -> capture -> model transform: (rotation, translation)."""
    R = alignment.rotation @ Q
    return R, alignment.rotation @ T + alignment.translation


def errors(R):
    up_err = math.degrees(math.acos(np.clip(R[2, 2], -1, 1)))
    heading = math.degrees(math.atan2(R[1, 0], R[0, 0]))
    return up_err, heading


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_recovers_a_random_rigid_transform_of_a_walk(seed, rng):
    P = walk_take(rng)
    Q, T = random_rigid(seed)
    a = estimate_alignment(P @ Q.T + T, foot_height=ANKLE)
    assert a.up_source == "floor plane" and a.facing_source == "hands and feet"
    R, t = recovered(a, Q, T)
    up_err, heading = errors(R)
    assert up_err < 1.0 and abs(heading) < 3.0
    assert abs(t[2]) < 0.01                                   # floor within 1 cm
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    A = apply_alignment(a, P @ Q.T + T)
    np.testing.assert_allclose(A, P @ R.T + t, atol=1e-9)
    assert a.floor_rms_m < 0.01 and a.n_floor_samples > 100


def test_standing_still_uses_the_feet_line_and_the_body(rng):
    P = stand_take(rng)
    Q, T = random_rigid(7)
    a = estimate_alignment(P @ Q.T + T, foot_height=ANKLE)
    assert a.up_source == "floor line + body"
    R, t = recovered(a, Q, T)
    up_err, heading = errors(R)
    assert up_err < 1.0 and abs(heading) < 3.0 and abs(t[2]) < 0.01


def test_a_raised_still_foot_does_not_lift_the_floor(rng):
    # balancing on the right foot for half the take: the still left foot 30 cm up is not floor
    P = walk_take(rng)
    P[: P.shape[0] // 2, 3, 2] += 0.3
    Q, T = random_rigid(11)
    a = estimate_alignment(P @ Q.T + T, foot_height=ANKLE)
    R, t = recovered(a, Q, T)
    assert errors(R)[0] < 1.0 and abs(t[2]) < 0.01


def test_overrides_and_foot_height_ratio(rng):
    P = walk_take(rng)
    Q, T = random_rigid(5)
    C = P @ Q.T + T
    up = Q @ [0, 0, 1.0]
    a = estimate_alignment(C, up=up, facing=Q @ [0, -1.0, 0], floor=float(up @ T) + 0.5)
    R, t = recovered(a, Q, T)
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)
    assert t[2] == pytest.approx(-0.5, abs=1e-12)             # x, y: the capture origin is not moved
    assert (a.up_source, a.facing_source, a.floor_source) == ("given", "given", "given")
    # the ratio form: with head 1.62 m over the floor and the ankles at 0.08, ratio = 0.08 / 1.62
    b = estimate_alignment(C, foot_height_ratio=ANKLE / 1.62)
    _, t = recovered(b, Q, T)
    assert abs(t[2]) < 0.015 and b.floor_source == "feet + head ratio"
    c = estimate_alignment(C, facing="keep", center=True)
    assert c.facing_source == "kept" and c.heading_deg == 0.0
    head = apply_alignment(c, C)[:, 0, :2]
    np.testing.assert_allclose(np.median(head, axis=0), 0.0, atol=1e-9)


def test_keep_mode_keeps_up_and_floor_exactly(rng):
    P = walk_take(rng)
    heading = Rotation.from_euler("z", 70, degrees=True).as_matrix()
    C = P @ heading.T + [1.0, 2.0, 0.0]                     # Z up already, actor turned by 70 degrees
    assert is_upright(C)
    a = align(C, mode="auto")
    assert a.mode == "keep" and a.up_source == "kept" and a.floor_source == "kept"
    assert "auto" in a.notes[0]
    A = apply_alignment(a, C)
    np.testing.assert_array_equal(a.rotation[2], [0, 0, 1])
    np.testing.assert_allclose(A[..., 2], C[..., 2], atol=1e-12)
    assert abs(((a.heading_deg + 70 + 180) % 360) - 180) < 3
    ident = align(C, mode="keep", facing="keep")
    np.testing.assert_allclose(ident.world_from_capture, np.eye(4), atol=1e-15)
    # a lying world goes to "estimate" in auto mode
    Q, T = random_rigid(2)
    assert not is_upright(P @ Q.T + T)
    b = align(P @ Q.T + T, mode="auto")
    assert b.mode == "estimate" and errors(recovered(b, Q, T)[0])[0] < 1.0


def test_is_upright_needs_the_floor_near_zero(rng):
    P = walk_take(rng)
    assert is_upright(P)
    assert not is_upright(P + [0, 0, 1.0])                  # the floor 1 m below the world origin
    assert not is_upright(P * [1, 1, -1])                   # upside down
    assert not is_upright(np.full((10, 5, 3), np.nan))


def test_rotation_to_z():
    for u in ([0, 0, 1.0], [0, 0, -1.0], [1.0, 2, 3], [0, 1.0, 1e-9]):
        u = np.asarray(u) / np.linalg.norm(u)
        R = rotation_to_z(u)
        np.testing.assert_allclose(R @ u, [0, 0, 1], atol=1e-12)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_cameras_keep_their_projections(rng):
    P = walk_take(rng)
    Q, T = random_rigid(9)
    C = P @ Q.T + T
    a = estimate_alignment(C, foot_height=ANKLE)
    dist = np.array([-0.2, 0.05, 0.001, -0.002, 0.01])
    cams = []
    for i, az in enumerate((0.0, 2.0, 4.0)):
        R = Rotation.from_euler("xyz", [-90 + 10 * i, az * 40, 5 * i], degrees=True).as_matrix() @ Q.T
        centre = Q @ [4 * math.cos(az), 4 * math.sin(az), 1.5] + T
        cams.append(Camera(f"c{i}", (1280, 720), np.array([[900, 0, 640], [0, 905, 360], [0, 0, 1.0]]), dist,
                           R, -R @ centre, meta={"serial": i}))
    moved = align_cameras(a, cams)
    A = apply_alignment(a, C)
    for c, m in zip(cams, moved):
        np.testing.assert_allclose(m.project(A), c.project(C), atol=1e-7, equal_nan=True)
        np.testing.assert_allclose(m.center, apply_alignment(a, c.center), atol=1e-9)
        assert m.name == c.name and m.meta == c.meta and m.dist is not None
    assert np.isfinite(cams[0].project(C)).any()


def test_apply_alignment_shapes_nan_and_inverse(rng):
    P = walk_take(rng)
    a = estimate_alignment(P, foot_height=ANKLE)
    X = rng.normal(size=(4, 6, 3))
    X[1, 2] = np.nan
    Y = apply_alignment(a, X)
    assert Y.shape == X.shape and np.isnan(Y[1, 2]).all() and np.isfinite(np.delete(Y.reshape(-1, 3), 8, 0)).all()
    back = Y.reshape(-1, 3) @ a.capture_from_world()[:3, :3].T + a.capture_from_world()[:3, 3]
    np.testing.assert_allclose(back.reshape(X.shape), X, atol=1e-12, equal_nan=True)
    assert isinstance(a, Alignment)
    d = json.loads(json.dumps(a.to_dict()))
    np.testing.assert_allclose(d["world_from_capture"], a.world_from_capture)
    assert d["mode"] == "estimate" and d["up_source"] == a.up_source


def test_validation(rng):
    P = walk_take(rng)
    with pytest.raises(InputError, match=r"points must have shape \(F, 5, 3\)"):
        estimate_alignment(P[:, :4])
    with pytest.raises(InputError, match="up must be a non-zero 3-vector"):
        estimate_alignment(P, up=(0, 0, 0))
    with pytest.raises(InputError, match="facing must be a 3-vector, 'keep' or None"):
        estimate_alignment(P, facing="north")
    with pytest.raises(InputError, match="facing is parallel to up"):
        estimate_alignment(P, up=(0, 0, 1), facing=(0, 0, 2))
    with pytest.raises(InputError, match="align mode must be"):
        align(P, mode="guess")
    with pytest.raises(InputError, match=r"foot_height_ratio must be in \[0, 0.5\)"):
        estimate_alignment(P, foot_height_ratio=0.7)
    with pytest.raises(InputError, match="last axis of 3"):
        apply_alignment(estimate_alignment(P), np.zeros((3, 2)))
    Q = P.copy()
    Q[:, 0] = np.nan
    with pytest.raises(CaptureError, match="cannot estimate the up direction"):
        estimate_alignment(Q)
    Q = P.copy()
    Q[:, 3:] = np.nan
    with pytest.raises(CaptureError, match="cannot find the floor"):
        estimate_alignment(Q, up=(0, 0, 1))


# ---------------------------------------------------------------------------------------------
# real-recording-like captures (tests/align_cases.py): a CMU Panoptic dome, a seated 4-camera take
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def cases():
    from align_cases import build

    cache = {}

    def get(name, seed=0):
        if (name, seed) not in cache:
            cache[name, seed] = build(name, seed)
        return cache[name, seed]

    return get


FOOT_RATIO = standing_foot_height(default_body(1.75)) / default_body(1.75).head_height   # as the pipeline has it


def cue(a, name):
    return next(c for c in a.up_cues if c["cue"] == name)


@pytest.mark.parametrize("name", ["panoptic seated 31", "panoptic seated 5", "panoptic seated 31 tilted"])
def test_panoptic_dome_with_a_seated_person(cases, name):
    """Panoptic's world is Y-down: auto mode used to estimate up from the seated body (20 degrees off, the
    head is over the hips and the feet are in front). The cameras now fix up and the calibration's -Y wins."""
    from align_cases import floor_error_m, up_error_deg

    c = cases(name)
    body_only = estimate_alignment(c.points, foot_height_ratio=FOOT_RATIO)
    assert up_error_deg(body_only, c) > 15.0                    # the failure, reproduced without the cameras
    assert up_error_deg(body_only, c) <= body_only.up_bound_deg  # ... and now reported as that uncertain
    a = align(c.points, foot_height_ratio=FOOT_RATIO, cameras=c.cameras)
    assert up_error_deg(a, c) < 3.0 and abs(floor_error_m(a, c)) < 0.02
    assert a.up_source == "calibration world (-Y)" and a.mode == "estimate" and a.floor_source == "feet + head ratio"
    assert a.up_angle_deg < max(2.0, a.up_bound_deg) and "-Y" in a.notes[0]
    assert cue(a, "cameras")["weight"] == 1.0 and cue(a, "body")["angle_deg"] > 15.0
    e = align(c.points, "estimate", foot_height_ratio=FOOT_RATIO, cameras=c.cameras)
    assert "cameras" in e.up_source and "calibration" not in e.up_source
    assert up_error_deg(e, c) < min(3.0, e.up_bound_deg)
    assert json.loads(json.dumps(a.to_dict()))["up_cues"][0]["cue"] == "cameras"


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_seated_four_camera_take_in_a_rotated_world(cases, seed):
    """Four cameras 1.5-2 m high rolled by up to 3 degrees, 4 px noise, the RightFoot 45 px apart in two
    views, the world an arbitrary rotation (keeping it would be wrong): up within 3 degrees and within
    the reported bound, the floor within 2 cm."""
    from align_cases import floor_error_m, up_error_deg

    c = cases("seated 4 cameras", seed)
    assert not is_upright(c.points)
    a = align(c.points, foot_height_ratio=FOOT_RATIO, cameras=c.cameras)
    err = up_error_deg(a, c)
    assert a.mode == "estimate" and a.up_source.startswith("cameras")
    assert err < 3.0 and err <= a.up_bound_deg < 10.0
    assert abs(floor_error_m(a, c)) < 0.02
    body = cue(a, "body")
    assert body["angle_deg"] > 15.0 and max(body["share"]) < 0.1        # the seated body barely counts
    assert "no standing frames" in " ".join(a.notes)


@pytest.mark.parametrize("name", ["standing 4 cameras", "standing stereo", "standing parallel pair", "walk stereo"])
@pytest.mark.parametrize("seed", [0, 1])
def test_standing_and_walking_takes_in_rotated_worlds(cases, name, seed):
    from align_cases import floor_error_m, up_error_deg

    c = cases(name, seed)
    a = align(c.points, foot_height_ratio=FOOT_RATIO, cameras=c.cameras)
    err = up_error_deg(a, c)
    assert err < 3.0 and err <= a.up_bound_deg and abs(floor_error_m(a, c)) < 0.01
    cams = cue(a, "cameras")
    if "stereo" in name or "pair" in name:
        # two cameras looking (nearly) the same way fix the sideways tilt only: the pitch comes from the
        # body when standing, from the floor plane when walking
        assert len(cams["sigma_deg"]) == 1 and cams["up"] is None
        assert ("body" if "standing" in name else "floor plane") in a.up_source
    else:
        assert len(cams["sigma_deg"]) == 2


def test_keep_and_given_report_their_disagreement_with_the_estimate(cases):
    from align_cases import up_error_deg

    c = cases("panoptic seated 5")
    k = align(c.points, "keep", cameras=c.cameras, facing="keep")
    np.testing.assert_allclose(k.world_from_capture, np.eye(4), atol=1e-15)        # keep is still the identity
    assert k.up_source == "kept" and abs(k.up_angle_deg - 90.0) < 3.0
    assert any("kept up is" in n and "check the calibration" in n for n in k.notes)
    g = align(c.points, up=c.up, cameras=c.cameras, foot_height_ratio=FOOT_RATIO)
    assert g.up_source == "given" and up_error_deg(g, c) < 1e-9 and g.up_angle_deg < 3.0
    assert not any("check the calibration" in n for n in g.notes)
    # without cameras nothing beats the seated body: the bound says so
    b = align(c.points, "estimate", foot_height_ratio=FOOT_RATIO)
    assert b.up_source.startswith("floor line + body") or b.up_source == "body"
    assert b.up_bound_deg > 15.0


def test_real_four_camera_capture_keeps_its_z_up_world():
    """Pose2Sim's balancing take (a Qualisys calibration, Z-up on the floor, the actor leaning 18 degrees
    on one leg; two of its cameras are rolled by 12 and 24 degrees): auto keeps the world with and
    without the cameras; with them the estimate lies within its bound of +Z."""
    from support import shared_data
    from test_triangulate import _load_pose2sim

    from core.data import Tracks2D
    from core.solver.triangulate import triangulate

    cams, uv, conf = _load_pose2sim(shared_data("multiview", "pose2sim_balancing"))
    idx = [18, 9, 10, 15, 16]
    tracks = Tracks2D(tuple(c.name for c in cams), np.arange(uv.shape[1]), uv[:, :, idx], conf[:, :, idx], fps=60.0)
    P = triangulate(cams, tracks).points
    for cm in (None, cams):
        a = align(P, cameras=cm)
        assert a.mode == "keep" and a.up_source == "kept"
        assert a.up_angle_deg <= a.up_bound_deg
    assert a.up_angle_deg < 5.0 and "cameras" in [c["cue"] for c in a.up_cues]
    assert sum("not used for up" in n for n in a.notes) == 2


def test_the_pipeline_aligns_with_the_cameras(cases):
    """solve() passes its calibration to align(): a Panoptic-like capture gets the dome's -Y as up, and
    MOTION's info reports the cues."""
    from align_cases import up_error_deg

    from core.solver.pipeline import Capture, solve

    c = cases("panoptic seated 5")
    m = solve(Capture(cameras=c.cameras, tracks2d=c.tracks, fps=30.0), default_body(1.75))
    info = m.info["alignment"]
    assert info["up_source"] == "calibration world (-Y)"
    a = Alignment(**{k: (np.asarray(v) if k in ("world_from_capture", "up_capture", "up_estimate") else
                         tuple(v) if isinstance(v, list) else v) for k, v in info.items()})
    assert up_error_deg(a, c) < 1e-9 and a.up_bound_deg < 10.0
    assert [q["cue"] for q in info["up_cues"]][:2] == ["cameras", "body"]
    np.testing.assert_allclose(m.targets[:, 3:, 2].mean(), standing_foot_height(default_body(1.75)), atol=0.03)
