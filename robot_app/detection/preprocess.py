"""The paper's pre-processing (Eq. 2): ambient removal, L1 normalisation, bin trimming.

Normalisation: the paper's equation divides ``h - a`` by the L1 norm of the *raw*
histogram, its text says "unit L1 norm after ambient light has been removed". Both are
offered (``norm="raw"`` or ``norm="ambient_removed"``); the default is the text's reading,
``"ambient_removed"``, because only then is a histogram's shape independent of both the
surface's albedo and the ambient level (with the raw norm a brighter room shrinks every
normalised bin). A histogram whose norm is zero (the sensor's all-zero zone quirk) is
left as zeros rather than divided by zero.

Where the norm is taken: the paper normalises the whole histogram and trims afterwards
(``norm_range="histogram"``, the default). Then anything beyond the trim window still
changes the norm, so an object at 1.2 m shrinks every kept bin and is detected although it
lies outside the configured range. ``norm_range="trim"`` takes the norm over the kept bins
only, which makes the trim window a true detection range (what the avoidance application
needs when it sets a buffer distance).
"""

from __future__ import annotations

import functools

import numpy as np

from drivers.errors import ModelError

from .ambient import kde_mode

NORMS = ("ambient_removed", "raw")
NORM_RANGES = ("histogram", "trim")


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
    kind = arr.dtype.kind
    arr = arr.astype(np.float64, copy=False)
    if kind in "ub":  # unsigned counts (what the sensor sends): nothing to check
        return arr
    if kind == "i":
        if arr.size and arr.min() < 0:
            where = np.argwhere(arr < 0)[0]
            raise ModelError(f"{name} contain negative counts (first at index {tuple(where)})")
        return arr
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
    norm_range: str = "histogram",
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
    norm_range : "histogram" or "trim"
        Whether that norm is taken over all bins (the paper) or over the trim window.

    Returns
    -------
    array (..., stop - start) float64
    """
    if norm not in NORMS:
        raise ModelError(f"norm must be one of {NORMS}, got {norm!r}")
    if norm_range not in NORM_RANGES:
        raise ModelError(f"norm_range must be one of {NORM_RANGES}, got {norm_range!r}")
    h = as_histograms(histograms)
    if h.ndim < 1:
        raise ModelError("histograms must have a bins axis")
    if trim is not None:
        trim = check_trim(trim, h.shape[-1])
    if not sigma > 0:
        raise ModelError(f"sigma must be > 0 counts, got {sigma!r}")
    out = h - kde_mode(h, sigma)[..., None] if ambient else h.copy()
    kept = slice(None) if trim is None else slice(trim[0], trim[1])
    if normalize:
        basis = out if norm == "ambient_removed" else h
        if norm_range == "trim":
            basis = basis[..., kept]
        l1 = np.abs(basis).sum(axis=-1, keepdims=True)
        # Where the norm is zero every value of ``out`` already is (all bins equal).
        np.divide(out, l1, out=out, where=l1 > 0)
    return out[..., kept]


def check_zone_trims(
    trim, n_zones: int, n_bins: int
) -> tuple[tuple[int, int], ...] | tuple[int, int]:
    """Validate ``trim``: one ``(start, stop)`` for all zones, or one per zone.

    Returns the single window as ``(start, stop)`` or the per-zone ones as a tuple of
    ``n_zones`` windows.
    """
    try:
        items = list(trim)
    except TypeError as err:
        raise ModelError(
            f"trim must be (start, stop) or {n_zones} such pairs, got {trim!r}"
        ) from err
    if len(items) == 2 and all(np.ndim(v) == 0 for v in items):
        return check_trim(trim, n_bins)
    if len(items) != n_zones:
        raise ModelError(
            f"trim must be (start, stop) or one pair per zone ({n_zones}), got {len(items)} items"
        )
    return _check_each_trim(items, n_bins)


def _check_each_trim(items, n_bins: int) -> tuple[tuple[int, int], ...]:
    """``check_trim`` on each zone's window, naming the zone of a bad one."""
    out = []
    for z, t in enumerate(items):
        try:
            out.append(check_trim(t, n_bins))
        except ModelError as err:
            raise ModelError(f"trim of zone {z}: {err}") from err
    return tuple(out)


def zone_features(
    histograms: np.ndarray,
    trims: tuple[tuple[int, int], ...],
    *,
    sigma: float = 5.0,
    ambient: bool = True,
    normalize: bool = True,
    norm: str = "ambient_removed",
    norm_range: str = "histogram",
) -> np.ndarray:
    """``preprocess`` with a window per zone: ``(n, zones, bins)`` -> ``(n, sum of widths)``.

    Zone ``z`` keeps bins ``trims[z]``; with ``norm_range="trim"`` its norm is taken over
    its own window. The zones' kept bins are concatenated in zone order. All zones at
    once: one gather of the kept bins and one division; the norms over the trims are
    summed window by window (so the same to the last bit as a zone-by-zone loop).
    """
    h = as_histograms(histograms)
    if h.ndim != 3 or len(trims) != h.shape[1]:
        raise ModelError(
            f"zone_features needs (n, zones, bins) histograms and one trim per zone, got "
            f"{h.shape} and {len(trims)} trims"
        )
    if norm not in NORMS:
        raise ModelError(f"norm must be one of {NORMS}, got {norm!r}")
    if norm_range not in NORM_RANGES:
        raise ModelError(f"norm_range must be one of {NORM_RANGES}, got {norm_range!r}")
    if not sigma > 0:
        raise ModelError(f"sigma must be > 0 counts, got {sigma!r}")
    n, n_zones, n_bins = h.shape
    take, starts, widths = _zone_gather(_checked_trims(trims, n_bins), n_bins)
    out = h - kde_mode(h, sigma)[..., None] if ambient else h
    kept = out.reshape(n, n_zones * n_bins).take(take, axis=1)  # C order (``[:, take]`` is F)
    if not normalize:
        return kept
    if norm_range == "trim":
        basis = kept if norm == "ambient_removed" else h.reshape(n, -1).take(take, axis=1)
        # window by window: numpy's pairwise sum in the very order of a zone-by-zone loop
        # (a segmented sum rounds the last bit otherwise, and the mixtures' EM can carry
        # that to 1e-9); one abs for all windows, each window's sum into its column
        mag = np.abs(basis)
        l1 = np.empty((n, n_zones))
        for z, (a, b) in enumerate(zip(starts.tolist(), (starts + widths).tolist(), strict=True)):
            np.add.reduce(mag[:, a:b], axis=1, out=l1[:, z])
    else:
        basis = out if norm == "ambient_removed" else h
        l1 = np.abs(basis).sum(axis=-1)
    # A zero norm divides nothing (as in ``preprocess``): the values are left as they are.
    l1[l1 == 0] = 1.0
    kept /= np.repeat(l1, widths, axis=1)
    return kept


def _checked_trims(trims, n_bins: int) -> tuple[tuple[int, int], ...]:
    """``_check_each_trim``, remembered for windows given as tuples (a model's ``trim_``:
    every frame it scores asks again)."""
    try:
        return _checked_trims_cached(trims, n_bins)
    except TypeError:  # unhashable (lists): checked every time
        return _check_each_trim(trims, n_bins)


@functools.lru_cache(maxsize=32)
def _checked_trims_cached(trims, n_bins: int) -> tuple[tuple[int, int], ...]:
    return _check_each_trim(trims, n_bins)


@functools.lru_cache(maxsize=32)
def _zone_gather(
    trims: tuple[tuple[int, int], ...], n_bins: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flat indices of every zone's kept bins in a ``(zones * bins)`` row, where each
    zone's run of them starts, and its length."""
    take = np.concatenate([z * n_bins + np.arange(a, b) for z, (a, b) in enumerate(trims)])
    widths = np.array([b - a for a, b in trims])
    starts = np.concatenate([[0], np.cumsum(widths)[:-1]])
    for a in (take, starts, widths):
        a.setflags(write=False)
    return take, starts, widths
