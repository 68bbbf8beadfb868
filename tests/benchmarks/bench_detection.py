"""Benchmark: the detection pipeline against a straightforward scikit-learn version of it.

Run: ``python tests/benchmarks/bench_detection.py [--memory-frames N]``

The baseline is the same pipeline written the obvious way, measured in the same run:
- ambient level per histogram with ``sklearn.neighbors.KernelDensity``: fit on the
  histogram's values, score them all, then a 0.05-count grid of +-sigma around the best
  (``score_samples`` twice per histogram);
- ``GaussianMixture`` for every component count, AIC, out-of-fold refits as ours;
- scoring with ``GaussianMixture.score_samples`` per frame.
Both fit 75 real captures (the shared plane sweep) and score real captures.
"""

from __future__ import annotations

import argparse
import gc
import resource
import time

import numpy as np
from sklearn.mixture import GaussianMixture
from sklearn.neighbors import KernelDensity

from robot_app.detection import SurfaceModel
from robot_app.evaluation.datasets import load_plane_sweep

TRIM = (13, 73)


def baseline_ambient(h: np.ndarray, sigma: float = 5.0) -> float:
    kde = KernelDensity(bandwidth=sigma).fit(h[:, None])
    best = h[np.argmax(kde.score_samples(h[:, None]))]
    grid = np.arange(best - sigma, best + sigma, 0.05)
    return float(grid[np.argmax(kde.score_samples(grid[:, None]))])


def baseline_features(frames: np.ndarray) -> np.ndarray:
    out = []
    for frame in frames.astype(np.float64):
        rows = []
        for h in frame:
            r = h - baseline_ambient(h)
            l1 = np.abs(r).sum()
            rows.append((r / l1 if l1 > 0 else r)[TRIM[0] : TRIM[1]])
        out.append(np.concatenate(rows))
    return np.array(out)


class BaselineModel:
    def fit(self, frames):
        x = baseline_features(frames)
        n = len(x)
        cs = range(1, min(15, n - int(np.ceil(n / 5))) + 1)
        fits = [GaussianMixture(c, covariance_type="spherical", random_state=0).fit(x) for c in cs]
        self.gm = fits[int(np.argmin([g.aic(x) for g in fits]))]
        oof = np.empty(n)
        for held in np.array_split(np.arange(n), 5):
            train = np.setdiff1d(np.arange(n), held)
            g = GaussianMixture(self.gm.n_components, covariance_type="spherical", random_state=0)
            oof[held] = g.fit(x[train]).score_samples(x[held])
        self.ref = np.sort(oof)
        return self

    def deviation_probability(self, frames):
        ll = self.gm.score_samples(baseline_features(frames))
        return 1.0 - (1.0 + np.searchsorted(self.ref, ll, side="right")) / (len(self.ref) + 1.0)


def timed(fn, repeat: int) -> float:
    """Median seconds of ``repeat`` calls."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--memory-frames", type=int, default=1_000_000, help="frames for the memory check"
    )
    ap.add_argument("--repeat", type=int, default=50, help="repeats per latency figure")
    args = ap.parse_args()

    sweep = load_plane_sweep()
    h = sweep.histograms[4:]  # the first four captures touch the sensor (all-zero zone)
    train = h[::2][:75]
    assert len(train) == 75
    queries = h[1::2]
    print(f"data: {len(train)} real frames to fit, {len(queries)} real frames to score\n")

    t_ours = timed(lambda: SurfaceModel().fit(train), 3)
    t_base = timed(lambda: BaselineModel().fit(train), 1)
    ours, base = SurfaceModel().fit(train), BaselineModel().fit(train)
    print(f"{'figure':<42}{'ours':>12}{'baseline':>12}{'speed-up':>10}")
    print(
        f"{'fit, 75 frames, AIC sweep + 5 folds (s)':<42}{t_ours:>12.3f}{t_base:>12.3f}{t_base / t_ours:>9.1f}x"
    )

    one = queries[:1]
    lat_ours = timed(lambda: ours.deviation_probability(one), args.repeat)
    lat_base = timed(lambda: base.deviation_probability(one), max(5, args.repeat // 10))
    print(
        f"{'one frame -> probability (ms)':<42}{lat_ours * 1e3:>12.3f}{lat_base * 1e3:>12.3f}{lat_base / lat_ours:>9.1f}x"
    )

    models = [SurfaceModel().fit(train) for _ in range(3)]
    three = [queries[i : i + 1] for i in range(3)]
    lat3 = timed(
        lambda: [m.deviation_probability(f) for m, f in zip(models, three, strict=True)],
        args.repeat,
    )
    lat3_base = 3 * lat_base
    print(
        f"{'three sensors, one frame each (ms)':<42}{lat3 * 1e3:>12.3f}{lat3_base * 1e3:>12.3f}{lat3_base / lat3:>9.1f}x"
    )

    batch = np.concatenate([queries] * 60)  # ~4,700 frames
    t_batch = timed(lambda: ours.deviation_probability(batch), 3)
    t_bbatch = timed(lambda: base.deviation_probability(queries[:20]), 1) / 20 * len(batch)
    print(
        f"{'batch throughput (frames/s)':<42}{len(batch) / t_batch:>12.0f}{len(batch) / t_bbatch:>12.0f}{t_bbatch / t_batch:>9.1f}x"
    )

    agree = np.abs(ours.deviation_probability(queries) - base.deviation_probability(queries)).max()
    print(f"\nmax |P_ours - P_baseline| over {len(queries)} real frames: {agree:.3f}")

    n, chunk = args.memory_frames, 1000
    block = np.concatenate([queries] * (chunk // len(queries) + 1))[:chunk]
    print(f"\nmemory: scoring {n:,} frames in batches of {chunk}")
    gc.collect()
    start_rss = None
    t0 = time.perf_counter()
    for i in range(0, n, chunk):
        ours.deviation_probability(block)
        done = i + chunk
        if start_rss is None and done >= n // 10:
            gc.collect()
            start_rss = rss_mb()
        if done % max(chunk, n // 10) == 0 or done >= n:
            print(
                f"  {done:>9,} frames  RSS {rss_mb():7.1f} MB  {done / (time.perf_counter() - t0):8.0f} frames/s"
            )
    gc.collect()
    print(f"RSS growth from 10% to 100% of the run: {rss_mb() - start_rss:+.1f} MB")


if __name__ == "__main__":
    main()
