# SPDX-License-Identifier: GPL-3.0-or-later
"""The headless batch: the registered ``-c effector_retarget`` command, many rigs x many takes, the script forms."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from blender_env import ROOT, _disable, _enable, ext_module
from er_helpers import (basic_rig, core_solve, fake_stages, plain_counts, rig_deviation, synthetic_motion,
                        write_tracks3d_csv)


@pytest.mark.own_extension_cycle
def test_cli_command_registered_and_removed(bpy_module, monkeypatch):
    bpy = bpy_module
    seen = {"reg": [], "unreg": []}
    real_reg, real_unreg = bpy.utils.register_cli_command, bpy.utils.unregister_cli_command

    def reg(cli_id, fn):
        handle = real_reg(cli_id, fn)
        seen["reg"].append((cli_id, fn, handle))
        return handle

    def unreg(handle):
        seen["unreg"].append(handle)
        return real_unreg(handle)

    monkeypatch.setattr(bpy.utils, "register_cli_command", reg)
    monkeypatch.setattr(bpy.utils, "unregister_cli_command", unreg)
    _enable(bpy)
    try:
        cli = ext_module("addon.cli")
        assert [(i, f) for i, f, _ in seen["reg"]] == [("effector_retarget", cli.cli_command)]
        fn = seen["reg"][0][1]
        assert fn(["--help"]) == 0
    finally:
        _disable()
    assert seen["unreg"] == [seen["reg"][0][2]]
    assert cli._state["handle"] is None


def test_usage_errors_are_one_line(ext, capsys, tmp_path):
    cli = ext_module("addon.cli")
    assert cli.cli_command(["retarget"]) == 2  # --take is required
    assert "--take" in capsys.readouterr().err
    tracks = tmp_path / "tracks2d.csv"
    tracks.write_text("frame,camera,effector,x,y\n1,left,Head,1,2\n")
    assert cli.cli_command(["retarget", "--take", str(tracks)]) == 2      # 2-D tracks alone: no calibration
    assert (f"--take #1: {tracks} is 2-D tracks: give the calibration before them (--take CALIBRATION TRACKS2D)"
            in capsys.readouterr().err)
    assert cli.cli_command(["detect", "--rig", str(tmp_path / "nope.blend")]) == 2
    assert f"rig file not found: {tmp_path / 'nope.blend'}" in capsys.readouterr().err


def _save_rig(path, height=None):
    import bpy
    import make_rigs  # noqa: F401  (sample_rigs on sys.path through er_helpers)

    bpy.ops.wm.read_homefile(use_empty=True)
    if height is None:
        basic_rig()
    else:
        ob = make_rigs.basic_model(height)
        bpy.context.view_layer.objects.active = ob
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def _takes(tmp_path):
    a = synthetic_motion(n_frames=30, start=1, seed=1)
    b = synthetic_motion(n_frames=45, start=100, seed=2)
    return write_tracks3d_csv(tmp_path / "walk.csv", a), write_tracks3d_csv(tmp_path / "jump.csv", b)


def test_batch_many_rigs_many_takes(ext, tmp_path, monkeypatch):
    import bpy

    cli = ext_module("addon.cli")
    calls = fake_stages(monkeypatch)
    rig_a = _save_rig(tmp_path / "rigA.blend")
    rig_b = _save_rig(tmp_path / "rigB.blend", height=1.55)
    walk, jump = _takes(tmp_path)
    out = tmp_path / "out"
    report = tmp_path / "report.json"
    rc = cli.cli_command(["retarget", "--rig", str(rig_a), "--rig", str(rig_b), "--take", str(walk),
                          "--take", str(jump), "--out-dir", str(out), "--report", str(report),
                          "--error-bound", "0.02", "--quiet"])
    assert rc == 0
    assert len(calls["solve"]) == 4 and [c[2] for c in calls["retarget"]] == ["walk", "jump", "walk", "jump"]
    assert calls["solve"][0][2].error_bound == pytest.approx(0.02)
    rep = json.loads(report.read_text())
    assert rep["format"] == "effector_retarget.batch_report" and rep["failed"] == 0
    res = rep["results"]
    assert [(r["rig"], r["take"], r["ok"]) for r in res] == [
        (str(rig_a), "walk", True), (str(rig_a), "jump", True), (str(rig_b), "walk", True), (str(rig_b), "jump", True)]
    for r in res:
        assert r["mapping"]["LeftHand"] == "LeftHand" and r["preset"] == "effector_retarget"
        assert set(r["body"]) == {"head_height", "offsets", "lengths"}
        assert r["dropped_samples"] == 5 and r["dropped_frames"] == 5 and r["clamped_frames"] == 3
        assert r["max_effector_error"] == pytest.approx(0.004) and r["max_rig_deviation"] == pytest.approx(0.012)
        assert r["keys"] == 7 and r["keys_written"] == 3 * r["frames"]  # the spline's keys; what the fake keyed
        assert {"measure", "load", "solve", "retarget", "rig_total"} <= set(r["timings"])
    assert res[0]["frames"] == 30 and res[1]["frames"] == 45 and res[1]["frame_range"] == [100, 144]
    # the measured bodies follow the rigs
    assert res[2]["body"]["head_height"] == pytest.approx(res[0]["body"]["head_height"] * 1.55 / 1.75, rel=0.02)
    for rig in ("rigA", "rigB"):
        path = out / f"{rig}_retargeted.blend"
        assert res[0 if rig == "rigA" else 2]["output"] == str(path)
        bpy.ops.wm.open_mainfile(filepath=str(path))
        assert {"walk", "jump"} <= set(bpy.data.actions.keys())
        arm = bpy.data.objects["basic_model"]
        assert arm.animation_data.action.name == "jump"
        assert arm.effector_retarget.preset == "effector_retarget"  # the detected mapping is saved with the rig


def test_batch_keeps_going_and_reports_failures(ext, tmp_path, monkeypatch):
    cli = ext_module("addon.cli")
    fake_stages(monkeypatch)
    rig_a = _save_rig(tmp_path / "rigA.blend")
    walk, _ = _takes(tmp_path)
    report = tmp_path / "report.json"
    missing_take = tmp_path / "missing.trc"
    rc = cli.cli_command(["retarget", "--rig", str(tmp_path / "gone.blend"), "--rig", str(rig_a),
                          "--take", str(missing_take), "--take", str(walk), "--armature", "basic_model",
                          "--out-dir", str(tmp_path), "--report", str(report), "--quiet"])
    assert rc == 1
    res = json.loads(report.read_text())["results"]
    assert res[0]["ok"] is False and "rig file not found" in res[0]["error"] and "gone.blend" in res[0]["error"]
    assert res[1]["ok"] is False and f"{missing_take}: no such file or folder" in res[1]["error"]
    assert res[2]["ok"] is True and res[2]["output"] == str(tmp_path / "rigA_retargeted.blend")
    assert (tmp_path / "rigA_retargeted.blend").is_file()
    # a wrong armature name lists the ones there are
    rc = cli.cli_command(["retarget", "--rig", str(rig_a), "--take", str(walk), "--armature", "Rig",
                          "--report", str(report), "--quiet", "--out-dir", str(tmp_path)])
    assert rc == 1
    assert "no armature object 'Rig'" in json.loads(report.read_text())["results"][0]["error"]
    assert "basic_model" in json.loads(report.read_text())["results"][0]["error"]


def test_batch_contact_sheet(ext, tmp_path, monkeypatch):
    import bpy

    cli = ext_module("addon.cli")
    fake_stages(monkeypatch)
    rig_a = _save_rig(tmp_path / "rigA.blend")
    walk, _ = _takes(tmp_path)
    rc = cli.cli_command(["retarget", "--rig", str(rig_a), "--take", str(walk), "--out-dir", str(tmp_path),
                          "--contact-sheet", "{rig}_{take}.png", "--quiet"])
    assert rc == 0
    png = tmp_path / "rigA_walk.png"
    img = bpy.data.images.load(str(png))
    try:
        assert img.size[0] == 3 * 320 and img.size[1] == 2 * 360
    finally:
        bpy.data.images.remove(img)


def test_script_forms(ext, tmp_path):
    batch = ext_module("addon.batch")
    assert batch.script_argv(["blender", "-b", "r.blend", "-P", "batch.py", "--", "detect", "--quiet"]) == [
        "detect", "--quiet"]
    assert batch.script_argv(["retarget_batch.py", "detect"]) == ["detect"]
    assert batch.extension_package() is ext  # the enabled extension is used, not a second copy
    rig = _save_rig(tmp_path / "rigA.blend")
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "res"))
    (tmp_path / "res").mkdir()
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "retarget_batch.py"), "detect", "--rig", str(rig),
                        "--out", str(tmp_path / "map.json")], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads(r.stdout[r.stdout.index("{"):r.stdout.rindex("}") + 1])
    assert doc["armature"] == "basic_model" and doc["preset"] == "effector_retarget" and doc["missing"] == []
    bonemap = ext_module("addon.retarget.bonemap")
    assert bonemap.load_mapping(tmp_path / "map.json") == bonemap.PRESETS["effector_retarget"]
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "retarget_batch.py"), "retarget", "--take", "x.trc",
                        "--rig", str(tmp_path / "none.blend")], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 1 and "rig file not found" in r.stderr


def test_batch_real_pipeline_end_to_end(ext, tmp_path):
    """The sample take through the real pipeline, measure and retarget, onto the basic rig (no fakes): the
    report's figures are those of an independent run of the core (counted by plain loops), and the saved file's
    action moves the rig onto core FK, with the deviation the report gives."""
    import bpy

    cli = ext_module("addon.cli")
    rig = _save_rig(tmp_path / "rig.blend")
    report = tmp_path / "report.json"
    cal, tracks = ROOT / "samples/studio_take/calibration.toml", ROOT / "samples/studio_take/tracks2d.csv"
    rc = cli.cli_command(["retarget", "--rig", str(rig), "--take", str(cal), str(tracks), "--take-name", "studio",
                          "--out-dir", str(tmp_path), "--report", str(report), "--quiet", "--debug"])
    rep = json.loads(report.read_text())
    assert rc == 0, rep["results"]
    (r,) = rep["results"]
    assert r["ok"] and r["action"] == "studio" and r["preset"] == "effector_retarget"
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "rig_retargeted.blend"))
    ob = bpy.data.objects[r["armature"]]
    assert ob.animation_data.action.name == "studio"
    meas = ext_module("addon.retarget.measure").measure_rig(ob, r["mapping"])
    assert r["body"]["head_height"] == pytest.approx(meas.body.head_height, rel=1e-9)
    assert r["body"]["lengths"] == pytest.approx(meas.body.lengths, rel=1e-9)
    motion = core_solve(calibration=cal, tracks2d=tracks, body=meas.body)
    ref = plain_counts(motion)
    for k in ("frames", "keys", "dropped_samples", "clamped_frames"):
        assert r[k] == ref[k], k
    assert r["frames"] == 480 and r["frame_range"] == [int(motion.frames[0]), int(motion.frames[-1])]
    assert r["max_effector_error"] == pytest.approx(ref["max_effector_error"], rel=1e-9)
    dev = rig_deviation(ob, r["mapping"], meas, motion)
    assert dev.max() < 2e-3 and r["max_rig_deviation"] == pytest.approx(dev.max(), abs=2e-5)
