"""Benchmark: does the false-positive rate hold, and which component count does each criterion pick?

Run from the repository root: ``python tests/benchmarks/bench_calibration.py [--draws N]``

1. Achieved false-positive rate. A pool of simulated clear-floor frames (solid carpet,
   centre sensor, a new place, texture draw and noise per frame: exchangeable frames).
   Each draw fits ``SurfaceModel()`` (defaults: cv selection, cross-conformal) on ``n``
   random frames and
   scores 400 other frames; the rate of ``p_value <= target`` is that draw's FPR. Reported
   per ``n`` and target: mean, 5th and 95th percentile over draws, for the frame-level
   p-value, for acting on *any* zone's p-value, and for the previous calibration (query
   scored by the model fitted on all frames, ranked among out-of-fold scores) as the
   baseline from the same fits. The guarantee is about the mean over draws.
2. Criterion -> components and AUROC (of the log-likelihood): the real plane sweep (fit on the captures within
   12.5 mm of 0.20 m and 0.28 m as ``tests/detection/test_real_data.py``, and within 25 mm
   for more frames; held-out planar against planes 2-5 cm and > 5 cm off) and simulated
   floors (30 clear frames to fit, 60 held-out clear against 30 frames of each of the
   paper's eight objects 0.25-0.6 m ahead; three seeds), with the paper's pre-processing
   and with the application's (per-zone trims for 0.6 m, normalised over the trim).
3. Frame statistic -> AUROC: the joint log-likelihood against the least standardised
   zone log-likelihood (``frame_statistic="min_zone"``, the default), same protocol.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # this checkout's code

from robot_app.detection import SurfaceModel, zone_trims_for_range
from robot_app.evaluation.datasets import band_split, load_plane_sweep
from robot_app.evaluation.metrics import auroc
from sim.world import OBJECT_KINDS
from tests.detection.sim_frames import floor_frames

TARGETS = (0.01, 0.05, 0.1)
SIZES = (30, 60, 120)
CRITERIA = ("aic", "bic", "cv")


def fpr_table(draws: int, pool_size: int, seed: int, conformal: str = "cross") -> None:
    t0 = time.perf_counter()
    pool = floor_frames(pool_size, seed)
    print(
        f"pool: {pool_size} simulated clear solid-carpet frames ({time.perf_counter() - t0:.0f} s)"
    )
    rng = np.random.default_rng(seed)
    print(
        f"\nSurfaceModel(conformal={conformal!r}): achieved FPR over {draws} calibration draws "
        "per size: mean [5th pct, 95th pct]"
        "\n(frame = p_value, what is_deviation uses; any zone = min zone_p_value; previous ="
        "\n full-model query ranked among out-of-fold scores, the calibration before this change)"
    )
    head = f"{'n':>4} {'target':>7} {'frame':>22} {'any zone':>22} {'previous':>22} {'grid':>7}"
    print(head)
    for n in SIZES:
        rates = {k: [] for k in ("frame", "zone", "prev")}
        t = time.perf_counter()
        for _ in range(draws):
            idx = rng.permutation(pool_size)
            fit, test = pool[idx[:n]], pool[idx[n : n + 400]]
            m = SurfaceModel(conformal=conformal).fit(fit)
            s = m.score(test)
            ref = np.sort(m.calibration_log_likelihood_)
            prev = (1.0 + np.searchsorted(ref, s["log_likelihood"], side="right")) / (len(ref) + 1)
            zmin = s["zone_p_value"].min(axis=1)
            rates["frame"].append([(s["p_value"] <= a).mean() for a in TARGETS])
            rates["zone"].append([(zmin <= a).mean() for a in TARGETS])
            rates["prev"].append([(prev <= a).mean() for a in TARGETS])
        per_fit = (time.perf_counter() - t) / draws
        for j, a in enumerate(TARGETS):
            cells = []
            for k in ("frame", "zone", "prev"):
                r = np.array(rates[k])[:, j]
                cells.append(
                    f"{r.mean():.3f} [{np.percentile(r, 5):.3f}, {np.percentile(r, 95):.3f}]"
                )
            n_ref = n if conformal == "cross" else n - n // 2
            grid = np.floor(a * (n_ref + 1) + 1e-9) / (n_ref + 1)
            print(f"{n:>4} {a:>7.2f} {cells[0]:>22} {cells[1]:>22} {cells[2]:>22} {grid:>7.3f}")
        print(f"     (fit + score {per_fit:.2f} s per draw)")
    print(
        "grid: floor(target (m+1)) / (m+1) with m reference frames (n cross, n/2 split): the"
        " rate split conformal gives exactly on exchangeable frames"
    )


def criterion_table(seeds: tuple[int, ...]) -> None:
    print("\ncriterion -> components chosen (full model; fold models) and AUROC")
    sweep = load_plane_sweep()
    print(f"\nreal plane sweep ({sweep.source})")
    print(
        f"{'fit at':>7} {'band':>6} {'n':>3} {'criterion':>9} {'c':>3} {'folds':>16} "
        f"{'2-5 cm':>8} {'>5 cm':>8}  (2-5 cm: 2.5-5 cm for the 25 mm band)"
    )
    for centre, half in ((0.20, 0.0125), (0.28, 0.0125), (0.20, 0.025), (0.28, 0.025)):
        fit_i, held_i = band_split(sweep.dist_to_plane_m, centre, half)
        off = np.abs(sweep.dist_to_plane_m - centre)
        near = (off >= max(0.02, half) - 1e-9) & (off <= 0.05 + 1e-9)  # outside the band
        far = off > 0.05 + 1e-9
        for crit in CRITERIA:
            m = SurfaceModel(selection=crit).fit(sweep.histograms[fit_i])
            score = -m.log_likelihood(sweep.histograms)
            print(
                f"{centre:>7.2f} {half:>6.4f} {len(fit_i):>3} {crit:>9} {m.n_components_:>3} "
                f"{m.fold_components_.tolist()!s:>16}"
                f" {auroc(score[held_i], score[near]):>8.3f} {auroc(score[held_i], score[far]):>8.3f}"
            )
    kinds = list(OBJECT_KINDS)
    configs = (
        ("paper", {}),  # trim (13, 73), norm over the histogram
        ("0.6m/trim", {"trim": zone_trims_for_range(0.6), "norm_range": "trim"}),  # the app's
    )
    print(
        "\nsimulated floors (centre sensor): 30 frames to fit, AUROC held-out clear vs each object"
    )
    print(
        f"{'floor':>13} {'config':>9} {'seed':>4} {'criterion':>9} {'c':>3} {'folds':>17} "
        + " ".join(f"{k[:7]:>7}" for k in kinds)
        + f" {'mean':>6}"
    )
    for floor in ("solid_carpet", "wood", "tile"):
        for seed in seeds:
            fit = floor_frames(30, 10 * seed + 1, material=floor)
            held = floor_frames(60, 10 * seed + 2, material=floor)
            objs = {
                k: floor_frames(30, 10 * seed + 3 + j, kind=k, material=floor)
                for j, k in enumerate(kinds)
            }
            for cname, cfg in configs:
                for crit in CRITERIA:
                    m = SurfaceModel(selection=crit, **cfg).fit(fit)
                    h = -m.log_likelihood(held)
                    a = [auroc(h, -m.log_likelihood(objs[k])) for k in kinds]
                    print(
                        f"{floor:>13} {cname:>9} {seed:>4} {crit:>9} {m.n_components_:>3} "
                        f"{m.fold_components_.tolist()!s:>17} "
                        + " ".join(f"{v:>7.3f}" for v in a)
                        + f" {np.mean(a):>6.3f}",
                        flush=True,
                    )


def statistic_table(seeds: tuple[int, ...]) -> None:
    """AUROC of the two frame statistics, each from the model fitted on all frames."""
    print("\nframe statistic -> AUROC, held-out clear vs each object (solid carpet, 30 to fit)")
    kinds = list(OBJECT_KINDS)
    print(f"{'config':>9} {'seed':>4} {'statistic':>9} " + " ".join(f"{k[:7]:>7}" for k in kinds))
    for cname, cfg in (
        ("paper", {}),
        ("0.6m/trim", {"trim": zone_trims_for_range(0.6), "norm_range": "trim"}),
    ):
        for seed in seeds:
            fit = floor_frames(30, 100 * seed + 1)
            held = floor_frames(60, 100 * seed + 2)
            objs = {k: floor_frames(30, 100 * seed + 3 + j, kind=k) for j, k in enumerate(kinds)}
            m = SurfaceModel(**cfg).fit(fit)
            ins = m.zone_log_likelihood(fit)
            mu, sd = ins.mean(axis=0), ins.std(axis=0)
            stats = {
                "joint": lambda h, m=m: m.log_likelihood(h),
                "min_zone": lambda h, m=m, mu=mu, sd=sd: ((m.zone_log_likelihood(h) - mu) / sd).min(
                    axis=1
                ),
            }
            for name, f in stats.items():
                a = [auroc(-f(held), -f(objs[k])) for k in kinds]
                print(
                    f"{cname:>9} {seed:>4} {name:>9} "
                    + " ".join(f"{v:>7.3f}" for v in a)
                    + f"  mean {np.mean(a):.3f}",
                    flush=True,
                )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=40, help="calibration draws per size")
    ap.add_argument("--pool", type=int, default=2000, help="simulated planar frames in the pool")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--conformal", choices=("cross", "split"), default="cross")
    ap.add_argument("--skip-fpr", action="store_true")
    ap.add_argument("--skip-criteria", action="store_true")
    ap.add_argument("--skip-statistics", action="store_true")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    if not args.skip_fpr:
        fpr_table(args.draws, args.pool, args.seed, args.conformal)
    if not args.skip_criteria:
        criterion_table((1, 2, 3))
    if not args.skip_statistics:
        statistic_table((1, 2, 3))


if __name__ == "__main__":
    main()
