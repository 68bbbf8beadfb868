"""Ambient light level of a histogram: the mode of a Gaussian kernel density of its values.

The paper (Eq. 1) takes ``a = argmax_x sum_h N(x; h, sigma)`` over the histogram's own bin
values. A grid search is either slow or coarse, so this module finds the mode exactly:

1. Find the fullest window of +-sigma (a sort and one searchsorted for all rows), and a
   second one at least 16 sigma away if it holds 60% as many values (a second cluster).
2. Around each, compute a linearly binned KDE on cells of sigma/4 over +-16 sigma
   (one matrix product); it is within about 1% of the exact density.
3. Its local maxima within 3% of the row's best are the contenders. Around each,
   evaluate the exact density on a grid of +-sigma/4 (step sigma/32), then take a
   Newton step that may not leave that fine cell, and keep the contender of highest
   exact density (separated modes can tie closely). A plain ascent is not enough: real
   histograms have broad, locally convex tops where mean-shift crawls and Newton
   diverges.

Everything is vectorised over any leading shape; the cost is a sort plus a few passes of
``(rows, candidates, bins)`` arithmetic. The accuracy test compares against a brute-force
evaluation of the density (error far below 0.1 count).
"""

from __future__ import annotations

import numpy as np

from drivers.errors import ModelError

_CELLS_PER_SIGMA = 4  # binned-density cells per sigma
_REGION_SIGMAS = 16  # a binned region spans +-16 sigma around a fullest window
_REGION_FRACTION = 0.6  # a second region is searched if its window is this full
_CONTENDER_FRACTION = 0.97  # of the row's best binned density
_FINE_OFFSETS = np.linspace(-0.25, 0.25, 17)  # sigmas around a contender cell
_N_CELLS = 2 * _REGION_SIGMAS * _CELLS_PER_SIGMA + 1
_CELL_GAP = np.arange(_N_CELLS)[:, None] - np.arange(_N_CELLS)
# Smoothing a binned region is a product with this symmetric Toeplitz kernel matrix.
_SMOOTHING = np.exp(-0.5 * (_CELL_GAP / _CELLS_PER_SIGMA) ** 2)
_NEWTON_STEPS = 1
_MIN_EXPONENT = -50.0  # exp(-50) ~ 2e-22: no value that far away changes the mode
_CHUNK_ROWS = 4096  # bounds the temporary (rows, bins, band) arrays


def ambient_level(histograms: np.ndarray, sigma: float = 5.0) -> np.ndarray:
    """Return the KDE mode of each histogram's values.

    Parameters
    ----------
    histograms : array (..., bins)
        Raw counts (any real dtype). Must be finite.
    sigma : float
        Gaussian kernel bandwidth in counts (the paper uses 5).

    Returns
    -------
    array (...,) float64
        The ambient level of each histogram, in counts.
    """
    h = np.asarray(histograms, dtype=np.float64)
    if h.ndim == 0 or h.shape[-1] < 1:
        raise ModelError(f"histograms must have a bins axis, got shape {h.shape}")
    if not sigma > 0:
        raise ModelError(f"sigma must be > 0 counts, got {sigma!r}")
    if not np.isfinite(h).all():
        raise ModelError("histograms contain NaN or infinite values")
    lead = h.shape[:-1]
    rows = h.reshape(-1, h.shape[-1])
    out = np.empty(rows.shape[0])
    for start in range(0, rows.shape[0], _CHUNK_ROWS):
        out[start : start + _CHUNK_ROWS] = _mode_rows(rows[start : start + _CHUNK_ROWS], sigma)
    return out.reshape(lead)


def kde_density(values: np.ndarray, x: np.ndarray, sigma: float) -> np.ndarray:
    """Unnormalised Gaussian KDE of ``values (bins,)`` evaluated at points ``x (m,)``."""
    d = (np.asarray(x, dtype=np.float64)[:, None] - np.asarray(values, dtype=np.float64)) / sigma
    return _kernel(d).sum(axis=1)


def _mode_rows(h: np.ndarray, sigma: float) -> np.ndarray:
    """KDE mode of each row of ``h (rows, bins)``."""
    n_rows = h.shape[0]
    if n_rows == 0:
        return np.empty(0)
    s = np.sort(h, axis=1)
    centres, counts = _fullest_windows(s, sigma)  # (rows, 2) each, fullest first
    row, slot = np.nonzero(counts >= _REGION_FRACTION * counts[:, :1])
    lo = centres[row, slot] - _REGION_SIGMAS * sigma
    binned = _binned_density(s[row], lo, sigma)  # (regions, cells)
    # Local maxima of the binned density within a few per cent of the row's best are the
    # contenders; the binned density is within ~1% of the exact one.
    peak = np.zeros(binned.shape, dtype=bool)
    peak[:, 1:-1] = (binned[:, 1:-1] > binned[:, :-2]) & (binned[:, 1:-1] >= binned[:, 2:])
    score = np.where(peak, binned, -1.0)
    row_best = np.full(n_rows, -np.inf)
    np.maximum.at(row_best, row, score.max(axis=1))
    reg, cell = np.nonzero(score >= _CONTENDER_FRACTION * row_best[row][:, None])
    pair_row = row[reg]
    sp = s[pair_row]
    x = lo[reg] + cell * (sigma / _CELLS_PER_SIGMA)
    grid = x[:, None] + sigma * _FINE_OFFSETS
    x = grid[np.arange(grid.shape[0]), _density(sp, grid, sigma).argmax(axis=1)]
    x = _newton_polish(sp, x, sigma)
    # Separated modes can tie to a fraction of a per cent: decide on the exact density.
    dens = _density(sp, x[:, None], sigma)[:, 0]
    order = np.lexsort((-dens, pair_row))  # by row, best first within a row
    first = np.ones(order.size, dtype=bool)
    first[1:] = pair_row[order][1:] != pair_row[order][:-1]
    out = np.empty(n_rows)
    out[pair_row[order][first]] = x[order][first]
    return out


def _binned_density(s: np.ndarray, lo: np.ndarray, sigma: float) -> np.ndarray:
    """Linearly binned Gaussian KDE of each row of ``s`` on cells of sigma/4 from ``lo``.

    Values outside the region are ignored: they change the binned density only near the
    region's edges, and every contender is judged on the exact density afterwards.
    """
    n = s.shape[0]
    n_cells = _N_CELLS
    u = (s - lo[:, None]) * (_CELLS_PER_SIGMA / sigma)
    inside = (u >= 0) & (u < n_cells - 1)
    u = np.where(inside, u, 0.0)
    i = np.floor(u).astype(np.intp)
    frac = u - i
    base = (np.arange(n) * n_cells)[:, None] + i
    w_hi = np.where(inside, frac, 0.0)
    w_lo = np.where(inside, 1.0 - frac, 0.0)
    flat = np.bincount(base.ravel(), w_lo.ravel(), minlength=n * n_cells)
    flat += np.bincount((base + 1).ravel(), w_hi.ravel(), minlength=n * n_cells)
    return flat.reshape(n, n_cells) @ _SMOOTHING


def _fullest_windows(s: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """The fullest +-sigma window of each row, and the fullest one 16 sigma away from it.

    For each sorted value ``v`` count the values in ``[v - sigma, v + sigma]`` with one
    searchsorted for all rows (each row is shifted into its own value range). Returns
    ``(centres, counts)``, both ``(rows, 2)``: the windows' mean value and count (a row
    whose values all lie near the first window gets a count of -1 for the second).
    """
    n_rows, n_bins = s.shape
    rel = s - s[:, :1]
    span = float(rel[:, -1].max()) + 4.0 * sigma + 1.0
    shifted = rel + span * np.arange(n_rows)[:, None]
    flat = shifted.ravel()
    lo = np.searchsorted(flat, (shifted - sigma).ravel(), side="left").reshape(n_rows, n_bins)
    hi = np.searchsorted(flat, (shifted + sigma).ravel(), side="right").reshape(n_rows, n_bins)
    counts = (hi - lo).astype(np.float64)
    csum = np.concatenate([np.zeros(1), np.cumsum(s.ravel())])
    mean = (csum[hi] - csum[lo]) / counts
    rows = np.arange(n_rows)
    first = np.argmax(counts, axis=1)
    c1 = mean[rows, first]
    far = np.abs(s - c1[:, None]) > _REGION_SIGMAS * sigma
    counts2 = np.where(far, counts, -1.0)
    second = np.argmax(counts2, axis=1)
    centres = np.stack([c1, mean[rows, second]], axis=1)
    return centres, np.stack([counts[rows, first], counts2[rows, second]], axis=1)


def _newton_polish(s: np.ndarray, x: np.ndarray, sigma: float) -> np.ndarray:
    """Newton steps on the exact KDE of ``s (p, bins)`` from ``x (p,)``, each near a mode.

    A step is taken only where the density is concave and the step is shorter than the
    fine grid's spacing, so a step can never leave the mode's neighbourhood.
    """
    limit = sigma * (_FINE_OFFSETS[1] - _FINE_OFFSETS[0])
    for _ in range(_NEWTON_STEPS):
        d = (s - x[:, None]) / sigma
        w = _kernel(d)
        sw = w.sum(axis=1)
        wd = w * d
        swd = wd.sum(axis=1)
        curv = sw - (wd * d).sum(axis=1)  # minus f'' up to a positive constant
        with np.errstate(divide="ignore", invalid="ignore"):
            step = sigma * swd / curv
        ok = (curv > 0) & (np.abs(step) <= limit)
        x = x + np.where(ok, step, 0.0)
    return x


def _density(s: np.ndarray, x: np.ndarray, sigma: float) -> np.ndarray:
    """Exact (unnormalised) density of each row's values ``s (rows, bins)`` at ``x (rows, m)``."""
    d = (s[:, None, :] - x[:, :, None]) / sigma
    return _kernel(d).sum(axis=2)


def _kernel(d: np.ndarray) -> np.ndarray:
    """``exp(-d^2 / 2)``, with the exponent clamped: exp's underflow path is ~25x slower."""
    return np.exp(np.maximum(-0.5 * d * d, _MIN_EXPONENT))
