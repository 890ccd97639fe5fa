# SPDX-License-Identifier: GPL-3.0-or-later
"""Synchronisation: known offsets of a synthetic capture are found (sign, sub-frame) and applied."""

from __future__ import annotations

import numpy as np
import pytest

from core.data import Tracks2D
from core.errors import CaptureError, InputError
from core.sample import fit_rig, make_motion, project_capture
from core.capture.sync import apply_offsets, estimate_offsets
from core.solver.triangulate import triangulate


@pytest.fixture(scope="module")
def take():
    """A 10 s take at 120 fps seen by two cameras (0.5 px noise, dropouts, one gap)."""
    truth = make_motion(10.0, 120.0, seed=1)
    cams, _ = fit_rig(truth, seed=1)
    tracks, _ = project_capture(cams, truth, noise_px=0.5, outlier_rate=0.0, n_gaps=1, seed=2)
    return cams, tracks, truth


def _shifted(tracks: Tracks2D, shift_120: int) -> Tracks2D:
    """60 fps tracks where camera 2's frame f shows the instant camera 1 shows at frame f + shift_120 / 2."""
    F = (tracks.frames.size - 40) // 2
    i0 = np.arange(F) * 2 + 20
    pts = np.stack([tracks.points[0, i0], tracks.points[1, i0 + shift_120]])
    conf = np.stack([tracks.confidence[0, i0], tracks.confidence[1, i0 + shift_120]])
    return Tracks2D(tracks.cameras, np.arange(F), pts, conf, fps=60.0)


@pytest.mark.parametrize("frames", [7, -7])
def test_known_offset_is_found_and_applied(take, frames):
    cams, tracks, truth = take
    t = _shifted(tracks, 2 * frames)
    off = estimate_offsets(t)
    # camera 2 shows at frame f what camera 1 shows at f + frames: camera 1's event at g is at g - frames in 2
    assert off["cam_2"]["lag"] == -frames
    assert abs(off["cam_2"]["offset"] + frames) < 0.2
    assert off["cam_1"]["offset"] == 0.0 and off["cam_2"]["score"] > 0.5
    synced = apply_offsets(t, off)
    later = "cam_1" if frames > 0 else "cam_2"
    assert synced.meta["sync"][later]["shift"] == -abs(frames)
    # after the shift, the same frame number is the same instant: the triangulated points are right again

    def err_mm(tr):
        tri = triangulate(cams, tr)
        f1 = tri.frames - tr.meta.get("sync", {}).get("cam_1", {}).get("shift", 0)   # camera 1's own frame
        ok = (f1 >= 0) & (f1 < t.frames.size)
        return np.nanpercentile(np.linalg.norm(tri.points[ok] - truth.points[2 * f1[ok] + 20], axis=-1), 90) * 1000

    assert err_mm(t) > 50.0 and err_mm(synced) < 15.0


def test_sub_frame_offset(take):
    _, tracks, _ = take
    off = estimate_offsets(_shifted(tracks, 15))   # 7.5 frames at 60 fps
    assert abs(off["cam_2"]["offset"] + 7.5) < 0.4
    synced = apply_offsets(_shifted(tracks, 15), off)
    assert abs(abs(synced.meta["sync"]["cam_2"]["subframe"]) + abs(synced.meta["sync"]["cam_1"]["subframe"])) < 0.5


def test_sync_validation(take):
    _, tracks, _ = take
    t = _shifted(tracks, 14)
    with pytest.raises(InputError, match="reference camera 'cam_9'"):
        estimate_offsets(t, reference="cam_9")
    with pytest.raises(InputError, match="max_lag must be between 1 and"):
        estimate_offsets(t, max_lag=0)
    short = Tracks2D(t.cameras, t.frames[:10], t.points[:, :10], t.confidence[:, :10])
    with pytest.raises(CaptureError, match="too few frames"):
        estimate_offsets(short)
    with pytest.raises(InputError, match="camera 'cam_7', which has no tracks"):
        apply_offsets(t, {"cam_7": 3.0})
    blind = Tracks2D(t.cameras, t.frames, np.where(np.arange(t.frames.size)[None, :, None, None] < 200,
                                                   t.points, np.nan) * np.array([1.0, 1.0])[None, None, None, :],
                     t.confidence)
    blind.points[1, :300] = np.nan
    blind.confidence[1, :300] = 0.0
    blind.points[0, 200:] = np.nan
    blind.confidence[0, 200:] = 0.0
    with pytest.raises(CaptureError, match="never see the same effectors"):
        estimate_offsets(blind, max_lag=50)
