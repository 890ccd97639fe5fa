# SPDX-License-Identifier: GPL-3.0-or-later
"""The whole core pipeline, end to end, against ground truth and real data."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from support import ROOT, shared_data

from core.body import default_body
from core.cameras import Camera
from core.data import Tracks2D
from core.errors import CaptureError, InputError
from core.solver.kinematics import JointLimits, forward_kinematics
from core.motion import load_motion
from core.names import CHANNELS, EFFECTORS
from core.data import Capture
from core.formats import load_capture
from core.solver.options import SolveOptions
from core.solver.pipeline import solve

sys.path.insert(0, str(ROOT / "benchmarks"))
from baselines import plain_dlt  # noqa: E402


@pytest.fixture(scope="module")
def cmu_walk():
    from core.sample import mocap_stereo_capture

    cams, t2, truth = mocap_stereo_capture(shared_data("mocap", "cmu", "131_01.bvh"), seed=3)
    motion = solve(Capture(cameras=cams, tracks2d=t2, fps=truth.fps), default_body(1.75))
    return cams, t2, truth, motion


def test_cmu_walk_targets_close_to_truth_and_far_better_than_plain_dlt(cmu_walk):
    cams, t2, truth, motion = cmu_walk
    idx = np.searchsorted(motion.frames, truth.frames)
    tgt = motion.to_capture_world(motion.targets[idx])
    err = np.linalg.norm(tgt - truth.points, axis=-1)
    dlt = plain_dlt(cams, t2)[np.searchsorted(t2.frames, truth.frames)]
    err_dlt = np.linalg.norm(dlt - truth.points, axis=-1)
    rms = np.sqrt(np.mean(err ** 2))
    rms_dlt = np.sqrt(np.nanmean(err_dlt ** 2))
    assert np.all(np.isfinite(err)), "every frame gets a target, gaps included"
    assert rms < 0.035, f"targets RMS {rms * 1000:.1f} mm"
    assert rms < 0.6 * rms_dlt
    assert np.median(err) < 0.01


def test_result_is_consistent_fk_limits_keys(cmu_walk):
    _, _, truth, motion = cmu_walk
    F = len(motion.frames)
    assert motion.channels.shape == (F, 15) and np.all(np.isfinite(motion.channels))
    fk = forward_kinematics(motion.channels, motion.body)["effectors"]
    np.testing.assert_allclose(fk, motion.effectors, atol=1e-9)
    lim = JointLimits.paper().table
    ang = motion.channels[:, 3:].reshape(F, 4, 3)
    assert np.all(ang >= lim[None, :, :, 0] - 0.5) and np.all(ang <= lim[None, :, :, 1] + 0.5)
    # the channel spline evaluates to the per-frame channels; keys are its knots, far fewer than frames
    np.testing.assert_allclose(motion.spline(motion.frames.astype(float)), motion.channels, atol=1e-9)
    k = motion.keyframes
    assert k[0] == motion.frames[0] and k[-1] == motion.frames[-1]
    assert 5 < len(k) < 0.4 * F
    # the heel of the walk: effectors follow the targets closely where the limb can reach them
    err = np.linalg.norm(motion.effectors - motion.targets, axis=-1)
    assert np.median(err) < 0.01
    # head height scaling: CMU subject 131's Head joint is ~1.33 m above the floor, the character's 1.636 m
    assert 0.7 < motion.info["scale"]["factor"] < 0.95


def test_motion_json_round_trip(cmu_walk, tmp_path):
    motion = cmu_walk[3]
    p = tmp_path / "m.json"
    motion.save(p)
    d = json.loads(p.read_text())
    for key in ("fps", "frame_start", "channels", "targets", "effectors", "keyframes", "diagnostics"):
        assert key in d
    assert set(d["channels"]) == set(CHANNELS) and set(d["effectors"]) == set(EFFECTORS)
    m2 = load_motion(p)
    np.testing.assert_allclose(m2.channels, motion.channels, atol=2e-6)
    np.testing.assert_allclose(m2.spline(m2.frames.astype(float)), motion.channels, atol=1e-5)


def test_still_pose_gets_few_keys_a_kick_many():
    from core.sample import fit_rig, make_motion, project_capture

    counts = {}
    for kind in ("idle", "kick"):
        truth = make_motion(8.0, 60.0, seed=2, kind=kind)
        cams, _ = fit_rig(truth)
        t2, _ = project_capture(cams, truth, seed=2)
        m = solve(Capture(cameras=cams, tracks2d=t2, fps=60.0), default_body(1.75))
        counts[kind] = len(m.keyframes)
    assert counts["idle"] * 1.5 < counts["kick"], counts


def test_real_multiview_openpose_reprojects_better_than_plain_dlt():
    """Pose2Sim's 4-camera OpenPose capture: the filtered targets reproject onto the actor's detections much closer
    than a plain DLT over all detections does (the issue quotes 9-19 px per camera for the plain DLT)."""
    root = shared_data("multiview", "pose2sim_balancing")
    folders = sorted(p for p in root.iterdir() if p.is_dir())
    cap = load_capture(root / "Calib_qualisys.toml", [str(f) for f in folders])
    assert cap.fps is None  # OpenPose files carry no frame rate: it is an option
    body = default_body(1.75)
    m = solve(cap, body, SolveOptions(scale_mode="none", fps=60.0))
    assert m.fps == 60.0 and m.info["fps_source"] == "option"
    t2 = cap.tracks2d
    tg = m.to_capture_world(m.targets[np.searchsorted(m.frames, t2.frames)])
    dlt = plain_dlt(cap.cameras, t2)
    by = {c.name: c for c in cap.cameras}
    ours, plain = [], []
    for c, name in enumerate(t2.cameras):
        seen = np.isfinite(t2.points[c]).all(-1)
        ours.append(np.median(np.linalg.norm(by[name].project(tg)[seen] - t2.points[c][seen], axis=-1)))
        ok = seen & np.isfinite(dlt).all(-1)
        plain.append(np.median(np.linalg.norm(by[name].project(dlt)[ok] - t2.points[c][ok], axis=-1)))
    assert np.median(ours) < 0.6 * np.median(plain), (ours, plain)


def test_tracks3d_input_and_missing_fps(tmp_path):
    from core.formats import write_tracks3d
    from core.sample import make_motion

    truth = make_motion(4.0, 30.0, seed=1)
    p = tmp_path / "t.csv"
    truth.fps = None
    write_tracks3d(truth, p)
    cap = load_capture(tracks3d=p)
    with pytest.raises(InputError, match=r"no frame rate: set the frame rate \(option fps\)") as e:
        solve(cap, default_body(1.75))
    assert e.value.option == "fps" and "--" not in str(e.value)  # the core names the option, not a CLI flag
    m = solve(cap, default_body(1.75), SolveOptions(fps=30.0))
    assert m.fps == 30.0 and np.all(np.isfinite(m.channels))
    assert m.info["fps_source"] == "option" and "fps_option_unused" not in m.info
    # the command line words the same error with its flag
    r = run_cli("solve", "--tracks3d", str(p), "--out", str(tmp_path / "m.json"), "--quiet")
    assert r.returncode == 2 and "set the frame rate (--fps)" in r.stderr, r.stderr


def test_the_inputs_frame_rate_wins_over_the_option_and_info_says_so(tmp_path):
    from core.formats import write_tracks3d
    from core.sample import make_motion

    truth = make_motion(3.0, 30.0, seed=2)
    p = tmp_path / "t.csv"
    write_tracks3d(truth, p)                      # the file says fps=30
    cap = load_capture(tracks3d=p)
    assert cap.fps == 30.0
    m = solve(cap, default_body(1.75), SolveOptions(fps=50.0))
    assert m.fps == 30.0 and m.info["fps_source"] == "input" and m.info["fps_option_unused"] == 50.0
    same = solve(cap, default_body(1.75), SolveOptions(fps=30.0))   # the same rate twice is no conflict
    assert same.info["fps_source"] == "input" and "fps_option_unused" not in same.info
    np.testing.assert_array_equal(same.channels, m.channels)        # the unused option changed nothing


def test_effector_never_seen_is_named():
    from core.sample import fit_rig, make_motion, project_capture

    truth = make_motion(3.0, 30.0, seed=1)
    cams, _ = fit_rig(truth)
    t2, _ = project_capture(cams, truth, seed=1)
    pts = t2.points.copy()
    pts[:, :, EFFECTORS.index("LeftFoot")] = np.nan
    bad = Tracks2D(t2.cameras, t2.frames, pts, t2.confidence, t2.fps)
    with pytest.raises(CaptureError, match="LeftFoot"):
        solve(Capture(cameras=cams, tracks2d=bad, fps=30.0), default_body(1.75))


def run_cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "core", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def test_cli_solve_sample(tmp_path):
    """The command line solves what the Python API solves: the same defaults (options, a 1.75 m body), the same
    channels; an option given on the command line reaches the solve."""
    out = tmp_path / "motion.json"
    take = ("samples/studio_take/calibration.toml", "samples/studio_take/tracks2d.csv")
    r = run_cli("solve", "--calibration", take[0], "--tracks2d", take[1], "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    m = load_motion(out)
    assert len(m.frames) == 480 and m.fps == 60.0
    ref = solve(load_capture(ROOT / take[0], ROOT / take[1]), default_body(1.75))
    np.testing.assert_array_equal(m.keyframes, ref.keyframes)
    np.testing.assert_allclose(m.channels, ref.channels, atol=1e-6)     # MOTION.json stores float32-exact text
    r = run_cli("solve", "--calibration", take[0], "--tracks2d", take[1], "--out", str(out), "--quiet",
                "--error-bound", "0.02")
    assert r.returncode == 0, r.stderr
    coarse = solve(load_capture(ROOT / take[0], ROOT / take[1]), default_body(1.75), SolveOptions(error_bound=0.02))
    np.testing.assert_array_equal(load_motion(out).keyframes, coarse.keyframes)
    assert coarse.keyframes.size < ref.keyframes.size


@pytest.mark.parametrize("args, needle", [
    (("solve", "--calibration", "nope.toml", "--tracks2d", "samples/studio_take/tracks2d.csv", "--out", "x.json"),
     "nope.toml"),
    (("solve", "--tracks3d", "samples/studio_take/calibration.toml", "--out", "x.json"), "calibration.toml"),
    (("solve", "--out", "x.json"), "--calibration"),
    (("body", "--height", "-3", "--out", "b.json"), "height"),
])
def test_cli_bad_input_is_one_line(tmp_path, args, needle):
    r = run_cli(*[str(tmp_path / a) if a in ("x.json", "b.json") else a for a in args])
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_cli_body(tmp_path):
    """The written file holds Winter's proportions of a 1.80 m person (Drillis & Contini, Winter 2009 Fig. 4.1:
    chin 0.870 H, shoulder 0.818 H, elbow 0.630 H, wrist 0.485 H, hip 0.530 H, knee 0.285 H, ankle 0.039 H,
    shoulder width 0.259 H), read as plain JSON."""
    import json

    out = tmp_path / "b.json"
    r = run_cli("body", "--height", "1.8", "--out", str(out))
    assert r.returncode == 0, r.stderr
    d = json.loads(out.read_text())
    H = 1.8
    assert d["head_height"] == pytest.approx((1.0 + 0.870) / 2 * H, abs=1e-9)
    assert d["lengths"]["LeftUpperArm"] == pytest.approx((0.818 - 0.630) * H, abs=1e-9)
    assert d["lengths"]["RightForearm"] == pytest.approx((0.630 - 0.485) * H, abs=1e-9)
    assert d["lengths"]["LeftThigh"] == pytest.approx((0.530 - 0.285) * H, abs=1e-9)
    assert d["lengths"]["RightShin"] == pytest.approx((0.285 - 0.039) * H, abs=1e-9)
    assert d["offsets"]["LeftShoulder"] == pytest.approx([0.259 / 2 * H, 0.0, (0.818 - 0.935) * H], abs=1e-9)


def test_parallel_target_fits_equal_serial(monkeypatch):
    """Long takes fit the five effectors two at a time: the result is the serial one."""
    import core.solver.targets as pl
    from core.sample import fit_rig, make_motion, project_capture

    truth = make_motion(6.0, 60.0, seed=4)
    cams, _ = fit_rig(truth)
    t2, _ = project_capture(cams, truth, seed=4)
    cap = Capture(cameras=cams, tracks2d=t2, fps=60.0)
    monkeypatch.setattr(pl, "PARALLEL_FIT_FRAMES", 10 ** 9)
    serial = solve(cap, default_body(1.75))
    monkeypatch.setattr(pl, "PARALLEL_FIT_FRAMES", 0)
    parallel = solve(cap, default_body(1.75))
    # the same arithmetic; only the last bits may differ with memory layout (numpy 1.26)
    np.testing.assert_array_equal(parallel.keyframes, serial.keyframes)
    np.testing.assert_allclose(parallel.channels, serial.channels, rtol=0, atol=1e-9)
