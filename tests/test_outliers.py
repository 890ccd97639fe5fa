# SPDX-License-Identifier: GPL-3.0-or-later
"""Stage 3: large errors go (bad reprojection, spikes, impossible speeds), fast real motion stays."""

from __future__ import annotations

import numpy as np
import pytest

from core.solver import outliers as O
from core.errors import InputError
from core.solver.outliers import KEPT, MISSING, REPROJECTION, SPEED, SPIKE, remove_large_errors, removal_summary

REST = np.array([[0, 0, 1.6], [0.3, 0, 1.0], [-0.3, 0, 1.0], [0.1, 0, 0.08], [-0.1, 0, 0.08]])


def swing_take(fps, rng, seconds=20.0, noise=0.004, peak_speed=8.0, duration=0.25):
    """Still effectors with a fast swing every second: raised-cosine strokes of ``duration`` seconds whose
    peak speed is ``peak_speed`` (m/s), alternately forth and back, on the left hand (8 m/s), the left foot
    (x0.8) and the right foot (x0.5, vertical); plus Gaussian jitter."""
    F = int(seconds * fps)
    t = np.arange(F) / fps
    amp = 2 * peak_speed * duration / np.pi
    stroke = np.zeros(F)
    for i, t0 in enumerate(np.arange(0.5, seconds - 1, 1.0)):
        s = np.clip((t - t0) / duration, 0, 1)
        stroke += (1 if i % 2 == 0 else -1) * amp * (1 - np.cos(np.pi * s)) / 2
    P = np.broadcast_to(REST, (F, 5, 3)).copy()
    P[:, 1, 1] -= stroke
    P[:, 3, 1] -= 0.8 * stroke
    P[:, 4, 2] += 0.5 * stroke
    speed = np.abs(np.gradient(stroke, t)).max()
    return np.arange(F), P + rng.normal(0, noise, P.shape), speed


def add_spikes(P, rng, rate=0.02, size=0.3):
    hit = rng.random(P.shape[:2]) < rate
    d = rng.normal(size=P.shape)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return P + np.where(hit[..., None], size * d, 0.0), hit


@pytest.mark.parametrize("fps", [30.0, 60.0, 120.0])
def test_fast_swing_is_kept_and_spikes_are_removed(fps, rng):
    frames, P, speed = swing_take(fps, rng)
    assert 7.5 < speed < 8.1                # sampled: 7.7 m/s at 30 fps
    mask, reasons = remove_large_errors(frames, P, None, fps)
    assert mask.sum() == 0 and np.all(reasons == KEPT)
    Q, hit = add_spikes(P, rng)
    mask, reasons = remove_large_errors(frames, Q, None, fps)
    np.testing.assert_array_equal(mask, hit)
    assert set(np.unique(reasons[hit])) <= {SPIKE, SPEED}


def test_single_axis_spikes_and_gaps_during_the_swing(rng):
    frames, P, _ = swing_take(60.0, rng)
    # tracking drops out during fast strokes (motion blur): a missing sample must not make its
    # neighbours look like spikes
    t = frames / 60.0
    in_stroke = ((t - 0.5) % 1.0) < 0.25
    gone = in_stroke & (rng.random(frames.size) < 0.3)
    P[gone, 1] = np.nan
    hit = np.zeros(P.shape[:2], bool)
    idx = rng.choice(frames.size, 60, replace=False)
    P[idx, 3, 2] += rng.choice([-0.3, 0.3], 60)
    hit[idx, 3] = True
    mask, reasons = remove_large_errors(frames, P, None, 60.0)
    np.testing.assert_array_equal(mask, hit)
    np.testing.assert_array_equal(reasons[:, 1] == MISSING, gone)


def test_reprojection_first_then_missing_codes(rng):
    frames, P, _ = swing_take(60.0, rng, seconds=3.0)
    err = rng.uniform(0, 5, P.shape[:2])
    err[10, 2] = 40.0
    err[11, 2] = np.nan                     # unknown error: kept
    P[20, 0] = np.nan
    err[20, 0] = 99.0                       # missing wins over error
    P[30, 4] += [0.0, 0.0, 0.4]
    err[30, 4] = 20.0                       # a spike with a large error: the error is the reason
    mask, reasons = remove_large_errors(frames, P, err, 60.0, max_error_px=15.0)
    assert reasons[10, 2] == REPROJECTION and reasons[11, 2] == KEPT
    assert reasons[20, 0] == MISSING and not mask[20, 0]
    assert reasons[30, 4] == REPROJECTION
    assert mask.sum() == 2
    _, r2 = remove_large_errors(frames, P, None, 60.0)
    assert r2[30, 4] == SPIKE and r2[10, 2] == KEPT


def test_speed_limit_catches_what_the_median_test_lets_through(rng):
    frames, P, _ = swing_take(60.0, rng, seconds=3.0)
    P[50, 0] += [0.3, 0.0, 0.0]             # 18 m/s in and out: over the 8 m/s head limit
    P[-1, 2] += [0.0, 0.4, 0.0]             # the last sample: one side only
    P[0, 1] += [0.0, 0.0, 0.4]              # the first sample
    mask, reasons = remove_large_errors(frames, P, None, 60.0, min_deviation_m=10.0)
    assert reasons[50, 0] == SPEED and reasons[-1, 2] == SPEED and reasons[0, 1] == SPEED
    assert mask.sum() == 3
    # a per-effector limit above the jump keeps it
    _, r2 = remove_large_errors(frames, P, None, 60.0, min_deviation_m=10.0, max_speed_mps=30.0)
    assert np.all(r2 == KEPT)


def test_gaps_in_frame_numbers_are_time(rng):
    # the same motion sampled at 30 fps, given either densely at fps=30 or as every other frame at fps=60
    frames, P, _ = swing_take(30.0, rng, seconds=10.0)
    Q, hit = add_spikes(P, rng)
    m30, r30 = remove_large_errors(frames, Q, None, 30.0)
    m60, r60 = remove_large_errors(frames * 2 + 7, Q, None, 60.0, window_s=0.2, scale_window_s=1.0)
    np.testing.assert_array_equal(m30, hit)
    np.testing.assert_array_equal(r60, r30)


def test_still_noisy_take_loses_nothing(rng):
    F = 6000
    P = np.broadcast_to(REST, (F, 5, 3)) + rng.normal(0, 0.01, (F, 5, 3))
    mask, _ = remove_large_errors(np.arange(F), P, rng.uniform(0, 10, (F, 5)), 50.0)
    assert mask.sum() == 0


def naive_running_nanmedian(x, w):
    h = w // 2
    out = np.full(x.shape, np.nan)
    for i in range(x.shape[0]):
        seg = x[max(0, i - h): i + h + 1]
        for j in range(x.shape[1]):
            v = seg[:, j][np.isfinite(seg[:, j])]
            if v.size >= 3:
                out[i, j] = np.median(v)
    return out


def naive_symmetric_median(p, w):
    L, h = p.shape[0], w // 2
    ok = np.isfinite(p).all(1)
    out = np.full(p.shape, np.nan)
    for i in range(L):
        if not ok[i]:
            continue
        for width in (w, 2 * w - 1):
            hh = width // 2
            idx = [i] + [k for j in range(1, hh + 1) for k in (i - j, i + j)
                         if 0 <= i - j and i + j < L and ok[i - j] and ok[i + j]]
            if len(idx) >= 3:
                out[i] = np.median(p[idx], axis=0)
                break
        else:
            # one-sided: of the median of the widened window and the least-squares line through the neighbours
            # (centre left out), the one nearer the sample
            hh = (2 * w - 1) // 2
            js = [k for k in range(i - hh, i + hh + 1) if 0 <= k < L and ok[k]]
            med = np.median(p[js], axis=0) if len(js) >= 3 else np.full(3, np.nan)
            nb = [k for k in js if k != i]
            line = np.full(3, np.nan)
            if len(nb) >= 2:
                t = np.array(nb, dtype=float) - i
                A = np.stack([np.ones(t.size), t], axis=1)
                line = np.linalg.lstsq(A, p[nb], rcond=None)[0][0]
            d_line, d_med = np.linalg.norm(line - p[i]), np.linalg.norm(med - p[i])
            out[i] = line if np.isfinite(d_line) and not d_med <= d_line else med
    return out


def test_running_medians_match_naive_loops(rng):
    x = rng.normal(size=(300, 3))
    x[rng.random(300) < 0.25] = np.nan
    for w in (5, 7, 9):
        np.testing.assert_allclose(O._running_nanmedian(x, w), naive_running_nanmedian(x, w), equal_nan=True)
        np.testing.assert_allclose(O._symmetric_running_median(x, w), naive_symmetric_median(x, w), equal_nan=True)
        idx = np.array([0, 1, 17, 150, 298, 299])
        np.testing.assert_allclose(O._symmetric_running_median(x, w, idx), naive_symmetric_median(x, w)[idx],
                                   equal_nan=True)
        np.testing.assert_allclose(O._running_nanmedian(x, w, idx), naive_running_nanmedian(x, w)[idx],
                                   equal_nan=True)
    # symmetric deletion: a linear motion with holes gives its exact value, the plain median does not
    lin = np.arange(100.0)[:, None] * [0.1, -0.2, 0.05]
    holes = lin.copy()
    holes[::4] = np.nan
    sym = O._symmetric_running_median(holes, 7)
    ok = np.isfinite(holes).all(1)
    np.testing.assert_allclose(sym[ok][3:-3], lin[ok][3:-3], atol=1e-12)
    assert np.nanmax(np.abs(O._running_nanmedian(holes, 7) - lin)) > 0.05


def test_constant_signal_and_summary():
    F = 500
    P = np.broadcast_to(REST, (F, 5, 3)).copy()
    P[::50, 3] = np.nan
    mask, reasons = remove_large_errors(np.arange(F), P, None, 60.0)
    assert not mask.any()
    s = removal_summary(reasons)
    assert s["LeftFoot"]["missing"] == 10 and s["LeftFoot"]["kept"] == 490
    assert s["Head"] == {"kept": 500, "missing": 0, "reprojection error": 0, "spike": 0, "speed": 0,
                         "out of reach": 0}
    assert O.REASON_CODES["out of reach"] == O.REACH_CODE


def test_empty_and_tiny_takes():
    m, r = remove_large_errors(np.zeros(0, int), np.zeros((0, 5, 3)), None, 60.0)
    assert m.shape == (0, 5) and r.shape == (0, 5)
    m, r = remove_large_errors(np.arange(2), np.zeros((2, 5, 3)), None, 60.0)
    assert not m.any()


def test_validation():
    P = np.zeros((4, 5, 3))
    with pytest.raises(InputError, match=r"points must have shape \(4, 5, 3\)"):
        remove_large_errors(np.arange(4), np.zeros((4, 5, 2)), None, 60.0)
    with pytest.raises(InputError, match=r"frame 2 then 2"):
        remove_large_errors(np.array([0, 1, 2, 2]), P, None, 60.0)
    with pytest.raises(InputError, match="frames must be a 1-D array of integers"):
        remove_large_errors(np.arange(4.0), P, None, 60.0)
    with pytest.raises(InputError, match=r"error_px must have shape \(4, 5\)"):
        remove_large_errors(np.arange(4), P, np.zeros(4), 60.0)
    with pytest.raises(InputError, match="fps must be a positive frame rate"):
        remove_large_errors(np.arange(4), P, None, None)
    with pytest.raises(InputError, match="max_speed_mps must be positive"):
        remove_large_errors(np.arange(4), P, None, 60.0, max_speed_mps=[1, 2, 3, 4, -5])
    with pytest.raises(InputError, match="too sparse"):
        remove_large_errors(np.array([0, 1, 2, 10**7]), P, None, 60.0)


@pytest.mark.parametrize("fps", [60.0, 120.0])
def test_samples_at_a_gap_edge_during_fast_motion_are_kept(fps, rng):
    """A 0.3 s gap (one camera lost) ending in the middle of an 8 m/s stroke: the first samples after it are real
    motion, not spikes (a one-sided median would lag by half a window and flag them); a spike there still goes."""
    frames, P, _ = swing_take(fps, rng)
    t = frames / fps
    # the stroke starting at t = 2.5 s lasts 0.25 s: the gap ends a third of the way into it
    gap = (t > 2.58 - 0.3) & (t < 2.58)
    P[gap] = np.nan
    mask, reasons = remove_large_errors(frames, P, None, fps)
    assert not mask.any(), np.argwhere(mask)
    after = int(np.flatnonzero(gap)[-1]) + 3
    Q = P.copy()
    Q[after, 1] += [0.0, 0.3, 0.0]
    mask, reasons = remove_large_errors(frames, Q, None, fps)
    assert mask[after, 1] and mask.sum() == 1
