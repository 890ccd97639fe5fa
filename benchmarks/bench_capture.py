# SPDX-License-Identifier: GPL-3.0-or-later
"""Capture front-end benchmark: calibration on OpenCV's stereo chessboard pairs against OpenCV's own results,
marker tracking speed at 1080p, detection rate and 2-D error on rendered video.

Run: ``.venv/bin/python benchmarks/bench_capture.py [--frames 60]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core.capture.boards import Board  # noqa: E402
from core.capture.calibrate import calibrate  # noqa: E402
from core.capture.markers import MarkerSet, render_markers, write_marker_video  # noqa: E402
from core.sample import fit_rig, make_motion  # noqa: E402
from core.capture.track import detect_markers, make_detector, track_videos  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "stereo" / "opencv_chessboard"
REF_BASELINE_MM = 83.6


def bench_calibration() -> None:
    import cv2

    if not DATA.exists():
        print(f"calibration: skipped ({DATA} absent)")
        return
    fs = cv2.FileStorage(str(DATA / "left_intrinsics.yml"), cv2.FILE_STORAGE_READ)
    K_ref = fs.getNode("camera_matrix").mat()
    rms_ref = fs.getNode("avg_reprojection_error").real()
    fs.release()
    t0 = time.perf_counter()
    res = calibrate({"left": str(DATA / "left*.jpg"), "right": str(DATA / "right*.jpg")},
                    Board("chessboard", 9, 6, 0.025))
    dt = time.perf_counter() - t0
    rep = res.report
    K = res.cameras[0].K
    print("== calibration: OpenCV stereo chessboard (13 pairs, 640x480, 9x6, 25 mm)")
    print(f"  left RMS (intrinsics)  {rep['cameras']['left']['intrinsic_rms_px']:.3f} px   OpenCV sample: "
          f"{rms_ref:.3f} px")
    print(f"  right RMS (intrinsics) {rep['cameras']['right']['intrinsic_rms_px']:.3f} px")
    print(f"  rig RMS left / right   {rep['cameras']['left']['rms_px']:.3f} / {rep['cameras']['right']['rms_px']:.3f} px"
          f"   stereo RMS {rep['extrinsics']['rms_px']:.3f} px")
    print(f"  left fx fy cx cy       {K[0, 0]:.1f} {K[1, 1]:.1f} {K[0, 2]:.1f} {K[1, 2]:.1f}   OpenCV: "
          f"{K_ref[0, 0]:.1f} {K_ref[1, 1]:.1f} {K_ref[0, 2]:.1f} {K_ref[1, 2]:.1f}")
    print(f"  baseline               {rep['baseline_m'] * 1000:.2f} mm   OpenCV sample: ~{REF_BASELINE_MM} mm")
    m = rep["metric_check"]
    print(f"  metric check           {m['mean_mm']:.2f} mm mean neighbour distance (25 mm), RMS error "
          f"{m['rms_error_mm']:.2f} mm over {m['n_pairs']} pairs")
    print(f"  time                   {dt:.2f} s (detection + intrinsics + stereo + report)")


def bench_tracking_speed(n_frames: int) -> None:
    truth = make_motion(max(1.0, n_frames / 60.0), 60.0, seed=3)
    cams, _ = fit_rig(truth, size=(1920, 1080), seed=None)
    cam = cams[0]
    ms = MarkerSet()
    frames = [render_markers(cam, truth.points[i % truth.frames.size], ms, side_m=0.08) for i in range(n_frames)]
    det = make_detector(ms)
    t0 = time.perf_counter()
    seen = 0
    for f in frames:
        pts, _, _ = detect_markers(f, ms, det)
        seen += int(np.isfinite(pts[:, 0]).sum())
    dt = time.perf_counter() - t0
    print("== tracking speed: 1920x1080 BGR frames, five 8 cm markers ~4 m away, one core")
    print(f"  {n_frames / dt:.1f} frames per second per camera ({1000 * dt / n_frames:.1f} ms per frame, detection "
          f"only, no video decoding); markers found {seen}/{5 * n_frames}")


def bench_rendered_video(size, side_m: float, label: str) -> None:
    truth = make_motion(2.0, 30.0, seed=2)
    cams, _ = fit_rig(truth, size=size, seed=None)
    with tempfile.TemporaryDirectory() as tmp:
        videos = {}
        for i, c in enumerate(cams):
            videos[c.name] = Path(tmp) / f"{c.name}.avi"
            write_marker_video(videos[c.name], c, truth.points, 30.0, side_m=side_m, seed=i)
        t0 = time.perf_counter()
        tracks = track_videos(videos)
        dt = time.perf_counter() - t0
    true2d = np.stack([c.project(truth.points) for c in cams])
    err = np.linalg.norm(tracks.points - true2d, axis=-1)
    rate = np.isfinite(err).mean()
    from core.solver.triangulate import triangulate

    tri = triangulate(cams, tracks)
    e3 = np.linalg.norm(tri.points - truth.points, axis=-1) * 1000
    n = 2 * truth.frames.size
    print(f"== rendered video ({label}): 2 cameras x {truth.frames.size} frames, MJPG, blur 0.6 px, noise 2")
    print(f"  detection rate {100 * rate:.1f} %, 2-D error median {np.nanmedian(err):.3f} px, 95th "
          f"{np.nanpercentile(err, 95):.3f} px, max {np.nanmax(err):.3f} px")
    print(f"  triangulated with the true cameras: median {np.nanmedian(e3):.1f} mm, 95th {np.nanpercentile(e3, 95):.1f} mm")
    print(f"  tracking incl. decoding: {n / dt:.1f} frames per second")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=60, help="1080p frames for the speed test (default 60)")
    args = ap.parse_args()
    bench_calibration()
    bench_tracking_speed(args.frames)
    bench_rendered_video((960, 540), 0.16, "960x540, 16 cm markers")
    bench_rendered_video((1920, 1080), 0.08, "1920x1080, 8 cm markers")
    return 0


if __name__ == "__main__":
    sys.exit(main())
