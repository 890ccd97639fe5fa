# SPDX-License-Identifier: GPL-3.0-or-later
"""Every reader rejects bad input with the project's typed error naming the file and the place.

One case per (reader, kind of damage): truncated files, wrong types, NaN/inf, empty takes, a
single frame, unknown camera names, duplicated rows, non-monotonic frames, huge values,
degenerate calibrations, an effector never seen; and the capture front end's inputs (images,
videos). Each case checks the error class, the message (``match``) and that the file is named.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from support import ROOT

from core.body import default_body, load_body, save_body
from core.cameras import Camera, check_rig
from core.data import Tracks2D, Tracks3D
from core.errors import BodyError, CalibrationError, CaptureError, FormatError, InputError, RetargetError
from core.formats import (read_calibration, read_tracks2d, read_tracks2d_csv, read_tracks3d_csv, read_trc,
                          write_calibration_opencv, write_calibration_toml, write_tracks2d_csv, write_tracks3d_csv,
                          write_trc)
from core.formats.openpose import load_people
from core.motion import load_motion
from core.names import TRACK3D_COLUMNS
from core.data import Capture
from core.formats import load_capture
from core.solver.pipeline import solve
from core.sample import sample_capture, stereo_rig

CAL = (ROOT / "samples" / "studio_take" / "calibration.toml").read_text()
H2 = "frame,camera,effector,x,y,confidence\n"
H3 = "frame," + ",".join(TRACK3D_COLUMNS) + "\n"
ROW3 = ",".join(["0.5"] * 15)
TRC_HEAD = ("PathFileType\t4\t(X/Y/Z)\tx.trc\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\n30\t30\t2\t5\tm\n"
            "Frame#\tTime\tHead\t\t\tLWrist\t\t\tRWrist\t\t\tLAnkle\t\t\tRAnkle\n\t\tX1\tY1\tZ1\n")


def trc_row(frame: int, value: str = "0.5") -> str:
    return f"{frame}\t{frame / 30}\t" + "\t".join([value] * 15) + "\n"


def _sub(pattern: str, repl: str, text: str = CAL) -> str:
    out, n = re.subn(pattern, repl, text, count=1)
    assert n == 1, pattern
    return out


def body_doc(**changes) -> str:
    d = default_body(1.75).to_dict()
    for k, v in changes.items():
        if "." in k:
            a, b = k.split(".")
            d[a][b] = v
        else:
            d[k] = v
    return json.dumps(d)


# (case id, file name, text or bytes, reader, error class, message regex)
CASES = [
    # --- calibration TOML
    ("toml-truncated", "c.toml", CAL[: CAL.index("translation")], read_calibration, CalibrationError,
     r"missing key 'translation'"),
    ("toml-syntax", "c.toml", CAL[: CAL.index("matrix") + 14], read_calibration, CalibrationError, r"not valid TOML"),
    ("toml-wrong-type", "c.toml", _sub(r"size = \[[^\]]*\]", 'size = "big"'), read_calibration, CalibrationError,
     r"\[cam_1\]\.size: expected \[width, height\]"),
    ("toml-nan", "c.toml", _sub(r"translation = \[ [^,]+,", "translation = [ nan,"), read_calibration,
     CalibrationError, r"translation: holds NaN or inf"),
    ("toml-inf", "c.toml", _sub(r"distortions = \[ [^,]+,", "distortions = [ inf,"), read_calibration,
     CalibrationError, r"distortions: holds NaN or inf"),
    ("toml-huge-int", "c.toml", _sub(r"matrix = \[ \[ [^,]+,", "matrix = [ [ " + "9" * 400 + ","),
     read_calibration, CalibrationError, r"matrix: holds a number out of range"),
    ("toml-huge-focal", "c.toml", _sub(r"matrix = \[ \[ [^,]+,", "matrix = [ [ 1e300,"), read_calibration,
     CalibrationError, r"camera 'cam_1': intrinsic matrix entry 1e\+300 is out of range"),
    ("toml-huge-translation", "c.toml", _sub(r"translation = \[ [^,]+,", "translation = [ 1e12,"),
     read_calibration, CalibrationError, r"translation 1e\+12 m is out of range"),
    ("toml-ragged-matrix", "c.toml", _sub(r"matrix = \[ \[ ([^,]+), [^,]+,", r"matrix = [ [ \1, 0.0], 0.0, [ 1.0,"),
     read_calibration, CalibrationError, r"matrix: expected 3x3 numbers"),
    ("toml-singular", "c.toml", _sub(r"matrix = \[ \[ [^,]+,", "matrix = [ [ 0.0,"), read_calibration,
     CalibrationError, r"\[cam_1\]\.matrix: intrinsic matrix is singular"),
    ("toml-not-rotation", "c.toml", _sub(r"rotation = \[[^\]]*\]", "rotation = [[1,0,0],[0,1,0],[0,0,2]]"),
     read_calibration, CalibrationError, r"rotation: not a rotation matrix"),
    ("toml-same-name", "c.toml", CAL.replace('name = "cam_2"', 'name = "cam_1"'), read_calibration,
     CalibrationError, r"camera names must be unique, repeated: cam_1"),
    ("toml-one-camera", "c.toml", CAL[: CAL.index("[cam_2]")], read_calibration, CalibrationError,
     r"need at least two cameras, got 1"),
    ("toml-not-utf8", "c.toml", b"\xff\xfe[cam_1]", read_calibration, CalibrationError, r"not UTF-8"),
    # --- OpenCV YAML / XML
    ("yaml-truncated", "c.yml", "%YAML:1.0\n---\nK1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
     "   data: [ 1, 0", read_calibration, CalibrationError, r"not a readable OpenCV FileStorage file"),
    ("yaml-missing", "c.yml", "%YAML:1.0\n---\nunit: m\n", read_calibration, CalibrationError,
     r"missing node 'K1' or 'M1'"),
    ("yaml-bad-matrix", "c.yml", "%YAML:1.0\n---\nK1: !!opencv-matrix\n   cols: 3\n   dt: d\n   data: [1]\n",
     read_calibration, CalibrationError, r"not a readable OpenCV matrix|missing node"),
    ("xml-not-utf8", "c.xml", b"<?xml version=\"1.0\"?>\n<opencv_storage><unit>\xff\xfe</unit></opencv_storage>",
     read_calibration, CalibrationError, r"not UTF-8"),
    # --- 2-D tracks CSV
    ("2d-empty-file", "t.csv", "", read_tracks2d_csv, FormatError, r"empty file"),
    ("2d-empty-take", "t.csv", H2, read_tracks2d_csv, FormatError, r"line 1: no data rows after the header"),
    ("2d-truncated-row", "t.csv", H2 + "0,cam_1,Head,100.5", read_tracks2d_csv, FormatError,
     r"line 2: expected 6 comma-separated fields"),
    ("2d-wrong-type", "t.csv", H2 + "0,cam_1,Head,abc,5,1\n", read_tracks2d_csv, FormatError,
     r"line 2: x is not a number: got 'abc'"),
    ("2d-nan", "t.csv", H2 + "0,cam_1,Head,nan,5,1\n", read_tracks2d_csv, FormatError, r"line 2: x must be finite"),
    ("2d-inf", "t.csv", H2 + "0,cam_1,Head,5,-inf,1\n", read_tracks2d_csv, FormatError, r"line 2: y must be finite"),
    ("2d-huge-pixel", "t.csv", H2 + "0,cam_1,Head,5,6,1\n1,cam_1,Head,1e12,6,1\n", read_tracks2d_csv, FormatError,
     r"line 3: x \(pixels\) 1e\+12 is out of range"),
    ("2d-huge-frame", "t.csv", H2 + "1e300,cam_1,Head,5,6,1\n", read_tracks2d_csv, FormatError,
     r"line 2: frame 1e\+300 is out of range"),
    ("2d-fraction-frame", "t.csv", H2 + "1.5,cam_1,Head,5,6,1\n", read_tracks2d_csv, FormatError,
     r"line 2: frame must be a whole number"),
    ("2d-duplicate-row", "t.csv", H2 + "0,cam_1,Head,5,6,1\n0,cam_1,Head,5,6,1\n", read_tracks2d_csv, FormatError,
     r"line 3: duplicate point: frame 0, camera 'cam_1', effector 'Head' is already on line 2"),
    ("2d-unknown-effector", "t.csv", H2 + "0,cam_1,Nose,5,6,1\n", read_tracks2d_csv, FormatError,
     r"line 2: effector 'Nose' is not an effector"),
    ("2d-bad-confidence", "t.csv", H2 + "0,cam_1,Head,5,6,1.5\n", read_tracks2d_csv, FormatError,
     r"line 2: confidence 1.5: must be in \[0, 1\]"),
    ("2d-not-utf8", "t.csv", b"frame,camera\xff", read_tracks2d_csv, FormatError, r"not UTF-8"),
    # --- 3-D tracks CSV
    ("3d-empty-take", "t.csv", H3, read_tracks3d_csv, FormatError, r"no data rows after the header"),
    ("3d-truncated", "t.csv", H3 + "0," + ROW3[:20], read_tracks3d_csv, FormatError,
     r"line 2: expected 16 fields as in the header"),
    ("3d-wrong-type", "t.csv", H3 + "0,abc," + ROW3[4:], read_tracks3d_csv, FormatError,
     r"line 2: HeadX is not a number: got 'abc'"),
    ("3d-inf", "t.csv", H3 + "0,inf," + ROW3[4:], read_tracks3d_csv, FormatError, r"line 2: HeadX must be finite"),
    ("3d-huge", "t.csv", H3 + "0," + ROW3 + "\n1,1e300," + ROW3[4:], read_tracks3d_csv, FormatError,
     r"line 3: position \(metres\) 1e\+300 is out of range"),
    ("3d-huge-after-units", "t.csv", "# units=mm\n" + H3 + "0,2e8," + ROW3[4:], read_tracks3d_csv, FormatError,
     r"line 3: position \(metres\) 200000 is out of range"),
    ("3d-duplicate-row", "t.csv", H3 + "0," + ROW3 + "\n0," + ROW3, read_tracks3d_csv, FormatError,
     r"line 3: frame numbers must increase, got 0 after 0"),
    ("3d-non-monotonic", "t.csv", H3 + "5," + ROW3 + "\n4," + ROW3, read_tracks3d_csv, FormatError,
     r"line 3: frame numbers must increase, got 4 after 5"),
    ("3d-partial-point", "t.csv", H3 + "0,," + ROW3[4:], read_tracks3d_csv, FormatError,
     r"line 2: Head has HeadY, HeadZ but not HeadX"),
    # --- TRC
    ("trc-not-trc", "t.trc", "hello\n", read_trc, FormatError, r"line 1: not a TRC file"),
    ("trc-truncated-header", "t.trc", TRC_HEAD.split("Frame#")[0], read_trc, FormatError, r"needs 5 header lines"),
    ("trc-empty-take", "t.trc", TRC_HEAD, read_trc, FormatError, r"no data rows after the header"),
    ("trc-huge", "t.trc", TRC_HEAD + trc_row(1) + trc_row(2, "1e300"), read_trc, FormatError,
     r"line 7: position \(metres\) 1e\+300 is out of range"),
    ("trc-non-monotonic", "t.trc", TRC_HEAD + trc_row(2) + trc_row(1), read_trc, FormatError,
     r"line 7: frame numbers must increase, got 1 after 2"),
    ("trc-wrong-type", "t.trc", TRC_HEAD + trc_row(1, "abc"), read_trc, FormatError, r"line 6: Head X is not a number"),
    ("trc-inf", "t.trc", TRC_HEAD + trc_row(1, "inf"), read_trc, FormatError, r"line 6: Head X must be finite"),
    ("trc-nummarkers-overflow", "t.trc", TRC_HEAD.replace("30\t30\t2\t5", "30\t30\t2\t1e999"), read_trc, FormatError,
     r"NumMarkers is not a number"),
    # --- OpenPose JSON (one file)
    ("openpose-truncated", "o.json", '{"people": [{"pose_keypoints_2d": [1, 2', load_people, FormatError,
     r"line 1: not valid JSON"),
    ("openpose-wrong-type", "o.json", '{"people": [{"pose_keypoints_2d": [1, "2", 0.5]}]}', load_people, FormatError,
     r"people\[0\]: pose_keypoints_2d holds something that is not a number"),
    ("openpose-nan", "o.json", '{"people": [{"pose_keypoints_2d": [1, NaN, 0.5]}]}', load_people, FormatError,
     r"NaN is not allowed"),
    ("openpose-huge", "o.json", '{"people": [{"pose_keypoints_2d": [1e12, 2, 0.5]}]}', load_people, FormatError,
     r"people\[0\]\.pose_keypoints_2d\[0\]: keypoint coordinate \(pixels\) 1e\+12 is out of range"),
    ("openpose-huge-int", "o.json", '{"people": [{"pose_keypoints_2d": [' + "9" * 400 + ', 2, 0.5]}]}', load_people,
     FormatError, r"holds NaN or inf"),
    ("openpose-deep", "o.json", "[" * 100000 + "]" * 100000, load_people, FormatError, r"nested too deeply"),
    ("openpose-not-utf8", "o.json", b'{"people": "\xff"}', load_people, FormatError, r"not UTF-8"),
    # --- body JSON
    ("body-truncated", "b.json", body_doc()[:40], load_body, BodyError, r"not valid JSON"),
    ("body-wrong-type", "b.json", body_doc(head_height="tall"), load_body, BodyError,
     r"head_height must be a positive number of metres"),
    ("body-bool", "b.json", body_doc(head_height=True), load_body, BodyError, r"head_height must be a positive"),
    ("body-negative", "b.json", body_doc(**{"lengths.LeftShin": -0.4}), load_body, BodyError,
     r"lengths.LeftShin must be a positive number of metres"),
    ("body-huge", "b.json", body_doc(**{"lengths.LeftShin": 1e300}), load_body, BodyError,
     r"lengths.LeftShin must be a positive number of metres \(at most 10000\)"),
    ("body-huge-int", "b.json", body_doc(head_height=10 ** 400), load_body, BodyError, r"head_height must be"),
    ("body-nan", "b.json", body_doc().replace('"head_height": 1.63625', '"head_height": NaN'), load_body,
     BodyError, r"NaN is not allowed"),
    ("body-offset-type", "b.json", body_doc(**{"offsets.LeftHip": "here"}), load_body, BodyError,
     r"offsets.LeftHip must be 3 finite numbers"),
    ("body-deep", "b.json", "[" * 100000 + "]" * 100000, load_body, BodyError, r"nested too deeply"),
    ("body-not-utf8", "b.json", b"\xff{}", load_body, BodyError, r"not UTF-8"),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_reader_rejects(case, tmp_path):
    _, name, content, reader, error, pattern = case
    p = tmp_path / name
    p.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(error, match=pattern) as info:
        reader(p)
    assert str(p) in str(info.value), "the message names the file"
    assert info.value.path == str(p)


def test_2d_csv_unknown_camera(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text(H2 + "0,cam_1,Head,5,6,1\n1,cam_9,Head,5,6,1\n")
    with pytest.raises(FormatError, match=r"line 3: camera 'cam_9' is not in the calibration \(cameras: cam_1, cam_2"):
        read_tracks2d_csv(p, ["cam_1", "cam_2"])


def test_openpose_folder_of_unknown_camera(tmp_path):
    cams = stereo_rig()
    (tmp_path / "cam_7_json").mkdir()
    (tmp_path / "cam_7_json" / "x.0000.json").write_text('{"people": []}')
    with pytest.raises(InputError, match="cannot tell which calibration camera this folder is") as info:
        read_tracks2d([tmp_path / "cam_7_json"], cameras=cams)
    assert "cam_7_json" in str(info.value)


# --------------------------------------------------------------------------------------------- MOTION.json
@pytest.fixture(scope="module")
def motion_doc():
    cams, t2, _, _ = sample_capture(0.5, 30.0, 1)
    m = solve(Capture(cameras=list(cams), tracks2d=t2, fps=30.0), default_body(1.75))
    return m.to_dict()


@pytest.mark.parametrize("change, pattern", [
    (lambda d: d.pop("spline"), r"spline: missing 'spline'"),
    (lambda d: d.update(frame_count=10 ** 12), r"frame_count: expected a whole number in \[1, 1000000000\], got 1000000000000"),
    (lambda d: d.update(frame_count="15"), r"frame_count: expected a whole number"),
    (lambda d: d.update(fps=0), r"fps: expected a frame rate in \(0, 10000\]"),
    (lambda d: d["channels"]["Left_Knee_Angle"].__setitem__(3, None), r"channels.Left_Knee_Angle\[3\]: expected finite"),
    (lambda d: d["channels"]["HeadX"].__setitem__(2, "x"), r"channels.HeadX\[2\]: expected finite numbers"),
    (lambda d: d["effectors"]["Head"].pop(), r"effectors.Head: expected a list of frame_count"),
    (lambda d: d["targets"]["LeftFoot"].__setitem__(0, [1.0, 2.0]), r"targets.LeftFoot\[0\]: expected finite"),
    (lambda d: d["spline"].update(c=[[0.0] * 3] * len(d["spline"]["c"])), r"spline.c: the spline must have 15"),
    (lambda d: d["spline"].update(t=[0.0, 1.0]), r"spline: a degree-3 spline"),
    (lambda d: d["body"].update(head_height=-1), r"head_height must be a positive"),
], ids=["no-spline", "huge-frame-count", "frame-count-type", "fps-zero", "channel-null", "channel-type",
        "short-column", "bad-point", "spline-dims", "spline-knots", "body"])
def test_motion_rejects(motion_doc, tmp_path, change, pattern):
    d = json.loads(json.dumps(motion_doc))
    change(d)
    p = tmp_path / "MOTION.json"
    p.write_text(json.dumps(d))
    with pytest.raises(FormatError if "head_height" not in pattern else BodyError, match=pattern) as info:
        load_motion(p)
    assert info.value.path == str(p)


def test_motion_round_trip_and_bad_files(motion_doc, tmp_path):
    p = tmp_path / "MOTION.json"
    p.write_text(json.dumps(motion_doc))
    m = load_motion(p)
    assert np.all(np.isfinite(m.channels)) and m.channels.shape == (len(motion_doc["channels"]["HeadX"]), 15)
    for content, pattern in ((b"\xff{", "not UTF-8"), (b"[" * 100000, "nested too deeply|not valid JSON"),
                             (b'{"format": "x"}', "not an Effector Retarget MOTION.json")):
        p.write_bytes(content)
        with pytest.raises(FormatError, match=pattern):
            load_motion(p)


# --------------------------------------------------------------------------------------------- degenerate rigs
def _cam(name, center, look_dir, f=1000.0):
    """A camera at ``center`` looking along ``look_dir`` (world), x roughly horizontal."""
    z = np.asarray(look_dir, float) / np.linalg.norm(look_dir)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return Camera(name, (1920, 1080), np.array([[f, 0, 960], [0, f, 540], [0, 0, 1.0]]), np.zeros(5), R,
                  -R @ np.asarray(center, float))


@pytest.mark.parametrize("cams, pattern", [
    ([_cam("a", [0, -4, 1], [0, 1, 0]), _cam("b", [0, -4, 1], [0.3, 1, 0])], "all cameras sit at the same place"),
    ([_cam("a", [0, -4, 1], [0, 1, 0]), _cam("b", [0, -2, 1], [0, 1, 0])],
     "looks along the line joining its cameras"),
    ([_cam("a", [0, -4, 1], [0, 1, 0])], "need at least two cameras"),
    ([_cam("a", [0, -4, 1], [0, 1, 0]), _cam("a", [1, -4, 1], [0, 1, 0])], "camera names must be unique"),
    ([_cam("a", [0, -4, 1], [0, 1, 0]), _cam("b", [1, -4, 1], [0, 1, 0], f=2e6)], "camera 'b': intrinsic matrix entry"),
], ids=["same-place", "parallel-axes-on-baseline", "one-camera", "duplicate-name", "huge-focal"])
def test_degenerate_rigs(cams, pattern):
    with pytest.raises(CalibrationError, match=pattern):
        check_rig(cams)


def test_degenerate_rig_files_name_the_file(tmp_path):
    """The same degenerate rigs written as TOML and as OpenCV YAML are refused on reading, naming the file."""
    same = [_cam("a", [0, -4, 1], [0, 1, 0]), _cam("b", [0, -4, 1], [0.3, 1, 0])]
    axes = [_cam("a", [0, -4, 1], [0, 1, 0]), _cam("b", [0, -2, 1], [0, 1, 0])]
    for cams, pattern in ((same, "same place"), (axes, "parallel optical axes")):
        for ext, write in (("toml", write_calibration_toml), ("yml", write_calibration_opencv)):
            p = tmp_path / f"rig.{ext}"
            write(cams, p)
            with pytest.raises(CalibrationError, match=pattern) as info:
                read_calibration(p)
            assert info.value.path == str(p)
    good = [_cam("a", [-0.6, -4, 1], [0.15, 1, 0]), _cam("b", [0.6, -4, 1], [-0.15, 1, 0])]
    check_rig(good)  # the checks do not refuse an ordinary stereo pair


# --------------------------------------------------------------------------------------------- pipeline inputs
@pytest.fixture(scope="module")
def take():
    return sample_capture(1.0, 30.0, 2)


def test_effector_never_seen(take):
    cams, t2, t3, _ = take
    pts = t2.points.copy()
    pts[:, :, 2] = np.nan  # RightHand: in no camera
    with pytest.raises(CaptureError, match="effector 'RightHand' is never seen"):
        solve(Capture(cameras=list(cams), tracks2d=Tracks2D(t2.cameras, t2.frames, pts, t2.confidence, 30.0),
                      fps=30.0), default_body(1.75))
    p3 = t3.points.copy()
    p3[:, 4] = np.nan
    with pytest.raises(CaptureError, match="effector 'RightFoot' is never seen"):
        solve(Capture(tracks3d=Tracks3D(t3.frames, p3, 30.0), fps=30.0), default_body(1.75))


def test_effector_seen_by_one_camera_only(take):
    """Seen, but never by two cameras at once: no triangulated sample, so it is never seen in 3-D."""
    cams, t2, _, _ = take
    pts = t2.points.copy()
    pts[1:, :, 0] = np.nan
    with pytest.raises(CaptureError, match="effector 'Head' is never seen \\(in at least two cameras\\)"):
        solve(Capture(cameras=list(cams), tracks2d=Tracks2D(t2.cameras, t2.frames, pts, t2.confidence, 30.0),
                      fps=30.0), default_body(1.75))


@pytest.mark.parametrize("n", [1, 3])
def test_single_frame_and_tiny_takes(take, n):
    cams, t2, t3, _ = take
    with pytest.raises(CaptureError, match=rf"the take has {n} frame\(s\): at least 4 are needed"):
        solve(Capture(tracks3d=Tracks3D(t3.frames[:n], t3.points[:n], 30.0), fps=30.0), default_body(1.75))
    t = Tracks2D(t2.cameras, t2.frames[:n], t2.points[:, :n], t2.confidence[:, :n], 30.0)
    with pytest.raises(CaptureError, match=rf"the take has {n} frame\(s\)"):
        solve(Capture(cameras=list(cams), tracks2d=t, fps=30.0), default_body(1.75))


def test_empty_take(take):
    cams, t2, _, _ = take
    t = Tracks2D(t2.cameras, t2.frames[:0], t2.points[:, :0], t2.confidence[:, :0], 30.0, source="x.csv")
    with pytest.raises(CaptureError, match="x.csv: the take is empty"):
        solve(Capture(cameras=list(cams), tracks2d=t, fps=30.0), default_body(1.75))


def test_unknown_camera_in_tracks(take):
    cams, t2, _, _ = take
    t = Tracks2D(("cam_1", "cam_X"), t2.frames, t2.points, t2.confidence, 30.0)
    with pytest.raises(CaptureError, match="camera\\(s\\) 'cam_X' have tracks but are not in the calibration"):
        solve(Capture(cameras=list(cams), tracks2d=t, fps=30.0), default_body(1.75))


@pytest.mark.parametrize("value, pattern", [(np.inf, "hold inf"), (1e12, "value 1e\\+12 px at frame")])
def test_inf_and_huge_in_memory_tracks(take, value, pattern):
    cams, t2, t3, _ = take
    pts = t2.points.copy()
    pts[0, 5, 1, 0] = value
    with pytest.raises(CaptureError, match=pattern):
        solve(Capture(cameras=list(cams), tracks2d=Tracks2D(t2.cameras, t2.frames, pts, t2.confidence, 30.0),
                      fps=30.0), default_body(1.75))


def test_frames_far_apart_and_bad_fps(take):
    _, _, t3, _ = take
    frames = t3.frames.copy()
    frames[10:] += 10 ** 12
    with pytest.raises(CaptureError, match=r"frames spread over .* \(frame 9 is followed by 1000000000010\)"):
        solve(Capture(tracks3d=Tracks3D(frames, t3.points, 30.0), fps=30.0), default_body(1.75))
    with pytest.raises(InputError, match="frame rate must be in \\(0, 10000\\]"):
        solve(Capture(tracks3d=Tracks3D(t3.frames, t3.points, 1e300), fps=1e300), default_body(1.75))


def test_duplicate_and_coincident_cameras_in_memory(take):
    cams, t2, _, _ = take
    c0 = cams[0]
    for rig, pattern in (([c0, cams[1], c0], "camera names must be unique"),
                         ([c0, Camera(cams[1].name, c0.size, c0.K, c0.dist, c0.R, c0.t)], "same place")):
        with pytest.raises(CalibrationError, match=pattern):
            solve(Capture(cameras=rig, tracks2d=t2, fps=30.0), default_body(1.75))


def test_load_capture_names_the_file(tmp_path, take):
    cams, t2, t3, _ = take
    write_calibration_toml(list(cams), tmp_path / "cal.toml")
    write_tracks2d_csv(t2, tmp_path / "t2.csv")
    text = (tmp_path / "t2.csv").read_text().splitlines()
    (tmp_path / "t2.csv").write_text("\n".join(text[:4] + [text[3]] + text[4:]) + "\n")  # row 4 twice
    with pytest.raises(FormatError, match=r"t2.csv, line 5: duplicate point"):
        load_capture(tmp_path / "cal.toml", tmp_path / "t2.csv")
    write_trc(t3, tmp_path / "t.trc", fps=30.0)
    write_tracks3d_csv(t3, tmp_path / "t.csv")
    for p in (tmp_path / "t.trc", tmp_path / "t.csv"):
        cap = load_capture(tracks3d=p)
        np.testing.assert_array_equal(cap.tracks3d.frames - cap.tracks3d.frames[0], t3.frames - t3.frames[0])
        np.testing.assert_allclose(cap.tracks3d.points, t3.points, rtol=1e-12, atol=1e-12, equal_nan=True)
        assert cap.fps == cap.tracks3d.fps == 30.0 and cap.sources == {"tracks3d": str(p)}


# --------------------------------------------------------------------------------------------- capture front end
def test_capture_front_end_inputs(tmp_path):
    """calibrate / track inputs: missing or empty folders, images and videos that are not images or videos."""
    from core.capture.boards import Board
    from core.capture.calibrate import calibrate, list_images
    from core.capture.track import track_videos, video_info

    board = Board("chessboard", 9, 6, 0.025)
    with pytest.raises(InputError, match="no such file or folder"):
        list_images(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no images"):
        list_images(tmp_path / "empty")
    bad = tmp_path / "bad"
    bad.mkdir()
    for i in range(2):
        (bad / f"img_{i:03d}.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(40)))
    with pytest.raises(InputError, match="cannot read this image") as info:
        calibrate({"cam_1": bad, "cam_2": bad}, board)
    assert "img_000.png" in str(info.value)
    video = tmp_path / "take.mp4"
    video.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(InputError, match="cannot open this video|no frame could be read") as info:
        video_info(video)
    assert "take.mp4" in str(info.value)
    with pytest.raises(RetargetError, match="take.mp4"):
        track_videos({"cam_1": video, "cam_2": video})
    with pytest.raises(InputError, match="no such video file"):
        track_videos({"cam_1": tmp_path / "missing.mp4"})


def test_save_body_round_trip(tmp_path):
    """A body with every value its own (no proportion shared with the default) reads back exactly, and the file
    is the documented JSON (docs/formats.md, Body JSON), read here with the json module."""
    from core.body import Body
    from core.names import LIMB_ROOTS, LIMB_SEGMENTS

    rng = np.random.default_rng(16)
    offsets = {k: rng.uniform(-0.5, 0.5, 3) for k in LIMB_ROOTS}
    lengths = {s: float(rng.uniform(0.2, 0.6)) for pair in LIMB_SEGMENTS for s in pair}
    body = Body(1.4321, offsets, lengths)
    save_body(body, tmp_path / "b.json")
    back = load_body(tmp_path / "b.json")
    assert back.head_height == body.head_height and back.lengths == body.lengths
    for k in LIMB_ROOTS:
        np.testing.assert_array_equal(back.offsets[k], offsets[k])
    doc = json.loads(Path(tmp_path / "b.json").read_text())
    assert doc["head_height"] == 1.4321 and doc["lengths"] == lengths
    assert {k: v for k, v in doc["offsets"].items()} == {k: v.tolist() for k, v in offsets.items()}
