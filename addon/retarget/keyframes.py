# SPDX-License-Identifier: GPL-3.0-or-later
"""Write a Motion's 15 channels onto an armature as one new action of Bezier keys (docs/retarget.md).

Keys go at the fitted spline's keyframes. Each bone channel (root location, limb bone quaternion or Euler
components) is a function f(t) of the spline; its key stores f and its handles f' (at t -+ h/3), so every F-curve
segment is the cubic Hermite of f between keys. The root location is linear in HeadX/Y/Z, hence exact; the limb
rotations are not, so the deviation of the rig's effectors from core FK is computed at every frame before
anything is written, and keys are added at the middle of each interval whose deviation exceeds the budget
until none does (``keys_added`` reports how many).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import bpy
import numpy as np

from ...core.errors import InputError
from ...core.solver.kinematics import BEND_SIGN, forward_kinematics
from ...core.names import EFFECTORS, LIMBS
from ..common import anim
from . import bonemap
from . import rigmath as rm
from .bonemap import CHAINS

DEFAULT_TOLERANCE_MM = 1.0
"""Deviation budget per effector and frame for the key rule: half the 2 mm the product promises."""
MAX_REFINEMENTS = 8
ROTATION_MODES = ("QUATERNION",) + rm.EULER_ORDERS


class RetargetError(InputError):
    """A rig or motion the retarget cannot write: the message names the bone or the input to fix."""


@dataclass
class RetargetResult:
    """What one retarget wrote and how closely the rig follows core FK.

    Attributes
    ----------
    action_name : str
    armature : str
    keys_written : int
        Keyframe points written over all F-curves (hold keys included).
    fcurves : int
    frames : (int, int)
        First and last frame of the motion.
    keyframes : int
        Keyframes of the fitted spline.
    keys_added : dict of str -> int
        Extra key times per limb added so that the deviation budget holds (0 = the spline's keys sufficed).
    max_deviation_mm, rms_deviation_mm : float
        Rig effectors (from the written F-curves, evaluated by Blender at every frame) against core FK of the
        spline with the measured body; all five effectors.
    per_effector_max_mm : dict of str -> float
    predicted_max_mm : float
        The same figure from the numpy model of the curves, before writing.
    timings : dict of str -> float, seconds (compute, write, verify, total)
    warnings : list of str
    protected_previous : str or None
        The previously assigned action, when its fake user was set to keep it from being dropped on save.
    """

    action_name: str
    armature: str
    keys_written: int
    fcurves: int
    frames: tuple
    keyframes: int
    keys_added: dict
    max_deviation_mm: float
    rms_deviation_mm: float
    per_effector_max_mm: dict
    predicted_max_mm: float
    timings: dict
    warnings: list = field(default_factory=list)
    protected_previous: str | None = None

    def summary(self) -> str:
        added = sum(self.keys_added.values())
        return (f"'{self.action_name}' on '{self.armature}': {self.keys_written} keys on {self.fcurves} F-curves, "
                f"frames {self.frames[0]}-{self.frames[1]}, {self.keyframes} keyframes (+{added} added), "
                f"effector deviation max {self.max_deviation_mm:.3f} mm, RMS {self.rms_deviation_mm:.3f} mm, "
                f"{self.timings.get('total', 0.0):.2f} s")


# -- reading the rig (names and numpy only leave this section) -------------------------------------

@dataclass
class _Curve:
    bone: str
    prop: str            # "location" | "rotation_quaternion" | "rotation_euler" | "rotation_axis_angle"
    index: int
    times: np.ndarray
    values: np.ndarray
    slopes: np.ndarray | None = None   # None: a constant hold key


def _ancestors(bone) -> list:
    out, b = [], bone.parent
    while b is not None:
        out.append(b)
        b = b.parent
    return out


def _between(lower, upper) -> list | None:
    """Bones strictly between ``lower`` and its ancestor ``upper`` (None when upper is not an ancestor)."""
    out = []
    for b in _ancestors(lower):
        if b.name == upper.name:
            return out
        out.append(b)
    return None


def _read_rig(obj, mapping: dict) -> dict:
    bones = obj.data.bones
    arm = obj.name
    for role in ("root", "head") + tuple(r for chain in CHAINS for r in chain):
        name = mapping.get(role)
        if not name or bones.get(name) is None:
            raise RetargetError(f"armature '{arm}': role '{role}' has no bone" if not name else
                                f"armature '{arm}': bone '{name}' (role '{role}') is not in the armature")
    root = bones[mapping["root"]]
    if root.use_connect:
        raise RetargetError(f"armature '{arm}': root bone '{root.name}' is connected to its parent "
                            f"'{root.parent.name}', so its location cannot move; map role 'root' to an "
                            "unconnected bone (the hips or the rig's top bone)")
    hold_rot: dict = {}   # bone -> also hold rotation (True) or location only (False)
    for b in _ancestors(root):
        hold_rot[b.name] = True
    hold_rot[root.name] = True   # the trunk does not rotate
    head = bones[mapping["head"]]
    path = _between(head, root)
    if path is None:
        raise RetargetError(f"armature '{arm}': head bone '{head.name}' is not below root bone '{root.name}'")
    for b in path + [head]:
        hold_rot[b.name] = True
    limbs = []
    for limb, (rp, rd, re) in zip(LIMBS, CHAINS):
        p, d, e = bones[mapping[rp]], bones[mapping[rd]], bones[mapping[re]]
        up = _between(p, root)
        if up is None:
            raise RetargetError(f"armature '{arm}': bone '{p.name}' (role '{rp}') is not below root bone "
                                f"'{root.name}': moving the root would leave the {limb} behind")
        mid = _between(d, p)
        if mid is None:
            raise RetargetError(f"armature '{arm}': bone '{d.name}' (role '{rd}') is not below '{p.name}' "
                                f"(role '{rp}')")
        if _between(e, d) is None:
            raise RetargetError(f"armature '{arm}': bone '{e.name}' (role '{re}') is not below '{d.name}' "
                                f"(role '{rd}')")
        for b in [d] + mid:
            if not b.use_inherit_rotation:
                raise RetargetError(f"armature '{arm}': bone '{b.name}' does not inherit rotation "
                                    "(Bone Properties > Relations > Inherit Rotation): the limb would not bend "
                                    "as the model does; enable it")
        for b in up + mid:
            hold_rot.setdefault(b.name, True)
        for b in (p, d, e):
            hold_rot.setdefault(b.name, False)   # location only: their rotation is animated (or free)
        limbs.append({
            "name": limb, "proximal": p.name, "distal": d.name,
            "rest": rm.LimbRest(np.array(p.matrix_local), np.array(d.matrix_local), np.array(p.head_local),
                                np.array(d.head_local), np.array(e.head_local), float(BEND_SIGN[len(limbs)])),
        })
    return {
        "root": root.name,
        "root_rest": rm.RootRest(np.array(root.matrix_local),
                                 None if root.parent is None else np.array(root.parent.matrix_local),
                                 bool(root.use_local_location)),
        "limbs": limbs,
        "hold": hold_rot,
    }


# -- the curve plan --------------------------------------------------------------------------------

def _rotation_channels(b: np.ndarray, w: np.ndarray, tk: np.ndarray, mode: str):
    """Key values (n, m) and slopes (n, m) of basis rotations ``b`` (n, 3, 3) in rotation mode ``mode``."""
    if mode == "QUATERNION":
        q = rm.quat_from_matrix(b)
        return rm.continuous_quaternions(q, rm.quat_rate(q, w))
    return rm.continuous_euler(b, w, tk, mode)


def _matrices(values: np.ndarray, mode: str) -> np.ndarray:
    return rm.quat_to_matrix(values) if mode == "QUATERNION" else rm.euler_to_matrix(values, mode)


def _interval_max(tk: np.ndarray, frames: np.ndarray, err: np.ndarray) -> np.ndarray:
    """Max of ``err`` over the frames strictly inside each key interval, shape (len(tk) - 1,)."""
    j = np.searchsorted(tk, frames, side="right") - 1
    inside = (j >= 0) & (j < len(tk) - 1) & (frames > tk[np.clip(j, 0, len(tk) - 1)])
    out = np.zeros(len(tk) - 1)
    np.maximum.at(out, j[inside], err[inside])
    return out


def _split(tk: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """Key times with one key added in each bad interval: the middle frame (the exact middle when < 2 frames)."""
    a, b = tk[:-1][bad], tk[1:][bad]
    mid = np.round(0.5 * (a + b))
    mid = np.where((mid > a) & (mid < b), mid, 0.5 * (a + b))
    return np.union1d(tk, mid)


def _plan_limb(limb: dict, solver: rm.LimbSolver, spline, col: int, tk0: np.ndarray, frames: np.ndarray,
               delta_frames: np.ndarray, frame: rm.ModelFrame, target_mid: np.ndarray, target_end: np.ndarray,
               modes: tuple, tol_m: float, max_refinements: int):
    """Keys of one limb's two bones, refined until the predicted deviation is within ``tol_m`` metres."""
    tk = tk0
    for it in range(max_refinements + 1):
        ang = spline(tk)[:, col:col + 3]
        rates = spline(tk, nu=1)[:, col:col + 3]
        bp, bd, wp, wd = solver.basis(ang, rates)
        chans = [_rotation_channels(bp, wp, tk, modes[0]), _rotation_channels(bd, wd, tk, modes[1])]
        mats = [_matrices(rm.hermite_eval(tk, v, s, frames), m) for (v, s), m in zip(chans, modes)]
        mid, end = solver.positions(mats[0], mats[1], delta_frames)
        err = np.maximum(np.linalg.norm(frame.armature_to_world(mid) - target_mid, axis=1),
                         np.linalg.norm(frame.armature_to_world(end) - target_end, axis=1))
        bad = _interval_max(tk, frames, err) > tol_m
        if not np.any(bad) or it == max_refinements:
            break
        tk = _split(tk, bad)
    return tk, chans, float(np.max(err)) if len(err) else 0.0, int(np.count_nonzero(bad))


def _identity(prop: str) -> list:
    return {"location": [0.0] * 3, "rotation_quaternion": [1.0, 0.0, 0.0, 0.0], "rotation_euler": [0.0] * 3,
            "rotation_axis_angle": [0.0, 0.0, 1.0, 0.0]}[prop]


def _rotation_prop(mode: str) -> str:
    return {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}.get(mode, "rotation_euler")


def _check_motion(motion) -> tuple[np.ndarray, np.ndarray]:
    frames = np.asarray(getattr(motion, "frames", ()), dtype=np.float64).reshape(-1)
    spline = getattr(motion, "spline", None)
    if spline is None or not callable(spline):
        raise RetargetError("the motion has no fitted spline (Motion.spline); solve the take first")
    keys = np.asarray(motion.keyframes, dtype=np.float64).reshape(-1)
    if keys.size < 2 or not np.all(np.isfinite(keys)) or np.any(np.diff(keys) <= 0):
        raise RetargetError(f"the motion's spline needs at least two increasing keyframes, got {keys.size}")
    if frames.size == 0 or not np.all(np.isfinite(frames)):
        raise RetargetError("the motion has no frames")
    return frames, keys


# -- the entry point -------------------------------------------------------------------------------

def retarget(armature_obj, motion, mapping: dict, measurement=None, *, action_name: str | None = None,
             rotation_mode: str | None = None, tolerance_mm: float = DEFAULT_TOLERANCE_MM,
             max_refinements: int = MAX_REFINEMENTS, verify: bool = True, progress=None,
             report=print) -> RetargetResult:
    """Write ``motion`` onto ``armature_obj`` as a new action of Bezier keys.

    Parameters
    ----------
    armature_obj : bpy.types.Object, an armature
    motion : core.motion.Motion (fps, frames, spline over frame numbers with ``keyframes``)
    mapping : dict role -> bone name (addon.bonemap.ROLES)
    measurement : addon.measure.RigMeasurement, optional (measured from the rest pose when None)
    action_name : str, optional; Blender makes it unique (default "<armature>_retarget")
    rotation_mode : None to keep each limb bone's rotation mode, or 'QUATERNION' / an Euler order to set it
        on the eight limb bones
    tolerance_mm : float, the per-frame effector deviation budget of the key rule
    max_refinements : int, rounds of key insertion at most
    verify : bool, evaluate the written F-curves with Blender at every frame for the reported deviation
    progress : callable(fraction) or None
    report : callable(str), the summary and warnings

    Returns
    -------
    RetargetResult

    Raises
    ------
    RetargetError, addon.measure.RigError, core.errors.InputError
        Nothing in the file is changed when one is raised.
    """
    t_start = time.perf_counter()

    def prog(x: float) -> None:
        if progress is not None:
            progress(min(1.0, max(0.0, float(x))))

    _check_arguments(armature_obj, rotation_mode, tolerance_mm)
    frames, keys = _check_motion(motion)
    rig = _read_rig(armature_obj, mapping)
    measurement = _measured(armature_obj, mapping, measurement)
    modes = _rotation_modes(armature_obj, rig, rotation_mode)
    warnings = _rig_warnings(armature_obj, rig, mapping)
    frame = rm.ModelFrame(np.array(armature_obj.matrix_world), measurement.model_to_world, measurement.origin)
    warnings += _frame_warnings(armature_obj, frame, measurement.body, getattr(motion, "body", None))
    prog(0.05)
    plan = _plan(armature_obj, rig, motion.spline, frames, keys, frame, measurement, modes, tolerance_mm,
                 max_refinements, warnings, prog)
    t_compute = time.perf_counter()
    writer, n_keys, t_write, dev = _write_and_verify(armature_obj, plan, rig, modes, action_name, verify, prog)
    t_end = time.perf_counter()
    prog(1.0)
    res = _result(armature_obj, writer, n_keys, plan, dev, warnings,
                  {"compute": t_compute - t_start, "write": t_write - t_compute, "verify": t_end - t_write,
                   "total": t_end - t_start})
    for w in warnings:
        report(f"warning: {w}")
    report(res.summary())
    return res


# -- checks and warnings, before anything is computed ---------------------------------------------------

def _check_arguments(armature_obj, rotation_mode: str | None, tolerance_mm) -> None:
    if armature_obj is None or getattr(armature_obj, "type", None) != "ARMATURE":
        raise RetargetError(f"'{getattr(armature_obj, 'name', armature_obj)}' is not an armature object")
    if rotation_mode is not None and rotation_mode not in ROTATION_MODES:
        raise RetargetError(f"rotation_mode must be None or one of {', '.join(ROTATION_MODES)}, "
                            f"got {rotation_mode!r}")
    if not (isinstance(tolerance_mm, (int, float)) and math.isfinite(tolerance_mm) and tolerance_mm > 0):
        raise RetargetError(f"tolerance_mm must be a positive number, got {tolerance_mm!r}")


def _measured(armature_obj, mapping: dict, measurement):
    """The measurement to use (measured at rest when None); the depsgraph is updated either way."""
    if measurement is None:
        from .measure import measure_rig

        return measure_rig(armature_obj, mapping, compute_rest_channels=False)
    bpy.context.view_layer.update()
    return measurement


def _rotation_modes(armature_obj, rig: dict, rotation_mode: str | None) -> dict:
    """bone -> the rotation mode its keys are written in (the bone's own unless ``rotation_mode``)."""
    pose = armature_obj.pose
    modes = {}
    for limb in rig["limbs"]:
        for role in ("proximal", "distal"):
            name = limb[role]
            mode = rotation_mode or pose.bones[name].rotation_mode
            if mode == "AXIS_ANGLE":
                raise RetargetError(f"armature '{armature_obj.name}': bone '{name}' uses axis-angle rotation; "
                                    "pass rotation_mode='QUATERNION' (or set the bone to Quaternion or an Euler "
                                    "order)")
            modes[name] = mode
    return modes


def _rig_warnings(armature_obj, rig: dict, mapping: dict) -> list:
    """Active constraints on the held bones, and the rig family's mode switches (bonemap.switch_warnings: the
    presets know their rigs, e.g. Rigify limbs left in IK mode)."""
    pose = armature_obj.pose
    warnings = []
    for name in sorted(rig["hold"]):
        cons = [c.name for c in pose.bones[name].constraints if not c.mute and c.influence > 0]
        if cons:
            warnings.append(f"bone '{name}' has active constraints ({', '.join(cons)}): they act on top of the "
                            "keys, so the rig may not follow the motion; map deform bones without constraints "
                            "or mute them")
    values = {}
    for pb in pose.bones:
        found = {k: pb.get(k) for k in bonemap.SWITCH_PROPS}
        found = {k: v for k, v in found.items() if isinstance(v, float)}
        if found:
            values[pb.name] = found
    return warnings + bonemap.switch_warnings(mapping, values)


def _frame_warnings(armature_obj, frame: rm.ModelFrame, body, motion_body) -> list:
    """A non-uniform object scale; a motion solved for another body than the measured one."""
    warnings = []
    if frame.scale_anisotropy > 1e-4:
        warnings.append(f"armature '{armature_obj.name}' has a non-uniform object scale: bone rotations cannot "
                        "keep world segment lengths; apply the scale (Ctrl A) for an exact result")
    if motion_body is not None:
        a = np.array(list(motion_body.lengths.values()))
        b = np.array([body.lengths[k] for k in motion_body.lengths])
        if np.max(np.abs(a - b) / b) > 0.01:
            warnings.append("the motion was solved for a body other than this rig's; the rig follows its own "
                            "proportions (FK with the measured body), not the capture's targets")
    return warnings


# -- every value, before anything is created ---------------------------------------------------------

@dataclass
class _Plan:
    """The action to write and the deviation it is predicted to have.

    ``eff_w`` (F, 5, 3): the character's FK effectors in world; ``head_a`` (3,): the rest Head effector in
    armature space; ``pred`` (F, 5): predicted deviation, metres; ``added``: keys added per limb.
    """

    frame: rm.ModelFrame
    frames: np.ndarray
    keys: np.ndarray
    eff_w: np.ndarray
    head_a: np.ndarray
    curves: list
    pred: np.ndarray
    added: dict
    solvers: dict


def _plan(armature_obj, rig: dict, spline, frames, keys, frame, measurement, modes: dict, tolerance_mm: float,
          max_refinements: int, warnings: list, prog) -> _Plan:
    fk = forward_kinematics(spline(frames), measurement.body)
    eff_w = frame.model_to_world_points(fk["effectors"])
    mid_w = frame.model_to_world_points(fk["mids"])
    head_a, delta_f, root_curves, head_dev = _plan_root(rig, spline, frames, keys, frame, measurement, eff_w)
    pred = np.zeros((len(frames), 5))
    pred[:, 0] = head_dev
    plan = _Plan(frame, frames, keys, eff_w, head_a, root_curves, pred, {}, {})
    for i, limb in enumerate(rig["limbs"]):
        _plan_limb_keys(plan, i, limb, spline, delta_f, mid_w, modes, tolerance_mm, max_refinements, warnings)
        prog(0.05 + 0.45 * (i + 1) / 4)
    plan.curves += _hold_curves(armature_obj.pose, rig, keys, {(c.bone, c.prop) for c in plan.curves})
    return plan


def _plan_root(rig: dict, spline, frames, keys, frame: rm.ModelFrame, measurement, eff_w):
    """The root's location keys (exact: linear in HeadX/Y/Z), the rest head in armature space, the root's
    displacement at every frame (armature space) and the Head effector's predicted deviation."""
    head_rest_w = np.asarray(measurement.joints["Head"], dtype=np.float64)
    head_rest_m = (head_rest_w - frame.origin) @ frame.model_to_world
    root = rig["root_rest"]

    def root_loc(h_m, vector=False):
        d_w = (h_m - (0.0 if vector else head_rest_m)) @ frame.model_to_world.T
        return root.location(frame.world_vector_to_armature(d_w))

    loc_k = root_loc(spline(keys)[:, :3])
    loc_s = root_loc(spline(keys, nu=1)[:, :3], vector=True)
    delta_f = root.delta(rm.hermite_eval(keys, loc_k, loc_s, frames))
    head_a = frame.world_to_armature(head_rest_w)
    head_dev = np.linalg.norm(frame.armature_to_world(head_a + delta_f) - eff_w[:, 0], axis=1)
    curves = [_Curve(rig["root"], "location", i, keys, loc_k[:, i], loc_s[:, i]) for i in range(3)]
    return head_a, delta_f, curves, head_dev


def _plan_limb_keys(plan: _Plan, i: int, limb: dict, spline, delta_f, mid_w, modes: dict, tolerance_mm: float,
                    max_refinements: int, warnings: list) -> None:
    """Limb ``i``'s rotation keys (_plan_limb) into ``plan``: curves, added keys, predicted hand/foot deviation."""
    solver = rm.LimbSolver(limb["rest"], plan.frame.model_to_armature, limb["name"])
    plan.solvers[limb["name"]] = solver
    if abs(solver.out_of_plane) > 1.0:
        warnings.append(f"{limb['name']}: the rest pose bends out of the model's limb plane by "
                        f"{solver.out_of_plane:.1f} deg; the distal bone is aimed exactly, its twist follows "
                        "the model")
    bm = (modes[limb["proximal"]], modes[limb["distal"]])
    tk, chans, _, nbad = _plan_limb(limb, solver, spline, 3 + 3 * i, plan.keys, plan.frames, delta_f, plan.frame,
                                    mid_w[:, i], plan.eff_w[:, i + 1], bm, tolerance_mm * 1e-3, max_refinements)
    plan.added[limb["name"]] = int(len(tk) - len(plan.keys))
    if nbad:
        warnings.append(f"{limb['name']}: {nbad} key interval(s) still exceed {tolerance_mm:g} mm after "
                        f"{max_refinements} rounds of added keys")
    for bone, mode, (v, s) in zip((limb["proximal"], limb["distal"]), bm, chans):
        prop = _rotation_prop(mode)
        plan.curves += [_Curve(bone, prop, j, tk, v[:, j], s[:, j]) for j in range(v.shape[1])]
    limb["keys"], limb["chans"], limb["modes"] = tk, chans, bm
    mats = [_matrices(rm.hermite_eval(tk, v, s, plan.frames), m) for (v, s), m in zip(chans, bm)]
    _, end = solver.positions(mats[0], mats[1], delta_f)
    plan.pred[:, i + 1] = np.linalg.norm(plan.frame.armature_to_world(end) - plan.eff_w[:, i + 1], axis=1)


def _hold_curves(pose, rig: dict, keys, animated: set) -> list:
    """One constant key at the rest value for every held channel that is not animated (the trunk, the head
    path, the limb bones' locations)."""
    curves = []
    for bone, with_rot in rig["hold"].items():
        props = ["location"]
        if with_rot:
            props.append(_rotation_prop(pose.bones[bone].rotation_mode))
        for prop in props:
            if (bone, prop) in animated:
                continue
            curves += [_Curve(bone, prop, j, keys[:1], np.array([v])) for j, v in enumerate(_identity(prop))]
    return curves


# -- write, verify (undone on any failure) ------------------------------------------------------------

def _write_and_verify(armature_obj, plan: _Plan, rig: dict, modes: dict, action_name: str | None, verify: bool,
                      prog):
    """Set the limb bones' rotation modes, write the action, evaluate it; on any failure put everything back.

    Returns ``(writer, keys written, time written, deviation (F, 5) metres)``.
    """
    pose = armature_obj.pose
    old_modes = {n: pose.bones[n].rotation_mode for n in modes}
    writer = None
    try:
        for n, m in modes.items():
            pose.bones[n].rotation_mode = m
        writer = anim.ActionWriter(armature_obj, action_name or f"{armature_obj.name}_retarget")
        fcs, n_keys = _write_curves(writer, plan.curves)
        t_write = time.perf_counter()
        prog(0.8)
        dev = _deviation(plan, rig, fcs) if verify else plan.pred
    except BaseException:
        if writer is not None:
            writer.discard()
        for n, m in old_modes.items():
            pose.bones[n].rotation_mode = m
        raise
    return writer, n_keys, t_write, dev


def _write_curves(writer, curves: list) -> tuple[dict, int]:
    """Every curve as an F-curve of ``writer``'s action: ``({(bone, prop, index): fcurve}, keys written)``."""
    fcs, n_keys = {}, 0
    for c in curves:
        path = f'pose.bones["{bpy.utils.escape_identifier(c.bone)}"].{c.prop}'
        fc = writer.fcurve(path, c.index, c.bone)
        if c.slopes is None:
            n_keys += anim.write_constant(fc, float(c.times[0]), float(c.values[0]))
        else:
            left, right = rm.bezier_handles(c.times, c.values, c.slopes)
            n_keys += anim.write_bezier(fc, c.times, c.values, left, right)
        fcs[(c.bone, c.prop, c.index)] = fc
    return fcs, n_keys


def _deviation(plan: _Plan, rig: dict, fcs: dict) -> np.ndarray:
    """(F, 5) metres: the rig's effectors from the written F-curves (evaluated by Blender at every frame)
    against the character's FK."""
    frames, frame = plan.frames, plan.frame

    def ev(bone, prop, m):
        return np.stack([anim.evaluate(fcs[(bone, prop, j)], frames) for j in range(m)], axis=1)

    dev = np.zeros((len(frames), 5))
    d_f = rig["root_rest"].delta(ev(rig["root"], "location", 3))
    dev[:, 0] = np.linalg.norm(frame.armature_to_world(plan.head_a + d_f) - plan.eff_w[:, 0], axis=1)
    for i, limb in enumerate(rig["limbs"]):
        mats = []
        for bone, mode in zip((limb["proximal"], limb["distal"]), limb["modes"]):
            mats.append(_matrices(ev(bone, _rotation_prop(mode), 4 if mode == "QUATERNION" else 3), mode))
        _, end = plan.solvers[limb["name"]].positions(mats[0], mats[1], d_f)
        dev[:, i + 1] = np.linalg.norm(frame.armature_to_world(end) - plan.eff_w[:, i + 1], axis=1)
    return dev


def _result(armature_obj, writer, n_keys: int, plan: _Plan, dev: np.ndarray, warnings: list,
            timings: dict) -> RetargetResult:
    return RetargetResult(
        action_name=writer.action.name, armature=armature_obj.name, keys_written=n_keys,
        fcurves=len(plan.curves), frames=(int(plan.frames[0]), int(plan.frames[-1])),
        keyframes=int(len(plan.keys)), keys_added=plan.added, max_deviation_mm=float(np.max(dev) * 1e3),
        rms_deviation_mm=float(np.sqrt(np.mean(dev ** 2)) * 1e3),
        per_effector_max_mm={e: float(np.max(dev[:, j]) * 1e3) for j, e in enumerate(EFFECTORS)},
        predicted_max_mm=float(np.max(plan.pred) * 1e3), timings=timings, warnings=warnings,
        protected_previous=writer._prev_action.name if writer.protected_previous else None,
    )
