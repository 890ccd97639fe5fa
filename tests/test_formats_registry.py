# SPDX-License-Identifier: GPL-3.0-or-later
"""core.formats.registry: the format of every kind of file is recognised, the caliscope reader against OpenCV's own
projection of the file's numbers, MediaPipe and DeepLabCut reach the solve from the command line (and give the
motion the native 2-D tracks give), take folders are discovered, and docs/formats.md lists every format."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib

import cv2
import numpy as np
import pytest

from support import ROOT
from core.cli.common import message
from core.data import Capture
from core.errors import CalibrationError, FormatError, InputError
from core.formats import registry as R
from core.formats import write_calibration_opencv, write_calibration_toml, write_tracks2d_csv, write_tracks3d
from core.motion import load_motion
from core.names import EFFECTORS
from core.sample import make_motion, sample_capture
from foreign_formats import EFFECTORS as WRITTEN_EFFECTORS, write_dlc_csv, write_mediapipe_json, write_openpose_coco

CALISCOPE = ROOT / "tests" / "data" / "caliscope" / "config.toml"
assert WRITTEN_EFFECTORS == EFFECTORS
@pytest.fixture(scope="module")
def take(tmp_path_factory):
    """A synthetic 4 s stereo take written as a calibration + native 2-D CSV + MediaPipe JSON + DeepLabCut CSV +
    OpenPose COCO folders (tests/foreign_formats.py)."""
    d = tmp_path_factory.mktemp("take")
    cams, t2, _, _ = sample_capture(4.0, 60.0, seed=5)
    write_calibration_toml(cams, d / "calibration.toml")
    write_tracks2d_csv(t2, d / "tracks2d.csv")
    (d / "mp").mkdir()
    (d / "dlc").mkdir()
    for c, cam in enumerate(cams):
        write_mediapipe_json(d / "mp" / f"{cam.name}.json", t2.frames, t2.points[c], t2.confidence[c], cam.size)
        write_dlc_csv(d / "dlc" / f"{cam.name}DLC_resnet50_testshuffle1_1000.csv", t2.frames, t2.points[c],
                      t2.confidence[c])
        write_openpose_coco(d / "op" / cam.name, cam.name, t2.frames, t2.points[c], t2.confidence[c])
    return {"dir": d, "cams": cams, "tracks2d": t2}


# -- caliscope -------------------------------------------------------------------------------------------------

def test_caliscope_cameras_project_as_opencv_does_with_the_files_numbers(rng):
    """Independent reference: cv2.projectPoints with the raw numbers of each [cam_N] table (rotation as written:
    a 3x3 matrix, or a Rodrigues vector), against core's Camera.project of what the reader built."""
    raw = tomllib.loads(CALISCOPE.read_text())
    cams = R.read_calibration(CALISCOPE)
    assert R.reader_for(CALISCOPE, "calibration").name == "caliscope"
    assert [c.name for c in cams] == ["cam_0", "cam_1", "cam_2"]     # cam_3 ignored; charuco etc. are not cameras
    X = rng.uniform([-0.8, -0.8, 0.2], [0.8, 0.8, 1.9], (200, 3))
    for cam in cams:
        t = raw[cam.name]
        rot = np.array(t["rotation"], dtype=float)
        rvec = rot if rot.shape == (3,) else cv2.Rodrigues(rot)[0].ravel()
        ref, _ = cv2.projectPoints(X, rvec, np.array(t["translation"], float), np.array(t["matrix"], float),
                                   np.array(t["distortions"], float))
        np.testing.assert_allclose(cam.project(X), ref.reshape(-1, 2), atol=1e-4)
        assert cam.size == tuple(t["size"])
        R_ = cv2.Rodrigues(rvec)[0]
        np.testing.assert_allclose(cam.center, -R_.T @ np.array(t["translation"]), atol=1e-7)


def test_caliscope_is_not_read_as_anipose_toml_and_names_what_to_fix(tmp_path):
    with pytest.raises(CalibrationError, match=r"\[cam_3\]: missing key 'matrix'"):
        R.get_format("anipose-toml").read(CALISCOPE)              # the anipose reader takes every table for a camera
    text = CALISCOPE.read_text()
    p = tmp_path / "config.toml"
    p.write_text(text.replace("ignore = true", "ignore = false").replace("[cam_3]\nport = 3\nsize = [ 640, 480,]",
                 "[cam_3]\nport = 3\nsize = [ 640, 480,]\nmatrix = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], "
                 "[0.0, 0.0, 1.0]]\ndistortions = [0.0, 0.0, 0.0, 0.0, 0.0]"))
    with pytest.raises(CalibrationError, match=r"config.toml, \[cam_3\]: missing key 'rotation': the camera is not "
                                               r"posed yet"):
        R.read_calibration(p)
    p.write_text("fps_recording = 30\n[cam_0]\nport = 0\nignore = true\n[charuco]\ncolumns = 4\n")
    with pytest.raises(CalibrationError, match="no camera tables"):
        R.read_calibration(p)


# -- recognition ------------------------------------------------------------------------------------------------

def test_every_kind_of_file_goes_to_its_reader(tmp_path, take):
    d = take["dir"]
    write_calibration_opencv(take["cams"], tmp_path / "stereo.yml")
    (tmp_path / "stereo.dat").write_text((tmp_path / "stereo.yml").read_text())   # recognised by content
    truth = make_motion(2.0, 30.0, seed=1)
    write_tracks3d(truth, tmp_path / "t.csv")
    write_tracks3d(truth, tmp_path / "t.trc")
    op = tmp_path / "op" / "cam_1_json"
    op.mkdir(parents=True)
    (op / "take_000000000000_keypoints.json").write_text('{"version": 1.3, "people": []}')
    expect = {
        (CALISCOPE, "calibration"): "caliscope", (d / "calibration.toml", "calibration"): "anipose-toml",
        (tmp_path / "stereo.yml", "calibration"): "opencv", (tmp_path / "stereo.dat", "calibration"): "opencv",
        (d / "tracks2d.csv", "tracks2d"): "tracks2d-csv", (d / "mp", "tracks2d"): "mediapipe",
        (sorted((d / "dlc").iterdir())[0], "tracks2d"): "deeplabcut", (d / "dlc", "tracks2d"): "deeplabcut",
        (tmp_path / "op", "tracks2d"): "openpose", (op, "tracks2d"): "openpose",
        (tmp_path / "t.csv", "tracks3d"): "tracks3d-csv", (tmp_path / "t.trc", "tracks3d"): "trc",
    }
    for (path, kind), name in expect.items():
        assert R.reader_for(path, kind).name == name, (path, kind)
    assert R.reader_for(sorted((d / "mp").iterdir()), "tracks2d").name == "mediapipe"


def test_an_unknown_file_lists_every_supported_format(tmp_path):
    p = tmp_path / "x.bin"
    p.write_bytes(b"\x00\x01")
    for kind in R.KINDS:
        with pytest.raises(InputError, match=f"unknown {R.KIND_LABELS[kind]} format '.bin'") as e:
            R.reader_for(p, kind)
        for f in R.formats(kind):
            assert f.label in str(e.value)
    with pytest.raises(FormatError, match="no such file or folder"):
        R.reader_for(tmp_path / "absent.csv", "tracks2d")


def test_file_globs_and_help_texts_name_every_format():
    assert R.file_glob("calibration") == "*.toml;*.yml;*.yaml;*.xml;*.json"
    assert R.file_glob("tracks2d") == "*.csv;*.json"
    assert R.file_glob("tracks3d") == "*.csv;*.trc"
    for kind in R.KINDS:
        text = R.help_text(kind)
        assert all(f.label in text for f in R.formats(kind))
    assert {f.kind for f in R.FORMATS} == set(R.KINDS)
    assert len({f.name for f in R.FORMATS}) == len(R.FORMATS)


def test_docs_formats_names_every_registered_format():
    doc = (ROOT / "docs" / "formats.md").read_text()
    missing = [f.name for f in R.FORMATS if f"`{f.name}`" not in doc or f.label not in doc]
    assert not missing, f"docs/formats.md does not describe: {missing}"


# -- MediaPipe and DeepLabCut through load_capture and the command line ---------------------------------------

def test_mediapipe_pixels_come_from_the_calibrations_image_sizes(take):
    cap = R.load_capture(take["dir"] / "calibration.toml", take["dir"] / "mp")
    ref = take["tracks2d"]
    assert cap.tracks2d.cameras == ref.cameras and cap.fps is None
    seen = ref.confidence > 0
    np.testing.assert_allclose(cap.tracks2d.points[seen], ref.points[seen], atol=1e-9)
    assert np.all(cap.tracks2d.confidence[~seen] == 0)
    with pytest.raises(InputError, match="image size") as e:
        R.read_tracks2d(take["dir"] / "mp")                        # no calibration: no image size
    assert e.value.option == "calibration"


def test_deeplabcut_default_names_and_a_json_mapping(take, tmp_path):
    ref = take["tracks2d"]
    cap = R.load_capture(take["dir"] / "calibration.toml", take["dir"] / "dlc")
    seen = ref.confidence > 0
    np.testing.assert_array_equal(cap.tracks2d.points[seen], ref.points[seen])
    # other body-part names: a JSON mapping file picks them
    parts = ("vertex", "hand_l", "hand_r", "heel_l", "heel_r")
    for c, cam in enumerate(take["cams"]):
        write_dlc_csv(tmp_path / f"{cam.name}.csv", ref.frames, ref.points[c], ref.confidence[c], parts)
    with pytest.raises(FormatError, match="no body part matches an effector.*give a mapping in option bodyparts") as e:
        R.load_capture(take["dir"] / "calibration.toml", sorted(tmp_path.glob("*.csv")))
    assert e.value.option == "bodyparts" and "give a mapping in --bodyparts" in message(e.value)
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps(dict(zip(EFFECTORS, parts))))
    cap = R.load_capture(take["dir"] / "calibration.toml", sorted(tmp_path.glob("cam*.csv")), bodyparts=mapping)
    np.testing.assert_array_equal(cap.tracks2d.points[seen], ref.points[seen])
    assert cap.tracks2d.meta["bodyparts"][take["cams"][0].name]["LeftHand"] == "handl"


def test_openpose_folders_read_as_the_native_tracks(take):
    """The COCO writer's folders (a folder of per-camera folders): the head is the mean of five equal points."""
    ref = take["tracks2d"]
    cap = R.load_capture(take["dir"] / "calibration.toml", take["dir"] / "op")
    assert R.reader_for(take["dir"] / "op", "tracks2d").name == "openpose"
    seen = ref.confidence > 0
    assert list(cap.tracks2d.cameras) == list(ref.cameras)
    np.testing.assert_array_equal(cap.tracks2d.confidence > 0, seen)
    np.testing.assert_allclose(cap.tracks2d.points[seen], ref.points[seen], atol=1e-9)


def test_kind_of_says_what_a_file_holds_from_its_content(tmp_path, take):
    """What a file chooser's pick holds (the add-on's Import Capture "Auto"): by content, never by extension alone."""
    d = take["dir"]
    assert R.kind_of(d / "calibration.toml") == R.kind_of(CALISCOPE) == "calibration"
    assert R.kind_of(d / "tracks2d.csv") == "tracks2d"                  # a CSV, but not 3-D tracks
    assert R.kind_of(d / "mp") == R.kind_of(sorted((d / "mp").iterdir())) == "tracks2d"
    assert R.kind_of(d / "dlc") == R.kind_of(d / "op") == R.kind_of(d / "op" / "cam_1") == "tracks2d"
    write_tracks3d(make_motion(1.0, 30.0, seed=1), tmp_path / "walk.trc")
    write_tracks3d(make_motion(1.0, 30.0, seed=1), tmp_path / "walk.csv")
    assert R.kind_of(tmp_path / "walk.trc") == R.kind_of(tmp_path / "walk.csv") == "tracks3d"
    (tmp_path / "odd.csv").write_text("a,b\n1,2\n")
    assert R.kind_of(tmp_path / "odd.csv") is None and R.kind_of(tmp_path / "nowhere.csv") is None
    assert R.file_glob() == ";".join(dict.fromkeys(g for k in R.KINDS for g in R.file_glob(k).split(";")))


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "core", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)


@pytest.mark.parametrize("source", ["mp", "dlc"])
def test_the_command_line_solves_mediapipe_and_deeplabcut_like_the_native_tracks(take, tmp_path, source):
    """The same observations in a foreign format give the motion the native 2-D tracks give."""
    from core.body import default_body
    from core.solver.options import SolveOptions
    from core.solver.pipeline import solve

    d = take["dir"]
    out = tmp_path / "m.json"
    files = [str(p) for p in sorted((d / source).iterdir())]
    r = _cli("solve", "--calibration", str(d / "calibration.toml"), "--tracks2d", *files, "--fps", "60",
             "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    got = load_motion(out)
    native = solve(Capture(cameras=take["cams"], tracks2d=take["tracks2d"]), default_body(1.75),
                   SolveOptions(fps=60.0))
    np.testing.assert_array_equal(got.keyframes, native.keyframes)
    np.testing.assert_allclose(got.channels, native.channels, atol=1e-6)
    assert native.info["fps_source"] == "option"


# -- take folders ---------------------------------------------------------------------------------------------

def test_discover_take_finds_each_layout(tmp_path, take):
    d = take["dir"]
    t = R.discover_take(d)                                          # calibration.toml + tracks2d.csv
    assert t.problem is None and t.calibration.endswith("calibration.toml") and t.tracks2d.endswith("tracks2d.csv")
    assert t.formats == ("anipose-toml", "tracks2d-csv") and t.as_dict()["tracks3d"] is None
    # caliscope's config.toml + one MediaPipe file per camera, side by side in the take folder
    k = tmp_path / "caliscope_take"
    k.mkdir()
    (k / "config.toml").write_text(CALISCOPE.read_text())
    for name in ("cam_0", "cam_1"):
        (k / f"{name}.json").write_text((d / "mp" / f"cam_{1 if name == 'cam_0' else 2}.json").read_text())
    t = R.discover_take(k)
    assert t.problem is None and t.formats == ("caliscope", "mediapipe")
    assert sorted(p.rsplit("/", 1)[-1] for p in t.tracks2d) == ["cam_0.json", "cam_1.json"]
    # a single TRC under any name
    m = tmp_path / "mocap"
    m.mkdir()
    write_tracks3d(make_motion(2.0, 30.0, seed=2), m / "session 3.trc")
    t = R.discover_take(m)
    assert t.tracks3d.endswith("session 3.trc") and t.calibration is None and t.formats == ("trc",)
    # nothing usable: the problem names the formats looked for
    e = tmp_path / "empty"
    e.mkdir()
    (e / "notes.txt").write_text("nothing here")
    t = R.discover_take(e)
    assert t.as_dict() == {"calibration": None, "tracks2d": None, "tracks3d": None}
    assert "no calibration + 2-D tracks and no 3-D tracks" in t.problem and "OpenSim TRC" in t.problem
    assert "does not exist" in R.discover_take(tmp_path / "nowhere").problem


def test_a_discovered_take_loads(take):
    t = R.discover_take(take["dir"])
    cap = R.load_capture(**t.as_dict())
    ref = take["tracks2d"]
    assert [c.name for c in cap.cameras] == list(cap.tracks2d.cameras) == list(ref.cameras)
    np.testing.assert_array_equal(cap.tracks2d.points, ref.points)
    np.testing.assert_array_equal(cap.tracks2d.confidence, ref.confidence)
