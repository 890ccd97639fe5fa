# SPDX-License-Identifier: GPL-3.0-or-later
"""IK of the 15-DOF model against FK, a brute-force search over the limit box, and invariants."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from core.body import default_body
from core.errors import InputError
from core.solver.ik import (AMBIGUOUS_RESOLVED, LIMIT_CLAMPED, MISSING_TARGET, REACH_CLAMPED, into_range,
                     solve_ik, solve_limb)
from core.solver.kinematics import BEND_SIGN, JointLimits, forward_kinematics, limb_fk

BODY = default_body(1.75)
LIM = JointLimits.paper().table
LENGTHS = BODY.limb_lengths()


def _random_angles(rng, lim, n, margin=0.0):
    return rng.uniform(lim[:, 0] + margin, lim[:, 1] - margin, size=(n, 3))


def _end(angles, i):
    return limb_fk(angles, LENGTHS[i], BEND_SIGN[i])[1]


@pytest.mark.parametrize("i", range(4))
def test_exact_when_reachable_within_limits(rng, i):
    ang = _random_angles(rng, LIM[i], 5000)
    p = _end(ang, i)
    sol, flags = solve_limb(p, LENGTHS[i], BEND_SIGN[i], LIM[i])
    assert np.max(np.linalg.norm(_end(sol, i) - p, axis=1)) < 1e-9
    assert np.all(flags & (REACH_CLAMPED | LIMIT_CLAMPED) == 0)
    # the solution is unique away from the singular poses, so the angles come back too
    regular = (np.abs(ang[:, 2]) > 1.0) & (np.abs(np.abs(ang[:, 1]) - 90.0) > 1.0)
    np.testing.assert_allclose(sol[regular], ang[regular], atol=1e-6)


@pytest.mark.parametrize("i", range(4))
def test_limits_never_exceeded(rng, i):
    p = rng.uniform(-1.5, 1.5, size=(4000, 3)) * rng.uniform(0.0, 1.0, size=(4000, 1))
    p[:5] = 0.0                                                   # at the root itself
    p[5:10, [0, 2]] = 0.0                                         # on the forward axis
    sol, flags = solve_limb(p, LENGTHS[i], BEND_SIGN[i], LIM[i])
    assert np.all(np.isfinite(sol))
    assert np.all(sol >= LIM[i][:, 0]) and np.all(sol <= LIM[i][:, 1])
    # a narrower custom box, too
    box = np.array([[-100.0, -20.0], [-30.0, 60.0], [10.0, 120.0]]) if i in (0, 2) else \
        np.array([[200.0, 280.0], [-30.0, 60.0], [10.0, 120.0]])
    sol, flags = solve_limb(p, LENGTHS[i], BEND_SIGN[i], box)
    assert np.all(sol >= box[:, 0]) and np.all(sol <= box[:, 1])
    inside = np.all((sol > box[:, 0] + 1e-6) & (sol < box[:, 1] - 1e-6), axis=1)
    exact = np.linalg.norm(_end(sol, i) - p, axis=1) < 1e-9
    assert np.all(exact[inside & ((flags & REACH_CLAMPED) == 0)])


def _brute_force_distance(p, i, lim, step=6.0, polish=3):
    """Smallest |FK - p| over a grid on the box, then L-BFGS-B from the best grid points."""
    axes = [np.arange(lo, hi + 1e-9, step) for lo, hi in lim]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    ends = _end(grid, i)
    grid_best, polished = [], []
    for q in p:
        d = np.linalg.norm(ends - q, axis=1)
        order = np.argsort(d)[:polish * 8:8]
        best = d[order[0]]
        grid_best.append(best)
        for o in order:
            res = minimize(lambda x: np.linalg.norm(_end(x[None], i)[0] - q), grid[o], bounds=lim,
                           method="L-BFGS-B", options={"ftol": 1e-15, "gtol": 1e-12})
            best = min(best, res.fun)
        polished.append(best)
    return np.array(grid_best), np.array(polished)


@pytest.mark.parametrize("i", range(4))
def test_closest_pose_matches_brute_force(rng, i):
    # targets anywhere around the limb, most of them outside its reach or its limits
    p = rng.uniform(-1.0, 1.0, size=(16, 3)) * (LENGTHS[i].sum() * 1.2)
    sol, flags = solve_limb(p, LENGTHS[i], BEND_SIGN[i], LIM[i])
    assert np.count_nonzero(flags & LIMIT_CLAMPED) >= 5
    ours = np.linalg.norm(_end(sol, i) - p, axis=1)
    grid_best, polished = _brute_force_distance(p, i, LIM[i])
    assert np.all(ours <= grid_best + 1e-9)          # never worse than the grid search
    assert np.all(ours <= polished + 1e-3)           # and within 1 mm of the polished optimum
    assert np.median(ours - polished) < 1e-6


def test_closest_pose_custom_box(rng):
    box = np.array([[-100.0, -20.0], [-30.0, 60.0], [10.0, 120.0]])
    p = rng.uniform(-0.8, 0.8, size=(10, 3))
    for i in (0, 2):
        sol, _ = solve_limb(p, LENGTHS[i], BEND_SIGN[i], box)
        ours = np.linalg.norm(_end(sol, i) - p, axis=1)
        grid_best, polished = _brute_force_distance(p, i, box, step=5.0)
        assert np.all(ours <= grid_best + 1e-9)
        assert np.all(ours <= polished + 1e-3)


def test_out_of_reach_in_a_free_direction_is_the_straight_limb(rng):
    ang = _random_angles(rng, LIM[0], 200, margin=5.0)
    ang[:, 2] = 0.0
    direction = _end(ang, 0) / LENGTHS[0].sum()
    p = direction * LENGTHS[0].sum() * rng.uniform(1.05, 3.0, size=(200, 1))
    sol, flags = solve_limb(p, LENGTHS[0], 1.0, LIM[0])
    assert np.all(flags == REACH_CLAMPED)
    np.testing.assert_allclose(np.linalg.norm(_end(sol, 0) - p, axis=1),
                               np.linalg.norm(p, axis=1) - LENGTHS[0].sum(), atol=1e-12)
    np.testing.assert_allclose(sol[:, 2], 0.0, atol=1e-6)


def test_flags():
    L = np.array([0.3, 0.25])
    p = np.array([
        [0.3, -0.1, -0.2],        # reachable, allowed
        [2.0, 0.0, -0.5],         # too far, allowed direction
        [0.0, 0.0, 0.01],         # too near
        [-0.1, 0.0, 0.45],        # up and to the right of the left shoulder: the forbidden half
        [np.nan, 0.0, 0.0],       # missing
    ])
    _, f = solve_limb(p, L, 1.0, LIM[0])
    assert f[0] == 0
    assert f[1] == REACH_CLAMPED
    assert f[2] & REACH_CLAMPED
    assert f[3] & LIMIT_CLAMPED
    assert f[4] == MISSING_TARGET


def _hits_the_axis(i, t1, t3, lo, hi):
    """theta2 in [lo, hi] at which the limb end lies on the forward axis (a = 0), by bisection."""
    L, s = LENGTHS[i], BEND_SIGN[i]
    a = lambda t2: L[0] * np.cos(np.radians(t2)) + L[1] * np.cos(np.radians(t2 + s * t3))  # noqa: E731
    for _ in range(200):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if np.sign(a(mid)) == np.sign(a(lo)) else (lo, mid)
    return (lo + hi) / 2


def _max_jump(sol):
    return np.max(np.abs(np.diff(sol, axis=0)))


@pytest.mark.parametrize("i", [0, 1])
def test_continuity_through_the_forward_axis(i):
    # the hand passes through the line through the shoulder along the facing direction, where
    # theta1 is undefined: theta1 must stay put, not jump to atan2(0, 0)
    t1 = -45.0 if i == 0 else 225.0
    t3 = 60.0
    t2_axis = _hits_the_axis(i, t1, t3, 20.0, 80.0)
    t2 = np.sort(np.concatenate([np.linspace(20.0, 80.0, 121), [t2_axis]]))
    ang = np.stack([np.full_like(t2, t1), t2, np.full_like(t2, t3)], axis=1)
    p = _end(ang, i)
    k = np.argmin(np.hypot(p[:, 0], p[:, 2]))
    assert np.hypot(p[k, 0], p[k, 2]) < 1e-10
    sol, flags = solve_limb(p, LENGTHS[i], BEND_SIGN[i], LIM[i])
    assert np.max(np.linalg.norm(_end(sol, i) - p, axis=1)) < 1e-9
    assert flags[k] & AMBIGUOUS_RESOLVED
    assert _max_jump(sol) < 3.0
    np.testing.assert_allclose(sol, ang, atol=1e-5)


@pytest.mark.parametrize("boundary, inside", [(45.0, 25.0), (-135.0, -115.0)])
def test_continuity_along_the_theta1_boundary(boundary, inside):
    # the limb plane swings onto a limit (where theta1 and theta1 -/+ 180 are both valid), runs
    # along it while the elbow moves, and swings back: no flip to the other branch
    n = 60
    t1 = np.concatenate([np.linspace(inside, boundary, n), np.full(n, boundary), np.linspace(boundary, inside, n)])
    t2 = np.concatenate([np.full(n, 70.0), np.linspace(70.0, 80.0, n), np.full(n, 80.0)])
    t3 = np.concatenate([np.full(n, 40.0), np.linspace(40.0, 30.0, n), np.full(n, 30.0)])
    ang = np.stack([t1, t2, t3], axis=1)
    p = _end(ang, 0)
    # on the boundary both branches are exact and inside the limits (the test would be empty otherwise)
    other = boundary - 180.0 if boundary > 0 else boundary + 180.0
    assert LIM[0][0, 0] <= other <= LIM[0][0, 1]
    sol, flags = solve_limb(p, LENGTHS[0], 1.0, LIM[0])
    assert np.count_nonzero(flags & AMBIGUOUS_RESOLVED) >= n
    assert np.max(np.linalg.norm(_end(sol, 0) - p, axis=1)) < 1e-9
    assert _max_jump(sol) < 3.0
    np.testing.assert_allclose(sol, ang, atol=1e-6)


def test_previous_decides_an_ambiguous_first_frame():
    ang = np.array([[45.0, 75.0, 35.0]])
    p = _end(ang, 0)
    cands = []
    for prev in ([45.0, 75.0, 35.0], [-135.0, 90.0, 35.0]):
        sol, flags = solve_limb(p, LENGTHS[0], 1.0, LIM[0], previous=np.array(prev))
        assert flags[0] & AMBIGUOUS_RESOLVED
        assert np.linalg.norm(_end(sol, 0) - p) < 1e-9
        assert abs(sol[0, 0] - prev[0]) < 1e-6
        cands.append(sol[0])
    assert abs(cands[0][0] - cands[1][0]) == pytest.approx(180.0)


def _mirror(p):
    return p * np.array([-1.0, 1.0, 1.0])


@pytest.mark.parametrize("left, right", [(0, 1), (2, 3)])
def test_mirror_symmetry(rng, left, right):
    ang = _random_angles(rng, LIM[left], 500)
    p = np.concatenate([_end(ang, left), rng.uniform(-1.0, 1.0, size=(500, 3))])
    sl, fl = solve_limb(p, LENGTHS[left], BEND_SIGN[left], LIM[left])
    sr, fr = solve_limb(_mirror(p), LENGTHS[right], BEND_SIGN[right], LIM[right])
    np.testing.assert_array_equal(fl, fr)
    exact = fl == 0
    assert np.count_nonzero(exact) >= 500 and np.count_nonzero(fl & LIMIT_CLAMPED) > 100
    np.testing.assert_allclose(sr[exact, 0], 180.0 - sl[exact, 0], atol=1e-9)
    np.testing.assert_allclose(sr[exact, 1:], sl[exact, 1:], atol=1e-9)
    # closest poses: the same pose mirrored (compared by joint positions: where the upper arm points
    # along the forward axis with a straight limb, theta1 is free and only the positions are defined)
    ml, el = limb_fk(sl, LENGTHS[left], BEND_SIGN[left])
    mr, er = limb_fk(sr, LENGTHS[right], BEND_SIGN[right])
    np.testing.assert_allclose(_mirror(mr), ml, atol=1e-3)   # flat optima: 1e-7 m in distance, < 1 mm in pose
    np.testing.assert_allclose(_mirror(er), el, atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(er - _mirror(p), axis=1), np.linalg.norm(el - p, axis=1), atol=1e-6)
    regular = (fl == LIMIT_CLAMPED) & (np.abs(np.abs(sl[:, 1]) - 90.0) > 1.0)
    np.testing.assert_allclose(sr[regular, 0], 180.0 - sl[regular, 0], atol=1e-4)


def test_solve_ik_round_trip_and_nan(rng):
    F = 3000
    ch = np.zeros((F, 15))
    ch[:, :3] = rng.normal(scale=0.5, size=(F, 3)) + [0, 0, BODY.head_height]
    for i in range(4):
        ch[:, 3 + 3 * i: 6 + 3 * i] = _random_angles(rng, LIM[i], F)
    targets = forward_kinematics(ch, BODY)["effectors"]
    targets[10, 0] = np.nan                     # head missing: the whole frame
    targets[20, 2, 1] = np.nan                  # right hand missing: that arm
    sol, flags = solve_ik(targets, BODY)
    assert sol.shape == (F, 15) and flags.shape == (F, 4)
    assert np.all(np.isnan(sol[10]))
    assert np.all(flags[10] & MISSING_TARGET)
    assert np.all(np.isnan(sol[20, 6:9])) and flags[20, 1] == MISSING_TARGET
    assert np.all(np.isfinite(np.delete(sol[20], [6, 7, 8]))) and np.all(flags[20, [0, 2, 3]] == 0)
    good = np.ones(F, bool)
    good[[10, 20]] = False
    fk = forward_kinematics(sol[good], BODY)["effectors"]
    assert np.max(np.abs(fk - targets[good])) < 1e-9
    assert np.all(flags[good] == 0)
    np.testing.assert_array_equal(sol[good, :3], targets[good, 0])


def test_solve_ik_limits_never_exceeded_on_noisy_targets(rng):
    F = 2000
    ch = np.zeros((F, 15))
    for i in range(4):
        ch[:, 3 + 3 * i: 6 + 3 * i] = _random_angles(rng, LIM[i], F)
    targets = forward_kinematics(ch, BODY)["effectors"] + rng.normal(scale=0.1, size=(F, 5, 3))
    sol, flags = solve_ik(targets, BODY)
    for i in range(4):
        a = sol[:, 3 + 3 * i: 6 + 3 * i]
        assert np.all(a >= LIM[i][:, 0]) and np.all(a <= LIM[i][:, 1])
    assert np.any(flags & REACH_CLAMPED) and np.any(flags & LIMIT_CLAMPED)


def test_into_range():
    got = into_range(np.array([-180.0, 0.0, 179.0, 400.0, 134.0, 315.0 + 1e-13]), 135.0, 315.0)
    # in range when some theta + 360 k is; otherwise the representative nearest to the range
    np.testing.assert_allclose(got, [180.0, 360.0, 179.0, 400.0, 134.0, 315.0], atol=1e-9)


def test_validation():
    L = np.array([0.3, 0.25])
    with pytest.raises(InputError, match=r"shape \(N, 3\)"):
        solve_limb(np.zeros((4, 2)), L, 1.0, LIM[0])
    with pytest.raises(InputError, match="positive"):
        solve_limb(np.zeros((4, 3)), np.array([0.3, -1.0]), 1.0, LIM[0])
    with pytest.raises(InputError, match="bend_sign"):
        solve_limb(np.zeros((4, 3)), L, 0.5, LIM[0])
    with pytest.raises(InputError, match=r"theta3 limits must lie within \[0, 180\]"):
        solve_limb(np.zeros((4, 3)), L, 1.0, np.array([[-135, 45], [-90, 90], [-10, 180.0]]))
    with pytest.raises(InputError, match="at most 360"):
        solve_limb(np.zeros((4, 3)), L, 1.0, np.array([[-135, 245], [-90, 90], [0, 180.0]]))
    with pytest.raises(InputError, match="previous"):
        solve_limb(np.zeros((4, 3)), L, 1.0, LIM[0], previous=np.zeros(2))
    with pytest.raises(InputError, match=r"\(F, 5, 3\)"):
        solve_ik(np.zeros((3, 4, 3)), BODY)
