"""Emulated vs real histograms of the plane sweep: the rows of the validation table.

Used by the tests (thresholds from the simulator issue) and by the fit, which picks the
pile-up constant that makes the shapes agree best.
"""

from __future__ import annotations

import numpy as np

from robot_app.detection import ambient_level
from robot_app.detection.peaks import spline_peak_bins
from sim import emulate_plane
from sim.optics import Optics

DISTANCES_M = (0.05, 0.075, 0.10, 0.15, 0.20, 0.25, 0.30, 0.35, 0.40)


def compare(
    sweep, seed: int = 1, optics: Optics | None = None, distances_m=DISTANCES_M
) -> list[dict]:
    """One row per distance in ``distances_m``: the nearest real capture against one
    emulated frame at its distance (peak errors, count ratios, L1 of shapes, per zone)."""
    rows = []
    h_all = sweep.histograms.astype(np.float64)
    for d in distances_m:
        i = int(np.argmin(np.abs(sweep.dist_to_plane_m - d)))
        real = h_all[i]
        emu = emulate_plane(float(sweep.dist_to_plane_m[i]), n=1, seed=seed, optics=optics)[
            0
        ].astype(np.float64)
        rr = real - ambient_level(real)[:, None]
        ee = emu - ambient_level(emu)[:, None]
        l1 = np.abs(
            rr / np.abs(rr).sum(1, keepdims=True) - ee / np.abs(ee).sum(1, keepdims=True)
        ).sum(1)
        rows.append(
            {
                "d_m": float(sweep.dist_to_plane_m[i]),
                "peak_err_bins": np.abs(
                    spline_peak_bins(real, (13, 100)) - spline_peak_bins(emu, (13, 100))
                ),
                "count_ratio": ee.sum(1) / rr.sum(1),
                "l1": l1,
                "ambient_real": ambient_level(real).mean(),
                "ambient_emu": ambient_level(emu).mean(),
            }
        )
    return rows


def table(rows) -> str:
    """The rows as the printed validation table."""
    lines = [
        f"{'d cm':>6} {'max |peak err| bins':>20} {'counts emu/real min..max':>26} "
        f"{'max L1':>8} {'ambient real/emu':>18}"
    ]
    for r in rows:
        lines.append(
            f"{r['d_m'] * 100:6.1f} {r['peak_err_bins'].max():20.2f} "
            f"{r['count_ratio'].min():12.2f}..{r['count_ratio'].max():<12.2f} {r['l1'].max():8.3f} "
            f"{r['ambient_real']:9.0f}/{r['ambient_emu']:<8.0f}"
        )
    return "\n".join(lines)
