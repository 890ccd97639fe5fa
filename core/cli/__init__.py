# SPDX-License-Identifier: GPL-3.0-or-later
"""The bpy-free command line: each sub-command is one function of the core; errors are one line."""

from __future__ import annotations

import argparse
import sys
import traceback

from ..errors import InputError, RetargetError

# Modules that add sub-commands: each has ``register(subparsers)`` adding parsers whose
# ``func(args) -> int`` does the work. Imported lazily so ``--help`` stays fast.
COMMAND_MODULES = ("solve", "capture", "sample")


def build_parser() -> argparse.ArgumentParser:
    import importlib

    p = argparse.ArgumentParser(prog="python -m core", description=__doc__)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(f".{name}", __package__)
        except ModuleNotFoundError as e:
            if e.name and e.name.endswith(name):
                continue
            raise
        mod.register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except RetargetError as e:
        print(f"error: {message(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # an unexpected failure: still one line, the traceback only on request
        if "--debug" in (argv if argv is not None else sys.argv):
            traceback.print_exc()
        print(f"error: unexpected {type(e).__name__}: {e} (run with --debug for the traceback)", file=sys.stderr)
        return 1


def flag(option: str) -> str:
    """The command-line flag of an option or input: ``"max_reprojection_px"`` -> ``"--max-reprojection-px"``
    (every flag of ``python -m core`` is its option's name with dashes)."""
    return "--" + option.replace("_", "-")


def message(error: Exception) -> str:
    """An error as the command line says it: the options it names worded as flags (core.errors.InputError.text)."""
    return error.text(flag) if isinstance(error, InputError) else str(error)


def progress_printer(label: str):
    """A ``progress(fraction)`` callback that prints a one-line bar on stderr when it is a terminal."""
    state = {"last": -1}

    def progress(fraction: float) -> None:
        pct = int(max(0.0, min(1.0, fraction)) * 100)
        if pct == state["last"]:
            return
        state["last"] = pct
        end = "\n" if pct >= 100 else ""
        if sys.stderr.isatty():
            print(f"\r{label}: {pct:3d}%", end=end, file=sys.stderr, flush=True)
        elif pct % 25 == 0:
            print(f"{label}: {pct:3d}%", file=sys.stderr, flush=True)

    return progress
