# SPDX-License-Identifier: GPL-3.0-or-later
"""The fits behind every curve of the solve: the paper's robust weights, the noise level and the weighted least-squares cubic B-spline on given knots (docs/spline.md)."""

from __future__ import annotations

import math
import numpy as np
from scipy.interpolate import BSpline
from scipy.linalg import solveh_banded
from scipy.sparse import csr_matrix

from ..curve import DEGREE, Spline
from ..errors import CaptureError, InputError

LOCAL_WINDOW_S = 0.05
"""Default half-width of the paper's local window, seconds (k = round(0.05 fps) samples, at least 1)."""

WIDE_WINDOW_S = 0.5
"""Default half-width of the paper's wide window, seconds (K = round(0.5 fps) samples, at least k)."""

GAP_FACTOR = 2.0
"""A stretch without usable samples longer than this many median sample spacings is a gap to bridge."""

BRIDGE_TAU = 2.0
"""Stiffness of the gap bridge: ``lambda = rho tau^4`` with tau = BRIDGE_TAU median sample spacings."""

BRIDGE_MARGIN = 0.25
"""The bridge penalty covers the gap and this fraction of its length on either side."""

MAD_TO_SIGMA = 1.482602218505602
"""1 / Phi^-1(3/4): the median absolute deviation of a normal variable times this is its sigma."""


# ----------------------------------------------------------------------------------------------------------------
# Input checks


def _check_frames(frames) -> np.ndarray:
    f = np.asarray(frames, dtype=np.float64)
    if f.ndim != 1 or f.size == 0:
        raise InputError(f"frames must have shape (F,) with F >= 1, got {f.shape}")
    if not np.all(np.isfinite(f)):
        raise InputError("frames must be finite numbers")
    if f.size > 1 and np.any(np.diff(f) <= 0):
        i = int(np.argmax(np.diff(f) <= 0))
        raise InputError(f"frames must increase strictly: frame {f[i]:g} at index {i} is followed by {f[i + 1]:g}")
    return f


def _check_values(x, n: int, name: str = "x") -> np.ndarray:
    v = np.asarray(x, dtype=np.float64)
    if v.ndim == 1:
        v = v[:, None]
    if v.ndim != 2 or v.shape[0] != n or v.shape[1] < 1:
        raise InputError(f"{name} must have shape ({n}, D), got {np.shape(x)}")
    return v


def _check_weights(weights, n: int) -> np.ndarray:
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (n,):
        raise InputError(f"weights must have shape ({n},), got {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise InputError("weights must be finite and >= 0 (0 = missing)")
    return w


def _check_valid(valid, n: int) -> np.ndarray:
    v = np.asarray(valid)
    if v.shape != (n,):
        raise InputError(f"valid must have shape ({n},), got {v.shape}")
    return v.astype(bool)


def _check_positive(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(value) or value <= 0:
        raise InputError(f"{name} must be a positive number, got {value!r}")
    return float(value)


# ----------------------------------------------------------------------------------------------------------------
# The paper's weights and the noise level


def window_sizes(fps: float, local_window_s: float = LOCAL_WINDOW_S,
                 wide_window_s: float = WIDE_WINDOW_S) -> tuple[int, int]:
    """Half-widths (k, K) in samples: ``k = max(1, round(local s * fps))``, ``K = max(k, round(wide s * fps))``."""
    fps = _check_positive(fps, "fps")
    _check_positive(local_window_s, "local_window_s")
    _check_positive(wide_window_s, "wide_window_s")
    k = max(1, int(round(local_window_s * fps)))
    return k, max(k, int(round(wide_window_s * fps)))


def _window_sum(v: np.ndarray, half: int) -> np.ndarray:
    """Sum of v over [j - half, j + half] clipped to the array, for every j (cumulative sums)."""
    n = v.shape[0]
    cs = np.concatenate([np.zeros(1), np.cumsum(v)])
    j = np.arange(n)
    return cs[np.minimum(j + half + 1, n)] - cs[np.maximum(j - half, 0)]


def _dense_grid(frames: np.ndarray | None, n: int) -> np.ndarray | None:
    """Index of each sample on a dense integer frame grid, or None when samples are taken as consecutive."""
    if frames is None:
        return None
    f = _check_frames(frames)
    if f.size != n:
        raise InputError(f"frames must have shape ({n},), got {f.shape}")
    if np.any(f != np.round(f)):
        return None
    span = int(f[-1] - f[0]) + 1
    if span == n or span > 8 * n + 1024:
        return None
    return (f - f[0]).astype(np.int64)


def paper_weights(x, valid, fps: float, local_window_s: float = LOCAL_WINDOW_S,
                  wide_window_s: float = WIDE_WINDOW_S, frames=None) -> np.ndarray:
    """The paper's robust sample weights ``1 / (w_j + 1)``.

    ``d_j = mean_{i in [j-k, j+k], i != j, valid} |x_i - x_j|`` (Euclidean norm over D),
    ``D_j = mean_{i in [j-K, j+K], valid, d_i defined} d_i``, ``w_j = d_j / D_j`` (0 when D_j = 0
    or when j has no valid neighbour in its local window), weight 0 for missing samples.
    Windows are clipped at the ends of the take.

    Parameters
    ----------
    x : array, shape (F, D) or (F,)
        Samples (metres, degrees, ...); NaN = missing.
    valid : array of bool, shape (F,)
        False = missing (as NaN does).
    fps : float
        Frames per second, to turn the windows into samples (see window_sizes).
    local_window_s, wide_window_s : float, seconds
        Half-widths of the local window (k) and the wide window (K).
    frames : array of int, shape (F,), optional
        Frame numbers. When given and integer with gaps, the windows count frames, not samples
        (absent frames are missing). Without it the samples are taken as consecutive frames.

    Returns
    -------
    weights : array, shape (F,), in (0, 1] for valid samples, 0 for missing ones
    """
    v = np.asarray(x, dtype=np.float64)
    if v.ndim == 1:
        v = v[:, None]
    if v.ndim != 2 or v.shape[0] < 1:
        raise InputError(f"x must have shape (F, D), got {np.shape(x)}")
    n = v.shape[0]
    ok = _check_valid(valid, n) & np.all(np.isfinite(v), axis=1)
    k, big_k = window_sizes(fps, local_window_s, wide_window_s)
    grid = _dense_grid(frames, n)
    if grid is not None:
        dense = np.full((int(grid[-1]) + 1, v.shape[1]), np.nan)
        dense[grid] = v
        dense_ok = np.zeros(dense.shape[0], dtype=bool)
        dense_ok[grid] = ok
        return _paper_weights_dense(dense, dense_ok, k, big_k)[grid]
    return _paper_weights_dense(v, ok, k, big_k)


def _paper_weights_dense(v: np.ndarray, ok: np.ndarray, k: int, big_k: int) -> np.ndarray:
    n = v.shape[0]
    vz = np.where(ok[:, None], v, 0.0)
    total = np.zeros(n)
    count = np.zeros(n)
    for o in range(1, min(k, n - 1) + 1):  # a loop over window offsets (k of them), not over frames
        both = ok[o:] & ok[:-o]
        dist = np.where(both, np.linalg.norm(vz[o:] - vz[:-o], axis=1), 0.0)
        total[:-o] += dist
        total[o:] += dist
        count[:-o] += both
        count[o:] += both
    defined = ok & (count > 0)
    d = np.where(defined, total / np.maximum(count, 1), 0.0)
    d_sum = np.maximum(_window_sum(d, big_k), 0.0)
    d_cnt = _window_sum(defined.astype(np.float64), big_k)
    d_mean = np.where(d_cnt > 0, d_sum / np.maximum(d_cnt, 1), 0.0)
    w = np.where(defined & (d_mean > 0), d / np.where(d_mean > 0, d_mean, 1.0), 0.0)
    return np.where(ok, 1.0 / (w + 1.0), 0.0)


def strength_weights(weights: np.ndarray, valid: np.ndarray, strength: float) -> np.ndarray:
    """Filter strength s in [0, 1] as an exponent on the paper's weights: ``weight ** (2 s)``, 0 where not valid.

    s = 0.5 is the paper exactly (1 / (w_j + 1)); s = 0 is plain least squares; s = 1 squares the weights."""
    return np.where(valid, np.power(np.maximum(weights, 1e-12), 2.0 * strength), 0.0)


def estimate_noise(x, valid) -> np.ndarray:
    """Noise level per dimension from the second differences: ``sigma = 1.4826 MAD(x[j+1] - 2x[j] + x[j-1]) / sqrt(6)``.

    Only triples of consecutive valid samples count; white noise of deviation sigma gives second
    differences of deviation sqrt(6) sigma, and the MAD (about the median) ignores the minority of
    samples where the motion itself accelerates. Fewer than 3 triples: sigma = 0.

    Parameters
    ----------
    x : array, shape (F, D)
    valid : array of bool, shape (F,)

    Returns
    -------
    sigma : array, shape (D,), the units of x
    """
    v = np.asarray(x, dtype=np.float64)
    if v.ndim == 1:
        v = v[:, None]
    ok = _check_valid(valid, v.shape[0]) & np.all(np.isfinite(v), axis=1)
    if v.shape[0] < 3:
        return np.zeros(v.shape[1])
    trip = ok[2:] & ok[1:-1] & ok[:-2]
    if np.count_nonzero(trip) < 3:
        return np.zeros(v.shape[1])
    d2 = (v[2:] - 2.0 * v[1:-1] + v[:-2])[trip]
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return MAD_TO_SIGMA * mad / math.sqrt(6.0)


# ----------------------------------------------------------------------------------------------------------------
# Weighted least squares


def full_knots(knots, k: int = DEGREE) -> np.ndarray:
    """The clamped knot vector: first and last of ``knots`` repeated k + 1 times, the interior ones once."""
    b = np.asarray(knots, dtype=np.float64)
    return np.concatenate([np.full(k, b[0]), b, np.full(k, b[-1])])


def basis_values(t: np.ndarray, x: np.ndarray, k: int = DEGREE) -> tuple[np.ndarray, np.ndarray]:
    """The k + 1 non-zero B-spline basis values at each x (Cox-de Boor, vectorised over x).

    Returns
    -------
    first : array of int, shape (N,)
        Index of the first non-zero basis function at each x.
    values : array, shape (N, k + 1)
        ``B_{first + a}(x)`` for a = 0..k; the rows sum to one.
    """
    n_coef = t.size - k - 1
    mu = np.clip(np.searchsorted(t, x, side="right") - 1, k, n_coef - 1)
    vals = np.zeros((x.size, k + 1))
    vals[:, 0] = 1.0
    left = np.zeros((x.size, k + 1))
    right = np.zeros((x.size, k + 1))
    for j in range(1, k + 1):
        left[:, j] = x - t[mu + 1 - j]
        right[:, j] = t[mu + j] - x
        saved = np.zeros(x.size)
        for r in range(j):
            den = right[:, r + 1] + left[:, j - r]
            temp = vals[:, r] / np.where(den != 0, den, 1.0)
            vals[:, r] = saved + right[:, r + 1] * temp
            saved = left[:, j - r] * temp
        vals[:, j] = saved
    return mu - k, vals


def _guard_knots(sites: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """Remove interior knots until the Schoenberg-Whitney conditions hold for the sites.

    Kept: the greedy chain of knots from the first one such that every span holds at least one site
    strictly inside it (the end spans also count sites on their outer end), then, while fewer than
    (spans + 3) sites are counted, the interior knot between the two emptiest spans goes. Under these
    two conditions every cubic basis function can be given its own site in its support (docs/spline.md).
    """
    b = knots
    if b.size > 2:
        first = np.searchsorted(sites, b, side="right")     # first site strictly after each knot
        first[0] = 0                                       # the first span is closed on the left
        has_next = first < sites.size
        nxt_site = sites[np.minimum(first, sites.size - 1)]
        nxt_knot = np.searchsorted(b, nxt_site, side="right")  # first knot strictly after that site
        inside_ok = has_next[:-1] & (nxt_knot[:-1] == np.arange(1, b.size))
        if not np.all(inside_ok):
            keep = [0]
            j = 0
            last = b.size - 1
            while True:  # one step per kept knot, only when some span is empty
                if not has_next[j] or nxt_site[j] >= b[last] or nxt_knot[j] >= last:
                    break
                j = int(nxt_knot[j])
                keep.append(j)
            if keep[-1] != 0 and not (sites[-1] > b[keep[-1]]):
                keep.pop()   # the last span would be empty: merge it into the one before
            keep.append(last)
            b = b[keep]
    while b.size > 2:
        counted = _sites_per_span(sites, b)
        if counted.sum() >= (b.size - 1) + DEGREE:
            break
        pair = counted[:-1] + counted[1:]
        b = np.delete(b, int(np.argmin(pair)) + 1)
    return b


def _sites_per_span(sites: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sites strictly inside each span, plus those on the two outer ends."""
    lo = np.searchsorted(sites, b[:-1], side="right")
    hi = np.searchsorted(sites, b[1:], side="left")
    cnt = (hi - lo).astype(np.int64)
    cnt[0] += np.count_nonzero(sites == b[0])
    cnt[-1] += np.count_nonzero(sites == b[-1])
    return cnt


def _accumulate(ab: np.ndarray, first: np.ndarray, vals: np.ndarray, wts: np.ndarray) -> None:
    """Add ``sum_i wts_i B(x_i) B(x_i)^T`` to the banded matrix ab (LAPACK lower form: ab[e - a, col a])."""
    n_coef = ab.shape[1]
    wv = vals * wts[:, None]
    for a in range(vals.shape[1]):
        for e in range(a, vals.shape[1]):
            ab[e - a] += np.bincount(first + a, weights=wv[:, a] * vals[:, e], minlength=n_coef)[:n_coef]


def _bridge_spans(b: np.ndarray, sites: np.ndarray) -> tuple[np.ndarray, float]:
    """The spans to stiffen around gaps, and the median sample spacing.

    A gap is a stretch (a, e) between consecutive usable samples longer than GAP_FACTOR median
    spacings; every span overlapping ``(a - BRIDGE_MARGIN (e - a), e + BRIDGE_MARGIN (e - a))`` is returned.
    """
    if sites.size < 2:
        return np.zeros(0, dtype=np.int64), 1.0
    step = np.diff(sites)
    med = float(np.median(step))
    gap = np.nonzero(step > GAP_FACTOR * med)[0]
    if gap.size == 0:
        return np.zeros(0, dtype=np.int64), med
    a, e = sites[gap], sites[gap + 1]
    margin = BRIDGE_MARGIN * (e - a)
    lo = np.clip(np.searchsorted(b, a - margin, side="right") - 1, 0, b.size - 2)
    hi = np.clip(np.searchsorted(b, e + margin, side="left") - 1, 0, b.size - 2)
    marks = np.zeros(b.size, dtype=np.int64)
    np.add.at(marks, lo, 1)
    np.add.at(marks, hi + 1, -1)
    return np.nonzero(np.cumsum(marks)[:b.size - 1] > 0)[0], med


def _add_bridge_penalty(ab: np.ndarray, t: np.ndarray, spans: np.ndarray, lam: float) -> None:
    """Add ``lam * integral over each given span of |s''|^2`` to the banded normal matrix.

    s'' is linear on a span, so 2-point Gauss-Legendre quadrature is exact.
    """
    k = DEGREE
    n_coef = t.size - k - 1
    b = t[k:t.size - k]
    # one BSpline whose column a sums the basis functions with index = a (mod k + 1): on one span the
    # k + 1 non-zero ones have distinct residues, so its second derivative gives each of them
    sel = np.zeros((n_coef, k + 1))
    sel[np.arange(n_coef), np.arange(n_coef) % (k + 1)] = 1.0
    gauss = (np.array([-1.0, 1.0]) / math.sqrt(3.0) + 1.0) / 2.0
    h = b[spans + 1] - b[spans]
    pts = (b[spans][:, None] + h[:, None] * gauss).reshape(-1)
    d2 = BSpline(t, sel, k)(pts, nu=2)
    first = np.repeat(spans, 2)                    # span j of b is [t[j + k], t[j + k + 1]]: B_j .. B_{j+k}
    vals = np.stack([d2[np.arange(pts.size), (first + a) % (k + 1)] for a in range(k + 1)], axis=1)
    _accumulate(ab, first, vals, np.repeat(lam * h / 2.0, 2))


def _design(first: np.ndarray, vals: np.ndarray, n_coef: int) -> csr_matrix:
    """The sparse design matrix (N, n_coef) from basis_values."""
    n, kk = vals.shape
    cols = (first[:, None] + np.arange(kk)).reshape(-1)
    return csr_matrix((vals.reshape(-1), cols, np.arange(0, n * kk + 1, kk)), shape=(n, n_coef))


def _solve_weighted(t: np.ndarray, xs: np.ndarray, ys: np.ndarray, ws: np.ndarray,
                    bridge: bool = True) -> np.ndarray:
    """Minimise ``sum_i ws_i |ys_i - s(xs_i)|^2`` (+ the bridge penalty) by the banded normal equations.

    Returns the coefficients, shape (n_coef, D).
    """
    k = DEGREE
    n_coef = t.size - k - 1
    first, vals = basis_values(t, xs, k)
    ab = np.zeros((k + 1, n_coef))
    _accumulate(ab, first, vals, ws)
    design = _design(first, vals, n_coef)
    rhs = np.asarray(design.T @ (ys * ws[:, None]))
    spans, med = _bridge_spans(t[k:t.size - k], xs) if bridge else (np.zeros(0, dtype=np.int64), 1.0)
    if spans.size:
        # lambda = rho tau^4 with rho = weight per frame (mean weight / spacing), tau = BRIDGE_TAU spacings
        _add_bridge_penalty(ab, t, spans, float(np.mean(ws)) / med * (BRIDGE_TAU * med) ** 4)
    return solveh_banded(ab, rhs, lower=True, check_finite=False)


def fit_lsq(frames, x, weights, knots) -> Spline:
    """Weighted least-squares cubic B-spline: minimises ``sum_j weights_j |x_j - s(frames_j)|^2``.

    Samples with weight 0 or a NaN are ignored. Interior knots are removed where they would leave
    the problem singular (the Schoenberg-Whitney guard: every span keeps a sample strictly inside,
    and there are at least as many samples as coefficients); the returned spline's keyframes show
    the knots kept. Where samples are missing for more than GAP_FACTOR median spacings, the spans
    over the gap and BRIDGE_MARGIN of its length on each side get the curvature penalty
    ``lambda * integral |s''|^2`` with ``lambda = rho tau^4`` (rho: mean weight per frame, tau =
    BRIDGE_TAU median spacings), so the gap is bridged smoothly whatever the knot density; without
    such gaps the fit is the plain weighted least squares. With fewer than 4 usable frames the spline
    is the polynomial of degree (count - 1) through them, on one span.

    Parameters
    ----------
    frames : array, shape (F,), frames, strictly increasing
    x : array, shape (F, D) or (F,)
    weights : array, shape (F,), >= 0
    knots : array, shape (K,), frames, strictly increasing, K >= 2
        The distinct knots (keyframes), covering every frame with a positive weight.

    Returns
    -------
    Spline with D dimensions
    """
    f = _check_frames(frames)
    v = _check_values(x, f.size)
    w = _check_weights(weights, f.size)
    b = np.asarray(knots, dtype=np.float64).reshape(-1)
    if b.size < 2 or not np.all(np.isfinite(b)) or np.any(np.diff(b) <= 0):
        raise InputError(f"knots must be at least 2 finite, strictly increasing frame times, got {b.size}")
    use = (w > 0) & np.all(np.isfinite(v), axis=1)
    if not np.any(use):
        raise CaptureError("nothing to fit: every sample is missing or has weight 0")
    fs, vs, ws = f[use], v[use], w[use]
    if fs[0] < b[0] or fs[-1] > b[-1]:
        raise InputError(f"the knots [{b[0]:g}, {b[-1]:g}] must cover the samples [{fs[0]:g}, {fs[-1]:g}]")
    return _fit_used(fs, vs, ws, b)


def _fit_used(fs: np.ndarray, vs: np.ndarray, ws: np.ndarray, b: np.ndarray) -> Spline:
    """fit_lsq on the usable samples only (checked, sorted, weight > 0)."""
    b = _guard_knots(fs, b)
    t = full_knots(b)
    if fs.size < DEGREE + 1:
        return Spline(t, _low_degree(fs, vs, ws, t), DEGREE)
    c = _solve_weighted(t, fs, vs, ws)
    if not np.all(np.isfinite(c)):  # pragma: no cover - excluded by the knot guard
        raise CaptureError("the spline fit is singular: too few samples for the knots")
    return Spline(t, c, DEGREE)


def _low_degree(fs: np.ndarray, vs: np.ndarray, ws: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Coefficients (4, D) on one span of the weighted LSQ polynomial of degree len(fs) - 1 (< 3)."""
    a, e = t[0], t[-1]
    span = e - a if e > a else 1.0
    u = (fs - a) / span
    deg = fs.size - 1
    # exact for deg < 3: the polynomial passes through the (at most 3) points (weights do not matter)
    coef = np.polynomial.polynomial.polyfit(u, vs, deg, w=np.sqrt(ws)) if deg > 0 else vs[:1].copy()
    ug = np.linspace(0.0, 1.0, DEGREE + 1)
    yg = np.polynomial.polynomial.polyval(ug, coef).T if deg > 0 else np.repeat(vs[:1], DEGREE + 1, axis=0)
    first, vals = basis_values(t, a + ug * span)
    mat = np.zeros((DEGREE + 1, DEGREE + 1))
    for a_ in range(DEGREE + 1):
        mat[np.arange(DEGREE + 1), first + a_] = vals[:, a_]
    return np.linalg.solve(mat, yg.reshape(DEGREE + 1, -1))
