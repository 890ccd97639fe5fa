# SPDX-License-Identifier: GPL-3.0-or-later
"""Progress through the window manager (begun at the outermost level only) and plain progress(fraction) ranges."""

from __future__ import annotations

from contextlib import contextmanager

_depth = [0]


@contextmanager
def wm_progress(window_manager):
    """Yield a ``progress(fraction)`` callback driving ``window_manager.progress_*``.

    Nested uses share the outermost bar (the inner one does not begin or end it); fractions are clamped to
    [0, 1]; the bar ends in ``finally``. ``window_manager`` may be None (scripts): the callback does nothing.
    """
    outer = _depth[0] == 0 and window_manager is not None
    _depth[0] += 1
    if outer:
        window_manager.progress_begin(0, 1000)

    def progress(fraction: float) -> None:
        if outer:
            window_manager.progress_update(int(1000 * max(0.0, min(1.0, float(fraction)))))

    try:
        yield progress
    finally:
        _depth[0] -= 1
        if outer:
            window_manager.progress_end()


def sub_range(progress, lo: float, hi: float):
    """A callback mapping [0, 1] onto [lo, hi] of ``progress`` (None stays a no-op)."""
    if progress is None:
        return lambda f: None
    return lambda f: progress(lo + (hi - lo) * max(0.0, min(1.0, float(f))))
