# SPDX-License-Identifier: GPL-3.0-or-later
"""What both features share: progress, all-or-nothing changes, Action/F-curve writing across Blender versions."""
