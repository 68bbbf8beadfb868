"""The paper's features against a variance-stabilised one, on the same frames (issue 18).

Shot noise is heteroscedastic: a bin's variance follows its count, so one spherical
variance per component fits the bins badly. The square root of the normalised,
ambient-removed histogram (negative values, noise about zero, clipped to zero first) has
nearly the same Poisson noise in every bin with signal. This script fits the app's
histogram model (``sensor_models.build_model``: per-zone trims for the range, the
default settings) on the paper's features and on their square root, on the same
calibration frames, and scores both on the same held-out frames:

- ``components``: the cross-validated component count each chose (mean over runs);
- ``clear FPR``: the share of held-out clear frames called a deviation at the target
  (0.05 by default): the frame-level guarantee's check;
- ``TPR <kind>``: the share of frames with that object 0.15-0.6 m ahead called one;
- fit and scoring CPU seconds.

Frames are ``tests.detection.sim_frames.floor_frames`` (random poses on the floor, each
with its own emulator seed): not one drive's correlated frames, so the FPR here is the
per-frame one. A benchmark, not a test; run from the repository root:

    PYTHONPATH=. .venv/bin/python tests/benchmarks/bench_sqrt_feature.py --seeds 3
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # this checkout's code and tests

from robot_app.config import DetectorConfig
from robot_app.detection.surface_model import SurfaceModel
from robot_app.sensor_models import build_model
from tests.detection.sim_frames import floor_frames

RANGE_M = 0.5
KINDS = ("tennis_ball", "bottle_cap", "wall")


class SqrtSurfaceModel(SurfaceModel):
    """The app's model on ``sqrt(max(paper feature, 0))``."""

    def _features(self, x: np.ndarray, *, fitting: bool) -> np.ndarray:
        return np.sqrt(np.maximum(super()._features(x, fitting=fitting), 0.0))


def _models():
    paper = build_model("histogram", DetectorConfig(), RANGE_M)
    return {"paper": paper, "sqrt": SqrtSurfaceModel(**paper.get_params())}


def _run(material: str, seed: int, n_fit: int, n_test: int, rays: int) -> dict:
    fit = floor_frames(n_fit, seed, material=material, rays_per_zone=rays)
    clear = floor_frames(n_test, seed + 1000, material=material, rays_per_zone=rays)
    dev = {
        k: floor_frames(
            n_test, seed + 2000 + i, kind=k, material=material, rays_per_zone=rays,
            ahead_m=(0.15, 0.6),
        )
        for i, k in enumerate(KINDS)
    }
    out = {}
    for name, model in _models().items():
        t0 = time.process_time()
        model.fit(fit)
        t_fit = time.process_time() - t0
        t0 = time.process_time()
        fpr = float(model.score(clear)["is_deviation"].mean())
        tpr = {k: float(model.score(h)["is_deviation"].mean()) for k, h in dev.items()}
        t_score = time.process_time() - t0
        out[name] = {
            "components": int(model.n_components_),
            "fpr": fpr,
            "tpr": tpr,
            "fit_s": t_fit,
            "score_s": t_score / (n_test * (1 + len(KINDS))),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--materials", nargs="*",
                    default=["white_paper", "patterned_carpet", "solid_carpet", "dark_floor"])
    ap.add_argument("--fit-frames", type=int, default=30, help="calibration frames (30)")
    ap.add_argument("--test-frames", type=int, default=60, help="held-out frames per kind")
    ap.add_argument("--rays", type=int, default=64)
    a = ap.parse_args(argv)
    rows: dict[str, list[dict]] = {"paper": [], "sqrt": []}
    total = len(a.materials) * a.seeds
    done = 0
    for material in a.materials:
        for seed in range(a.seeds):
            r = _run(material, seed, a.fit_frames, a.test_frames, a.rays)
            done += 1
            print(
                f"[{done}/{total}] {material:17s} seed {seed}: "
                + "; ".join(
                    f"{n} k={v['components']:2d} FPR {v['fpr']:.3f} "
                    + " ".join(f"{k} {t:.2f}" for k, t in v["tpr"].items())
                    for n, v in r.items()
                ),
                flush=True,
            )
            for n, v in r.items():
                rows[n].append({**v, "material": material})
    print(f"\n{a.seeds} seeds x {len(a.materials)} materials, {a.fit_frames} calibration "
          f"frames, {a.test_frames} held-out frames per kind, target FPR 0.05")
    head = ["feature", "components", "clear FPR (mean, max)", *[f"TPR {k}" for k in KINDS],
            "fit s", "score ms/frame"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for n, rs in rows.items():
        fpr = [r["fpr"] for r in rs]
        cells = [
            n,
            f"{np.mean([r['components'] for r in rs]):.1f}",
            f"{np.mean(fpr):.3f}, {np.max(fpr):.3f}",
            *[f"{np.mean([r['tpr'][k] for r in rs]):.3f}" for k in KINDS],
            f"{np.mean([r['fit_s'] for r in rs]):.2f}",
            f"{1000 * np.mean([r['score_s'] for r in rs]):.2f}",
        ]
        print("| " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
