"""The paper's pre-processing (Eq. 2): ambient removal, L1 normalisation, bin trimming.

Normalisation: the paper's equation divides ``h - a`` by the L1 norm of the *raw*
histogram, its text says "unit L1 norm after ambient light has been removed". Both are
offered (``norm="raw"`` or ``norm="ambient_removed"``); the default is the text's reading,
``"ambient_removed"``, because only then is a histogram's shape independent of both the
surface's albedo and the ambient level (with the raw norm a brighter room shrinks every
normalised bin). A histogram whose norm is zero (the sensor's all-zero zone quirk) is
left as zeros rather than divided by zero.
"""

from __future__ import annotations

import numpy as np

from drivers.errors import ModelError

from .ambient import ambient_level

NORMS = ("ambient_removed", "raw")


def check_trim(trim: tuple[int, int], n_bins: int) -> tuple[int, int]:
    """Validate a half-open trim window against a histogram length."""
    try:
        start, stop = (int(v) for v in trim)
    except (TypeError, ValueError) as err:
        raise ModelError(f"trim must be a pair of bin indices (start, stop), got {trim!r}") from err
    if not 0 <= start < stop <= n_bins:
        raise ModelError(f"trim {trim!r} must satisfy 0 <= start < stop <= {n_bins} bins")
    return (start, stop)


def as_histograms(h: np.ndarray, *, name: str = "histograms") -> np.ndarray:
    """``h`` as float64, refusing NaN, infinities and negative counts with a clear error."""
    arr = np.asarray(h)
    if arr.dtype.kind not in "uifb":
        raise ModelError(f"{name} must be numeric counts, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    if not np.isfinite(arr).all():
        where = np.argwhere(~np.isfinite(arr))[0]
        raise ModelError(f"{name} contain NaN or infinite values (first at index {tuple(where)})")
    if (arr < 0).any():
        where = np.argwhere(arr < 0)[0]
        raise ModelError(f"{name} contain negative counts (first at index {tuple(where)})")
    return arr


def preprocess(
    histograms: np.ndarray,
    *,
    sigma: float = 5.0,
    trim: tuple[int, int] | None = (13, 73),
    ambient: bool = True,
    normalize: bool = True,
    norm: str = "ambient_removed",
) -> np.ndarray:
    """Pre-process raw histograms as in the paper.

    Parameters
    ----------
    histograms : array (..., bins)
        Raw counts, not ambient-corrected.
    sigma : float
        KDE bandwidth for the ambient level, in counts.
    trim : (start, stop) or None
        Half-open bin window kept *after* ambient removal and normalisation.
    ambient, normalize : bool
        Switches for the ablation study (ambient correction, normalisation).
    norm : "ambient_removed" or "raw"
        Which L1 norm divides the histogram (see the module docstring).

    Returns
    -------
    array (..., stop - start) float64
    """
    if norm not in NORMS:
        raise ModelError(f"norm must be one of {NORMS}, got {norm!r}")
    h = as_histograms(histograms)
    if h.ndim < 1:
        raise ModelError("histograms must have a bins axis")
    if trim is not None:
        trim = check_trim(trim, h.shape[-1])
    out = h - ambient_level(h, sigma)[..., None] if ambient else h.copy()
    if normalize:
        l1 = np.abs(out if norm == "ambient_removed" else h).sum(axis=-1, keepdims=True)
        np.divide(out, l1, out=out, where=l1 > 0)
        out[np.broadcast_to(l1 == 0, out.shape)] = 0.0
    if trim is not None:
        out = out[..., trim[0] : trim[1]]
    return out
