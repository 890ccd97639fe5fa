# SPDX-License-Identifier: GPL-3.0-or-later
"""addon.rigmath without Blender: rotations against scipy, limb bases against core FK, rates against differences."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicHermiteSpline
from scipy.spatial.transform import Rotation

from addon.retarget import rigmath as rm
from core.solver.kinematics import BEND_SIGN, JointLimits, limb_fk, plane_direction


def random_rotations(rng, n):
    return Rotation.random(n, random_state=int(rng.integers(1 << 31))).as_matrix()


def bone_matrix(head, direction, roll_vec):
    """A rigid bone matrix: Y along the bone, X from a roll reference vector (Blender's bone convention)."""
    y = direction / np.linalg.norm(direction)
    x = roll_vec - np.dot(roll_vec, y) * y
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, :3] = np.stack([x, y, np.cross(x, y)], axis=1)
    m[:3, 3] = head
    return m


def test_quaternion_matches_scipy_and_round_trips(rng):
    r = random_rotations(rng, 500)
    q = rm.quat_from_matrix(r)
    ref = Rotation.from_matrix(r).as_quat()[:, [3, 0, 1, 2]]
    ref *= np.sign(ref[:, :1])
    np.testing.assert_allclose(q, ref, atol=1e-12)
    np.testing.assert_allclose(rm.quat_to_matrix(3.7 * q), r, atol=1e-12)  # normalised like Blender


@pytest.mark.parametrize("order", rm.EULER_ORDERS)
def test_euler_matches_scipy_both_solutions(rng, order):
    ang = rng.uniform(-3, 3, (200, 3))
    ang[:, "XYZ".index(order[1])] = rng.uniform(-1.5, 1.5, 200)   # keep the middle angle off gimbal lock
    r = rm.euler_to_matrix(ang, order)
    ref = Rotation.from_euler(order.lower(), ang[:, ["XYZ".index(c) for c in order]]).as_matrix()
    np.testing.assert_allclose(r, ref, atol=1e-12)
    e1, e2 = rm.euler_from_matrix(r, order)
    np.testing.assert_allclose(rm.euler_to_matrix(e1, order), r, atol=1e-10)
    np.testing.assert_allclose(rm.euler_to_matrix(e2, order), r, atol=1e-10)
    np.testing.assert_allclose(np.cos(e1 - ang), 1.0, atol=1e-10)


def _smooth_path(rng, n=400):
    t = np.linspace(0, 40, n)
    f = rng.uniform(0.05, 0.2, (3, 3))
    p = rng.uniform(0, 6, (3, 3))
    ang = np.stack([1.2 * np.sin(f[i, 0] * t + p[i, 0]) + 0.6 * np.sin(f[i, 1] * t + p[i, 1]) for i in range(3)], -1)
    r = rm.euler_to_matrix(ang, "XYZ") @ random_rotations(rng, 1)[0]
    return t, r


def _omega_numeric(t, r):
    dr = np.gradient(r, t, axis=0, edge_order=2)
    wx = np.einsum("nij,nkj->nik", dr, r)
    return np.stack([wx[:, 2, 1], wx[:, 0, 2], wx[:, 1, 0]], -1)


@pytest.mark.parametrize("order", ["XYZ", "ZXY", "YZX", "XZY"])
def test_euler_rates_and_continuity(rng, order):
    t, r = _smooth_path(rng)
    w = _omega_numeric(t, r)
    e, de = rm.continuous_euler(r, w, t, order)
    assert np.max(np.abs(np.diff(e, axis=0))) < 0.5            # no 2 pi jumps, no solution flips
    np.testing.assert_allclose(rm.euler_to_matrix(e, order), r, atol=1e-9)
    num = np.gradient(e, t, axis=0, edge_order=2)
    np.testing.assert_allclose(de[5:-5], num[5:-5], atol=2e-3)


def test_quaternion_rate_and_hemisphere(rng):
    t, r = _smooth_path(rng)
    w = _omega_numeric(t, r)
    q = rm.quat_from_matrix(r)
    q, dq = rm.continuous_quaternions(q, rm.quat_rate(q, w))
    assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0)
    num = np.gradient(q, t, axis=0, edge_order=2)
    np.testing.assert_allclose(dq[5:-5], num[5:-5], atol=2e-3)


def test_hermite_matches_scipy_and_bezier_handles(rng):
    tk = np.cumsum(rng.uniform(3, 10, 12))
    vk, mk = rng.normal(size=12), rng.normal(size=12)
    t = np.linspace(tk[0], tk[-1], 777)
    np.testing.assert_allclose(rm.hermite_eval(tk, vk, mk, t), CubicHermiteSpline(tk, vk, mk)(t), atol=1e-12)
    # the Bezier segment with the handles evaluates to the same cubic (its x is linear in the parameter)
    left, right = rm.bezier_handles(tk, vk, mk)
    s = rng.uniform(0, 1, 50)
    j = 4
    p0, p1, p2, p3 = np.array([tk[j], vk[j]]), right[j], left[j + 1], np.array([tk[j + 1], vk[j + 1]])
    b = ((1 - s) ** 3)[:, None] * p0 + (3 * s * (1 - s) ** 2)[:, None] * p1 + \
        (3 * s * s * (1 - s))[:, None] * p2 + (s ** 3)[:, None] * p3
    np.testing.assert_allclose(b[:, 0], tk[j] + s * (tk[j + 1] - tk[j]), atol=1e-12)
    np.testing.assert_allclose(b[:, 1], rm.hermite_eval(tk, vk, mk, b[:, 0]), atol=1e-12)


def _limb(rng, limb, rest, g, planar=True, lengths=(0.31, 0.27)):
    s = BEND_SIGN[limb]
    root = rng.normal(size=3)
    mid = root + lengths[0] * g @ plane_direction(rest[0], rest[1])
    end = mid + lengths[1] * g @ plane_direction(rest[0], rest[1] + s * rest[2])
    if not planar:
        end = mid + lengths[1] * rm.min_rotation(np.array([1.0, 0, 0]), np.array([0.96, 0.28, 0.0])) @ \
            ((end - mid) / lengths[1])
    rp = bone_matrix(root, mid - root, rng.normal(size=3))
    rd = bone_matrix(mid, end - mid, rng.normal(size=3))
    return rm.LimbRest(rp, rd, root, mid, end, s), root, np.array(lengths)


@pytest.mark.parametrize("limb", range(4))
@pytest.mark.parametrize("planar", [True, False])
def test_limb_basis_reproduces_core_fk(rng, limb, planar):
    g = random_rotations(rng, 1)[0]
    tab = JointLimits.paper().table[limb]
    rest = rng.uniform(tab[:, 0], tab[:, 1])
    lr, root, lengths = _limb(rng, limb, rest, g, planar)
    solver = rm.LimbSolver(lr, g)
    if planar:
        np.testing.assert_allclose(np.cos(np.radians(solver.rest_angles - rest)), 1.0, atol=1e-12)
        bp, bd, _, _ = solver.basis(solver.rest_angles[None])
        np.testing.assert_allclose(bp[0], np.eye(3), atol=1e-12)
        np.testing.assert_allclose(bd[0], np.eye(3), atol=1e-12)
    else:
        assert abs(solver.out_of_plane) > 1.0
    ang = rng.uniform(tab[:, 0], tab[:, 1], (300, 3))
    delta = rng.normal(size=(300, 3))
    bp, bd, _, _ = solver.basis(ang)
    for b in (bp, bd):
        np.testing.assert_allclose(b @ np.swapaxes(b, 1, 2), np.broadcast_to(np.eye(3), b.shape), atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(b), 1.0, atol=1e-12)
    mid, end = solver.positions(bp, bd, delta)
    m_ref, e_ref = limb_fk(ang, lengths, BEND_SIGN[limb])
    np.testing.assert_allclose(mid, root + delta + m_ref @ g.T, atol=1e-12)
    np.testing.assert_allclose(end, root + delta + e_ref @ g.T, atol=1e-12)


def test_limb_angular_velocity_matches_difference(rng):
    g = random_rotations(rng, 1)[0]
    lr, _, _ = _limb(rng, 0, np.array([-40.0, 10.0, 20.0]), g)
    solver = rm.LimbSolver(lr, g)
    t = np.linspace(0, 30, 301)
    ang = np.stack([-40 + 30 * np.sin(0.1 * t), 20 * np.cos(0.13 * t), 60 + 50 * np.sin(0.07 * t)], -1)
    rates = np.gradient(ang, t, axis=0, edge_order=2)
    bp, bd, wp, wd = solver.basis(ang, rates)
    np.testing.assert_allclose(wp[3:-3], _omega_numeric(t, bp)[3:-3], atol=1e-4)
    np.testing.assert_allclose(wd[3:-3], _omega_numeric(t, bd)[3:-3], atol=1e-4)


def test_root_location_round_trip_and_frames(rng):
    m = np.eye(4)
    m[:3, :3] = random_rotations(rng, 1)[0]
    par = np.eye(4)
    par[:3, :3] = random_rotations(rng, 1)[0]
    d = rng.normal(size=(20, 3))
    for rr, frame in ((rm.RootRest(m, par, True), m[:3, :3]), (rm.RootRest(m, par, False), par[:3, :3]),
                      (rm.RootRest(m, None, False), np.eye(3))):
        loc = rr.location(d)
        np.testing.assert_allclose(loc @ frame.T, d, atol=1e-12)
        np.testing.assert_allclose(rr.delta(loc), d, atol=1e-12)


def test_model_frame_maps_and_validates(rng):
    lin = random_rotations(rng, 1)[0] * 0.01
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = lin, [1.0, 2.0, 3.0]
    w = random_rotations(rng, 1)[0]
    f = rm.ModelFrame(m, w, np.zeros(3))
    p = rng.normal(size=(7, 3))
    np.testing.assert_allclose(f.armature_to_world(f.world_to_armature(p)), p, atol=1e-12)
    np.testing.assert_allclose(f.model_to_armature, (lin.T / 0.01) @ w, atol=1e-9)  # polar(L^-1 W), L = 0.01 Q
    assert abs(f.scale_anisotropy) < 1e-9
    with pytest.raises(rm.RigMathError, match="must be a rotation"):
        rm.ModelFrame(m, 2 * w, np.zeros(3))
    with pytest.raises(rm.RigMathError, match="singular"):
        rm.ModelFrame(np.diag([1.0, 0.0, 1.0, 1.0]), w, np.zeros(3))
    with pytest.raises(rm.RigMathError, match="Euler order"):
        rm.euler_to_matrix(np.zeros(3), "XXY")


def test_zero_length_segment_is_rejected(rng):
    g = np.eye(3)
    lr, _, _ = _limb(rng, 0, np.array([0.0, 0.0, 0.0]), g)
    bad = rm.LimbRest(lr.proximal, lr.distal, lr.root, lr.root, lr.end, 1.0)
    with pytest.raises(rm.RigMathError, match="zero length"):
        rm.LimbSolver(bad, g, "LeftArm")
