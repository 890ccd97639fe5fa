# SPDX-License-Identifier: GPL-3.0-or-later
"""Synthetic captures: a procedural actor, a calibrated rig, noisy 2-D tracks, the bundled sample."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .body import Body, default_body, standing_foot_height
from .cameras import Camera
from .data import Tracks2D, Tracks3D
from .errors import CaptureError, InputError
from .solver.kinematics import BEND_SIGN, forward_kinematics
from .names import EFFECTORS

KINDS = ("mixed", "idle", "walk", "wave", "reach", "kick")
"""Motion programmes of :func:`make_motion`: everything, or idle sway plus one kind of action."""

PERIOD_S = 8.0
"""Length of one pass of the motion programme; longer takes repeat it (each pass re-drawn from the seed)."""

MILD_DISTORTION = (-0.08, 0.02, 0.0, 0.0, 0.0)
"""OpenCV (k1, k2, p1, p2, k3) of the "mild" lens: slight barrel distortion, monotonic over the image."""


# ---------------------------------------------------------------------------------------------
# C2 building blocks
# ---------------------------------------------------------------------------------------------

def smootherstep(s: np.ndarray) -> np.ndarray:
    """``6 s^5 - 15 s^4 + 10 s^3`` on s clipped to [0, 1]: 0 -> 1 with zero slope and curvature at both ends (C2)."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (s * (6.0 * s - 15.0) + 10.0)


def bump(s: np.ndarray) -> np.ndarray:
    """``64 s^3 (1 - s)^3`` on [0, 1], 0 outside: a C2 bump of height 1 at s = 0.5."""
    s = np.clip(s, 0.0, 1.0)
    return 64.0 * (s * (1.0 - s)) ** 3


def plateau(t: np.ndarray, t0: float, rise: float, hold: float, fall: float) -> np.ndarray:
    """0 before ``t0``, C2 rise to 1 over ``rise`` s, 1 for ``hold`` s, C2 fall to 0 over ``fall`` s."""
    return smootherstep((t - t0) / rise) - smootherstep((t - t0 - rise - hold) / fall)


# ---------------------------------------------------------------------------------------------
# analytic IK of one limb (the inverse of core.solver.kinematics.limb_fk)
# ---------------------------------------------------------------------------------------------

def _check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def limb_ik(v: np.ndarray, lengths: np.ndarray, bend_sign: float, right: bool) -> np.ndarray:
    """Angles (theta1, theta2, theta3), degrees, that put a limb's end at ``v`` from its root.

    Parameters
    ----------
    v : array, shape (F, 3), metres; must satisfy ``|v| < sum(lengths)`` and not lie on the Y axis
    lengths : array, shape (2,)
    bend_sign : +1 arm, -1 leg (see core.solver.kinematics)
    right : bool
        Right limbs get theta1 in the continuous range [135, 315) of JointLimits.

    Returns
    -------
    array, shape (F, 3)
    """
    L1, L2 = float(lengths[0]), float(lengths[1])
    t1 = np.degrees(np.arctan2(v[:, 2], v[:, 0]))
    if right:
        t1 = np.mod(t1 - 135.0, 360.0) + 135.0
    a = np.hypot(v[:, 0], v[:, 2])
    b = -v[:, 1]
    D2 = a * a + b * b
    c3 = np.clip((D2 - L1 * L1 - L2 * L2) / (2 * L1 * L2), -1.0, 1.0)
    t3 = np.degrees(np.arccos(c3))
    beta = np.degrees(np.arctan2(L2 * np.sin(np.radians(t3)), L1 + L2 * np.cos(np.radians(t3))))
    t2 = np.degrees(np.arctan2(b, a)) - bend_sign * beta
    return np.stack([t1, t2, t3], axis=-1)


# ---------------------------------------------------------------------------------------------
# the procedural actor
# ---------------------------------------------------------------------------------------------

def _mirror_t1(t1_left: np.ndarray) -> np.ndarray:
    """Left-arm theta1 -> the mirrored right-arm theta1 (x -> -x), in the continuous right range."""
    return 180.0 - t1_left


def _sway(t: np.ndarray, rng: np.random.Generator) -> dict:
    """Idle sway over the whole take (sums of slow sines): head offsets (F, 3), arm rest angles (F, 2, 3)."""
    def sines(amps, freqs):
        out = np.zeros(t.size)
        for a, f in zip(amps, freqs):
            out += a * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
        return out

    head = np.stack([sines((0.012, 0.005), (rng.uniform(0.18, 0.3), rng.uniform(0.5, 0.8))),
                     sines((0.010, 0.004), (rng.uniform(0.15, 0.25), rng.uniform(0.6, 0.9))),
                     sines((0.003,), (rng.uniform(0.3, 0.5),))], axis=-1)
    arm = np.zeros((t.size, 2, 3))
    for i in range(2):   # left-arm convention for both (the right one is mirrored later)
        arm[:, i, 0] = -80.0 + sines((3.0,), (rng.uniform(0.2, 0.4),))
        arm[:, i, 1] = 2.0 + sines((4.0,), (rng.uniform(0.2, 0.4),))
        arm[:, i, 2] = 14.0 + sines((3.0,), (rng.uniform(0.2, 0.4),))
    return {"head": head, "arm": arm}


def _motion_pass(t: np.ndarray, body: Body, rng: np.random.Generator, kind: str, sway: dict) -> dict:
    """Channels of one 8 s programme pass for times ``t`` (seconds from the pass start): every action
    starts and ends at rest, so passes join C2; ``sway`` is the take-wide idle sway at those times."""
    F = t.size
    on = {k: kind in ("mixed", k) for k in KINDS[2:]}
    jit = lambda: float(rng.uniform(-0.08, 0.08))  # noqa: E731  (timing jitter, seconds)
    head0 = body.head_height - 0.02                  # knees slightly soft: legs never straight
    za = standing_foot_height(body)                  # ankle height of a planted foot
    hx = abs(float(body.offsets["LeftHip"][0]))      # feet under the hips

    head = sway["head"].copy()
    head[:, 2] += head0
    feet = np.zeros((F, 2, 3))
    feet[:, 0, 0], feet[:, 1, 0] = hx, -hx
    feet[:, :, 2] = za
    swing = np.zeros((F, 2), dtype=bool)
    events = []

    # a few steps forward and back (forward = -Y)
    if on["walk"]:
        sl = float(rng.uniform(0.24, 0.30))
        ts, dur, gap = 1.0 + jit(), float(rng.uniform(0.40, 0.46)), 0.1
        plan = ((0, -sl), (1, -2 * sl), (0, -2 * sl), (1, -sl), (0, 0.0), (1, 0.0))
        y = [0.0, 0.0]
        lift = float(rng.uniform(0.06, 0.09))
        for k, (foot, y_new) in enumerate(plan):
            t0 = ts + k * (dur + gap)
            s = (t - t0) / dur
            feet[:, foot, 1] += (y_new - y[foot]) * smootherstep(s)
            feet[:, foot, 2] += lift * bump(s)
            swing[:, foot] |= (s > 0) & (s < 1)
            y[foot] = y_new
            # weight onto the stance foot (+x for the left foot) while the other swings
            side = +1.0 if foot == 1 else -1.0
            head[:, 0] += side * 0.03 * bump((t - t0 + 0.12) / (dur + 0.24))
        t_end = ts + len(plan) * (dur + gap)
        head[:, 1] += 0.5 * (feet[:, 0, 1] + feet[:, 1, 1])
        head[:, 2] -= 0.03 * plateau(t, ts - 0.35, 0.35, t_end - ts - gap, 0.35)
        events.append(("walk", ts, t_end))

    # arms: rest pose with sway, then blended poses (left-arm convention, right mirrored)
    arm = sway["arm"].copy()
    if on["walk"]:
        lead = (feet[:, 0, 1] - feet[:, 1, 1]) / sl      # > 0: right foot ahead -> left arm forward
        arm[:, 0, 1] += 14.0 * lead
        arm[:, 1, 1] -= 14.0 * lead
    wave_arm = int(rng.integers(2))
    if on["wave"]:
        t0 = 3.9 + jit()
        w = plateau(t, t0, 0.6, 0.9, 0.6)
        f = float(rng.uniform(1.8, 2.6))
        ph = 2 * np.pi * f * (t - t0)
        pose = np.stack([28.0 + 5.0 * np.sin(0.5 * ph), 18.0 + 0 * t, 70.0 + 32.0 * np.sin(ph)], axis=-1)
        arm[:, wave_arm] = (1 - w)[:, None] * arm[:, wave_arm] + w[:, None] * pose
        events.append(("wave", t0, t0 + 2.1))
    if on["reach"]:
        r = 1 - wave_arm if kind == "mixed" else wave_arm
        t0 = 5.5 + jit()
        w = plateau(t, t0, 0.6, 0.3, 0.6)
        pose = np.array([float(rng.uniform(-25.0, -10.0)), float(rng.uniform(70.0, 82.0)), 0.0])
        arm[:, r] = (1 - w)[:, None] * arm[:, r] + w[:, None] * pose
        head[:, 1] -= 0.06 * w                           # lean into the reach
        events.append(("reach", t0 + 0.6, t0 + 0.9))     # the arm is fully stretched in this window
    if on["kick"]:
        kf = int(rng.integers(2))
        t0 = 6.8 + jit()
        dur = float(rng.uniform(0.38, 0.45))
        s = (t - t0) / dur
        reach = np.array([0.0, -float(rng.uniform(0.42, 0.50)), float(rng.uniform(0.32, 0.40))])
        feet[:, kf] += bump(s)[:, None] * reach
        swing[:, kf] |= (s > 0) & (s < 1)
        shift = plateau(t, t0 - 0.35, 0.3, dur + 0.1, 0.35)
        head[:, 0] += (-1.0 if kf == 0 else 1.0) * 0.05 * shift   # weight onto the other leg
        head[:, 1] += 0.04 * shift                                  # lean back
        events.append(("kick", t0, t0 + dur))

    ch = np.zeros((F, 15))
    ch[:, 0:3] = head
    L = body.limb_lengths()
    ch[:, 3:6] = arm[:, 0]
    ch[:, 6:9] = np.stack([_mirror_t1(arm[:, 1, 0]), arm[:, 1, 1], arm[:, 1, 2]], axis=-1)
    for leg in range(2):
        root = head + body.limb_root_offsets()[2 + leg]
        ch[:, 9 + 3 * leg: 12 + 3 * leg] = limb_ik(feet[:, leg] - root, L[2 + leg], BEND_SIGN[2 + leg],
                                                   right=leg == 1)
    return {"channels": ch, "stance": ~swing, "events": events}


def make_motion(seconds: float, fps: float, seed: int = 0, kind: str = "mixed",
                body: Body | None = None) -> Tracks3D:
    """True effector positions of a procedural actor, in the model frame (Z up, facing -Y, floor z = 0).

    The actor has ``core.body.default_body(1.75)`` proportions and is driven through
    :func:`core.solver.kinematics.forward_kinematics` by C2-smooth channel curves (sums of sines and
    smootherstep / C2-bump blends). One 8 s programme pass (``kind="mixed"``): idle sway;
    from ~1 s six steps of 0.24-0.30 m (three forward, three back: the head follows the feet, the
    weight shifts onto the stance foot, the arms counter-swing; a planted foot stays exactly at
    ankle height on the floor); from ~3.9 s one arm is raised to the side and waves; from ~5.5 s
    the other arm reaches forward until it is fully stretched (elbow angle 0, hand at the arm's
    nominal reach) while the body leans in; from ~6.8 s one fast kick (about 0.4 s, foot speed
    ~4 m/s). Longer takes repeat the programme, each pass drawn afresh from the seed (the idle
    sway runs through the whole take). Legs are solved by analytic IK from
    foot paths, so every angle stays within ``JointLimits.paper()``.

    Parameters
    ----------
    seconds : float
        Duration; ``round(seconds * fps)`` frames.
    fps : float
        Frames per second.
    seed : int
        Everything random (timing jitter, amplitudes, which arm waves, which leg kicks) comes from it.
    kind : {"mixed", "idle", "walk", "wave", "reach", "kick"}
        The whole programme, or idle sway plus one action.
    body : Body, optional
        Default ``default_body(1.75)``.

    Returns
    -------
    Tracks3D
        ``points`` (F, 5, 3) metres, ``frames`` 0..F-1, ``fps``. ``meta``: ``channels`` (F, 15) in
        CHANNELS order, ``body``, ``stance`` (F, 2) bool (left, right foot planted), ``events``
        list of (name, start_s, end_s) (for "reach": the window with the arm fully stretched),
        ``kind``, ``seed``.
    """
    if kind not in KINDS:
        raise InputError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
    seed = _check_seed(seed)
    if not (np.isfinite(seconds) and seconds > 0 and np.isfinite(fps) and fps > 0):
        raise InputError(f"seconds and fps must be positive numbers, got seconds={seconds!r}, fps={fps!r}")
    F = int(round(seconds * fps))
    if F < 1:
        raise InputError(f"seconds x fps gives no frame ({seconds} s x {fps} fps)")
    body = default_body(1.75) if body is None else body
    t = np.arange(F) / float(fps)
    ch = np.zeros((F, 15))
    stance = np.zeros((F, 2), dtype=bool)
    events = []
    n_pass = max(1, int(np.ceil(t[-1] / PERIOD_S + 1e-12)))
    sway = _sway(t, np.random.default_rng([seed, 0]))
    for k in range(n_pass):
        sel = (t >= k * PERIOD_S) & (t < (k + 1) * PERIOD_S) if k < n_pass - 1 else t >= k * PERIOD_S
        if not sel.any():
            continue
        res = _motion_pass(t[sel] - k * PERIOD_S, body, np.random.default_rng([seed, k + 1]), kind,
                           {"head": sway["head"][sel], "arm": sway["arm"][sel]})
        ch[sel], stance[sel] = res["channels"], res["stance"]
        events += [(n, a + k * PERIOD_S, b + k * PERIOD_S) for n, a, b in res["events"]]
    eff = forward_kinematics(ch, body)["effectors"]
    return Tracks3D(frames=np.arange(F), points=eff, fps=float(fps), source=f"make_motion(seed={seed}, kind={kind})",
                    meta={"channels": ch, "body": body, "stance": stance, "events": events,
                          "kind": kind, "seed": seed})


# ---------------------------------------------------------------------------------------------
# cameras
# ---------------------------------------------------------------------------------------------

def look_at(center: np.ndarray, target: np.ndarray, roll_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """World -> camera (R, t) of an OpenCV camera at ``center`` looking at ``target`` with the world
    Z axis up in the image (x right, y down, z forward), then rolled by ``roll_deg`` about its axis."""
    c = np.asarray(center, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        raise InputError("a camera cannot look straight up or down with the world Z axis as its up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    if roll_deg:
        r = np.radians(roll_deg)
        Rz = np.array([[np.cos(r), -np.sin(r), 0.0], [np.sin(r), np.cos(r), 0.0], [0.0, 0.0, 1.0]])
        R = Rz @ R
    return R, -R @ c


def stereo_rig(n_cameras: int = 2, distance: float = 4.0, baseline: float = 1.2,
               size: tuple = (1920, 1080), fov_deg: float = 60.0, distortion="mild", height: float = 1.2,
               seed: int | None = None, center=(0.0, 0.0, 0.9)) -> list:
    """A synthetic calibrated rig in the model frame (Z up, floor z = 0), looking at the actor.

    Two cameras (default) stand in front of the capture volume (on its -Y side, the side the actor
    faces), ``baseline`` apart, ``distance`` in front of ``center`` at ``height``, both converged on
    ``center``. With more cameras they are spread evenly on a circle of radius ``distance`` around
    ``center`` (the first two straddling the front), all looking at it; ``baseline`` is then unused.

    Parameters
    ----------
    n_cameras : int, >= 2
    distance : float, metres (horizontal, from ``center`` to the rig's front line or circle)
    baseline : float, metres (two-camera rig only)
    size : (int, int), image (width, height), pixels
    fov_deg : float, horizontal field of view, degrees (fx = fy = (width / 2) / tan(fov / 2))
    distortion : "mild", "none" or a sequence of OpenCV coefficients; "mild" is :data:`MILD_DISTORTION`
    height : float, metres, camera centre height above the floor
    seed : int, optional
        When given, every camera is perturbed like a real rig (centre +-3 cm, focal length +-1.5 %,
        principal point +-8 px, roll +-1 degree, aim point +-5 cm); None gives the exact nominal rig.
    center : (3,) metres, the point every camera looks at

    Returns
    -------
    list of Camera named ``cam_1``, ``cam_2``, ...
    """
    n = int(n_cameras)
    if n < 2:
        raise InputError(f"a rig needs at least 2 cameras, got {n_cameras!r}")
    if not (distance > 0 and baseline >= 0 and 0 < fov_deg < 170):
        raise InputError(f"distance must be > 0, baseline >= 0 and fov_deg in (0, 170); got distance={distance}, "
                         f"baseline={baseline}, fov_deg={fov_deg}")
    w, h = int(size[0]), int(size[1])
    if isinstance(distortion, str):
        if distortion not in ("mild", "none"):
            raise InputError(f"distortion must be 'mild', 'none' or coefficients, got {distortion!r}")
        dist = np.array(MILD_DISTORTION if distortion == "mild" else (0.0,) * 5)
    else:
        dist = np.asarray(distortion, dtype=np.float64)
    ctr = np.asarray(center, dtype=np.float64)
    f = (w / 2) / np.tan(np.radians(fov_deg) / 2)
    if n == 2:
        pos = [np.array([ctr[0] + s * baseline / 2, ctr[1] - distance, height]) for s in (-1.0, 1.0)]
    else:
        phi = np.radians(-90.0 - 180.0 / n + 360.0 / n * np.arange(n))
        pos = [np.array([ctr[0] + distance * np.cos(p), ctr[1] + distance * np.sin(p), height]) for p in phi]
    rng = None if seed is None else np.random.default_rng(seed)
    cams = []
    for i, c in enumerate(pos):
        fx, cx, cy, roll, aim = f, (w - 1) / 2, (h - 1) / 2, 0.0, ctr
        if rng is not None:
            c = c + rng.uniform(-0.03, 0.03, 3)
            fx = f * (1 + rng.uniform(-0.015, 0.015))
            cx, cy = cx + rng.uniform(-8, 8), cy + rng.uniform(-8, 8)
            roll = float(rng.uniform(-1.0, 1.0))
            aim = ctr + rng.uniform(-0.05, 0.05, 3)
        R, t = look_at(c, aim, roll)
        K = np.array([[fx, 0.0, cx], [0.0, fx, cy], [0.0, 0.0, 1.0]])
        cams.append(Camera(name=f"cam_{i + 1}", size=(w, h), K=K, dist=dist.copy(), R=R, t=t))
    return cams


def fit_rig(tracks3d: Tracks3D, n_cameras: int = 2, distance: float = 4.0, margin_px: float = 40.0,
            step: float = 0.25, max_distance: float = 40.0, **rig) -> tuple[list, dict]:
    """A :func:`stereo_rig` centred on the take's bounding box, pushed back until every point is in view.

    The rig aims at the centre of the bounding box of all finite points; ``distance`` grows by
    ``step`` until every point projects at least ``margin_px`` inside every image.

    Returns
    -------
    cameras : list of Camera
    info : dict with ``center`` (3,) metres and ``distance`` metres
    """
    P = np.asarray(tracks3d.points).reshape(-1, 3)
    P = P[np.all(np.isfinite(P), axis=1)]
    if P.size == 0:
        raise CaptureError("the take holds no finite point", path=tracks3d.source or None)
    ctr = (P.min(0) + P.max(0)) / 2
    d = float(distance)
    while True:
        cams = stereo_rig(n_cameras, distance=d, center=ctr, **rig)
        ok = True
        for c in cams:
            uv = c.project(P)
            w, h = c.size
            if not (np.all(np.isfinite(uv)) and uv[:, 0].min() >= margin_px and uv[:, 1].min() >= margin_px
                    and uv[:, 0].max() <= w - 1 - margin_px and uv[:, 1].max() <= h - 1 - margin_px):
                ok = False
                break
        if ok:
            return cams, {"center": ctr, "distance": d}
        d += step
        if d > max_distance:
            raise CaptureError(f"the take does not fit in the cameras' view even {max_distance} m away")


# ---------------------------------------------------------------------------------------------
# 2-D observations
# ---------------------------------------------------------------------------------------------

def _random_gaps(rng: np.random.Generator, t_end: float, n_gaps: int, gap_s: float, camera: int) -> list:
    """``n_gaps`` non-overlapping windows of ``gap_s`` seconds (at least ``gap_s`` apart) within [0, t_end]."""
    gaps = []
    if n_gaps <= 0 or t_end <= gap_s:
        return gaps
    for _ in range(200 * n_gaps):
        s = float(rng.uniform(0.0, t_end - gap_s))
        if all(abs(s - g[1]) >= 2 * gap_s for g in gaps):
            gaps.append((camera, s, gap_s))
            if len(gaps) == n_gaps:
                break
    return sorted(gaps, key=lambda g: g[1])


def project_capture(cameras, tracks3d: Tracks3D, noise_px: float = 1.0, outlier_rate: float = 0.02,
                    outlier_px: float = 40.0, dropout_rate: float = 0.03, gaps=None, n_gaps: int = 3,
                    gap_s: float = 0.3, gap_camera: int = 1, confidence=(0.6, 1.0),
                    seed: int = 0) -> tuple[Tracks2D, dict]:
    """What trackers would report for ``tracks3d`` seen by ``cameras``: noise, outliers, dropouts, gaps.

    Every sample (camera, frame, effector) whose true projection is inside the image gets Gaussian
    noise of ``noise_px`` per axis; with probability ``dropout_rate`` it is lost; inside a gap it is
    lost; of the samples still seen, a fraction ``outlier_rate`` is displaced by a gross error
    (uniform direction, length uniform in [outlier_px / 2, outlier_px]). A sample whose observed
    position falls outside the image is dropped. Confidence is uniform in ``confidence`` for every
    seen sample, outliers included (a real tracker is often confident about a wrong detection);
    0 where not seen.

    Parameters
    ----------
    cameras : list of Camera
    tracks3d : Tracks3D, metres; ``fps`` must be set (gap times are in seconds)
    noise_px, outlier_rate, outlier_px, dropout_rate : float
    gaps : list of (camera_index, start_s, duration_s[, effector]), optional
        Windows (seconds from the first frame) where the camera sees nothing (or only misses
        ``effector``). When None, ``n_gaps`` random windows of ``gap_s`` seconds in camera
        ``gap_camera`` (clamped to the last camera).
    confidence : (low, high)
    seed : int

    Returns
    -------
    tracks : Tracks2D
        Same frames as ``tracks3d``; NaN / 0 confidence where not seen.
    truth : dict
        ``points`` (C, F, 5, 2) noise-free projections (NaN behind the camera), ``visible`` (C, F, 5)
        true projection inside the image, ``observed`` seen in ``tracks``, ``outlier`` seen and
        grossly displaced, ``dropout`` lost at random, ``gap`` lost in a gap, ``gaps`` the windows used.
    """
    cams = list(cameras)
    C = len(cams)
    if C < 1:
        raise InputError("no cameras to project through")
    if not tracks3d.fps:
        raise InputError("tracks3d.fps must be set (gap times are in seconds)", path=tracks3d.source or None)
    for name, v in (("outlier_rate", outlier_rate), ("dropout_rate", dropout_rate)):
        if not 0.0 <= v <= 1.0:
            raise InputError(f"{name} must be in [0, 1], got {v!r}")
    if noise_px < 0 or outlier_px < 0:
        raise InputError(f"noise_px and outlier_px must be >= 0, got {noise_px!r}, {outlier_px!r}")
    rng = np.random.default_rng(_check_seed(seed))
    P = np.asarray(tracks3d.points)
    frames = np.asarray(tracks3d.frames)
    F, E = P.shape[0], P.shape[1]
    t = (frames - (frames[0] if F else 0)) / float(tracks3d.fps)
    true = np.stack([c.project(P) for c in cams])                       # (C, F, E, 2)
    size = np.array([c.size for c in cams], dtype=np.float64)[:, None, None, :]

    def inside(uv):
        return np.all(np.isfinite(uv), axis=-1) & np.all((uv >= 0) & (uv <= size - 1), axis=-1)

    visible = inside(true)
    noise = rng.normal(0.0, noise_px, true.shape)
    dropout = rng.random((C, F, E)) < dropout_rate
    out_draw = rng.random((C, F, E)) < outlier_rate
    ang = rng.uniform(0, 2 * np.pi, (C, F, E))
    mag = rng.uniform(0.5 * outlier_px, outlier_px, (C, F, E))
    conf = rng.uniform(confidence[0], confidence[1], (C, F, E))
    if gaps is None:
        gaps = _random_gaps(rng, float(t[-1]) if F else 0.0, n_gaps, gap_s, min(int(gap_camera), C - 1))
    gap = np.zeros((C, F, E), dtype=bool)
    for g in gaps:
        if len(g) not in (3, 4):
            raise InputError(f"a gap is (camera_index, start_s, duration_s[, effector]), got {g!r}")
        ci = int(g[0])
        if not 0 <= ci < C:
            raise InputError(f"gap camera index {ci} is out of range (0..{C - 1})")
        sel = (t >= g[1]) & (t < g[1] + g[2])
        if len(g) == 4:
            if g[3] not in EFFECTORS:
                raise InputError(f"gap effector {g[3]!r} is not one of {', '.join(EFFECTORS)}")
            gap[ci, sel, EFFECTORS.index(g[3])] = True
        else:
            gap[ci, sel] = True
    obs = true + noise
    obs[..., 0] += np.where(out_draw, mag * np.cos(ang), 0.0)
    obs[..., 1] += np.where(out_draw, mag * np.sin(ang), 0.0)
    observed = visible & ~dropout & ~gap & inside(obs)
    points = np.where(observed[..., None], obs, np.nan)
    tracks = Tracks2D(cameras=tuple(c.name for c in cams), frames=frames, points=points,
                      confidence=np.where(observed, conf, 0.0), fps=tracks3d.fps,
                      source=f"project_capture(seed={seed})")
    truth = {"points": true, "visible": visible, "observed": observed, "outlier": observed & out_draw,
             "dropout": visible & dropout, "gap": visible & gap, "gaps": list(gaps)}
    return tracks, truth


# ---------------------------------------------------------------------------------------------
# files: the bundled sample and the CMU end-to-end harness
# ---------------------------------------------------------------------------------------------

def sample_capture(seconds: float = 8.0, fps: float = 60.0, seed: int = 0, n_cameras: int = 2,
                   **capture) -> tuple[list, Tracks2D, Tracks3D, dict]:
    """The synthetic take: :func:`make_motion`, a jittered :func:`fit_rig` around it, :func:`project_capture`.

    Returns
    -------
    cameras, tracks2d, truth3d, info
        ``info`` holds the projection truth (``truth``) and the rig placement (``rig``).
    """
    truth3d = make_motion(seconds, fps, seed)
    cams, rig = fit_rig(truth3d, n_cameras=n_cameras, seed=seed)
    tracks, truth2d = project_capture(cams, truth3d, seed=seed, **capture)
    return cams, tracks, truth3d, {"truth": truth2d, "rig": rig}


def write_sample(out_dir, seconds: float = 8.0, fps: float = 60.0, seed: int = 0, n_cameras: int = 2) -> dict:
    """Write a synthetic capture to ``out_dir``: ``calibration.toml``, ``tracks2d.csv``, ``truth3d.csv``.

    The motion is :func:`make_motion`, the rig :func:`fit_rig` (jittered by ``seed``), the 2-D tracks
    :func:`project_capture` with its defaults (1 px noise, 2 % outliers up to 40 px, 3 % dropouts,
    three 0.3 s gaps in the second camera). Pixels and confidences are rounded to 0.001 to keep the
    files small; the truth is the effectors' true positions (metres, model frame).

    Returns
    -------
    dict with keys ``calibration``, ``tracks2d``, ``truth3d`` -> Path
    """
    from .formats.calibration import write_calibration_toml
    from .formats.tracks2d import write_tracks2d_csv
    from .formats.tracks3d import write_tracks3d_csv

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"cannot create the folder: {e.strerror or e}", path=str(out)) from None
    cams, tracks, truth3d, _ = sample_capture(seconds, fps, seed, n_cameras)
    tracks = Tracks2D(cameras=tracks.cameras, frames=tracks.frames, points=np.round(tracks.points, 3),
                      confidence=np.round(tracks.confidence, 3), fps=tracks.fps, source=tracks.source)
    paths = {"calibration": out / "calibration.toml", "tracks2d": out / "tracks2d.csv",
             "truth3d": out / "truth3d.csv"}
    write_calibration_toml(cams, paths["calibration"])
    write_tracks2d_csv(tracks, paths["tracks2d"])
    write_tracks3d_csv(Tracks3D(frames=truth3d.frames, points=np.round(truth3d.points, 6) + 0.0, fps=truth3d.fps,
                                meta={"up": "Z"}), paths["truth3d"])
    return paths


def mocap_stereo_capture(bvh_path, fps: float | None = None, seed: int = 0,
                         n_cameras: int = 2) -> tuple[list, Tracks2D, Tracks3D]:
    """End-to-end harness: a real mocap clip (CMU, SFU) seen by a synthetic stereo rig, with the issue's error recipe.

    The five effectors come from :func:`core.formats.bvh.mocap_effectors` (model frame; at the clip's 120 fps, or
    subsampled to ``fps``). The rig is :func:`fit_rig` with ``n_cameras`` 1920x1080 cameras, 60 degree horizontal
    field of view, 1.2 m baseline, 1.2 m high, mild distortion, aimed at the centre of the take's bounding box and
    starting 4 m in front of it, pushed back in 0.25 m steps until the whole take is in view of every camera. The
    2-D tracks have 1 px noise, 2 % gross outliers up to 40 px, 3 % dropouts and three 0.3 s gaps in the second
    camera.

    Returns
    -------
    cameras : list of Camera
    tracks2d : Tracks2D
        ``meta["rig"]`` = {"center", "distance"}, ``meta["truth"]`` = the :func:`project_capture` truth.
    truth : Tracks3D
        The true effector positions, metres (``meta`` as :func:`core.formats.bvh.mocap_effectors`: true body joints,
        foot points).
    """
    from .formats.bvh import mocap_effectors

    truth = mocap_effectors(bvh_path, fps=fps)
    cams, rig = fit_rig(truth, n_cameras=n_cameras, distance=4.0, baseline=1.2, size=(1920, 1080), fov_deg=60.0,
                        distortion="mild", height=1.2, seed=None)
    tracks, t2 = project_capture(cams, truth, noise_px=1.0, outlier_rate=0.02, outlier_px=40.0,
                                 dropout_rate=0.03, n_gaps=3, gap_s=0.3, gap_camera=1, seed=seed)
    tracks.meta["rig"] = rig
    tracks.meta["truth"] = t2
    tracks.source = f"mocap_stereo_capture({Path(bvh_path).name}, fps={truth.fps:g}, seed={seed})"
    return cams, tracks, truth
