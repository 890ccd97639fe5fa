# SPDX-License-Identifier: GPL-3.0-or-later
"""Progress throughout and cancel: the core's progress/cancel protocol, the stepped RetargetJob and the modal
Retarget operator's logic (driven without window events), which leave the scene unchanged when cancelled."""

from __future__ import annotations

import threading
import types

import numpy as np
import pytest

from blender_env import ext_module
from er_helpers import basic_rig, fake_stages, scene_state, synthetic_motion, write_tracks3d_csv


@pytest.fixture(scope="module")
def take_dir(tmp_path_factory):
    """A folder for a 4-second synthetic stereo take (written by _write_take once the extension is enabled)."""
    return tmp_path_factory.mktemp("take")


def _write_take(d, seconds=4.0, seed=0):
    if not (d / "tracks2d.csv").exists():
        ext_module("core.sample").write_sample(d, seconds=seconds, seed=seed)
    return ext_module("addon.retarget.capture").CaptureFiles(calibration=str(d / "calibration.toml"),
                                                             tracks2d=str(d / "tracks2d.csv"))


def _capture(seconds, seed=0):
    sample = ext_module("core.sample")
    pipeline = ext_module("core.solver.pipeline")
    cams, tracks, _, _ = sample.sample_capture(seconds, 60.0, seed)
    return pipeline.Capture(cameras=cams, tracks2d=tracks, fps=60.0)


# -- the core's protocol --------------------------------------------------------------------------------

def test_solve_progress_is_monotonic_and_dense(ext, monkeypatch):
    """Fractions never decrease, end at 1, come inside triangulation (chunks) and the target fit (every
    effector fit), and no two consecutive reports are further apart than the longest unsplit stage."""
    pipeline = ext_module("core.solver.pipeline")
    body = ext_module("core.body").default_body(1.75)
    monkeypatch.setattr(pipeline, "TRIANGULATE_CHUNK_FRAMES", 300)  # 40 s = 2400 frames -> 8 chunks
    seen = []
    pipeline.solve(_capture(40.0), body, pipeline.SolveOptions(), progress=seen.append)
    f = np.array(seen)
    assert np.all(np.diff(f) >= 0) and f[-1] == 1.0 and f.min() >= 0
    ends = pipeline.STAGE_END
    tri = f[f <= ends["triangulate"]]
    assert tri.size >= 8 and np.all(np.diff(tri) <= 1.01 * ends["triangulate"] / 8)
    fit = f[(f > ends["reach"]) & (f <= ends["fit_targets"])]
    assert fit.size >= 5 * 4  # at least four rounds of five effector fits
    # the outliers stage (0.145 -> 0.25) is the longest one reported only at its end
    assert np.max(np.diff(np.concatenate([[0.0], f]))) <= ends["outliers"] - ends["align"] + 1e-9


def test_chunked_triangulation_equals_one_call(ext):
    pipeline = ext_module("core.solver.pipeline")
    triangulate = ext_module("core.solver.triangulate").triangulate
    cap = _capture(12.0, seed=3)
    whole = triangulate(cap.cameras, cap.tracks2d, max_error_px=15.0)
    seen = []
    parts = pipeline.triangulate_chunked(cap.cameras, cap.tracks2d, 15.0, progress=seen.append, chunk_frames=97)
    for k in ("frames", "points", "error", "view_error", "views", "n_views"):
        np.testing.assert_array_equal(getattr(parts, k), getattr(whole, k), err_msg=k)
    assert parts.single_view is cap.tracks2d
    n = int(np.ceil(cap.tracks2d.frames.size / 97))
    np.testing.assert_allclose(seen, np.minimum(np.arange(1, n + 1) * 97, cap.tracks2d.frames.size)
                               / cap.tracks2d.frames.size)


@pytest.mark.parametrize("stop_at", [0.05, 0.5, 0.9])
def test_cancelled_from_the_callback_stops_the_solve(ext, stop_at):
    """The callback raising Cancelled ends solve at once (no report after it), in any stage."""
    pipeline = ext_module("core.solver.pipeline")
    Cancelled = ext_module("core.errors").Cancelled
    body = ext_module("core.body").default_body(1.75)
    seen = []

    def progress(f):
        seen.append(f)
        if f >= stop_at:
            raise Cancelled("stop")

    with pytest.raises(Cancelled, match="stop"):
        pipeline.solve(_capture(6.0), body, pipeline.SolveOptions(), progress=progress)
    assert seen[-1] >= stop_at and all(x < stop_at for x in seen[:-1])
    assert issubclass(Cancelled, ext_module("core.errors").RetargetError)


# -- the stepped job ---------------------------------------------------------------------------------

def _rig_with_user_action():
    """The basic rig with an action of the user's assigned (which must stay as it is)."""
    import bpy

    ob = basic_rig()
    act = bpy.data.actions.new("users_own")
    ob.animation_data_create().action = act
    ob.pose.bones[0].location = (0.1, 0.2, 0.3)
    return ob


def _gate_solve(monkeypatch, at=0.3):
    """Wrap core.solver.pipeline.solve: at the first report >= ``at`` the solver thread waits until the job is
    cancelled, then goes on reporting (which must raise Cancelled). Returns the record."""
    pipeline = ext_module("core.solver.pipeline")
    real = pipeline.solve
    rec = {"reached": threading.Event(), "job": None, "raised": None, "after": []}

    def solve(capture, body, options=None, progress=None):
        def prog(f):
            if rec["reached"].is_set():
                rec["after"].append(f)
            elif f >= at:
                rec["reached"].set()
                rec["job"]._cancel.wait(30)
            progress(f)

        try:
            return real(capture, body, options, progress=prog)
        except BaseException as e:
            rec["raised"] = type(e).__name__
            raise

    monkeypatch.setattr(pipeline, "solve", solve)
    return rec


def test_job_cancel_mid_solve_changes_nothing(ext, take_dir, monkeypatch):
    import bpy

    take = ext_module("addon.retarget.take")
    cap = _write_take(take_dir)
    ob = _rig_with_user_action()
    before = scene_state([ob.name])
    rec = _gate_solve(monkeypatch)
    job = take.RetargetJob(ob, cap, action_name="take", report=lambda m: None)
    rec["job"] = job
    fractions = []
    for _ in range(2000):
        assert job.step(0.01) is False
        fractions.append(job.fraction)
        if rec["reached"].is_set():
            break
    assert rec["reached"].is_set() and job.stage == "solve"
    assert 0.1 <= job.fraction < 0.8
    job.cancel()
    assert job.stage == "cancelled" and job._thread is None and job.result is None
    assert rec["raised"] == "Cancelled" and rec["after"] == []  # the report after the cancel raised
    assert scene_state([ob.name]) == before
    assert "take" not in bpy.data.actions
    assert np.all(np.diff(fractions) >= 0)
    with pytest.raises(ext_module("core.errors").Cancelled):
        job.step()


def test_job_steps_to_the_same_result_as_retarget_take(ext, take_dir):
    import bpy

    take = ext_module("addon.retarget.take")
    cap = _write_take(take_dir)
    ob = basic_rig()
    job = take.RetargetJob(ob, cap, action_name="stepped", report=lambda m: None)
    fractions, n = [], 0
    while not job.step(0.05):
        fractions.append(job.fraction)
        n += 1
        assert n < 5000
    assert job.stage == "done" and job.fraction == 1.0 and np.all(np.diff(fractions) >= 0)
    sync = take.retarget_take(ob, cap, action_name="direct", report=lambda m: None)
    a, b = job.result.summary(), sync.summary()
    assert a["action"] == "stepped" and b["action"] == "direct"
    for k in ("frames", "keys", "frame_range", "dropped_samples", "clamped_frames", "mapping", "body"):
        assert a[k] == b[k], k
    assert a["max_effector_error"] == pytest.approx(b["max_effector_error"], abs=1e-9)
    assert {"stepped", "direct"} <= set(bpy.data.actions.keys())
    job.cancel()  # a finished job is left alone
    assert "stepped" in bpy.data.actions


def test_retarget_take_cancelled_by_its_callback_rolls_back(ext, take_dir):
    take = ext_module("addon.retarget.take")
    Cancelled = ext_module("core.errors").Cancelled
    cap = _write_take(take_dir)
    ob = _rig_with_user_action()
    before = scene_state([ob.name])

    def progress(f):
        if f > 0.85:  # while keying (0.8..1): the action exists by then
            raise Cancelled("user stop")

    with pytest.raises(Cancelled, match="user stop"):
        take.retarget_take(ob, cap, action_name="take", progress=progress, report=lambda m: None)
    assert scene_state([ob.name]) == before


# -- the modal operator's logic ------------------------------------------------------------------------

class _Op:
    """Stand-in for the operator: collects its reports."""

    def __init__(self):
        self.reports = []

    def report(self, kind, message):
        self.reports.append((sorted(kind)[0], message))


def _scene_take(bpy, cap):
    s = bpy.context.scene.effector_retarget
    s.calibration_path, s.tracks2d_path = cap.calibration, cap.tracks2d


def test_modal_cancel_puts_everything_back(ext, take_dir, monkeypatch):
    import bpy

    ops = ext_module("addon.retarget.ops")
    cap = _write_take(take_dir)
    ob = _rig_with_user_action()
    _scene_take(bpy, cap)
    before = scene_state([ob.name])
    rec = _gate_solve(monkeypatch)
    op = _Op()
    modal = ops.RetargetModal(op, "take")
    assert modal.start(bpy.context) == {"RUNNING_MODAL"}
    rec["job"] = modal.job
    assert modal.timer is not None  # the bpy module has a (dummy) window
    for _ in range(2000):
        assert modal.step(bpy.context) == {"RUNNING_MODAL"}
        if rec["reached"].is_set():
            break
    assert rec["reached"].is_set()
    assert modal.cancel(bpy.context) == {"CANCELLED"}
    assert modal.timer is None and modal.job is None
    assert ("WARNING", "Retarget cancelled: nothing was changed") in op.reports
    assert scene_state([ob.name]) == before
    assert not bpy.context.scene.effector_retarget.result.valid


def test_modal_runs_to_the_end(ext, take_dir):
    import bpy

    ops = ext_module("addon.retarget.ops")
    cap = _write_take(take_dir)
    ob = basic_rig()
    _scene_take(bpy, cap)
    op = _Op()
    modal = ops.RetargetModal(op, "walk")
    assert modal.start(bpy.context) == {"RUNNING_MODAL"}
    ret, n = {"RUNNING_MODAL"}, 0
    while ret == {"RUNNING_MODAL"}:
        ret = modal.step(bpy.context)
        n += 1
        assert n < 5000
    assert ret == {"FINISHED"} and n >= 3  # prepare, solve (polled), key
    assert ob.animation_data.action.name == "walk"
    r = bpy.context.scene.effector_retarget.result
    assert r.valid and r.action == "walk" and r.frames == 240
    assert any(k == "INFO" and "keys in 'walk'" in m for k, m in op.reports)
    assert modal.timer is None and modal.job is None


def test_modal_failure_reports_and_rolls_back(ext, tmp_path, monkeypatch):
    import bpy

    ops = ext_module("addon.retarget.ops")
    ob = basic_rig()
    bpy.context.scene.effector_retarget.tracks3d_path = str(write_tracks3d_csv(tmp_path / "t.csv",
                                                                              synthetic_motion()))
    fake_stages(monkeypatch, fail_in_retarget=True)
    before = scene_state([ob.name])
    op = _Op()
    modal = ops.RetargetModal(op, "walk")
    assert modal.start(bpy.context) == {"RUNNING_MODAL"}
    ret, n = {"RUNNING_MODAL"}, 0
    while ret == {"RUNNING_MODAL"}:
        ret = modal.step(bpy.context)
        n += 1
        assert n < 5000
    assert ret == {"CANCELLED"}
    assert any(k == "ERROR" and "retarget exploded half way" in m for k, m in op.reports)
    assert scene_state([ob.name]) == before and "LeftoverEmpty" not in bpy.data.objects
    assert modal.timer is None and modal.job is None


class _WM:
    """The window manager, with modal_handler_add recorded (the bpy module has no event loop to run handlers)."""

    def __init__(self, wm):
        self._wm = wm
        self.handlers = []

    def modal_handler_add(self, op):
        self.handlers.append(op)
        return True

    def __getattr__(self, name):
        return getattr(self._wm, name)


class _Context:
    """bpy.context with that window manager."""

    def __init__(self, ctx):
        self._ctx = ctx
        self.window_manager = _WM(ctx.window_manager)

    def __getattr__(self, name):
        return getattr(self._ctx, name)


def _event(kind, value="NOTHING", timer=None):
    return types.SimpleNamespace(type=kind, value=value, timer=timer)


def _operator(action_name):
    """Stands in for the ER_OT_retarget instance Blender would make: its property and report()."""
    op = types.SimpleNamespace(action_name=action_name, reports=[])
    op.report = lambda kind, message: op.reports.append((sorted(kind)[0], message))
    return op


def test_operator_invoke_modal_cancel_route_the_events(ext, take_dir, monkeypatch):
    """ER_OT_retarget's own invoke/modal/cancel, driven with the events Blender would send: invoke starts the job
    and registers the modal handler; only our timer's ticks step the job (other timers, mouse moves and an Esc
    release do not); the ticks run it to the end; Esc pressed mid-solve cancels and puts the scene back; Blender
    ending the operator only stops the worker."""
    import bpy

    ops = ext_module("addon.retarget.ops")
    cls = ops.ER_OT_retarget
    cap = _write_take(take_dir)
    ob = _rig_with_user_action()
    _scene_take(bpy, cap)
    before = scene_state([ob.name])
    # a run to the end
    ctx, op = _Context(bpy.context), _operator("walk")
    assert cls.invoke(op, ctx, _event("NONE")) == {"RUNNING_MODAL"}
    assert ctx.window_manager.handlers == [op] and op._modal.timer is not None
    job = op._modal.job
    for ev in (_event("MOUSEMOVE"), _event("TIMER", timer=object()), _event("ESC", "RELEASE")):
        assert cls.modal(op, ctx, ev) == {"RUNNING_MODAL"}
    assert job.stage == "prepare" and job.fraction == 0.0        # none of those stepped the job
    ret, n = {"RUNNING_MODAL"}, 0
    while ret == {"RUNNING_MODAL"}:
        ret = cls.modal(op, ctx, _event("TIMER", timer=op._modal.timer))
        n += 1
        assert n < 5000
    assert ret == {"FINISHED"} and job.stage == "done" and op._modal.timer is None
    assert ob.animation_data.action.name == "walk" and bpy.context.scene.effector_retarget.result.action == "walk"
    assert any(k == "INFO" and "keys in 'walk'" in m for k, m in op.reports)
    # Esc pressed while the solver runs: cancelled, the scene as it was before the run
    bpy.data.actions.remove(bpy.data.actions["walk"])
    ob.animation_data.action = bpy.data.actions["users_own"]
    bpy.context.scene.effector_retarget.result.valid = False
    before = scene_state([ob.name])
    rec = _gate_solve(monkeypatch)
    ctx, op = _Context(bpy.context), _operator("take")
    assert cls.invoke(op, ctx, _event("NONE")) == {"RUNNING_MODAL"}
    rec["job"] = op._modal.job
    while not rec["reached"].is_set():
        assert cls.modal(op, ctx, _event("TIMER", timer=op._modal.timer)) == {"RUNNING_MODAL"}
    assert cls.modal(op, ctx, _event("ESC", "PRESS")) == {"CANCELLED"}
    assert rec["raised"] == "Cancelled" and op._modal.job is None and op._modal.timer is None
    assert ("WARNING", "Retarget cancelled: nothing was changed") in op.reports
    assert scene_state([ob.name]) == before
    # Blender ends the operator (a file is loaded): the worker stops, nothing is reported or rolled back
    ctx, op = _Context(bpy.context), _operator("take")
    rec["reached"].clear()
    cls.invoke(op, ctx, _event("NONE"))
    job = rec["job"] = op._modal.job
    while not rec["reached"].is_set():
        cls.modal(op, ctx, _event("TIMER", timer=op._modal.timer))
    cls.cancel(op, ctx)
    assert job.stage == "cancelled" and job._thread is None and op._modal.job is None
    assert not [r for r in op.reports if r[0] != "INFO"]


def test_blender_ending_the_operator_only_stops_the_worker(ext, take_dir, monkeypatch):
    """Operator.cancel (a file being loaded): the solver thread stops, nothing is rolled back or reported."""
    import bpy

    ops = ext_module("addon.retarget.ops")
    cap = _write_take(take_dir)
    basic_rig()
    _scene_take(bpy, cap)
    rec = _gate_solve(monkeypatch)
    op = _Op()
    modal = ops.RetargetModal(op, "take")
    modal.start(bpy.context)
    job = rec["job"] = modal.job
    marker = bpy.data.objects.new("made_meanwhile", None)  # stands for data the snapshot does not know
    while not rec["reached"].is_set():
        modal.step(bpy.context)
    assert modal.cancel(bpy.context, quiet=True) == {"CANCELLED"}
    assert job.stage == "cancelled" and job._thread is None and rec["raised"] == "Cancelled"
    assert marker.name in bpy.data.objects and not [r for r in op.reports if r[0] != "INFO"]
