# SPDX-License-Identifier: GPL-3.0-or-later
"""Headless batch: ``blender -b -c effector_retarget retarget ...`` (many takes x many rigs) and ``detect``.

The same ``main(argv)`` runs from ``blender -b rig.blend -P addon/batch.py -- ...`` and, with only the bpy
module, from ``python tools/retarget_batch.py ...``. With ``--jobs``, every take runs in its own process of the
same entry point (all local cores with ``--jobs 0``) and the per-take reports are merged into one.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import traceback
from pathlib import Path

import bpy

from .common.guard import DOMAIN_ERRORS

CLI_ID = "effector_retarget"
_state: dict = {"handle": None, "child_command": None}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"blender -b -c {CLI_ID}", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    r = sub.add_parser("retarget", help="solve takes and key them on rigs, one output .blend per rig",
                       description="Solve each take for each rig and write it as an action; every rig's file "
                                   "is saved with one action per take (the last one assigned).")
    _rig_args(r)
    from ..core.cli.options import add_option_arguments
    from ..core.formats.registry import help_text

    r.add_argument("--take", action="append", nargs="+", metavar="FILE",
                   help="one take: CALIBRATION TRACKS2D [TRACKS2D ...] (one 2-D tracks file or folder, or one file "
                        "per camera) or TRACKS3D; repeat for many takes. Calibration: "
                        f"{help_text('calibration')}. 2-D tracks: {help_text('tracks2d')}. 3-D tracks: "
                        f"{help_text('tracks3d')}")
    r.add_argument("--takes-dir", action="append", metavar="DIR",
                   help="a folder of take folders, each holding a calibration + 2-D tracks or 3-D tracks in any of "
                        "the formats above (calibration.toml or caliscope's config.toml, tracks2d.csv or a tracks2d/ "
                        "folder, tracks3d.csv / tracks3d.trc, else the one file of each kind the formats "
                        "recognise, or one 2-D tracks file or OpenPose folder per camera); the take is named after "
                        "its folder")
    r.add_argument("--take-dir", action="append", metavar="DIR",
                   help="one take folder (as in --takes-dir); repeat for many takes")
    r.add_argument("--bodyparts", metavar="MAP",
                   help="DeepLabCut: the body part(s) of each effector, a JSON file {effector: part or [parts]} or "
                        "'Head=nose,LeftHand=left_wrist' (default: common DLC / COCO names); for every take")
    r.add_argument("--jobs", type=int, metavar="N", default=1,
                   help="run each take in its own process, N at a time (0 = all local cores); outputs go to "
                        "OUT_DIR/<take>/ and the reports are merged (default 1: every take in this process)")
    r.add_argument("--take-name", action="append", metavar="NAME",
                   help="action name of each take in order (default: the tracks file name)")
    r.add_argument("--mapping", metavar="MAP.json", help="bone mapping file (default: saved on the armature, "
                                                         "else auto-detected)")
    add_option_arguments(r.add_argument_group("solver options (core.solver.options.SolveOptions)"))
    out = r.add_argument_group("output")
    out.add_argument("--out-dir", default=".", metavar="DIR", help="folder for the outputs (default: .)")
    out.add_argument("--output", default="{rig}_retargeted.blend", metavar="PATTERN",
                     help="output .blend per rig, {rig} = rig file stem (default: {rig}_retargeted.blend)")
    out.add_argument("--report", metavar="REPORT.json", help="write a JSON report (mapping, body, frames, keys, "
                                                             "dropped, clamps, effector error, timings)")
    out.add_argument("--contact-sheet", metavar="PATTERN", help="render a contact sheet PNG per take, "
                                                                "{rig} and {take} substituted")
    out.add_argument("--fail-fast", action="store_true", help="stop at the first failing take (not with --jobs)")
    r.set_defaults(func=run_retarget)

    m = sub.add_parser("merge", help="merge the per-take reports of a batch (OUT_DIR/<take>/report.json) into one",
                       description="Merge the reports of takes retargeted one process (or farm task) each.")
    m.add_argument("--from", dest="from_dir", required=True, metavar="OUT_DIR",
                   help="the batch's output folder: every OUT_DIR/*/report.json is merged")
    m.add_argument("--report", required=True, metavar="REPORT.json", help="the merged report to write")
    m.add_argument("--quiet", action="store_true", help="print only errors")
    m.set_defaults(func=run_merge)

    d = sub.add_parser("detect", help="print (or save) the bone mapping detected on rigs")
    _rig_args(d)
    d.add_argument("--out", metavar="MAP.json", help="save the mapping (one rig only)")
    d.set_defaults(func=run_detect)
    return p


def _rig_args(p):
    p.add_argument("--rig", action="append", metavar="RIG.blend",
                   help="rig file; repeat for many rigs (default: the file already open)")
    p.add_argument("--armature", metavar="NAME", help="armature object (optional when a file has one)")
    p.add_argument("--quiet", action="store_true", help="print only errors")
    p.add_argument("--debug", action="store_true", help="print tracebacks of unexpected errors")


def _open_rig(path: str | None):
    from ..core.errors import InputError

    if path is None:
        return bpy.data.filepath or "untitled"
    p = Path(path)
    if not p.is_file():
        raise InputError(f"rig file not found: {p}")
    bpy.ops.wm.open_mainfile(filepath=str(p.resolve()))
    return str(p)


def find_armature(name: str | None):
    """The armature object called ``name``, or the only armature in the file; errors name the candidates."""
    from ..core.errors import InputError

    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    if name:
        obj = bpy.data.objects.get(name)
        if obj is None or obj.type != "ARMATURE":
            raise InputError(f"no armature object '{name}' in {bpy.data.filepath or 'the file'}; armatures: "
                             + (", ".join(sorted(o.name for o in arms)) or "none"))
        return obj
    if len(arms) != 1:
        raise InputError(f"{len(arms)} armatures in {bpy.data.filepath or 'the file'} "
                         f"({', '.join(sorted(o.name for o in arms)) or 'none'}): choose one with --armature")
    return arms[0]


def _unique(name: str, used: set) -> str:
    base, k = name, 2
    while name in used:
        name, k = f"{base}.{k}", k + 1
    used.add(name)
    return name


def _takes(args) -> list:
    """Every take of the command line (capture.Take), names unique."""
    from ..core.errors import InputError
    from .retarget.capture import Take, discover_takes, files_from_arguments, take_from_folder

    if not args.take and not args.takes_dir and not args.take_dir:
        raise InputError("give the takes: --take CALIBRATION TRACKS2D (or --take TRACKS3D), --take-dir DIR or "
                         "--takes-dir DIR")
    takes, names, used = [], list(args.take_name or []), set()
    for i, files in enumerate(args.take or []):
        capture = files_from_arguments(files, f"--take #{i + 1}", args.bodyparts)
        name = names[i] if i < len(names) else capture.stem()
        takes.append(Take(_unique(name, used), capture))
    for folder in args.take_dir or []:
        takes.append(Take(_unique(Path(folder.rstrip("/\\")).name, used), *take_from_folder(folder, args.bodyparts)))
    for folder in args.takes_dir or []:
        for take in discover_takes(folder, args.bodyparts):
            takes.append(Take(_unique(take.name, used), take.files, take.problem))
    return takes


def option_values(args) -> dict:
    """The solver options given on the command line, as SolveOptions field values (core.cli.options.option_values:
    flags not given are left out, so SolveOptions' own defaults apply): the batch report's "options" and, through
    SolveOptions.from_mapping, the solver's."""
    from ..core.cli.options import option_values as given

    return given(args)


def option_word(name: str) -> str:
    """How the batch names an option or input in an error: a solve option (or ``bodyparts``) by its flag, a take's
    file by what it is (the batch gives them as ``--take`` / take folders, not one flag each)."""
    from ..core.cli.common import flag
    from ..core.formats.registry import KIND_LABELS

    return f"the take's {KIND_LABELS[name]}" if name in KIND_LABELS else flag(name)


def error_text(e: BaseException) -> str:
    """An error as the batch prints it: the options it names worded by option_word."""
    from ..core.errors import InputError

    return e.text(option_word) if isinstance(e, InputError) else str(e)


def _say(args, msg: str) -> None:
    if not args.quiet:
        print(msg, flush=True)


def run_retarget(args) -> int:
    """Every take onto every rig in this process (or one process per take with ``--jobs``); one report."""
    from .retarget.bonemap import load_mapping
    from .retarget.report import write_json

    t_all = time.perf_counter()
    takes = _takes(args)
    values = option_values(args)
    if args.jobs != 1:
        return run_parallel(args, takes, values, t_all)
    mapping = load_mapping(args.mapping) if args.mapping else None
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    entries, failed = [], 0
    for rig in (args.rig or [None]):
        got = _retarget_rig(args, rig, takes, values, mapping, out_dir)
        entries += got
        failed += sum(1 for e in got if not e["ok"])
        if failed and args.fail_fast:
            break
    if args.report:
        write_json(args.report, {"format": "effector_retarget.batch_report", "version": 1,
                                 "options": values, "mapping_file": args.mapping, "results": entries,
                                 "failed": failed, "seconds": round(time.perf_counter() - t_all, 4)})
        _say(args, f"report: {args.report}")
    return 1 if failed else 0


def _retarget_rig(args, rig: str | None, takes: list, values: dict, mapping: dict | None, out_dir: Path) -> list:
    """The report entries of every take onto one rig file (``None`` = the file already open); the rig's file is
    saved with the takes' actions when one worked."""
    t_rig = time.perf_counter()
    rig_name = Path(rig).stem if rig else (Path(bpy.data.filepath).stem or "untitled")
    try:
        rig_file = _open_rig(rig)
        arm = find_armature(args.armature)
    except DOMAIN_ERRORS as e:
        print(f"error: {error_text(e)}", file=sys.stderr)
        return [{"rig": rig, "ok": False, "error": error_text(e)}]
    entries = []
    for take in takes:
        entry = _retarget_one(args, arm, rig_file, rig_name, take, values, mapping, out_dir)
        entries.append(entry)
        if not entry["ok"] and args.fail_fast:
            break
    if any(e["ok"] for e in entries):
        out = out_dir / args.output.format(rig=rig_name)
        out.parent.mkdir(parents=True, exist_ok=True)
        bpy.ops.wm.save_as_mainfile(filepath=str(out.resolve()), copy=True)
        for e in entries:
            if e["ok"]:
                e["output"] = str(out)
        _say(args, f"saved {out}")
    for e in entries:
        e.setdefault("timings", {})["rig_total"] = round(time.perf_counter() - t_rig, 4)
    return entries


def _retarget_one(args, arm, rig_file: str, rig_name: str, take, values: dict, mapping: dict | None,
                  out_dir: Path) -> dict:
    """One take (capture.Take) onto the open rig with the options ``values`` (option_values): its report entry
    (``ok`` False with the error on failure, an option out of range included)."""
    from ..core.errors import InputError
    from ..core.solver.options import SolveOptions
    from .retarget.report import render_contact_sheet
    from .retarget.take import retarget_take

    entry = {"rig": rig_file, "armature": arm.name, "take": take.name, "ok": False}
    try:
        if take.problem:
            raise InputError(take.problem)
        res = retarget_take(arm, take.files, SolveOptions.from_mapping(values), mapping=mapping, action_name=take.name,
                            report=lambda m: _say(args, m))
        act = bpy.data.actions.get(res.action)
        if act is not None:
            act.use_fake_user = True  # every take's action survives the save
        entry.update(res.summary(), ok=True)
        _say(args, f"{rig_name} / {take.name}: {res.frames} frames, {res.keys} keys, "
                   f"{res.dropped_samples} dropped, {res.clamped_frames} clamped, max effector error "
                   f"{res.max_effector_error:.4f} m, key deviation {res.max_rig_deviation:.4f} m")
        if args.contact_sheet:
            png = out_dir / args.contact_sheet.format(rig=rig_name, take=take.name)
            entry["contact_sheet"] = str(render_contact_sheet(bpy.context.scene, arm, str(png),
                                                              report=lambda m: _say(args, m)))
    except DOMAIN_ERRORS as e:
        entry["error"] = error_text(e)
        print(f"error: {rig_name} / {take.name}: {entry['error']}", file=sys.stderr)
    except Exception as e:  # keep going with the other takes; the report says what broke
        entry["error"] = f"unexpected {type(e).__name__}: {e}"
        print(f"error: {rig_name} / {take.name}: {entry['error']}", file=sys.stderr)
        if args.debug:
            traceback.print_exc()
    return entry


# -- one process per take ------------------------------------------------------------------------------

def child_command() -> list:
    """The command prefix that runs this same entry point in a new process: the one the entry point set
    (``set_child_command``), else ``blender -b -c effector_retarget`` inside a Blender binary, else this Python
    on tools/retarget_batch.py (the bpy module) or on addon/batch.py."""
    if _state.get("child_command"):
        return list(_state["child_command"])
    binary = getattr(bpy.app, "binary_path", "") or ""
    if binary and Path(binary).stem.lower().startswith("blender"):
        return [binary, "-b", "-c", CLI_ID]
    root = Path(__file__).resolve().parents[1]
    tool = root / "tools" / "retarget_batch.py"
    if tool.is_file():
        return [sys.executable, str(tool)]
    return [sys.executable, str(root / "addon" / "batch.py"), "--"]


def set_child_command(prefix) -> None:
    """Set (or with None reset) the command prefix of the per-take processes (see child_command)."""
    _state["child_command"] = list(prefix) if prefix else None


def _child_argv(args, take: str, files, out_dir: Path, report: Path) -> list:
    """The ``retarget`` arguments of one take's process (every option of this run but the take selection);
    ``files`` is the take's capture.CaptureFiles."""
    from ..core.cli.options import option_argv

    a = ["retarget"]
    for rig in args.rig or []:
        a += ["--rig", str(Path(rig).resolve())]
    if args.armature:
        a += ["--armature", args.armature]
    t2 = list(files.tracks2d) if isinstance(files.tracks2d, tuple) else [files.tracks2d]
    a += ["--take", *([files.tracks3d] if files.tracks3d else [files.calibration, *t2]), "--take-name", take]
    if files.bodyparts:
        a += ["--bodyparts", str(Path(files.bodyparts).resolve()) if Path(files.bodyparts).is_file()
              else files.bodyparts]
    if args.mapping:
        a += ["--mapping", str(Path(args.mapping).resolve())]
    a += option_argv(args)
    a += [flag for flag, on in (("--quiet", args.quiet), ("--debug", args.debug)) if on]
    a += ["--out-dir", str(out_dir.resolve()), "--output", args.output, "--report", str(report.resolve())]
    if args.contact_sheet:
        a += ["--contact-sheet", args.contact_sheet]
    return a + ["--jobs", "1"]


def _run_child(cmd: list, log: Path) -> tuple[int, str]:
    """Run one take's process (one BLAS thread: the processes share the cores); ``(exit code, stderr tail)``."""
    env = dict(os.environ)
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[k] = "1"
    with open(log, "w", encoding="utf-8") as out:
        try:
            r = subprocess.run(cmd, stdout=out, stderr=subprocess.STDOUT, env=env, stdin=subprocess.DEVNULL)
            code = r.returncode
        except OSError as e:
            out.write(f"cannot start {cmd[0]}: {e}\n")
            code = 127
    lines = [ln for ln in log.read_text(encoding="utf-8", errors="replace").splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error:")]
    return code, "\n".join((errors or lines)[-5:])


def run_parallel(args, takes: list, values: dict, t_all: float) -> int:
    """Every take (capture.Take) in its own process (``--jobs`` at a time); one merged report (``values``: the
    options given, option_values). A failing take (an error, a crash) is reported and the others go on."""
    from concurrent.futures import ThreadPoolExecutor

    from .retarget.report import write_json

    if args.jobs < 0:
        from ..core.errors import InputError

        raise InputError(f"--jobs must be 0 (all cores) or more, got {args.jobs}")
    jobs = args.jobs or os.cpu_count() or 1
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    prefix = child_command()
    rigs = args.rig or [None]

    def one(tk):
        take = tk.name
        if tk.problem:
            return [{"rig": r and str(Path(r).resolve()), "take": take, "ok": False, "error": tk.problem}
                    for r in rigs]
        d = out_dir / take
        d.mkdir(parents=True, exist_ok=True)
        rep, log = d / "report.json", d / "log.txt"
        if rep.exists():
            rep.unlink()
        t = time.perf_counter()
        cmd = prefix + _child_argv(args, take, tk.files, d, rep)
        code, tail = _run_child(cmd, log)
        try:
            entries = json.loads(rep.read_text(encoding="utf-8"))["results"]
        except (OSError, ValueError, KeyError, TypeError):
            entries = [{"rig": r and str(Path(r).resolve()), "take": take, "ok": False,
                        "error": f"the take's process ended with code {code} and no report: {tail or 'no output'}"}
                       for r in rigs]
        for e in entries:
            e.update(take=take, log=str(log), exit_code=code, command=cmd,
                     process_s=round(time.perf_counter() - t, 4))
            if not e.get("ok") and "error" not in e:
                e["error"] = tail or f"exit code {code}"
        return entries

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(one, t) for t in takes]
        entries = []
        for t, fut in zip(takes, futures):
            got = fut.result()
            for e in got:
                rig = Path(str(e.get("rig") or "")).stem
                if e.get("ok"):
                    _say(args, f"{t.name} / {rig}: {e.get('frames')} frames, {e.get('keys')} keys -> {e.get('output')}")
                else:
                    print(f"error: {t.name} / {rig}: {e.get('error')}", file=sys.stderr)
            entries += got
    failed = sum(1 for e in entries if not e.get("ok"))
    if args.report:
        write_json(args.report, {"format": "effector_retarget.batch_report", "version": 1, "options": values,
                                 "mapping_file": args.mapping, "jobs": jobs, "processes": len(takes),
                                 "results": entries, "failed": failed,
                                 "seconds": round(time.perf_counter() - t_all, 4)})
        _say(args, f"report: {args.report}")
    return 1 if failed else 0


def run_merge(args) -> int:
    """Merge OUT_DIR/*/report.json (one per take) into one report; exit code 1 when a take failed or a take
    folder has no report."""
    from ..core.errors import InputError
    from .retarget.report import write_json

    root = Path(args.from_dir)
    if not root.is_dir():
        raise InputError("the batch output folder does not exist", path=str(root))
    entries, options = [], None
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        rep = d / "report.json"
        try:
            doc = json.loads(rep.read_text(encoding="utf-8"))
            got = list(doc["results"])
            options = doc.get("options", options)
        except (OSError, ValueError, KeyError, TypeError) as e:
            got = [{"take": d.name, "ok": False, "error": f"no usable report in {d}: {e}"}]
        for e in got:
            e.setdefault("take", d.name)
        entries += got
    failed = sum(1 for e in entries if not e.get("ok"))
    write_json(args.report, {"format": "effector_retarget.batch_report", "version": 1, "options": options or {},
                             "results": entries, "failed": failed, "merged_from": str(root)})
    _say(args, f"merged {len(entries)} result(s), {failed} failed: {args.report}")
    return 1 if failed else 0


def run_detect(args) -> int:
    from .retarget import bonemap
    from .retarget.mapping import detect

    rigs = args.rig or [None]
    if args.out and len(rigs) > 1:
        from ..core.errors import InputError

        raise InputError("--out saves one mapping: give one --rig")
    for rig in rigs:
        _open_rig(rig)
        arm = find_armature(args.armature)
        det = detect(arm)
        print(json.dumps({"rig": rig or bpy.data.filepath, "armature": arm.name, "preset": det.preset,
                          "confidence": det.confidence, "mapping": det.mapping, "missing": det.missing,
                          "problems": det.problems}, indent=2))
        if args.out:
            bonemap.save_mapping(det.mapping, args.out, det.preset)
    return 0


def main(argv: list[str] | None = None, child_command: list | None = None) -> int:
    """Parse ``argv`` and run a sub-command; returns the exit code (errors are one line on stderr).

    ``child_command``: the command prefix that starts this same entry point (for ``--jobs``; see child_command).
    """
    if child_command is not None:
        set_child_command(child_command)

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help or a usage error: argparse has printed it
        return int(e.code or 0) if not isinstance(e.code, str) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except DOMAIN_ERRORS as e:
        print(f"error: {error_text(e)}", file=sys.stderr)
        return 2
    except Exception as e:
        if getattr(args, "debug", False):
            traceback.print_exc()
        print(f"error: unexpected {type(e).__name__}: {e} (run with --debug for the traceback)", file=sys.stderr)
        return 1


def cli_command(argv: list[str]) -> int:
    """The function registered as ``blender -c effector_retarget``."""
    return main(argv)


def register():
    _state["handle"] = bpy.utils.register_cli_command(CLI_ID, cli_command)


def unregister():
    handle, _state["handle"] = _state["handle"], None
    if handle is not None:
        bpy.utils.unregister_cli_command(handle)
