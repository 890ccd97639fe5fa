# SPDX-License-Identifier: GPL-3.0-or-later
"""The solver's options as the add-on builds them: plain values in, a checked core SolveOptions out (bpy-free)."""

from __future__ import annotations

from ...core.errors import InputError


def make_solve_options(values: dict | None = None):
    """core.solver.pipeline.SolveOptions from plain keyword values, checked (``limits``: a JointLimits, the degrees
    dict ``{"LeftArm": [[lo, hi] x 3], ...}`` or absent = the paper's). The one place the add-on makes one:
    the panel (props.options_from_settings) and the batch CLI (cli.option_values) both come through here."""
    from ...core.solver.kinematics import JointLimits
    from ...core.solver.pipeline import SolveOptions

    kw = dict(values or {})
    lim = kw.pop("limits", None)
    if isinstance(lim, dict):
        kw["limits"] = JointLimits.from_dict(lim)
    elif lim is not None:
        kw["limits"] = lim
    try:
        opt = SolveOptions(**kw)
    except TypeError as e:
        raise InputError(f"unknown solve option: {e}") from None
    opt.check()
    return opt


def checked_options(options):
    """``options`` (a SolveOptions, or None for the defaults), checked; anything else is a TypeError."""
    from ...core.solver.pipeline import SolveOptions

    if options is None:
        return make_solve_options()
    if not isinstance(options, SolveOptions):
        raise TypeError(f"options must be a core.solver.pipeline.SolveOptions or None, got {type(options).__name__} "
                        "(make one with addon.retarget.options.make_solve_options)")
    options.check()
    return options
