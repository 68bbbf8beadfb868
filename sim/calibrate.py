"""Fit the emulator's optics to real captures of a plane (``robot-app calibrate-emulator``).

FILE is a lab JSON capture of a plane square to the sensor at known distances (the
vendored ``robot_app/data/tmf8820-plane-sweep.json.gz``). The fit rewrites the marked
block of ``sim/zones.py``; the tests then check the emulator against the same captures.
Calibrated to the real data, not to the paper's result tables.

Steps: the reference pulse (mean reference channel); per zone the time-to-bin map (spline
peak of the return against distance, 8-40 cm); per zone ``gain / (d^2 + near^2)`` fitted to
the ambient-removed totals, then the gain scaled so the emulator reproduces them; per-zone
ambient factors against the emulator's ambient model.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np
from scipy.optimize import curve_fit

from drivers.labjson import read_lab_json

log = logging.getLogger(__name__)
ZONES_PY = Path(__file__).with_name("zones.py")
AMBIENT_SHADE_M = 0.1286  # fitted by hand to the real ambient against distance, r^3 law
AMBIENT_WHITE = 183.0  # counts per bin on the white plane at 40 cm, indoor light
FIT_RANGE_M = (0.08, 0.40)
PULSE_PEAK = 4
PULSE_LEN = 40


def _peak_bins(h: np.ndarray) -> np.ndarray:
    from scipy.interpolate import CubicSpline

    x = np.arange(h.shape[-1])
    out = np.empty(h.shape[:-1])
    for idx in np.ndindex(h.shape[:-1]):
        row = h[idx]
        top = 13 + int(np.argmax(row[13:100]))
        s = CubicSpline(x, row)
        fine = np.arange(top - 1, top + 1.0001, 0.01)
        out[idx] = fine[np.argmax(s(fine))]
    return out


def fit(path: str) -> dict[str, np.ndarray | float]:
    caps = read_lab_json(path)
    d = np.array([c.dist_to_plane_m for c in caps])
    h = np.stack([c.frame.histograms for c in caps]).astype(np.float64)
    ref = np.stack([c.frame.reference for c in caps]).astype(np.float64)
    sel = (d >= FIT_RANGE_M[0]) & (d <= FIT_RANGE_M[1])
    reference = ref.mean(axis=0)
    amb = h[:, :, :10].mean(axis=2)  # bins before time zero see only ambient light
    # The zones' impulse response: their returns from the plane, aligned on the peak bin
    # (the reference channel's long tail is internal to the package, not optical).
    mid = (d >= 0.15) & (d <= 0.35)
    aligned = []
    for i in np.flatnonzero(mid):
        for z in range(9):
            r = h[i, z] - amb[i, z]
            top = int(np.argmax(r[13:])) + 13
            seg = np.zeros(PULSE_LEN)
            part = r[top - PULSE_PEAK : top - PULSE_PEAK + PULSE_LEN]
            seg[: len(part)] = part
            aligned.append(seg / seg.sum())
    pulse = np.clip(np.mean(aligned, axis=0), 0, None)
    pulse /= pulse.sum()
    totals = (h - amb[..., None]).sum(axis=2)
    peaks = _peak_bins(h)
    slope, zero = np.empty(9), np.empty(9)
    near, scale = np.empty(9), np.empty(9)
    for z in range(9):
        slope[z], zero[z] = np.polyfit(d[sel], peaks[sel, z], 1)
        (a, c), _ = curve_fit(
            lambda x, a, c: a / (x**2 + c),
            d[sel],
            totals[sel, z],
            p0=(50.0, 0.01),
            sigma=totals[sel, z],
            bounds=([0, 0], [1e9, 1.0]),
        )
        scale[z], near[z] = a, np.sqrt(c)
    # the on-sensor distance's bias per zone (what it reports minus the true distance)
    onsensor = np.stack([c.frame.distances_mm for c in caps]).astype(np.float64)
    bias = np.median(onsensor[sel] - 1000.0 * d[sel, None], axis=0)
    return {
        "onsensor_bias": bias,
        "pulse": pulse,
        "pulse_peak": PULSE_PEAK,
        "reference": reference,
        "zero": zero,
        "slope": slope,
        "scale": scale,
        "near": near,
        "d": d,
        "amb": amb,
    }


def _block(values: dict) -> str:
    def arr(a, fmt="{:.5g}"):
        return "np.array([" + ", ".join(fmt.format(v) for v in a) + "])"

    pulse = ", ".join(f"{v:.6g}" for v in values["pulse"])
    reference = ", ".join(f"{v:.1f}" for v in values["reference"])
    return (
        f"ZERO_BIN = {arr(values['zero'])}\n"
        f"BINS_PER_M = {arr(values['slope'])}\n"
        f"GAIN = {arr(values['gain'])}\n"
        f"NEAR_M = {arr(values['near'])}\n"
        f"AMBIENT = {arr(values['ambient'])}\n"
        f"ONSENSOR_BIAS_MM = {arr(values['onsensor_bias'], '{:.1f}')}\n"
        f"AMBIENT_SHADE_M = {values['shade']:.5g}\n"
        f"AMBIENT_WHITE_COUNTS = {values['white']:.5g}\n"
        f"PULSE = np.array([{pulse}])\n"
        f"PULSE_PEAK = {values['pulse_peak']}\n"
        f"REFERENCE = np.array([{reference}])\n"
    )


def _write(block: str) -> None:
    src = ZONES_PY.read_text()
    pattern = re.compile(r"(# --- fitted by sim/calibrate.py.*?\n)(.*?)(# -{20,}\n)", re.S)
    if not pattern.search(src):
        raise SystemExit(f"{ZONES_PY}: calibration markers not found")
    ZONES_PY.write_text(pattern.sub(lambda m: m.group(1) + block + m.group(3), src, count=1))


def calibrate(path: str, *, write: bool = True) -> str:
    """Fit the emulator to the captures in ``path``; returns the constants block and,
    with ``write``, rewrites the marked block of ``sim/zones.py``."""
    from sim import emulator, zones

    v = fit(path)
    # First pass: the measured map and a unit gain, then scale gains and ambient factors.
    v.update(gain=np.ones(9), ambient=np.ones(9), shade=AMBIENT_SHADE_M, white=AMBIENT_WHITE)
    _apply(zones, v)
    ref_d = np.array([0.1, 0.2, 0.3, 0.4])
    emu_tot, emu_amb = [], []
    # signal only: no crosstalk, and no saturation (it would bite the ambient floor)
    xtalk, emulator.CROSSTALK_COUNTS = emulator.CROSSTALK_COUNTS, 0.0
    sat, emulator.SATURATION_COUNTS = emulator.SATURATION_COUNTS, None
    try:
        for dist in ref_d:
            lam, amb = emulator.TMF8820Emulator(
                emulator.plane_scene(dist, 0.0, "white"), seed=0
            ).expected([emulator.Pose(np.zeros(3), np.eye(3))])
            emu_tot.append((lam[0] - amb[0][:, None]).sum(axis=1))
            emu_amb.append(amb[0])
    finally:
        emulator.CROSSTALK_COUNTS, emulator.SATURATION_COUNTS = xtalk, sat
    emu_tot, emu_amb = np.array(emu_tot), np.array(emu_amb)
    real_tot = np.array([v["scale"] / (x**2 + v["near"] ** 2) for x in ref_d])
    v["gain"] = np.exp(np.mean(np.log(real_tot / emu_tot), axis=0))
    real_amb = np.array([v["amb"][np.argmin(np.abs(v["d"] - x))] for x in ref_d[1:]])
    v["ambient"] = np.mean(real_amb / emu_amb[1:], axis=0)
    _apply(zones, v)
    block = _block(v)
    if write:
        _write(block)
        log.info("wrote %s", ZONES_PY)
    return block


def _apply(zones, v: dict) -> None:
    zones.ZERO_BIN, zones.BINS_PER_M = v["zero"], v["slope"]
    zones.GAIN, zones.NEAR_M, zones.AMBIENT = v["gain"], v["near"], v["ambient"]
    zones.AMBIENT_SHADE_M, zones.AMBIENT_WHITE_COUNTS = v["shade"], v["white"]
    zones.PULSE, zones.PULSE_PEAK = v["pulse"], v["pulse_peak"]
    zones.REFERENCE = v["reference"]
    zones.ONSENSOR_BIAS_MM = v["onsensor_bias"]
