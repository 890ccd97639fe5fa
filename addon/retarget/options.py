# SPDX-License-Identifier: GPL-3.0-or-later
"""The solver's options as the work takes them: a checked core SolveOptions (bpy-free). They are made by
core.solver.options.SolveOptions.from_mapping from plain values: the panel's (props.options_from_settings) and the
batch's (core.cli.options.option_values)."""

from __future__ import annotations


def checked_options(options):
    """``options`` (a SolveOptions, or None for the defaults), checked; anything else is a TypeError."""
    from ...core.solver.options import SolveOptions

    if options is None:
        return SolveOptions()
    if not isinstance(options, SolveOptions):
        raise TypeError(f"options must be a core.solver.options.SolveOptions or None, got {type(options).__name__} "
                        "(make one with SolveOptions.from_mapping)")
    options.check()
    return options
