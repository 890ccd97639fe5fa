# SPDX-License-Identifier: GPL-3.0-or-later
"""Inverse kinematics of the paper's 15-DOF model: closed form when reachable, closest pose otherwise.

Conventions are those of core/solver/kinematics.py (docs/model.md). Per limb, a target p relative to the
limb root is solved in closed form: theta3 from the cosine law on r = |p|, the plane angle theta1 =
atan2(p_z, p_x) or theta1 + 180 (the two planes containing p and the forward axis; in the second
one the in-plane angle is mirrored), theta2 from the in-plane angle. A pose is "exact" when the
effector lands on p (to rounding) with every angle inside the joint limits; otherwise the result is
the closest reachable pose (minimum |FK(theta) - p| inside the limit box). For a fixed theta1
the limb moves in one plane and the closest in-plane pose is closed form (the image of the
(theta2, theta3) box is bounded by four circular arcs), so the closest pose is a 1-D search over
theta1: sampled, then refined by golden-section search, vectorised over all such frames.

When two exact (or equally close) poses exist, the one nearest to the neighbouring frame's pose is
taken, frame after frame in time order (vectorised as a prefix scan of 2-state choice maps), so the
channels do not flip between the two branches.

Flags (an int bitmask per frame and limb):

* ``REACH_CLAMPED`` (1): the target is farther than l1 + l2 or nearer than |l1 - l2| from the root.
* ``LIMIT_CLAMPED`` (2): no exact pose inside the limits; the pose is the closest one and at least
  one limit is active.
* ``AMBIGUOUS_RESOLVED`` (4): two solutions were possible (theta1 on a limit boundary, or the target
  on the forward axis where theta1 is undefined) and the neighbour-nearest one was taken.
* ``MISSING_TARGET`` (8): the target was NaN; the limb's angles are NaN.
"""

from __future__ import annotations

import numpy as np

from ..body import Body
from ..errors import InputError
from .kinematics import BEND_SIGN, JointLimits
from ..names import EFFECTORS, LIMBS

REACH_CLAMPED = 1
"""Flag bit: target out of the limb's reach (r > l1 + l2 or r < |l1 - l2|)."""
LIMIT_CLAMPED = 2
"""Flag bit: no exact pose within the joint limits; the closest pose (a limit active) was returned."""
AMBIGUOUS_RESOLVED = 4
"""Flag bit: two valid solutions (or an undefined theta1); the one nearest the previous frame was taken."""
MISSING_TARGET = 8
"""Flag bit: the target was NaN (missing); the angles are NaN."""

ANGLE_TOL = 1e-8
"""Degrees by which an analytic angle may leave its limit and still count as inside (then clipped)."""
AXIS_TOL = 1e-10
"""Metres: a target closer than this to the forward axis through the root has an undefined theta1."""
REST_THETA1 = -90.0
"""theta1 used for an undefined plane (target on the forward axis) when there is no previous frame:
straight down (the same direction, 270, on the right side: mirror of -90 is 270)."""

_GOLDEN_ITERATIONS = 32
_THETA1_STEP = 5.0   # degrees between theta1 samples of the closest-pose search
_TIE_TOL = 1e-7   # metres: two closest poses within this distance of each other count as equally close


# --------------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------------
def into_range(theta: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The representative ``theta + 360 k`` that lies in [lo, hi], or the one nearest to it.

    Parameters
    ----------
    theta : array, degrees
    lo, hi : float, degrees, ``hi - lo <= 360``

    Returns
    -------
    array, degrees, same shape as ``theta``
    """
    t0 = lo + np.mod(np.asarray(theta, dtype=np.float64) - lo, 360.0)   # in [lo, lo + 360)
    alt = t0 - 360.0
    use_alt = (t0 > hi) & ((lo - alt) < (t0 - hi))
    return np.where(use_alt, alt, t0)


def _check_limb_args(targets, lengths, bend_sign, limits, previous):
    p = np.asarray(targets, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"limb targets must have shape (N, 3) metres, got {p.shape}")
    L = np.asarray(lengths, dtype=np.float64)
    if L.shape != (2,) or not np.all(np.isfinite(L)) or np.any(L <= 0):
        raise InputError(f"limb lengths must be 2 positive numbers of metres, got {lengths!r}")
    if bend_sign not in (1, -1, 1.0, -1.0):
        raise InputError(f"bend_sign must be +1 (arm) or -1 (leg), got {bend_sign!r}")
    lim = np.asarray(limits, dtype=np.float64)
    if lim.shape != (3, 2) or not np.all(np.isfinite(lim)) or np.any(lim[:, 0] > lim[:, 1]):
        raise InputError(f"limb limits must have shape (3, 2) with low <= high degrees, got {lim.tolist()}")
    if np.any(lim[:2, 1] - lim[:2, 0] > 360.0):
        raise InputError(f"theta1/theta2 limit ranges must span at most 360 degrees, got {lim[:2].tolist()}")
    if lim[2, 0] < 0.0 or lim[2, 1] > 180.0:
        raise InputError(f"theta3 limits must lie within [0, 180] degrees (a flexion), got {lim[2].tolist()}")
    prev = None
    if previous is not None:
        prev = np.asarray(previous, dtype=np.float64)
        if prev.shape != (3,) or not np.all(np.isfinite(prev)):
            raise InputError(f"previous must be 3 finite angles in degrees, got {previous!r}")
    return p, L, float(bend_sign), lim, prev


def _rest(lim: np.ndarray) -> np.ndarray:
    """The reference pose for a first ambiguous frame: hanging straight down, clipped into the box."""
    t1 = np.clip(into_range(np.array(REST_THETA1), lim[0, 0], lim[0, 1]), lim[0, 0], lim[0, 1])
    return np.array([float(t1), np.clip(0.0, *lim[1]), np.clip(0.0, *lim[2])])


def _planar(a, b, r, L, s):
    """theta2, theta3 (degrees) putting the end at in-plane point (a, b) at radius r (already in reach)."""
    # t3 = 2 atan2(sqrt(1 - c), sqrt(1 + c)) with 1 -/+ c factored: accurate at straight and folded limbs
    k = 2.0 * L[0] * L[1]
    one_minus = np.maximum((L[0] + L[1] - r) * (L[0] + L[1] + r), 0.0) / k
    one_plus = np.maximum((r - abs(L[0] - L[1])) * (r + abs(L[0] - L[1])), 0.0) / k
    t3 = 2.0 * np.arctan2(np.sqrt(one_minus), np.sqrt(one_plus))
    c3 = np.cos(t3)
    beta = np.arctan2(s * L[1] * np.sin(t3), L[0] + L[1] * c3)
    return np.degrees(np.arctan2(b, a) - beta), np.degrees(t3)


def _analytic(p, L, s, lim, t1_ref, r):
    """Both closed-form candidates for targets p (N, 3) at distance r (N,) (already within reach).

    Returns angles (N, 2, 3) degrees, wrapped into (or nearest to) the limits, and inside (N, 2) bool.
    """
    rho = np.hypot(p[:, 0], p[:, 2])
    t1a = np.where(rho < AXIS_TOL, t1_ref, np.degrees(np.arctan2(p[:, 2], p[:, 0])))
    out = np.empty((p.shape[0], 2, 3))
    for k in range(2):
        t1 = into_range(t1a + 180.0 * k, lim[0, 0], lim[0, 1])
        t1r = np.radians(t1)
        a = p[:, 0] * np.cos(t1r) + p[:, 2] * np.sin(t1r)
        t2, t3 = _planar(a, -p[:, 1], r, L, s)
        out[:, k, 0] = t1
        out[:, k, 1] = into_range(t2, lim[1, 0], lim[1, 1])
        out[:, k, 2] = t3
    inside = np.all((out >= lim[:, 0] - ANGLE_TOL) & (out <= lim[:, 1] + ANGLE_TOL), axis=-1)
    return np.clip(out, lim[:, 0], lim[:, 1]), inside


def _arc_closest(qx, qy, cx, cy, rho, phi0, width):
    """Distance from q to the arc c + rho (cos phi, sin phi), phi in [phi0, phi0 + width] (degrees).

    Returns (distance, rel) with rel in [0, width] the arc parameter of the closest point.
    """
    dx, dy = qx - cx, qy - cy
    rel = np.mod(np.degrees(np.arctan2(dy, dx)) - phi0, 360.0)
    d_in = np.where(rel <= width, np.abs(np.hypot(dx, dy) - rho), np.inf)
    e0 = np.radians(phi0)
    e1 = np.radians(phi0 + width)
    d0 = np.hypot(dx - rho * np.cos(e0), dy - rho * np.sin(e0))
    d1 = np.hypot(dx - rho * np.cos(e1), dy - rho * np.sin(e1))
    d = np.minimum(d_in, np.minimum(d0, d1))
    rel = np.where(d == d_in, rel, np.where(d == d0, 0.0, width))
    return d, np.broadcast_to(rel, d.shape)


def _planar_closest(a, b, L, s, lim):
    """Closest planar pose to the in-plane point (a, b) over the (theta2, theta3) box.

    The image of the box's interior is open (the map is singular only at theta3 = 0 or 180, on the
    box's edges), so the closest point is exact or lies on the image of one of the four edges:
    theta3 fixed (an arc about the root) or theta2 fixed (an arc about the elbow), each closed form.

    Returns (distance, theta2, theta3), degrees, all of the broadcast shape of a and b.
    """
    (a0, a1), (g0, g1) = lim[1], lim[2]
    shape = np.broadcast(a, b).shape
    best_d = np.full(shape, np.inf)
    best_t2 = np.zeros(shape)
    best_t3 = np.zeros(shape)

    def take(d, t2, t3):
        nonlocal best_d, best_t2, best_t3
        better = d < best_d
        best_d = np.where(better, d, best_d)
        best_t2 = np.where(better, t2, best_t2)
        best_t3 = np.where(better, t3, best_t3)

    for g in (g0, g1):                                            # theta3 fixed: arc about the root
        gr = np.radians(s * g)
        vx, vy = L[0] + L[1] * np.cos(gr), L[1] * np.sin(gr)
        beta = np.degrees(np.arctan2(vy, vx))
        d, rel = _arc_closest(a, b, 0.0, 0.0, np.hypot(vx, vy), a0 + beta, a1 - a0)
        take(d, a0 + rel, np.full(shape, g))
    for al in (a0, a1):                                           # theta2 fixed: arc about the elbow
        ar = np.radians(al)
        cx, cy = L[0] * np.cos(ar), L[0] * np.sin(ar)
        if s > 0:
            d, rel = _arc_closest(a, b, cx, cy, L[1], al + g0, g1 - g0)
            take(d, np.full(shape, al), g0 + rel)
        else:
            d, rel = _arc_closest(a, b, cx, cy, L[1], al - g1, g1 - g0)
            take(d, np.full(shape, al), g1 - rel)
    # exact inside the box
    r = np.hypot(a, b)
    t2, t3 = _planar(a, b, np.clip(r, abs(L[0] - L[1]), L[0] + L[1]), L, s)
    t2 = into_range(t2, a0, a1)
    ok = ((r >= abs(L[0] - L[1])) & (r <= L[0] + L[1]) & (t2 >= a0) & (t2 <= a1) & (t3 >= g0) & (t3 <= g1))
    take(np.where(ok, 0.0, np.inf), t2, t3)
    return best_d, best_t2, best_t3


def _plane_profile(p, t1, L, s, lim):
    """Closest distance with theta1 fixed: sqrt(h^2 + d_planar^2); p (M, 3), t1 (M, K) degrees.

    Returns (distance, theta2, theta3), each (M, K).
    """
    t1r = np.radians(t1)
    a = p[:, 0:1] * np.cos(t1r) + p[:, 2:3] * np.sin(t1r)
    h2 = np.maximum(p[:, 0:1] ** 2 + p[:, 2:3] ** 2 - a * a, 0.0)     # out of the plane, squared
    d, t2, t3 = _planar_closest(a, np.broadcast_to(-p[:, 1:2], a.shape), L, s, lim)
    return np.sqrt(h2 + d * d), t2, t3


def _closest(p, L, s, lim):
    """Closest poses inside the limit box for targets p (M, 3) relative to the limb root.

    For a fixed theta1 the limb moves in one plane, so the squared distance is the out-of-plane
    part plus the in-plane closest distance, which is closed form (_planar_closest). What is left
    is a 1-D minimisation over theta1: sampled every _THETA1_STEP degrees, then each of the (up to)
    two best local minima of the samples is refined by golden-section search within one step
    either side (_GOLDEN_ITERATIONS: a final bracket of 2e-6 degree).

    Returns (best (M, 3), second (M, 3), distinct (M,) bool): ``second`` is an equally close pose
    (within _TIE_TOL) differing from ``best`` by more than a degree, where one exists.
    """
    M = p.shape[0]
    lo1, hi1 = lim[0]
    K = max(2, int(np.ceil((hi1 - lo1) / _THETA1_STEP)) + 1)
    t1s = np.linspace(lo1, hi1, K)
    step = (hi1 - lo1) / (K - 1)
    dist, _, _ = _plane_profile(p, np.broadcast_to(t1s, (M, K)), L, s, lim)
    pad = np.concatenate([np.full((M, 1), np.inf), dist, np.full((M, 1), np.inf)], axis=1)
    is_min = (dist <= pad[:, :-2]) & (dist <= pad[:, 2:])
    order = np.argsort(np.where(is_min, dist, np.inf), axis=1)[:, :2]            # (M, 2)
    m = np.arange(M)
    d_first = dist[m, order[:, 0]]
    # a second minimum can only win if its samples are within the profile's slope x step of the first
    slack = (L[0] + L[1] + np.linalg.norm(p, axis=1)) * np.radians(step)
    keep2 = np.isfinite(np.where(is_min, dist, np.inf)[m, order[:, 1]]) & (dist[m, order[:, 1]] <= d_first + slack)
    rows = np.concatenate([m, m[keep2]])
    centre = np.concatenate([t1s[order[:, 0]], t1s[order[keep2, 1]]])
    pr = p[rows]
    a = np.clip(centre - step, lo1, hi1)
    b = np.clip(centre + step, lo1, hi1)
    g = (np.sqrt(5.0) - 1.0) / 2.0
    c, d = b - g * (b - a), a + g * (b - a)
    fc = _plane_profile(pr, c[:, None], L, s, lim)[0][:, 0]
    fd = _plane_profile(pr, d[:, None], L, s, lim)[0][:, 0]
    for _ in range(_GOLDEN_ITERATIONS):
        left = fc < fd                                  # the minimum is in [a, d]
        a, b = np.where(left, a, c), np.where(left, d, b)
        c_new = np.where(left, b - g * (b - a), d)
        d_new = np.where(left, c, a + g * (b - a))
        x = np.where(left, c_new, d_new)
        fx = _plane_profile(pr, x[:, None], L, s, lim)[0][:, 0]
        fc, fd = np.where(left, fx, fd), np.where(left, fc, fx)
        c, d = c_new, d_new
    cands = np.stack([a, b, c, d, centre], axis=1)                       # endpoints matter on the limits
    fcand, t2c, t3c = _plane_profile(pr, cands, L, s, lim)
    j = np.argmin(fcand, axis=1)
    r = np.arange(rows.size)
    sol = np.stack([cands[r, j], t2c[r, j], t3c[r, j]], axis=-1)
    fsol = fcand[r, j]
    best = sol[:M].copy()
    dbest = fsol[:M].copy()
    second = best.copy()
    distinct = np.zeros(M, dtype=bool)
    if keep2.any():
        s2, f2 = sol[M:], fsol[M:]
        idx = m[keep2]
        better = f2 < dbest[idx]
        tie = (np.abs(f2 - dbest[idx]) <= _TIE_TOL) & (np.max(np.abs(s2 - best[idx]), axis=1) > 1.0)
        second[idx] = np.where((tie | better)[:, None], np.where(better[:, None], best[idx], s2), best[idx])
        best[idx] = np.where(better[:, None], s2, best[idx])
        distinct[idx] = tie
    return np.clip(best, lim[:, 0], lim[:, 1]), np.clip(second, lim[:, 0], lim[:, 1]), distinct


def _compose_choices(fmap: np.ndarray, k0: int) -> np.ndarray:
    """Chosen index per frame, k_n = f_n(k_{n-1}), with k_{-1} = k0, for 2-state maps fmap (N, 2).

    A Hillis-Steele prefix scan of function composition: O(N log N) numpy work, no per-frame loop.
    """
    F = fmap.copy()
    step = 1
    N = F.shape[0]
    while step < N:
        # F[n] <- F[n] o F[n - step]  (apply the earlier map first)
        F[step:] = np.take_along_axis(F[step:], F[:-step], axis=1)
        step *= 2
    return F[:, k0]


# --------------------------------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------------------------------
def solve_limb(targets: np.ndarray, lengths: np.ndarray, bend_sign: float, limits: np.ndarray,
               previous: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Angles of one limb putting its end on each target (or as close as the limits allow).

    Parameters
    ----------
    targets : array, shape (N, 3), metres
        End-effector targets relative to the limb root, in the model frame (Z up, facing -Y,
        +X = the character's left), in time order (the order matters only where two solutions
        are possible). NaN rows are missing targets.
    lengths : array, shape (2,), metres
        (proximal, distal) segment lengths.
    bend_sign : float
        +1 for arms (the elbow flexes forward), -1 for legs (the knee flexes backward).
    limits : array, shape (3, 2), degrees
        (low, high) of theta1, theta2, theta3 in the continuous form of JointLimits; theta3's range
        must lie within [0, 180].
    previous : array, shape (3,), degrees, optional
        The pose of the frame before ``targets[0]`` (e.g. the end of the previous chunk); it only
        decides an ambiguous first frame. Default: hanging straight down (REST_THETA1, 0, 0).

    Returns
    -------
    angles : array, shape (N, 3), degrees
        (theta1, theta2, theta3), always inside ``limits``; NaN where the target is NaN.
    flags : array of int, shape (N,)
        Bitmask of REACH_CLAMPED, LIMIT_CLAMPED, AMBIGUOUS_RESOLVED, MISSING_TARGET.

    Notes
    -----
    Exact (FK(IK(p)) = p to rounding, ~1e-12 m) whenever p is reachable within the limits;
    otherwise the closest reachable pose (see docs/model.md, "Inverse kinematics").
    """
    p_all, L, s, lim, prev = _check_limb_args(targets, lengths, bend_sign, limits, previous)
    N = p_all.shape[0]
    angles = np.full((N, 3), np.nan)
    flags = np.zeros(N, dtype=np.int64)
    finite = np.all(np.isfinite(p_all), axis=1)
    flags[~finite] = MISSING_TARGET
    idx = np.flatnonzero(finite)
    if idx.size == 0:
        return angles, flags
    p = p_all[idx]
    n = p.shape[0]
    ref = prev if prev is not None else _rest(lim)
    fl = np.zeros(n, dtype=np.int64)

    # the plane for targets on the forward axis: the last defined plane before them (time order)
    rho = np.hypot(p[:, 0], p[:, 2])
    on_axis = rho < AXIS_TOL
    t1_raw = np.degrees(np.arctan2(p[:, 2], p[:, 0]))
    last = np.maximum.accumulate(np.where(on_axis, -1, np.arange(n)))
    t1_ref = np.where(last >= 0, t1_raw[np.maximum(last, 0)], ref[0])

    # reach: solve for the nearest point of the reachable shell (the global optimum when inside the limits)
    r = np.linalg.norm(p, axis=1)
    rmin, rmax = abs(L[0] - L[1]), L[0] + L[1]
    far, near = r > rmax + 1e-12, r < rmin - 1e-12
    fl[far | near] |= REACH_CLAMPED
    pr = p.copy()
    out = far | near
    if out.any():
        # a target at the root itself: every direction is equally close; take the reference plane
        tiny = r[out] < 1e-12
        tr = np.radians(t1_ref[out])
        u = np.stack([np.cos(tr), np.zeros_like(tr), np.sin(tr)], axis=-1)
        dirs = np.where(tiny[:, None], u, p[out] / np.where(tiny, 1.0, r[out])[:, None])
        pr[out] = dirs * np.clip(r[out], rmin, rmax)[:, None]
        on_axis[out] &= ~tiny

    cand, inside = _analytic(pr, L, s, lim, t1_ref, np.clip(r, rmin, rmax))          # (n, 2, 3), (n, 2)
    bad = ~inside.any(axis=1)
    if bad.any():
        fl[bad] |= LIMIT_CLAMPED
        best, second, distinct = _closest(p[bad], L, s, lim)
        cand[bad, 0], cand[bad, 1] = best, second
        inside[bad] = np.stack([np.ones(best.shape[0], bool), distinct], axis=1)
    both = inside.all(axis=1) & (np.max(np.abs(cand[:, 0] - cand[:, 1]), axis=1) > ANGLE_TOL)
    ambiguous = both | on_axis

    # choice: the valid candidate; where both are valid, the one nearest the previous frame's choice.
    # Only the ambiguous frames form chains; the scan runs over them alone (a non-ambiguous
    # predecessor turns the map into a constant, which cuts the chain).
    k = np.where(inside[:, 0], 0, 1)
    if ambiguous.any():
        fl[ambiguous] |= AMBIGUOUS_RESOLVED
    amb = np.flatnonzero(ambiguous & both)
    if amb.size:
        prev_c = np.where((amb > 0)[:, None, None], cand[np.maximum(amb - 1, 0)], ref[None, None])  # (A, 2, 3)
        d = np.sum((cand[amb][:, None, :, :] - prev_c[:, :, None, :]) ** 2, axis=-1)           # [a, j, k]
        fmap = np.argmin(d, axis=2)                                                            # (A, 2)
        prev_amb = np.zeros(amb.size, dtype=bool)
        prev_amb[1:] = amb[1:] - 1 == amb[:-1]
        start = ~prev_amb
        k_before = k[np.maximum(amb - 1, 0)]
        fmap[start] = fmap[start, k_before[start]][:, None]
        k[amb] = _compose_choices(fmap, 0)
    angles[idx] = cand[np.arange(n), k]
    flags[idx] = fl
    return angles, flags


def solve_ik(targets: np.ndarray, body: Body, limits: JointLimits | np.ndarray | None = None,
             previous: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The 15 channels putting the model's five effectors on the targets, frame by frame.

    Parameters
    ----------
    targets : array, shape (F, 5, 3), metres
        World positions of the EFFECTORS (Head, LeftHand, RightHand, LeftFoot, RightFoot) in the
        model frame, in time order; NaN = missing.
    body : Body
        Offsets head -> shoulders/hips and the eight segment lengths.
    limits : JointLimits or array (4, 3, 2), degrees, optional
        Default: JointLimits.paper().
    previous : array, shape (15,), optional
        Channels of the frame before ``targets[0]``; decides ambiguous first frames.

    Returns
    -------
    channels : array, shape (F, 15)
        CHANNELS order: HeadX/Y/Z (metres) = the head target, then (theta1, theta2, theta3) degrees
        per limb. A NaN head target gives a NaN frame; a NaN limb target NaN angles for that limb.
    flags : array of int, shape (F, 4)
        Per LIMBS, the bitmask of solve_limb (MISSING_TARGET where the limb or the head is NaN).
    """
    t = np.asarray(targets, dtype=np.float64)
    if t.ndim != 3 or t.shape[1:] != (len(EFFECTORS), 3):
        raise InputError(f"IK targets must have shape (F, 5, 3) in EFFECTORS order {EFFECTORS}, got {t.shape}")
    if limits is None:
        limits = JointLimits.paper()
    table = limits.table if isinstance(limits, JointLimits) else JointLimits(np.asarray(limits)).table
    if previous is not None:
        previous = np.asarray(previous, dtype=np.float64)
        if previous.shape != (15,):
            raise InputError(f"previous must be 15 channels, got shape {previous.shape}")
    F = t.shape[0]
    channels = np.full((F, 15), np.nan)
    flags = np.zeros((F, 4), dtype=np.int64)
    head = t[:, 0]
    channels[:, 0:3] = head
    roots = head[:, None, :] + body.limb_root_offsets()[None]
    L = body.limb_lengths()
    for i, name in enumerate(LIMBS):
        rel = t[:, i + 1] - roots[:, i]
        try:
            a, f = solve_limb(rel, L[i], BEND_SIGN[i], table[i],
                              None if previous is None else previous[3 + 3 * i: 6 + 3 * i])
        except InputError as e:
            raise InputError(f"{name}: {e.message}") from None
        channels[:, 3 + 3 * i: 6 + 3 * i] = a
        flags[:, i] = f
    bad_head = ~np.all(np.isfinite(head), axis=1)
    channels[bad_head] = np.nan
    return channels, flags
