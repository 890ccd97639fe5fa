# SPDX-License-Identifier: GPL-3.0-or-later
"""Captures where the up axis is hard, built like the real ones: a CMU Panoptic dome, a seated 4-camera take."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from core.cameras import Camera
from core.data import Tracks3D
from core.sample import look_at, make_motion, project_capture, stereo_rig
from core.solver.triangulate import triangulate

PANOPTIC_FROM_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""CMU Panoptic Studio's world (calibration_<seq>.json, panoptic-toolbox): the floor is its X-Z plane and +Y
points DOWN (panoptic-toolbox issue #88; its HD camera 00_00 of 171026_pose3 sits at y = -152 cm, 1.5 m up,
image y-axis along +Y). Z-up (x, y, z) -> Panoptic (x, -z, y), a proper rotation. Units there are cm; the
cameras here are in metres, as a reader delivers them."""

PANOPTIC_DOME_RADIUS_M = 2.79
PANOPTIC_DOME_CENTRE_M = 1.22
"""The HD cameras' centres of 171026_pose3 (00_00 at 2.78 m horizontal / 1.52 m high, 00_01 at 2.05 m /
3.12 m, another sequence's 00_00 at 2.78 / 1.52) lie on a sphere of radius 2.79 m centred 1.22 m above the
floor (a dome ~5.6 m across); they are pitched 5-40 degrees down toward the centre and rolled by -1.3 to -2.0
degrees about their axes (x-axis . up)."""


@dataclass
class Case:
    """A capture in its calibration's world and the truth about that world."""

    name: str
    cameras: list | None
    points: np.ndarray            # (F, 5, 3), metres, capture world (triangulated, or the truth for 3-D input)
    up: np.ndarray                # (3,) true up in the capture world
    floor_point: np.ndarray       # (3,) a point of the true floor under the actor, capture world
    note: str = ""
    tracks: object = None         # the Tracks2D the points were triangulated from


def seated_take(rng: np.random.Generator, seconds: float = 8.0, fps: float = 30.0) -> np.ndarray:
    """Model frame (Z up, facing -Y, floor z = 0) effectors of a person seated on a chair, nearly still.

    Hips (not an effector) at 0.45 m; the head 1.20 m up, over the hips, swaying 1-2 cm and nodding; hands on
    the lap (0.62 m up, 0.30 m forward) with small gestures (5-12 cm at 0.2-0.7 Hz, one 0.25 m reach); feet
    planted 0.45 m forward, 0.26 m apart, ankles 0.08 m up, one foot sliding 8 cm back and forth once.
    Returns (F, 5, 3) metres.
    """
    t = np.arange(round(seconds * fps)) / fps
    P = np.zeros((t.size, 5, 3))
    ph = rng.uniform(0, 2 * np.pi, 12)
    P[:, 0] = np.stack([0.015 * np.sin(0.7 * t + ph[0]), -0.05 + 0.02 * np.sin(0.4 * t + ph[1]),
                        1.20 + 0.01 * np.sin(1.1 * t + ph[2])], 1)
    for k, side in ((1, +1), (2, -1)):
        g = [a * np.sin(2 * np.pi * f * t + ph[3 * k + i]) for i, (a, f) in enumerate(((0.05, 0.3), (0.06, 0.2),
                                                                                      (0.04, 0.7)))]
        P[:, k] = [0.18 * side, -0.30, 0.62] + np.stack(g, 1)

    def once(start, dur):
        """A half-sine bump from ``start`` seconds lasting ``dur``, else 0."""
        return np.where((t > start) & (t < start + dur), np.sin(np.pi * (t - start) / dur), 0.0)

    P[:, 2] += once(0.4 * seconds, 1.5)[:, None] * [0.0, -0.25, 0.12]
    P[:, 3] = [0.13, -0.45, 0.08]
    P[:, 4] = [-0.13, -0.45, 0.08]
    P[:, 3, 1] += 0.08 * once(0.7 * seconds, 1.0)
    return P


def standing_take(seed: int, seconds: float = 6.0, fps: float = 30.0) -> np.ndarray:
    """Model frame effectors of a procedural actor standing (idle sway, core.sample.make_motion)."""
    return make_motion(seconds, fps, seed, kind="idle").points


def random_world(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A random rotation Q (3, 3) and translation T (3,) metres: X_capture = Q X_model + T."""
    return Rotation.random(random_state=seed).as_matrix(), np.random.default_rng(seed).uniform(-3, 3, 3)


def panoptic_world(heading_deg: float = 37.0, tilt_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Panoptic's world: Y down (PANOPTIC_FROM_ZUP) after a heading about up; optionally tilted off gravity."""
    Q = PANOPTIC_FROM_ZUP @ Rotation.from_euler("zx", [heading_deg, tilt_deg], degrees=True).as_matrix()
    return Q, np.zeros(3)                                                  # origin on the floor, at the centre


def to_world(cameras, Q: np.ndarray, T: np.ndarray) -> list:
    """Model-frame cameras re-expressed in the capture world X_capture = Q X_model + T."""
    out = []
    for c in cameras:
        R = c.R @ Q.T
        out.append(Camera(c.name, c.size, c.K, c.dist, R, c.t - R @ T))
    return out


def panoptic_rig(n: int = 31, seed: int = 0) -> list:
    """HD cameras like Panoptic's, in the model frame: on the dome sphere at azimuths all around and heights
    0.5-3.4 m, aimed at 1.2 m (+-0.15) over the centre, rolled by N(-1.6, 0.35) degrees, 1920x1080, fx
    1400-1630 px, Panoptic-like distortion."""
    rng = np.random.default_rng(seed)
    gold = math.pi * (3 - math.sqrt(5))
    cams = []
    for i in range(n):
        az = i * gold + rng.uniform(-0.1, 0.1)
        el = math.radians(-14 + 62 * ((i * 0.618034) % 1.0))
        c = np.array([PANOPTIC_DOME_RADIUS_M * math.cos(el) * math.cos(az),
                      PANOPTIC_DOME_RADIUS_M * math.cos(el) * math.sin(az),
                      PANOPTIC_DOME_CENTRE_M + PANOPTIC_DOME_RADIUS_M * math.sin(el)])
        R, t = look_at(c, np.array([0, 0, 1.2]) + rng.uniform(-0.15, 0.15, 3), float(rng.normal(-1.6, 0.35)))
        f = rng.uniform(1400, 1630)
        K = np.array([[f, 0, 960 + rng.uniform(-15, 15)], [0, f * 0.997, 555 + rng.uniform(-10, 10)], [0, 0, 1.0]])
        cams.append(Camera(f"{i // 24:02d}_{i % 24:02d}", (1920, 1080), K,
                           np.array([rng.uniform(-0.29, -0.21), 0.18, 0.0002, 0.0005, 0.05]), R, t))
    return cams


def home_rig(seed: int = 0, roll_deg: float = 3.0) -> list:
    """Four cameras in a room around a seated actor (webcams / phones on tripods): 2.3-3.2 m away, 1.5-2.0 m
    high, at azimuths about -60, -15, 50 and 130 degrees from the actor's front, aimed at ~0.8 m, each rolled by
    a uniform +-``roll_deg`` degrees; 1920x1080, 65-75 degree field of view."""
    rng = np.random.default_rng(seed)
    cams = []
    for i, az in enumerate((-60.0, -15.0, 50.0, 130.0)):
        a = math.radians(az + rng.uniform(-10, 10) - 90.0)                 # the actor faces -Y
        d, h = rng.uniform(2.3, 3.2), rng.uniform(1.5, 2.0)
        c = np.array([d * math.cos(a), d * math.sin(a), h])
        aim = np.array([0, -0.2, 0.8]) + rng.uniform(-0.15, 0.15, 3)
        R, t = look_at(c, aim, float(rng.uniform(-roll_deg, roll_deg)))
        f = 960 / math.tan(math.radians(rng.uniform(65, 75)) / 2)
        K = np.array([[f, 0, 960.0], [0, f, 540.0], [0, 0, 1.0]])
        cams.append(Camera(f"cam{i + 1}", (1920, 1080), K, np.zeros(5), R, t))
    return cams


def parallel_pair(seed: int = 0, baseline: float = 0.3, distance: float = 4.0) -> list:
    """Two cameras side by side looking the same way (a stereo head): their x-axes are parallel, so they
    fix the sideways tilt of up and nothing of its pitch. 1.3 m high, pitched 6 degrees down, rolls +-1 deg."""
    rng = np.random.default_rng(seed)
    cams = []
    for i, s in enumerate((-0.5, 0.5)):
        c = np.array([s * baseline, -distance, 1.3])
        R, t = look_at(c, c + [0.0, distance, -distance * math.tan(math.radians(6))], float(rng.uniform(-1, 1)))
        K = np.array([[1400.0, 0, 960], [0, 1400.0, 540], [0, 0, 1]])
        cams.append(Camera(f"cam_{i + 1}", (1920, 1080), K, np.zeros(5), R, t))
    return cams


def observe(cams_model: list, P_model: np.ndarray, Q: np.ndarray, T: np.ndarray, seed: int, fps: float = 30.0,
            noise_px: float = 1.0, bias=None) -> tuple[list, object, np.ndarray]:
    """Project a model-frame take through model-frame cameras, move both into the capture world, triangulate.

    ``bias`` = (effector index, camera a, camera b, pixels): that effector is shifted by +px/2 in camera a
    and -px/2 in camera b along a fixed image direction in every frame (two views that disagree, as
    MediaPipe's ankles do). Returns (cameras in the capture world, the Tracks2D, triangulated points (F, 5, 3)).
    """
    tr3 = Tracks3D(np.arange(len(P_model)), P_model, fps=fps)
    tracks, _ = project_capture(cams_model, tr3, noise_px=noise_px, outlier_rate=0.01, dropout_rate=0.02,
                                n_gaps=0, seed=seed)
    if bias is not None:
        e, ca, cb, px = bias
        d = np.array([math.cos(1.0), math.sin(1.0)]) * px / 2
        tracks.points[ca, :, e] += d
        tracks.points[cb, :, e] -= d
    cams = to_world(cams_model, Q, T)
    return cams, tracks, triangulate(cams, tracks).points


def _case(name, cams_model, P_model, Q, T, seed, note, **kw) -> Case:
    cams, tracks, X = observe(cams_model, P_model, Q, T, seed, **kw)
    head = np.nanmedian(P_model[:, 0], axis=0)
    return Case(name, cams, X, Q @ [0, 0, 1.0], Q @ [head[0], head[1], 0.0] + T, note, tracks)


def build(name: str, seed: int = 0, roll_deg: float = 3.0) -> Case:
    """The case called ``name`` (see CASES), drawn from ``seed``; ``roll_deg``: the home rig's roll range."""
    rng = np.random.default_rng(seed)
    if name.startswith("panoptic seated"):
        n = 31 if "31" in name else 5
        Q, T = panoptic_world(37.0 + 40 * seed, 1.5 if "tilted" in name else 0.0)
        cams = panoptic_rig(31, seed)
        if n == 5:
            cams = [cams[i] for i in (3, 6, 12, 13, 23)]
        P = seated_take(rng) + [0.3, -0.2, 0.0]
        return _case(name, cams, P, Q, T, seed, f"{n} HD cameras, Y-down world", noise_px=1.5)
    if name == "seated 4 cameras":
        Q, T = random_world(100 + seed)
        return _case(name, home_rig(seed, roll_deg), seated_take(rng), Q, T, seed,
                     f"rolls +-{roll_deg:g} deg, 4 px noise, RightFoot 45 px apart in cam1/cam2", noise_px=4.0,
                     bias=(4, 0, 1, 45.0))
    if name == "standing 4 cameras":
        Q, T = random_world(200 + seed)
        return _case(name, home_rig(seed, roll_deg), standing_take(seed), Q, T, seed,
                     f"rolls +-{roll_deg:g} deg, 2 px noise", noise_px=2.0)
    if name == "standing stereo":
        Q, T = random_world(300 + seed)
        return _case(name, stereo_rig(2, distance=4.0, baseline=1.2, center=(0, 0, 0.9), seed=seed),
                     standing_take(seed), Q, T, seed, "2 cameras 1.2 m apart, 4 m away, rolls +-1 deg")
    if name == "standing parallel pair":
        Q, T = random_world(500 + seed)
        return _case(name, parallel_pair(seed), standing_take(seed), Q, T, seed, "2 cameras 0.3 m apart, same axis")
    if name == "walk stereo":
        Q, T = random_world(400 + seed)
        return _case(name, stereo_rig(2, distance=4.5, baseline=1.2, center=(0, 0, 0.9), seed=seed),
                     make_motion(8.0, 30.0, seed, kind="mixed").points, Q, T, seed, "core.sample mixed programme")
    raise KeyError(name)


CASES = ("panoptic seated 31", "panoptic seated 5", "panoptic seated 31 tilted", "seated 4 cameras",
         "standing 4 cameras", "standing stereo", "standing parallel pair", "walk stereo")
"""Every case :func:`build` knows."""


def up_error_deg(alignment, case: Case) -> float:
    """Angle between the alignment's up and the true up, degrees."""
    return math.degrees(math.acos(float(np.clip(alignment.up_capture @ case.up, -1, 1))))


def floor_error_m(alignment, case: Case) -> float:
    """Height of the true floor under the actor in the aligned frame (0 = right), metres."""
    return float(alignment.rotation[2] @ case.floor_point + alignment.translation[2])
