# SPDX-License-Identifier: GPL-3.0-or-later
"""core.solve.spline against independent references (design matrix + lstsq, naive loops, Bernstein) and invariants."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.interpolate import BSpline

from core.solve import spline as S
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


def _bezier_eval(p0, p1, p2, p3, u):
    v = 1.0 - u
    return v ** 3 * p0 + 3 * v * v * u * p1 + 3 * v * u * u * p2 + u ** 3 * p3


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
    s, _ = S.robust_fit(f, x, np.isfinite(x[:, 0]), FPS)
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
# Bezier keys and serialisation


def test_bezier_segments_equal_the_spline(rng):
    f = np.arange(500, dtype=float)
    x = _smooth_motion(f, rng, 4) + 0.01 * rng.standard_normal((500, 4))
    knots = np.unique(np.r_[0.0, np.sort(rng.choice(np.arange(3, 497), 40, replace=False)).astype(float), 499.0])
    s = S.fit_lsq(f, x, np.ones(500), knots)
    bz = s.to_bezier()
    np.testing.assert_array_equal(bz.time, s.keyframes)
    np.testing.assert_allclose(bz.value, s(bz.time), atol=1e-12)
    for i in range(bz.time.size - 1):
        tp = np.array([bz.time[i], bz.right_time[i], bz.left_time[i + 1], bz.time[i + 1]])
        vp = np.stack([bz.value[i], bz.right_value[i], bz.left_value[i + 1], bz.value[i + 1]])
        tau = np.linspace(tp[0], tp[3], 9)
        lo, hi = np.zeros(tau.size), np.ones(tau.size)
        for _ in range(80):  # time(u) is a cubic Bezier too: solve time(u) = tau by bisection
            mid = (lo + hi) / 2
            below = _bezier_eval(*tp, mid) < tau
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        u = (lo + hi) / 2
        val = _bezier_eval(*(vp[j][None, :] for j in range(4)), u[:, None])
        np.testing.assert_allclose(val, s(tau), atol=1e-9)
    # handles are aligned (the spline is C1): left and right slopes agree at every key
    sl = (bz.value - bz.left_value) / (bz.time - bz.left_time)[:, None]
    sr = (bz.right_value - bz.value) / (bz.right_time - bz.time)[:, None]
    np.testing.assert_allclose(sl, sr, atol=1e-12)


def test_to_dict_round_trips_through_json(rng):
    f = np.arange(100, dtype=float)
    s = S.fit_lsq(f, rng.standard_normal((100, 2)), np.ones(100), np.r_[0.0, 30.0, 61.0, 99.0])
    back = S.Spline.from_dict(json.loads(json.dumps(s.to_dict())))
    np.testing.assert_array_equal(back.t, s.t)
    np.testing.assert_array_equal(back.c, s.c)
    np.testing.assert_array_equal(back(f), s(f))


def test_spline_validation_names_the_problem():
    t = S.full_knots([0.0, 5.0, 10.0])
    with pytest.raises(InputError, match="needs 5 coefficients"):
        S.Spline(t, np.zeros((4, 1)))
    with pytest.raises(InputError, match="repeat its first and last knot"):
        S.Spline(np.r_[0.0, 0.0, 0.0, 5.0, 5.0, 10.0, 10.0, 10.0, 10.0], np.zeros((5, 1)))
    with pytest.raises(InputError, match="finite"):
        S.Spline(t, np.full((5, 1), np.nan))
    with pytest.raises(InputError, match=r"spline.json: a spline needs 'c'"):
        S.Spline.from_dict({"t": t.tolist()}, source="spline.json")
    with pytest.raises(InputError, match="must be numbers"):
        S.Spline.from_dict({"t": ["a"], "c": [[0]]})
    with pytest.raises(InputError, match="type must be 'bspline'"):
        S.Spline.from_dict({"type": "bezier", "t": [], "c": []})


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
    fits = [S.robust_fit(f, x, valid, FPS, error_bound=0.003)[0]]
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


def test_missing_samples_never_produce_nan(rng):
    f = np.arange(400, dtype=float)
    x = _smooth_motion(f, rng) + 0.003 * rng.standard_normal((400, 3))
    valid = rng.random(400) > 0.4
    valid[:50] = False
    valid[370:] = False
    valid[200:260] = False
    x[~valid] = np.nan
    s, w = S.robust_fit(f, x, valid, FPS)
    assert np.all(np.isfinite(s.c)) and np.all(np.isfinite(s(f)))
    assert np.all(w[~valid] == 0) and np.all(w[valid] > 0)
    assert s.keyframes[0] == 0 and s.keyframes[-1] == 399


# ---------------------------------------------------------------------------------------------------------------
# the error bound and the knot count


def test_noise_estimate_from_second_differences(rng):
    f = np.arange(3000, dtype=float)
    sig = np.array([0.002, 0.01, 0.0005])
    x = _smooth_motion(f, rng) + sig * rng.standard_normal((3000, 3))
    valid = rng.random(3000) > 0.1
    np.testing.assert_allclose(S.estimate_noise(x, valid), sig, rtol=0.08)
    eb = np.array([0.001, 0.002, 0.003])
    np.testing.assert_allclose(S.span_tolerance(x, valid, eb),
                               np.sqrt(eb ** 2 + S.estimate_noise(x, valid) ** 2), rtol=1e-12)
    assert np.all(S.estimate_noise(np.ones((2, 3)), np.ones(2, bool)) == 0)


def test_still_pose_gets_few_keys(rng):
    f = np.arange(600, dtype=float)                      # 10 s
    x = np.array([0.1, 0.2, 1.5]) + 0.002 * rng.standard_normal((600, 3))
    for eb in (0.005, 0.001):                            # even a bound below the noise: the noise term absorbs it
        s, _ = S.robust_fit(f, x, np.ones(600, bool), FPS, error_bound=eb)
        assert s.keyframes.size <= 1 + 10 // 2
        np.testing.assert_allclose(s(f), np.tile([0.1, 0.2, 1.5], (600, 1)), atol=0.002)


def _kick(f):
    tt = f / FPS
    return np.c_[0.6 * np.exp(-((tt - 5) / 0.12) ** 2), 0.05 * np.sin(tt), 0.1 + 0.3 * np.exp(-((tt - 5) / 0.15) ** 2)]


def test_fast_kick_gets_many_keys_and_meets_the_bound(rng):
    f = np.arange(600, dtype=float)
    truth = _kick(f)
    x = truth + 0.002 * rng.standard_normal(truth.shape)
    eb = 0.005
    w = S.paper_weights(x, np.ones(600, bool), FPS)
    knots = S.select_knots(f, x, w, FPS, eb)
    still = S.select_knots(f, np.tile(truth[0], (600, 1)) + 0.002 * rng.standard_normal((600, 3)), w, FPS, eb)
    assert knots.size >= 4 * still.size
    kick = (knots > 270) & (knots < 330)
    assert np.count_nonzero(kick) >= 8                  # the keys gather where the motion is
    s = S.fit_lsq(f, x, w, knots)
    # the documented criterion holds on every span that could still be split
    tol = S.span_tolerance(x, w > 0, eb)
    rms = S.span_rms(f, x, w, s)
    splittable = np.diff(knots) >= 4
    assert np.all((rms[splittable] <= tol) | np.isnan(rms[splittable]))
    # and the fit to the noise-free truth is within the bound
    err_rms = S.span_rms(f, truth, np.ones(600), s)
    assert np.nanmax(err_rms) <= eb
    assert np.abs(s(f) - truth).max() < 2 * eb


def test_error_bound_per_dimension(rng):
    f = np.arange(600, dtype=float)
    truth = _kick(f)
    x = truth + 0.002 * rng.standard_normal(truth.shape)
    w = S.paper_weights(x, np.ones(600, bool), FPS)
    loose = S.select_knots(f, x, w, FPS, [0.05, 0.05, 0.05])
    tight_x = S.select_knots(f, x, w, FPS, [0.003, 0.05, 0.05])
    assert tight_x.size > loose.size
    with pytest.raises(InputError, match="error_bound must be a positive number or 3"):
        S.select_knots(f, x, w, FPS, [0.01, 0.01])
    with pytest.raises(InputError, match="error_bound must be a positive"):
        S.select_knots(f, x, w, FPS, 0.0)


def test_min_spacing_is_respected(rng):
    f = np.arange(300, dtype=float)
    x = rng.standard_normal((300, 1))                    # white noise of unit size, bound tiny: refine to the limit
    knots = S.select_knots(f, x, np.ones(300), FPS, 1e-6, min_spacing_frames=3, max_spacing_s=1.0)
    assert np.diff(knots).min() >= 3


def test_second_pass_reweighting_helps_with_outliers():
    f = np.arange(1200, dtype=float)
    truth = np.c_[_kick(f)[:, 0], 0.3 * np.sin(2 * f / FPS), 0.1 + 0.3 * np.exp(-((f / FPS - 12) / 0.25) ** 2)]
    errs = {1: [], 2: []}
    for seed in range(2):
        rng = np.random.default_rng(seed)
        x = truth + 0.002 * rng.standard_normal(truth.shape)
        o = rng.choice(1200, 30, replace=False)
        x[o] += rng.normal(0, 0.05, (30, 3))
        for it in (1, 2):
            s, _ = S.robust_fit(f, x, np.ones(1200, bool), FPS, iterations=it)
            errs[it].append(np.sqrt(np.mean((s(f) - truth) ** 2)))
    assert np.mean(errs[2]) < 0.8 * np.mean(errs[1])


def test_fixed_knots_skip_the_selection(rng):
    f = np.arange(200, dtype=float)
    x = _smooth_motion(f, rng)
    s, w = S.robust_fit(f, x, np.ones(200, bool), FPS, knots=[0.0, 50.0, 120.0, 199.0], iterations=1)
    np.testing.assert_array_equal(s.keyframes, [0.0, 50.0, 120.0, 199.0])
    np.testing.assert_allclose(w, S.paper_weights(x, np.ones(200, bool), FPS))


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
    with pytest.raises(InputError, match="iterations must be an integer >= 1"):
        S.robust_fit(f, x, np.ones(20, bool), FPS, iterations=0)
    with pytest.raises(InputError, match="min_spacing_frames must be a positive number"):
        S.select_knots(f, x, w, FPS, 0.01, min_spacing_frames=0)
