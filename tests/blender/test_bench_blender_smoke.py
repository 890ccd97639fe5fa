# SPDX-License-Identifier: GPL-3.0-or-later
"""Smoke test of benchmarks/bench_blender.py on a 2-second take, so the benchmark cannot rot: both methods run on
the sample rigs and measure what the table reports (keys, effector error, jitter), and the baseline's rig set-up
does what the benchmark says it does. No timing is asserted."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from blender_env import ROOT

if str(ROOT / "benchmarks") not in sys.path:
    sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_blender as bb  # noqa: E402


@pytest.fixture
def bench(ext):
    """The benchmark module using the extension the test enabled (not a second copy of it)."""
    bb._PKG["pkg"] = ext
    try:
        yield bb
    finally:
        bb._PKG.clear()


def test_metrics_match_closed_forms():
    rng = np.random.default_rng(3)
    F, fps = 40, 60.0
    t = np.arange(F, dtype=np.float64)
    truth = rng.normal(0.0, 0.1, (1, 5, 3)) + np.zeros((F, 5, 3))
    # a cubic path x = a t^3 (t in frames) has third difference 6 a at every frame
    cubic = truth.copy()
    cubic[:, :, 0] += 2e-3 * t[:, None] ** 3
    assert bb.jitter(cubic) == pytest.approx(12.0, rel=1e-9)        # 6 * 2e-3 m = 12 mm/frame^3
    assert bb.jitter(truth) == pytest.approx(0.0, abs=1e-9)
    # x = c t^2: second difference 2 c per frame^2 -> 2 c fps^2 m/s^2 against a constant truth
    quad = truth.copy()
    quad[:, :, 1] += 1e-4 * t[:, None] ** 2
    assert bb.accel_error(quad, truth, fps) == pytest.approx(2e-4 * fps * fps, rel=1e-9)
    # a constant 3-4-0 mm offset everywhere, one NaN sample ignored
    off = truth + np.array([0.003, 0.004, 0.0])
    off[5, 2] = np.nan
    rms, mx = bb.error_mm(off, truth)
    assert rms == pytest.approx(5.0, rel=1e-9) and mx == pytest.approx(5.0, rel=1e-9)


def test_to_character_is_the_pipelines_transform():
    """Capture -> character world = origin + W ((R p + t) / s), checked against explicit numbers."""
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])   # 90 deg about Z
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = R, [0.1, 0.0, -0.05]
    W = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    ref = bb.Reference(m, 2.0, W, np.array([1.0, 2.0, 3.0]))
    p = np.array([[0.5, 0.2, 1.05]])
    model = (R @ p[0] + m[:3, 3]) / 2.0                                  # (-0.05, 0.25, 0.5)
    np.testing.assert_allclose(model, [-0.05, 0.25, 0.5], atol=1e-12)
    np.testing.assert_allclose(bb.to_character(ref, p)[0], np.array([1.0, 2.0, 3.0]) + W @ model, atol=1e-12)


def _pose_vs_rest_deg(arm, name: str) -> float:
    """Angle between a pose bone's evaluated armature-space rotation and its rest rotation, degrees."""
    import bpy

    ob = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
    a = np.array(ob.pose.bones[name].matrix)[:3, :3]
    b = np.array(arm.data.bones[name].matrix_local)[:3, :3]
    a = a / np.linalg.norm(a, axis=0)
    b = b / np.linalg.norm(b, axis=0)
    c = np.clip((np.trace(a.T @ b) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(c)))


@pytest.mark.parametrize("rig", ["basic_model", "mixamo_style", "rigify_generated"])
def test_baseline_setup_keeps_the_rest_pose(bench, rig):
    """Empties held at the rest effectors: the IK chains (pole angles; Rigify's IK controls after the FK -> IK
    switch) and the root's Child Of (incl. the Mixamo-style armature, rotated 90 deg and scaled 0.01) leave every
    limb bone at rest; shifting all empties shifts the evaluated effectors by exactly as much."""
    import bpy

    arm = bench.open_rig(rig)
    mapping = bench.ext("addon.retarget.mapping").detect(arm).mapping
    meas = bench.ext("addon.retarget.measure").measure_rig(arm, mapping, compute_rest_channels=False)
    EFF = bench.ext("core.names").EFFECTORS
    rest = np.array([meas.joints[e] for e in EFF])
    frames = np.array([0, 1])
    pts = np.stack([rest, rest + np.array([0.05, -0.04, 0.03])])        # frame 1: the whole body shifted
    empties = bench.make_empties(frames, pts)
    bones, _ = bench.constrain_rig(arm, mapping, meas, empties)
    assert len(bones) == (5 if rig == "rigify_generated" else 9)
    eff_map = bench.effector_mapping(arm, mapping)                       # Rigify: the DEF bones
    bpy.context.scene.frame_set(0)
    for role in ("LeftUpperArm", "LeftForearm", "RightUpperArm", "RightForearm",
                 "LeftThigh", "LeftShin", "RightThigh", "RightShin"):
        assert _pose_vs_rest_deg(arm, eff_map[role]) < 0.5, role
    eff = bench.rig_effectors(arm, eff_map, frames)
    np.testing.assert_allclose(eff[0], rest, atol=1e-3)
    np.testing.assert_allclose(eff[1], pts[1], atol=1e-3)


def test_both_methods_on_a_two_second_take(bench, tmp_path):
    import bpy

    take = bench.write_take(tmp_path / "take", 2.0)
    F = 120
    assert take.truth.shape == (F, 5, 3) and np.isfinite(take.truth).all()
    for rig in ("basic_model", "mixamo_style"):
        ours, ref = bench.run_ours(rig, take)
        truth_w = bench.to_character(ref, take.truth)
        r = bench.row(ours, truth_w, take.fps)
        assert ours.effectors.shape == (F, 5, 3) and np.isfinite(ours.effectors).all()
        assert r["keys"] > 0
        assert np.isfinite(r["err_rms_mm"]) and r["err_rms_mm"] < 50.0, r       # < 5 cm from the truth
        assert r["fk_max_mm"] < 2.0, r                                          # the retarget's promise
        # the truth's head sits where the character's head is at rest, give or take the actor's sway
        assert np.linalg.norm(truth_w[0, 0] - ours.effectors[0, 0]) < 0.05

        base = bench.run_baseline(rig, take, ref, ours.mapping)
        b = bench.row(base, truth_w, take.fps)
        arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
        fcs = bench.action_fcurves(arm)
        assert fcs and all(len(fc.keyframe_points) == F for fc in fcs)       # baked: a key every frame
        assert b["keys"] == F * len(fcs) > r["keys"]
        assert base.bones and not any(arm.pose.bones[n].constraints for n in base.bones)   # cleared by the bake
        assert np.isfinite(base.effectors).all() and np.isfinite(b["err_rms_mm"]) and b["err_rms_mm"] < 200.0
        # the baked root follows the head empty exactly (Child Of, baked), where the empty has keys
        ok = np.isfinite(base.empties[:, 0]).all(axis=1)
        assert ok.sum() > F // 2
        np.testing.assert_allclose(base.effectors[ok, 0], base.empties[ok, 0], atol=1e-3)
        # the hands and feet sit on their empties at most frames (IK; some targets are out of reach)
        d = np.linalg.norm(base.effectors[:, 1:] - base.empties[:, 1:], axis=-1)
        assert np.nanmedian(d) < 0.02
        # raw per-frame triangulation is much noisier than the fitted curves
        assert r["jitter"] < 0.2 * b["jitter"]
