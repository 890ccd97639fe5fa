# SPDX-License-Identifier: GPL-3.0-or-later
"""Every registered 2-D format from every front end of the add-on: MediaPipe, DeepLabCut (with its body-part
mapping), OpenPose and a caliscope calibration through File > Import > Stereo Capture, the Retarget panel and the
batch (``blender -b -c effector_retarget retarget --takes-dir ...``). The same observations are written in each
format (tests/foreign_formats.py, from the formats' documented layouts); what reaches the solver must be them, and
the batch's real runs of the foreign takes must give the native take's keys and errors."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from blender_env import ROOT, ext_module
from er_helpers import basic_rig, fake_stages, synthetic_motion
from foreign_formats import write_dlc_csv, write_mediapipe_json, write_openpose_coco

CALISCOPE = ROOT / "tests" / "data" / "caliscope" / "config.toml"
PARTS = ("vertex", "hand_l", "hand_r", "heel_l", "heel_r")
"""DeepLabCut body-part names the reader does not know: only the mapping (Body Parts, --bodyparts) reads them."""
FORMATS = ("mediapipe", "deeplabcut", "openpose", "caliscope")


@pytest.fixture(scope="module")
def takes(tmp_path_factory):
    """One folder of take folders: the same 2 s stereo take as native CSV, MediaPipe JSON per camera, DeepLabCut
    CSV per camera (unknown part names), OpenPose COCO folders per camera; and the caliscope project file with the
    take seen by its three cameras (a native CSV)."""
    import core.formats as formats      # the repository's core (plain files are written: no extension needed)
    import core.sample as sample
    from core.names import EFFECTORS

    root = tmp_path_factory.mktemp("takes")
    cams, t2, truth, _ = sample.sample_capture(2.0, 30.0, seed=3)
    d = {name: root / name for name in ("native", *FORMATS)}
    for name in ("native", "mediapipe", "deeplabcut", "openpose"):
        d[name].mkdir()
        formats.write_calibration_toml(cams, d[name] / "calibration.toml")
    formats.write_tracks2d_csv(t2, d["native"] / "tracks2d.csv")
    for c, cam in enumerate(cams):
        pts, conf = t2.points[c], t2.confidence[c]
        write_mediapipe_json(d["mediapipe"] / f"{cam.name}.json", t2.frames, pts, conf, cam.size)
        write_dlc_csv(d["deeplabcut"] / f"{cam.name}DLC_resnet50_takeshuffle1_1000.csv", t2.frames, pts, conf,
                      PARTS)
        write_openpose_coco(d["openpose"] / cam.name, cam.name, t2.frames, pts, conf)
    mapping = root / "bodyparts.json"
    mapping.write_text(json.dumps(dict(zip(EFFECTORS, PARTS))))
    d["caliscope"].mkdir()
    (d["caliscope"] / "config.toml").write_text(CALISCOPE.read_text())
    seen_by_caliscope, _ = sample.project_capture(formats.read_calibration(CALISCOPE), truth, seed=3)
    formats.write_tracks2d_csv(seen_by_caliscope, d["caliscope"] / "tracks2d.csv")
    return {"root": root, "dirs": d, "tracks2d": t2, "caliscope_tracks2d": seen_by_caliscope,
            "bodyparts": mapping}


def _expected(takes, fmt):
    return takes["caliscope_tracks2d"] if fmt == "caliscope" else takes["tracks2d"]


def _assert_observations(capture, expected):
    """The capture that reached the solver holds the written observations (cameras by name, pixels, seen)."""
    assert list(capture.tracks2d.cameras) == list(expected.cameras)
    np.testing.assert_array_equal(capture.tracks2d.frames, expected.frames)
    seen = expected.confidence > 0
    np.testing.assert_array_equal(capture.tracks2d.confidence > 0, seen)
    np.testing.assert_allclose(capture.tracks2d.points[seen], expected.points[seen], rtol=0, atol=1e-6)
    np.testing.assert_allclose(capture.tracks2d.confidence[seen], expected.confidence[seen], rtol=0, atol=1e-9)


def _assert_caliscope_cameras(capture):
    """The calibration read is the project file's: its three posed cameras with the file's own matrices."""
    raw = tomllib.loads(CALISCOPE.read_text())
    assert [c.name for c in capture.cameras] == ["cam_0", "cam_1", "cam_2"]
    for cam in capture.cameras:
        np.testing.assert_allclose(cam.K, raw[cam.name]["matrix"], atol=1e-12)


def _import_arguments(takes, fmt):
    """What a user picks in File > Import > Stereo Capture for each format."""
    d = takes["dirs"][fmt]
    if fmt == "mediapipe":   # both cameras' files selected at once in the browser, the calibration in the side panel
        names = sorted(p.name for p in d.glob("*.json"))
        return {"filepath": str(d / names[0]), "directory": str(d), "files": [{"name": n} for n in names],
                "calibration": str(d / "calibration.toml")}
    if fmt == "deeplabcut":  # the calibration picked, the per-camera CSVs' folder and the mapping in the side panel
        return {"filepath": str(d / "calibration.toml"), "tracks2d": str(d), "bodyparts": str(takes["bodyparts"])}
    if fmt == "openpose":    # the folder of per-camera OpenPose folders picked
        return {"filepath": str(d) + "/", "calibration": str(d / "calibration.toml")}
    return {"filepath": str(d / "config.toml"), "tracks2d": str(d / "tracks2d.csv")}


@pytest.mark.parametrize("fmt", FORMATS)
def test_file_import_reads_every_format(ext, takes, monkeypatch, fmt):
    import bpy

    calls = fake_stages(monkeypatch, motion=synthetic_motion(n_frames=60))
    assert bpy.ops.er.import_capture(**_import_arguments(takes, fmt)) == {"FINISHED"}
    capture = calls["solve"][0][0]
    _assert_observations(capture, _expected(takes, fmt))
    if fmt == "caliscope":
        _assert_caliscope_cameras(capture)
    s = bpy.context.scene.effector_retarget
    assert s.calibration_path and s.tracks2d_path          # the panel now holds what was imported
    assert s.bodyparts == (str(takes["bodyparts"]) if fmt == "deeplabcut" else "")


def test_deeplabcut_without_its_mapping_names_the_panel_field(ext, takes, monkeypatch):
    import bpy

    fake_stages(monkeypatch, motion=synthetic_motion(n_frames=60))
    args = dict(_import_arguments(takes, "deeplabcut"), bodyparts="")
    with pytest.raises(RuntimeError, match="no body part matches an effector.*give a mapping in Body Parts"):
        bpy.ops.er.import_capture(**args)


@pytest.mark.parametrize("fmt", FORMATS)
def test_the_retarget_panel_reads_every_format(ext, takes, monkeypatch, fmt):
    import bpy

    calls = fake_stages(monkeypatch, motion=synthetic_motion(n_frames=60))
    d = takes["dirs"][fmt]
    s = bpy.context.scene.effector_retarget
    s.armature = basic_rig()
    s.calibration_path = str(d / ("config.toml" if fmt == "caliscope" else "calibration.toml"))
    s.tracks2d_path = str(d / "tracks2d.csv") if fmt == "caliscope" else str(d)
    s.bodyparts = str(takes["bodyparts"]) if fmt == "deeplabcut" else ""
    assert bpy.ops.er.retarget() == {"FINISHED"}
    _assert_observations(calls["solve"][0][0], _expected(takes, fmt))


def test_the_batch_discovers_and_solves_every_format(ext, takes, tmp_path):
    """``retarget --takes-dir`` over the five take folders, for real (no stage faked): every take found in its
    format and solved; the foreign takes give the native take's frames, keys and errors."""
    import bpy

    cli = ext_module("addon.cli")
    rig = tmp_path / "rig.blend"
    basic_rig()
    bpy.ops.wm.save_as_mainfile(filepath=str(rig))
    report = tmp_path / "report.json"
    rc = cli.cli_command(["retarget", "--rig", str(rig), "--takes-dir", str(takes["root"]), "--bodyparts",
                          str(takes["bodyparts"]), "--fps", "30", "--out-dir", str(tmp_path / "out"), "--report",
                          str(report), "--quiet"])
    res = {e["take"]: e for e in json.loads(report.read_text())["results"]}
    assert rc == 0, res
    assert sorted(res) == sorted(("native", *FORMATS)) and all(e["ok"] for e in res.values())
    d = takes["dirs"]
    assert res["caliscope"]["sources"]["calibration"] == str((d["caliscope"] / "config.toml").resolve())
    assert sorted(res["mediapipe"]["sources"]["tracks2d"]) == sorted(str(p.resolve())
                                                                     for p in d["mediapipe"].glob("*.json"))
    assert len(res["openpose"]["sources"]["tracks2d"]) == 2 and res["caliscope"]["frames"] == 60
    native = res["native"]
    for fmt in ("mediapipe", "deeplabcut", "openpose"):
        e = res[fmt]
        assert (e["frames"], e["keys"], e["dropped_samples"], e["clamped_frames"]) == (
            native["frames"], native["keys"], native["dropped_samples"], native["clamped_frames"]), fmt
        assert e["max_effector_error"] == pytest.approx(native["max_effector_error"], abs=1e-6), fmt
