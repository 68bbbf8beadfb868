"""The TMF8820's zones in 3x3 mode as the emulator casts them: ray directions, weights.

Which zone looks where comes from THE zone table, ``drivers.tmf8820.zones`` (roll 0: the
package horizontal, ``2 1 0 / 5 4 3 / 8 7 6`` looking out); a mount's roll is part of the
sensor's ``Pose`` (``rotation_ypr(..., roll)``: right-handed about the optical axis, the
same convention as the table's ``roll_deg``). Sensor frame: x forward, y left, z up;
azimuth positive to the left, elevation positive up.

A zone's sensitivity over direction is its nominal extent with soft edges: the product
of two normal-CDF steps (azimuth, elevation) of width ``edge_deg`` (a box blurred by a
normal of that width). Rays are stratified in proportion to it (inverse-CDF sampling in
each angle over the extent widened by ``3 * edge_deg``), so every ray of a zone carries
the same weight and soft edges cost no extra ray noise. The fitted constants live in
``sim.optics`` (a frozen value from a data file), not here.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.special import ndtr

from drivers.tmf8820.zones import H_EDGES_DEG, V_EDGES_DEG, zone_extent_deg

TOP_EDGE_DEG = float(V_EDGES_DEG[-1])
LEFT_EDGE_DEG = float(H_EDGES_DEG[-1])
N_ZONES = 9
N_BINS = 128
EMITTER_FWHM_DEG = 63.0
EDGE_MARGIN = 3.0  # rays reach this many edge widths beyond a zone's nominal extent


def stratified_directions(
    rays_per_zone: int,
    rng: np.random.Generator | None = None,
    edge_deg: float | np.ndarray = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Unit ray directions in the sensor frame, ``(9, rays, 3)``, and each ray's weight
    ``(9, rays)``: its share of the zone's sensitivity-weighted solid angle.

    Rays are stratified on a ``g x g`` grid in the zone's (azimuth, elevation)
    sensitivity, jittered within their cells when ``rng`` is given (else cell centres).
    ``edge_deg``: one width or one per zone. A zone with ``edge_deg = 0`` gets a uniform
    grid over its nominal extent and the weights are the plain solid angles.
    """
    g = round(np.sqrt(rays_per_zone))
    if g * g != rays_per_zone:
        raise ValueError(f"rays_per_zone must be a square number, got {rays_per_zone}")
    nominal = _NOMINAL_RAD  # (9, 4)
    cell = np.arange(g * g)
    if rng is not None:
        ju, jv = rng.random((2, N_ZONES, g * g))
    else:
        ju = jv = np.full((N_ZONES, g * g), 0.5)
    u, v = (cell % g + ju) / g, (cell // g + jv) / g  # (9, g*g) in [0, 1)
    daz, delv = (nominal[:, 1] - nominal[:, 0])[:, None], (nominal[:, 3] - nominal[:, 2])[:, None]
    sigma = np.radians(np.broadcast_to(np.asarray(edge_deg, dtype=np.float64), (N_ZONES,)))
    az = nominal[:, 0:1] + u * daz
    el = nominal[:, 2:3] + v * delv
    if (sigma > 0).any():
        soft = np.flatnonzero(sigma > 0)
        az[soft] = _soft_quantile(u[soft], nominal[soft, 0], nominal[soft, 1], sigma[soft])
        el[soft] = _soft_quantile(v[soft], nominal[soft, 2], nominal[soft, 3], sigma[soft])
    ce = np.cos(el)
    dirs = np.stack([ce * np.cos(az), ce * np.sin(az), np.sin(el)], -1)
    # the soft profile integrates to the nominal width, so the weights keep their sum
    return dirs, ce * daz * delv / (g * g)


_QUANTILE_GRID = 512
# each zone's nominal (az_lo, az_hi, el_lo, el_hi) in radians, from the zone table
_NOMINAL_RAD = np.radians(np.array([zone_extent_deg(z) for z in range(N_ZONES)]))
_NOMINAL_RAD.setflags(write=False)


def _soft_quantile(u: np.ndarray, lo: np.ndarray, hi: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Angles ``(z, k)`` at quantiles ``u`` of the soft box ``Phi((x - lo) / s) - Phi((x -
    hi) / s)`` of each zone (``lo``, ``hi``, ``sigma``: ``(z,)``)."""
    tables = _quantile_tables(tuple(lo.tolist()), tuple(hi.tolist()), tuple(sigma.tolist()))
    out = np.empty_like(u)
    for z, (x, cdf) in enumerate(tables):
        out[z] = np.interp(u[z], cdf, x)
    return out


@lru_cache(maxsize=64)
def _quantile_tables(lo: tuple, hi: tuple, sigma: tuple) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per zone, the angle grid and the normalised CDF of its soft box (cached: the same
    few zone profiles are sampled every frame)."""
    out = []
    for a, b, s in zip(lo, hi, sigma, strict=True):
        x = np.linspace(a - EDGE_MARGIN * s, b + EDGE_MARGIN * s, _QUANTILE_GRID)
        pdf = ndtr((x - a) / s) - ndtr((x - b) / s)
        cdf = np.concatenate([[0.0], np.cumsum(0.5 * (pdf[1:] + pdf[:-1]) * np.diff(x))])
        out.append((x, cdf / cdf[-1]))
    return out


def pulse_matrix(pulse: np.ndarray, pulse_peak: int, pulse_steps: int) -> np.ndarray:
    """``(N_BINS * pulse_steps, N_BINS)``: a unit return at position ``q / pulse_steps``
    (in bins, the spline-peak convention of ``zero_bin``) becomes row ``q``, the binned
    pulse."""
    s = pulse_steps
    q = np.arange(N_BINS * s)[:, None]
    j = np.arange(N_BINS)[None, :] * s - q + pulse_peak * s  # table index of bin i
    ok = (j >= 0) & (j < len(pulse))
    return np.where(ok, pulse[np.clip(j, 0, len(pulse) - 1)], 0.0)
