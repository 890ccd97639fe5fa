# SPDX-License-Identifier: GPL-3.0-or-later
"""The bpy-free command line: each sub-command is one function of the core; errors are one line."""

from __future__ import annotations

import argparse
import sys
import traceback

from ..errors import RetargetError
from .common import message


def build_parser() -> argparse.ArgumentParser:
    """The parser of every sub-command: each module's ``register(subparsers)`` adds parsers whose ``func(args) ->
    int`` does the work (the modules import the core lazily, so ``--help`` stays fast)."""
    from . import capture, sample, solve

    p = argparse.ArgumentParser(prog="python -m core", description=__doc__)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for mod in (solve, capture, sample):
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
