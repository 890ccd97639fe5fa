# SPDX-License-Identifier: GPL-3.0-or-later
"""The clamped cubic B-spline a Motion carries (its knots are the keyframes) and its JSON form."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BSpline

from .errors import InputError

DEGREE = 3
"""Spline degree: cubic, as in the paper and as a Bezier F-curve segment."""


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
