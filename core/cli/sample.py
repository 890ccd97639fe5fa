# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m core sample``: write a synthetic capture (calibration, 2-D tracks, 3-D truth) to test a setup."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sample", help="write a synthetic capture (calibration.toml, tracks2d.csv, truth3d.csv)",
                       description="Generate a procedural actor (idle, steps, wave, reach, kick), seen by a "
                                   "calibrated rig with 1 px noise, 2 %% outliers, 3 %% dropouts and three "
                                   "0.3 s gaps in one camera; writes the files the solver reads, plus the truth.")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write into (created if needed)")
    p.add_argument("--seconds", type=float, default=8.0, help="duration in seconds (default 8)")
    p.add_argument("--fps", type=float, default=60.0, help="frame rate (default 60)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0): the same seed, the same files")
    p.add_argument("--cameras", type=int, default=2, help="number of cameras, >= 2 (default 2)")
    p.add_argument("--debug", action="store_true", help="print a traceback on unexpected errors")
    p.set_defaults(func=run_sample)


def run_sample(args) -> int:
    from ..errors import InputError
    from ..sample import write_sample

    if args.seconds <= 0 or args.fps <= 0:
        raise InputError(f"--seconds and --fps must be positive, got {args.seconds} and {args.fps}")
    if args.seed < 0:
        raise InputError(f"--seed must be >= 0, got {args.seed}")
    if args.cameras < 2:
        raise InputError(f"--cameras must be at least 2, got {args.cameras}")
    paths = write_sample(args.out, seconds=args.seconds, fps=args.fps, seed=args.seed, n_cameras=args.cameras)
    for key, path in paths.items():
        print(f"{key}: {path}")
    return 0
