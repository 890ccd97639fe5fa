# SPDX-License-Identifier: GPL-3.0-or-later
"""The studio batch: a folder of takes x a list of rigs, one process per take (--jobs), one merged report."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from blender_env import ROOT, ext_module

RIGS = [ROOT / "sample_rigs" / "basic_model.blend", ROOT / "sample_rigs" / "mixamo_style.blend"]


def _takes_dir(root, n=3, seconds=2.0):
    """``n`` synthetic 2-second stereo takes (calibration.toml + tracks2d.csv) in root/take_<i>."""
    sample = ext_module("core.sample")
    for i in range(n):
        sample.write_sample(root / f"take_{i}", seconds=seconds, seed=10 + i)
    return root


def _env(tmp_path):
    res = tmp_path / "res"
    res.mkdir(exist_ok=True)
    return dict(os.environ, BLENDER_USER_RESOURCES=str(res))


def test_discover_takes_and_problems(ext, tmp_path):
    capture = ext_module("addon.retarget.capture")
    d = tmp_path / "takes"
    _takes_dir(d, n=1, seconds=1.0)
    (d / "trc_take").mkdir()
    (d / "trc_take" / "walk.trc").write_text("x")
    (d / "notes").mkdir()
    (d / "notes" / "readme.txt").write_text("x")
    (d / ".hidden").mkdir()
    found = capture.discover_takes(d)
    assert [t.name for t in found] == ["notes", "take_0", "trc_take"]
    assert found[0].files is None and "no calibration + 2-D tracks and no 3-D tracks" in found[0].problem
    assert "OpenPose JSON folders" in found[0].problem          # the problem lists the registry's formats
    assert found[1].files == capture.CaptureFiles(calibration=str((d / "take_0" / "calibration.toml").resolve()),
                                                  tracks2d=str((d / "take_0" / "tracks2d.csv").resolve()))
    assert found[1].problem is None
    assert found[2].files == capture.CaptureFiles(tracks3d=str((d / "trc_take" / "walk.trc").resolve()))
    with pytest.raises(ext_module("core.errors").InputError, match="takes folder does not exist"):
        capture.discover_takes(tmp_path / "nope")


def test_child_arguments_carry_every_option(ext, tmp_path):
    """A take's process gets the same options as the batch (parsed back with the same parser)."""
    cli = ext_module("addon.cli")
    p = cli.build_parser()
    args = p.parse_args(["retarget", "--takes-dir", str(tmp_path), "--rig", "a.blend", "--rig", "b.blend",
                         "--armature", "Arm", "--mapping", "m.json", "--fps", "50", "--error-bound", "0.01",
                         "--filter-strength", "0.3", "--reach-tolerance", "0.2", "--align", "keep",
                         "--ik-every-frame", "--no-scale", "--limits", "l.json", "--contact-sheet", "{rig}.png",
                         "--max-reprojection-px", "7.5", "--up", "0", "1", "0", "--bodyparts", "Head=nose",
                         "--output", "{rig}.blend", "--quiet", "--jobs", "0"])
    files = ext_module("addon.retarget.capture").CaptureFiles
    cap = files(calibration="/c.toml", tracks2d="/t.csv", bodyparts="Head=nose")
    child = p.parse_args(cli._child_argv(args, "walk", cap, tmp_path / "walk", tmp_path / "walk" / "r.json"))
    assert child.take == [["/c.toml", "/t.csv"]] and child.take_name == ["walk"] and child.takes_dir is None
    assert child.bodyparts == "Head=nose" and (child.max_reprojection_px, child.up) == (7.5, [0.0, 1.0, 0.0])
    per_camera = files(calibration="/c.toml", tracks2d=("/a.json", "/b.json"))
    assert p.parse_args(cli._child_argv(args, "w", per_camera, tmp_path, tmp_path / "r.json")).take == [
        ["/c.toml", "/a.json", "/b.json"]]
    assert child.jobs == 1 and child.out_dir == str((tmp_path / "walk").resolve())
    assert child.report == str((tmp_path / "walk" / "r.json").resolve())
    assert child.rig == [os.path.abspath("a.blend"), os.path.abspath("b.blend")]
    for k in ("armature", "fps", "error_bound", "filter_strength", "reach_tolerance", "align", "ik_every_frame",
              "no_scale", "max_reprojection_px", "up", "contact_sheet", "output", "quiet"):
        assert getattr(child, k) == getattr(args, k), k
    assert child.mapping == os.path.abspath("m.json") and child.limits == os.path.abspath("l.json")
    t3 = p.parse_args(cli._child_argv(args, "t", files(tracks3d="/x.trc"), tmp_path, tmp_path / "r.json"))
    assert t3.take == [["/x.trc"]]


def test_three_takes_two_rigs_two_jobs(ext, tmp_path):
    """3 takes x 2 sample rigs, --jobs 2: every result in one report, every output written, one process per
    take, and a broken take does not stop the others."""
    import bpy

    takes = _takes_dir(tmp_path / "takes")
    bad = tmp_path / "takes" / "take_bad"
    bad.mkdir()
    (bad / "calibration.toml").write_text((takes / "take_0" / "calibration.toml").read_text())
    (bad / "tracks2d.csv").write_text("frame,camera\n1,left\n")
    out, report = tmp_path / "out", tmp_path / "out" / "report.json"
    cmd = [sys.executable, str(ROOT / "tools" / "retarget_batch.py"), "retarget", "--takes-dir", str(takes),
           "--rig", str(RIGS[0]), "--rig", str(RIGS[1]), "--jobs", "2", "--out-dir", str(out),
           "--report", str(report), "--error-bound", "0.01"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=_env(tmp_path), timeout=600)
    assert r.returncode == 1, r.stdout + r.stderr  # the broken take failed
    rep = json.loads(report.read_text())
    assert rep["format"] == "effector_retarget.batch_report" and rep["jobs"] == 2 and rep["processes"] == 4
    assert rep["options"] == {"error_bound": 0.01}
    res = rep["results"]
    ok = [e for e in res if e["ok"]]
    assert sorted((e["take"], os.path.basename(e["rig"])) for e in ok) == sorted(
        (f"take_{i}", rig.name) for i in range(3) for rig in RIGS)
    failed = [e for e in res if not e["ok"]]
    assert [e["take"] for e in failed] == ["take_bad", "take_bad"] and rep["failed"] == 2
    assert all("tracks2d.csv" in e["error"] for e in failed), failed
    assert "error: take_bad" in r.stderr
    for e in ok:
        assert e["command"][:2] == [sys.executable, str(ROOT / "tools" / "retarget_batch.py")]
        assert e["exit_code"] == 0 and e["frames"] == 120 and 0 < e["keys"] <= e["frames"]
        assert e["action"] == e["take"] and e["output"].startswith(str(out / e["take"]))
        assert os.path.isfile(e["output"]) and os.path.isfile(e["log"])
    # each output holds its own take's action on the rig
    for e in ok[:2]:
        bpy.ops.wm.open_mainfile(filepath=e["output"])
        arm = bpy.data.objects[e["armature"]]
        assert arm.animation_data.action.name == e["take"]
        assert not any(a.name.startswith("take_") and a.name != e["take"] for a in bpy.data.actions)


def test_script_form_runs_children_of_itself(ext, tmp_path):
    """``python addon/batch.py -- retarget ... --jobs 2`` (the -P form with the bpy module) starts its takes with
    the same script."""
    takes = _takes_dir(tmp_path / "takes", n=2, seconds=1.0)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, str(ROOT / "addon" / "batch.py"), "--", "retarget", "--takes-dir",
                        str(takes), "--rig", str(RIGS[0]), "--jobs", "2", "--out-dir", str(out), "--report",
                        str(out / "r.json"), "--quiet"], capture_output=True, text=True, env=_env(tmp_path),
                       timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads((out / "r.json").read_text())
    assert [(e["take"], e["ok"]) for e in rep["results"]] == [("take_0", True), ("take_1", True)]
    for e in rep["results"]:
        assert os.path.isfile(e["output"])
        assert e["command"][:3] == [sys.executable, str(ROOT / "addon" / "batch.py"), "--"]
        assert e["command"][3:5] == ["retarget", "--rig"] and "--takes-dir" not in e["command"]


def test_jobs_must_not_be_negative(ext, tmp_path, capsys):
    cli = ext_module("addon.cli")
    _takes_dir(tmp_path / "takes", n=1, seconds=1.0)
    assert cli.cli_command(["retarget", "--takes-dir", str(tmp_path / "takes"), "--jobs", "-1"]) == 2
    assert "--jobs must be 0 (all cores) or more, got -1" in capsys.readouterr().err
    assert cli.cli_command(["retarget"]) == 2
    assert "--takes-dir" in capsys.readouterr().err


def _flamenco():
    import importlib.util

    spec = importlib.util.spec_from_file_location("er_test_flamenco", ROOT / "tests" / "test_flamenco.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_flamenco_tasks_run_as_authored(ext, tmp_path):
    """The Flamenco job type's commands, with `{blender} -b -c effector_retarget` played by the bpy-module entry
    point: every task's arguments parse, a take task writes its outputs and the merge task the merged report."""
    flamenco = _flamenco()
    takes = _takes_dir(tmp_path / "takes", n=2, seconds=1.0)
    out = tmp_path / "out"
    job = flamenco.compile_job({"takes_dir": str(takes), "takes": "take_0, take_1", "rigs": str(RIGS[0]),
                                "output_dir": str(out), "entry_point": "command", "error_bound": 0.01})
    tasks = job["tasks"]
    assert [t["name"] for t in tasks] == ["retarget-take_0", "retarget-take_1", "merge-reports"]
    parser = ext_module("addon.cli").build_parser()
    cli_args = []
    for t in tasks:
        p = t["commands"][0]["parameters"]
        assert p["exe"] == "{blender}" and p["args"][:3] == ["-b", "-c", "effector_retarget"]
        parser.parse_args(p["args"][3:])  # raises SystemExit on an argument the CLI does not know
        cli_args.append(p["args"][3:])
    env = _env(tmp_path)
    # run take_0's task and the merge (take_1's task "failed on the farm": no report in its folder)
    (out / "take_1").mkdir(parents=True)
    codes = []
    for a in (cli_args[0], cli_args[2]):
        r = subprocess.run([sys.executable, str(ROOT / "tools" / "retarget_batch.py"), *a], capture_output=True,
                           text=True, env=env, timeout=600)
        codes.append(r.returncode)
    assert codes == [0, 1], r.stdout + r.stderr
    assert (out / "take_0" / "basic_model_retargeted.blend").is_file()
    rep = json.loads((out / "report.json").read_text())
    assert [(e["take"], e["ok"]) for e in rep["results"]] == [("take_0", True), ("take_1", False)]
    assert "no usable report" in rep["results"][1]["error"] and rep["failed"] == 1
    assert rep["options"] == {"error_bound": 0.01}
