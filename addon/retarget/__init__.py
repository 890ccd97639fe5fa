# SPDX-License-Identifier: GPL-3.0-or-later
"""The Retarget feature: a capture solved and keyed on a character rig (bone mapping, measure, keys, report)."""
