"""The one zone table: which of the TMF8820's nine zones looks where, for a mount's roll.

Everything that maps a zone to a direction (the avoidance policy, the emulator, the live
views) reads this module; nothing else hard-codes a zone layout.

Zones are 0-based in firmware channel order (channel ``z + 1``; the reference channel 0
is removed), as in ``Frame.histograms``.

**Roll 0** is the package horizontal with the pin 7-12 edge up (VCSEL on the right),
which is the ams datasheet's "Zones Definition" (DS000693, Fig. 33) drawn in scene
directions. Looking out through the sensor (row 0 at the top, column 0 on the left)::

    2 1 0
    5 4 3
    8 7 6

``roll_deg`` is a right-handed rotation of the package about its optical axis (x forward;
y left, z up): +90 turns the sensor's left toward up, which a person looking out through
the sensor sees as the scene layout turning *clockwise*. The lab's boards in their public
posed captures (package turned, VCSEL up) read, looking out::

    0 3 6
    1 4 7
    2 5 8

which is ``roll_deg = -90`` (equivalently 270) here. Check a real mount by covering one
side of the field of view and watching which zones drop (``robot-app sensors``).

Angles: azimuth positive to the left, elevation positive up, in the mount's frame before
its roll is applied to the package (the sensor's own frame).
"""

from __future__ import annotations

import math

import numpy as np

N_ZONES = 9

# Zone boundaries of the 3x3 mode (sensor-facts.md): outer zones ~12 deg, the centre ~9.6.
H_EDGES_DEG = np.array([-16.8, -4.8, 4.8, 16.8])
V_EDGES_DEG = np.array([-17.1, -5.1, 5.1, 17.1])

GRID_ROLL0 = np.array([[2, 1, 0], [5, 4, 3], [8, 7, 6]])
LAB_BOARD_ROLL_DEG = -90.0


def zone_extent_deg(z: int) -> tuple[float, float, float, float]:
    """``(az_lo, az_hi, el_lo, el_hi)`` of zone ``z`` in degrees at roll 0."""
    if not 0 <= z < N_ZONES:
        raise ValueError(f"zone must be in 0..8, got {z}")
    row, col = np.argwhere(GRID_ROLL0 == z)[0]
    # column 0 is the left, i.e. the highest azimuth; row 0 is the top
    az_lo, az_hi = H_EDGES_DEG[2 - col], H_EDGES_DEG[3 - col]
    el_lo, el_hi = V_EDGES_DEG[2 - row], V_EDGES_DEG[3 - row]
    return float(az_lo), float(az_hi), float(el_lo), float(el_hi)


def _centres_roll0_deg() -> np.ndarray:
    ext = np.array([zone_extent_deg(z) for z in range(N_ZONES)])
    return np.stack([(ext[:, 0] + ext[:, 1]) / 2, (ext[:, 2] + ext[:, 3]) / 2], axis=1)


def zone_centres_deg(roll_deg: float = 0.0) -> np.ndarray:
    """``(9, 2)`` azimuth (left +) and elevation (up +) of each zone's centre, in degrees,
    for a package rolled by ``roll_deg`` (any angle; exact for the tangent-plane offsets,
    since a roll about the optical axis rotates them rigidly)."""
    c = np.radians(_centres_roll0_deg())
    u, v = np.tan(c[:, 0]), np.tan(c[:, 1]) / np.cos(c[:, 0])  # direction (1, u, v)
    r = math.radians(roll_deg)
    cr, sr = math.cos(r), math.sin(r)
    u2, v2 = u * cr - v * sr, u * sr + v * cr
    az = np.arctan(u2)
    el = np.arctan2(v2, np.hypot(1.0, u2))
    return np.degrees(np.stack([az, el], axis=1))


def _quarter_turns(roll_deg: float) -> int:
    q = roll_deg / 90.0
    if not math.isfinite(q) or abs(q - round(q)) > 1e-9:
        raise ValueError(f"a zone grid needs a roll that is a multiple of 90 deg, got {roll_deg}")
    return round(q) % 4


def zone_grid(roll_deg: float = 0.0) -> np.ndarray:
    """``(3, 3)`` zone indices as seen looking out through the sensor (row 0 top, column 0
    left) for a roll that is a multiple of 90 deg."""
    # +90 deg turns the layout clockwise as seen looking out; np.rot90 turns it
    # counter-clockwise for a positive k.
    return np.rot90(GRID_ROLL0, k=-_quarter_turns(roll_deg)).copy()


def zone_rows_cols(roll_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Per zone, its row (0 top) and column (0 left) looking out, ``(9,)`` each."""
    grid = zone_grid(roll_deg)
    rows, cols = np.empty(N_ZONES, int), np.empty(N_ZONES, int)
    for r in range(3):
        for c in range(3):
            rows[grid[r, c]], cols[grid[r, c]] = r, c
    return rows, cols


def as_image(values: np.ndarray, roll_deg: float = 0.0) -> np.ndarray:
    """Per-zone values ``(..., 9)`` laid out as ``(..., 3, 3)`` the way the zones look
    (left on the image is left looking out through the sensor)."""
    values = np.asarray(values)
    return values[..., zone_grid(roll_deg)]
