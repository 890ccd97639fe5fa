# SPDX-License-Identifier: GPL-3.0-or-later
"""The capture front end: board and marker images, camera calibration, marker tracking and camera sync
(videos -> a calibration and 2-D tracks)."""
