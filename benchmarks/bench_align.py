# SPDX-License-Identifier: GPL-3.0-or-later
"""Up and floor on captures built like real ones (tests/align_cases.py), before and after, in one run.

    .venv/bin/python benchmarks/bench_align.py              # 5 seeds per case (about 3 minutes)
    .venv/bin/python benchmarks/bench_align.py --seeds 2

"before" is core/align.py as of commit 3c3a43e (up from the body and the feet only, no cameras), read with
``git show`` and run on the same triangulated points; "after" is the current ``align(points, cameras=...)``
in auto mode. Up error: angle between the chosen up and the truth, degrees (median / largest over the seeds).
Floor: height of the true floor under the actor in the aligned frame, cm (largest magnitude). Bound: the
reported ~95 % bound of the estimate (median). Both use the pipeline's foot-height ratio (1.75 m body).
The last rows: the seated 4-camera take with other camera roll ranges, and the real Pose2Sim capture
(no truth: the angle of the estimate from its calibration's +Z, which its README says is up).
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import align_cases as ac  # noqa: E402

from core.solver.align import align  # noqa: E402
from core.body import default_body, standing_foot_height  # noqa: E402

BEFORE = "3c3a43e"


def before_module():
    """core/align.py of commit BEFORE as a module of the core package (None when git cannot show it)."""
    r = subprocess.run(["git", "show", f"{BEFORE}:core/align.py"], cwd=ROOT, capture_output=True, text=True)
    if r.returncode:
        return None
    spec = importlib.util.spec_from_loader("core.align_before", loader=None)
    mod = importlib.util.module_from_spec(spec)
    mod.__package__ = "core"
    sys.modules[spec.name] = mod
    exec(compile(r.stdout, f"{BEFORE}:core/align.py", "exec"), mod.__dict__)
    return mod


def run_case(name, seeds, old, ratio, roll_deg=3.0):
    rows = {"b_up": [], "b_fl": [], "a_up": [], "a_fl": [], "bound": [], "src": set()}
    for s in seeds:
        c = ac.build(name, s, roll_deg=roll_deg)
        if old is not None:
            b = old.align(c.points, foot_height_ratio=ratio)
            rows["b_up"].append(ac.up_error_deg(b, c))
            rows["b_fl"].append(100 * ac.floor_error_m(b, c))
        a = align(c.points, foot_height_ratio=ratio, cameras=c.cameras)
        rows["a_up"].append(ac.up_error_deg(a, c))
        rows["a_fl"].append(100 * ac.floor_error_m(a, c))
        rows["bound"].append(a.up_bound_deg)
        rows["src"].add(a.up_source)
    return rows


def fmt(v, spec):
    return "n/a" if not v else spec.format(np.median(v), np.max(np.abs(v)))


def pose2sim_row(ratio):
    """(angle of the estimate from +Z, bound, source) on the real 4-camera capture, or None without the data."""
    root = ROOT.parent / "shared" / "data" / "multiview" / "pose2sim_balancing"
    if not root.exists():
        return None
    from test_triangulate import _load_pose2sim

    from core.data import Tracks2D
    from core.solver.triangulate import triangulate

    cams, uv, conf = _load_pose2sim(root)
    idx = [18, 9, 10, 15, 16]
    tr = Tracks2D(tuple(c.name for c in cams), np.arange(uv.shape[1]), uv[:, :, idx], conf[:, :, idx], fps=60.0)
    a = align(triangulate(cams, tr).points, foot_height_ratio=ratio, cameras=cams)
    return math.degrees(math.acos(np.clip(a.up_estimate[2], -1, 1))), a.up_bound_deg, f"{a.mode}: {a.up_source}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    seeds = range(args.seeds)
    old = before_module()
    body = default_body(1.75)
    ratio = standing_foot_height(body) / body.head_height
    print(f"seeds {list(seeds)}; before = core/align.py at {BEFORE}" + ("" if old else " (not available)"))
    head = (f"| {'case':34s} | up before (med / max) | up after (med / max) | floor before cm | floor after cm "
            f"| bound after | chosen |")
    print(head)
    print("|" + "|".join("-" * (len(h)) for h in head.split("|")[1:-1]) + "|")
    todo = [(n, 3.0) for n in ac.CASES] + [("seated 4 cameras", 1.0), ("seated 4 cameras", 5.0)]
    for name, roll in todo:
        r = run_case(name, seeds, old, ratio, roll)
        label = name if roll == 3.0 or "4 cameras" not in name else f"{name} (rolls +-{roll:g} deg)"
        if "4 cameras" in name and roll == 3.0:
            label += " (rolls +-3 deg)"
        print(f"| {label:34s} | {fmt(r['b_up'], '{:5.2f} / {:5.2f}'):21s} | {fmt(r['a_up'], '{:5.2f} / {:5.2f}'):20s} "
              f"| {fmt(r['b_fl'], '{:+.1f} / {:.1f}'):15s} | {fmt(r['a_fl'], '{:+.1f} / {:.1f}'):14s} "
              f"| {np.median(r['bound']):11.1f} | {', '.join(sorted(r['src']))} |")
    p = pose2sim_row(ratio)
    if p is not None:
        print(f"| {'Pose2Sim balancing (real, no truth)':34s} | {'':21s} | estimate {p[0]:.1f} from +Z{'':1s} "
              f"| {'':15s} | {'':14s} | {p[1]:11.1f} | {p[2]} |")


if __name__ == "__main__":
    main()
