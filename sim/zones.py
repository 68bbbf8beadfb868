"""The TMF8820's optics in 3x3 mode, and its calibration against the real captures.

Geometry (sensor-facts.md): zone boundaries at -16.8/-4.8/4.8/16.8 deg horizontally and
-17.1/-5.1/5.1/17.1 deg vertically (outer zones 12 deg, centres at +-10.8 and +-11.1).
Zone ``z`` (0-based): row ``z // 3`` from the top, column ``z % 3`` from the *right*
looking out through the sensor (``2 1 0 / 5 4 3 / 8 7 6``). Sensor frame: x forward,
y left, z up; azimuth positive to the left, elevation positive up.

Calibration (fitted by ``robot-app calibrate-emulator`` on the real plane sweep; the numbers
below are its output):
- ``ZERO_BIN``, ``BINS_PER_M``: per-zone time-to-bin map of a plane square to the sensor;
- ``GAIN``, ``NEAR_M``: per-zone gain and near-field overlap: a zone's return from a plane
  at ``d`` follows ``gain / (d^2 + near^2)`` (emitter/receiver parallax), which the real
  totals obey to a few per cent from 8 to 40 cm;
- ``ONSENSOR_BIAS_MM``: per zone, what the on-sensor distance reads minus the truth;
- ``AMBIENT``: per-zone ambient factor; ``AMBIENT_SHADE_M``: ambient light on surfaces
  near the sensor is shaded, ``r^3 / (r^3 + s^3)``, fitted to the real ambient before time
  zero (where the return's pile-up cannot reach);
- ``PULSE``: the zones' binned impulse response, ``PULSE_STEPS`` entries per bin: entry
  ``j`` is the share of a return in the bin ``j / PULSE_STEPS - PULSE_PEAK`` bins after
  its peak position (real returns from the plane at 15-35 cm, aligned on their spline
  peaks; each sub-bin phase sums to one);
- ``PILEUP_N``: detection chances per zone in the first-photon pile-up model (the value
  that makes the emulated shapes closest to the real ones over the sweep); the other
  constants are fitted to the real histograms with that pile-up undone;
- ``REFERENCE``: the mean reference channel (raw counts), which the emulator reproduces.
"""

from __future__ import annotations

import numpy as np

H_EDGES_DEG = np.array([-16.8, -4.8, 4.8, 16.8])
V_EDGES_DEG = np.array([-17.1, -5.1, 5.1, 17.1])
TOP_EDGE_DEG = float(V_EDGES_DEG[-1])
N_ZONES = 9
N_BINS = 128
EMITTER_FWHM_DEG = 63.0

# --- fitted by sim/calibrate.py (do not edit by hand) ---------------------------------
ZERO_BIN = np.array([12.51, 12.296, 12.302, 12.852, 12.801, 13.162, 12.872, 13.405, 13.333])
BINS_PER_M = np.array([72.586, 71.606, 72.133, 72.998, 71.273, 70.511, 72.64, 73.255, 73.739])
GAIN = np.array([4.1439e+05, 8.1382e+05, 7.2348e+05, 7.5198e+05, 1.7228e+06, 1.5698e+06, 4.9057e+05, 1.0308e+06, 9.2932e+05])
NEAR_M = np.array([0.028354, 0.054171, 0.05653, 0.046931, 0.07915, 0.070395, 0.032264, 0.061459, 0.06252])
AMBIENT = np.array([1.0392, 0.85949, 1.083, 1.0536, 0.92755, 1.1161, 1.15, 0.84566, 1.0343])
ONSENSOR_BIAS_MM = np.array([-16.0, -22.5, -20.5, -12.5, -19.0, -13.0, -10.0, -7.0, -6.0])
AMBIENT_SHADE_M = 0.070248
AMBIENT_WHITE_COUNTS = 183
PULSE = np.array([6.64697e-06, 8.58333e-06, 8.12931e-06, 1.54299e-05, 4.52584e-05, 0.000134128, 0.00043022, 0.00245008, 0.011203, 0.0267181, 0.0503632, 0.109135, 0.193084, 0.247259, 0.284694, 0.316338, 0.319256, 0.307271, 0.292151, 0.262076, 0.223279, 0.195974, 0.172365, 0.138008, 0.105155, 0.0872833, 0.0741524, 0.0583996, 0.0458456, 0.0399306, 0.0356475, 0.0307178, 0.0266269, 0.0244856, 0.0228161, 0.0206658, 0.0186044, 0.0173752, 0.0164453, 0.0150819, 0.013695, 0.0128326, 0.012148, 0.0111757, 0.0101788, 0.00956837, 0.00904299, 0.00835027, 0.00761617, 0.00711497, 0.00677037, 0.00624793, 0.00568514, 0.00533973, 0.00507203, 0.00466969, 0.00426013, 0.00403388, 0.00382427, 0.00354337, 0.00327171, 0.00308386, 0.00292866, 0.00273557, 0.00249632, 0.00236299, 0.00224048, 0.00209615, 0.0019289, 0.00182424, 0.00173266, 0.0016244, 0.00148625, 0.00141291, 0.00134094, 0.00125317, 0.0011568, 0.00109235, 0.0010559, 0.000974695, 0.000901956, 0.00086056, 0.000823904, 0.000782362, 0.00072869, 0.000692728, 0.000663148, 0.000615498, 0.000586121, 0.000543738, 0.000527972, 0.000508324, 0.000468715, 0.0004588, 0.000453757, 0.000417911, 0.000390101, 0.000383563, 0.0003737, 0.000346591, 0.000334523, 0.000322234, 0.00031491, 0.000293597, 0.000285845, 0.000265442, 0.000263533, 0.000250274, 0.000244632, 0.000243434, 0.00023151, 0.000218022, 0.00020503, 0.00019595, 0.00019023, 0.000178605, 0.000171501, 0.000162263, 0.000161788, 0.000157264, 0.000145289, 0.000142473, 0.000137905, 0.000126191, 0.000121582, 0.000120805, 0.000114582, 0.000112184, 0.000105663, 0.000102226, 0.000104184, 9.71461e-05, 9.21315e-05, 9.17054e-05, 8.77702e-05, 8.30976e-05, 7.88403e-05, 7.78965e-05, 7.59862e-05, 6.75265e-05, 6.51043e-05, 6.13956e-05, 6.7932e-05, 6.32234e-05, 5.8951e-05, 5.08467e-05, 5.33046e-05, 4.96828e-05, 4.94053e-05, 4.56208e-05, 4.63909e-05, 3.74489e-05, 4.43349e-05, 3.63556e-05, 4.72966e-05, 3.63166e-05, 4.06718e-05, 3.64812e-05, 3.07097e-05, 0])
PULSE_PEAK = 4
PULSE_STEPS = 4
PILEUP_N = 3.5e+06
REFERENCE = np.array([4.2, 4.1, 4.0, 4.5, 4.0, 3.9, 4.1, 3.6, 3.7, 3.8, 15.9, 105.0, 1231.2, 21010.0, 57819.7, 45381.8, 24492.1, 13321.7, 9489.2, 7380.0, 5891.3, 4837.1, 3896.5, 3272.4, 2716.4, 2335.7, 2002.9, 1733.6, 1546.7, 1372.3, 1255.0, 1135.6, 1048.1, 975.6, 902.9, 841.3, 801.2, 736.5, 710.1, 666.1, 637.4, 603.2, 567.5, 545.5, 513.8, 494.0, 470.7, 444.6, 426.5, 408.6, 385.7, 379.7, 353.7, 342.0, 325.9, 311.6, 302.9, 284.8, 276.6, 262.7, 250.5, 240.6, 230.4, 222.0, 210.5, 201.8, 196.5, 187.8, 184.6, 174.8, 167.3, 161.7, 156.1, 151.8, 146.1, 144.4, 135.6, 132.1, 128.5, 124.8, 120.8, 117.6, 110.3, 109.2, 105.0, 101.9, 97.7, 94.8, 91.7, 87.4, 85.9, 82.4, 78.6, 76.3, 73.4, 70.0, 68.7, 65.0, 64.3, 60.9, 60.7, 57.5, 54.1, 52.3, 49.4, 48.1, 46.4, 44.4, 42.8, 40.8, 38.1, 37.3, 34.7, 34.5, 32.9, 31.3, 29.4, 27.9, 27.7, 25.4, 24.7, 23.9, 23.2, 22.3, 21.3, 20.3, 19.8, 18.1])
# --------------------------------------------------------------------------------------


def zone_extent_deg(z: int) -> tuple[float, float, float, float]:
    """``(az_lo, az_hi, el_lo, el_hi)`` of zone ``z`` in degrees."""
    row, col_from_right = divmod(z, 3)
    az_lo, az_hi = H_EDGES_DEG[col_from_right], H_EDGES_DEG[col_from_right + 1]
    band = 2 - row
    return float(az_lo), float(az_hi), float(V_EDGES_DEG[band]), float(V_EDGES_DEG[band + 1])


def stratified_directions(
    rays_per_zone: int, rng: np.random.Generator | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Unit ray directions in the sensor frame, ``(9, rays, 3)``, and each ray's solid angle
    ``(9, rays)``. Rays are stratified on a ``g x g`` grid over each zone's angular extent,
    jittered within their cells when ``rng`` is given (else cell centres)."""
    g = round(np.sqrt(rays_per_zone))
    if g * g != rays_per_zone:
        raise ValueError(f"rays_per_zone must be a square number, got {rays_per_zone}")
    ext = np.radians(np.array([zone_extent_deg(z) for z in range(N_ZONES)]))  # (9, 4)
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
    return dirs, ce * daz * delv / (g * g)


def pulse_matrix() -> np.ndarray:
    """``(128 * PULSE_STEPS, 128)``: a unit return at position ``q / PULSE_STEPS`` (in bins,
    the spline-peak convention of ``ZERO_BIN``) becomes row ``q``, the binned pulse."""
    s = PULSE_STEPS
    q = np.arange(N_BINS * s)[:, None]
    j = np.arange(N_BINS)[None, :] * s - q + PULSE_PEAK * s  # table index of bin i
    ok = (j >= 0) & (j < len(PULSE))
    return np.where(ok, PULSE[np.clip(j, 0, len(PULSE) - 1)], 0.0)
