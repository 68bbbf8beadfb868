"""Range <-> histogram bin, from the TMF8820 short-range calibration.

Measured on the real plane sweep (sensor-facts.md): ``peak_bin ~= 72.2 * d_m + 12.5`` for
the centre zone (per-zone slopes 71.5-74.5). The paper quotes ~1.2 cm per bin; every public
calibration and the real captures say ~1.39 cm, which is what is used here.

A trim window is half-open, ``[start, stop)``, like Python's ``range``: the paper's
``(13, 73)`` keeps bins 13..72, i.e. one-way distances up to about 0.84 m.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.errors import ModelError

BINS_PER_M = 72.2
ZERO_BIN = 12.5
DEFAULT_TRIM = (13, 73)


def range_to_bin(range_m: float | np.ndarray) -> float | np.ndarray:
    """Fractional bin whose centre corresponds to the one-way distance ``range_m``."""
    return BINS_PER_M * np.asarray(range_m, dtype=np.float64) + ZERO_BIN


def bin_to_range(bin_index: float | np.ndarray) -> float | np.ndarray:
    """One-way distance in metres of a (fractional) bin index."""
    return (np.asarray(bin_index, dtype=np.float64) - ZERO_BIN) / BINS_PER_M


def trim_for_range(max_range_m: float, start_bin: int = DEFAULT_TRIM[0]) -> tuple[int, int]:
    """The trim window ``[start_bin, stop)`` whose last bin lies within ``max_range_m``.

    This is how the avoidance application's buffer distance is set: "react within 0.4 m"
    keeps bins 13..41, so anything beyond 0.4 m cannot change the histogram the model sees.
    """
    if not (isinstance(max_range_m, int | float) and math.isfinite(max_range_m)):
        raise ModelError(f"max_range_m must be a finite number of metres, got {max_range_m!r}")
    stop = math.floor(float(range_to_bin(max_range_m))) + 1
    if stop <= start_bin:
        lowest = float(bin_to_range(start_bin))
        raise ModelError(
            f"max_range_m={max_range_m} m keeps no bins after bin {start_bin}; "
            f"it must exceed {lowest:.3f} m"
        )
    return (int(start_bin), int(stop))


def trim_range_m(trim: tuple[int, int]) -> tuple[float, float]:
    """The one-way distances in metres covered by the bins of a trim window."""
    start, stop = trim
    return (float(bin_to_range(start)), float(bin_to_range(stop - 1)))
