"""The TMF8820's zones in 3x3 mode as the emulator casts them: ray directions, weights.

Which zone looks where comes from THE zone table, ``drivers.tmf8820.zones`` (roll 0: the
package horizontal, ``2 1 0 / 5 4 3 / 8 7 6`` looking out); a mount's roll is part of the
sensor's ``Pose`` (``rotation_ypr(..., roll)``: right-handed about the optical axis, the
same convention as the table's ``roll_deg``). Sensor frame: x forward, y left, z up;
azimuth positive to the left, elevation positive up.

A zone's sensitivity over direction is its nominal extent with soft edges: the product
of two normal-CDF steps (azimuth, elevation) of width ``edge_deg``; rays are stratified
over the extent widened by ``3 * edge_deg`` on every side and weighted by it. The fitted
constants live in ``sim.optics`` (a frozen value from a data file), not here.
"""

from __future__ import annotations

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
    rays_per_zone: int, rng: np.random.Generator | None = None, edge_deg: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Unit ray directions in the sensor frame, ``(9, rays, 3)``, and each ray's solid
    angle times the zone's sensitivity in its direction, ``(9, rays)``.

    Rays are stratified on a ``g x g`` grid over each zone's angular extent (widened by
    ``EDGE_MARGIN * edge_deg``), jittered within their cells when ``rng`` is given (else
    cell centres). With ``edge_deg = 0`` the weights are the plain solid angles.
    """
    g = round(np.sqrt(rays_per_zone))
    if g * g != rays_per_zone:
        raise ValueError(f"rays_per_zone must be a square number, got {rays_per_zone}")
    nominal = np.radians(np.array([zone_extent_deg(z) for z in range(N_ZONES)]))  # (9, 4)
    m = np.radians(EDGE_MARGIN * edge_deg)
    ext = nominal + np.array([-m, m, -m, m])
    cell = np.arange(g * g)
    if rng is not None:
        ju, jv = rng.random((2, N_ZONES, g * g))
    else:
        ju = jv = np.full((N_ZONES, g * g), 0.5)
    daz, delv = (ext[:, 1] - ext[:, 0])[:, None], (ext[:, 3] - ext[:, 2])[:, None]
    az = ext[:, 0:1] + (cell % g + ju) * daz / g
    el = ext[:, 2:3] + (cell // g + jv) * delv / g
    ce = np.cos(el)
    dirs = np.stack([ce * np.cos(az), ce * np.sin(az), np.sin(el)], -1)
    omega = ce * daz * delv / (g * g)
    if edge_deg > 0:
        s = np.radians(edge_deg)
        step = lambda x, lo, hi: ndtr((x - lo) / s) - ndtr((x - hi) / s)  # noqa: E731
        omega = omega * step(az, nominal[:, 0:1], nominal[:, 1:2])
        omega = omega * step(el, nominal[:, 2:3], nominal[:, 3:4])
    return dirs, omega


def pulse_matrix(pulse: np.ndarray, pulse_peak: int, pulse_steps: int) -> np.ndarray:
    """``(N_BINS * pulse_steps, N_BINS)``: a unit return at position ``q / pulse_steps``
    (in bins, the spline-peak convention of ``zero_bin``) becomes row ``q``, the binned
    pulse."""
    s = pulse_steps
    q = np.arange(N_BINS * s)[:, None]
    j = np.arange(N_BINS)[None, :] * s - q + pulse_peak * s  # table index of bin i
    ok = (j >= 0) & (j < len(pulse))
    return np.where(ok, pulse[np.clip(j, 0, len(pulse) - 1)], 0.0)
