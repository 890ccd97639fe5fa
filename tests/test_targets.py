# SPDX-License-Identifier: GPL-3.0-or-later
"""core.solver.targets (the shipped adaptive-knot fit of the targets) against naive loops, closed forms and the
documented knot criterion; and the channel stage's helpers (core.solver.channels)."""

from __future__ import annotations

import numpy as np
import pytest

from core.solver import spline as S
from core.solver.channels import clip_to_limits, ik_sample_times
from core.solver.kinematics import JointLimits
from core.solver.targets import fit_targets, span_rms

FPS = 60.0


def _fit(points, fps=FPS, error_bound=0.005, strength=0.5, **kw):
    """fit_targets on (F, E, 3) points at frames 0..F-1."""
    frames = np.arange(points.shape[0])
    return fit_targets(frames, points, fps, error_bound, strength, **kw)


def _kick(f):
    tt = f / FPS
    return np.c_[0.6 * np.exp(-((tt - 5) / 0.12) ** 2), 0.05 * np.sin(tt), 0.1 + 0.3 * np.exp(-((tt - 5) / 0.15) ** 2)]


def test_span_rms_equals_a_naive_loop(rng):
    f = np.arange(200, dtype=float)
    r2 = rng.uniform(0, 4, 200)
    w = rng.uniform(0, 1, 200)
    w[rng.random(200) < 0.3] = 0.0
    w[60:90] = 0.0                                              # one span without samples
    b = np.array([0.0, 17.0, 60.0, 90.0, 133.0, 199.0])
    rms, count = span_rms(b, f, r2, w)
    for j in range(b.size - 1):
        last = j == b.size - 2
        inside = (f >= b[j]) & ((f <= b[j + 1]) if last else (f < b[j + 1])) & (w > 0)
        assert count[j] == inside.sum()
        if inside.any():
            assert rms[j] == pytest.approx(np.sqrt(np.sum(w[inside] * r2[inside]) / np.sum(w[inside])), rel=1e-12)
        else:
            assert np.isnan(rms[j])


def test_a_constant_pose_passes_unchanged_through_gaps(rng):
    pts = np.tile(np.array([[0.3, -1.2, 1.5], [0.1, 0.2, 0.9]]), (400, 1, 1))
    pts[100:160, 0] = np.nan                                    # a 1 s gap: the bridge penalty must not disturb it
    pts[rng.random(400) < 0.2, 1] = np.nan
    splines, knots, _ = _fit(pts)
    f = np.arange(400.0)
    for j, sp in enumerate(splines):
        np.testing.assert_allclose(sp(f), np.tile(pts[0, j], (400, 1)), atol=1e-10)
    assert knots[0] == 0 and knots[-1] == 399


def test_a_still_pose_gets_the_coarsest_keys(rng):
    x = np.array([0.1, 0.2, 1.5]) + 0.002 * rng.standard_normal((600, 1, 3))   # 10 s, 2 mm noise
    for eb in (0.005, 0.001):                   # even a bound below the noise: the noise term absorbs it
        splines, knots, _ = _fit(x, error_bound=eb)
        assert knots.size <= 1 + 10 / 2.5       # the uniform start, 2.5 s apart, was never split
        np.testing.assert_allclose(splines[0](np.arange(600.0)), np.tile([0.1, 0.2, 1.5], (600, 1)), atol=0.002)


def test_a_fast_kick_gets_keys_where_it_moves_and_meets_the_criterion(rng):
    f = np.arange(600.0)
    truth = _kick(f)
    x = (truth + 0.002 * rng.standard_normal(truth.shape))[:, None, :]
    eb = 0.005
    splines, knots, info = _fit(x, error_bound=eb)
    kick = (knots > 270) & (knots < 330)
    assert np.count_nonzero(kick) >= 8 and np.count_nonzero(kick) > np.count_nonzero(knots < 200)
    # the documented criterion, by a naive loop: a span that could still be halved has a weighted RMS residual
    # norm of at most sqrt(eb^2 + |sigma|^2 (1 + 2 sqrt(2 / n)))
    w = S.strength_weights(S.paper_weights(x[:, 0], np.ones(600, bool), FPS, frames=f), np.ones(600, bool), 0.5)
    sigma2 = np.sum(S.estimate_noise(x[:, 0], np.ones(600, bool)) ** 2)
    r2 = np.sum((x[:, 0] - splines[0](f)) ** 2, axis=1)
    min_spacing = max(2.0, round(0.05 * FPS))
    for j in range(knots.size - 1):
        lo, hi = knots[j], knots[j + 1]
        mid = np.round((lo + hi) / 2)
        if mid - lo < min_spacing or hi - mid < min_spacing:
            continue
        inside = (f >= lo) & ((f <= hi) if j == knots.size - 2 else (f < hi))
        rms2 = np.sum(w[inside] * r2[inside]) / np.sum(w[inside])
        assert rms2 <= eb ** 2 + sigma2 * (1 + 2 * np.sqrt(2 / inside.sum())) * (1 + 1e-9), (lo, hi)
    # and the fit of the noisy data stays near the noise-free truth
    assert np.sqrt(np.mean(np.sum((splines[0](f) - truth) ** 2, axis=1))) < eb
    assert info["rounds"] >= 4


def test_a_smaller_bound_gives_more_keys(rng):
    f = np.arange(600.0)
    x = (_kick(f) + 0.002 * rng.standard_normal((600, 3)))[:, None, :]
    counts = [_fit(x, error_bound=eb)[1].size for eb in (0.05, 0.01, 0.003)]
    assert counts[0] < counts[1] < counts[2], counts


@pytest.mark.parametrize("fps", [30.0, 60.0, 120.0])
def test_keys_are_never_closer_than_the_minimum_spacing(fps):
    rng = np.random.default_rng(int(fps))
    x = rng.standard_normal((int(5 * fps), 1, 3))              # white noise, a tiny bound: refine to the limit
    _, knots, _ = _fit(x, fps=fps, error_bound=0.0005)
    assert np.diff(knots).min() >= max(2.0, round(0.05 * fps))


def test_a_half_second_gap_is_bridged_near_the_motion(rng):
    f = np.arange(600.0)
    truth = np.c_[0.3 * np.sin(2 * np.pi * 0.5 * f / FPS), 0.2 * np.cos(2 * np.pi * 0.8 * f / FPS), 0.1 * f / 600]
    x = (truth + 0.002 * rng.standard_normal(truth.shape))[:, None, :]
    x[300:330] = np.nan
    splines, _, _ = _fit(x, error_bound=0.003)
    y = splines[0](f[300:330])
    assert np.all(np.isfinite(splines[0].c))
    assert np.abs(y - truth[300:330]).max() < 0.025             # metres; a cubic Hermite of the truth is 8 mm off


def test_missing_samples_never_produce_nan(rng):
    f = np.arange(400.0)
    x = np.c_[0.2 * np.sin(f / 40.0), 0.1 * np.cos(f / 30.0), 0.05 * f / 400][:, None, :] \
        + 0.003 * rng.standard_normal((400, 1, 3))
    valid = rng.random(400) > 0.4
    valid[:50] = valid[370:] = valid[200:260] = False
    x[~valid] = np.nan
    splines, knots, _ = _fit(x)
    assert np.all(np.isfinite(splines[0].c)) and np.all(np.isfinite(splines[0](f)))
    assert knots[0] == 0 and knots[-1] == 399


def test_strength_is_an_exponent_on_the_papers_weights(rng):
    w = rng.uniform(0.05, 1.0, 50)
    valid = rng.random(50) > 0.2
    np.testing.assert_array_equal(S.strength_weights(w, valid, 0.5), np.where(valid, w, 0.0))
    np.testing.assert_array_equal(S.strength_weights(w, valid, 0.0), valid.astype(float))
    np.testing.assert_allclose(S.strength_weights(w, valid, 1.0), np.where(valid, w * w, 0.0), rtol=1e-15)


def test_ik_sample_times_are_the_keys_and_their_thirds():
    knots = np.array([0.0, 30.0, 45.0, 90.0])
    t, rate = ik_sample_times(np.arange(91), knots, 60.0, every_frame=False)
    np.testing.assert_allclose(t, [0, 10, 20, 30, 35, 40, 45, 60, 75, 90])
    assert rate == pytest.approx(10 / 90 * 60.0)
    t, rate = ik_sample_times(np.arange(91), knots, 60.0, every_frame=True)
    np.testing.assert_array_equal(t, np.arange(91.0)) and rate == 60.0


def test_clipped_channels_never_leave_the_limits_between_keys(rng):
    """A B-spline lies in the convex hull of its coefficients: after clipping the coefficients, the curve sampled
    finely (between keys too) stays inside every joint's [low, high]; the root channels are untouched."""
    f = np.arange(300.0)
    lim = JointLimits.paper()
    lo, hi = lim.table[..., 0].reshape(-1), lim.table[..., 1].reshape(-1)
    x = np.concatenate([rng.standard_normal((300, 3)),
                        lo + (hi - lo) * (0.5 + 0.8 * np.sin(f[:, None] / 20.0 + rng.uniform(0, 6, 12)))], axis=1)
    sp = S.fit_lsq(f, x, np.ones(300), np.r_[np.arange(0, 299, 15.0), 299.0])
    assert np.any(sp(f)[:, 3:] > hi) and np.any(sp(f)[:, 3:] < lo)  # the fit overshoots: the clip has work to do
    clipped = clip_to_limits(sp, lim)
    fine = clipped(np.linspace(0, 299, 5000))
    assert np.all(fine[:, 3:] >= lo - 1e-9) and np.all(fine[:, 3:] <= hi + 1e-9)
    np.testing.assert_array_equal(clipped.c[:, :3], sp.c[:, :3])
