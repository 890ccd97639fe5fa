# SPDX-License-Identifier: GPL-3.0-or-later
"""Command-line arguments generated from the solve options (core.solver.options.SolveOptions.specs()): one flag
per option, ``--name-with-dashes``, its help with unit, default and range; the same options back as an argument list.

Every command line that takes solve options uses these three (``python -m core solve`` and the add-on's batch
``blender -b -c effector_retarget retarget``): ``add_option_arguments(group)``, ``option_values(args)`` and, to pass
the options on to another process, ``option_argv(args)``."""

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
    for name, spec in specs_of(specs).items():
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
    if "scale_mode" in specs_of(specs):
        group.add_argument("--no-scale", action="store_true", help=f"the same as {flag('scale_mode')} none")


def specs_of(specs=None) -> dict:
    """``specs``, or every solve option's (SolveOptions.specs())."""
    from ..solver.options import SolveOptions

    return specs or SolveOptions.specs()


def option_values(args: argparse.Namespace, specs=None) -> dict:
    """``{name: value}`` of the solve options given on the command line (the ones not given are left out;
    ``--no-scale`` gives ``scale_mode`` "none"). The limits file is read (its JSON, checked by
    SolveOptions.from_mapping)."""
    from ..errors import InputError, option_ref
    from ..fileio import load_json

    out = {}
    for name, spec in specs_of(specs).items():
        value = getattr(args, name, None)
        if value is None:
            continue
        if spec.kind == "limits":
            value = load_json(value, error=InputError)
        out[name] = value
    if getattr(args, "no_scale", False):
        if out.get("scale_mode", "none") != "none":
            raise InputError(f"--no-scale contradicts {option_ref('scale_mode')} {out['scale_mode']}",
                             option="scale_mode")
        out["scale_mode"] = "none"
    return out


def option_argv(args: argparse.Namespace, specs=None) -> list:
    """The solve options given on the command line as arguments again (what add_option_arguments parses back to
    the same values): floats as ``repr`` (exact), the limits file as an absolute path."""
    from pathlib import Path

    out = []
    for name, spec in specs_of(specs).items():
        value = getattr(args, name, None)
        if value is None or value is False:
            continue
        out.append(flag(name))
        if spec.kind == "bool":
            continue
        if spec.kind == "limits":
            out.append(str(Path(value).resolve()))
        elif spec.kind == "vector3":
            out += [repr(float(v)) for v in value]
        else:
            out.append(repr(value) if isinstance(value, float) else str(value))
    if getattr(args, "no_scale", False):
        out.append("--no-scale")
    return out
