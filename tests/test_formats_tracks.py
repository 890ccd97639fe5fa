# SPDX-License-Identifier: GPL-3.0-or-later
"""2-D tracks CSV, 3-D tracks CSV and TRC: round trips, a naive reference reader, every rejection."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from core.data import Tracks2D, Tracks3D
from core.errors import FormatError
from core.formats import (read_tracks2d, read_tracks2d_csv, read_tracks3d, read_tracks3d_csv, read_trc, write_trc,
                          write_tracks2d_csv, write_tracks3d, write_tracks3d_csv)
from core.names import EFFECTORS, TRACK3D_COLUMNS


def random_tracks2d(rng, cams=("left", "right", "top"), F=40, p_missing=0.3):
    frames = np.sort(rng.choice(np.arange(-5, 5 * F), F, replace=False))
    pts = rng.uniform(0, 1920, (len(cams), F, 5, 2))
    conf = rng.uniform(0, 1, (len(cams), F, 5))
    miss = rng.random((len(cams), F, 5)) < p_missing
    pts[miss] = np.nan
    conf[miss] = 0.0
    return Tracks2D(cameras=cams, frames=frames, points=pts, confidence=conf, fps=59.94)


def naive_read(path, camera_names=None):
    """Reference: csv.DictReader and a dict, no numpy tricks."""
    rows = {}
    with open(path, newline="") as f:
        lines = [ln for ln in f if not ln.startswith("#")]
    for r in csv.DictReader(lines):
        r = {k.strip(): v.strip() for k, v in r.items()}
        rows[(int(r["frame"]), r["camera"], r["effector"])] = (
            float(r["x"]), float(r["y"]), float(r["confidence"]) if r.get("confidence") else 1.0)
    frames = sorted({k[0] for k in rows})
    cams = list(camera_names) if camera_names else list(dict.fromkeys(k[1] for k in rows))
    pts = np.full((len(cams), len(frames), 5, 2), np.nan)
    conf = np.zeros((len(cams), len(frames), 5))
    for (f, c, e), (x, y, k) in rows.items():
        i, j, m = cams.index(c), frames.index(f), EFFECTORS.index(e)
        pts[i, j, m] = x, y
        conf[i, j, m] = k
    return cams, np.array(frames), pts, conf


# ------------------------------------------------------------------------------------------ 2-D CSV
def test_tracks2d_round_trip(tmp_path, rng):
    t = random_tracks2d(rng)
    p = tmp_path / "t.csv"
    write_tracks2d_csv(t, p)
    back = read_tracks2d_csv(p, camera_names=t.cameras)
    assert back.cameras == t.cameras
    np.testing.assert_array_equal(back.frames, t.frames)
    np.testing.assert_array_equal(back.points, t.points)      # exact: shortest round-trip floats
    np.testing.assert_array_equal(back.confidence, t.confidence)
    assert back.fps == 59.94
    n_rows = sum(1 for ln in p.read_text().splitlines() if ln and not ln.startswith(("#", "frame")))
    assert n_rows == int(np.isfinite(t.points[..., 0]).sum())   # only seen points are written


def test_tracks2d_matches_naive_reader(tmp_path, rng):
    t = random_tracks2d(rng, F=300)
    p = tmp_path / "t.csv"
    write_tracks2d_csv(t, p)
    lines = p.read_text().splitlines()
    body = lines[2:]
    rng.shuffle(body)   # row order does not matter
    # drop the confidence column from a copy, add blank lines and spaces around names
    p.write_text("\n".join(lines[:2] + body) + "\n\n")
    no_conf = tmp_path / "nc.csv"
    no_conf.write_text("frame, camera ,effector,x,y\n" + "\n".join(
        ",".join(r.split(",")[:5]).replace(",left,", ", left ,") for r in body) + "\n")
    for path, names in ((p, None), (p, ("top", "right", "left", "unseen")), (no_conf, None)):
        got = read_tracks2d_csv(path, camera_names=names)
        cams, frames, pts, conf = naive_read(path, names)
        assert list(got.cameras) == cams
        np.testing.assert_array_equal(got.frames, frames)
        np.testing.assert_array_equal(got.points, pts)
        if path == no_conf:
            np.testing.assert_array_equal(got.confidence, np.where(np.isfinite(pts[..., 0]), 1.0, 0.0))
        else:
            np.testing.assert_array_equal(got.confidence, conf)
    # calibration order, including a camera nobody saw (all NaN)
    got = read_tracks2d_csv(p, camera_names=("top", "right", "left", "unseen"))
    assert got.cameras == ("top", "right", "left", "unseen")
    assert np.all(np.isnan(got.points[3])) and np.all(got.confidence[3] == 0)


GOOD_HEAD = "frame,camera,effector,x,y,confidence\n"


@pytest.mark.parametrize("text,match", [
    ("frame,cam,effector,x,y\n0,left,Head,1,2\n", r"line 1: bad header \(missing camera; unknown 'cam'\)"),
    ("frame,camera,effector,x,y,x\n", r"line 1: bad header \(repeated x\)"),
    ("", r"empty file"),
    (GOOD_HEAD + "0,left,Head,1,2,1\n1,left,Head,abc,2,1\n", r"line 3: x is not a number: got 'abc'"),
    (GOOD_HEAD + "0,left,Head,1,,1\n", r"line 2: y is not a number: got an empty cell"),
    (GOOD_HEAD + "0,left,Head,1,2,1\n0,left,LeftHand,nan,2,1\n", r"line 3: x must be finite, got nan"),
    (GOOD_HEAD + "0,left,Head,1,inf,1\n", r"line 2: y must be finite, got inf"),
    (GOOD_HEAD + "0,left,Nose,1,2,1\n", r"line 2: effector 'Nose' is not an effector \(effectors: Head, LeftHand"),
    (GOOD_HEAD + "0,left,Head,1,2,1\n1,left,Head,1,2,1\n0,left,Head,3,4,1\n",
     r"line 4: duplicate point: frame 0, camera 'left', effector 'Head' is already on line 2"),
    (GOOD_HEAD + "0.5,left,Head,1,2,1\n", r"line 2: frame must be a whole number, got 0.5"),
    (GOOD_HEAD + "0,left,Head,1,2,-0.1\n", r"line 2: negative confidence -0.1: must be in \[0, 1\]"),
    (GOOD_HEAD + "0,left,Head,1,2,1.5\n", r"line 2: confidence 1.5: must be in \[0, 1\]"),
    (GOOD_HEAD + "0,left,Head,1,2\n", r"line 2: expected 6 comma-separated fields as in the header, got 5"),
    ("# fps=abc\n" + GOOD_HEAD, r"line 1: frame rate 'abc' is not a number"),
    (GOOD_HEAD + "0,,Head,1,2,1\n", r"line 2: empty camera name"),
])
def test_tracks2d_rejects(tmp_path, text, match):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(FormatError, match=match) as e:
        read_tracks2d_csv(p)
    assert str(p) in str(e.value)


def test_tracks2d_unknown_camera_names_the_line(tmp_path):
    rows = [GOOD_HEAD.strip()] + [f"{i // 2},{'left' if i % 2 else 'right'},Head,1,2,1" for i in range(15)]
    rows.append("7,cam9,Head,1,2,1")   # line 17
    p = tmp_path / "t.csv"
    p.write_text("\n".join(rows) + "\n")
    with pytest.raises(FormatError, match=r"t\.csv, line 17: camera 'cam9' is not in the calibration "
                                          r"\(cameras: left, right\)$"):
        read_tracks2d_csv(p, camera_names=["left", "right"])
    # without camera names every camera is accepted, in order of first appearance
    assert read_tracks2d_csv(p).cameras == ("right", "left", "cam9")


def test_tracks2d_quoted_fields_and_dispatch(tmp_path):
    p = tmp_path / "q.csv"
    p.write_text('frame,camera,effector,x,y\n3,"left",Head,"1.5",2\n1,left,LeftFoot,3,4\n')
    t = read_tracks2d(p)
    np.testing.assert_array_equal(t.frames, [1, 3])
    np.testing.assert_array_equal(t.points[0, 1, 0], [1.5, 2.0])
    np.testing.assert_array_equal(t.points[0, 0, 3], [3.0, 4.0])
    assert np.isnan(t.points[0, 0, 0]).all() and t.confidence[0, 0, 0] == 0
    other = tmp_path / "q.txt"
    other.write_text("x")
    with pytest.raises(FormatError, match=r"unknown 2-D tracks format '.txt': expected .*2-D tracks CSV \(.csv\)"):
        read_tracks2d(other)
    with pytest.raises(FormatError, match="no such file or folder"):
        read_tracks2d(tmp_path / "absent.csv")


# ------------------------------------------------------------------------------------------ 3-D CSV
def random_tracks3d(rng, F=30):
    pts = rng.normal(0, 1, (F, 5, 3))
    miss = rng.random((F, 5)) < 0.2
    pts[miss] = np.nan
    return Tracks3D(frames=np.arange(10, 10 + F), points=pts, fps=120.0, meta={"up": "Z"})


def test_tracks3d_csv_round_trip(tmp_path, rng):
    t = random_tracks3d(rng)
    p = tmp_path / "t.csv"
    write_tracks3d_csv(t, p)
    back = read_tracks3d(p)
    np.testing.assert_array_equal(back.frames, t.frames)
    np.testing.assert_array_equal(back.points, t.points)
    assert back.fps == 120.0 and back.meta["up"] == "Z"
    assert p.read_text().splitlines()[2] == "frame," + ",".join(TRACK3D_COLUMNS)


def test_tracks3d_csv_time_column_order_and_units(tmp_path, rng):
    t = random_tracks3d(rng, F=12)
    cols = list(TRACK3D_COLUMNS)
    rng.shuffle(cols)
    header = ["time"] + cols[:7] + ["frame"] + cols[7:]
    lines = ["# units=mm", ",".join(header)]
    for f, row in zip(t.frames, t.points.reshape(-1, 15)):
        vals = {c: ("" if np.isnan(v) else repr(float(v) * 1000)) for c, v in zip(TRACK3D_COLUMNS, row)}
        vals["frame"], vals["time"] = str(f), repr(float(f) / 30.0)
        lines.append(",".join(vals[h] for h in header))
    p = tmp_path / "t.csv"
    p.write_text("\n".join(lines) + "\n")
    back = read_tracks3d_csv(p)
    assert back.fps == pytest.approx(30.0, rel=1e-9)
    np.testing.assert_allclose(back.points, t.points, rtol=1e-14, atol=0)
    assert "up" not in back.meta


@pytest.mark.parametrize("edit,match", [
    (lambda h, r: (h.replace(",HeadZ", ""), r), r"line 1: bad header \(missing HeadZ\)"),
    (lambda h, r: (h + ",Extra", r + ",1"), r"line 1: bad header \(unknown 'Extra'\)"),
    (lambda h, r: (h, r.replace("0.5", "x", 1)), r"line 2: HeadX is not a number: got 'x'"),
    (lambda h, r: (h, r.replace("0.5", "inf", 1)), r"line 2: HeadX must be finite"),
    (lambda h, r: (h, r.replace("0.5", "", 1)), r"line 2: Head has HeadY, HeadZ but not HeadX"),
    (lambda h, r: (h, r.replace("1,", "1.5,", 1)), r"line 2: frame must be a whole number, got 1.5"),
    (lambda h, r: (h, r + "\n" + r), r"line 3: frame numbers must increase, got 1 after 1"),
    (lambda h, r: (h, r + ",7"), r"line 2: expected 16 fields as in the header, got 17"),
    (lambda h, r: ("# up=W\n" + h, r), r"line 1: up must be one of X, Y, Z"),
    (lambda h, r: ("# fps=0\n" + h, r), r"line 1: frame rate must be a positive number"),
])
def test_tracks3d_csv_rejects(tmp_path, edit, match):
    header = "frame," + ",".join(TRACK3D_COLUMNS)
    row = "1," + ",".join(["0.5"] * 15)
    h, r = edit(header, row)
    p = tmp_path / "bad.csv"
    p.write_text(h + "\n" + r + "\n")
    with pytest.raises(FormatError, match=match):
        read_tracks3d_csv(p)


def test_tracks3d_csv_fps_conflict(tmp_path):
    p = tmp_path / "c.csv"
    p.write_text("# fps=60\nframe,time," + ",".join(TRACK3D_COLUMNS) + "\n" + "\n".join(
        f"{i},{i / 30},{','.join(['1'] * 15)}" for i in range(3)) + "\n")
    with pytest.raises(FormatError, match="time column gives 30 frames per second but the header says fps=60"):
        read_tracks3d_csv(p)


# ------------------------------------------------------------------------------------------ TRC
POSE2SIM_MARKERS = ["RHip", "RKnee", "RAnkle", "RBigToe", "LHip", "LKnee", "LAnkle", "Neck", "Head", "Nose",
                    "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist"]


def pose2sim_style_trc(path, markers, pts, rate=60, units="m", start=1):
    """A TRC laid out exactly as Pose2Sim writes it (trailing tabs on the names line, Frame# from 1)."""
    n = len(markers)
    lines = [f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
             "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
             f"{rate}\t{rate}\t{len(pts)}\t{n}\t{units}\t{rate}\t0\t{len(pts)}",
             "Frame#\tTime\t" + "\t\t\t".join(markers) + "\t\t",
             "\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(n))]
    for i, row in enumerate(pts):
        cells = ["" if np.isnan(v) else repr(float(v)) for v in row.ravel()]
        lines.append(f"{i + start}\t{(i + start) / rate!r}\t" + "\t".join(cells))
    path.write_text("\n".join(lines) + "\n")


def test_trc_pose2sim_layout_mm(tmp_path, rng):
    F = 20
    pts = rng.normal(0, 500, (F, len(POSE2SIM_MARKERS), 3))
    pts[3, POSE2SIM_MARKERS.index("LWrist")] = np.nan
    pts[4, POSE2SIM_MARKERS.index("Head"), 1] = np.nan   # one missing coordinate: the point is missing
    p = tmp_path / "trial.trc"
    pose2sim_style_trc(p, POSE2SIM_MARKERS, pts, rate=50, units="mm")
    t = read_tracks3d(p)
    assert t.fps == 50.0
    np.testing.assert_array_equal(t.frames, np.arange(1, F + 1))
    assert t.meta["up"] == "Y" and t.meta["units"] == "mm"
    assert t.meta["markers"] == {"Head": "Head", "LeftHand": "LWrist", "RightHand": "RWrist",
                                 "LeftFoot": "LAnkle", "RightFoot": "RAnkle"}
    for e, m in enumerate(["Head", "LWrist", "RWrist", "LAnkle", "RAnkle"]):
        ref = pts[:, POSE2SIM_MARKERS.index(m)] / 1000.0
        ref[np.isnan(ref).any(-1)] = np.nan
        np.testing.assert_allclose(t.points[:, e], ref, rtol=1e-15, atol=0)
    assert np.isnan(t.points[3, 1]).all() and np.isnan(t.points[4, 0]).all()


def test_trc_round_trip_and_aliases(tmp_path, rng):
    t = random_tracks3d(rng)
    p = tmp_path / "out.trc"
    write_tracks3d(t, p)
    back = read_trc(p)
    np.testing.assert_array_equal(back.frames, t.frames)
    np.testing.assert_array_equal(back.points, t.points)
    assert back.fps == t.fps
    # other spellings; a row shorter than the header (trailing missing markers) is padded
    names = ["head", "Left_Wrist", "right.wrist", "L-Ankle", "RIGHTFOOT", "Pelvis"]
    pts = rng.normal(0, 0.5, (3, 6, 3))
    q = tmp_path / "alias.trc"
    pose2sim_style_trc(q, names, pts, units="cm")
    text = q.read_text().splitlines()
    text[-1] = "\t".join(text[-1].split("\t")[:-3])   # last row: Pelvis cells dropped
    q.write_text("\n".join(text) + "\n")
    got = read_trc(q)
    np.testing.assert_allclose(got.points, pts[:, :5] / 100.0, rtol=1e-15)
    # an explicit mapping wins
    got = read_trc(q, markers={"Head": "Pelvis"})
    np.testing.assert_allclose(got.points[:2, 0], pts[:2, 5] / 100.0, rtol=1e-15)
    assert np.isnan(got.points[2, 0]).all()


@pytest.mark.parametrize("names,units,match", [
    (["Head", "LWrist", "RWrist", "LAnkle"], "m", r"no marker for RightFoot \(looked for rightfoot"),
    (["Head", "LWrist", "L_Wrist", "RWrist", "LAnkle", "RAnkle"], "m", r"'LWrist', 'L_Wrist' could all be LeftHand"),
    (["Head", "LWrist", "RWrist", "LAnkle", "RAnkle"], "inch", r"line 3 \(Units\): unknown length unit 'inch'"),
])
def test_trc_rejects_markers_units(tmp_path, rng, names, units, match):
    p = tmp_path / "bad.trc"
    pose2sim_style_trc(p, names, rng.normal(0, 1, (2, len(names), 3)), units=units)
    with pytest.raises(FormatError, match=match):
        read_trc(p)


def test_trc_rejects_structure(tmp_path, rng):
    p = tmp_path / "bad.trc"
    p.write_text("frame,HeadX\n")
    with pytest.raises(FormatError, match="line 1: not a TRC file"):
        read_trc(p)
    pose2sim_style_trc(p, ["Head", "LWrist", "RWrist", "LAnkle", "RAnkle"], rng.normal(0, 1, (3, 5, 3)))
    lines = p.read_text().splitlines()
    lines[2] = lines[2].replace("\t5\t", "\t6\t")
    p.write_text("\n".join(lines))
    with pytest.raises(FormatError, match="line 4: NumMarkers says 6 but line 4 names 5 markers"):
        read_trc(p)
    lines[2] = lines[2].replace("\t6\t", "\t5\t")
    lines[7] = "x" + lines[7]
    p.write_text("\n".join(lines))
    with pytest.raises(FormatError, match="line 8: Frame# is not a number"):
        read_trc(p)
    with pytest.raises(FormatError, match="needs a frame rate"):
        write_trc(Tracks3D(np.arange(2), np.zeros((2, 5, 3))), tmp_path / "x.trc")
    with pytest.raises(FormatError, match="x.txt: no such file or folder"):
        read_tracks3d(tmp_path / "x.txt")
    (tmp_path / "x.txt").write_text("frame,a,b\n1,2,3\n")
    with pytest.raises(FormatError, match=r"unknown 3-D tracks format '.txt': expected 3-D tracks CSV \(.csv\); "
                                          r"OpenSim TRC \(.trc\)"):
        read_tracks3d(tmp_path / "x.txt")


def test_tracks2d_csv_chunked_parse_equals_one_chunk(tmp_path, monkeypatch):
    """The reader parses long files in chunks of rows; a camera first seen in a later chunk and rows in any order
    give exactly what one chunk gives."""
    import core.formats.tracks2d as t2mod

    rng = np.random.default_rng(5)
    rows = ["frame,camera,effector,x,y,confidence"]
    lines = []
    for f in range(40):
        for cam in (["a"] if f < 20 else ["a", "b"]):
            for e in ("Head", "LeftHand", "RightFoot"):
                lines.append(f"{f},{cam},{e},{rng.uniform(0, 1000):.3f},{rng.uniform(0, 1000):.3f},{rng.uniform():.3f}")
    rng.shuffle(lines)
    p = tmp_path / "t.csv"
    p.write_text("\n".join(rows + lines) + "\n")
    whole = t2mod.read_tracks2d_csv(p)
    monkeypatch.setattr(t2mod, "CHUNK_ROWS", 7)
    chunked = t2mod.read_tracks2d_csv(p)
    assert chunked.cameras == whole.cameras
    np.testing.assert_array_equal(chunked.frames, whole.frames)
    np.testing.assert_array_equal(chunked.points, whole.points)
    np.testing.assert_array_equal(chunked.confidence, whole.confidence)
