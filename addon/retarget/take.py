# SPDX-License-Identifier: GPL-3.0-or-later
"""One take onto one rig, shared by the sidebar's operators and the headless CLI: mapping, measure, solve, keys."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from ...core.errors import InputError, RetargetError
from ..common.progress import sub_range


class MappingError(RetargetError):
    """A bone mapping that cannot be used on this armature; the message lists every role and bone to fix."""


def domain_errors() -> tuple:
    """Exception types whose message is meant for the user (reported as they are, no traceback)."""
    errs = [RetargetError]
    try:
        from . import measure

        rig_error = getattr(measure, "RigError", None)
        if isinstance(rig_error, type) and not issubclass(rig_error, RetargetError):
            errs.append(rig_error)
    except ImportError:
        pass
    return tuple(errs)


# -- options -----------------------------------------------------------------------------------------

def options_from_settings(settings) -> dict:
    """Scene.effector_retarget -> plain SolveOptions keyword values (limits as the degrees dict)."""
    from .props import limits_degrees

    return {
        "fps": settings.fps or None,
        "error_bound": float(settings.error_bound),
        "filter_strength": float(settings.filter_strength),
        "ik_every_frame": bool(settings.ik_every_frame),
        "reach_tolerance": float(settings.reach_tolerance),
        "align": settings.align,
        "scale_mode": settings.scale_mode,
        "limits": limits_degrees(settings.limits),
    }


def capture_from_settings(settings) -> dict:
    """Scene.effector_retarget -> ``{"calibration", "tracks2d", "tracks3d"}`` absolute paths (or None)."""
    import bpy

    def path(p):
        return bpy.path.abspath(p) if p else None

    return {"calibration": path(settings.calibration_path), "tracks2d": path(settings.tracks2d_path),
            "tracks3d": path(settings.tracks3d_path)}


def make_solve_options(options: dict | None):
    """SolveOptions from plain values (``limits`` a JointLimits, a degrees dict or None = the paper's)."""
    from ...core.kinematics import JointLimits
    from ...core.pipeline import SolveOptions

    kw = dict(options or {})
    lim = kw.pop("limits", None)
    if isinstance(lim, dict):
        kw["limits"] = JointLimits.from_dict(lim)
    elif lim is not None:
        kw["limits"] = lim
    try:
        opt = SolveOptions(**kw)
    except TypeError as e:
        raise InputError(f"unknown solve option: {e}") from None
    opt.check()
    return opt


def tracks2d_argument(path: str):
    """A 2-D tracks path as load_capture takes it: a folder holding only per-camera OpenPose folders becomes
    the sorted list of those folders; anything else is passed on unchanged."""
    p = Path(path)
    if p.is_dir() and not any(p.glob("*.json")):
        subs = sorted(d for d in p.iterdir() if d.is_dir() and any(d.glob("*.json")))
        if subs:
            return [str(d) for d in subs]
    return str(p)


def load_take(capture: dict, fps: float | None = None):
    """core.pipeline.load_capture on a ``{"calibration", "tracks2d", "tracks3d"}`` dict of paths."""
    from ...core.pipeline import load_capture

    t3 = capture.get("tracks3d") or None
    cal = capture.get("calibration") or None
    t2 = capture.get("tracks2d") or None
    if t3 is None and (cal is None or t2 is None):
        raise InputError("choose a calibration and 2-D tracks, or a 3-D track file")
    for what, p in (("calibration", cal), ("2-D tracks", t2), ("3-D tracks", t3)):
        if p is not None and not Path(p).exists():
            raise InputError(f"the {what} file does not exist: {p}")
    if t3 is not None:
        return load_capture(tracks3d=t3, fps=fps)
    return load_capture(calibration=cal, tracks2d=tracks2d_argument(t2), fps=fps)


# -- bone mapping ------------------------------------------------------------------------------------

def rig_bones(armature_obj) -> tuple[dict, dict]:
    """``({bone: parent or None}, {bone: rest head (x, y, z)})`` of an armature object, names only."""
    bones = armature_obj.data.bones
    return ({b.name: (b.parent.name if b.parent else None) for b in bones},
            {b.name: tuple(b.head_local) for b in bones})


def detect(armature_obj):
    """bonemap.detect_mapping on the armature's bones (hierarchy and rest heads)."""
    from . import bonemap

    parents, heads = rig_bones(armature_obj)
    return bonemap.detect_mapping(parents, heads)


def check_mapping(armature_obj, mapping: dict) -> None:
    """Raise MappingError naming every role and bone to fix (validate_mapping against the armature)."""
    from . import bonemap

    parents, _ = rig_bones(armature_obj)
    problems = bonemap.validate_mapping(mapping, parents)
    if problems:
        raise MappingError(f"bone mapping of '{armature_obj.name}' cannot be used: " + "; ".join(problems)
                           + " (fix it in Retarget > Bone Mapping or run Detect)")


def resolve_mapping(armature_obj, mapping: dict | None = None, *, report=print) -> tuple[dict, str, object]:
    """The mapping to use: ``mapping`` if given, else the one saved on the armature, else auto-detection.

    Returns ``(mapping, preset, detection)`` (detection None unless auto-detection ran; nothing is stored
    here); raises MappingError when the mapping is incomplete or wrong for this rig.
    """
    preset = "custom"
    det = None
    settings = getattr(armature_obj, "effector_retarget", None)
    if mapping is None and settings is not None and any(it.bone for it in settings.mapping):
        mapping = {it.role: it.bone for it in settings.mapping if it.bone}
        preset = settings.preset or "custom"
    if mapping is None:
        det = detect(armature_obj)
        if det.missing:
            raise MappingError(f"could not find bones for {', '.join(det.missing)} in '{armature_obj.name}' "
                               f"(best guess: {det.preset}); map them by hand or load a mapping file")
        mapping, preset = dict(det.mapping), det.preset
        report(f"'{armature_obj.name}': detected the {det.preset} bone mapping (confidence {det.confidence:.2f})")
    check_mapping(armature_obj, mapping)
    return mapping, preset, det


def store_detection(armature_obj, det) -> None:
    """Save an auto-detected mapping on the armature (Object.effector_retarget), when registered."""
    from . import bonemap

    if getattr(armature_obj, "override_library", None) is not None:
        return  # a library override's collection properties cannot grow: the mapping is detected again next time
    if det is not None and getattr(armature_obj, "effector_retarget", None) is not None:
        from .props import store_mapping

        store_mapping(armature_obj, det.mapping, bonemap.ALL_ROLES, det.preset, det.confidence)


# -- one take ------------------------------------------------------------------------------------

@dataclass
class TakeResult:
    """What one take on one rig produced; ``summary()`` is the JSON report entry."""

    armature: str
    action: str
    mapping: dict
    preset: str
    body: dict
    frames: int
    frame_range: tuple
    keys: int
    keys_written: int
    dropped_samples: int
    dropped_frames: int
    clamped_frames: int
    max_effector_error: float
    rms_effector_error: float
    max_rig_deviation: float = 0.0
    rms_rig_deviation: float = 0.0
    warnings: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    sources: dict = field(default_factory=dict)
    motion: object = None

    def summary(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "motion"}


def dropped_mask(removed, n_frames: int):
    """(F, 5) bool: samples the pipeline removed (large error, spike, speed, out of reach), from the
    ``diagnostics["removed"]`` reason codes; samples that were never seen (MISSING) are not drops."""
    import numpy as np

    from ...core.outliers import KEPT, MISSING

    r = np.asarray(removed if removed is not None else np.zeros((n_frames, 5)))
    r = r.reshape(n_frames, -1) if r.size else np.zeros((n_frames, 5))
    return (r != KEPT) & (r != MISSING)


def clamped_mask(flags, n_frames: int):
    """(F, 4) bool: limbs whose IK target was out of reach or hit a joint limit, from the solve_ik bitmasks
    in ``diagnostics["clamped"]`` (a resolved ambiguity is not a clamp)."""
    import numpy as np

    from ...core.ik import LIMIT_CLAMPED, REACH_CLAMPED

    f = np.asarray(flags if flags is not None else np.zeros((n_frames, 4)))
    f = f.reshape(n_frames, -1).astype(np.int64) if f.size else np.zeros((n_frames, 4), np.int64)
    return (f & (REACH_CLAMPED | LIMIT_CLAMPED)) != 0


def motion_counts(motion) -> dict:
    """Dropped samples/frames, clamped frames and the solver's effector error (filtered targets against the
    character's FK, metres) of a Motion."""
    import numpy as np

    F = len(motion.frames)
    removed = dropped_mask(motion.diagnostics.get("removed"), F)
    clamped = clamped_mask(motion.diagnostics.get("clamped"), F)
    err = motion.diagnostics.get("effector_error_m")
    if err is None:
        err = np.linalg.norm(np.asarray(motion.effectors) - np.asarray(motion.targets), axis=-1)
    err = np.asarray(err, dtype=np.float64)
    fin = err[np.isfinite(err)]
    return {"dropped_samples": int(removed.sum()), "dropped_frames": int(removed.any(1).sum()),
            "clamped_frames": int(clamped.any(1).sum()),
            "max_effector_error": float(fin.max()) if fin.size else 0.0,
            "rms_effector_error": float(np.sqrt(np.mean(fin ** 2))) if fin.size else 0.0}


def check_target(armature_obj) -> None:
    """Refuse, with what to do, an object the retarget cannot animate here: not an armature, linked from a library
    (its keys would not be saved in this file), a non-editable (system) library override, or an armature in Edit
    Mode (its bone edits are not in the armature data yet, so the rig would be measured as it was)."""
    if armature_obj is None or getattr(armature_obj, "type", None) != "ARMATURE":
        what = "nothing" if armature_obj is None else f"'{armature_obj.name}' ({armature_obj.type.lower()})"
        raise InputError(f"choose an armature object as the target rig (Retarget > Rig); got {what}")
    name = armature_obj.name
    lib = armature_obj.library
    if lib is not None:
        raise InputError(f"armature '{name}' is linked from the library '{lib.filepath}': keys written on it would "
                         "not be saved in this file; make a library override (Object > Library Override > Make) "
                         "and retarget the override")
    if not getattr(armature_obj, "is_editable", True):
        raise InputError(f"armature '{name}' is a library override that is not editable: make it editable "
                         "(Outliner > right-click > Library Override > Make Editable) and retarget again")
    if armature_obj.mode == "EDIT":
        raise InputError(f"armature '{name}' is in Edit Mode: its bone edits are not applied yet; leave Edit Mode "
                         "(Tab) and retarget again")


def retarget_take(armature_obj, capture: dict, options: dict | None = None, *, mapping: dict | None = None,
                  action_name: str | None = None, progress=None, report=print) -> TakeResult:
    """Solve one capture for one armature and key it; nothing in the file changes when this raises.

    Parameters
    ----------
    armature_obj : bpy.types.Object, an armature
    capture : dict with ``calibration``, ``tracks2d`` (file or folder) or ``tracks3d`` paths
    options : SolveOptions keyword values (``limits`` as ``{"LeftArm": [[lo, hi] x 3], ...}`` degrees)
    mapping : role -> bone; default the armature's saved mapping, else auto-detection
    progress : callable(fraction) or None; it may raise core.errors.Cancelled to stop (the file is rolled back)
    """
    return RetargetJob(armature_obj, capture, options, mapping=mapping, action_name=action_name,
                       progress=progress, report=report, threaded=False).run()


class RetargetJob:
    """One take onto one rig in steps, for the modal Retarget operator: call ``step()`` until it returns True
    (``result`` is then the TakeResult), or ``cancel()``.

    Stages: ``prepare`` (mapping, measuring the rig: bpy, in ``step``), ``solve`` (loading and solving the capture:
    the bpy-free core, in a worker thread when ``threaded``), ``key`` (writing the action: bpy, in ``step``).
    ``step(budget)`` lets the worker run for up to ``budget`` seconds and returns; ``cancel()`` makes the worker's
    next progress report raise core.errors.Cancelled, waits for it and rolls the scene back. The scene is
    snapshotted when the job starts; a failure (re-raised by ``step``) or a cancel puts it back as it was
    (addon.transaction). ``fraction`` (0..1) is the progress; ``progress(fraction)`` is only ever called from the
    thread calling ``step``.
    """

    def __init__(self, armature_obj, capture: dict, options: dict | None = None, *, mapping: dict | None = None,
                 action_name: str | None = None, progress=None, report=print, threaded: bool = True):
        import bpy

        check_target(armature_obj)
        self.armature_obj = armature_obj
        self.capture = dict(capture)
        self.opts = make_solve_options(options)
        self.mapping = mapping
        self.action_name = action_name
        self.report = report
        self.threaded = threaded
        self.scene = bpy.context.scene
        self.stage = "prepare"
        self.fraction = 0.0
        self.result: TakeResult | None = None
        self.timings: dict = {}
        self._progress = progress or (lambda f: None)
        self._snapshot = None
        self._thread = None
        self._outcome: dict = {}
        import threading

        self._cancel = threading.Event()
        self._t0 = time.perf_counter()

    # -- public ----------------------------------------------------------------------------------------
    def step(self, budget: float | None = 0.1) -> bool:
        """Advance the job; True when it has finished (``result`` set). Raises what failed, after the rollback."""
        try:
            if self.stage == "prepare":
                self._prepare()
                self.stage = "solve"
                self._start_solve()
            elif self.stage == "solve":
                if self._thread is not None:
                    self._thread.join(budget)
                    if self._thread.is_alive():
                        self._report(self.fraction)
                        return False
                    self._thread = None
                if "error" in self._outcome:
                    raise self._outcome["error"]
                self.stage = "key"
            elif self.stage == "key":
                self._key()
                self.stage = "done"
            elif self.stage == "cancelled":
                from ...core.errors import Cancelled

                raise Cancelled("the retarget was cancelled")
        except BaseException:
            self._abandon("failed")
            raise
        return self.stage == "done"

    def run(self) -> TakeResult:
        """Every step in this thread; returns the TakeResult."""
        while not self.step(None):
            pass
        return self.result

    def cancel(self, rollback: bool = True) -> None:
        """Stop the work and put the scene back as it was before the job (a finished job is left alone).

        ``rollback=False`` only stops the worker: for when Blender itself ends the operator (a file being loaded
        replaces the data the snapshot refers to)."""
        self._cancel.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self.stage not in ("done", "failed", "cancelled"):
            if not rollback:
                self._snapshot = None
            self._abandon("cancelled")

    # -- stages ----------------------------------------------------------------------------------------
    def _lap(self, name: str) -> None:
        t = time.perf_counter()
        self.timings[name] = round(t - self._t0, 4)
        self._t0 = t

    def _report(self, fraction: float) -> None:
        self.fraction = max(self.fraction, min(1.0, max(0.0, float(fraction))))
        self._progress(self.fraction)

    def _check_cancel(self) -> None:
        if self._cancel.is_set():
            from ...core.errors import Cancelled

            raise Cancelled("the retarget was cancelled")

    def _prepare(self) -> None:
        from .measure import measure_rig
        from ..common.transaction import Snapshot

        self._t0 = time.perf_counter()
        self._snapshot = Snapshot(self.scene, [self.armature_obj])
        self.used, self.preset, self.det = resolve_mapping(self.armature_obj, self.mapping, report=self.report)
        self.measurement = measure_rig(self.armature_obj, self.used)
        self._lap("measure")
        self._report(0.05)

    def _start_solve(self) -> None:
        if not self.threaded:
            self._solve(self._report)
            return
        import threading

        def worker():
            try:
                self._solve(self._worker_progress)
            except BaseException as e:  # handed to the thread calling step()
                self._outcome["error"] = e

        self._thread = threading.Thread(target=worker, name="effector_retarget_solve", daemon=True)
        self._thread.start()

    def _worker_progress(self, fraction: float) -> None:
        self.fraction = max(self.fraction, min(1.0, max(0.0, float(fraction))))

    def _solve(self, report) -> None:
        from ...core import pipeline

        def prog(f):
            self._check_cancel()
            report(f)

        prog(0.05)
        cap = load_take(self.capture, fps=self.opts.fps)
        self._lap("load")
        prog(0.1)
        self._outcome["motion"] = pipeline.solve(cap, self.measurement.body, self.opts,
                                                 progress=sub_range(prog, 0.1, 0.8))
        self._check_cancel()
        self._lap("solve")

    def _key(self) -> None:
        from .keyframes import retarget

        motion = self._outcome["motion"]
        res = retarget(self.armature_obj, motion, self.used, self.measurement, action_name=self.action_name,
                       progress=sub_range(self._report, 0.8, 1.0), report=self.report)
        self._lap("retarget")
        store_detection(self.armature_obj, self.det)
        self._report(1.0)
        self.result = _take_result(self.armature_obj, motion, res, self.used, self.preset, self.measurement,
                                   self.capture, self.timings)

    def _abandon(self, stage: str) -> None:
        self._cancel.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        snap, self._snapshot = self._snapshot, None
        self.stage = stage
        if snap is not None:
            snap.rollback()


def _take_result(armature_obj, motion, res, used, preset, measurement, capture, timings) -> TakeResult:
    counts = motion_counts(motion)
    # the rig's effectors (evaluated by Blender) against the character's FK: what keying lost
    counts["max_rig_deviation"] = float(getattr(res, "max_deviation_mm", 0.0) or 0.0) / 1000.0
    counts["rms_rig_deviation"] = float(getattr(res, "rms_deviation_mm", 0.0) or 0.0) / 1000.0
    keys = int(getattr(res, "keyframes", None) or motion.info.get("keys", len(motion.keyframes)))
    act = getattr(res, "action_name", "") or ""
    warnings = list(getattr(res, "warnings", []) or [])
    timings = dict(timings)
    if motion.info.get("timings_s"):
        timings["solve_stages"] = dict(motion.info["timings_s"])
    frames = [int(x) for x in motion.frames]
    return TakeResult(
        armature=armature_obj.name, action=str(act), mapping=dict(used), preset=preset,
        body=measurement.body.to_dict(), frames=len(frames),
        frame_range=(frames[0], frames[-1]) if frames else (0, 0), keys=keys,
        keys_written=int(getattr(res, "keys_written", 0) or 0), warnings=warnings, timings=timings,
        sources={k: v for k, v in capture.items() if v}, motion=motion, **counts)


def store_summary(scene, result: TakeResult, seconds: float = 0.0) -> None:
    """Copy a TakeResult into Scene.effector_retarget.result for the sidebar."""
    r = scene.effector_retarget.result
    r.valid = True
    r.armature = result.armature
    r.action = result.action
    r.frames = result.frames
    r.keys = result.keys
    r.dropped = result.dropped_samples
    r.clamps = result.clamped_frames
    r.max_error = result.max_effector_error
    r.max_deviation = result.max_rig_deviation
    r.seconds = seconds


def import_body(armature_obj=None, height: float = 1.75, report=print):
    """The body the imported targets are filtered for: the armature's measured body when it has a usable
    mapping, else the default body of ``height`` metres."""
    from ...core.body import default_body

    if armature_obj is not None:
        used, _, _ = resolve_mapping(armature_obj, report=report)
        from .measure import measure_rig

        return measure_rig(armature_obj, used).body
    return default_body(height)


def import_capture(scene, capture: dict, *, fps: float | None = None, armature_obj=None, height: float = 1.75,
                   options: dict | None = None, name: str | None = None, raw: bool = True, markers: bool = True,
                   progress=None, report=print):
    """Load, solve and build a capture in ``scene`` (importer.build_capture); nothing changes when it raises.

    Returns importer.ImportResult.
    """
    from ...core.pipeline import solve
    from .importer import build_capture
    from ..common.transaction import all_or_nothing

    prog = progress or (lambda f: None)
    opts = make_solve_options({**(options or {}), **({"fps": fps} if fps else {})})
    body = import_body(armature_obj, height, report=report)
    cap = load_take(capture, fps=opts.fps)
    prog(0.1)
    motion = solve(cap, body, opts, progress=sub_range(prog, 0.1, 0.9))
    if name is None:
        src = capture.get("tracks3d") or capture.get("tracks2d") or "Capture"
        name = Path(str(src).rstrip("/\\")).stem or "Capture"
    with all_or_nothing(scene):
        res = build_capture(scene, motion, name=name, raw=raw, markers=markers, report=report)
    prog(1.0)
    return res
