# SPDX-License-Identifier: GPL-3.0-or-later
"""Bone-local pose channels from the 15 model channels: the rotation algebra of the retarget (bpy-free, numpy only).

Frames (docs/retarget.md)
-------------------------
* model: Z up, facing -Y, +X = the character's left (core.solver.kinematics).
* world: ``p_world = origin + W p_model`` with ``W = model_to_world`` (a rotation; metres = world units).
* armature: ``p_world = L p_arm + o`` with ``(L, o)`` the armature object's world matrix (rotation and scale,
  possibly non-uniform). The model-to-armature rotation is ``G = polar(L^-1 W)`` (exact when ``L`` is a
  similarity; a non-uniform scale cannot be matched by bone rotations at all and is reported by the caller).

A limb's proximal segment points along ``A(t1, t2) e_x`` in the model with ``A(t1, phi) = Ry(-t1) Rz(-phi)``
(``A e_x = d(t1, phi)`` of core.solver.kinematics); the distal along ``A(t1, t2 + s t3) e_x`` (s = +1 arms, -1 legs).
In armature space the proximal bone turns about its head by ``Dp = G A(t1, t2) A_r^T G^T`` relative to rest
(``A_r`` its rest frame) and the distal bone by ``Dd = G A(t1, t2 + s t3) B_r^T G^T``. With Blender's pose rule
``P_b = P_parent R_parent^-1 R_b B_b`` (``R`` = rest ``matrix_local``, ``B`` = ``matrix_basis``) and the trunk
only translating, the bases are

    B_p = R_p^T Dp R_p                = Cp  A(t1, t2)  Dp'^T,   Cp = R_p^T G,      Dp' = R_p^T G A_r
    B_d = R_d^T Dp^T Dd R_d           = Cd  Rz(-s t3)  Dd'^T,   Cd = R_d^T G A_r,  Dd' = R_d^T G B_r

(``A(t1, t2)^T A(t1, t2 + s t3) = Rz(-s t3)``: the distal basis depends on t3 only, a hinge). Their space-frame
angular velocities (``dB/dt = [w]x B``) follow by the chain rule: ``w_p = Cp (a' e_y + b' Ry(a) e_z)`` with
``a = -t1, b = -t2`` and ``w_d = Cd (c' e_z)`` with ``c = -s t3`` (radians per frame). Quaternion and Euler
channels and their time derivatives come from ``(B, w)`` in closed form (no finite differences).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_AXIS = {"X": 0, "Y": 1, "Z": 2}


class RigMathError(ValueError):
    """Rest geometry the retarget cannot use (zero-length segment, degenerate frame)."""


# -- elementary rotations --------------------------------------------------------------------------

def rot_axis(axis: int, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices about coordinate axis ``axis`` (0, 1, 2) by ``angle`` radians, shape (..., 3, 3)."""
    a = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    m = np.zeros(a.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m[..., axis, axis] = 1.0
    m[..., i, i] = c
    m[..., j, j] = c
    m[..., i, j] = -s
    m[..., j, i] = s
    return m


def canonical_rotation(theta1: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``A(theta1, phi) = Ry(-theta1) Rz(-phi)``, degrees in, shape (..., 3, 3); ``A e_x = d(theta1, phi)``."""
    return rot_axis(1, -np.radians(theta1)) @ rot_axis(2, -np.radians(phi))


def skew(w: np.ndarray) -> np.ndarray:
    w = np.asarray(w, dtype=np.float64)
    m = np.zeros(w.shape[:-1] + (3, 3))
    m[..., 0, 1], m[..., 0, 2], m[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    m[..., 1, 0], m[..., 2, 0], m[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return m


def polar_rotation(m: np.ndarray) -> np.ndarray:
    """The rotation nearest to ``m`` (orthogonal polar factor, det +1), shape (3, 3)."""
    u, _, vt = np.linalg.svd(np.asarray(m, dtype=np.float64))
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    return r


def min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` to unit vector ``b`` (shape (3, 3)); a, b not opposite."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1 + 1e-12:
        raise RigMathError("opposite directions have no unique smallest rotation")
    k = skew(v)
    return np.eye(3) + k + k @ k / (1.0 + c)


# -- quaternions (w, x, y, z) and Euler angles (Blender's conventions) ------------------------------

def quat_from_matrix(r: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) of rotation matrices, shape (..., 3, 3) -> (..., 4), w >= 0 (Shepperd)."""
    r = np.asarray(r, dtype=np.float64)
    tr = np.trace(r, axis1=-2, axis2=-1)
    cand = np.stack([tr, r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]], axis=-1)
    best = np.argmax(cand, axis=-1)
    q = np.empty(r.shape[:-2] + (4,))
    # the component with the largest magnitude is computed from the diagonal, the others from off-diagonals
    w = 1 + tr
    x = 1 + 2 * r[..., 0, 0] - tr
    y = 1 + 2 * r[..., 1, 1] - tr
    z = 1 + 2 * r[..., 2, 2] - tr
    zy, yz = r[..., 2, 1], r[..., 1, 2]
    xz, zx = r[..., 0, 2], r[..., 2, 0]
    yx, xy = r[..., 1, 0], r[..., 0, 1]
    rows = [
        np.stack([w, zy - yz, xz - zx, yx - xy], axis=-1),
        np.stack([zy - yz, x, xy + yx, xz + zx], axis=-1),
        np.stack([xz - zx, xy + yx, y, yz + zy], axis=-1),
        np.stack([yx - xy, xz + zx, yz + zy, z], axis=-1),
    ]
    for k in range(4):
        sel = best == k
        if np.any(sel):
            v = rows[k][sel]
            q[sel] = v / np.linalg.norm(v, axis=-1, keepdims=True)
    q *= np.where(q[..., :1] < 0, -1.0, 1.0)
    return q


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of quaternions (w, x, y, z), normalised first as Blender does, (..., 4) -> (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


def quat_rate(q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``dq/dt = 1/2 (0, w) q`` for space-frame angular velocity ``w`` (..., 3); q (..., 4) -> (..., 4)."""
    q0, qv = q[..., :1], q[..., 1:]
    return 0.5 * np.concatenate([-np.sum(w * qv, axis=-1, keepdims=True), q0 * w + np.cross(w, qv)], axis=-1)


def _order(order: str) -> tuple[int, int, int, float]:
    if order not in EULER_ORDERS:
        raise RigMathError(f"unknown Euler order '{order}' (one of {', '.join(EULER_ORDERS)})")
    i, j, k = (_AXIS[c] for c in order)
    parity = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    return i, j, k, parity


def euler_to_matrix(e: np.ndarray, order: str) -> np.ndarray:
    """Blender Euler (x, y, z components, radians) to matrices: order 'XYZ' is ``Rz(z) Ry(y) Rx(x)``."""
    e = np.asarray(e, dtype=np.float64)
    i, j, k, _ = _order(order)
    return rot_axis(k, e[..., k]) @ rot_axis(j, e[..., j]) @ rot_axis(i, e[..., i])


def euler_from_matrix(r: np.ndarray, order: str) -> tuple[np.ndarray, np.ndarray]:
    """Both Euler solutions of rotation matrices, each (..., 3) in (x, y, z) component order, radians.

    The first has its middle angle in [-90, 90] degrees; the second is ``(a + pi, pi - b, c + pi)`` in terms of
    (first, middle, last) axis angles. Near gimbal lock the split between first and last is arbitrary.
    """
    r = np.asarray(r, dtype=np.float64)
    i, j, k, par = _order(order)
    b = np.arctan2(-par * r[..., k, i], np.hypot(r[..., i, i], r[..., j, i]))
    a = np.arctan2(par * r[..., k, j], r[..., k, k])
    c = np.arctan2(par * r[..., j, i], r[..., i, i])
    e1 = np.empty(r.shape[:-2] + (3,))
    e1[..., i], e1[..., j], e1[..., k] = a, b, c
    e2 = np.empty_like(e1)
    e2[..., i], e2[..., j], e2[..., k] = a + np.pi, np.pi - b, c + np.pi
    return e1, e2


def euler_rate(e: np.ndarray, w: np.ndarray, order: str) -> np.ndarray:
    """Euler angle rates from space-frame angular velocity ``w``: solve ``w = J(e) de/dt`` (..., 3).

    ``R = R_k(c) R_j(b) R_i(a)`` gives ``w = c' e_k + b' R_k e_j + a' R_k R_j e_i``. At gimbal lock J is
    singular; a least-squares rate is returned there (the caller's deviation check catches the consequence).
    """
    i, j, k, _ = _order(order)
    e = np.asarray(e, dtype=np.float64)
    rk = rot_axis(k, e[..., k])
    rkj = rk @ rot_axis(j, e[..., j])
    jac = np.zeros(e.shape[:-1] + (3, 3))
    jac[..., :, i] = rkj[..., :, i]
    jac[..., :, j] = rk[..., :, j]
    jac[..., k, k] = 1.0
    det = np.linalg.det(jac)
    out = np.empty_like(e)
    ok = np.abs(det) > 1e-9
    out[ok] = np.linalg.solve(jac[ok], w[ok][..., None])[..., 0]
    if np.any(~ok):
        out[~ok] = np.einsum("nij,nj->ni", np.linalg.pinv(jac[~ok]), w[~ok])
    return out


def continuous_quaternions(q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flip signs (q and -q are one rotation) so consecutive quaternions along axis 0 lie in one hemisphere."""
    q = np.array(q, dtype=np.float64)
    dq = np.array(dq, dtype=np.float64)
    if len(q) == 0:
        return q, dq
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    sign = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
    if q[0, 0] < 0:
        sign = -sign
    return q * sign[:, None], dq * sign[:, None]


def continuous_euler(r: np.ndarray, w: np.ndarray, times: np.ndarray, order: str) -> tuple[np.ndarray, np.ndarray]:
    """Compatible Euler angles and rates along a time series of rotations (axis 0).

    At each time the two Euler solutions, each shifted by whole turns per component, are compared with the
    trapezoid prediction ``e_prev + (t - t_prev) (de_prev + de) / 2`` (``de`` the candidate's own rate) and the
    nearest is kept: no 360 degree jumps and no flip between the two solutions. The first sample takes the solution nearest to zero (the rest pose).

    Returns
    -------
    e, de : arrays, shape (n, 3), radians and radians per frame
    """
    e1, e2 = euler_from_matrix(r, order)
    w = np.asarray(w, dtype=np.float64)
    r1, r2 = euler_rate(e1, w, order), euler_rate(e2, w, order)   # whole turns do not change the rates
    n = len(e1)
    two_pi = 2 * math.pi
    tt = np.asarray(times, dtype=np.float64).tolist()
    c1s, c2s, d1s, d2s = e1.tolist(), e2.tolist(), r1.tolist(), r2.tolist()
    out, dout = [], []
    for t in range(n):   # scalar Python: the choice is sequential and this is 10x faster than small arrays
        a, b = c1s[t], c2s[t]
        if t == 0:
            a = [(x + math.pi) % two_pi - math.pi for x in a]
            b = [(x + math.pi) % two_pi - math.pi for x in b]
            da, db = max(map(abs, a)), max(map(abs, b))
        else:   # trapezoid prediction from the previous key with each candidate's own rate
            h2 = 0.5 * (tt[t] - tt[t - 1])
            pa = [p + h2 * (q + r) for p, q, r in zip(out[-1], dout[-1], d1s[t])]
            pb = [p + h2 * (q + r) for p, q, r in zip(out[-1], dout[-1], d2s[t])]
            a = [x + two_pi * round((p - x) / two_pi) for x, p in zip(a, pa)]
            b = [x + two_pi * round((p - x) / two_pi) for x, p in zip(b, pb)]
            da = max(abs(x - p) for x, p in zip(a, pa))
            db = max(abs(x - p) for x, p in zip(b, pb))
        if da <= db:
            out.append(a)
            dout.append(d1s[t])
        else:
            out.append(b)
            dout.append(d2s[t])
    return np.array(out, dtype=np.float64).reshape(n, 3), np.array(dout, dtype=np.float64).reshape(n, 3)


# -- cubic Hermite = Blender Bezier with handles at t +- h/3 ----------------------------------------

def hermite_eval(tk: np.ndarray, vk: np.ndarray, mk: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Piecewise cubic Hermite through keys ``(tk, vk)`` with slopes ``mk``; clamped to constant outside.

    ``vk``, ``mk`` : shape (n, ...) ; returns shape (len(t), ...). This is what a Bezier F-curve evaluates to
    when each key's handles sit at ``t -+ h/3`` with values ``v -+ h/3 * m`` (h = the adjacent interval).
    """
    tk = np.asarray(tk, dtype=np.float64)
    t = np.clip(np.asarray(t, dtype=np.float64), tk[0], tk[-1])
    i = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(tk) - 2)
    h = tk[i + 1] - tk[i]
    s = (t - tk[i]) / h
    shape = (-1,) + (1,) * (np.ndim(vk) - 1)
    s, h = s.reshape(shape), h.reshape(shape)
    h00 = (1 + 2 * s) * (1 - s) ** 2
    h10 = s * (1 - s) ** 2
    h01 = s * s * (3 - 2 * s)
    h11 = s * s * (s - 1)
    return h00 * vk[i] + h10 * h * mk[i] + h01 * vk[i + 1] + h11 * h * mk[i + 1]


def bezier_handles(tk: np.ndarray, vk: np.ndarray, mk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Left and right handle points (n, 2) for keys ``tk`` (n,), values ``vk`` (n,), slopes ``mk`` (n,).

    Handle x at ``t -+ h/3`` with h the interval to the previous / next key (the first key's left and the
    last key's right handle mirror the inner interval); y = ``v -+ h/3 * m``.
    """
    tk = np.asarray(tk, dtype=np.float64)
    if len(tk) == 1:
        hl = hr = np.ones(1)
    else:
        d = np.diff(tk)
        hl = np.concatenate([d[:1], d]) / 3.0
        hr = np.concatenate([d, d[-1:]]) / 3.0
    left = np.stack([tk - hl, vk - hl * mk], axis=-1)
    right = np.stack([tk + hr, vk + hr * mk], axis=-1)
    return left, right


# -- the frames ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ModelFrame:
    """How model coordinates land in the armature's space.

    Attributes
    ----------
    object_matrix : array (4, 4), the armature object's world matrix (any rotation and scale)
    model_to_world : array (3, 3), rotation W
    origin : array (3,), world position of the model origin (metres)
    """

    object_matrix: np.ndarray
    model_to_world: np.ndarray
    origin: np.ndarray

    def __post_init__(self) -> None:
        m = np.asarray(self.object_matrix, dtype=np.float64)
        w = np.asarray(self.model_to_world, dtype=np.float64)
        o = np.asarray(self.origin, dtype=np.float64)
        if m.shape != (4, 4) or w.shape != (3, 3) or o.shape != (3,):
            raise RigMathError("object_matrix must be (4, 4), model_to_world (3, 3), origin (3,)")
        if not np.allclose(w.T @ w, np.eye(3), atol=1e-6) or np.linalg.det(w) < 0:
            raise RigMathError("model_to_world must be a rotation (orthonormal, det +1)")
        if abs(np.linalg.det(m[:3, :3])) < 1e-12:
            raise RigMathError("the armature object's world matrix is singular (zero scale)")
        object.__setattr__(self, "object_matrix", m)
        object.__setattr__(self, "model_to_world", w)
        object.__setattr__(self, "origin", o)

    @property
    def linear(self) -> np.ndarray:
        return self.object_matrix[:3, :3]

    @property
    def model_to_armature(self) -> np.ndarray:
        """G, the rotation taking model directions to armature-space directions, (3, 3)."""
        return polar_rotation(np.linalg.solve(self.linear, self.model_to_world))

    @property
    def scale_anisotropy(self) -> float:
        """max/min singular value of the object's linear part minus 1 (0 for a similarity)."""
        sv = np.linalg.svd(self.linear, compute_uv=False)
        return float(sv[0] / sv[-1] - 1.0)

    def world_to_armature(self, p: np.ndarray) -> np.ndarray:
        """Points (..., 3) world -> armature space."""
        p = np.asarray(p, dtype=np.float64)
        return np.linalg.solve(self.linear, (p - self.object_matrix[:3, 3]).reshape(-1, 3).T).T.reshape(p.shape)

    def armature_to_world(self, p: np.ndarray) -> np.ndarray:
        return np.asarray(p, dtype=np.float64) @ self.linear.T + self.object_matrix[:3, 3]

    def model_to_world_points(self, p: np.ndarray) -> np.ndarray:
        return np.asarray(p, dtype=np.float64) @ self.model_to_world.T + self.origin

    def world_vector_to_armature(self, v: np.ndarray) -> np.ndarray:
        v = np.asarray(v, dtype=np.float64)
        return np.linalg.solve(self.linear, v.reshape(-1, 3).T).T.reshape(v.shape)


def rest_angles(v1: np.ndarray, v2: np.ndarray, bend_sign: float) -> tuple[float, float, float, float]:
    """The model angles of a rest limb from its unit segment directions in the model frame.

    Returns
    -------
    theta1, theta2, theta3 : degrees; theta2 in [-90, 90]
    out_of_plane : degrees, the distal segment's angle out of the plane (u(theta1), e_y) (0 for a planar limb)
    """
    t2 = np.degrees(np.arcsin(np.clip(-v1[1], -1.0, 1.0)))
    if np.hypot(v1[0], v1[2]) > 1e-9:
        t1 = np.degrees(np.arctan2(v1[2], v1[0]))
    elif np.hypot(v2[0], v2[2]) > 1e-9:   # proximal along +-Y: take the plane from the distal segment
        t1 = np.degrees(np.arctan2(v2[2], v2[0]))
    else:
        t1 = 0.0
    u = np.array([np.cos(np.radians(t1)), 0.0, np.sin(np.radians(t1))])
    phi = np.degrees(np.arctan2(-v2[1], np.dot(v2, u)))
    out = np.degrees(np.arcsin(np.clip(np.dot(v2, np.cross(u, [0.0, 1.0, 0.0])), -1.0, 1.0)))
    t3 = bend_sign * (phi - t2)
    t3 = (t3 + 180.0) % 360.0 - 180.0
    return float(t1), float(t2), float(t3), float(out)


@dataclass(frozen=True)
class LimbRest:
    """A limb's rest geometry in armature space.

    Attributes
    ----------
    proximal, distal : arrays (4, 4), the bones' rest ``matrix_local`` (armature space, rigid)
    root, mid, end : arrays (3,), shoulder/hip (proximal head), elbow/knee (distal head), wrist/ankle
    bend_sign : +1 arms, -1 legs (core.solver.kinematics.BEND_SIGN)
    """

    proximal: np.ndarray
    distal: np.ndarray
    root: np.ndarray
    mid: np.ndarray
    end: np.ndarray
    bend_sign: float


class LimbSolver:
    """Basis rotations of one limb's two bones as functions of (theta1, theta2, theta3).

    Parameters
    ----------
    rest : LimbRest
    model_to_armature : array (3, 3), rotation G
    name : str, for messages
    """

    def __init__(self, rest: LimbRest, model_to_armature: np.ndarray, name: str = "limb"):
        g = np.asarray(model_to_armature, dtype=np.float64)
        self.name = name
        self.rest = rest
        self.bend_sign = float(rest.bend_sign)
        rp = np.asarray(rest.proximal, dtype=np.float64)[:3, :3]
        rd = np.asarray(rest.distal, dtype=np.float64)[:3, :3]
        for label, r in (("proximal", rp), ("distal", rd)):
            if not np.allclose(r.T @ r, np.eye(3), atol=1e-5):
                raise RigMathError(f"{name}: the {label} bone's rest matrix is not a rotation")
        self.rp, self.rd = rp, rd
        self.root, self.mid, self.end = (np.asarray(x, dtype=np.float64) for x in (rest.root, rest.mid, rest.end))
        s1, s2 = self.mid - self.root, self.end - self.mid
        n1, n2 = np.linalg.norm(s1), np.linalg.norm(s2)
        if n1 < 1e-9 or n2 < 1e-9:
            raise RigMathError(f"{name}: a segment has zero length at rest (joints coincide)")
        v1, v2 = g.T @ s1 / n1, g.T @ s2 / n2
        t1, t2, t3, out = rest_angles(v1, v2, self.bend_sign)
        self.rest_angles = np.array([t1, t2, t3])
        self.out_of_plane = out
        a_r = canonical_rotation(t1, t2)
        phi = t2 + self.bend_sign * t3
        planar = canonical_rotation(t1, phi)
        b_r = min_rotation(planar[:, 0], v2) @ planar
        self.cp = rp.T @ g
        self.dp = rp.T @ g @ a_r
        self.cd = rd.T @ g @ a_r
        self.dd = rd.T @ g @ b_r

    def basis(self, angles: np.ndarray, rates: np.ndarray | None = None):
        """Basis rotations and their angular velocities.

        Parameters
        ----------
        angles : array (n, 3), degrees (theta1, theta2, theta3)
        rates : array (n, 3), degrees per frame, optional

        Returns
        -------
        bp, bd : arrays (n, 3, 3), proximal / distal ``matrix_basis`` rotation
        wp, wd : arrays (n, 3), space-frame angular velocities in radians per frame (None without rates)
        """
        ang = np.asarray(angles, dtype=np.float64)
        a, b = -np.radians(ang[:, 0]), -np.radians(ang[:, 1])
        c = -self.bend_sign * np.radians(ang[:, 2])
        ry = rot_axis(1, a)
        bp = self.cp @ ry @ rot_axis(2, b) @ self.dp.T
        bd = self.cd @ rot_axis(2, c) @ self.dd.T
        if rates is None:
            return bp, bd, None, None
        r = np.radians(np.asarray(rates, dtype=np.float64))
        da, db, dc = -r[:, 0], -r[:, 1], -self.bend_sign * r[:, 2]
        wp_c = da[:, None] * np.array([0.0, 1.0, 0.0]) + db[:, None] * ry[:, :, 2]
        wp = wp_c @ self.cp.T
        wd = dc[:, None] * self.cd[:, 2][None]
        return bp, bd, wp, wd

    def positions(self, bp: np.ndarray, bd: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Armature-space mid and end joints for basis rotations (n, 3, 3) and trunk translation ``delta`` (n, 3).

        This is Blender's pose rule applied to the two bones (the reference for the deviation check).
        """
        dp = self.rp @ bp @ self.rp.T
        dd = dp @ self.rd @ bd @ self.rd.T
        mid = self.root + delta + dp @ (self.mid - self.root)
        end = mid + dd @ (self.end - self.mid)
        return mid, end


@dataclass(frozen=True)
class RootRest:
    """The root bone: rest ``matrix_local`` (4, 4), its parent's (or None) and ``use_local_location``."""

    matrix: np.ndarray
    parent: np.ndarray | None
    use_local_location: bool

    def _frame(self) -> np.ndarray:
        if self.use_local_location:
            return np.asarray(self.matrix, dtype=np.float64)[:3, :3]
        if self.parent is None:
            return np.eye(3)
        return np.asarray(self.parent, dtype=np.float64)[:3, :3]

    def location(self, delta: np.ndarray) -> np.ndarray:
        """``pose_bone.location`` (n, 3) that translates the root (and all below it) by armature ``delta`` (n, 3)."""
        return np.asarray(delta, dtype=np.float64) @ self._frame()

    def delta(self, location: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`location`."""
        return np.asarray(location, dtype=np.float64) @ self._frame().T
