# SPDX-License-Identifier: GPL-3.0-or-later
"""Robust weighted least-squares cubic B-splines with adaptive knots: the knots are the keyframes (docs/spline.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BSpline
from scipy.linalg import solveh_banded
from scipy.sparse import csr_matrix

from ..errors import CaptureError, InputError

DEGREE = 3
"""Spline degree: cubic, as in the paper and as a Bezier F-curve segment."""

LOCAL_WINDOW_S = 0.05
"""Default half-width of the paper's local window, seconds (k = round(0.05 fps) samples, at least 1)."""

WIDE_WINDOW_S = 0.5
"""Default half-width of the paper's wide window, seconds (K = round(0.5 fps) samples, at least k)."""

MAX_SPACING_S = 2.5
"""Default coarsest knot spacing, seconds: the uniform start of the knot refinement (a still pose keeps it)."""

ERROR_BOUND = 0.005
"""Default error bound of robust_fit: 5 mm, meant for positions in metres (pass your own for angles)."""

GAP_FACTOR = 2.0
"""A stretch without usable samples longer than this many median sample spacings is a gap to bridge."""

BRIDGE_TAU = 2.0
"""Stiffness of the gap bridge: ``lambda = rho tau^4`` with tau = BRIDGE_TAU median sample spacings."""

BRIDGE_MARGIN = 0.25
"""The bridge penalty covers the gap and this fraction of its length on either side."""

MAD_TO_SIGMA = 1.482602218505602
"""1 / Phi^-1(3/4): the median absolute deviation of a normal variable times this is its sigma."""


# ----------------------------------------------------------------------------------------------------------------
# The spline and its Bezier form


@dataclass(frozen=True)
class BezierKeys:
    """One Bezier key per knot; the segment between two keys equals the spline's cubic exactly.

    Attributes
    ----------
    time : array, shape (K,), frames
    value : array, shape (K, D)
    left_time, right_time : arrays, shape (K,), frames (handle positions on the time axis)
    left_value, right_value : arrays, shape (K, D)
    """

    time: np.ndarray
    value: np.ndarray
    left_time: np.ndarray
    left_value: np.ndarray
    right_time: np.ndarray
    right_value: np.ndarray


@dataclass(frozen=True, eq=False)
class Spline:
    """A clamped cubic B-spline with one knot vector shared by all D dimensions.

    Attributes
    ----------
    t : array, shape (n_coef + k + 1,), frames
        Full knot vector: the first and last knot repeated k + 1 times, the interior knots simple
        and strictly increasing (so the spline is C2 everywhere).
    c : array, shape (n_coef, D)
        B-spline coefficients, in the units of the fitted values.
    k : int
        Degree, 3.
    """

    t: np.ndarray
    c: np.ndarray
    k: int = DEGREE

    def __post_init__(self) -> None:
        t = np.array(self.t, dtype=np.float64).reshape(-1)
        c = np.array(self.c, dtype=np.float64)
        k = self.k
        if not isinstance(k, (int, np.integer)) or isinstance(k, bool) or k < 1:
            raise InputError(f"spline degree k must be a positive integer, got {k!r}")
        k = int(k)
        if c.ndim == 1:
            c = c[:, None]
        if c.ndim != 2:
            raise InputError(f"spline coefficients must have shape (n_coef, D), got {c.shape}")
        if t.size < 2 * (k + 1) or c.shape[0] != t.size - k - 1:
            raise InputError(f"a degree-{k} spline with {t.size} knots needs {t.size - k - 1} coefficients "
                             f"(and at least {2 * (k + 1)} knots), got {c.shape[0]}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(c))):
            raise InputError("spline knots and coefficients must be finite numbers")
        inner = t[k:t.size - k]
        if np.any(t[:k + 1] != t[0]) or np.any(t[-k - 1:] != t[-1]) or np.any(np.diff(inner) <= 0):
            raise InputError("the knot vector must repeat its first and last knot k + 1 times and increase "
                             "strictly in between")
        t.setflags(write=False)
        c.setflags(write=False)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "c", c)
        object.__setattr__(self, "k", k)

    @property
    def keyframes(self) -> np.ndarray:
        """The distinct knots, frames, shape (K,): where the Bezier keys go."""
        return self.t[self.k:self.t.size - self.k].copy()

    @property
    def dim(self) -> int:
        """Number of dimensions D."""
        return int(self.c.shape[1])

    def bspline(self) -> BSpline:
        """The scipy BSpline (extrapolates the end polynomials outside the knot range)."""
        return BSpline(self.t, self.c, self.k, extrapolate=True)

    def __call__(self, x, nu: int = 0) -> np.ndarray:
        """Values (nu = 0) or nu-th derivatives (per frame^nu) at frames x, shape (len(x), D)."""
        xx = np.asarray(x, dtype=np.float64).reshape(-1)
        return np.asarray(self.bspline()(xx, nu=nu)).reshape(xx.size, self.dim)

    def to_bezier(self) -> BezierKeys:
        """One Bezier key per knot, handles at ``t_i -+ h/3`` with values ``s(t_i) -+ h/3 s'(t_i)``.

        h is the length of the adjacent interval on that side (for the outer handles of the first and
        last key, the one interval they have). Each segment's time control points are then equally
        spaced, so time is linear in the Bezier parameter and the value is the spline's cubic exactly.
        """
        kf = self.keyframes
        val = self(kf)
        der = self(kf, nu=1)
        if kf.size == 1:  # pragma: no cover - a clamped spline has at least two distinct knots
            raise InputError("a spline needs two distinct knots")
        h = np.diff(kf)
        h_left = np.concatenate([h[:1], h]) / 3.0
        h_right = np.concatenate([h, h[-1:]]) / 3.0
        return BezierKeys(
            time=kf, value=val,
            left_time=kf - h_left, left_value=val - h_left[:, None] * der,
            right_time=kf + h_right, right_value=val + h_right[:, None] * der,
        )

    def to_dict(self) -> dict:
        """A JSON-ready dict: ``{"type": "bspline", "k": 3, "t": [...], "c": [[...], ...]}``."""
        return {"type": "bspline", "k": self.k, "t": self.t.tolist(), "c": self.c.tolist()}

    @classmethod
    def from_dict(cls, d: dict, source: str | None = None) -> "Spline":
        """The inverse of to_dict; ``source`` (a file path) is named in errors."""
        if not isinstance(d, dict):
            raise InputError(f"a spline must be a JSON object, got {type(d).__name__}", path=source)
        if d.get("type", "bspline") != "bspline":
            raise InputError(f"spline type must be 'bspline', got {d.get('type')!r}", path=source)
        for key in ("t", "c"):
            if key not in d:
                raise InputError(f"a spline needs '{key}'", path=source)
        try:
            t = np.asarray(d["t"], dtype=np.float64)
            c = np.asarray(d["c"], dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise InputError(f"spline 't' and 'c' must be numbers: {e}", path=source) from None
        try:
            return cls(t, c, d.get("k", DEGREE))
        except InputError as e:
            raise InputError(e.message, path=source) from None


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


def _bound_per_dim(error_bound, d: int) -> np.ndarray:
    eb = np.asarray(error_bound, dtype=np.float64)
    if eb.ndim == 0:
        eb = np.full(d, float(eb))
    if eb.shape != (d,) or not np.all(np.isfinite(eb)) or np.any(eb <= 0):
        raise InputError(f"error_bound must be a positive number or {d} positive numbers (one per dimension), "
                         f"got {error_bound!r}")
    return eb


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
                    bridge: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Minimise ``sum_i ws_i |ys_i - s(xs_i)|^2`` (+ the bridge penalty) by the banded normal equations.

    Returns the coefficients (n_coef, D) and the fitted values s(xs), shape (N, D).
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
    c = solveh_banded(ab, rhs, lower=True, check_finite=False)
    return c, np.asarray(design @ c)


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
    return _fit_used(fs, vs, ws, b)[0]


def _fit_used(fs: np.ndarray, vs: np.ndarray, ws: np.ndarray, b: np.ndarray) -> tuple[Spline, np.ndarray]:
    """fit_lsq on the usable samples only (checked, sorted, weight > 0); also returns s(fs), shape (N, D)."""
    b = _guard_knots(fs, b)
    t = full_knots(b)
    if fs.size < DEGREE + 1:
        spline = Spline(t, _low_degree(fs, vs, ws, t), DEGREE)
        return spline, spline(fs)
    c, fitted = _solve_weighted(t, fs, vs, ws)
    if not np.all(np.isfinite(c)):  # pragma: no cover - excluded by the knot guard
        raise CaptureError("the spline fit is singular: too few samples for the knots")
    return Spline(t, c, DEGREE), fitted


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


# ----------------------------------------------------------------------------------------------------------------
# Adaptive knots


def _uniform_knots(frames: np.ndarray, spacing: float) -> np.ndarray:
    """Knots at the sample times nearest to a uniform grid of at most ``spacing`` frames from first to last frame."""
    lo, hi = frames[0], frames[-1]
    if hi <= lo:
        return np.array([lo, lo + 1.0])
    m = max(1, int(math.ceil((hi - lo) / spacing - 1e-9)))
    grid = lo + (hi - lo) * np.arange(m + 1) / m
    return np.unique(_snap(frames, grid))


def _snap(frames: np.ndarray, times: np.ndarray) -> np.ndarray:
    """The sample time nearest to each time."""
    if frames.size == 1:
        return np.full(np.shape(times), frames[0])
    i = np.clip(np.searchsorted(frames, times), 1, frames.size - 1)
    left = frames[i - 1]
    right = frames[i]
    return np.where(times - left <= right - times, left, right)


def _split_points(sites: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Where to bisect each span (lo, hi): the sample time nearest the middle of the samples inside it.

    In a span without gaps that is the sample nearest the span's middle; in a span with a gap the
    knot goes among the samples, so that both halves keep samples (a knot in a gap would be removed
    again by fit_lsq's guard).
    """
    a = np.searchsorted(sites, lo, side="right")
    e = np.searchsorted(sites, hi, side="left") - 1
    a = np.minimum(a, sites.size - 1)
    e = np.clip(e, 0, sites.size - 1)
    target = np.where(e >= a, (sites[a] + sites[e]) / 2, (lo + hi) / 2)
    return _snap(sites, target)


def span_rms(frames, x, weights, spline: Spline) -> np.ndarray:
    """Weighted RMS residual per knot span and dimension, shape (K - 1, D); NaN for a span without samples.

    ``rms[j, d] = sqrt(sum_i w_i (x_id - s_d(t_i))^2 / sum_i w_i)`` over the samples i with w_i > 0 in
    ``[b_j, b_{j+1})`` (the last span closed).
    """
    f = _check_frames(frames)
    v = _check_values(x, f.size)
    w = _check_weights(weights, f.size)
    use = (w > 0) & np.all(np.isfinite(v), axis=1)
    return _span_rms(spline.keyframes, f[use], v[use], w[use], spline(f[use]))


def _span_rms(b: np.ndarray, fs: np.ndarray, vs: np.ndarray, ws: np.ndarray, fitted: np.ndarray) -> np.ndarray:
    m = b.size - 1
    # fs is sorted: span j holds the samples [start_j, start_{j+1}) (a sample on a knot opens its span)
    start = np.searchsorted(fs, b[:-1], side="left")
    start[0] = 0
    stop = np.append(start[1:], fs.size)
    has = stop > start
    out = np.full((m, vs.shape[1]), np.nan)
    if np.any(has):
        idx = start[has]
        e = np.add.reduceat(ws[:, None] * (vs - fitted) ** 2, idx, axis=0)
        wsum = np.add.reduceat(ws, idx)
        out[has] = np.sqrt(np.maximum(e, 0.0) / np.where(wsum > 0, wsum, 1.0)[:, None])
    return out


def span_tolerance(x, valid, error_bound) -> np.ndarray:
    """Per-dimension residual tolerance ``sqrt(error_bound^2 + sigma^2)``, sigma from estimate_noise, shape (D,)."""
    v = np.asarray(x, dtype=np.float64)
    if v.ndim == 1:
        v = v[:, None]
    eb = _bound_per_dim(error_bound, v.shape[1])
    return np.sqrt(eb ** 2 + estimate_noise(v, valid) ** 2)


def select_knots(frames, x, weights, fps: float, error_bound, min_spacing_frames: float = 2,
                 max_spacing_s: float = MAX_SPACING_S, max_rounds: int = 32) -> np.ndarray:
    """Adaptive knots (the keyframes): bisect every span whose weighted residual exceeds the tolerance.

    Start with uniform knots at most ``max_spacing_s`` apart (snapped to sample times), fit
    (fit_lsq), then in each round bisect, all at once, every span j that fails
    ``rms[j, d] <= sqrt(error_bound_d^2 + sigma_d^2)`` for some dimension d (rms: span_rms, sigma:
    estimate_noise on the samples with a positive weight), at the sample time nearest its middle,
    unless either half would be shorter than ``min_spacing_frames``. Stop when no span can be
    bisected. Each round costs one O(F) fit; the number of rounds is about
    log2(max spacing / min spacing).

    Parameters
    ----------
    frames : array, shape (F,), frames, strictly increasing
    x : array, shape (F, D) or (F,)
    weights : array, shape (F,), >= 0 (0 = missing), e.g. paper_weights
    fps : float
    error_bound : float or array (D,), units of x, > 0
    min_spacing_frames : float, frames, > 0
    max_spacing_s : float, seconds, > 0
    max_rounds : int

    Returns
    -------
    knots : array, shape (K,), frames: the knots fit_lsq keeps (already guarded)
    """
    return _select(frames, x, weights, fps, error_bound, min_spacing_frames, max_spacing_s, max_rounds)[0]


def _select(frames, x, weights, fps, error_bound, min_spacing_frames, max_spacing_s, max_rounds):
    f = _check_frames(frames)
    v = _check_values(x, f.size)
    w = _check_weights(weights, f.size)
    fps = _check_positive(fps, "fps")
    min_sp = _check_positive(min_spacing_frames, "min_spacing_frames")
    max_sp = _check_positive(max_spacing_s, "max_spacing_s") * fps
    tol = span_tolerance(v, w > 0, error_bound)
    use = (w > 0) & np.all(np.isfinite(v), axis=1)
    if not np.any(use):
        raise CaptureError("nothing to fit: every sample is missing or has weight 0")
    fs, vs, ws = f[use], v[use], w[use]
    b = _uniform_knots(f, max(max_sp, min_sp))
    spline, fitted = _fit_used(fs, vs, ws, b)
    for _ in range(max_rounds):
        b = spline.keyframes
        rms = _span_rms(b, fs, vs, ws, fitted)
        bad = np.any(rms > tol[None, :], axis=1)      # NaN (no samples) compares False
        if not np.any(bad):
            break
        lo, hi = b[:-1][bad], b[1:][bad]
        mid = _split_points(fs, lo, hi)
        ok = (mid - lo >= min_sp) & (hi - mid >= min_sp)
        if not np.any(ok):
            break
        b = np.union1d(b, mid[ok])
        spline, fitted = _fit_used(fs, vs, ws, b)
    return spline.keyframes, spline


def robust_fit(frames, x, valid, fps: float, error_bound=ERROR_BOUND, knots=None, iterations: int = 2,
               local_window_s: float = LOCAL_WINDOW_S, wide_window_s: float = WIDE_WINDOW_S,
               min_spacing_frames: float = 2, max_spacing_s: float = MAX_SPACING_S) -> tuple[Spline, np.ndarray]:
    """The paper's robust fit: paper_weights, select_knots (unless knots are given), fit_lsq.

    ``iterations=1`` is the paper: weights from the data. Each further pass multiplies those data
    weights by the paper's formula applied to the residuals ``x - s(frames)`` of the previous pass
    (the motion removed, only outliers stand out), then selects knots from scratch and fits again.
    The default, 2, cut the RMS error against the truth by 40-55 % on takes with 2.5 % outliers of
    5 cm (docs/spline.md) and gives fewer keys.

    Parameters
    ----------
    frames : array, shape (F,), frames, strictly increasing
    x : array, shape (F, D) or (F,); NaN = missing
    valid : array of bool, shape (F,)
    fps : float
    error_bound : float or array (D,), units of x
    knots : array, shape (K,), optional
        Fixed knots (frames); skips the knot selection.
    iterations : int, >= 1

    Returns
    -------
    spline : Spline
    weights : array, shape (F,): the weights of the last pass (0 = missing)
    """
    f = _check_frames(frames)
    v = _check_values(x, f.size)
    ok = _check_valid(valid, f.size) & np.all(np.isfinite(v), axis=1)
    if isinstance(iterations, bool) or not isinstance(iterations, (int, np.integer)) or iterations < 1:
        raise InputError(f"iterations must be an integer >= 1, got {iterations!r}")
    w_data = paper_weights(v, ok, fps, local_window_s, wide_window_s, frames=f)
    w = w_data
    spline = None
    for it in range(int(iterations)):
        if it > 0:
            res = np.where(ok[:, None], v - spline(f), np.nan)
            w = w_data * paper_weights(res, ok, fps, local_window_s, wide_window_s, frames=f)
        if knots is None:
            spline = _select(f, v, w, fps, error_bound, min_spacing_frames, max_spacing_s, 32)[1]
        else:
            spline = fit_lsq(f, v, w, knots)
    return spline, w
