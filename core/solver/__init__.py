# SPDX-License-Identifier: GPL-3.0-or-later
"""The solver: a capture (calibration + 2-D tracks, or 3-D tracks) -> the 15 joint channels, as a declared
list of stages (core.solver.pipeline.STAGES)."""
