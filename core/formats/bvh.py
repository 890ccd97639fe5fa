# SPDX-License-Identifier: GPL-3.0-or-later
"""BVH reader: hierarchy, channels and motion, vectorised forward kinematics, mocap end effectors."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..data import Tracks3D
from ..errors import FormatError
from ..names import EFFECTORS

CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
"""The six channel names a BVH file may list (matched without regard to case)."""

CMU_SCALE = 0.056444
"""Metres per CMU length unit: (1 / 0.45) x 2.54 cm (mocap.cs.cmu.edu)."""


@dataclass(frozen=True)
class Bvh:
    """The contents of a BVH file, in file units and degrees.

    Attributes
    ----------
    names : tuple of str
        Joint names in file order (parents come before their children). An ``End Site`` becomes a
        joint named ``"<parent>_End"`` (``"<parent>_End2"``, ... if a parent has several) with no channels.
    parents : array of int, shape (J,)
        Index of each joint's parent in ``names``; -1 for a root.
    offsets : array, shape (J, 3)
        OFFSET of each joint from its parent, file units.
    channels : tuple of tuple of str
        Channel names per joint, in the order the file states them (canonical spelling, e.g. ``"Zrotation"``).
    channel_start : array of int, shape (J,)
        Column of each joint's first channel in ``motion``.
    end_site : tuple of bool
        True for the joints that came from an ``End Site``.
    motion : array, shape (F, n_channels)
        One row per frame; positions in file units, rotations in degrees.
    frame_time : float
        Seconds per frame.
    source : str
        The file read, for messages.
    """

    names: tuple
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple
    channel_start: np.ndarray
    end_site: tuple
    motion: np.ndarray
    frame_time: float
    source: str = ""
    meta: dict = field(default_factory=dict, compare=False)

    @property
    def n_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        """Frames per second, ``1 / frame_time`` (rounded to an integer when within 0.01 of one)."""
        f = 1.0 / self.frame_time
        return float(round(f)) if abs(f - round(f)) < 0.01 else f

    def index(self, name: str) -> int:
        """Index of joint ``name``; FormatError naming the file when it is absent."""
        try:
            return self.names.index(name)
        except ValueError:
            raise FormatError(f"no joint named '{name}' (joints: {', '.join(n for n in self.names)})",
                              path=self.source or None) from None


# ---------------------------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------------------------

def _tokens(text: str) -> list:
    """(token, line number) pairs of the hierarchy part; braces are tokens even when glued to words."""
    out = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        for tok in line.replace("{", " { ").replace("}", " } ").split():
            out.append((tok, lineno))
    return out


def read_bvh(path: str | Path) -> Bvh:
    """Read a BVH file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Bvh
        Hierarchy and motion in file units and degrees. Any channel order per joint is kept as
        the file states it; several roots are allowed; ``End Site`` blocks become channel-less joints.

    Raises
    ------
    FormatError
        Naming the file and the line of the first problem (unknown keyword, bad number, wrong
        channel count, a motion row with the wrong number of values, too few frames, ...).
    """
    from ..fileio import read_text

    p = Path(path)
    src = str(p)
    text = read_text(p)
    lines = text.splitlines()
    motion_line = None
    for i, line in enumerate(lines):
        if line.strip().upper() == "MOTION":
            motion_line = i
            break
    if motion_line is None:
        raise FormatError("no MOTION section (a BVH file has HIERARCHY, then MOTION)", path=src,
                          where=f"line {len(lines)}")
    toks = _tokens("\n".join(lines[:motion_line]))
    names, parents, offsets, channels, ends = [], [], [], [], []
    pos = 0

    def err(msg: str, lineno: int) -> FormatError:
        return FormatError(msg, path=src, where=f"line {lineno}")

    def take(expect: str | None = None):
        nonlocal pos
        if pos >= len(toks):
            last = toks[-1][1] if toks else 1
            raise err(f"unexpected end of the hierarchy{'' if expect is None else f', expected {expect!r}'}", last)
        tok, ln = toks[pos]
        pos += 1
        if expect is not None and tok.upper() != expect.upper():
            raise err(f"expected {expect!r}, found {tok!r}", ln)
        return tok, ln

    def number(what: str) -> float:
        tok, ln = take()
        try:
            v = float(tok)
        except ValueError:
            raise err(f"{what}: {tok!r} is not a number", ln) from None
        if not np.isfinite(v):
            raise err(f"{what}: {tok!r} is not finite", ln)
        return v

    def joint(name: str, parent: int, ln_name: int) -> None:
        idx = len(names)
        names.append(name)
        parents.append(parent)
        offsets.append(None)
        channels.append(())
        ends.append(False)
        take("{")
        n_end = 0
        while True:
            tok, ln = take()
            key = tok.upper()
            if key == "}":
                break
            if key == "OFFSET":
                offsets[idx] = [number(f"OFFSET of '{name}'") for _ in range(3)]
            elif key == "CHANNELS":
                ctok, cln = take()
                try:
                    n = int(ctok)
                except ValueError:
                    raise err(f"CHANNELS of '{name}': count {ctok!r} is not an integer", cln) from None
                if not 0 <= n <= 6:
                    raise err(f"CHANNELS of '{name}': count must be 0..6, got {n}", cln)
                chans = []
                for _ in range(n):
                    c, cl = take()
                    canon = next((k for k in CHANNEL_NAMES if k.lower() == c.lower()), None)
                    if canon is None:
                        raise err(f"CHANNELS of '{name}': unknown channel {c!r} "
                                  f"(expected one of {', '.join(CHANNEL_NAMES)})", cl)
                    if canon in chans:
                        raise err(f"CHANNELS of '{name}': {canon} listed twice", cl)
                    chans.append(canon)
                channels[idx] = tuple(chans)
            elif key == "JOINT":
                jn, jl = take()
                joint(jn, idx, jl)
            elif key == "END":
                take("Site")
                n_end += 1
                end_name = f"{name}_End" + ("" if n_end == 1 else str(n_end))
                e_idx = len(names)
                names.append(end_name)
                parents.append(idx)
                channels.append(())
                ends.append(True)
                offsets.append(None)
                take("{")
                take("OFFSET")
                offsets[e_idx] = [number(f"OFFSET of the End Site of '{name}'") for _ in range(3)]
                take("}")
            else:
                raise err(f"unexpected {tok!r} inside joint '{name}' (expected OFFSET, CHANNELS, JOINT, "
                          "End Site or '}')", ln)
        if offsets[idx] is None:
            raise err(f"joint '{name}' has no OFFSET", ln_name)

    take("HIERARCHY")
    if pos >= len(toks):
        raise err("the hierarchy is empty (expected ROOT)", toks[-1][1])
    while pos < len(toks):
        tok, ln = take()
        if tok.upper() != "ROOT":
            raise err(f"expected ROOT, found {tok!r}", ln)
        rn, rl = take()
        joint(rn, -1, rl)
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise FormatError(f"joint names must be unique, repeated: {', '.join(dup)}", path=src)

    starts = np.cumsum([0] + [len(c) for c in channels])
    n_ch = int(starts[-1])

    # MOTION: "Frames: n", "Frame Time: t", then the rows
    def header(i: int, label: str) -> str:
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            raise err(f"missing '{label}' after MOTION", len(lines))
        line = lines[i].strip()
        if not line.lower().replace(" ", "").startswith(label.lower().replace(" ", "")) or ":" not in line:
            raise err(f"expected '{label} ...', found {line[:40]!r}", i + 1)
        return line.split(":", 1)[1].strip(), i

    v, i_frames = header(motion_line + 1, "Frames:")
    try:
        n_frames = int(v)
    except ValueError:
        raise err(f"frame count {v!r} is not an integer", i_frames + 1) from None
    if n_frames < 0:
        raise err(f"frame count must be >= 0, got {n_frames}", i_frames + 1)
    v, i_time = header(i_frames + 1, "Frame Time:")
    try:
        frame_time = float(v)
    except ValueError:
        raise err(f"frame time {v!r} is not a number", i_time + 1) from None
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise err(f"frame time must be a positive number of seconds, got {v!r}", i_time + 1)

    rows = []
    for i in range(i_time + 1, len(lines)):
        line = lines[i].split()
        if not line:
            continue
        if len(rows) == n_frames:
            raise err(f"more motion rows than 'Frames: {n_frames}' announces", i + 1)
        if len(line) != n_ch:
            raise err(f"motion row {len(rows)} has {len(line)} values, the hierarchy has {n_ch} channels", i + 1)
        try:
            row = [float(x) for x in line]
        except ValueError:
            bad = next(x for x in line if not _is_float(x))
            raise err(f"motion row {len(rows)}: {bad!r} is not a number", i + 1) from None
        rows.append(row)
    if len(rows) != n_frames:
        raise err(f"'Frames: {n_frames}' but the file holds {len(rows)} motion rows", len(lines))
    motion = np.array(rows, dtype=np.float64).reshape(n_frames, n_ch)
    if not np.all(np.isfinite(motion)):
        f_bad = int(np.argwhere(~np.isfinite(motion))[0, 0])
        raise FormatError(f"motion row {f_bad} holds NaN or inf", path=src)
    return Bvh(names=tuple(names), parents=np.array(parents, dtype=np.int64),
               offsets=np.array(offsets, dtype=np.float64).reshape(-1, 3), channels=tuple(channels),
               channel_start=starts[:-1].astype(np.int64), end_site=tuple(ends), motion=motion,
               frame_time=frame_time, source=src)


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


# ---------------------------------------------------------------------------------------------
# forward kinematics
# ---------------------------------------------------------------------------------------------

def axis_rotation(axis: str, degrees: np.ndarray) -> np.ndarray:
    """Rotation matrices about the X, Y or Z axis, shape (..., 3, 3), for angles in degrees."""
    a = np.radians(np.asarray(degrees, dtype=np.float64))
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    if axis == "X":
        m = [[o, z, z], [z, c, -s], [z, s, c]]
    elif axis == "Y":
        m = [[c, z, s], [z, o, z], [-s, z, c]]
    elif axis == "Z":
        m = [[c, -s, z], [s, c, z], [z, z, o]]
    else:
        raise ValueError(f"axis must be 'X', 'Y' or 'Z', got {axis!r}")
    return np.stack([np.stack(r, axis=-1) for r in m], axis=-2)


def bvh_local_transforms(bvh: Bvh) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame local rotation and translation of every joint.

    Returns
    -------
    R : array, shape (F, J, 3, 3)
        ``R = R_axis1 @ R_axis2 @ R_axis3`` for rotation channels listed as ``axis1 axis2 axis3``
        (intrinsic rotations, the BVH convention).
    T : array, shape (F, J, 3), file units
        ``offset + (Xposition, Yposition, Zposition)`` (missing position channels count as 0).
    """
    F, J = bvh.n_frames, len(bvh.names)
    R = np.broadcast_to(np.eye(3), (F, J, 3, 3)).copy()
    T = np.broadcast_to(bvh.offsets, (F, J, 3)).copy()
    for j, chans in enumerate(bvh.channels):
        c0 = int(bvh.channel_start[j])
        for k, ch in enumerate(chans):
            col = bvh.motion[:, c0 + k]
            axis = ch[0]
            if ch.endswith("position"):
                T[:, j, "XYZ".index(axis)] += col
            else:
                R[:, j] = R[:, j] @ axis_rotation(axis, col)
    return R, T


def bvh_world_positions(bvh: Bvh, joints=None) -> np.ndarray:
    """World positions of joints by forward kinematics, vectorised over frames.

    Each joint's local transform is ``translate(offset + position channels) @ rotation`` with the
    rotation channels applied in the order the file lists them (``Zrotation Yrotation Xrotation``
    gives ``R = Rz @ Ry @ Rx``); a joint's world transform is its parent's world transform times its
    local one.

    Parameters
    ----------
    bvh : Bvh
    joints : sequence of str, optional
        Names of the joints to return (End Sites as ``"<parent>_End"``); all joints when None.

    Returns
    -------
    array, shape (F, len(joints), 3), file units (no scaling, the file's axes)
    """
    R_loc, T_loc = bvh_local_transforms(bvh)
    F, J = bvh.n_frames, len(bvh.names)
    R_w = np.empty_like(R_loc)
    P_w = np.empty_like(T_loc)
    for j in range(J):
        p = int(bvh.parents[j])
        if p < 0:
            R_w[:, j] = R_loc[:, j]
            P_w[:, j] = T_loc[:, j]
        else:
            R_w[:, j] = R_w[:, p] @ R_loc[:, j]
            P_w[:, j] = P_w[:, p] + np.einsum("fab,fb->fa", R_w[:, p], T_loc[:, j])
    if joints is None:
        return P_w
    idx = [bvh.index(n) for n in joints]
    return P_w[:, idx]


# ---------------------------------------------------------------------------------------------
# mocap clips (CMU, SFU, any BVH with the usual joint names) -> the five effectors in the model frame
# ---------------------------------------------------------------------------------------------

MOCAP_EFFECTOR_JOINTS = (
    ("Head", ("Head",)),
    ("LeftHand", ("LeftWrist", "LeftHand")),
    ("RightHand", ("RightWrist", "RightHand")),
    ("LeftFoot", ("LeftAnkle", "LeftFoot")),
    ("RightFoot", ("RightAnkle", "RightFoot")),
)
"""Effector -> candidate joints, first present wins. The CMU 131_* skeletons have LeftWrist/LeftAnkle
(their LeftHand does not exist, 'lhand' is the palm); CMU 01_01 and the SFU (MotionBuilder) skeletons have
LeftHand/LeftFoot (their wrist and ankle)."""

MOCAP_BODY_JOINTS = (
    ("LeftShoulder", ("LeftArm", "LeftShoulder")),
    ("RightShoulder", ("RightArm", "RightShoulder")),
    ("LeftElbow", ("LeftForeArm", "LeftElbow")),
    ("RightElbow", ("RightForeArm", "RightElbow")),
    ("LeftHip", ("LeftUpLeg", "LeftHip")),
    ("RightHip", ("RightUpLeg", "RightHip")),
    ("LeftKnee", ("LeftLeg", "LeftKnee")),
    ("RightKnee", ("RightLeg", "RightKnee")),
    ("LeftToe", ("LeftToeBase", "LeftToe")),
    ("RightToe", ("RightToeBase", "RightToe")),
)
"""The other joints a test or benchmark compares with (true shoulders, elbows, hips, knees, toes); the naming trap
of the CMU 131_* files (``LeftShoulder`` is the upper-arm joint, ``LeftHip`` the thigh joint) is why ``LeftArm`` and
``LeftUpLeg`` come first: where they exist, ``LeftShoulder`` is the clavicle."""

CMU_TPOSE_FIRST = ("01_01",)
"""CMU clips whose frame 0 is an added T-pose (not motion), by file stem."""

UNIT_CANDIDATES = (("metre", 1.0), ("centimetre", 0.01), ("inch", 0.0254), ("CMU unit", CMU_SCALE))
"""Length units a BVH file may be in (name, metres per unit), told apart by the skeleton's leg length."""

LEG_LENGTH_M = 0.85
"""A typical adult's leg (hip joint to ankle), metres: the unit that brings the file's leg nearest to it wins."""

Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""(x, y, z) Y-up -> (x, -z, y) Z-up: a rotation of +90 degrees about X (a proper rotation)."""


def _descendants(bvh: Bvh, j: int) -> list:
    out, stack = [], [j]
    while stack:
        k = stack.pop()
        out.append(k)
        stack.extend(int(c) for c in np.flatnonzero(bvh.parents == k))
    return out


def _joint_map(bvh: Bvh, table, path: Path, required: bool = True) -> dict:
    mapping = {}
    for role, candidates in table:
        hit = next((c for c in candidates if c in bvh.names), None)
        if hit is None:
            if required:
                raise FormatError(f"no joint for {role} (looked for {', '.join(candidates)})", path=str(path))
            continue
        mapping[role] = hit
    return mapping


def bvh_unit_scale(bvh: Bvh, hip: str, ankle: str) -> tuple[float, str]:
    """Metres per file unit, chosen among UNIT_CANDIDATES by the rest leg length (hip joint -> ankle)."""
    chain = []
    j = bvh.index(ankle)
    stop = bvh.index(hip)
    while j != stop and j >= 0:
        chain.append(j)
        j = int(bvh.parents[j])
    if j != stop:
        raise FormatError(f"joint '{ankle}' is not below '{hip}'", path=bvh.source or None)
    leg = float(sum(np.linalg.norm(bvh.offsets[k]) for k in chain))
    if not leg > 0:
        raise FormatError("the skeleton's leg has no length", path=bvh.source or None)
    name, scale = min(UNIT_CANDIDATES, key=lambda u: abs(np.log(leg * u[1] / LEG_LENGTH_M)))
    return scale, name


def mocap_effectors(path: str | Path, drop_first: bool | None = None, scale: float | None = None,
                    fps: float | None = None) -> Tracks3D:
    """The five end effectors of a mocap BVH clip (CMU, SFU, ...) in the model frame (Z up, metres, floor z = 0,
    facing -Y).

    Steps:

    1. forward kinematics of the clip (file units, Y up);
    2. Y up -> Z up by a +90 degree rotation about X (``(x, y, z) -> (x, -z, y)``), metres = value x ``scale``
       (default: the unit of UNIT_CANDIDATES that gives the skeleton a leg nearest LEG_LENGTH_M: CMU units for the
       CMU clips, inches for the SFU clips);
    3. the floor: for every frame the lowest point of either foot chain (ankle, toe, toe End Site),
       then the 2nd percentile of that over the take (robust to a few bad frames; nothing else is
       subtracted) becomes z = 0. The foot effectors (ankles) therefore stand a few centimetres
       above the floor, as the model's feet do (``core.body.standing_foot_height``);
    4. a rotation about Z (about the world origin, no horizontal translation) so the actor faces -Y
       with +X its left at the start: the left direction is the median over the first second of
       ``(LeftHand - RightHand) + (LeftFoot - RightFoot)`` projected on the floor, and it is turned
       onto +X;
    5. with ``fps`` below the clip's rate, every n-th frame (n = clip fps / fps, a whole number) is kept and the
       frames are renumbered 0, 1, 2, ... (a capture at that rate).

    Parameters
    ----------
    path : str or Path
        A BVH file (``../shared/data/mocap/cmu/*.bvh``, ``../shared/data/mocap/sfu/*.bvh``).
    drop_first : bool, optional
        Drop frame 0 (an added T-pose). Default: True for the clips in ``CMU_TPOSE_FIRST`` (01_01).
    scale : float, optional
        Metres per file unit (default: detected, see step 2).
    fps : float, optional
        Frame rate to subsample to; it must divide the clip's rate (120 -> 60, 40, 30, 24, ...).

    Returns
    -------
    Tracks3D
        ``frames`` are the BVH frame indices kept (01_01 starts at 1; renumbered from 0 when subsampled), ``fps``
        the rate. ``meta`` holds ``joints`` (effector -> BVH joint), ``floor`` (the subtracted height, metres,
        after the axis change), ``yaw_deg`` (the rotation about Z applied), ``scale``, ``unit``, ``step`` (frames
        of the clip per frame kept), ``foot_points`` (F, n, 3): every joint of both foot chains (ankles, toes, toe
        ends), and ``body`` (dict of MOCAP_BODY_JOINTS role -> (F, 3)): the true shoulders, elbows, hips, knees and
        toes, all in the same frame as ``points``.
    """
    p = Path(path)
    bvh = read_bvh(p)
    if drop_first is None:
        drop_first = p.stem in CMU_TPOSE_FIRST
    mapping = _joint_map(bvh, MOCAP_EFFECTOR_JOINTS, p)
    body_map = _joint_map(bvh, MOCAP_BODY_JOINTS, p, required=False)
    unit = "given"
    if scale is None:
        if "LeftHip" not in body_map:
            raise FormatError("cannot tell the length unit: no hip joint (give scale=)", path=str(p))
        scale, unit = bvh_unit_scale(bvh, body_map["LeftHip"], mapping["LeftFoot"])
    foot_chain = sorted(set(_descendants(bvh, bvh.index(mapping["LeftFoot"])))
                        | set(_descendants(bvh, bvh.index(mapping["RightFoot"]))))
    eff_idx = [bvh.index(mapping[e]) for e in EFFECTORS]
    body_idx = {role: bvh.index(name) for role, name in body_map.items()}
    P = bvh_world_positions(bvh)
    first = 1 if drop_first else 0
    if bvh.n_frames - first < 1:
        raise FormatError("the clip has no motion frames", path=str(p))
    P = P[first:] @ Y_UP_TO_Z_UP.T * scale
    floor = float(np.percentile(P[:, foot_chain, 2].min(axis=1), 2.0))
    P[..., 2] -= floor
    eff = P[:, eff_idx]

    n0 = max(1, min(eff.shape[0], int(round(bvh.fps))))
    left = (eff[:n0, 1] - eff[:n0, 2]) + (eff[:n0, 3] - eff[:n0, 4])
    ang = np.arctan2(left[:, 1], left[:, 0])
    ang0 = float(np.angle(np.mean(np.exp(1j * ang))))           # a reference against wrap-around
    yaw_left = ang0 + float(np.median(np.angle(np.exp(1j * (ang - ang0)))))
    yaw = -yaw_left                                              # turn "left" onto +X
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    P = P @ Rz.T
    frames = np.arange(first, bvh.n_frames)
    rate = bvh.fps
    step = 1
    if fps is not None and fps != rate:
        ratio = rate / float(fps)
        step = int(round(ratio))
        if not (fps > 0 and step >= 1 and abs(ratio - step) < 1e-6):
            raise FormatError(f"cannot subsample {rate:g} fps to {fps:g} fps: the rate must divide the clip's",
                              path=str(p))
        P = P[::step]
        frames = np.arange(P.shape[0])
        rate = float(fps)
    return Tracks3D(frames=frames, points=P[:, eff_idx].copy(), fps=rate, source=str(p),
                    meta={"joints": mapping, "floor": floor, "yaw_deg": float(np.degrees(yaw)), "scale": scale,
                          "unit": unit, "step": step, "foot_points": P[:, foot_chain].copy(),
                          "body": {role: P[:, j].copy() for role, j in body_idx.items()}})
