"""Fit the zones' angular response, a unit's constants and a capture set's setup to posed
captures (the lab's pyramid, ``robot_app.emulator_fit.posed``).

What a plane square to the sensor cannot show - how much light a zone collects from
beyond its nominal edges (``Optics.edge_deg``) and the optical spread between zones
(``Optics.spread``) - is fitted here, on the captures not held out. Two nuisances are
fitted with it, both fixed for the whole capture set and both physical:

- the unit (``sim.optics.Unit``): the pyramid was captured with another unit than the
  plane sweep; its time zero and gain per zone are its own;
- the setup (``posed.Setup``): the recorded poses miss the truth by a fixed hand-eye
  offset (sensor offset and tilt on the arm, the mesh's placement). Without it, whole
  captures are 0.4 bins (6 mm) early or late at random, which no optics can explain.

Nothing is fitted per capture. Held-out captures (every 4th of each file) are reported
separately. The result (unit and setup) is ``robot_app/data/lcspc-pyramid-fit.json``.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.errors import ConfigError
from robot_app.detection.peaks import spline_peak_bins
from robot_app.emulator_fit import posed
from sim.emulator import TMF8820Emulator, onsensor_distances
from sim.optics import Optics, Unit

log = logging.getLogger(__name__)
EDGE_GRID_DEG = (0.0, 1.0, 2.0, 3.0)
SPREAD_GRID = (0.0, 0.04, 0.08, 0.12, 0.16, 0.24)
ZONE_EDGES_DEG = (0.0, 1.0, 2.0, 3.0, 4.0)
SECOND_SHARES = (0.0, 0.0025, 0.005, 0.01, 0.02, 0.05, 0.1)
SETUP_STEPS = np.r_[[0.003] * 6, [0.01] * 3]  # finite-difference steps (m, m, rad)
UNIT_NAME = "lcspc-pyramid unit"
FIT_FILE = Path(__file__).resolve().parents[1] / "data" / "lcspc-pyramid-fit.json"


@dataclass(frozen=True, eq=False)
class PosedFit:
    """A capture set's unit and setup."""

    unit: Unit
    setup: posed.Setup

    def save(self, path: str | Path) -> None:
        u = self.unit
        d = {
            "unit": {
                "zero_bin": u.zero_bin.tolist(),
                "gain": u.gain.tolist(),
                "onsensor_bias_mm": u.onsensor_bias_mm.tolist(),
                "crosstalk_counts": u.crosstalk_counts,
                "name": u.name,
            },
            "setup": {
                "sensor_offset_m": list(map(float, self.setup.sensor_offset_m)),
                "mesh_offset_m": list(map(float, self.setup.mesh_offset_m)),
                "sensor_rotvec_rad": list(map(float, self.setup.sensor_rotvec_rad)),
            },
        }
        Path(path).write_text(json.dumps(d, indent=1) + "\n", encoding="utf-8")

    @classmethod
    def load(cls, path: str | Path = FIT_FILE) -> PosedFit:
        path = Path(path)
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
            unit = Unit(**d["unit"])
            s = d["setup"]
            vec = np.r_[s["sensor_offset_m"], s["mesh_offset_m"], s["sensor_rotvec_rad"]]
            if vec.shape != (9,) or not np.isfinite(vec).all():
                raise ValueError("setup needs three finite 3-vectors")
            return cls(unit, posed.Setup.from_vector(vec))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise ConfigError(f"{path}: cannot read the posed fit ({err})") from None
        except (KeyError, TypeError, ValueError) as err:
            raise ConfigError(f"{path}: bad posed fit ({err})") from None


def _emulate(caps, optics: Optics, setup: posed.Setup | None, seed: int = 0) -> np.ndarray:
    emu = TMF8820Emulator(posed.pyramid_scene(caps.triangles), seed=seed, optics=optics)
    return posed.emulate(caps, emu, posed.LAB_BOARD_ROLL_DEG, setup)


def fit_unit(caps, optics: Optics, setup: posed.Setup | None, rounds: int = 2) -> Unit:
    """The unit's per-zone time zero and gain: the median peak offset (real - emulated)
    over zones with one return in both, and the median count ratio."""
    unit = optics.unit
    real_peaks = spline_peak_bins(caps.histograms, posed.PEAK_WINDOW)
    for _ in range(rounds):
        e = _emulate(caps, optics.with_unit(unit), setup)
        c = posed.compare(caps.histograms, e)
        one = ~c["two_real"] & ~c["two_emu"]
        shift = real_peaks - spline_peak_bins(e, posed.PEAK_WINDOW)
        dz = np.array(
            [np.median(shift[one[:, z], z]) if one[:, z].sum() >= 5 else 0.0 for z in range(9)]
        )
        ratio = np.median(c["count_ratio"], axis=0)
        unit = Unit(
            zero_bin=unit.zero_bin + dz,
            gain=unit.gain / ratio,
            onsensor_bias_mm=unit.onsensor_bias_mm,
            crosstalk_counts=unit.crosstalk_counts,
            name=UNIT_NAME,
        )
    return unit


def fit_setup(caps, optics: Optics, setup: posed.Setup, iterations: int = 2) -> posed.Setup:
    """Gauss-Newton on the peak positions of zones with one return in both: the fixed
    hand-eye offset that best explains the whole-capture timing offsets."""
    real_peaks = spline_peak_bins(caps.histograms, posed.PEAK_WINDOW)
    x = setup.vector()
    for _ in range(iterations):
        e0 = _emulate(caps, optics, posed.Setup.from_vector(x))
        c = posed.compare(caps.histograms, e0)
        one = ~c["two_real"] & ~c["two_emu"]
        r0 = (real_peaks - spline_peak_bins(e0, posed.PEAK_WINDOW))[one]
        jac = []
        for k, h in enumerate(SETUP_STEPS):
            dx = np.zeros(9)
            dx[k] = h
            ek = _emulate(caps, optics, posed.Setup.from_vector(x + dx))
            jac.append(((real_peaks - spline_peak_bins(ek, posed.PEAK_WINDOW))[one] - r0) / h)
        step, *_ = np.linalg.lstsq(np.array(jac).T, -r0, rcond=None)
        x = x + step
        log.info("setup %s, peak residual rms %.3f bins", np.round(x, 4), np.sqrt(np.mean(r0**2)))
    return posed.Setup.from_vector(x)


def refine_edges(caps, optics: Optics, unit: Unit, setup, say=None) -> Optics:
    """Each zone's own edge width: one pass of coordinate descent over ``ZONE_EDGES_DEG``,
    a zone at a time, on that zone's shape L1 and two-return agreement (a zone's edge
    changes its own histogram only, but for the small spread)."""
    edges = np.array(optics.edge_deg, dtype=np.float64)
    for z in range(9):
        scores = []
        for e in ZONE_EDGES_DEG:
            trial = edges.copy()
            trial[z] = e
            c = posed.compare(
                caps.histograms,
                _emulate(caps, optics.replace(edge_deg=trial).with_unit(unit), setup),
            )
            scores.append(
                float(np.mean(c["l1"][:, z]) + np.mean(c["two_real"][:, z] != c["two_emu"][:, z]))
            )
        edges[z] = ZONE_EDGES_DEG[int(np.argmin(scores))]
        if say is not None:
            say(f"zone {z}: edge {edges[z]:.1f} deg (scores {np.round(scores, 3).tolist()})")
    return optics.replace(edge_deg=edges)


def fit_onsensor(caps, optics: Optics, setup: posed.Setup, shares=SECOND_SHARES) -> float:
    """The emulated on-sensor finder's threshold for a second object (a share of the
    strongest peak) that best matches when the real sensor reports one (its ``#Obj``)."""
    emu = TMF8820Emulator(posed.pyramid_scene(caps.triangles), seed=0, optics=optics)
    poses = [posed.sensor_pose(p, posed.LAB_BOARD_ROLL_DEG) for p in setup.apply(caps.poses)]
    counts = np.concatenate(
        [
            np.stack(
                [
                    f.histograms
                    for f in emu.render(poses[i : i + 32], names=["s"] * len(poses[i : i + 32]))
                ]
            )
            for i in range(0, len(poses), 32)
        ]
    )
    real = caps.confidences2 > 0
    agree = [
        np.mean(
            (onsensor_distances(counts, optics.replace(onsensor_second_share=s))[3] > 0) == real
        )
        for s in shares
    ]
    return float(shares[int(np.argmax(agree))])


def score(c: dict[str, np.ndarray]) -> float:
    """What the angular fit minimises: the mean shape L1 plus the share of zones whose
    two-return verdict differs."""
    return float(np.mean(c["l1"]) + np.mean(c["two_real"] != c["two_emu"]))


def fit_posed(
    caps: posed.PosedCaptures,
    optics: Optics,
    *,
    edges=EDGE_GRID_DEG,
    spreads=SPREAD_GRID,
    report: Callable[[str], None] | None = None,
) -> tuple[Optics, PosedFit]:
    """Unit and setup, then ``edge_deg`` (one for all zones) and ``spread`` by grid
    search (each candidate with its own unit), then each zone's own edge, then the setup
    and unit again, then the on-sensor second-object threshold; on the captures not held
    out.
    Returns the optics (physics updated, ``optics.unit`` unchanged) and the fit."""

    def say(line: str) -> None:
        log.info(line)
        if report is not None:
            report(line)

    fit = posed.subset(caps, ~caps.held_out)
    unit = fit_unit(fit, optics, None)
    setup = fit_setup(fit, optics.with_unit(unit), posed.Setup())
    say(f"setup: {np.round(setup.vector(), 4).tolist()} (m, m, rad)")
    best = None
    for edge in edges:
        for spread in spreads:
            trial = optics.replace(edge_deg=float(edge), spread=float(spread))
            u = fit_unit(fit, trial, setup, rounds=1)
            c = posed.compare(fit.histograms, _emulate(fit, trial.with_unit(u), setup))
            s = score(c)
            say(
                f"edge {edge:.1f} deg, spread {spread:.3f}: L1 median {np.median(c['l1']):.3f}, "
                f"two returns found {c['two_emu'][c['two_real']].mean():.2f}, invented "
                f"{c['two_emu'][~c['two_real']].mean():.2f}, score {s:.3f}"
            )
            if best is None or s < best[0]:
                best = (s, trial, u)
    _, physics, unit = best
    physics = refine_edges(fit, physics, unit, setup, say)
    setup = fit_setup(fit, physics.with_unit(unit), setup, iterations=1)
    unit = fit_unit(fit, physics, setup)
    share = fit_onsensor(fit, physics.with_unit(unit), setup)
    physics = physics.replace(onsensor_second_share=share)
    say(
        f"chosen: edges {physics.edge_deg.tolist()} deg, spread {physics.spread:.3f}, "
        f"on-sensor second object at >= {share:.4f} of the strongest"
    )
    return physics, PosedFit(unit, setup)
