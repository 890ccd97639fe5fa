# SPDX-License-Identifier: GPL-3.0-or-later
"""Measure a character from its rig at rest: joint positions, facing, the core Body and the rest channels.

Everything is read from the REST pose in WORLD space: ``bone.head_local`` / ``tail_local`` (armature
space) through the armature object's ``matrix_world`` (rotation and any scale included; the pose is
ignored). World units are taken as metres. The joints are the heads of the mapped bones:

    shoulder = upper arm head, elbow = forearm head, wrist = hand head,
    hip = thigh head, knee = shin head, ankle = foot head,
    Head effector = midpoint of the head bone's head and the head top (HeadEnd's head if mapped, else
    the head bone's tail).

The floor is the lowest world z of the foot bones and their descendants (toes, heel, toe end): bones,
not the skinned mesh, so a rig without a mesh measures the same. The facing: the model's +X (the
character's left) is the direction from the right shoulder to the left shoulder projected on the
floor, Z is world up, Y = Z x X (so the character faces -Y in the model frame).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...core.body import Body
from ...core.errors import InputError
from ...core.names import EFFECTORS, LIMB_ROOTS
from . import bonemap

# joint name -> role whose bone HEAD is the joint (the Head effector is computed separately).
JOINT_ROLES = {
    "LeftShoulder": "LeftUpperArm", "LeftElbow": "LeftForearm", "LeftHand": "LeftHand",
    "RightShoulder": "RightUpperArm", "RightElbow": "RightForearm", "RightHand": "RightHand",
    "LeftHip": "LeftThigh", "LeftKnee": "LeftShin", "LeftFoot": "LeftFoot",
    "RightHip": "RightThigh", "RightKnee": "RightShin", "RightFoot": "RightFoot",
    "Root": "root",
}
SEGMENT_JOINTS = {
    "LeftUpperArm": ("LeftShoulder", "LeftElbow"), "LeftForearm": ("LeftElbow", "LeftHand"),
    "RightUpperArm": ("RightShoulder", "RightElbow"), "RightForearm": ("RightElbow", "RightHand"),
    "LeftThigh": ("LeftHip", "LeftKnee"), "LeftShin": ("LeftKnee", "LeftFoot"),
    "RightThigh": ("RightHip", "RightKnee"), "RightShin": ("RightKnee", "RightFoot"),
}
MIN_LENGTH = 1e-4
"""Segments (and the shoulder span) shorter than this many metres are an error."""


class RigError(InputError):
    """A rig that cannot be measured: a role without a bone, a bone the armature lacks, a zero-length
    segment or a degenerate facing. The message names the role and the bone to fix."""


@dataclass(frozen=True)
class RigMeasurement:
    """A character measured from its rest pose.

    Attributes
    ----------
    armature : str
        Name of the armature object.
    mapping : dict of str -> str
        role -> bone used.
    body : Body
        head_height above the floor, head -> shoulder/hip offsets (model frame) and segment lengths, metres.
    joints : dict of str -> array, shape (3,)
        World rest positions: ``Head`` (the effector), ``HeadTop``, ``Root`` (root bone head), shoulders,
        elbows, hands (wrists), hips, knees and feet (ankles): keys "LeftShoulder", "LeftElbow",
        "LeftHand", ..., "LeftHip", "LeftKnee", "LeftFoot", ...
    floor_z : float
        World z of the floor under the rig (lowest point of the foot bones).
    model_to_world : array, shape (3, 3)
        Rotation W with ``v_world = W v_model`` (columns: the model's X, Y, Z in world).
    origin : array, shape (3,)
        World position of the model origin: the floor point under the rest Head effector, so the rest
        Head is at (0, 0, head_height) in the model frame.
    rest_channels : array, shape (15,) or None
        The rest pose as the paper's 15 channels (core.solver.ik.solve_ik of the rest effectors in the model
        frame); None when the IK could not be imported.
    rest_flags : array of int, shape (4,) or None
        solve_ik's per-limb flags for the rest pose (0 = exact inside the joint limits).
    """

    armature: str
    mapping: dict
    body: Body
    joints: dict
    floor_z: float
    model_to_world: np.ndarray
    origin: np.ndarray
    rest_channels: np.ndarray | None = None
    rest_flags: np.ndarray | None = None
    notes: list = field(default_factory=list)

    def world_to_model(self, p_world: np.ndarray) -> np.ndarray:
        """Points (..., 3) from world to the model frame."""
        return (np.asarray(p_world, dtype=np.float64) - self.origin) @ self.model_to_world

    def model_to_world_points(self, p_model: np.ndarray) -> np.ndarray:
        """Points (..., 3) from the model frame to world."""
        return np.asarray(p_model, dtype=np.float64) @ self.model_to_world.T + self.origin

    def rest_effectors_model(self) -> np.ndarray:
        """The five effectors at rest in the model frame, shape (5, 3), EFFECTORS order."""
        return self.world_to_model(np.array([self.joints[e] for e in EFFECTORS]))


def _check_mapping(armature_obj, mapping: dict) -> None:
    bones = armature_obj.data.bones
    name = armature_obj.name
    for role in bonemap.ROLES:
        if not mapping.get(role):
            raise RigError(f"armature '{name}': role '{role}' has no bone; map it (Retarget > Bone Mapping)")
    for role in bonemap.ALL_ROLES:
        bone = mapping.get(role)
        if bone and bones.get(bone) is None:
            raise RigError(f"armature '{name}': bone '{bone}' (role '{role}') is not in the armature")
    unknown = sorted(set(mapping) - set(bonemap.ALL_ROLES))
    if unknown:
        raise RigError(f"armature '{name}': unknown role(s) {', '.join(unknown)} in the bone mapping")


def _descendant_names(bone) -> list:
    out, stack = [], [bone]
    while stack:
        b = stack.pop()
        out.append(b.name)
        stack.extend(b.children)
    return out


def measure_rig(armature_obj, mapping: dict, *, compute_rest_channels: bool = True) -> RigMeasurement:
    """Measure an armature object at rest, in world space.

    Parameters
    ----------
    armature_obj : bpy.types.Object
        An armature object (any object transform: rotation, non-uniform scale, parenting).
    mapping : dict of str -> str
        role -> bone (bonemap.ROLES required, HeadEnd optional).
    compute_rest_channels : bool
        Also solve the rest pose for the 15 channels (core.solver.ik).

    Returns
    -------
    RigMeasurement

    Raises
    ------
    RigError
        A role without a bone, a bone missing from the armature, a segment (or head) of zero length,
        shoulders on top of each other seen from above, or a head not above the floor.
    """
    if armature_obj is None or getattr(armature_obj, "type", None) != "ARMATURE":
        raise RigError(f"'{getattr(armature_obj, 'name', armature_obj)}' is not an armature object")
    _check_mapping(armature_obj, mapping)
    name = armature_obj.name
    bones = armature_obj.data.bones
    try:  # matrix_world is only current after a depsgraph update
        import bpy

        if bpy.context.view_layer.objects.get(name) is armature_obj:
            bpy.context.view_layer.update()
    except (ImportError, AttributeError, RuntimeError):
        pass
    mw = np.array(armature_obj.matrix_world, dtype=np.float64)
    lin, loc = mw[:3, :3], mw[:3, 3]

    def world(v) -> np.ndarray:
        return lin @ np.array(v, dtype=np.float64) + loc

    joints = {j: world(bones[mapping[r]].head_local) for j, r in JOINT_ROLES.items()}
    head_bone = bones[mapping["head"]]
    head_base = world(head_bone.head_local)
    if mapping.get("HeadEnd"):
        head_top, top_what = world(bones[mapping["HeadEnd"]].head_local), f"HeadEnd bone '{mapping['HeadEnd']}' head"
    else:
        head_top, top_what = world(head_bone.tail_local), f"head bone '{head_bone.name}' tail"
    if np.linalg.norm(head_top - head_base) < MIN_LENGTH:
        raise RigError(f"armature '{name}': the {top_what} is on the head bone's head: the head has no size "
                       f"(role 'head', bone '{head_bone.name}')")
    joints["HeadTop"] = head_top
    joints["Head"] = 0.5 * (head_base + head_top)

    for seg, (a, b) in SEGMENT_JOINTS.items():
        if np.linalg.norm(joints[b] - joints[a]) < MIN_LENGTH:
            ra, rb = JOINT_ROLES[a], JOINT_ROLES[b]
            raise RigError(f"armature '{name}': segment {seg} has zero length: the heads of '{mapping[ra]}' "
                           f"(role '{ra}') and '{mapping[rb]}' (role '{rb}') coincide")

    foot_points = []
    for role in ("LeftFoot", "RightFoot"):
        for bn in _descendant_names(bones[mapping[role]]):
            b = bones[bn]
            foot_points += [world(b.head_local), world(b.tail_local)]
    floor_z = float(min(p[2] for p in foot_points))

    x = joints["LeftShoulder"] - joints["RightShoulder"]
    x[2] = 0.0
    span = float(np.linalg.norm(x))
    if span < MIN_LENGTH:
        raise RigError(f"armature '{name}': the shoulders ('{mapping['LeftUpperArm']}', "
                       f"'{mapping['RightUpperArm']}') are on top of each other seen from above: "
                       "cannot tell which way the character faces")
    x /= span
    z = np.array([0.0, 0.0, 1.0])
    y = np.cross(z, x)
    w = np.column_stack([x, y, z])

    head = joints["Head"]
    head_height = float(head[2] - floor_z)
    if head_height <= MIN_LENGTH:
        raise RigError(f"armature '{name}': the head (bone '{head_bone.name}') is not above the floor "
                       f"(lowest foot point z = {floor_z:.4g}); is the rig upside down?")
    offsets = {k: w.T @ (joints[k] - head) for k in LIMB_ROOTS}
    lengths = {seg: float(np.linalg.norm(joints[b] - joints[a])) for seg, (a, b) in SEGMENT_JOINTS.items()}
    body = Body(head_height, offsets, lengths)
    origin = np.array([head[0], head[1], floor_z])
    m = RigMeasurement(name, dict(mapping), body, joints, floor_z, w, origin)
    if compute_rest_channels:
        m = _with_rest_channels(m)
    return m


def _with_rest_channels(m: RigMeasurement) -> RigMeasurement:
    """The measurement with rest_channels (and rest_flags) from core.solver.ik.solve_ik."""
    try:
        from ...core.solver.ik import solve_ik
    except ImportError as e:  # the IK is part of the core; keep measuring without it
        return RigMeasurement(m.armature, m.mapping, m.body, m.joints, m.floor_z, m.model_to_world, m.origin,
                              None, None, m.notes + [f"rest channels not computed: {e}"])
    channels, flags = solve_ik(m.rest_effectors_model()[None], m.body)
    return RigMeasurement(m.armature, m.mapping, m.body, m.joints, m.floor_z, m.model_to_world, m.origin,
                          channels[0], flags[0], list(m.notes))
