# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m core solve`` and ``python -m core body``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("solve", help="solve a capture into the 15 joint channels (MOTION.json, optional BVH)",
                       description="Triangulate, filter, scale, constrain, fit and solve the IK of a capture.")
    src = p.add_argument_group("capture (calibration + 2-D tracks, or 3-D tracks)")
    src.add_argument("--calibration", metavar="CAL", help="calibration: anipose/Pose2Sim TOML or OpenCV YAML/XML")
    src.add_argument("--tracks2d", metavar="TRACKS", nargs="+",
                     help="2-D tracks: a CSV file, or OpenPose JSON folders (one per camera)")
    src.add_argument("--tracks3d", metavar="TRACKS", help="3-D tracks: CSV (HeadX..RightFootZ) or OpenSim TRC")
    p.add_argument("--fps", type=float, help="frame rate when the input has none")
    who = p.add_mutually_exclusive_group()
    who.add_argument("--body", metavar="BODY.json", help="the character's body (docs/formats.md)")
    who.add_argument("--height", type=float, default=1.75, help="character height in metres (default body)")
    p.add_argument("--out", required=True, metavar="MOTION.json", help="where to write the solved motion")
    p.add_argument("--bvh", metavar="OUT.bvh", help="also write the solved 15-DOF skeleton as BVH")
    p.add_argument("--error-bound", type=float, default=0.005, metavar="M",
                   help="keyframe density: fit error bound in metres (default 0.005)")
    p.add_argument("--filter-strength", type=float, default=0.5, help="robust weighting strength 0..1")
    p.add_argument("--ik-every-frame", action="store_true", help="solve the IK at every frame")
    p.add_argument("--reach-tolerance", type=float, default=0.15,
                   help="fraction of limb length a target may lie past reach before it is dropped")
    p.add_argument("--align", choices=("auto", "keep", "estimate"), default="auto",
                   help="world alignment: keep the calibration's world, estimate it, or decide (auto)")
    p.add_argument("--up", type=float, nargs=3, metavar=("X", "Y", "Z"), help="override: the up direction")
    p.add_argument("--no-scale", action="store_true", help="do not scale by the ratio of head heights")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--debug", action="store_true", help="print a traceback on unexpected errors")
    p.set_defaults(func=run_solve)

    b = sub.add_parser("body", help="write a default body JSON for a standing height")
    b.add_argument("--height", type=float, required=True, help="standing height, metres")
    b.add_argument("--out", required=True, metavar="BODY.json")
    b.set_defaults(func=run_body)


def _body(args):
    from ..body import default_body, load_body

    return load_body(args.body) if args.body else default_body(args.height)


def run_solve(args) -> int:
    from . import progress_printer
    from ..solve.pipeline import SolveOptions, load_capture, solve

    if args.tracks3d is None and (args.calibration is None or args.tracks2d is None):
        raise InputError("give --calibration CAL --tracks2d TRACKS, or --tracks3d TRACKS")
    t2 = None
    if args.tracks2d:
        t2 = args.tracks2d[0] if len(args.tracks2d) == 1 else args.tracks2d
    body = _body(args)
    cap = load_capture(args.calibration, t2, args.tracks3d, fps=args.fps)
    opts = SolveOptions(fps=args.fps, error_bound=args.error_bound, filter_strength=args.filter_strength,
                        ik_every_frame=args.ik_every_frame, reach_tolerance=args.reach_tolerance,
                        align=args.align, up=tuple(args.up) if args.up else None,
                        scale_mode="none" if args.no_scale else "head_height")
    motion = solve(cap, body, opts, progress=None if args.quiet else progress_printer("solve"))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    motion.save(out)
    if args.bvh:
        from ..formats.bvh_export import write_bvh

        write_bvh(args.bvh, motion.channels, motion.body, motion.fps, frame_start=motion.frame_start)
    if not args.quiet:
        print(summary(motion, out), file=sys.stdout)
    return 0


def summary(motion, out) -> str:
    import numpy as np

    d = motion.diagnostics
    removed = np.asarray(d.get("removed", np.zeros((0, 5))))
    clamped = np.asarray(d.get("clamped", np.zeros((0, 4))))
    err = np.asarray(d.get("effector_error_m", np.zeros((0, 5))))
    secs = len(motion.frames) / motion.fps
    lines = [
        f"wrote {out}",
        f"  frames {len(motion.frames)} at {motion.fps:g} fps ({secs:.1f} s), keys {len(motion.keyframes)} "
        f"({len(motion.keyframes) / max(secs, 1e-9):.1f} per second)",
        f"  scale: actor head height {motion.info['scale']['actor_head_height']:.3f} m / character "
        f"{motion.info['scale']['character_head_height']:.3f} m = {motion.info['scale']['factor']:.3f}",
        f"  samples removed: {int((removed > 1).sum())} of {removed.size}; "
        f"frames with an IK clamp: {int((clamped != 0).any(axis=1).sum()) if clamped.size else 0}",
        f"  effector distance to target: median {np.nanmedian(err) * 1000:.1f} mm, max {np.nanmax(err) * 1000:.1f} mm"
        if err.size else "",
        f"  timings (s): " + ", ".join(f"{k} {v:.3f}" for k, v in motion.info.get("timings_s", {}).items()),
    ]
    return "\n".join(x for x in lines if x)


def run_body(args) -> int:
    from ..body import default_body, save_body

    save_body(default_body(args.height), args.out)
    print(f"wrote {args.out}")
    return 0
