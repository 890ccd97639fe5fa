# SPDX-License-Identifier: GPL-3.0-or-later
"""Command-line arguments generated from the solve options (core.solver.options.SolveOptions.specs()): one flag
per option, ``--name-with-dashes``, its help with unit, default and range."""

from __future__ import annotations

import argparse

from .common import flag


METAVARS = {"m": "M", "px": "PX", "frames/s": "FPS", "deg": "DEG"}
"""The metavar of a number argument by its unit."""


def _help(spec) -> str:
    facts = [spec.unit] if spec.unit and not spec.range_text() else []
    if spec.kind == "limits":
        facts.append("default: the paper's table")
    elif spec.default is not None:
        facts.append(f"default {spec.default:g}" if isinstance(spec.default, float) else f"default {spec.default}")
    if spec.range_text():
        facts.append(spec.range_text())
    text = spec.help + (f" [{', '.join(facts)}]" if facts else "")
    return text.replace("%", "%%")


def add_option_arguments(group, specs=None) -> None:
    """Add one argument per solve option to ``group`` (an argparse parser or argument group).

    Every argument defaults to None (= not set, SolveOptions' default applies): float -> ``--name X``, bool ->
    ``--name`` (a switch), choice -> ``--name {ids}``, vector3 -> ``--name X Y Z``, limits -> ``--name FILE.json``
    (``{limb: [[lo, hi] x 3]}`` degrees)."""
    from ..solver.options import SolveOptions

    for name, spec in (specs or SolveOptions.specs()).items():
        kw: dict = {"dest": name, "default": None, "help": _help(spec)}
        if spec.kind == "bool":
            kw["action"] = "store_true"
        elif spec.kind == "choice":
            kw["choices"] = spec.choice_ids
        elif spec.kind == "vector3":
            kw.update(type=float, nargs=3, metavar=("X", "Y", "Z"))
        elif spec.kind == "limits":
            kw["metavar"] = "LIMITS.json"
        else:
            kw.update(type=float, metavar=METAVARS.get(spec.unit, "X"))
        group.add_argument(flag(name), **kw)


def option_values(args: argparse.Namespace, specs=None) -> dict:
    """``{name: value}`` of the solve options given on the command line (the ones not given are left out)."""
    from ..fileio import load_json
    from ..errors import InputError
    from ..solver.options import SolveOptions

    out = {}
    for name, spec in (specs or SolveOptions.specs()).items():
        value = getattr(args, name, None)
        if value is None:
            continue
        if spec.kind == "limits":
            value = load_json(value, error=InputError)
        out[name] = value
    return out
