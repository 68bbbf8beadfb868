"""Where and how far: the range of a zone's deviation, read from the histogram itself.

The floor template (``FloorTemplate``) is the calibration frames' mean and spread per zone
and bin, ambient removed. A query zone's histogram departs from it where something is
that the floor is not: an *extra, earlier* return (an object or a wall: counts above the
template) or a *missing* return (a cliff or a divot: the floor's counts gone). Per bin the
departure is a z-score against the template's spread, the counts' Poisson noise (of the
expected counts and of the ambient) and a relative gain term; the first run of at least
``min_bins`` bins of one sign beyond ``z_threshold`` is the deviation. Its bin is the
departure-weighted centre of that run widened to the whole lobe of the same sign (for a
return, the peak of the extra pulse; for a missing return, where the floor's peak was),
turned into a one-way range with the zone's own time-to-bin map
(``ranges.bin_to_range(zone=...)``). Its uncertainty is the lobe's weighted spread and the
bin width (1/sqrt(12) bin) added in quadrature, in metres.

Only the bins of each zone's trim window are read: the same bins the detector models, so
nothing beyond the detection range is located. Pure numpy, no state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drivers.errors import ModelError
from robot_app.detection.ambient import ambient_level
from robot_app.detection.ranges import ZONE_BINS_PER_M, ZONE_ZERO_BIN, bin_to_range

N_ZONES, N_BINS = 9, 128
OBJECT, MISSING = "object", "missing"
GAIN_SPREAD = 0.08  # relative count spread allowed beyond the template's (unit gain, albedo)
# The optics' halo: the share of each zone's light spread evenly over the other eight
# zones, as fitted to the real captures by ``robot-app calibrate-emulator`` (``spread`` in
# sim/optics_tmf8820.json). Copied here as data, like ``ranges``' per-zone maps, so
# detection does not import the simulator.
HALO_SHARE = 0.08


@dataclass(frozen=True, eq=False)
class FloorTemplate:
    """Per zone and bin: ``mean`` and ``std`` ``(9, 128)`` of the calibration frames'
    ambient-removed counts, ``ambient`` ``(9,)`` their mean ambient level, the trim
    windows ``trims`` (nine ``(start, stop)``) and the number of frames."""

    mean: np.ndarray
    std: np.ndarray
    ambient: np.ndarray
    trims: tuple[tuple[int, int], ...]
    n_frames: int

    @property
    def window(self) -> tuple[int, int]:
        """The bins any zone's trim window covers: ``[first start, last stop)``."""
        return min(a for a, _ in self.trims), max(b for _, b in self.trims)

    @classmethod
    def fit(
        cls, histograms: np.ndarray, trims: tuple[tuple[int, int], ...], sigma: float = 5.0
    ) -> FloorTemplate:
        """From calibration histograms ``(n, 9, 128)`` (n >= 2)."""
        h = np.asarray(histograms, dtype=np.float64)
        if h.ndim != 3 or h.shape[1:] != (N_ZONES, N_BINS) or h.shape[0] < 2:
            raise ModelError(f"a floor template needs (n >= 2, 9, 128) histograms, got {h.shape}")
        if len(trims) != N_ZONES:
            raise ModelError(f"a floor template needs nine trim windows, got {len(trims)}")
        amb = ambient_level(h, sigma)
        x = h - amb[..., None]
        return cls(
            mean=x.mean(axis=0),
            std=x.std(axis=0, ddof=1),
            ambient=amb.mean(axis=0),
            trims=tuple((int(a), int(b)) for a, b in trims),
            n_frames=int(h.shape[0]),
        )


@dataclass(frozen=True)
class Located:
    """One zone's deviation: ``kind`` ``"object"`` (an extra, earlier return) or
    ``"missing"`` (the floor's return gone: a cliff or divot), at the one-way range
    ``range_m`` along the zone's line of sight, give or take ``sigma_m``; ``bin`` the
    fractional bin, ``z`` the strongest departure (in standard deviations)."""

    zone: int
    kind: str
    range_m: float
    sigma_m: float
    bin: float
    z: float

    def to_dict(self) -> dict:
        return {
            "zone": self.zone,
            "kind": self.kind,
            "range_m": self.range_m,
            "sigma_m": self.sigma_m,
            "bin": self.bin,
            "z": self.z,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Located:
        return cls(
            int(d["zone"]),
            str(d["kind"]),
            float(d["range_m"]),
            float(d["sigma_m"]),
            float(d["bin"]),
            float(d["z"]),
        )


def unmix(
    excess: np.ndarray, halo: float = HALO_SHARE, bins: tuple[int, int] = (0, N_BINS)
) -> np.ndarray:
    """Each zone's own part of ``excess`` ``(9, 128)``: the optics spread a share
    ``halo`` of every zone's counts evenly over the other eight, at the same range (each
    zone bins it with its own time zero and slope). On a common range grid the observed
    excess is ``M @ own`` with ``M = (1 - halo) I + halo / 8 (J - I)``, whose inverse is
    ``own_k = (observed_k - halo / 8 * sum_j observed_j) / (1 - 9 halo / 8)`` (the sum
    over every zone resampled to zone k's bins, ``ranges``' per-zone maps).

    Applied per sign, as a shrinkage: a zone's extra counts are reduced by the halo of
    the other zones' extra counts, never below zero, and its missing counts by the halo
    of theirs, never above zero. The subtraction is only as good as the halo model (a
    strong near return piles up and sharpens differently in each zone), so it may take
    away what could be halo but never turns a return into a missing one or back. Only
    bins ``[bins[0], bins[1])`` are unmixed (locating reads the trim windows); the others
    are returned as they are."""
    e = np.asarray(excess, dtype=np.float64)
    if halo <= 0.0:
        return e
    lo, hi = bins
    at, frac = _HALO_GATHER[0][:, :, lo:hi], _HALO_GATHER[1][:, :, lo:hi]
    padded = np.zeros((N_ZONES, N_BINS + 2))  # bins 128, 129: nothing
    padded[:, :N_BINS] = e
    out = e.copy()
    out[:, lo:hi] = 0.0
    for sign in (1.0, -1.0):
        part = np.maximum(sign * padded, 0.0).ravel()
        # every zone's counts on zone k's bins, summed over the zones: (9, hi - lo)
        total = (part[at] + frac * (part[at + 1] - part[at])).sum(axis=1)
        own = (part.reshape(N_ZONES, -1)[:, lo:hi] - (halo / 8.0) * total) / (
            1.0 - 9.0 * halo / 8.0
        )
        out[:, lo:hi] += sign * np.maximum(own, 0.0)
    return out


def _halo_gather() -> tuple[np.ndarray, np.ndarray]:
    """Where bin b of zone k lies in zone j's bins (the same range), for a linear
    interpolation: ``(at, frac)``, each ``(9, 9, 128)`` (k, j, b), ``at`` the flat index
    of the lower bin in a ``(9, 130)`` array (bins 128 and 129 a zero pad: outside zone
    j's bins the weight falls there) and ``frac`` the weight of the next."""
    bins = np.arange(N_BINS, dtype=np.float64)
    rng = (bins[None, :] - ZONE_ZERO_BIN[:, None]) / ZONE_BINS_PER_M[:, None]  # (k, b)
    pos = ZONE_ZERO_BIN[None, :, None] + ZONE_BINS_PER_M[None, :, None] * rng[:, None, :]
    inside = (pos >= 0.0) & (pos <= N_BINS - 1)
    i0 = np.clip(np.floor(pos), 0, N_BINS - 1).astype(np.intp)
    frac = np.where(inside & (i0 < N_BINS - 1), pos - i0, 0.0)
    i0 = np.where(inside, i0, N_BINS)
    at = np.arange(N_ZONES)[None, :, None] * (N_BINS + 2) + i0
    return at, frac


_HALO_GATHER = _halo_gather()


def departure(
    histograms: np.ndarray,
    template: FloorTemplate,
    sigma: float = 5.0,
    halo: float = HALO_SHARE,
) -> tuple[np.ndarray, np.ndarray]:
    """``(excess, z)`` ``(9, 128)`` each: the frame's ambient-removed counts minus the
    template's mean, with the optics' halo taken out (``unmix``) in the bins of the trim
    windows, and that in standard deviations of the observed counts."""
    h = np.asarray(histograms, dtype=np.float64)
    if h.shape != (N_ZONES, N_BINS):
        raise ModelError(f"locating needs one frame's (9, 128) histograms, got {h.shape}")
    amb = ambient_level(h, sigma)
    excess = unmix(h - amb[:, None] - template.mean, halo, template.window)
    var = (
        template.std**2
        + np.maximum(template.mean, 0.0)
        + amb[:, None]
        + (GAIN_SPREAD * np.maximum(template.mean, 0.0)) ** 2
        + 1.0
    )
    return excess, excess / np.sqrt(var)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open runs ``[a, b)`` of True in a 1-D mask."""
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def locate_zone(
    excess: np.ndarray,
    z: np.ndarray,
    zone: int,
    trim: tuple[int, int],
    *,
    z_threshold: float = 4.0,
    min_bins: int = 2,
) -> Located | None:
    """The first departing run of one zone (``excess``, ``z``: ``(128,)``), or None."""
    a, b = trim
    zz = z[a:b]
    first: tuple[int, int, float] | None = None  # start, stop, sign
    for sign in (1.0, -1.0):
        for lo, hi in _runs(sign * zz > z_threshold):
            if hi - lo >= min_bins:
                if first is None or lo < first[0]:
                    first = (lo, hi, sign)
                break
    if first is None:
        return None
    lo, hi, sign = first
    # widen to the whole lobe of that sign (the pulse's flanks), within the window
    e = sign * excess[a:b]
    while lo > 0 and e[lo - 1] > 0:
        lo -= 1
    while hi < len(e) and e[hi] > 0:
        hi += 1
    w = e[lo:hi]
    bins = np.arange(lo, hi, dtype=np.float64) + a
    centre = float((w * bins).sum() / w.sum())
    spread = float(np.sqrt((w * (bins - centre) ** 2).sum() / w.sum()))
    sigma_bins = float(np.hypot(spread, 1.0 / np.sqrt(12.0)))
    return Located(
        zone=int(zone),
        kind=OBJECT if sign > 0 else MISSING,
        range_m=float(bin_to_range(centre, zone=np.int64(zone))),
        sigma_m=sigma_bins / float(ZONE_BINS_PER_M[zone]),
        bin=centre,
        z=float(np.max(sign * zz[first[0] : first[1]])),
    )


def locate(
    histograms: np.ndarray,
    template: FloorTemplate,
    *,
    zones: list[int] | None = None,
    z_threshold: float = 4.0,
    min_bins: int = 2,
    sigma: float = 5.0,
    halo: float = HALO_SHARE,
) -> list[Located]:
    """The located deviation of each zone (of ``zones``, default all) that departs from
    the template; zones that do not are left out."""
    excess, z = departure(histograms, template, sigma, halo)
    out = []
    for k in range(N_ZONES) if zones is None else zones:
        hit = locate_zone(
            excess[k], z[k], k, template.trims[k], z_threshold=z_threshold, min_bins=min_bins
        )
        if hit is not None:
            out.append(hit)
    return out
