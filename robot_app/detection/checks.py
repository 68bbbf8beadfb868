"""Is a batch of calibration frames usable? Clear errors instead of a model that flags all.

A dead, blinded, stuck or saturated sensor gives frames that scikit-learn fits with at
most convergence warnings, and the model then calls every real frame a deviation.
``check_calibration_frames`` refuses them first, naming the sensor, the frame and why.
"""

from __future__ import annotations

import numpy as np

from drivers.errors import ModelError

from .ambient import kde_mode
from .preprocess import as_histograms

COUNT_CEILING = 2**24 - 1  # the TMF8820 sends 24-bit bin counts
FLAT_TOP_BINS = 3  # this many equal bins at a zone's maximum: a clipped (piled-up) peak
FLAT_TOP_MIN_COUNTS = 1000.0  # ... when the maximum is this far above ambient
RETURN_SIGMAS = 6.0  # a return: some kept bin this many Poisson sigmas above ambient ...
RETURN_MIN_COUNTS = 20.0  # ... and at least this many counts above it
FIRST_FLOOR_BIN = 17  # bins 13-16 (0-6 cm) hold the cover-glass crosstalk every zone shows
# Shot noise: a bin's count over frames varies at least as a Poisson count does (variance
# ~ mean; real and emulated frames show a median variance/mean of 1.0-1.4). A zone whose
# bins vary this many times less is a stuck sensor repeating a frame with a count's jitter
SHOT_NOISE_MIN_RATIO = 0.2
SHOT_NOISE_MIN_COUNTS = 10.0  # bins with a mean below this are left out (too few counts)
SHOT_NOISE_MIN_BINS = 8  # ... and a zone with fewer such bins is not judged
SHOT_NOISE_MIN_FRAMES = 3


def check_calibration_frames(
    H: np.ndarray,
    *,
    name: str = "sensor",
    trim: tuple[int, int] | tuple[tuple[int, int], ...] | None = (13, 73),
    sigma: float = 5.0,
) -> None:
    """Raise ``ModelError`` naming ``name`` and the reason if frames cannot calibrate a model.

    Parameters
    ----------
    H : array (n, zones, bins)
        Raw counts of the calibration frames.
    name : str
        The sensor's name, used in the message.
    trim : (start, stop), one such window per zone, or None (all bins)
        Where the floor must show: a zone with no return above ambient inside its window
        in any frame never sees the floor (nor anything else) in the detection range.
    sigma : float
        KDE bandwidth of the ambient estimate, in counts.

    Refused: no frames; NaN, infinite or negative counts; a frame whose counts are all
    zero (a dead sensor) or whose every zone is constant (a flat frame); counts at the
    24-bit ceiling or a zone peak clipped flat over ``FLAT_TOP_BINS`` bins (saturation,
    pile-up flat tops); two identical frames (a stuck sensor or a repeated read: real
    frames carry shot noise and never repeat); frames that vary less than shot noise
    would make them (a zone whose bins' variance over the frames is below
    ``SHOT_NOISE_MIN_RATIO`` of their mean count, in the median over its bins of at least
    ``SHOT_NOISE_MIN_COUNTS``: one frame repeated with a count or two of jitter); a zone
    all zero in every frame; a zone with
    no return (``RETURN_SIGMAS`` Poisson sigmas and ``RETURN_MIN_COUNTS`` above its
    ambient) inside its trim window, from bin ``FIRST_FLOOR_BIN`` on (before it, the
    cover glass's crosstalk), in any frame.

    ``fit`` runs this with ``trim=None`` (the floor anywhere in the histogram): a sensor
    pitched down with the top of its field of view level sees the floor in its top zones
    only from about ``height / sin(12 deg)`` (0.48 m at 10 cm up), and within a shorter
    range an empty view is those zones' clear view. Pass the trim to ask the stricter
    question, whether every zone sees the floor inside the detection range.
    """
    where = f"{name}: calibration frames"
    arr = np.asarray(H)
    if arr.ndim != 3:
        raise ModelError(f"{where} must have shape (n, zones, bins), got {arr.shape}")
    n, n_zones, n_bins = arr.shape
    if n == 0 or n_zones == 0 or n_bins == 0:
        raise ModelError(f"{where}: none to fit (shape {arr.shape})")
    try:
        h = as_histograms(arr, name="counts")
    except ModelError as err:
        raise ModelError(f"{where}: {err}") from err
    flat_h = h.reshape(n, -1)
    zero = ~flat_h.any(axis=1)
    if zero.any():
        raise ModelError(
            f"{where}: {int(zero.sum())} of {n} frames are all zero (first: frame "
            f"{int(np.argmax(zero))}); is the sensor connected and measuring?"
        )
    flat = (np.ptp(h, axis=2) == 0).all(axis=1)
    if flat.any():
        raise ModelError(
            f"{where}: {int(flat.sum())} of {n} frames have no return in any zone (every "
            f"histogram constant; first: frame {int(np.argmax(flat))})"
        )
    top = h.max(axis=2)
    ceiling = top >= COUNT_CEILING
    if ceiling.any():
        f, z = np.argwhere(ceiling)[0]
        raise ModelError(
            f"{where}: counts at the 24-bit ceiling ({COUNT_CEILING}) in {int(ceiling.sum())} "
            f"zone histograms (first: frame {f}, zone {z}); the sensor is saturated"
        )
    ambient = kde_mode(h, float(sigma))
    eq = h == top[..., None]
    run = (
        eq[..., : n_bins - 2] & eq[..., 1 : n_bins - 1] & eq[..., 2:]
        if n_bins >= 3
        else eq[..., :0]
    )
    clipped = run.any(axis=2) & (top - ambient >= FLAT_TOP_MIN_COUNTS)
    if clipped.any():
        f, z = np.argwhere(clipped)[0]
        raise ModelError(
            f"{where}: zone peaks clipped flat over {FLAT_TOP_BINS}+ bins in "
            f"{int(clipped.sum())} zone histograms (first: frame {f}, zone {z}, "
            f"{top[f, z]:.0f} counts); the sensor is saturated (pile-up): move it farther "
            "from the surface or lower its gain"
        )
    if n > 1:
        rows = np.ascontiguousarray(flat_h)
        _, first, counts = np.unique(rows, axis=0, return_index=True, return_counts=True)
        if (counts > 1).any():
            dup = int(np.sort(first[counts > 1])[0])
            same = np.flatnonzero((rows == rows[dup]).all(axis=1))
            raise ModelError(
                f"{where}: {n - first.size} frames repeat another exactly (frames "
                f"{same[:5].tolist()} are identical); a stuck sensor or a repeated read: "
                "real frames carry shot noise and never repeat"
            )
    _check_shot_noise(h, where)
    dead = ~h.any(axis=(0, 2))
    if dead.any():
        raise ModelError(
            f"{where}: zone(s) {np.flatnonzero(dead).tolist()} are all zero in every frame"
        )
    if trim is None:
        windows = [(0, n_bins)] * n_zones
    elif len(trim) == 2 and np.ndim(trim[0]) == 0:
        windows = [tuple(int(v) for v in trim)] * n_zones
    else:
        windows = [tuple(int(v) for v in t) for t in trim]
    # The crosstalk of the cover glass returns at zero distance in every zone, floor or
    # not, and can rise above a dark floor's ambient: it is not a view of the floor.
    excess = np.stack(
        [
            (h[:, z, max(a, FIRST_FLOOR_BIN) : b] - ambient[:, z, None]).max(axis=1, initial=0.0)
            for z, (a, b) in enumerate(windows)
        ],
        axis=1,
    )
    need = RETURN_SIGMAS * np.sqrt(np.maximum(ambient, 0.0) + 1.0) + RETURN_MIN_COUNTS
    blind = ~(excess > need).any(axis=0)
    if blind.any():
        zs = np.flatnonzero(blind).tolist()
        raise ModelError(
            f"{where}: zone(s) {zs} show no return above ambient inside the trim window "
            f"{[windows[z] for z in zs]} in any of {n} frames: they never see the floor in "
            "the detection range (blocked, pointing away, or the range is too short)"
        )


def shot_noise_ratio(h: np.ndarray) -> np.ndarray:
    """Per zone, the median over its bins (mean count >= ``SHOT_NOISE_MIN_COUNTS``) of
    the bin's variance over the frames divided by its mean: about 1 or more for real
    counts (Poisson), NaN where too few bins have counts. ``h``: (n, zones, bins)."""
    mean = h.mean(axis=0)
    var = h.var(axis=0, ddof=1)
    out = np.full(h.shape[1], np.nan)
    for z in range(h.shape[1]):
        ok = mean[z] >= SHOT_NOISE_MIN_COUNTS
        if ok.sum() >= SHOT_NOISE_MIN_BINS:
            out[z] = float(np.median(var[z, ok] / mean[z, ok]))
    return out


def _check_shot_noise(h: np.ndarray, where: str) -> None:
    if h.shape[0] < SHOT_NOISE_MIN_FRAMES:
        return
    ratio = shot_noise_ratio(h)
    low = np.flatnonzero(np.nan_to_num(ratio, nan=np.inf) < SHOT_NOISE_MIN_RATIO)
    if low.size:
        z = int(low[0])
        raise ModelError(
            f"{where}: zone(s) {low.tolist()} vary far less than shot noise over the "
            f"{h.shape[0]} frames (zone {z}: variance {ratio[z]:.3g} x the mean count; "
            f"real counts give about 1, at least {SHOT_NOISE_MIN_RATIO}): a stuck sensor "
            "repeating one frame with a little jitter"
        )
