# SPDX-License-Identifier: GPL-3.0-or-later
"""One take onto one rig, shared by the sidebar's operators and the headless CLI: mapping, measure, solve, keys."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from ...core.errors import InputError
from ..common.progress import sub_range
from .capture import CaptureFiles, read_capture
from .options import checked_options


@dataclass(frozen=True)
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


def retarget_take(armature_obj, capture: CaptureFiles, options=None, *, mapping: dict | None = None,
                  action_name: str | None = None, progress=None, report=print) -> TakeResult:
    """Solve one capture for one armature and key it; nothing in the file changes when this raises.

    Parameters
    ----------
    armature_obj : bpy.types.Object, an armature
    capture : CaptureFiles, a calibration + 2-D tracks (file or folder) or 3-D tracks
    options : core.solver.options.SolveOptions or None (the defaults); SolveOptions.from_mapping builds one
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
    (addon.common.transaction). ``fraction`` (0..1) is the progress; ``progress(fraction)`` is only ever called from the
    thread calling ``step``.
    """

    def __init__(self, armature_obj, capture: CaptureFiles, options=None, *, mapping: dict | None = None,
                 action_name: str | None = None, progress=None, report=print, threaded: bool = True):
        import bpy

        if not isinstance(capture, CaptureFiles):
            raise TypeError(f"capture must be an addon.retarget.capture.CaptureFiles, got {type(capture).__name__}")
        check_target(armature_obj)
        self.armature_obj = armature_obj
        self.capture = capture
        self.opts = checked_options(options)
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
        from ..common.transaction import Snapshot
        from .mapping import resolve_mapping
        from .measure import measure_rig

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
        from ...core.solver import pipeline

        def prog(f):
            self._check_cancel()
            report(f)

        prog(0.05)
        cap = read_capture(self.capture)
        self._lap("load")
        prog(0.1)
        self._outcome["motion"] = pipeline.solve(cap, self.measurement.body, self.opts,
                                                 progress=sub_range(prog, 0.1, 0.8))
        self._check_cancel()
        self._lap("solve")

    def _key(self) -> None:
        from .keyframes import retarget
        from .mapping import store_detection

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


def _take_result(armature_obj, motion, res, used, preset, measurement, capture: CaptureFiles,
                 timings) -> TakeResult:
    """The TakeResult of a finished job: the solver's counts (diagnostics.motion_counts) and what the retarget
    (keyframes.RetargetResult ``res``) wrote, including the rig's effectors evaluated by Blender against the
    character's FK (what keying lost)."""
    from .diagnostics import motion_counts

    counts = motion_counts(motion)
    counts["max_rig_deviation"] = float(res.max_deviation_mm) / 1000.0
    counts["rms_rig_deviation"] = float(res.rms_deviation_mm) / 1000.0
    timings = dict(timings)
    if motion.info.get("timings_s"):
        timings["solve_stages"] = dict(motion.info["timings_s"])
    frames = [int(x) for x in motion.frames]
    return TakeResult(
        armature=armature_obj.name, action=str(res.action_name), mapping=dict(used), preset=preset,
        body=measurement.body.to_dict(), frames=len(frames),
        frame_range=(frames[0], frames[-1]) if frames else (0, 0), keys=int(res.keyframes),
        keys_written=int(res.keys_written), warnings=list(res.warnings), timings=timings,
        sources=capture.sources(), motion=motion, **counts)
