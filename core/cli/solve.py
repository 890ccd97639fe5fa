# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m core solve`` and ``python -m core body``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import InputError, option_ref


def register(sub: argparse._SubParsersAction) -> None:
    from ..body import DEFAULT_HEIGHT_M
    from ..formats.registry import help_text
    from .options import add_option_arguments

    p = sub.add_parser("solve", help="solve a capture into the 15 joint channels (MOTION.json, optional BVH)",
                       description="Triangulate, filter, scale, constrain, fit and solve the IK of a capture.")
    src = p.add_argument_group("capture (calibration + 2-D tracks, or 3-D tracks)")
    src.add_argument("--calibration", metavar="CAL", help=f"calibration: {help_text('calibration')}")
    src.add_argument("--tracks2d", metavar="TRACKS", nargs="+",
                     help=f"2-D tracks (one path, or one per camera): {help_text('tracks2d')}")
    src.add_argument("--tracks3d", metavar="TRACKS", help=f"3-D tracks: {help_text('tracks3d')}")
    src.add_argument("--bodyparts", metavar="MAP",
                     help="DeepLabCut: the body part(s) of each effector, a JSON file {effector: part or [parts]} or "
                          "'Head=nose,LeftHand=left_wrist' (default: common DLC / COCO names, docs/formats.md)")
    opt = p.add_argument_group("solve options (core.solver.options.SolveOptions)")
    add_option_arguments(opt)
    who = p.add_mutually_exclusive_group()
    who.add_argument("--body", metavar="BODY.json", help="the character's body (docs/formats.md)")
    who.add_argument("--height", type=float, default=DEFAULT_HEIGHT_M,
                     help=f"character height in metres (default body; default {DEFAULT_HEIGHT_M:g})")
    p.add_argument("--out", required=True, metavar="MOTION.json", help="where to write the solved motion")
    p.add_argument("--bvh", metavar="OUT.bvh", help="also write the solved 15-DOF skeleton as BVH")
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


def solve_options(args):
    """The SolveOptions of the command line (the options not given keep their defaults)."""
    from ..solver.options import SolveOptions
    from .options import option_values

    return SolveOptions.from_mapping(option_values(args))


def run_solve(args) -> int:
    from ..formats.registry import load_capture
    from ..solver.pipeline import solve
    from .common import progress_printer

    if args.tracks3d is None and (args.calibration is None or args.tracks2d is None):
        raise InputError(f"give {option_ref('calibration')} CAL {option_ref('tracks2d')} TRACKS, or "
                         f"{option_ref('tracks3d')} TRACKS")
    t2 = None
    if args.tracks2d:
        t2 = args.tracks2d[0] if len(args.tracks2d) == 1 else args.tracks2d
    opts = solve_options(args)
    body = _body(args)
    cap = load_capture(args.calibration, t2, args.tracks3d, bodyparts=args.bodyparts)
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
    unused = motion.info.get("fps_option_unused")
    lines = [
        f"wrote {out}",
        f"  frames {len(motion.frames)} at {motion.fps:g} fps ({secs:.1f} s), keys {len(motion.keyframes)} "
        f"({len(motion.keyframes) / max(secs, 1e-9):.1f} per second)",
        f"  frame rate from the input (--fps {unused:g} not used: the input has its own)" if unused else "",
        f"  scale: actor head height {motion.info['scale']['actor_head_height']:.3f} m / character "
        f"{motion.info['scale']['character_head_height']:.3f} m = {motion.info['scale']['factor']:.3f}",
        f"  samples removed: {int((removed > 1).sum())} of {removed.size}; "
        f"frames with an IK clamp: {int((clamped != 0).any(axis=1).sum()) if clamped.size else 0}",
        f"  effector distance to target: median {np.nanmedian(err) * 1000:.1f} mm, max {np.nanmax(err) * 1000:.1f} mm"
        if err.size else "",
        "  timings (s): " + ", ".join(f"{k} {v:.3f}" for k, v in motion.info.get("timings_s", {}).items()),
    ]
    return "\n".join(x for x in lines if x)


def run_body(args) -> int:
    from ..body import default_body, save_body

    save_body(default_body(args.height), args.out)
    print(f"wrote {args.out}")
    return 0
