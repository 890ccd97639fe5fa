# SPDX-License-Identifier: GPL-3.0-or-later
"""The Capture Setup feature: calibrate the cameras and track the effector markers from video."""
