# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender benchmark: capture -> keyed rig with Effector Retarget against the common practice (animated empties
driving Blender IK constraints, then ``nla.bake`` every frame), on every sample rig in one run, plus time and
peak memory of a one-hour take through core + Blender, each method in a fresh process.

    .venv/bin/python benchmarks/bench_blender.py              # 1-minute take on the 4 rigs + 1-hour run (3-8 min)
    .venv/bin/python benchmarks/bench_blender.py --no-hour    # without the one-hour run
    .venv/bin/python benchmarks/bench_blender.py --seconds 10 --rigs basic_model --json out.json

What is measured (details in benchmarks/README_blender.md):

* The take: ``core.sample.write_sample`` (make_motion + fit_rig + project_capture: 2 cameras, 1 px noise,
  2 % outliers up to 40 px, 3 % dropouts, three 0.3 s gaps in camera 2), written as calibration.toml +
  tracks2d.csv like a user's capture; the ground truth is ``make_motion`` of the same seed.
* Ours: ``addon.retarget.take.retarget_take`` (what the Retarget button and the batch CLI run): read the files,
  measure the rig, solve, write the action (and verify it). Timed from the call to its return; Blender start-up
  and opening the .blend are not counted.
* Baseline: read the same files, plain per-frame DLT of the undistorted 2-D points (no outlier handling, no
  filter), put in the character's world exactly as the pipeline does (see ``to_character``), five empties with
  linear keys (bulk-written: faster than a user's keyframe_insert loop), Blender IK constraints (chain 2, pole
  empties; Rigify's generated rig: its own IK controls), the root bone following the head empty (Child Of), then
  ``bpy.ops.nla.bake`` every frame (visual keying, clear constraints) into a new action.
* Effector error: the rig's head / hands / feet evaluated by the depsgraph at every frame (world space) against
  the ground truth in the character's world, and (ours) against the core's FK effectors.
* Jitter: RMS of the third difference of the effector paths (mm/frame^3); acceleration error: RMS of
  |a_rig - a_truth| (m/s^2, second differences x fps^2).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RIGS = ("basic_model", "rigify_metarig", "rigify_generated", "mixamo_style")
FPS = 60.0
SEED = 0
CHAIN_ROLES = (("LeftUpperArm", "LeftForearm", "LeftHand"), ("RightUpperArm", "RightForearm", "RightHand"),
               ("LeftThigh", "LeftShin", "LeftFoot"), ("RightThigh", "RightShin", "RightFoot"))
FILTERED_RIGS = ("basic_model", "rigify_metarig", "mixamo_style")
POLE_DISTANCE = 0.3
"""Pole empties this many head heights behind the elbows and in front of the knees (at rest)."""

_PKG: dict = {}


# -- the extension and the rig file -------------------------------------------------------------------

def user_resources() -> str:
    """One Blender user-resources folder for every benchmark process (in the temp folder, reused)."""
    d = Path(tempfile.gettempdir()) / "er_bench_user_resources"
    d.mkdir(exist_ok=True)
    return str(d)


def load_extension():
    """The extension package, loaded from this checkout and registered (addon/batch.py's loader)."""
    if "pkg" not in _PKG:
        if "bpy" not in sys.modules:  # keep bpy's first-run files out of the user's ~/.config
            os.environ.setdefault("BLENDER_USER_RESOURCES", user_resources())
        import bpy  # noqa: F401
        import importlib.util

        spec = importlib.util.spec_from_file_location("er_bench_batch", ROOT / "addon" / "batch.py")
        batch = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(batch)
        _PKG["pkg"] = batch.extension_package()
    return _PKG["pkg"]


def ext(name: str):
    """A submodule of the loaded extension, e.g. ``ext("addon.retarget.take")``, ``ext("core.sample")``."""
    return importlib.import_module(f"{load_extension().__name__}.{name}")


def open_rig(rig: str):
    """Open ``sample_rigs/<rig>.blend`` (or a path) and return its armature object."""
    import bpy

    path = Path(rig) if rig.endswith(".blend") else ROOT / "sample_rigs" / f"{rig}.blend"
    bpy.ops.wm.open_mainfile(filepath=str(path))
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    if len(arms) != 1:
        raise RuntimeError(f"{path}: expected one armature, found {len(arms)}")
    bpy.context.view_layer.objects.active = arms[0]
    return arms[0]


# -- the take -------------------------------------------------------------------------------------------

@dataclass
class Take:
    """A synthetic capture on disk and its ground truth."""

    paths: dict            # calibration, tracks2d, truth3d -> Path
    truth: np.ndarray      # (F, 5, 3) metres, the capture's world (= make_motion's model frame)
    fps: float
    seconds: float

    @property
    def capture(self):
        """The take's files as the add-on takes them (addon.retarget.capture.CaptureFiles)."""
        return ext("addon.retarget.capture").CaptureFiles(calibration=str(self.paths["calibration"]),
                                                          tracks2d=str(self.paths["tracks2d"]))


def write_take(out_dir, seconds: float, fps: float = FPS, seed: int = SEED) -> Take:
    """``core.sample.write_sample`` into ``out_dir`` plus the true effectors (``make_motion``, same seed)."""
    sample = ext("core.sample")
    paths = sample.write_sample(out_dir, seconds=seconds, fps=fps, seed=seed)
    truth = sample.make_motion(seconds, fps, seed).points
    return Take(paths, np.asarray(truth, dtype=np.float64), float(fps), float(seconds))


# -- frames and evaluation --------------------------------------------------------------------------------

@dataclass
class Reference:
    """How capture-world points land in the character's world (what the pipeline did to this take)."""

    world_from_capture: np.ndarray   # (4, 4) the alignment (motion.info["alignment"])
    scale: float                     # motion.info["scale"]["factor"]: actor head height / character's
    model_to_world: np.ndarray       # (3, 3) the rig measurement's W
    origin: np.ndarray               # (3,) the rig measurement's model origin in world


def to_character(ref: Reference, p_capture: np.ndarray) -> np.ndarray:
    """Capture-world points (..., 3) -> the character's world: align, divide by the head-height scale, then the
    rig's model frame to world: ``origin + W ((R p + t) / s)``. NaN stays NaN."""
    m = ref.world_from_capture
    p_model = (np.asarray(p_capture, dtype=np.float64) @ m[:3, :3].T + m[:3, 3]) / ref.scale
    return model_to_world(ref, p_model)


def model_to_world(ref: Reference, p_model: np.ndarray) -> np.ndarray:
    return np.asarray(p_model, dtype=np.float64) @ ref.model_to_world.T + ref.origin


def effector_mapping(arm, mapping: dict) -> dict:
    """Bones whose evaluated positions are the effectors: the deform bones on Rigify's generated rig (the
    character's skin follows them in FK and in IK mode), else the retarget mapping itself."""
    if "DEF-spine.006" in arm.data.bones:
        parents, _ = ext("addon.retarget.mapping").rig_bones(arm)
        return dict(ext("addon.retarget.bonemap").preset_mapping("rigify_def", parents).mapping)
    return dict(mapping)


def rig_effectors(arm, mapping: dict, frames) -> np.ndarray:
    """The rig's five effectors evaluated by the depsgraph at every frame, world space, (F, 5, 3) metres.

    Head = midpoint of the head bone's head and its top (HeadEnd's head when mapped, else the head bone's tail),
    hands and feet = the heads of the hand and foot bones (addon.retarget.measure's definitions, on the posed rig)."""
    import bpy

    scene = bpy.context.scene
    head_top = mapping.get("HeadEnd")
    names = [mapping["LeftHand"], mapping["RightHand"], mapping["LeftFoot"], mapping["RightFoot"]]
    out = np.empty((len(frames), 5, 3))
    mw = None
    for i, f in enumerate(np.asarray(frames).tolist()):
        scene.frame_set(int(f))
        ob = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
        pb = ob.pose.bones
        h = pb[mapping["head"]]
        top = pb[head_top].head if head_top else h.tail
        out[i, 0] = 0.5 * (np.array(h.head) + np.array(top))
        for j, n in enumerate(names):
            out[i, j + 1] = pb[n].head
        if mw is None:
            mw = np.array(ob.matrix_world)
    return out @ mw[:3, :3].T + mw[:3, 3]


def action_fcurves(obj) -> list:
    """The F-curves of the object's assigned action (legacy actions and 4.4+ slotted actions)."""
    ad = obj.animation_data
    act = ad.action if ad else None
    if act is None:
        return []
    fcs = getattr(act, "fcurves", None)
    if fcs is None:
        from bpy_extras import anim_utils

        bag = anim_utils.action_get_channelbag_for_slot(act, ad.action_slot)
        fcs = bag.fcurves if bag is not None else []
    return list(fcs)


def action_key_count(obj) -> int:
    """Keyframe points over all F-curves of the object's assigned action."""
    return int(sum(len(fc.keyframe_points) for fc in action_fcurves(obj)))


def error_mm(est: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """RMS and max of the per-frame, per-effector distance, mm (frames where both are finite)."""
    d = np.linalg.norm(est - ref, axis=-1)
    d = d[np.isfinite(d)]
    return float(np.sqrt(np.mean(d ** 2)) * 1e3), float(d.max() * 1e3)


def jitter(p: np.ndarray) -> float:
    """RMS over frames and effectors of |third difference| of the paths (F, 5, 3), mm/frame^3."""
    d = np.linalg.norm(np.diff(p, 3, axis=0), axis=-1)
    return float(np.sqrt(np.nanmean(d ** 2)) * 1e3)


def accel_error(est: np.ndarray, truth: np.ndarray, fps: float) -> float:
    """RMS of |second difference of est - of truth| x fps^2, m/s^2."""
    d = np.linalg.norm(np.diff(est, 2, axis=0) - np.diff(truth, 2, axis=0), axis=-1) * fps * fps
    return float(np.sqrt(np.nanmean(d ** 2)))


# -- the two methods ---------------------------------------------------------------------------------------

@dataclass
class Result:
    """One method on one rig."""

    rig: str
    method: str
    seconds: float
    keys: int
    effectors: np.ndarray            # (F, 5, 3) world, depsgraph every frame
    frames: np.ndarray
    timings: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    fk: np.ndarray | None = None     # ours: the core's FK effectors in world
    mapping: dict = field(default_factory=dict)
    empties: np.ndarray | None = None  # baseline: the empties' points (F, 5, 3) world, NaN = no key
    bones: list = field(default_factory=list)  # baseline: the baked bones


def run_ours(rig: str, take: Take, *, evaluate: bool = True) -> tuple[Result, Reference]:
    """Effector Retarget's workflow on a freshly opened rig; returns the result and the take's reference frame."""
    take_mod = ext("addon.retarget.take")
    arm = open_rig(rig)
    t0 = time.perf_counter()
    res = take_mod.retarget_take(arm, take.capture, None, action_name="EffectorRetarget", report=lambda m: None)
    seconds = time.perf_counter() - t0
    motion = res.motion
    meas = ext("addon.retarget.measure").measure_rig(arm, res.mapping, compute_rest_channels=False)
    ref = Reference(np.asarray(motion.info["alignment"]["world_from_capture"], dtype=np.float64),
                    float(motion.info["scale"]["factor"]), np.asarray(meas.model_to_world), np.asarray(meas.origin))
    frames = np.asarray(motion.frames)
    eff = rig_effectors(arm, effector_mapping(arm, res.mapping), frames) if evaluate else None
    timings = {k: v for k, v in res.timings.items() if isinstance(v, float)}
    out = Result(rig, "Effector Retarget", seconds, action_key_count(arm), eff, frames, timings,
                 [f"{res.keys} spline keyframes, preset {res.preset}, {res.dropped_samples} samples dropped, "
                  f"{res.clamped_frames} frames clamped"],
                 fk=model_to_world(ref, motion.effectors), mapping=dict(res.mapping))
    return out, ref


def plain_dlt_undistorted(cameras, tracks2d) -> np.ndarray:
    """Per-frame DLT (benchmarks/baselines.plain_dlt) of the undistorted 2-D points; (F, 5, 3), NaN where fewer
    than two cameras saw the point. No outlier handling, no filter."""
    if str(ROOT / "benchmarks") not in sys.path:
        sys.path.insert(0, str(ROOT / "benchmarks"))
    from baselines import plain_dlt

    by_name = {c.name: c for c in cameras}
    uv = np.array(tracks2d.points, dtype=np.float64)
    for c, name in enumerate(tracks2d.cameras):
        cam = by_name[name]
        xy = cam.undistort(uv[c])
        uv[c] = xy @ cam.K[:2, :2].T + cam.K[:2, 2]
    t2 = type(tracks2d)(cameras=tracks2d.cameras, frames=tracks2d.frames, points=uv,
                        confidence=tracks2d.confidence, fps=tracks2d.fps, source=tracks2d.source)
    return plain_dlt(cameras, t2)


def _signed_angle(u: np.ndarray, v: np.ndarray, n: np.ndarray) -> float:
    """Angle from u to v, negative when u x v points along n (the sign convention of Blender's pole angle)."""
    a = float(np.arctan2(np.linalg.norm(np.cross(u, v)), np.dot(u, v)))
    return -a if np.dot(np.cross(u, v), n) > 0 else a


def pole_angle(arm, upper: str, lower: str, pole_world: np.ndarray) -> float:
    """The IK pole angle that keeps the rest pose untwisted (the well-known recipe users copy): the angle about
    the upper bone from its X axis to the pole's direction projected on the chain's plane; armature space."""
    mw = np.array(arm.matrix_world)
    p = np.linalg.solve(mw[:3, :3], pole_world - mw[:3, 3])
    b, ik = arm.data.bones[upper], arm.data.bones[lower]
    head, tail, ik_tail = np.array(b.head_local), np.array(b.tail_local), np.array(ik.tail_local)
    normal = np.cross(ik_tail - head, p - head)
    projected = np.cross(normal, tail - head)
    x_axis = np.array(b.matrix_local)[:3, 0]
    return _signed_angle(x_axis, projected, tail - head)


def _empty(name: str, collection, size: float = 0.05):
    import bpy

    ob = bpy.data.objects.new(name, None)
    ob.empty_display_size = size
    collection.objects.link(ob)
    return ob


def _select_bones(arm, names) -> None:
    """Select exactly ``names`` in pose mode (PoseBone.select on 5.x, Bone.select before)."""
    use_pose = "select" in arm.pose.bones[0].bl_rna.properties
    for pb in arm.pose.bones:
        (pb if use_pose else pb.bone).select = pb.name in names


def _child_of_head(pb, head_empty, head_rest_world: np.ndarray) -> None:
    """Child Of the head empty with the inverse that "Set Inverse" stores with the empty at the rest head
    (``inverse(parent at rest) @ armature object matrix``): the bone then translates exactly as the head empty
    does (the empty never rotates or scales). All channels stay on: with the rotation/scale channels off,
    Child Of misplaces bones of a rotated, scaled armature (the Mixamo-style rig moved 100x too far)."""
    from mathutils import Matrix, Vector

    c = pb.constraints.new("CHILD_OF")
    c.target = head_empty
    c.inverse_matrix = Matrix.Translation(-Vector(head_rest_world.tolist())) @ pb.id_data.matrix_world


def make_empties(frames, points_world: np.ndarray, name: str = "Baseline capture") -> dict:
    """Five empties (EFFECTORS order) with one linear location key per frame where the point is finite (gaps
    are bridged linearly), in a new collection; bulk-written. Returns effector -> empty object."""
    import bpy

    col = bpy.data.collections.new(name)
    bpy.context.scene.collection.children.link(col)
    fc = ext("addon.common.anim")
    empties = {}
    for j, e in enumerate(ext("core.names").EFFECTORS):
        ob = _empty(f"BL.{e}", col)
        fc.key_vector(fc.ActionWriter(ob, f"BL.{e}"), "location", frames, points_world[:, j], "LINEAR",
                      group="Object Transforms")
        empties[e] = ob
    return empties


def constrain_rig(arm, mapping: dict, meas, empties: dict) -> tuple[list, str]:
    """The common-practice constraint set-up; returns the bones to bake and a one-line description.

    * Rigify's generated rig (has ``hand_ik.L``): its own IK controls. The four limbs are switched to IK
      (``IK_FK`` = 0) with ``IK_Stretch`` = 0 (limb lengths kept, as ours keeps them; Rigify's default 1 would
      stretch the limbs to reach), Copy Location (world) of ``hand_ik.L/R`` and ``foot_ik.L/R`` to the hand and
      foot empties, ``torso`` Child Of the head empty. Rigify's IK keeps its own pole behaviour (pole_vector off).
    * Other rigs: an IK constraint on each forearm and shin (target the hand / foot empty, chain length 2, a pole
      empty POLE_DISTANCE head heights behind the elbow / in front of the knee, parented to the head empty so it
      travels with the body, pole angle from :func:`pole_angle`), the root bone Child Of the head empty.
    """
    pose = arm.pose.bones
    head_rest = np.asarray(meas.joints["Head"])
    if "hand_ik.L" in pose:
        for s in ("L", "R"):
            for parent in (f"upper_arm_parent.{s}", f"thigh_parent.{s}"):
                pose[parent]["IK_FK"] = 0.0
                pose[parent]["IK_Stretch"] = 0.0
        bake = ["torso"]
        for ctrl, e in (("hand_ik.L", "LeftHand"), ("hand_ik.R", "RightHand"), ("foot_ik.L", "LeftFoot"),
                        ("foot_ik.R", "RightFoot")):
            c = pose[ctrl].constraints.new("COPY_LOCATION")
            c.target = empties[e]
            bake.append(ctrl)
        _child_of_head(pose["torso"], empties["Head"], head_rest)
        return bake, "Rigify IK controls (IK_FK 0, IK_Stretch 0) Copy Location to the empties, torso Child Of head"
    W = np.asarray(meas.model_to_world)
    col = empties["Head"].users_collection[0]
    for upper, lower, end in CHAIN_ROLES:
        side = "Left" if upper.startswith("Left") else "Right"
        leg = "Thigh" in upper
        mid = np.asarray(meas.joints[f"{side}Knee" if leg else f"{side}Elbow"])
        pole_w = mid + POLE_DISTANCE * meas.body.head_height * (W @ np.array([0.0, -1.0 if leg else 1.0, 0.0]))
        pole = _empty(f"BL.pole.{lower}", col, 0.03)
        pole.parent = empties["Head"]
        pole.location = (pole_w - head_rest).tolist()
        c = pose[mapping[lower]].constraints.new("IK")
        c.target = empties[end]
        c.chain_count = 2
        c.pole_target = pole
        c.pole_angle = pole_angle(arm, mapping[upper], mapping[lower], pole_w)
    _child_of_head(pose[mapping["root"]], empties["Head"], head_rest)
    bake = [mapping["root"]] + [mapping[r] for ch in CHAIN_ROLES for r in ch[:2]]
    return bake, "IK on forearms/shins (chain 2, pole empties behind elbows / in front of knees), root Child Of head"


def bake(arm, bones, frame_start: int, frame_end: int) -> None:
    """``bpy.ops.nla.bake`` of the selected ``bones`` every frame into a new action: visual keying, clear
    constraints, the operator's default channels (location, rotation, scale, B-Bone, custom properties)."""
    import bpy

    bpy.context.view_layer.objects.active = arm
    arm.select_set(True)
    bpy.ops.object.mode_set(mode="POSE")
    _select_bones(arm, set(bones))
    bpy.ops.nla.bake(frame_start=int(frame_start), frame_end=int(frame_end), step=1, only_selected=True,
                     visual_keying=True, clear_constraints=True, use_current_action=False, bake_types={"POSE"})
    bpy.ops.object.mode_set(mode="OBJECT")


def run_baseline(rig: str, take: Take, ref: Reference, mapping: dict, *, filtered: bool = False,
                 evaluate: bool = True, reopen: bool = True) -> Result:
    """The common practice on a freshly opened rig, timed from reading the capture files to the baked action:
    plain per-frame DLT, the points put in the character's world as the pipeline puts its own
    (:func:`to_character` with ours' alignment and scale), :func:`make_empties`, :func:`constrain_rig`,
    :func:`bake`. ``filtered``: the empties get the Hampel + gap interpolation + 6 Hz Butterworth points of
    benchmarks/baselines.common_practice instead of the raw DLT points. ``reopen``: open the rig file first (else
    the armature of the file already open)."""
    import bpy

    arm = open_rig(rig) if reopen else next(o for o in bpy.data.objects if o.type == "ARMATURE")
    timings = {}
    t_all = t0 = time.perf_counter()

    def lap(name):
        nonlocal t0
        t = time.perf_counter()
        timings[name] = round(t - t0, 4)
        t0 = t

    cap = ext("core.formats").load_capture(calibration=take.capture.calibration, tracks2d=take.capture.tracks2d)
    lap("load")
    raw = plain_dlt_undistorted(cap.cameras, cap.tracks2d)
    if filtered:
        from baselines import common_practice

        raw = common_practice(raw, take.fps)
    frames = np.asarray(cap.tracks2d.frames)
    pts = to_character(ref, raw)
    lap("triangulate")
    meas = ext("addon.retarget.measure").measure_rig(arm, mapping, compute_rest_channels=False)
    empties = make_empties(frames, pts)
    lap("empties")
    bones, how = constrain_rig(arm, mapping, meas, empties)
    lap("constraints")
    bake(arm, bones, frames[0], frames[-1])
    lap("bake")
    seconds = time.perf_counter() - t_all
    eff = rig_effectors(arm, effector_mapping(arm, mapping), frames) if evaluate else None
    name = "IK + nla.bake, filtered empties" if filtered else "IK + nla.bake, raw empties"
    return Result(rig, name, seconds, action_key_count(arm), eff, frames, timings,
                  [how, f"baked bones: {', '.join(bones)}"], empties=pts, bones=list(bones))


# -- one rig, the table ------------------------------------------------------------------------------------

def row(res: Result, truth_w: np.ndarray, fps: float) -> dict:
    """Table figures of one result against the ground truth in the character's world."""
    idx = np.asarray(res.frames)
    t = truth_w[idx]
    rms, mx = error_mm(res.effectors, t)
    out = {"rig": res.rig, "method": res.method, "seconds": res.seconds, "keys": res.keys,
           "err_rms_mm": rms, "err_max_mm": mx, "jitter": jitter(res.effectors),
           "accel_err_ms2": accel_error(res.effectors, t, fps), "timings": res.timings, "notes": res.notes}
    if res.fk is not None:
        out["fk_rms_mm"], out["fk_max_mm"] = error_mm(res.effectors, res.fk)
    return out


def bench_rig(rig: str, take: Take, filtered: bool = True, report=print) -> list[dict]:
    """Ours, the raw baseline (and the filtered one) on one rig; rows with the ground truth's own jitter."""
    ours, ref = run_ours(rig, take)
    truth_w = to_character(ref, take.truth)
    rows = [row(ours, truth_w, take.fps)]
    report(f"  {rig}: ours {ours.seconds:.2f} s")
    for flt in ((False, True) if filtered else (False,)):
        base = run_baseline(rig, take, ref, ours.mapping, filtered=flt)
        rows.append(row(base, truth_w, take.fps))
        report(f"  {rig}: {base.method} {base.seconds:.2f} s")
    rows.append({"rig": rig, "method": "ground truth", "jitter": jitter(truth_w[ours.frames])})
    return rows


def warm_up(out_dir) -> None:
    """Both methods once on a 2 s take, not timed: first-use imports (scipy, OpenCV) and caches are paid here."""
    take = write_take(out_dir, 2.0)
    ours, ref = run_ours(RIGS[0], take, evaluate=False)
    run_baseline(RIGS[0], take, ref, ours.mapping, evaluate=False)


def print_table(rows: list[dict], seconds: float) -> None:
    hdr = (f"{'rig':17} {'method':33} {'time s':>7} {'keys':>8} {'err RMS/max mm':>15} {'vs FK RMS/max mm':>16} "
           f"{'jitter':>7} {'acc err':>7}")
    print(f"\n== {seconds:g} s take at {FPS:g} fps onto each sample rig (jitter: RMS |3rd diff| mm/frame^3; "
          "acc err: RMS |a - a_true| m/s^2)")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        if r["method"] == "ground truth":
            print(f"{r['rig']:17} {'ground truth':33} {'':>7} {'':>8} {'':>15} {'':>16} {r['jitter']:7.3f}")
            continue
        fk = f"{r['fk_rms_mm']:.2f} / {r['fk_max_mm']:.2f}" if "fk_rms_mm" in r else "-"
        print(f"{r['rig']:17} {r['method']:33} {r['seconds']:7.2f} {r['keys']:8d} "
              f"{r['err_rms_mm']:6.1f} / {r['err_max_mm']:6.1f} {fk:>16} {r['jitter']:7.3f} {r['accel_err_ms2']:7.2f}")
    print("\nratios ours / baseline (raw empties | filtered empties): time, keys, effector RMS error, jitter")
    for rig in dict.fromkeys(r["rig"] for r in rows):
        rr = [r for r in rows if r["rig"] == rig and r["method"] != "ground truth"]
        ours, bases = rr[0], rr[1:]
        parts = []
        for b in bases:
            parts.append(f"{ours['seconds'] / b['seconds']:.3f}, {ours['keys'] / b['keys']:.4f}, "
                         f"{ours['err_rms_mm'] / b['err_rms_mm']:.2f}, {ours['jitter'] / b['jitter']:.4f}")
        print(f"  {rig:17} " + " | ".join(parts))


# -- one hour, fresh process ---------------------------------------------------------------------------------

def peak_rss_mb() -> float:
    """Peak resident memory of this process, MB: ``VmHWM`` of /proc/self/status where it exists, else
    ``resource.getrusage``. (Linux carries ru_maxrss across fork + exec, so a child started from a process that
    already holds bpy would report the parent's peak; VmHWM starts afresh at exec.)"""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def hour_child(take_dir: str, rig: str, method: str = "ours") -> dict:
    """In a fresh process: open the rig, key the take in ``take_dir`` with ``method`` ("ours": retarget_take;
    "baseline": :func:`run_baseline` without the per-frame evaluation), report time and peak RSS.

    The baseline puts the points in the character's world with the identity alignment and scale 1 (the sample's
    capture world is already Z-up with the floor at z = 0, and the actor has the basic rig's size): only its
    time and memory are reported for the long take."""
    load_extension()
    arm = open_rig(rig)
    rss_open = peak_rss_mb()
    take = Take({"calibration": Path(take_dir) / "calibration.toml", "tracks2d": Path(take_dir) / "tracks2d.csv"},
                None, FPS, 0.0)
    if method == "baseline":
        mapping = ext("addon.retarget.mapping").detect(arm).mapping
        meas = ext("addon.retarget.measure").measure_rig(arm, mapping, compute_rest_channels=False)
        ref = Reference(np.eye(4), 1.0, np.asarray(meas.model_to_world), np.asarray(meas.origin))
        res = run_baseline(rig, take, ref, mapping, evaluate=False, reopen=False)
        return {"rig": rig, "method": res.method, "frames": int(len(res.frames)), "keys": res.keys,
                "seconds": res.seconds, "timings": res.timings, "rss_after_open_mb": rss_open,
                "peak_rss_mb": peak_rss_mb()}
    marks = {}

    def progress(f):  # retarget_take: 0.1 = capture loaded, 0.8 = solved, 1.0 = keyed
        for name, at in (("after_load", 0.1), ("after_solve", 0.8)):
            if f >= at and name not in marks:
                marks[name] = peak_rss_mb()

    t0 = time.perf_counter()
    res = ext("addon.retarget.take").retarget_take(arm, take.capture, None, action_name="Hour", progress=progress,
                                              report=lambda m: None)
    secs = time.perf_counter() - t0
    return {"rig": rig, "method": "Effector Retarget", "frames": res.frames, "keys": action_key_count(arm),
            "spline_keys": res.keys, "seconds": secs,
            "timings": {k: v for k, v in res.timings.items() if isinstance(v, float)},
            "rss_after_open_mb": rss_open, "peak_rss_mb": peak_rss_mb(),
            "peak_rss_after_load_mb": marks.get("after_load"), "peak_rss_after_solve_mb": marks.get("after_solve"),
            "ru_maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "max_rig_deviation_mm": res.max_rig_deviation * 1e3}


def run_hour(seconds: float, rig: str = "basic_model", methods=("ours",)) -> dict:
    """Write a ``seconds`` take (not timed) to a temporary folder, then key it with each method in a fresh
    process of its own (``--hour-child``); the folder is removed afterwards. Returns method -> figures."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="er_bench_hour_") as tmp:
        t0 = time.perf_counter()
        ext("core.sample").write_sample(tmp, seconds=seconds, fps=FPS, seed=SEED + 1)
        gen = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in Path(tmp).iterdir() if p.name != "truth3d.csv")
        env = dict(os.environ)
        env.setdefault("BLENDER_USER_RESOURCES", user_resources())
        for method in methods:
            r = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--hour-child", tmp, "--rigs", rig,
                                "--hour-method", method], capture_output=True, text=True, env=env)
            lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
            if r.returncode != 0 or not lines:
                raise SystemExit(f"one-hour child ({method}) failed ({r.returncode}):\n{r.stdout[-2000:]}\n"
                                 f"{r.stderr[-4000:]}")
            out[method] = dict(json.loads(lines[-1]), generate_s=gen, capture_mb=size / 2 ** 20)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="take length for the side-by-side table")
    ap.add_argument("--rigs", nargs="+", default=list(RIGS), help="sample rig names or .blend paths")
    ap.add_argument("--filtered-rigs", nargs="*", default=list(FILTERED_RIGS), metavar="RIG",
                    help="rigs that also get the filtered-empties baseline (default: all but rigify_generated, "
                         "whose bake takes ~80 s a minute of take)")
    ap.add_argument("--no-hour", action="store_true", help="skip the one-hour memory run")
    ap.add_argument("--hour-seconds", type=float, default=3600.0)
    ap.add_argument("--json", metavar="OUT.json", help="also write the figures as JSON")
    ap.add_argument("--no-hour-baseline", action="store_true",
                    help="run only ours on the one-hour take (the baseline's bake takes ~1-3 minutes there)")
    ap.add_argument("--hour-child", metavar="DIR", help=argparse.SUPPRESS)
    ap.add_argument("--hour-method", default="ours", choices=("ours", "baseline"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.hour_child:
        print(json.dumps(hour_child(args.hour_child, args.rigs[0], args.hour_method)))
        return 0

    import bpy

    load_extension()
    print(f"Blender {bpy.app.version_string}, Python {sys.version.split()[0]}, numpy {np.__version__}")
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="er_bench_take_") as tmp:
        warm_up(Path(tmp) / "warm_up")
        take = write_take(tmp, args.seconds)
        print(f"take: {len(take.truth)} frames ({args.seconds:g} s at {FPS:g} fps), 2 cameras -> {tmp}")
        rows = []
        for rig in args.rigs:
            rows += bench_rig(rig, take, filtered=rig in args.filtered_rigs)
    print_table(rows, args.seconds)
    for r in rows:
        if r.get("timings"):
            stages = ", ".join(f"{k} {v:.2f}" for k, v in r["timings"].items())
            print(f"  {r['rig']} / {r['method']}: {stages} s; " + "; ".join(r["notes"]))
    result = {"seconds": args.seconds, "fps": FPS, "blender": bpy.app.version_string, "rows": rows}
    if not args.no_hour:
        hours = run_hour(args.hour_seconds, methods=("ours",) if args.no_hour_baseline else ("ours", "baseline"))
        h = hours["ours"]
        print(f"\n== long take: {h['frames']} frames ({args.hour_seconds / 60:g} min at {FPS:g} fps) through core + "
              f"Blender onto {h['rig']}, each method in a fresh process (capture files {h['capture_mb']:.0f} MB; "
              f"writing them {h['generate_s']:.1f} s, not counted)")
        print(f"  Effector Retarget: capture -> keyed rig {h['seconds']:.1f} s "
              f"({', '.join(f'{k} {v:.1f}' for k, v in h['timings'].items())} s), {h['keys']} keys "
              f"({h['spline_keys']} spline keyframes), rig vs core FK max {h['max_rig_deviation_mm']:.2f} mm")
        print(f"    peak RSS {h['peak_rss_mb']:.0f} MB (getrusage ru_maxrss {h['ru_maxrss_mb']:.0f} MB); peak so far after bpy start-up and opening the rig "
              f"{h['rss_after_open_mb']:.0f} MB, after reading the capture {h['peak_rss_after_load_mb']:.0f} MB, "
              f"after the solve {h['peak_rss_after_solve_mb']:.0f} MB")
        b = hours.get("baseline")
        if b:
            print(f"  {b['method']}: {b['seconds']:.1f} s ({', '.join(f'{k} {v:.1f}' for k, v in b['timings'].items())}"
                  f" s), {b['keys']} keys, peak RSS {b['peak_rss_mb']:.0f} MB "
                  f"(ratios ours/baseline: time {h['seconds'] / b['seconds']:.3f}, keys {h['keys'] / b['keys']:.4f}, "
                  f"peak RSS {h['peak_rss_mb'] / b['peak_rss_mb']:.2f})")
        else:
            rate = [r["timings"]["bake"] / (args.seconds * FPS) for r in rows
                    if r["rig"] == "basic_model" and r["method"].endswith("raw empties")]
            if rate:
                print(f"  baseline not run for the hour (--no-hour-baseline): at this run's "
                      f"{rate[0] * 1e3:.2f} ms/frame its bake alone would take ~{rate[0] * h['frames'] / 60:.0f} min "
                      f"on the basic rig and would write ~{[r for r in rows if r['rig'] == 'basic_model'][1]['keys'] * h['frames'] / (args.seconds * FPS) / 1e6:.0f} M keys")
        result["hour"] = hours
    print(f"\nwhole benchmark: {time.perf_counter() - t_all:.0f} s")
    if args.json:
        def clean(o):
            if isinstance(o, dict):
                return {k: clean(v) for k, v in o.items()}
            if isinstance(o, (list, tuple)):
                return [clean(v) for v in o]
            if isinstance(o, (np.floating, np.integer)):
                return o.item()
            return o
        Path(args.json).write_text(json.dumps(clean(result), indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)  # bpy can hang or crash at interpreter exit (docs/blender_notes.md)
