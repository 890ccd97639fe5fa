# SPDX-License-Identifier: GPL-3.0-or-later
"""Core benchmark: accuracy on real mocap projected through a synthetic stereo rig, against two baselines
measured in the same run, and throughput / peak memory on a synthetic one-hour 60 fps take.

    .venv/bin/python benchmarks/bench_core.py            # everything (about 2-4 minutes)
    .venv/bin/python benchmarks/bench_core.py --quick    # 10-minute throughput take instead of one hour

Accuracy: the CMU clips in ../shared/data/mocap/cmu give the true effectors (core.formats.bvh.mocap_effectors);
core.sample.mocap_stereo_capture projects them through a 1920x1080 rig ~4 m away with a 1.2 m baseline and mild
distortion, adds 1 px noise, 2 % +-40 px outliers, 3 % dropouts and 0.3 s gaps in one camera. Errors are in mm in
the capture's world, over every frame where the truth exists. Acceleration error: RMS of the difference of second
differences (m/s^2). "final effectors" are forward kinematics of the solved channels for the default 1.75 m body,
scaled back by the head-height ratio: they include the model's limits (no trunk rotation, the paper's joint
limits), so they measure the whole product, not only the filter.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from baselines import common_practice, plain_dlt  # noqa: E402

from core.body import default_body  # noqa: E402
from core.solver.pipeline import Capture, SolveOptions, solve  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "mocap" / "cmu"
CLIPS = ("131_01", "131_03", "01_01")


def errors_mm(est: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    d = np.linalg.norm(est - truth, axis=-1)
    d = d[np.isfinite(d)]
    return float(np.sqrt(np.mean(d ** 2)) * 1000), float(np.percentile(d, 95) * 1000)


def accel_error(est: np.ndarray, truth: np.ndarray, fps: float) -> float:
    a = np.diff(est, 2, axis=0) * fps * fps
    b = np.diff(truth, 2, axis=0) * fps * fps
    d = np.linalg.norm(a - b, axis=-1)
    return float(np.sqrt(np.nanmean(d ** 2)))


def accuracy() -> list[dict]:
    from core.sample import mocap_stereo_capture

    rows = []
    for clip in CLIPS:
        path = DATA / f"{clip}.bvh"
        if not path.exists():
            print(f"skip {clip}: {path} not present")
            continue
        cams, t2, truth = mocap_stereo_capture(path, seed=0)
        fps = truth.fps
        secs = len(truth.frames) / fps
        # the pipeline
        t0 = time.perf_counter()
        motion = solve(Capture(cameras=cams, tracks2d=t2, fps=fps), default_body(1.75), SolveOptions())
        t_solve = time.perf_counter() - t0
        idx = np.searchsorted(motion.frames, truth.frames)
        tgt = motion.to_capture_world(motion.targets[idx])
        eff = motion.to_capture_world(motion.effectors[idx])
        # baselines
        dlt = plain_dlt(cams, t2)
        i2 = np.searchsorted(t2.frames, truth.frames)
        dlt = dlt[np.clip(i2, 0, len(t2.frames) - 1)]
        dlt[t2.frames[np.clip(i2, 0, len(t2.frames) - 1)] != truth.frames] = np.nan
        butter = common_practice(dlt, fps)
        T = truth.points
        for name, est, keys in (("plain DLT", dlt, len(truth.frames)),
                                ("Hampel+interp+Butterworth", butter, len(truth.frames)),
                                ("pipeline targets", tgt, len(motion.keyframes)),
                                ("pipeline final effectors", eff, len(motion.keyframes))):
            rms, p95 = errors_mm(est, T)
            rows.append({"clip": clip, "method": name, "rms_mm": rms, "p95_mm": p95,
                         "accel_ms2": accel_error(est, T, fps), "keys_per_s": keys / secs,
                         "solve_s": t_solve if name.startswith("pipeline") else None})
    return rows


def throughput(seconds: float) -> dict:
    """Run the one-long-take measurement in a fresh process so that peak RSS is the pipeline's own."""
    code = f"""
import json, resource, sys, time
sys.path.insert(0, {str(ROOT)!r})
import numpy as np
from core.body import default_body
from core.solver.pipeline import Capture, SolveOptions, solve
from core.sample import make_motion, project_capture, fit_rig
t0 = time.perf_counter()
truth = make_motion({seconds}, 60.0, seed=1)
cams, _ = fit_rig(truth)
t2, _ = project_capture(cams, truth, seed=1)
gen = time.perf_counter() - t0
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
m = solve(Capture(cameras=cams, tracks2d=t2, fps=60.0), default_body(1.75), SolveOptions())
total = time.perf_counter() - t0
print(json.dumps({{"frames": int(len(m.frames)), "generate_s": gen, "total_s": total,
                  "stages_s": m.info["timings_s"], "keys": int(len(m.keyframes)),
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "rss_before_solve_mb": rss0 / 1024}}))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(r.stderr)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="10-minute throughput take instead of one hour")
    args = ap.parse_args()

    print("== accuracy on CMU mocap through a synthetic stereo rig (same run, same noise)")
    rows = accuracy()
    print(f"{'clip':8} {'method':28} {'RMS mm':>8} {'p95 mm':>8} {'accel m/s2':>10} {'keys/s':>7}")
    for r in rows:
        print(f"{r['clip']:8} {r['method']:28} {r['rms_mm']:8.1f} {r['p95_mm']:8.1f} {r['accel_ms2']:10.2f} "
              f"{r['keys_per_s']:7.1f}")
    for clip in CLIPS:
        b = [r for r in rows if r["clip"] == clip and r["method"].startswith("Hampel")]
        p = [r for r in rows if r["clip"] == clip and r["method"] == "pipeline targets"]
        if b and p:
            print(f"{clip}: targets RMS / Butterworth RMS = {p[0]['rms_mm'] / b[0]['rms_mm']:.2f} (aim <= 0.5)")

    seconds = 600.0 if args.quick else 3600.0
    print(f"\n== throughput: synthetic {seconds / 60:.0f}-minute take at 60 fps, 2 cameras")
    t = throughput(seconds)
    secs = t["frames"] / 60.0
    print(f"frames {t['frames']}, keys {t['keys']}, generating the capture took {t['generate_s']:.1f} s (not counted)")
    for k, v in t["stages_s"].items():
        print(f"  {k:14} {v:8.2f} s  {t['frames'] / max(v, 1e-9):12.0f} frames/s")
    print(f"  {'whole core':14} {t['total_s']:8.2f} s  {t['frames'] / t['total_s']:12.0f} frames/s  "
          f"= {secs / t['total_s']:.0f}x real time (aim >= 300x)")
    print(f"peak memory (RSS of the process) {t['peak_rss_mb']:.0f} MB, of which {t['rss_before_solve_mb']:.0f} MB "
          f"before the solve (input capture) (aim < 1500 MB)")


if __name__ == "__main__":
    main()
