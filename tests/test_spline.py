# SPDX-License-Identifier: GPL-3.0-or-later
"""core.solver.spline and core.curve against independent references (design matrix + lstsq, naive loops) and
invariants; the shipped adaptive-knot fit is tested in test_targets.py."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.interpolate import BSpline

from core import curve
from core.solver import spline as S
from core.errors import CaptureError, InputError

FPS = 60.0


def _naive_paper_weights(x, valid, k, big_k):
    """The definition, one sample at a time."""
    n = x.shape[0]
    ok = valid & np.all(np.isfinite(x), axis=1)
    d = np.full(n, np.nan)
    for j in range(n):
        if not ok[j]:
            continue
        vals = [np.linalg.norm(x[i] - x[j]) for i in range(max(0, j - k), min(n, j + k + 1)) if i != j and ok[i]]
        if vals:
            d[j] = np.mean(vals)
    out = np.zeros(n)
    for j in range(n):
        if not ok[j]:
            continue
        if np.isnan(d[j]):
            out[j] = 1.0
            continue
        vals = [d[i] for i in range(max(0, j - big_k), min(n, j + big_k + 1)) if not np.isnan(d[i])]
        big_d = np.mean(vals)
        w = d[j] / big_d if big_d > 0 else 0.0
        out[j] = 1.0 / (w + 1.0)
    return out


def _dense_lsq(frames, x, weights, knots):
    """Weighted LSQ with scipy's design matrix and a dense lstsq."""
    t = S.full_knots(knots)
    use = weights > 0
    a = BSpline.design_matrix(frames[use], t, 3).toarray()
    sw = np.sqrt(weights[use])
    c, *_ = np.linalg.lstsq(a * sw[:, None], x[use] * sw[:, None], rcond=None)
    return c


def _smooth_motion(f, rng, dims=3):
    tt = f / FPS
    out = np.zeros((f.size, dims))
    for d in range(dims):
        for _ in range(3):
            out[:, d] += rng.uniform(0.02, 0.1) * np.sin(2 * np.pi * rng.uniform(0.1, 0.6) * tt + rng.uniform(0, 6))
    return out


# ---------------------------------------------------------------------------------------------------------------
# basis, exactness, reference solves


def test_basis_sums_to_one_and_matches_scipy(rng):
    knots = np.unique(np.r_[0.0, np.sort(rng.uniform(0, 50, 12)), 50.0])
    t = S.full_knots(knots)
    x = np.r_[rng.uniform(0, 50, 400), knots]
    first, vals = S.basis_values(t, x)
    np.testing.assert_allclose(vals.sum(axis=1), 1.0, atol=1e-13)
    assert np.all(vals >= -1e-15)
    dense = np.zeros((x.size, t.size - 4))
    for a in range(4):
        dense[np.arange(x.size), first + a] = vals[:, a]
    np.testing.assert_allclose(dense, BSpline.design_matrix(x, t, 3).toarray(), atol=1e-13)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fit_lsq_equals_dense_least_squares(seed):
    rng = np.random.default_rng(seed)
    f = np.arange(300, dtype=float)
    x = np.cumsum(rng.standard_normal((300, 4)), axis=0)
    knots = np.r_[0.0, np.sort(rng.choice(np.arange(3, 147), 25, replace=False)) * 2.0, 299.0]  # >= 2 apart
    for w in (np.ones(300), rng.uniform(0.05, 1.0, 300)):
        s = S.fit_lsq(f, x, w, knots)
        np.testing.assert_array_equal(s.keyframes, knots)
        np.testing.assert_allclose(s.c, _dense_lsq(f, x, w, knots), atol=1e-9, rtol=0)


def test_fit_lsq_with_isolated_missing_samples_is_plain_lsq(rng):
    f = np.arange(200, dtype=float)
    x = np.cumsum(rng.standard_normal((200, 3)), axis=0)
    w = rng.uniform(0.2, 1.0, 200)
    miss = rng.choice(np.arange(2, 198, 3), 20, replace=False)   # never two in a row: no gap to bridge
    w[miss] = 0.0
    x[miss] = np.nan
    knots = np.r_[np.arange(0, 199, 8.0), 199.0]
    s = S.fit_lsq(f, x, w, knots)
    assert np.all(np.isfinite(s.c))
    np.testing.assert_allclose(s.c, _dense_lsq(f, np.nan_to_num(x), w, s.keyframes), atol=1e-9, rtol=0)


def test_constant_passes_unchanged_with_any_weights_and_gaps(rng):
    f = np.arange(400, dtype=float)
    x = np.tile([0.3, -1.2, 7.0], (400, 1))
    w = rng.uniform(0.0, 1.0, 400)
    w[100:160] = 0.0     # a 1 s gap: the bridge penalty is active and must not disturb a constant
    x[100:160] = np.nan
    for knots in (np.r_[0.0, 399.0], np.r_[np.arange(0, 399, 3.0), 399.0],
                  np.r_[0.0, np.sort(rng.uniform(1, 398, 30)), 399.0]):
        s = S.fit_lsq(f, x, w, np.unique(knots))
        np.testing.assert_allclose(s(f), np.tile([0.3, -1.2, 7.0], (400, 1)), atol=1e-10)


def test_linear_passes_unchanged_across_a_gap(rng):
    f = np.arange(300, dtype=float)
    x = np.c_[0.01 * f - 1.0, -0.003 * f]
    w = rng.uniform(0.1, 1.0, 300)
    w[120:150] = 0.0
    s = S.fit_lsq(f, x, w, np.r_[np.arange(0, 299, 2.0), 299.0])
    np.testing.assert_allclose(s(f), x, atol=1e-9)


def test_cubic_polynomial_is_reproduced_exactly(rng):
    f = np.arange(0, 250, dtype=float)
    u = f / 250.0
    x = np.c_[1 + 2 * u - 3 * u ** 2 + 4 * u ** 3, -u ** 3 + 0.5 * u]
    w = rng.uniform(0.01, 1.0, f.size)
    knots = np.unique(np.r_[0.0, np.sort(rng.choice(np.arange(5, 245), 20, replace=False)).astype(float), 249.0])
    s = S.fit_lsq(f, x, w, knots)
    xe = np.linspace(0, 249, 1001)
    ue = xe / 250.0
    np.testing.assert_allclose(s(xe), np.c_[1 + 2 * ue - 3 * ue ** 2 + 4 * ue ** 3, -ue ** 3 + 0.5 * ue], atol=1e-10)
    np.testing.assert_allclose(s(xe, nu=1)[:, 0], (2 - 6 * ue + 12 * ue ** 2) / 250.0, atol=1e-11)


# ---------------------------------------------------------------------------------------------------------------
# the paper's weights


@pytest.mark.parametrize("fps,local,wide", [(60.0, 0.05, 0.5), (30.0, 0.1, 0.3), (25.0, 0.02, 0.2)])
def test_paper_weights_equal_the_naive_definition(fps, local, wide):
    rng = np.random.default_rng(int(fps))
    x = np.cumsum(rng.standard_normal((180, 3)), axis=0)
    x[rng.choice(180, 12, replace=False)] += rng.normal(0, 8, (12, 3))
    x[rng.choice(180, 15, replace=False), 1] = np.nan
    valid = rng.random(180) > 0.1
    valid[40:47] = False
    valid[100] = True
    k, big_k = S.window_sizes(fps, local, wide)
    got = S.paper_weights(x, valid, fps, local, wide)
    np.testing.assert_allclose(got, _naive_paper_weights(x, valid, k, big_k), rtol=1e-10, atol=1e-12)
    assert np.all(got[~(valid & np.all(np.isfinite(x), axis=1))] == 0)


def test_window_sizes_follow_the_documented_rounding():
    assert S.window_sizes(60, 0.05, 0.5) == (3, 30)
    assert S.window_sizes(30, 0.05, 0.5) == (2, 15)
    assert S.window_sizes(10, 0.01, 0.01) == (1, 1)
    with pytest.raises(InputError, match="fps must be a positive number"):
        S.window_sizes(0)


def test_paper_weights_with_frame_gaps_count_frames():
    rng = np.random.default_rng(5)
    x = rng.standard_normal((50, 2))
    frames = np.r_[np.arange(0, 20), np.arange(30, 60)]
    dense = np.full((60, 2), np.nan)
    dense[frames] = x
    got = S.paper_weights(x, np.ones(50, bool), 60.0, frames=frames)
    ref = S.paper_weights(dense, np.isfinite(dense[:, 0]), 60.0)[frames]
    np.testing.assert_allclose(got, ref, rtol=1e-12)


def test_an_outlier_gets_a_low_weight_and_pulls_the_fit_less(rng):
    f = np.arange(240, dtype=float)
    truth = np.c_[0.2 * np.sin(f / 40.0), 0.1 * np.cos(f / 30.0), 0.05 * f / 240]
    x = truth + 0.002 * rng.standard_normal(truth.shape)
    x[120] += [0.15, -0.1, 0.12]
    w = S.paper_weights(x, np.ones(240, bool), FPS)
    assert w[120] < 0.5 * np.min(np.r_[w[115:120], w[121:126]])
    assert w[120] < 0.2
    knots = np.r_[np.arange(0, 239, 10.0), 239.0]
    pulled_robust = np.linalg.norm(S.fit_lsq(f, x, w, knots)(f[120:121]) - truth[120])
    pulled_uniform = np.linalg.norm(S.fit_lsq(f, x, np.ones(240), knots)(f[120:121]) - truth[120])
    assert pulled_robust < 0.5 * pulled_uniform


# ---------------------------------------------------------------------------------------------------------------
# serialisation


def test_to_dict_round_trips_through_json(rng):
    f = np.arange(100, dtype=float)
    s = S.fit_lsq(f, rng.standard_normal((100, 2)), np.ones(100), np.r_[0.0, 30.0, 61.0, 99.0])
    back = curve.Spline.from_dict(json.loads(json.dumps(s.to_dict())))
    np.testing.assert_array_equal(back.t, s.t)
    np.testing.assert_array_equal(back.c, s.c)
    np.testing.assert_array_equal(back(f), s(f))


def test_spline_validation_names_the_problem():
    t = S.full_knots([0.0, 5.0, 10.0])
    with pytest.raises(InputError, match="needs 5 coefficients"):
        curve.Spline(t, np.zeros((4, 1)))
    with pytest.raises(InputError, match="repeat its first and last knot"):
        curve.Spline(np.r_[0.0, 0.0, 0.0, 5.0, 5.0, 10.0, 10.0, 10.0, 10.0], np.zeros((5, 1)))
    with pytest.raises(InputError, match="finite"):
        curve.Spline(t, np.full((5, 1), np.nan))
    with pytest.raises(InputError, match=r"spline.json: a spline needs 'c'"):
        curve.Spline.from_dict({"t": t.tolist()}, source="spline.json")
    with pytest.raises(InputError, match="must be numbers"):
        curve.Spline.from_dict({"t": ["a"], "c": [[0]]})
    with pytest.raises(InputError, match="type must be 'bspline'"):
        curve.Spline.from_dict({"type": "bezier", "t": [], "c": []})


# ---------------------------------------------------------------------------------------------------------------
# missing data, gaps, the knot guard


@pytest.mark.parametrize("seed", range(6))
def test_guarded_knots_always_give_a_full_rank_design(seed):
    rng = np.random.default_rng(seed)
    f = np.arange(300, dtype=float)
    w = np.ones(300)
    for _ in range(rng.integers(1, 6)):       # random gaps, some long, some at the ends
        a = rng.integers(0, 290)
        w[a:a + rng.integers(1, 80)] = 0.0
    w[rng.random(300) < 0.3] = 0.0
    if w.sum() < 4:
        w[::50] = 1.0
    knots = np.unique(np.r_[0.0, rng.choice(np.arange(1, 299), rng.integers(5, 150), replace=False), 299.0])
    x = np.where(w[:, None] > 0, rng.standard_normal((300, 3)), np.nan)
    s = S.fit_lsq(f, x, w, knots)
    assert np.all(np.isfinite(s.c))
    a = BSpline.design_matrix(f[w > 0], s.t, 3).toarray()
    assert np.linalg.matrix_rank(a) == a.shape[1]    # Schoenberg-Whitney holds for the kept knots


@pytest.mark.parametrize("n_valid", [1, 2, 3])
def test_very_few_samples_give_the_interpolating_low_degree_polynomial(n_valid):
    f = np.arange(50, dtype=float)
    x = np.full((50, 2), np.nan)
    idx = np.array([5, 20, 41])[:n_valid]
    x[idx] = [[1.0, 2.0], [3.0, -1.0], [0.0, 0.5]][:n_valid]
    w = np.isfinite(x[:, 0]).astype(float)
    s = S.fit_lsq(f, x, w, np.r_[0.0, 10.0, 25.0, 49.0])
    assert np.all(np.isfinite(s.c)) and s.keyframes.tolist() == [0.0, 49.0]
    np.testing.assert_allclose(s(f[idx]), x[idx], atol=1e-12)
    if n_valid == 1:
        np.testing.assert_allclose(s(f), np.tile(x[5], (50, 1)), atol=1e-12)


def test_a_half_second_gap_is_bridged_smoothly(rng):
    f = np.arange(600, dtype=float)
    truth = np.c_[0.3 * np.sin(2 * np.pi * 0.5 * f / FPS), 0.2 * np.cos(2 * np.pi * 0.8 * f / FPS), 0.1 * f / 600]
    x = truth + 0.002 * rng.standard_normal(truth.shape)
    g0, g1 = 300, 330
    valid = np.ones(600, bool)
    valid[g0:g1] = False
    x[g0:g1] = np.nan
    gap = f[g0:g1]
    near = np.r_[g0 - 30:g0, g1:g1 + 30]
    fits = []
    for step in (2, 3, 5, 10):  # dense knots too: the edges must not fling the bridge away
        fits.append(S.fit_lsq(f, x, valid.astype(float), np.r_[np.arange(0, 599, step, dtype=float), 599.0]))
    for s in fits:
        y = s(gap)
        assert np.all(np.isfinite(s.c))
        assert np.abs(y - truth[g0:g1]).max() < 0.025          # metres; a cubic Hermite of the truth is 8 mm off
        lo, hi = np.nanmin(x[near], axis=0), np.nanmax(x[near], axis=0)
        assert np.all(y > lo - 0.02) and np.all(y < hi + 0.02)  # no excursion beyond the surrounding data
        acc_gap = np.abs(s(gap, nu=2)).max(axis=0)
        acc_truth = np.abs(np.diff(truth[g0 - 60:g1 + 60], 2, axis=0)).max(axis=0)
        assert np.all(acc_gap < 3 * acc_truth + 1e-4)         # no oscillation: curvature of the motion's order


# ---------------------------------------------------------------------------------------------------------------
# the noise level


def test_noise_estimate_from_second_differences(rng):
    f = np.arange(3000, dtype=float)
    sig = np.array([0.002, 0.01, 0.0005])
    x = _smooth_motion(f, rng) + sig * rng.standard_normal((3000, 3))
    valid = rng.random(3000) > 0.1
    np.testing.assert_allclose(S.estimate_noise(x, valid), sig, rtol=0.08)
    assert np.all(S.estimate_noise(np.ones((2, 3)), np.ones(2, bool)) == 0)


# ---------------------------------------------------------------------------------------------------------------
# validators


def test_validators_name_the_problem(rng):
    f = np.arange(20, dtype=float)
    x = rng.standard_normal((20, 3))
    w = np.ones(20)
    with pytest.raises(InputError, match=r"x must have shape \(20, D\)"):
        S.fit_lsq(f, x[:10], w, [0.0, 19.0])
    with pytest.raises(InputError, match=r"weights must have shape \(20,\)"):
        S.fit_lsq(f, x, w[:5], [0.0, 19.0])
    with pytest.raises(InputError, match="weights must be finite and >= 0"):
        S.fit_lsq(f, x, -w, [0.0, 19.0])
    with pytest.raises(InputError, match="frames must increase strictly: frame 5 at index 5"):
        S.fit_lsq(np.r_[f[:6], 5.0, f[7:]], x, w, [0.0, 19.0])
    with pytest.raises(InputError, match="knots must be at least 2 finite, strictly increasing"):
        S.fit_lsq(f, x, w, [0.0, 10.0, 10.0, 19.0])
    with pytest.raises(InputError, match=r"the knots \[2, 19\] must cover the samples \[0, 19\]"):
        S.fit_lsq(f, x, w, [2.0, 19.0])
    with pytest.raises(CaptureError, match="every sample is missing"):
        S.fit_lsq(f, x, np.zeros(20), [0.0, 19.0])
    with pytest.raises(InputError, match=r"valid must have shape \(20,\)"):
        S.paper_weights(x, np.ones(3, bool), FPS)
