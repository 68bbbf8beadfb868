"""Returns spread over a range interval: box-convolved impulses on a fine bin grid.

A ray stands for a cell of its zone. Over the cell (and over the frame's motion) the
range of the surface it hits changes; to first order the ranges within the cell are a
sum of uniform offsets, one per direction of the cell (``sim.zones.Cells``), so the
cell's return is a box of one width convolved with boxes of the others, centred where the
surface meets the cell's centre. ``deposit_boxes`` adds such returns to per-row fine bin
grids exactly (no sampling of the boxes): each is a sum of ``2^k`` corners of truncated
powers, deposited with B-spline weights and integrated ``k`` times by cumulative sums.
Spreading by the cell's own range extent removes the sampling noise a single range per
ray puts on the steep edges of a return (issue 20: up to 38x the shot noise at 256 rays).

Row ``j`` of a grid receives the mass of ``[j - 0.5, j + 0.5)`` (a return at ``p`` goes
to the step nearest ``p``); the boxes are at least ``MIN_WIDTH`` steps wide.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

MIN_WIDTH = 1.0  # fine steps: the narrowest box (a quarter bin; sd 0.07 bins)
PAD_LEFT = 64  # steps of room before each row (returns nearer than that are dropped)


def bspline_taps(k: int, f: np.ndarray) -> np.ndarray:
    """``(k + 1, n)``: the cardinal B-spline of degree ``k`` (support ``[0, k + 1]``) at
    ``m + 1 - f`` for ``m = 0..k``, for fractions ``f (n,)`` in ``[0, 1)``."""
    if k == 2:  # the case of every frame: written out
        g = 1.0 - f
        return np.stack([0.5 * g * g, 0.5 + f * g, 0.5 * f * f])
    out = np.zeros((k + 1, f.size))
    for m in range(k + 1):
        t = m + 1.0 - f
        acc = np.zeros(f.size)
        for i in range(k + 2):
            acc += (-1) ** i * math.comb(k + 1, i) * np.maximum(t - i, 0.0) ** k
        out[m] = acc / math.factorial(k)
    return out


def deposit_boxes(
    row: np.ndarray,
    centre: np.ndarray,
    widths: np.ndarray,
    weight: np.ndarray,
    n_rows: int,
    n_steps: int,
) -> np.ndarray:
    """``(n_rows, n_steps)``: returns of mass ``weight (n,)`` on row ``row (n,)``, each a
    convolution of boxes of ``widths (n, k)`` steps centred at ``centre (n,)`` (steps).

    Mass beyond the last step is lost; a return reaching below ``-PAD_LEFT`` is dropped.
    """
    k = widths.shape[1]
    a = np.maximum(widths, MIN_WIDTH)
    n_pad = PAD_LEFT + n_steps + k + 2
    scale = weight / np.prod(a, axis=1)
    half = 0.5 * a
    keep = centre - half.sum(axis=1) >= -PAD_LEFT
    scale = np.where(keep, scale, 0.0)
    base = row.astype(np.int64) * n_pad + 1
    n = centre.size
    corners = 2**k
    idx = np.empty((corners, k + 1, n), np.int64)
    val = np.empty((corners, k + 1, n))
    # row j gets F(j + 0.5) - F(j - 0.5) of each return's CDF F: its corners shifted by
    # half a step, then the k-th difference of the rows is the corners' B-spline taps
    for i, signs in enumerate(itertools.product((-1.0, 1.0), repeat=k)):
        s = np.asarray(signs)
        q = centre + np.einsum("nk,k->n", half, s) + (PAD_LEFT - 0.5)
        np.clip(q, 0.0, n_pad - k - 2.0, out=q)  # a corner past the end: past every row kept
        q0 = np.floor(q)
        taps = bspline_taps(k, q - q0)
        start = base + q0.astype(np.int64)
        for m in range(k + 1):
            idx[i, m] = start + m
        np.multiply(taps, np.prod(-s) * scale, out=val[i])
    d = np.bincount(idx.ravel(), val.ravel(), minlength=n_rows * n_pad)
    d = d.reshape(n_rows, n_pad)
    for _ in range(k):
        np.cumsum(d, axis=1, out=d)
    return d[:, PAD_LEFT : PAD_LEFT + n_steps]
