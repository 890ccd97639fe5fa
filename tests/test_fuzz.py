# SPDX-License-Identifier: GPL-3.0-or-later
"""Property-based fuzz (hypothesis) of every reader and of the whole pipeline, on a fixed budget.

For each reader, valid files are written by the product's own writers (or built by hand where
there is none), then mutated at random: truncation, byte flips, inserted bytes, a number replaced
by NaN / inf / 1e300 / a 400-digit integer / text, two fields or two lines swapped, a line
duplicated or dropped, or the whole file replaced by random bytes. The pipeline gets small
synthetic captures from core.sample with random corruption (NaN storms, an effector never seen,
a camera that sees nothing, 1-6 frame takes, duplicated or coincident cameras, inf and huge
values, frame numbers far apart, ...).

Properties: only the project's typed errors (core.errors.RetargetError) escape; nothing hangs (a
per-example alarm turns a hang into a failure); what a reader returns holds only finite values
(NaN = missing where the format allows it) within the documented ranges; a Motion the pipeline
returns has finite channels, targets and effectors at every frame.

Budget: ``settings(max_examples=..., deadline=None, derandomize=True, database=None)`` (no
``.hypothesis`` folder is written: tests write only into their temporary folders).
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import json
import os
import re
import signal
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from support import ROOT

from core.body import Body, default_body, load_body, save_body
from core.cameras import Camera, check_rig
from core.data import Tracks2D, Tracks3D
from core.errors import RetargetError
from core.formats import (read_calibration, read_openpose, read_tracks2d, read_tracks2d_csv, read_tracks3d_csv,
                          read_trc, write_calibration_opencv, write_calibration_toml, write_tracks2d_csv,
                          write_tracks3d_csv, write_trc)
from core.fileio import MAX_METRES, MAX_PIXELS
from core.formats.dlc import read_dlc
from core.formats.mediapipe import read_mediapipe
from core.formats.openpose import load_people
from core.motion import Motion, load_motion
from core.solver.pipeline import Capture, SolveOptions, solve
from core.sample import sample_capture

SCALE = max(1, int(os.environ.get("ER_FUZZ_SCALE", "1")))
"""ER_FUZZ_SCALE=N runs N times the CI budget with fresh random inputs (a deep run by hand); 1 in CI."""
READER_EXAMPLES = 150 * SCALE
"""Examples per reader (14 readers: about 5 s in all)."""
PIPELINE_EXAMPLES = 120 * SCALE
"""Examples per pipeline test (2-D and 3-D captures; ~30 ms a solve)."""
HANG_S = 20.0
"""An example that runs longer than this is a hang (inputs are tiny: real runs take milliseconds)."""

BUDGET = dict(deadline=None, derandomize=SCALE == 1, database=None, print_blob=False,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                     HealthCheck.function_scoped_fixture])


class Hang(BaseException):
    """Raised by the alarm: a BaseException, so no ``except Exception`` in the product can swallow it."""


@contextlib.contextmanager
def time_guard(what: str, seconds: float = HANG_S):
    """Fail (raise Hang) if the block runs longer than ``seconds``: a hang detector, not a speed test."""
    def on_alarm(signum, frame):
        raise Hang(f"{what} ran for more than {seconds} s on a tiny input: a hang")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def only_typed_errors(fn, *args, what: str = "reader", **kwargs):
    """``fn(*args)`` under the time guard: its result, or None when it raised a RetargetError.

    Any other exception propagates and fails the test (hypothesis then shrinks the input)."""
    with time_guard(what):
        try:
            return fn(*args, **kwargs)
        except RetargetError as e:
            assert str(e).strip(), "a typed error with an empty message"
            return None


# ------------------------------------------------------------------------------------------------ mutations
NASTY = (b"nan", b"NaN", b"inf", b"-inf", b"Infinity", b"1e300", b"-1e300", b"1e12", b"-1e12", b"9" * 400,
         b"", b"abc", b"-0", b"1e-320", b'"', b",", b"\t", b"\n", b"\x00", b"\xff\xfe", b"[", b"{", b"null",
         b"true", b"0", b"-1", b"1e309", b"0x10")
NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
FIELD = re.compile(rb"[^,\t\n\r]+")


@st.composite
def mutated(draw, data: bytes) -> bytes:
    """``data`` after 1-3 random mutations (or, sometimes, replaced by random bytes)."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.binary(max_size=200))
    out = bytearray(data)
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(("truncate", "flip", "insert", "number", "fields", "lines", "dup", "drop")))
        n = len(out)
        if op == "truncate":
            out = out[:draw(st.integers(0, n))]
        elif op == "flip" and n:
            for _ in range(draw(st.integers(1, 4))):
                i = draw(st.integers(0, n - 1))
                out[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "insert":
            i = draw(st.integers(0, n))
            out[i:i] = draw(st.one_of(st.binary(min_size=1, max_size=8), st.sampled_from(NASTY)))
        elif op == "number":
            nums = list(NUMBER.finditer(out))
            if nums:
                m = nums[draw(st.integers(0, len(nums) - 1))]
                out[m.start():m.end()] = draw(st.sampled_from(NASTY))
        elif op == "fields":
            fields = list(FIELD.finditer(out))
            if len(fields) > 1:
                i, j = sorted(draw(st.lists(st.integers(0, len(fields) - 1), min_size=2, max_size=2, unique=True)))
                a, b = fields[i], fields[j]
                out = out[:a.start()] + out[b.start():b.end()] + out[a.end():b.start()] + out[a.start():a.end()] \
                    + out[b.end():]
        else:
            lines = bytes(out).split(b"\n")
            if len(lines) > 1:
                i = draw(st.integers(0, len(lines) - 1))
                j = draw(st.integers(0, len(lines) - 1))
                if op == "lines":
                    lines[i], lines[j] = lines[j], lines[i]
                elif op == "dup":
                    lines.insert(j, lines[i])
                else:
                    del lines[i]
                out = bytearray(b"\n".join(lines))
    return bytes(out)


# ------------------------------------------------------------------------------------------------ valid files
@lru_cache(maxsize=None)
def small_take(seconds: float = 0.5, fps: float = 30.0, seed: int = 3, n_cameras: int = 2):
    """(cameras, tracks2d, truth3d) of a small synthetic take (cached: do not modify)."""
    cams, t2, t3, _ = sample_capture(seconds, fps, seed, n_cameras)
    return cams, t2, t3


def _people_json(rng, n_people: int = 2) -> dict:
    return {"version": 1.3, "people": [
        {"person_id": [-1], "pose_keypoints_2d": np.column_stack([rng.uniform(100, 1800, 25), rng.uniform(50, 1000, 25),
                                                                  rng.uniform(0.2, 1.0, 25)]).round(3).ravel().tolist()}
        for _ in range(n_people)]}


def _mediapipe_json(rng, frames: int = 4) -> list:
    return [{"frame": f, "landmarks": [{"x": float(x), "y": float(y), "z": 0.0, "visibility": float(v)}
                                       for x, y, v in rng.uniform(0.05, 0.95, (33, 3))]} for f in range(frames)]


def _dlc_csv(rng, frames: int = 4) -> str:
    parts = ["nose", "left_wrist", "right_wrist", "left_ankle", "right_ankle"]
    lines = ["scorer," + ",".join(["DLC_resnet50"] * 15),
             "bodyparts," + ",".join(p for p in parts for _ in range(3)),
             "coords," + ",".join(["x", "y", "likelihood"] * 5)]
    for f in range(frames):
        vals = np.column_stack([rng.uniform(0, 1900, 5), rng.uniform(0, 1000, 5), rng.uniform(0, 1, 5)]).ravel()
        lines.append(f"{f}," + ",".join(f"{v:.3f}" for v in vals))
    return "\n".join(lines) + "\n"


def _bonemap():
    """addon.retarget.bonemap (bpy-free) loaded as part of the extension package, with that package's errors."""
    pkg = "er_ext"
    if pkg not in sys.modules:
        spec = importlib.util.spec_from_file_location(pkg, str(ROOT / "__init__.py"),
                                                      submodule_search_locations=[str(ROOT)])
        mod = importlib.util.module_from_spec(spec)
        sys.modules[pkg] = mod
        spec.loader.exec_module(mod)
    return importlib.import_module(f"{pkg}.addon.retarget.bonemap"), importlib.import_module(f"{pkg}.core.errors")


@lru_cache(maxsize=None)
def small_motion() -> Motion:
    cams, t2, _ = small_take()
    return solve(Capture(cameras=list(cams), tracks2d=t2, fps=30.0), default_body(1.75))


def valid_files(folder: Path) -> dict:
    """name -> bytes of a valid file of each format."""
    cams, t2, t3 = small_take()
    rng = np.random.default_rng(7)
    write_calibration_toml(cams, folder / "cal.toml")
    for ext in ("yml", "xml", "json"):
        write_calibration_opencv(cams, folder / f"cal.{ext}")
    write_tracks2d_csv(Tracks2D(t2.cameras, t2.frames, np.round(t2.points, 2), np.round(t2.confidence, 2), 30.0),
                       folder / "t2.csv")
    t3r = Tracks3D(t3.frames, np.round(t3.points, 4), 30.0)
    write_tracks3d_csv(t3r, folder / "t3.csv")
    write_trc(t3r, folder / "t3.trc")
    save_body(default_body(1.75), folder / "body.json")
    small_motion().save(folder / "motion.json")
    bm, _ = _bonemap()
    mapping = {r: f"bone_{r}" for r in bm.ROLES}
    out = {name: (folder / name).read_bytes() for name in
           ("cal.toml", "cal.yml", "cal.xml", "cal.json", "t2.csv", "t3.csv", "t3.trc", "body.json", "motion.json")}
    out["bonemap.json"] = bm.mapping_to_json(mapping).encode()
    out["openpose.json"] = json.dumps(_people_json(rng)).encode()
    out["mediapipe.json"] = json.dumps(_mediapipe_json(rng)).encode()
    out["dlc.csv"] = _dlc_csv(rng).encode()
    return out


# ------------------------------------------------------------------------------------------------ result checks
def _check_tracks2d(t) -> None:
    assert isinstance(t, Tracks2D)
    assert t.frames.size >= 1 and np.all(np.diff(t.frames) > 0)
    p = t.points
    assert not np.isinf(p).any()
    assert np.all(np.isnan(p).all(-1) | np.isfinite(p).all(-1)), "a point with one coordinate missing"
    assert np.nanmax(np.abs(p), initial=0.0) <= MAX_PIXELS
    assert np.all(np.isfinite(t.confidence)) and t.confidence.min() >= 0 and t.confidence.max() <= 1


def _check_tracks3d(t) -> None:
    assert isinstance(t, Tracks3D)
    assert t.frames.size >= 1 and np.all(np.diff(t.frames) > 0)
    assert not np.isinf(t.points).any()
    assert np.nanmax(np.abs(t.points), initial=0.0) <= MAX_METRES
    assert t.fps is None or (np.isfinite(t.fps) and t.fps > 0)


def _check_cameras(cams) -> None:
    assert isinstance(cams, list) and all(isinstance(c, Camera) for c in cams)
    check_rig(cams)  # a reader never returns a rig that cannot triangulate


def _check_body(b) -> None:
    assert isinstance(b, Body)
    assert all(np.isfinite(v) and v > 0 for v in b.lengths.values()) and b.head_height > 0
    assert all(np.all(np.isfinite(v)) for v in b.offsets.values())


def _check_motion(m) -> None:
    assert isinstance(m, Motion)
    F = len(m.frames)
    assert F >= 1 and m.channels.shape == (F, 15) and m.effectors.shape == (F, 5, 3)
    for a in (m.channels, m.targets, m.effectors):
        assert np.all(np.isfinite(a))
    assert np.isfinite(m.fps) and m.fps > 0
    assert np.all(np.isfinite(m.spline(m.frames.astype(float))))


def _check_people(a) -> None:
    assert a.ndim == 3 and a.shape[-1] == 3 and np.all(np.isfinite(a))
    assert np.abs(a[..., :2]).max(initial=0.0) <= MAX_PIXELS


def _check_mapping(m) -> None:
    assert isinstance(m, dict) and all(isinstance(k, str) and isinstance(v, str) and v for k, v in m.items())


def _read_bonemap(path):
    bm, errors = _bonemap()
    try:
        return bm.load_mapping(path)
    except errors.RetargetError as e:  # the extension package's own copy of core.errors
        raise RetargetError(str(e)) from None


READERS = {
    # file name: (reader, check of what it returns)
    "cal.toml": (read_calibration, _check_cameras),
    "cal.yml": (read_calibration, _check_cameras),
    "cal.xml": (read_calibration, _check_cameras),
    "cal.json": (read_calibration, _check_cameras),
    "t2.csv": (lambda p: read_tracks2d_csv(p, ["cam_1", "cam_2"]), _check_tracks2d),
    "t3.csv": (read_tracks3d_csv, _check_tracks3d),
    "t3.trc": (read_trc, _check_tracks3d),
    "body.json": (load_body, _check_body),
    "motion.json": (load_motion, _check_motion),
    "bonemap.json": (_read_bonemap, _check_mapping),
    "openpose.json": (load_people, _check_people),
    "mediapipe.json": (lambda p: read_mediapipe({"cam_1": p}, (1920, 1080)), _check_tracks2d),
    "dlc.csv": (lambda p: read_dlc({"cam_1": p}), _check_tracks2d),
}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz_valid")
    return valid_files(folder)


def test_valid_files_read(files, tmp_path):
    """The unmutated files are accepted and pass the checks (else the fuzz below would test nothing)."""
    cams, _, _ = small_take()
    assert [c.name for c in cams] == ["cam_1", "cam_2"]
    for name, (reader, check) in READERS.items():
        p = tmp_path / name
        p.write_bytes(files[name])
        check(reader(p))


@pytest.mark.parametrize("name", sorted(READERS))
def test_reader_fuzz(files, name):
    reader, check = READERS[name]
    folder = Path(tempfile.mkdtemp(prefix="fuzz_"))
    path = folder / name

    @settings(max_examples=READER_EXAMPLES, **BUDGET)
    @given(data=mutated(files[name]))
    def run(data):
        path.write_bytes(data)
        out = only_typed_errors(reader, path, what=f"reading {name}")
        if out is not None:
            check(out)

    run()


def test_openpose_folders_fuzz(tmp_path):
    """read_tracks2d on two cameras' OpenPose folders with the calibration (multi-person selection
    runs: two people per file), one file mutated."""
    cams, _, _ = small_take()
    rng = np.random.default_rng(11)
    docs = {}
    for cam in ("cam_1", "cam_2"):
        (tmp_path / f"{cam}_json").mkdir()
        for f in range(3):
            p = tmp_path / f"{cam}_json" / f"{cam}.{f:04d}.json"
            p.write_text(json.dumps(_people_json(rng)))
            docs[p] = p.read_bytes()
    victim = sorted(docs)[2]
    check_ok = read_tracks2d(tmp_path, cameras=list(cams), layout="BODY_25")
    _check_tracks2d(check_ok)

    @settings(max_examples=READER_EXAMPLES, **BUDGET)
    @given(data=mutated(docs[victim]))
    def run(data):
        victim.write_bytes(data)
        out = only_typed_errors(read_tracks2d, tmp_path, cameras=list(cams), layout="BODY_25")
        if out is not None:
            _check_tracks2d(out)

    run()


# ------------------------------------------------------------------------------------------------ pipeline
CORRUPTIONS = ("nan_storm", "never_seen", "blind_camera", "short", "duplicate_camera", "same_place", "inf",
               "huge", "confidence", "far_frames", "reversed", "one_effector_one_camera", "spikes")


@st.composite
def corrupted_2d(draw):
    """(cameras, tracks2d) of a small take with 0-3 random corruptions."""
    seed = draw(st.integers(0, 3))
    seconds = draw(st.sampled_from((0.2, 0.5, 1.0)))
    cams, t2, _ = small_take(seconds, 30.0, seed, draw(st.sampled_from((2, 3))))
    cams = list(cams)
    pts, conf, frames = t2.points.copy(), t2.confidence.copy(), t2.frames.copy()
    names = list(t2.cameras)
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 16)))
    C, F = pts.shape[:2]
    for kind in draw(st.lists(st.sampled_from(CORRUPTIONS), max_size=3)):
        if kind == "nan_storm":
            m = rng.random(pts.shape[:3]) < draw(st.sampled_from((0.3, 0.7, 0.95, 1.0)))
            pts[m] = np.nan
            conf[m] = draw(st.sampled_from((0.0, 1.0)))
        elif kind == "never_seen":
            pts[:, :, draw(st.integers(0, 4))] = np.nan
        elif kind == "blind_camera":
            pts[draw(st.integers(0, C - 1))] = np.nan
        elif kind == "short":
            k = draw(st.integers(1, 6))
            pts, conf, frames = pts[:, :k], conf[:, :k], frames[:k]
        elif kind == "duplicate_camera":
            cams = cams + [cams[0]]
        elif kind == "same_place":
            c = cams[0]
            cams[1] = Camera(cams[1].name, c.size, c.K, c.dist, c.R, c.t)
        elif kind == "inf":
            pts.flat[draw(st.integers(0, pts.size - 1))] = draw(st.sampled_from((np.inf, -np.inf)))
        elif kind == "huge":
            pts.flat[draw(st.integers(0, pts.size - 1))] = draw(st.sampled_from((1e12, -1e300, 1e5, 3e3)))
        elif kind == "confidence":
            conf.flat[draw(st.integers(0, conf.size - 1))] = draw(st.sampled_from((np.nan, -0.5, 2.0, np.inf)))
        elif kind == "far_frames":
            frames = frames.copy()
            frames[frames.size // 2:] += draw(st.sampled_from((10 ** 6, 10 ** 12, 40)))
        elif kind == "reversed":
            frames = frames[::-1].copy()
        elif kind == "one_effector_one_camera":
            e = draw(st.integers(0, 4))
            pts[1:, :, e] = np.nan
        elif kind == "spikes":
            m = rng.random(pts.shape[:3]) < 0.2
            pts[m] += rng.normal(0, 300, (int(m.sum()), 2))
    return cams, names, frames, pts, conf


@st.composite
def corrupted_3d(draw):
    seed = draw(st.integers(0, 3))
    _, _, t3 = small_take(draw(st.sampled_from((0.2, 0.5, 1.0))), 30.0, seed, 2)
    pts, frames = t3.points.copy(), t3.frames.copy()
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 16)))
    for kind in draw(st.lists(st.sampled_from(("nan_storm", "never_seen", "short", "inf", "huge", "far_frames",
                                               "spikes", "constant", "flat")), max_size=3)):
        if kind == "nan_storm":
            pts[rng.random(pts.shape[:2]) < draw(st.sampled_from((0.3, 0.7, 0.95, 1.0)))] = np.nan
        elif kind == "never_seen":
            pts[:, draw(st.integers(0, 4))] = np.nan
        elif kind == "short":
            k = draw(st.integers(1, 6))
            pts, frames = pts[:k], frames[:k]
        elif kind == "inf":
            pts.flat[draw(st.integers(0, pts.size - 1))] = np.inf
        elif kind == "huge":
            pts.flat[draw(st.integers(0, pts.size - 1))] = draw(st.sampled_from((1e300, -1e12, 1e4)))
        elif kind == "far_frames":
            frames = frames.copy()
            frames[frames.size // 2:] += draw(st.sampled_from((10 ** 6, 10 ** 12, 40)))
        elif kind == "spikes":
            m = rng.random(pts.shape[:2]) < 0.2
            pts[m] += rng.normal(0, 2.0, (int(m.sum()), 3))
        elif kind == "constant":  # a statue: every frame the same pose
            pts[:] = pts[:1]
        elif kind == "flat":  # every effector on one point
            pts[:] = pts[:, :1]
    return frames, pts


options = st.builds(SolveOptions, error_bound=st.sampled_from((0.0005, 0.005, 0.5)),
                    filter_strength=st.sampled_from((0.0, 0.5, 1.0)), ik_every_frame=st.booleans(),
                    align=st.sampled_from(("auto", "keep", "estimate")))
bodies = st.sampled_from((1.75, 0.5, 3.0)).map(default_body)


def _solve_checked(build):
    """Build the capture and solve it under the guard; a returned Motion must be finite everywhere."""
    def run():
        capture, body, opts = build()
        return solve(capture, body, opts)

    m = only_typed_errors(run, what="core.solver.pipeline.solve")
    if m is not None:
        _check_motion(m)
        assert m.targets.shape == m.effectors.shape
        assert np.all(np.diff(m.frames) == 1)
    return m


@settings(max_examples=PIPELINE_EXAMPLES, **BUDGET)
@given(case=corrupted_2d(), opts=options, body=bodies)
def test_pipeline_fuzz_2d(case, opts, body):
    cams, names, frames, pts, conf = case
    _solve_checked(lambda: (Capture(cameras=cams, tracks2d=Tracks2D(tuple(names), frames, pts, conf, 30.0),
                                    fps=30.0), body, opts))


@settings(max_examples=PIPELINE_EXAMPLES, **BUDGET)
@given(case=corrupted_3d(), opts=options, body=bodies)
def test_pipeline_fuzz_3d(case, opts, body):
    frames, pts = case
    _solve_checked(lambda: (Capture(tracks3d=Tracks3D(frames, pts, 30.0), fps=30.0), body, opts))


def test_pipeline_clean_take_solves():
    """The uncorrupted small takes solve (so the fuzz above does not pass by rejecting everything)."""
    for seed in range(2):
        cams, t2, t3 = small_take(1.0, 30.0, seed, 2)
        for cap in (Capture(cameras=list(cams), tracks2d=t2, fps=30.0), Capture(tracks3d=t3, fps=30.0)):
            m = solve(cap, default_body(1.75))
            _check_motion(m)
            assert m.channels.shape == (t3.frames.size, 15)
            assert np.nanmax(np.linalg.norm(m.effectors - m.targets, axis=-1)) < 0.1
            # the targets, back in the capture's world, are on the true motion (measured: 0.5-5 mm median)
            off = np.linalg.norm(m.to_capture_world(m.targets) - t3.points, axis=-1)
            assert np.median(off) < 0.01 and off.max() < 0.04
