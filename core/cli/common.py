# SPDX-License-Identifier: GPL-3.0-or-later
"""What every sub-command of ``python -m core`` shares: options worded as flags, errors as one line, a progress bar."""

from __future__ import annotations

import sys

from ..errors import InputError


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
