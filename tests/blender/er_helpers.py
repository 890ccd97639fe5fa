# SPDX-License-Identifier: GPL-3.0-or-later
"""Helpers of the extension-shell tests (test_ui, test_import, test_cli): rigs, synthetic motions, scene state."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from blender_env import ROOT, ext_module

if str(ROOT / "sample_rigs") not in sys.path:
    sys.path.insert(0, str(ROOT / "sample_rigs"))


def basic_rig():
    """The sample basic_model rig (effector_retarget preset, skinned), built in memory, made active."""
    import bpy
    import make_rigs

    ob = make_rigs.basic_model()
    bpy.context.view_layer.objects.active = ob
    return ob


class _Spline:
    def __init__(self, keys):
        self.keyframes = np.asarray(keys, dtype=np.float64)


def synthetic_motion(n_frames: int = 40, start: int = 1, fps: float = 30.0, cameras=None, seed: int = 0):
    """A Motion with smooth targets, raw points with gaps, some removed samples and clamps (core.motion.Motion)."""
    Motion = ext_module("core.motion").Motion
    body = ext_module("core.body").default_body(1.75)
    rng = np.random.default_rng(seed)
    F = n_frames
    t = np.arange(F) / fps
    base = np.array([[0, 0, 1.6], [0.3, -0.1, 1.0], [-0.3, -0.1, 1.0], [0.1, 0, 0.08], [-0.1, 0, 0.08]])
    targets = base[None] + 0.2 * np.sin(2 * np.pi * 0.5 * t)[:, None, None] * rng.uniform(0.2, 1, (1, 5, 3))
    raw = targets + rng.normal(0, 0.01, targets.shape)
    raw[5:9, 1] = np.nan  # LeftHand unseen
    removed = np.zeros((F, 5), np.int8)
    removed[5:9, 1] = 3   # spikes (LeftHand)
    removed[12, 4] = 2    # reprojection error (RightFoot)
    removed[0:3, 3] = 1   # never seen (LeftFoot): missing, not a drop
    clamped = np.zeros((F, 4), np.int8)
    clamped[20:23, 0] = 1  # REACH_CLAMPED (LeftArm)
    clamped[21, 1] = 2     # LIMIT_CLAMPED (RightArm)
    clamped[25, 2] = 4     # AMBIGUOUS_RESOLVED: not a clamp
    diag = {"removed": removed, "clamped": clamped, "effector_error_m": np.full((F, 5), 0.004)}
    info = {"raw": raw, "cameras": cameras, "keys": 7, "timings_s": {"solve": 0.01}}
    return Motion(fps, np.arange(start, start + F), np.zeros((F, 15)), _Spline(np.linspace(start, start + F - 1, 7)),
                  targets, targets.copy(), body, diag, info)


def fake_stages(monkeypatch, motion=None, fail_in_retarget: bool = False):
    """Replace core.solver.pipeline.solve by one returning ``motion`` and addon.retarget.keyframes.retarget by a small
    bulk keyer of the root bone (raising after it wrote its action when ``fail_in_retarget``) that returns a real
    RetargetResult of what it wrote (its deviation fields: 12 mm max, 5 mm RMS). Returns the call log."""
    import bpy

    calls = {"solve": [], "retarget": []}
    pipeline = ext_module("core.solver.pipeline")

    def solve(capture, body, options=None, progress=None):
        calls["solve"].append((capture, body, options))
        if progress:
            progress(1.0)
        m = motion
        if m is None:  # the take's own frames and points as the targets
            t3 = capture.tracks3d
            m = synthetic_motion(n_frames=t3.frames.size, start=int(t3.frames[0]), fps=t3.fps or 30.0)
            m.targets = np.nan_to_num(t3.points)
            m.effectors = m.targets.copy()
        m.body = body
        if m.info.get("cameras") is None and capture.cameras is not None:
            m.info["cameras"] = list(capture.cameras)
        return m

    def retarget(armature_obj, motion, mapping, measurement=None, *, action_name=None, progress=None, report=print):
        calls["retarget"].append((armature_obj.name, dict(mapping), action_name))
        fc = ext_module("addon.common.anim")
        writer = fc.ActionWriter(armature_obj, action_name or "Take")
        act = writer.action
        root = mapping["root"]
        path = f'pose.bones["{root}"].location'
        n = fc.key_vector(writer, path, np.asarray(motion.frames), motion.targets[:, 0] - motion.targets[0, 0])
        armature_obj.pose.bones[root].location = (0.5, 0.5, 0.5)
        if fail_in_retarget:
            bpy.data.objects.new("LeftoverEmpty", None)
            raise RuntimeError("retarget exploded half way")
        frames = (int(motion.frames[0]), int(motion.frames[-1]))
        return keyframes.RetargetResult(
            action_name=act.name, armature=armature_obj.name, keys_written=n, fcurves=3, frames=frames,
            keyframes=len(motion.keyframes), keys_added={}, max_deviation_mm=12.0, rms_deviation_mm=5.0,
            per_effector_max_mm={}, predicted_max_mm=12.0, timings={}, warnings=[])

    keyframes = ext_module("addon.retarget.keyframes")
    monkeypatch.setattr(pipeline, "solve", solve)
    monkeypatch.setattr(keyframes, "retarget", retarget)
    return calls


def scene_state(obj_names=()):
    """Everything a failed operator must leave as it was: datablock names per type, markers, the watched
    objects' actions and pose, the scene's frame range."""
    import bpy

    state = {c: sorted(i.name for i in getattr(bpy.data, c))
             for c in ("objects", "actions", "meshes", "armatures", "cameras", "collections", "images")}
    sc = bpy.context.scene
    state["markers"] = sorted((m.name, m.frame) for m in sc.timeline_markers)
    state["frames"] = (sc.frame_start, sc.frame_end, sc.frame_current, sc.render.fps)
    for n in obj_names:
        ob = bpy.data.objects[n]
        ad = ob.animation_data
        state[n] = {"action": ad.action.name if ad and ad.action else None,
                    "pose": [tuple(round(x, 6) for x in (*pb.location, *pb.rotation_quaternion, *pb.rotation_euler))
                             for pb in ob.pose.bones] if ob.pose else None,
                    "mapping": [(it.role, it.bone) for it in ob.effector_retarget.mapping]}
    return state


def write_tracks3d_csv(path: Path, motion) -> Path:
    """The paper's 3-D tracks CSV (frame, HeadX..RightFootZ) of a motion's targets, with ``# fps=``."""
    cols = ext_module("core.names").TRACK3D_COLUMNS
    lines = [f"# fps={motion.fps:g}", "frame," + ",".join(cols)]
    for f, p in zip(motion.frames, motion.targets):
        lines.append(f"{int(f)}," + ",".join(f"{x:.6f}" for x in p.ravel()))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def shared_data(*parts: str) -> Path:
    """tests/conftest.py's shared_data (the name ``conftest`` is tests/blender's own conftest here)."""
    import importlib.util

    mod = sys.modules.get("er_tests_root_conftest")
    if mod is None:
        spec = importlib.util.spec_from_file_location("er_tests_root_conftest", ROOT / "tests" / "conftest.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        sys.modules["er_tests_root_conftest"] = mod
    return mod.shared_data(*parts)


def action_fcurves(action) -> list:
    """Every F-curve of an action on every Blender version: the layered actions' channel bags (4.4+, the only
    place on 5.0+), else the legacy ``action.fcurves``."""
    fcs = [fc for layer in getattr(action, "layers", ()) for strip in layer.strips
           for bag in getattr(strip, "channelbags", ()) for fc in bag.fcurves]
    if not fcs and hasattr(action, "fcurves"):
        fcs = list(action.fcurves)
    return fcs


def fcurve_bytes(fc) -> tuple:
    """An F-curve's identity and its key data byte for byte (co, handles, interpolation, handle types)."""
    n = len(fc.keyframe_points)
    data = []
    for prop, dtype, width in (("co", np.float32, 2), ("handle_left", np.float32, 2), ("handle_right", np.float32, 2),
                               ("interpolation", np.int32, 1), ("handle_left_type", np.int32, 1),
                               ("handle_right_type", np.int32, 1)):
        a = np.zeros(n * width, dtype=dtype)
        fc.keyframe_points.foreach_get(prop, a)
        data.append(a.tobytes())
    return (fc.data_path, fc.array_index, fc.extrapolation, bool(fc.mute), len(fc.modifiers), tuple(data))


def blend_state() -> dict:
    """A deep picture of the file for "a failure changes nothing" tests: datablock names per type; every
    object's type, library, transform, parent, mode, assigned action and NLA strips; every action's users flag,
    frame range and F-curve key data byte for byte; every armature's bones (rest heads, tails, rolls as the
    bone matrices, parents); every pose (location, rotations, scale, rotation mode); the scenes' markers, frame
    range and frame rate; every library's path."""
    import bpy

    def r(v, nd=6):
        return tuple(round(float(x), nd) for x in v)

    state = {c: sorted((i.name, getattr(getattr(i, "library", None), "filepath", None)) for i in getattr(bpy.data, c))
             for c in ("objects", "actions", "meshes", "armatures", "cameras", "collections", "images", "materials",
                       "libraries", "scenes", "texts")}
    objs = {}
    for ob in bpy.data.objects:
        ad = ob.animation_data
        objs[(ob.name, ob.library.filepath if ob.library else None)] = {
            "type": ob.type, "mode": ob.mode, "parent": ob.parent.name if ob.parent else None,
            "matrix": tuple(r(row) for row in ob.matrix_basis),
            "override": ob.override_library is not None,
            "action": (ad.action.name if ad.action else None) if ad else "no animation data",
            "nla": [(t.name, [(s.name, s.action.name if s.action else None, s.frame_start, s.frame_end)
                              for s in t.strips]) for t in ad.nla_tracks] if ad else [],
            "pose": [(pb.name, pb.rotation_mode, r(pb.location), r(pb.rotation_quaternion), r(pb.rotation_euler),
                      r(pb.scale)) for pb in ob.pose.bones] if ob.pose else None,
        }
    state["object_data"] = objs
    state["action_data"] = {
        (a.name, a.library.filepath if a.library else None): {
            "fake_user": a.use_fake_user, "range": r(a.frame_range),
            "fcurves": sorted(fcurve_bytes(fc) for fc in action_fcurves(a))}
        for a in bpy.data.actions}
    state["armature_data"] = {
        (a.name, a.library.filepath if a.library else None): [
            (b.name, b.parent.name if b.parent else None, r(b.head_local), r(b.tail_local),
             tuple(r(row) for row in b.matrix_local), b.use_connect, b.use_deform) for b in a.bones]
        for a in bpy.data.armatures}
    state["scene_data"] = {
        s.name: {"markers": sorted((m.name, m.frame) for m in s.timeline_markers),
                 "frames": (s.frame_start, s.frame_end, s.frame_current, s.render.fps, s.render.fps_base)}
        for s in bpy.data.scenes}
    return state


def user_action(ob, name: str = "UserWalk", frames=(1, 7, 13, 20)):
    """Give ``ob`` an action the user made by hand (keyframe_insert on two pose bones) and return it."""
    import bpy

    bpy.context.view_layer.objects.active = ob
    pbs = list(ob.pose.bones)[:2]
    for i, f in enumerate(frames):
        for k, pb in enumerate(pbs):
            pb.location = (0.01 * i, 0.02 * k, -0.01 * i)
            pb.keyframe_insert("location", frame=f)
            pb.rotation_mode = "XYZ"
            pb.rotation_euler = (0.1 * i, 0.0, 0.05 * k)
            pb.keyframe_insert("rotation_euler", frame=f)
    act = ob.animation_data.action
    act.name = name
    for pb in pbs:
        pb.location = (0, 0, 0)
        pb.rotation_euler = (0, 0, 0)
    return act


# -- independent references for the real pipeline ---------------------------------------------------------

def core_solve(*, body, calibration=None, tracks2d=None, tracks3d=None, fps=None):
    """The core's own run on a take's files (load_capture + solve with the default options, ``fps`` when the
    files carry no rate): what the add-on's figures must equal."""
    pl = ext_module("core.solver.pipeline")
    cap = ext_module("core.formats").load_capture(calibration=calibration and str(calibration),
                                                  tracks2d=tracks2d and str(tracks2d), tracks3d=tracks3d and str(tracks3d))
    return pl.solve(cap, body, pl.SolveOptions(fps=fps))


def plain_counts(motion) -> dict:
    """Frames, spline keys, dropped samples (a removal code other than kept / never seen), clamped frames (a
    reach or joint-limit bit on any limb) and the largest effector error of a Motion, counted by plain loops."""
    kept, missing = ext_module("core.solver.outliers").KEPT, ext_module("core.solver.outliers").MISSING
    ik = ext_module("core.solver.ik")
    bits = ik.REACH_CLAMPED | ik.LIMIT_CLAMPED
    dropped = sum(1 for row in motion.diagnostics["removed"] for code in row if code not in (kept, missing))
    clamped = sum(1 for row in motion.diagnostics["clamped"] if any(int(f) & bits for f in row))
    err = [float(e) for row in motion.diagnostics["effector_error_m"] for e in row if np.isfinite(e)]
    return {"frames": len(motion.frames), "keys": len(motion.keyframes), "dropped_samples": dropped,
            "clamped_frames": clamped, "max_effector_error": max(err)}


def evaluated_effectors(ob, mapping: dict, frames) -> np.ndarray:
    """(F, 5, 3) world: the rig's effectors from the depsgraph at each frame (measure.py's definitions: the Head
    effector is the midpoint of the head bone's head and the head top, hands and feet the bones' heads)."""
    import bpy

    out = np.empty((len(frames), 5, 3))
    roles = ("head", "LeftHand", "RightHand", "LeftFoot", "RightFoot")
    for i, f in enumerate(frames):
        bpy.context.scene.frame_set(int(f))
        ev = ob.evaluated_get(bpy.context.evaluated_depsgraph_get())
        mw = np.array(ev.matrix_world)
        for j, role in enumerate(roles):
            pb = ev.pose.bones[mapping[role]]
            if role == "head":
                top = ev.pose.bones[mapping["HeadEnd"]].head if mapping.get("HeadEnd") else pb.tail
                p = 0.5 * (np.array(pb.head) + np.array(top))
            else:
                p = np.array(pb.head)
            out[i, j] = mw[:3, :3] @ p + mw[:3, 3]
    return out


def rig_deviation(ob, mapping: dict, measurement, motion) -> np.ndarray:
    """(F, 5) metres: the keyed rig's effectors (depsgraph) against core FK of the motion's spline for the
    measured body, at every frame of the motion."""
    fk = ext_module("core.solver.kinematics").forward_kinematics(motion.spline(motion.frames), measurement.body)
    want = measurement.model_to_world_points(fk["effectors"])
    return np.linalg.norm(evaluated_effectors(ob, mapping, motion.frames) - want, axis=-1)
