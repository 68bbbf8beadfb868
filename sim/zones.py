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
  near the sensor is shaded, ``r^3 / (r^3 + s^3)``;
- ``PULSE``: the zones' impulse response: real returns from the plane at 15-35 cm,
  aligned on their peak (index 4) and averaged, unit sum;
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
ZERO_BIN = np.array([12.416, 12.155, 12.17, 12.694, 12.565, 12.909, 12.758, 13.234, 13.169])
BINS_PER_M = np.array([72.844, 71.984, 72.488, 73.43, 71.895, 71.189, 72.955, 73.714, 74.175])
GAIN = np.array([4.1035e+05, 8.101e+05, 7.1739e+05, 7.4702e+05, 1.7267e+06, 1.5701e+06, 4.854e+05, 1.0268e+06, 9.2223e+05])
NEAR_M = np.array([0.053108, 0.081925, 0.082811, 0.077292, 0.12062, 0.1159, 0.058713, 0.092802, 0.09329])
AMBIENT = np.array([1.1335, 0.93951, 1.1808, 1.1532, 1.0182, 1.221, 1.2555, 0.92632, 1.1286])
ONSENSOR_BIAS_MM = np.array([-16.0, -22.5, -20.5, -12.5, -19.0, -13.0, -10.0, -7.0, -6.0])
AMBIENT_SHADE_M = 0.1286
AMBIENT_WHITE_COUNTS = 183
PULSE = np.array([6.26278e-06, 7.18229e-05, 0.0127252, 0.170933, 0.319522, 0.23421, 0.114805, 0.0491046, 0.0268024, 0.0182433, 0.0133134, 0.00984502, 0.00733077, 0.00546467, 0.00407578, 0.00308907, 0.00235781, 0.00179751, 0.00137986, 0.00105599, 0.000815095, 0.000642566, 0.000498089, 0.000400875, 0.000324977, 0.000263588, 0.000215755, 0.00017843, 0.00014463, 0.000110356, 8.84932e-05, 6.38793e-05, 4.89879e-05, 3.58908e-05, 2.35297e-05, 1.04656e-05, 1.36486e-06, 0, 0, 0])
PULSE_PEAK = 4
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
    """``(128, 128)`` matrix: a unit impulse in bin i becomes the pulse peaking at bin i."""
    m = np.zeros((N_BINS, N_BINS))
    for i in range(N_BINS):
        lo = i - PULSE_PEAK
        src0, dst0 = max(0, -lo), max(0, lo)
        n = min(len(PULSE) - src0, N_BINS - dst0)
        if n > 0:
            m[i, dst0 : dst0 + n] = PULSE[src0 : src0 + n]
    return m
