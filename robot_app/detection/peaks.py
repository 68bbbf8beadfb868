"""Histogram peak location by cubic spline, at 0.1-bin resolution (the paper's baseline).

Following Sifferman et al. 2023 as the paper describes it: fit a cubic curve to the
histogram and sample it finely. Here: scipy's ``CubicSpline`` through every bin (all
histograms at once), sampled every 0.1 bin within one bin of the largest bin inside a
search window. Vectorised over any leading shape.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from drivers.errors import ModelError

_OFFSETS = np.round(np.arange(-1.0, 1.0 + 1e-9, 0.1), 10)


def spline_peak_bins(histograms: np.ndarray, window: tuple[int, int]) -> np.ndarray:
    """Fractional bin of each histogram's peak within ``window = [start, stop)``.

    ``histograms (..., bins)`` -> ``(...,)`` float64, a multiple of 0.1 bin.
    """
    h = np.asarray(histograms, dtype=np.float64)
    n_bins = h.shape[-1]
    start, stop = window
    if not 0 <= start < stop <= n_bins:
        raise ModelError(f"peak window {window!r} must lie within 0..{n_bins}")
    lead = h.shape[:-1]
    rows = h.reshape(-1, n_bins)
    spline = CubicSpline(np.arange(n_bins), rows, axis=1)
    coef = spline.c  # (4, bins - 1, rows)
    top = start + np.argmax(rows[:, start:stop], axis=1)
    t = np.clip(top[:, None] + _OFFSETS, max(start, 0), min(stop - 1, n_bins - 1))
    seg = np.minimum(np.floor(t).astype(np.intp), n_bins - 2)
    dx = t - seg
    r = np.arange(rows.shape[0])[:, None]
    c0, c1, c2, c3 = (coef[i][seg, r] for i in range(4))
    value = ((c0 * dx + c1) * dx + c2) * dx + c3
    return t[np.arange(rows.shape[0]), np.argmax(value, axis=1)].reshape(lead)
