"""Ambient light level of a histogram: the mode of a Gaussian kernel density of its values.

The paper (Eq. 1) takes ``a = argmax_x sum_h N(x; h, sigma)`` over the histogram's own bin
values. A grid search is either slow or coarse, so this module finds the mode exactly:

1. Sort each row and count the values in every window ``[v, v + 2 sigma]`` that starts
   at a value (one searchsorted for all rows). The fullest window centres a region; so
   does the fullest window of each 16-sigma bucket farther away that holds at least half
   as many values (a second cluster, or a bumpy density when sigma is small against the
   spread of the values).
2. Around each, a linearly binned density on cells of sigma/5 over +-8 sigma (values
   within another 8 sigma are binned too): one matrix product gives the density every
   two cells. Counts are integers, so with sigma = 5 every value sits on a cell and the
   binned density *is* the exact one; otherwise it is within 0.5%.
3. Its local maxima within 3% of the row's best are the contenders. Around each, one more
   product evaluates the density on a 1/16-cell grid over +-2 cells, and the vertex of
   the parabola through the best three points is the contender's mode. When some value
   sits between cells (not integer counts, or another sigma), two exact Newton steps on
   the raw values follow (only where the density is concave, each at most a cell). The
   contender of highest density wins: separated modes can tie to a fraction of a per
   cent. A plain ascent from one start is not enough: real histograms have broad,
   locally convex tops where mean-shift crawls and Newton diverges.

Everything is vectorised over any leading shape. The accuracy test compares against a
brute-force evaluation of the density (error far below 0.1 count).
"""

from __future__ import annotations

import functools
import threading

import numpy as np

from drivers.errors import ModelError

_CELLS_PER_SIGMA = 5  # binned-density cells per sigma (one count at sigma = 5)
_HALF_CELLS = 8 * _CELLS_PER_SIGMA  # a region spans +-8 sigma around a cluster
_PAD_CELLS = 41  # values up to 8.2 sigma beyond a region still count
_STRIDE = 2  # the region's density is evaluated every other cell
_REGION_FRACTION = 0.5  # another region is searched if its window is this full
_CONTENDER_FRACTION = 0.97  # of the row's best density
_SUB_STEPS = 16  # fine grid: 1/16 cell ...
_SUB_HALF = 2  # ... over +-2 cells around a contender
_NEWTON_STEPS = 2  # exact steps when values sit between cells
_MIN_EXPONENT = -50.0  # exp(-50) ~ 2e-22: no value that far away changes the mode
_CHUNK_ROWS = 4096  # bounds the temporary (rows, bins) and (regions, cells) arrays

_N_CELLS = 2 * _HALF_CELLS + 1
_N_BINNED = _N_CELLS + 2 * _PAD_CELLS
_SUB_OFFSETS = np.arange(-_SUB_HALF * _SUB_STEPS, _SUB_HALF * _SUB_STEPS + 1) / _SUB_STEPS
_WINDOW = 2 * (_PAD_CELLS + _SUB_HALF) + 1  # binned cells a fine grid needs
_WINDOW_CELLS = np.arange(_WINDOW)


def _kernel(d: np.ndarray) -> np.ndarray:
    """``exp(-d^2 / 2)``, with the exponent clamped: exp's underflow path is ~25x slower."""
    return np.exp(np.maximum(-0.5 * d * d, _MIN_EXPONENT))


# Kernel weights in cells: binned cell k of a (padded) region against coarse point g,
# which sits at cell _PAD_CELLS + _STRIDE * g ...
_COARSE = _kernel(
    (
        (_PAD_CELLS + _STRIDE * np.arange(_N_CELLS // _STRIDE + 1))[None, :]
        - np.arange(_N_BINNED)[:, None]
    )
    / _CELLS_PER_SIGMA
)
# ... and window cell k (from _PAD_CELLS + _SUB_HALF cells before a contender) against
# the contender's fine offsets.
_FINE = _kernel(
    ((_PAD_CELLS + _SUB_HALF + _SUB_OFFSETS)[None, :] - np.arange(_WINDOW)[:, None])
    / _CELLS_PER_SIGMA
)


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
    return kde_mode(h, sigma)


def kde_mode(h: np.ndarray, sigma: float) -> np.ndarray:
    """``ambient_level`` for input already checked: float64 ``(..., bins)``, finite."""
    lead = h.shape[:-1]
    rows = h.reshape(-1, h.shape[-1])
    if rows.shape[0] <= _RECENT_ROWS:  # one frame: its detector, floor check and locating
        return _RECENT.mode(rows, float(sigma)).reshape(lead)
    out = np.empty(rows.shape[0])
    for start in range(0, rows.shape[0], _CHUNK_ROWS):
        out[start : start + _CHUNK_ROWS] = _mode_rows(rows[start : start + _CHUNK_ROWS], sigma)
    return out.reshape(lead)


class _Recent:
    """The modes of the last few small inputs, by their exact values.

    On the robot each frame's ambient level is asked for up to three times (the
    detector's features, the floor check, locating a deviation), each by code that
    knows nothing of the others; a frame's values are a key that costs a few
    microseconds against the mode's few hundred. A hit returns a copy of what the same
    values gave before, so results are the same with or without it.
    """

    def __init__(self, size: int) -> None:
        self.size = size
        self._modes: dict[tuple, np.ndarray] = {}
        self._lock = threading.Lock()

    def mode(self, rows: np.ndarray, sigma: float) -> np.ndarray:
        key = (sigma, rows.shape, np.ascontiguousarray(rows).tobytes())
        with self._lock:
            hit = self._modes.get(key)
        if hit is not None:
            return hit.copy()
        out = _mode_rows(rows, sigma)
        with self._lock:
            self._modes[key] = out.copy()
            while len(self._modes) > self.size:
                del self._modes[next(iter(self._modes))]  # the oldest
        return out


_RECENT_ROWS = 64  # inputs of at most this many histograms are remembered ...
_RECENT = _Recent(8)  # ... the last this many (several sensors' latest frames)


def kde_density(values: np.ndarray, x: np.ndarray, sigma: float) -> np.ndarray:
    """Unnormalised Gaussian KDE of ``values (bins,)`` evaluated at points ``x (m,)``."""
    d = (np.asarray(x, dtype=np.float64)[:, None] - np.asarray(values, dtype=np.float64)) / sigma
    return _kernel(d).sum(axis=1)


@functools.lru_cache(maxsize=16)
def _layout(n_rows: int, n_bins: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Index arrays of a ``(n_rows, n_bins)`` block, made once per shape: the row numbers
    (as ints and as a float column), each value's flat index, and each row's first cell
    in the flat binned array."""
    rows = np.arange(n_rows)
    flat = (n_bins * rows)[:, None] + np.arange(n_bins)
    cells = (rows * (_N_BINNED + 4))[:, None]
    for a in (rows, flat, cells):
        a.setflags(write=False)
    return rows, rows[:, None].astype(np.float64), flat, cells


def _mode_rows(h: np.ndarray, sigma: float) -> np.ndarray:
    """KDE mode of each row of ``h (rows, bins)``."""
    n_rows = h.shape[0]
    if n_rows == 0:
        return np.empty(0)
    cell = sigma / _CELLS_PER_SIGMA
    s = np.sort(h, axis=1)
    row, centre = _clusters(s, sigma)
    lo = (np.floor(centre / cell) - (_HALF_CELLS + _PAD_CELLS)) * cell  # cell-aligned
    binned, exact = _binned(s if row.size == n_rows else s[row], lo, cell)
    coarse = binned @ _COARSE  # (regions, points)
    # local maxima of the coarse density (never its end points) and the row's best
    mid = coarse[:, 1:-1]
    score = np.where((mid > coarse[:, :-2]) & (mid >= coarse[:, 2:]), mid, -1.0)
    best = score.max(axis=1)
    if row.size > n_rows:  # some rows have two regions
        row_best = np.full(n_rows, -np.inf)
        np.maximum.at(row_best, row, best)
        best = row_best[row]
    reg, point = np.nonzero(score >= _CONTENDER_FRACTION * best[:, None])
    point += 1
    # Fine grid around each contender, from the same binned counts, and the vertex of the
    # parabola through its best three points.
    first_cell = _STRIDE * point - _SUB_HALF  # padded index of the window's first cell
    window = binned[reg[:, None], first_cell[:, None] + _WINDOW_CELLS]
    fine = window @ _FINE
    k = np.minimum(np.maximum(fine.argmax(axis=1), 1), fine.shape[1] - 2)
    at = k + _layout(k.size, fine.shape[1])[0] * fine.shape[1]  # flat index of k
    fine = fine.ravel()
    f0, f1, f2 = fine[at - 1], fine[at], fine[at + 1]
    d02 = f0 - f2
    bend = f0 - 2.0 * f1 + f2  # < 0 where concave; elsewhere no shift
    shift = 0.5 * d02 / np.where(bend < 0, bend, -np.inf)
    shift = np.minimum(np.maximum(shift, -1.0), 1.0)
    x = lo[reg] + (_PAD_CELLS + _STRIDE * point + (_SUB_OFFSETS[k] + shift / _SUB_STEPS)) * cell
    pair_row = row[reg]
    one = pair_row.size == n_rows  # one contender per row (every row has at least one)
    if not (exact and one):  # else its density is not needed
        dens = f1 - 0.25 * d02 * shift
    if not exact:
        # Off-cell values: the binned density is within 0.5%; finish on the exact one.
        for _ in range(_NEWTON_STEPS):
            x, dens = _newton_polish(s[pair_row], x, sigma, limit=cell)
    if one:  # in region order, which is row order only while no row has a second region
        if row.size == n_rows:
            return x
        out = np.empty(n_rows)
        out[pair_row] = x
        return out
    # Separated modes can tie to a fraction of a per cent: decide on the exact density.
    order = np.lexsort((-dens, pair_row))  # by row, best first within a row
    first = np.ones(order.size, dtype=bool)
    first[1:] = pair_row[order][1:] != pair_row[order][:-1]
    out = np.empty(n_rows)
    out[pair_row[order][first]] = x[order][first]
    return out


def _clusters(s: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Centres of the regions to search: ``(row, centre)``, one or more per row.

    Counts the values in every window ``[v, v + 2 sigma]`` that starts at a value ``v``
    (one searchsorted for all rows, each shifted into its own value range). The fullest
    window centres the first region. Windows more than 8 sigma from it that hold at
    least half as many values (another cluster, or a bumpy density when sigma is small
    against the spread) are grouped into 16-sigma buckets, and each bucket's fullest
    window centres another region.
    """
    rows, rows_f, flat, _ = _layout(*s.shape)
    rel = s - s[:, :1]
    span = float(rel[:, -1].max()) + 4.0 * sigma + 1.0
    rel += span * rows_f
    count = np.searchsorted(rel.ravel(), rel + 2.0 * sigma, side="right")
    count -= flat
    first = count.argmax(axis=1)
    centre = s + sigma
    c1 = centre[rows, first]
    full = count >= _REGION_FRACTION * count[rows, first][:, None]
    gap = (centre - c1[:, None]) / (16.0 * sigma)
    others = (np.abs(gap) > 0.5) & full
    if not others.any():
        return rows, c1
    r, i = np.nonzero(others)
    bucket = np.floor(gap[r, i] + 0.5).astype(np.int64)
    order = np.lexsort((-count[r, i], bucket, r))  # by row, bucket, fullest first
    r, i, bucket = r[order], i[order], bucket[order]
    new = np.ones(r.size, dtype=bool)
    new[1:] = (r[1:] != r[:-1]) | (bucket[1:] != bucket[:-1])
    return np.concatenate([rows, r[new]]), np.concatenate([c1, centre[r[new], i[new]]])


def _binned(s: np.ndarray, lo: np.ndarray, cell: float) -> tuple[np.ndarray, bool]:
    """Linear binning of each row of ``s`` onto ``_N_BINNED`` cells of width ``cell`` from ``lo``.

    Returns ``(binned, exact)``; ``exact`` when every value sits on a cell (integer counts
    at sigma = 5), so that the binned density is the exact one. Values beyond the padded
    region land in two dump cells at each end, which no kernel reads.
    """
    n = s.shape[0]
    width = _N_BINNED + 4
    u = s - lo[:, None]
    if cell != 1.0:
        u *= 1.0 / cell
    np.maximum(u, -2.0, out=u)
    np.minimum(u, _N_BINNED + 1.0, out=u)
    u += 2.0
    i = u.astype(np.intp)
    frac = u - i
    exact = not frac.any()
    i += _layout(n, s.shape[1])[3]
    if exact:
        flat = np.bincount(i.ravel(), minlength=n * width).astype(np.float64)
    else:
        idx = np.concatenate([i.ravel(), (i + 1).ravel()])
        w = np.concatenate([(1.0 - frac).ravel(), frac.ravel()])
        flat = np.bincount(idx, w, minlength=n * width + 1)[: n * width]
    return flat.reshape(n, width)[:, 2:-2], exact


def _newton_polish(
    s: np.ndarray, x: np.ndarray, sigma: float, limit: float
) -> tuple[np.ndarray, np.ndarray]:
    """One Newton step on the exact KDE of ``s (p, bins)`` from ``x (p,)``; returns ``(x, f)``.

    The step is taken only where the density is concave and the step is at most ``limit``,
    so it can never leave the mode's neighbourhood. ``f`` is the exact density at the new
    point to second order (the Newton model's maximum).
    """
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
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.where(ok, 0.5 * swd * swd / curv, 0.0)
    return x, sw + gain
