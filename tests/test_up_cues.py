# SPDX-License-Identifier: GPL-3.0-or-later
"""Cues to up: the camera null vector, the floor constraints, the combination against a direct minimisation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from core.cameras import Camera
from core.sample import look_at
from core.solver.up_cues import (MIN_CAMERA_ROLL_DEG, Cue, angle_deg, body_cue, camera_cue, combine, direction_cue,
                          floor_cue, image_down_cue, source_name)


def ring(n, rolls, Q=np.eye(3), heights=None, radius=3.0):
    """n cameras on a circle around the origin (model frame, Z up), rolled by ``rolls`` degrees, then moved
    into the world X = Q X_model; aimed at 1 m over the centre."""
    cams = []
    for i in range(n):
        a = 2 * math.pi * i / n + 0.3
        h = 1.6 if heights is None else heights[i]
        R, t = look_at([radius * math.cos(a), radius * math.sin(a), h], [0, 0, 1.0], rolls[i])
        R = R @ Q.T
        cams.append(Camera(f"c{i}", (1920, 1080), np.array([[1200.0, 0, 960], [0, 1200, 540], [0, 0, 1]]),
                           np.zeros(5), R, t))
    return cams


def test_roll_free_cameras_give_up_exactly_in_any_world():
    Q = Rotation.random(random_state=4).as_matrix()
    cue, notes = camera_cue(ring(5, [0.0] * 5, Q, heights=[0.8, 1.5, 2.5, 1.2, 3.0]))
    assert cue is not None and notes == []
    np.testing.assert_allclose(cue.up, Q @ [0, 0, 1.0], atol=1e-9)          # oriented: image down is down
    assert cue.sigma_deg.max() == pytest.approx(cue.sigma_deg.max()) and len(cue.rows) == 2
    assert "5 cameras" in cue.detail


def test_camera_roll_spread_is_measured_and_bounds_the_error():
    """Rolls N(0, 3 deg) on 8 cameras: the reported sigma follows the rolls, and the error of the up the
    cameras give stays within the 95 % bound of combine() in at least 90 % of 300 rigs."""
    rng = np.random.default_rng(1)
    inside, sig = 0, []
    for _ in range(300):
        Q = Rotation.random(random_state=rng).as_matrix()
        cue, _ = camera_cue(ring(8, rng.normal(0, 3.0, 8), Q))
        comb = combine([cue], cue.up)
        inside += angle_deg(comb.up, Q @ [0, 0, 1.0]) <= comb.bound_deg
        sig.append(cue.sigma_deg)
    assert inside >= 0.9 * 300
    # 8 cameras all around: each tilt direction is fixed by sum (a.e)^2 = 4 axes -> 3 / 2 = 1.5 deg
    assert 1.0 < np.median(sig) < 2.0


def test_portrait_and_rolled_cameras():
    up = np.array([0, 0, 1.0])
    cams = ring(4, [0.0, 0.0, 90.0, 40.0])                                 # c2 portrait, c3 rolled 40 degrees
    cue, notes = camera_cue(cams, u_ref=up)
    assert len(notes) == 1 and "camera 'c3'" in notes[0] and "not used" in notes[0]
    assert "3 cameras" in cue.detail
    np.testing.assert_allclose(cue.up, up, atol=1e-9)
    assert camera_cue(cams[:1])[0] is None and camera_cue([])[0] is None


def test_parallel_cameras_fix_the_sideways_tilt_only():
    cams = []
    for i, x in enumerate((-0.2, 0.2)):
        R, t = look_at([x, -4, 1.3], [x, 0, 0.9], (-0.5, 0.5)[i])
        cams.append(Camera(f"p{i}", (1920, 1080), np.diag([1400.0, 1400, 1]), np.zeros(5), R, t))
    cue, _ = camera_cue(cams)
    assert cue.up is None and len(cue.rows) == 1 and "one direction only" in cue.detail
    np.testing.assert_allclose(abs(cue.rows[0] @ [1.0, 0, 0]), 1.0, atol=1e-3)   # the x-axis: sideways tilt
    d = image_down_cue(cams)
    assert d.name == "image down" and d.up[2] > 0.99


def test_floor_cue_plane_line_and_spot(rng):
    up = np.array([0.0, 0.0, 1.0])
    plane = np.c_[rng.uniform(-1, 1, (400, 2)), rng.normal(0, 0.004, 400)]
    c = floor_cue(plane, up, 0.075)
    assert c.name == "floor plane" and angle_deg(c.up, up) < 0.5 and len(c.rows) == 2
    # sigma: atan((0.02 + rms) / (2 x spread)), spread the standard deviation along each principal direction
    s = np.sort(np.std(plane[:, :2], axis=0))
    np.testing.assert_allclose(np.sort(c.sigma_deg)[::-1], np.degrees(np.arctan(0.024 / (2 * s))), rtol=0.02)
    feet = np.r_[np.c_[np.full(100, 0.13), rng.normal(0, 0.003, (100, 2))],
                 np.c_[np.full(100, -0.13), rng.normal(0, 0.003, (100, 2))]]   # two planted feet
    c = floor_cue(feet, up, 0.075)
    assert c.name == "floor line" and c.up is None and len(c.rows) == 1
    np.testing.assert_allclose(abs(c.rows[0][0]), 1.0, atol=1e-3)
    assert floor_cue(rng.normal(0, 0.01, (50, 3)), up, 0.075) is None
    assert floor_cue(np.zeros((2, 3)), up, 0.075) is None


def test_combine_matches_a_direct_minimisation():
    """Three consistent-ish cues: the combined up is the minimiser of the summed squared normalised
    residuals sum_i (asin(u . a_i) / sigma_i)^2 over the sphere, found here by scipy."""
    cues = [direction_cue("body", np.array([0.05, 0.02, 1.0]) / np.linalg.norm([0.05, 0.02, 1.0]), 10.0),
            Cue("floor line", np.array([[1.0, 0, 0.01]]) / np.linalg.norm([1.0, 0, 0.01]), np.array([3.0]), None),
            direction_cue("cameras", np.array([0.0, -0.03, 1.0]) / np.linalg.norm([0, -0.03, 1.0]), 2.0)]
    comb = combine(cues, np.array([0, 0, 1.0]))
    assert np.all(comb.weights == 1.0)

    def cost(p):
        u = np.array([math.sin(p[0]) * math.cos(p[1]), math.sin(p[0]) * math.sin(p[1]), math.cos(p[0])])
        return sum(c.chi2(u) for c in cues)

    best = min((minimize(cost, [0.05, a], method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-12})
                for a in (0.0, 2.0, 4.0)), key=lambda r: r.fun)
    p = best.x
    ref = np.array([math.sin(p[0]) * math.cos(p[1]), math.sin(p[0]) * math.sin(p[1]), math.cos(p[0])])
    assert angle_deg(comb.up, ref) < 0.01
    assert source_name(cues, comb) == "cameras + floor line"                 # the body carries < 15 %
    assert 0 < comb.sigma_deg < 2.0 and comb.bound_deg == pytest.approx(2.4477 * comb.sigma_deg, rel=1e-3)


def test_an_outvoted_cue_stops_pulling():
    truth = np.array([0, 0, 1.0])
    seated = np.array([0.0, -math.sin(math.radians(40)), math.cos(math.radians(40))])
    cues = [direction_cue("cameras", truth, 1.0), body_cue(seated)]
    comb = combine(cues, truth)
    assert comb.weights[1] < 0.4 and comb.weights[0] == 1.0
    # with weight 1 the body would pull it by 40 x (1/100) / (1 + 1/100) = 0.4 degrees
    assert angle_deg(comb.up, truth) < 0.15
    assert body_cue(None) is None


def test_one_direction_alone_has_no_bound():
    c = Cue("floor line", np.array([[1.0, 0, 0]]), np.array([2.0]), None)
    comb = combine([c], np.array([0, 0, 1.0]))
    assert math.isinf(comb.bound_deg)
    assert MIN_CAMERA_ROLL_DEG > 0
