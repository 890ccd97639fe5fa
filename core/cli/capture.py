# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m core calibrate | track | markers``: the capture front end on the command line (docs/capture.md)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="calibrate cameras from images or videos of a chessboard or ChArUco board",
                       description="Detect the board in every camera's images (a folder, a quoted glob pattern "
                                   "such as 'shots/left*.jpg', or a video), calibrate the intrinsics, then the "
                                   "extrinsics (stereoCalibrate for two cameras, bundle adjustment for more), and "
                                   "write the calibration TOML the solver reads, with a report.")
    p.add_argument("--camera", nargs=2, action="append", metavar=("NAME", "PATH"), required=True,
                   help="a camera: its name and its images (folder or glob pattern) or video; repeat per camera")
    p.add_argument("--board", choices=("chessboard", "charuco"), required=True)
    p.add_argument("--cols", type=int, required=True,
                   help="chessboard: inner corners per row; ChArUco: squares along x")
    p.add_argument("--rows", type=int, required=True,
                   help="chessboard: inner corners per column; ChArUco: squares along y")
    p.add_argument("--square-mm", type=float, required=True, help="side of one square in millimetres")
    p.add_argument("--marker-mm", type=float, help="ChArUco: side of the markers in millimetres")
    p.add_argument("--dictionary", default="DICT_5X5_100", help="ChArUco: ArUco dictionary (default DICT_5X5_100)")
    p.add_argument("--legacy", action="store_true", help="ChArUco: board made with OpenCV < 4.6 (legacy layout)")
    p.add_argument("--every", type=int, default=1, help="use every N-th image / video frame (default 1)")
    p.add_argument("--origin", choices=("board", "camera"), default="board",
                   help="world frame: the board in --origin-frame (floor = board, Z up; default) or the first camera")
    p.add_argument("--origin-frame", type=int, help="frame number (video) or image number of the board that "
                                                    "defines the world (default: the one seen by most cameras)")
    p.add_argument("--fixed-intrinsics", metavar="FILE", help="calibration file whose K and distortion are kept "
                                                              "for the cameras it names")
    p.add_argument("--shared-intrinsics", action="store_true", help="one set of intrinsics for all cameras")
    p.add_argument("--fix-k3", action="store_true", help="fit k1, k2, p1, p2 only (few images, narrow lens)")
    p.add_argument("--max-image-error", type=float, metavar="PX",
                   help="drop images whose RMS reprojection error is above PX pixels and calibrate again")
    p.add_argument("--out", required=True, metavar="CAL.toml", help="calibration TOML to write")
    p.add_argument("--yaml", metavar="CAL.yml", help="also write the OpenCV stereo YAML (two cameras)")
    p.add_argument("--report", metavar="REPORT.json", help="write the report as JSON")
    p.add_argument("--debug", action="store_true", help="print a traceback on unexpected errors")
    p.set_defaults(func=run_calibrate)

    p = sub.add_parser("track", help="track the five ArUco effector markers in one video per camera",
                       description="Detect the markers (defaults: DICT_4X4_50 ids 0..4 = Head, LeftHand, "
                                   "RightHand, LeftFoot, RightFoot) in every frame and write the 2-D tracks CSV.")
    p.add_argument("--camera", nargs=2, action="append", metavar=("NAME", "VIDEO"), required=True,
                   help="a camera name (as in the calibration) and its video; repeat per camera")
    p.add_argument("--calibration", metavar="CAL.toml", help="check camera names and image sizes against it")
    p.add_argument("--out", required=True, metavar="TRACKS2D.csv")
    p.add_argument("--ids", help="marker ids: '0,1,2,3,4' in effector order, or 'Head=7,LeftFoot=9'")
    p.add_argument("--dictionary", default=None, help="marker dictionary (default DICT_4X4_50)")
    p.add_argument("--every", type=int, default=1, help="track every N-th frame (default 1)")
    p.add_argument("--fps", type=float, help="frame rate when the video does not say")
    p.add_argument("--sync", action="store_true", help="estimate the time offset between cameras and apply it")
    p.add_argument("--max-lag", type=int, help="--sync: largest offset searched, frames")
    p.add_argument("--debug", action="store_true", help="print a traceback on unexpected errors")
    p.set_defaults(func=run_track)

    p = sub.add_parser("markers", help="write a printable sheet of the five effector markers",
                       description="A page with the five ArUco markers, labelled, and a scale bar to check the print.")
    p.add_argument("--out", required=True, metavar="SHEET.png")
    p.add_argument("--size-mm", type=float, default=80.0, help="printed marker side in millimetres (default 80)")
    p.add_argument("--dpi", type=float, default=300.0, help="dots per inch (default 300)")
    p.add_argument("--ids", help="marker ids: '0,1,2,3,4' in effector order, or 'Head=7,LeftFoot=9'")
    p.add_argument("--dictionary", default=None, help="marker dictionary (default DICT_4X4_50)")
    p.add_argument("--debug", action="store_true", help="print a traceback on unexpected errors")
    p.set_defaults(func=run_markers)


def _cameras(pairs) -> dict:
    from ..errors import InputError

    out = {}
    for name, path in pairs:
        if name in out:
            raise InputError(f"camera '{name}' is given twice: each --camera needs its own name")
        out[name] = path
    return out


def _markers(args):
    from ..capture.markers import DEFAULT_DICTIONARY, MarkerSet, parse_ids

    return MarkerSet(dictionary=args.dictionary or DEFAULT_DICTIONARY, ids=parse_ids(args.ids))


def run_calibrate(args) -> int:
    from ..capture.boards import Board
    from ..capture.calibrate import calibrate, format_report, write_calibration
    from .common import progress_printer
    from ..errors import InputError

    if args.board == "charuco" and args.marker_mm is None:
        raise InputError("--board charuco needs --marker-mm (side of the ArUco markers)")
    board = Board(args.board, args.cols, args.rows, args.square_mm / 1000.0,
                  (args.marker_mm or 0.0) / 1000.0, args.dictionary, args.legacy)
    fixed = None
    if args.fixed_intrinsics:
        from ..formats import read_calibration

        fixed = {c.name: c for c in read_calibration(args.fixed_intrinsics)}
        fixed = {n: c for n, c in fixed.items() if n in dict(args.camera)}
        if not fixed:
            raise InputError("none of its cameras is among the --camera names", path=args.fixed_intrinsics)
    res = calibrate(_cameras(args.camera), board, every=args.every, origin=args.origin,
                    origin_frame=args.origin_frame, fixed_intrinsics=fixed, shared_intrinsics=args.shared_intrinsics,
                    fix_k3=args.fix_k3, max_image_error_px=args.max_image_error,
                    progress=progress_printer("calibrating"))
    write_calibration(res, args.out, args.yaml, args.report)
    print(format_report(res.report))
    print(f"calibration: {args.out}" + (f"\nOpenCV YAML: {args.yaml}" if args.yaml else "")
          + (f"\nreport: {args.report}" if args.report else ""))
    return 0


def run_track(args) -> int:
    from .common import progress_printer
    from ..errors import InputError
    from ..formats.tracks2d import write_tracks2d_csv
    from ..names import EFFECTORS
    from ..capture.track import track_videos, video_info

    videos = _cameras(args.camera)
    markers = _markers(args)
    if args.calibration:
        from ..formats import read_calibration

        cams = {c.name: c for c in read_calibration(args.calibration)}
        for name, v in videos.items():
            if name not in cams:
                raise InputError(f"camera '{name}' is not in the calibration (cameras: {', '.join(cams)})",
                                 path=args.calibration)
            size = video_info(v)["size"]
            if tuple(size) != tuple(cams[name].size):
                raise InputError(f"the video is {size[0]}x{size[1]} but camera '{name}' was calibrated at "
                                 f"{cams[name].size[0]}x{cams[name].size[1]}", path=v)
    tracks = track_videos(videos, markers, every=args.every, fps=args.fps, progress=progress_printer("tracking"))
    print(f"markers: {markers.describe()}")
    for name, rate in tracks.meta["detection_rate"].items():
        print(f"camera '{name}': " + ", ".join(f"{e} {100 * rate[e]:.0f} %" for e in EFFECTORS))
    if args.sync:
        from ..capture.sync import apply_offsets, estimate_offsets, format_offsets

        off = estimate_offsets(tracks, 0, args.max_lag)
        print(format_offsets(off, tracks.cameras[0]))
        tracks = apply_offsets(tracks, off)
    write_tracks2d_csv(tracks, args.out)
    print(f"2-D tracks: {args.out} ({tracks.frames.size} frames)")
    return 0


def run_markers(args) -> int:
    from ..capture.markers import write_marker_sheet

    info = write_marker_sheet(args.out, _markers(args), args.size_mm, args.dpi)
    w, h = info["page_mm"]
    print(f"marker sheet: {info['path']} ({w:g} x {h:g} mm page at {info['dpi']:g} dpi, markers {info['size_mm']:g} mm)"
          " - print at 100 % and check the scale bar")
    return 0
