"""Range <-> histogram bin, from the TMF8820 short-range calibration, per zone or shared.

A *range* here is the one-way distance from the sensor along a zone's line of sight, in
metres. It is not the distance ahead of the robot: the mount's pitch and height turn one
into the other, and a config's ``range_m`` means this one-way range, in every zone.

Shared map (the centre zone, sensor-facts.md): ``peak_bin ~= 72.2 * d_m + 12.5`` for a
plane square to the sensor at ``d_m``. ``range_to_bin``, ``bin_to_range`` and
``trim_for_range`` use it unless given a zone.

Per-zone map (``ZONE_ZERO_BIN``, ``ZONE_BINS_PER_M``): the real zones differ. The numbers
come from the fit of the real plane sweep (``robot_app/data/tmf8820-plane-sweep.json.gz``)
that ``robot-app calibrate-emulator`` wrote into ``sim/zones.py``: ``ZERO_BIN`` per zone,
and ``BINS_PER_M`` per zone (per metre of *plane* distance) times ``k_z``, the harmonic
mean of the cosine of the zone's rays against the optical axis (what the emulator applies,
``sim.emulator.TMF8820Emulator._k``), which turns it into bins per metre of range along
the zone's rays: 69.0-71.7. Copied here as data, so detection does not import the
simulator; rerun that calibration and copy again if the sweep is refitted.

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
N_ZONES = 9

# Per zone (0-based, the sensor's zone order), from sim/zones.py ZERO_BIN and
# BINS_PER_M * k_z as fitted to the real plane sweep (see the module docstring).
ZONE_ZERO_BIN = np.array([12.51, 12.296, 12.302, 12.852, 12.801, 13.162, 12.872, 13.405, 13.333])
ZONE_BINS_PER_M = np.array([69.693, 70.047, 69.258, 71.471, 71.096, 69.036, 69.744, 71.66, 70.8])


def _slope_zero(zone: int | None) -> tuple[float | np.ndarray, float | np.ndarray]:
    if zone is None:
        return BINS_PER_M, ZERO_BIN
    z = np.asarray(zone)
    if z.dtype.kind not in "iu" or np.any((z < 0) | (z >= N_ZONES)):
        raise ModelError(f"zone must be an integer in 0..{N_ZONES - 1}, got {zone!r}")
    return ZONE_BINS_PER_M[z], ZONE_ZERO_BIN[z]


def range_to_bin(range_m: float | np.ndarray, zone: int | None = None) -> float | np.ndarray:
    """Fractional bin whose centre corresponds to the one-way range ``range_m``.

    ``zone`` (0..8, or an array of them) uses that zone's own calibration; ``None`` the
    shared centre-zone map.
    """
    slope, zero = _slope_zero(zone)
    return slope * np.asarray(range_m, dtype=np.float64) + zero


def bin_to_range(bin_index: float | np.ndarray, zone: int | None = None) -> float | np.ndarray:
    """One-way range in metres of a (fractional) bin index (per zone if ``zone`` is given)."""
    slope, zero = _slope_zero(zone)
    return (np.asarray(bin_index, dtype=np.float64) - zero) / slope


def _check_range(max_range_m) -> float:
    if isinstance(max_range_m, bool) or not (
        isinstance(max_range_m, int | float | np.integer | np.floating)
        and math.isfinite(max_range_m)
    ):
        raise ModelError(f"range_m must be a finite number of metres, got {max_range_m!r}")
    return float(max_range_m)


def _stop(max_range_m: float, start_bin: int, zone: int | None) -> int:
    stop = math.floor(float(range_to_bin(max_range_m, zone))) + 1
    if stop <= start_bin:
        lowest = float(bin_to_range(start_bin, zone))
        where = "" if zone is None else f" in zone {zone}"
        raise ModelError(
            f"range_m={max_range_m} m keeps no bins after bin {start_bin}{where}; "
            f"it must exceed {lowest:.3f} m"
        )
    return stop


def trim_for_range(max_range_m: float, start_bin: int = DEFAULT_TRIM[0]) -> tuple[int, int]:
    """The trim window ``[start_bin, stop)`` whose last bin lies within ``max_range_m``.

    One window for all zones, from the shared centre-zone map. "React within 0.4 m" keeps
    bins 13..41, so anything beyond 0.4 m (one-way, along the line of sight) cannot change
    the histogram the model sees (with ``norm_range="trim"``). ``zone_trims_for_range``
    gives each zone its own window.
    """
    r = _check_range(max_range_m)
    return (int(start_bin), int(_stop(r, int(start_bin), None)))


def zone_trims_for_range(
    range_m: float, start_bin: int = DEFAULT_TRIM[0]
) -> tuple[tuple[int, int], ...]:
    """Nine half-open windows ``[start_bin, stop_z)``, each zone's last bin within ``range_m``.

    ``range_m`` is the one-way range along each zone's line of sight (what a config's
    ``range_m`` means), turned into bins with each zone's own slope and zero
    (``ZONE_BINS_PER_M``, ``ZONE_ZERO_BIN``), so "react within 0.4 m" means 0.4 m in every
    zone. Pass the result as ``SurfaceModel(trim=...)``.
    """
    r = _check_range(range_m)
    start = int(start_bin)
    return tuple((start, _stop(r, start, z)) for z in range(N_ZONES))


def trim_range_m(trim: tuple[int, int], zone: int | None = None) -> tuple[float, float]:
    """The one-way ranges in metres covered by the bins of a trim window (per zone if given)."""
    start, stop = trim
    return (float(bin_to_range(start, zone)), float(bin_to_range(stop - 1, zone)))
