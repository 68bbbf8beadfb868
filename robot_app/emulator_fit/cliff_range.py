"""The emulated cliff range of each method, with the paper's protocol (Sec. "Cliff
Detection"): the centre sensor on its forward mount atop a wooden table; 15 frames of
the empty table fit each model, 15 more set the threshold (no false positives); then 4
frames at random positions for each table-edge distance 5-75 cm in 5 cm steps. A
method's range is the largest distance up to which every frame at every distance is
detected. Run: ``python -m robot_app.emulator_fit.cliff_range`` (prints the table; the
paper's real figures are 35 / 25 / 10 cm, shown for comparison, never fitted to).
"""

from __future__ import annotations

import numpy as np

from robot_app.detection import DistanceModel, PeakModel, SurfaceModel
from sim.env import SimEnv
from sim.optics import Optics
from sim.world import load_world_dict

DISTANCES_M = np.arange(0.05, 0.751, 0.05)
SENSOR_AHEAD_M = 0.16  # the centre sensor sits this far ahead of the robot's centre


def _frames(n: int, seed: int, edge_m: float | None, optics: Optics | None, rays: int):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        x, y = rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)
        far = 3.0 if edge_m is None else x + SENSOR_AHEAD_M + edge_m
        w = load_world_dict(
            {
                "seed": 5,
                "surface": [{"material": "wood", "rect": [-2.0, -2.0, float(far), 2.0]}],
                "below": {"depth_m": 0.75, "material": "wood"},
                "robot": {"start": [float(x), float(y), 0.0]},
            }
        )
        env = SimEnv(w, rays_per_zone=rays, seed=seed * 1000 + i)
        if optics is not None:
            env.emulator = type(env.emulator)(
                env.emulator.scene, rays_per_zone=rays, seed=seed * 1000 + i, optics=optics
            )
            env.emulator.rng = env.rng
        centre = next(m for m in w.sensors if m.name == "centre")
        out.append(env.emulator.render([env.sensor_pose(centre)], names=["centre"])[0])
    return out


def cliff_ranges(optics: Optics | None = None, rays: int = 256, seed: int = 0) -> dict:
    """Per method: ``range_m`` and the detected share per distance."""
    fit, clear = (
        _frames(15, seed + 1, None, optics, rays),
        _frames(15, seed + 2, None, optics, rays),
    )
    at = {d: _frames(4, seed + 10 + k, float(d), optics, rays) for k, d in enumerate(DISTANCES_M)}
    hist = lambda fs: np.stack([f.histograms for f in fs])  # noqa: E731
    dist = lambda fs: np.stack([f.distances_mm for f in fs])  # noqa: E731
    out = {}
    for name, model, x in (
        ("histograms (ours)", SurfaceModel(), hist),
        ("histogram peaks", PeakModel(), hist),
        ("on-sensor distances", DistanceModel(), dist),
    ):
        model.fit(x(fit))
        threshold = np.max(-model.log_likelihood(x(clear)))
        share = {
            float(d): float(np.mean(-model.log_likelihood(x(fs)) > threshold))
            for d, fs in at.items()
        }
        reach = 0.0
        for d in DISTANCES_M:
            if share[float(d)] < 1.0:
                break
            reach = float(d)
        out[name] = {"range_m": reach, "share": share}
    return out


def main() -> None:
    from sim.optics import default_optics

    paper = {"histograms (ours)": 0.35, "histogram peaks": 0.25, "on-sensor distances": 0.10}
    shipped = default_optics()
    for label, optics in (
        ("shipped fit", shipped),
        ("hard cones, no spread", shipped.replace(edge_deg=0.0, spread=0.0)),
    ):
        print(f"{label}:")
        print(f"{'method':<22}{'emulated cm':>12}{'paper cm':>10}   detected share at 5..75 cm")
        for name, r in cliff_ranges(optics).items():
            shares = " ".join(f"{v:.2f}" for v in r["share"].values())
            print(f"{name:<22}{100 * r['range_m']:>12.0f}{100 * paper[name]:>10.0f}   {shares}")


if __name__ == "__main__":
    main()
