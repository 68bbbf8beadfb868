"""Benchmark: the detection pipeline against two plain versions of it, measured in the same run.

Run from the repository root: ``python tests/benchmarks/bench_detection.py [--memory-frames N]``

Both baselines do the same work as ``SurfaceModel(selection="bic",
frame_statistic="joint")`` ("ours" in the table: BIC sweep stopping after three worse
counts, a model selected and fitted per calibration fold, every fold model scoring the
query, cross-conformal p-value of the joint log-likelihood), written plainly; the
defaults' own figures (held-out-likelihood selection, min-zone statistic) follow:

- "sklearn": the straightforward port. Ambient level per histogram with
  ``sklearn.neighbors.KernelDensity``: fit on the histogram's values, score them all,
  then a 0.05-count grid of +-sigma around the best (``score_samples`` twice per
  histogram); scoring with ``GaussianMixture.score_samples`` per model. Most of its time
  is creating ``KernelDensity`` objects.
- "numpy grid": the strongest plain alternative. The same grid search for the ambient
  level, vectorised over all histograms of a batch in numpy (density at every value, then
  at the 0.05-count grid around the best), and the mixture log-density as one broadcast
  ``(x - mu)^2`` expression with ``scipy.special.logsumexp``.

All three fit 75 real captures (the shared plane sweep) and score real captures.

Then the current code against the code before the fitting and scoring speed-up
(``tests/detection/reference.py``, kept verbatim: a scikit-learn fit per mixture, each
fold model scoring on its own), on emulated carpet frames with the application's
settings (per-zone trims for 0.6 m, norm over the trim) and with the defaults: one
sensor's fit at 30, 120 and 240 frames and one frame's score, the two interleaved
run by run, medians of wall time and of the thread's CPU time, side by side, and
whether they chose and scored the same. ``--speed-only`` runs just that part.
"""

from __future__ import annotations

import argparse
import gc
import logging
import resource
import sys
import time
from pathlib import Path

import numpy as np
from scipy.special import logsumexp
from sklearn.mixture import GaussianMixture
from sklearn.neighbors import KernelDensity

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # this checkout's code

from robot_app.detection import SurfaceModel, zone_trims_for_range
from robot_app.evaluation.datasets import load_plane_sweep
from tests.detection.reference import ReferenceSurfaceModel
from tests.detection.sim_frames import floor_frames

TRIM = (13, 73)
SIGMA = 5.0
_GRID = np.arange(-SIGMA, SIGMA, 0.05)


def sklearn_ambient(h: np.ndarray, sigma: float = SIGMA) -> float:
    kde = KernelDensity(bandwidth=sigma).fit(h[:, None])
    best = h[np.argmax(kde.score_samples(h[:, None]))]
    grid = best + _GRID
    return float(grid[np.argmax(kde.score_samples(grid[:, None]))])


def grid_ambient(rows: np.ndarray, sigma: float = SIGMA) -> np.ndarray:
    """The same search, vectorised: rows ``(m, bins)`` -> ``(m,)``."""
    d = (rows[:, :, None] - rows[:, None, :]) / sigma  # density at each value
    best = rows[np.arange(len(rows)), np.argmax(np.exp(-0.5 * d * d).sum(axis=2), axis=1)]
    grid = best[:, None] + _GRID  # (m, g)
    d = (grid[:, :, None] - rows[:, None, :]) / sigma
    return grid[np.arange(len(rows)), np.argmax(np.exp(-0.5 * d * d).sum(axis=2), axis=1)]


def features(frames: np.ndarray, ambient) -> np.ndarray:
    h = frames.astype(np.float64)
    a = ambient(h.reshape(-1, h.shape[-1])).reshape(h.shape[:-1])
    r = h - a[..., None]
    l1 = np.abs(r).sum(axis=-1, keepdims=True)
    r = np.divide(r, l1, out=np.zeros_like(r), where=l1 > 0)
    return r[..., TRIM[0] : TRIM[1]].reshape(len(h), -1)


def sklearn_features(frames):
    return features(frames, lambda rows: np.array([sklearn_ambient(r) for r in rows]))


def grid_features(frames):
    return features(frames, grid_ambient)


def select_bic(x: np.ndarray, counts) -> GaussianMixture:
    best, best_bic, since = None, np.inf, 0
    for c in counts:
        g = GaussianMixture(c, covariance_type="spherical", random_state=0).fit(x)
        rho = x.shape[1] * c + 2 * c
        b = rho * np.log(len(x)) - 2 * g.score_samples(x).sum()
        if b < best_bic:
            best, best_bic, since = g, b, 0
        else:
            since += 1
            if since >= 3:
                break
    return best


class BaselineModel:
    """The method written plainly; ``grid=True`` for the numpy-grid variant."""

    def __init__(self, grid: bool = False) -> None:
        self.grid = grid
        self.feats = grid_features if grid else sklearn_features

    def fit(self, frames):
        x = self.feats(frames)
        n = len(x)
        folds = np.array_split(np.arange(n), 5)
        largest = n - max(len(f) for f in folds)
        counts = [c for c in range(1, 16) if c <= largest]
        self.gm = select_bic(x, counts)
        self.folds, self.refs = [], []
        for held in folds:
            train = np.setdiff1d(np.arange(n), held)
            g = select_bic(x[train], [c for c in counts if c <= len(train)])
            self.folds.append(g)
            self.refs.append(np.sort(self.log_density(g, x[held])))
        return self

    def log_density(self, g: GaussianMixture, x: np.ndarray) -> np.ndarray:
        if not self.grid:
            return g.score_samples(x)
        var = g.covariances_
        sq = ((x[:, None, :] - g.means_[None]) ** 2).sum(axis=2)  # (n, c)
        k = x.shape[1]
        comp = np.log(g.weights_) - 0.5 * k * np.log(2 * np.pi * var) - 0.5 * sq / var
        return logsumexp(comp, axis=1)

    def deviation_probability(self, frames):
        x = self.feats(frames)
        count = sum(
            np.searchsorted(ref, self.log_density(g, x), side="right")
            for g, ref in zip(self.folds, self.refs, strict=True)
        )
        n_ref = sum(len(r) for r in self.refs)
        return 1.0 - (1.0 + count) / (n_ref + 1.0)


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


def interleaved(fns: dict, repeat: int) -> dict[str, tuple[float, float]]:
    """``name -> (median wall s, median thread CPU s)`` of ``repeat`` rounds, the
    functions taking turns within each round (so load on the machine hits all alike)."""
    wall: dict[str, list[float]] = {k: [] for k in fns}
    cpu: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            t, c = time.perf_counter(), time.thread_time()
            fn()
            cpu[k].append(time.thread_time() - c)
            wall[k].append(time.perf_counter() - t)
    return {k: (float(np.median(wall[k])), float(np.median(cpu[k]))) for k in fns}


def speed_vs_reference(fit_repeat: int, score_repeat: int, fits: bool = True) -> None:
    """The fitting and scoring speed-up, measured beside the code before it."""
    t0 = time.perf_counter()
    frames = floor_frames(280, 0)  # solid carpet, the centre sensor, a new place per frame
    queries = frames[240:]
    print(f"\n{len(frames)} emulated carpet frames ({time.perf_counter() - t0:.0f} s)")
    settings = {
        "app": {"trim": zone_trims_for_range(0.6), "norm_range": "trim"},
        "defaults": {},
    }
    if fits:
        print(
            f"\none sensor's fit, new vs before the speed-up, interleaved, median of {fit_repeat}"
            "\n(wall s | thread CPU s; ratio = before / new)"
        )
        head = f"{'settings':<10}{'frames':>7}{'new wall':>10}{'before':>9}{'ratio':>7}"
        print(head + f"{'new cpu':>10}{'before':>9}{'ratio':>7}  same counts, same p-values")
        for name, kw in settings.items():
            for n in (30, 120, 240):
                h = frames[:n]
                reps = fit_repeat if n < 240 else max(1, fit_repeat // 2)
                r = interleaved(
                    {
                        "new": lambda h=h, kw=kw: SurfaceModel(**kw).fit(h),
                        "ref": lambda h=h, kw=kw: ReferenceSurfaceModel(**kw).fit(h),
                    },
                    reps,
                )
                a, b = SurfaceModel(**kw).fit(h), ReferenceSurfaceModel(**kw).fit(h)
                same = a.n_components_ == b.n_components_ and np.array_equal(
                    a.fold_components_, b.fold_components_
                )
                sa, sb = a.score(queries), b.score(queries)
                p_same = np.array_equal(sa["p_value"], sb["p_value"]) and np.array_equal(
                    sa["zone_p_value"], sb["zone_p_value"]
                )
                ll = np.abs(sa["log_likelihood"] - sb["log_likelihood"]).max()
                (nw, nc), (rw, rc) = r["new"], r["ref"]
                print(
                    f"{name:<10}{n:>7}{nw:>10.3f}{rw:>9.3f}{rw / nw:>6.1f}x{nc:>10.3f}{rc:>9.3f}"
                    f"{rc / nc:>6.1f}x  {same}, {p_same} (c={a.n_components_}, folds "
                    f"{a.fold_components_.tolist()}, max |d ll| {ll:.1e})"
                )
    # Scoring: a minute of three sensors at 4 Hz is 720 one-frame calls.
    print(
        "\nscoring one frame (one sensor, 120-frame model), new vs before, interleaved "
        f"blocks of 100 calls, median of {score_repeat}"
    )
    for name, kw in settings.items():
        a = SurfaceModel(**kw).fit(frames[:120])
        b = ReferenceSurfaceModel(**kw).fit(frames[:120])
        one = [queries[i : i + 1] for i in range(len(queries))]

        def block(m, one=one):
            return lambda: [m.score(one[i % len(one)]) for i in range(100)]

        def pre(m, one=one):
            return lambda: [m._features(one[i % len(one)], fitting=False) for i in range(100)]

        r = interleaved({"new": block(a), "ref": block(b), "pre": pre(a)}, score_repeat)
        (nw, nc), (rw, rc), fc = r["new"], r["ref"], r["pre"][1]
        print(
            f"{name:<10} wall ms/frame new {nw * 10:.3f} before {rw * 10:.3f} ({rw / nw:.1f}x); "
            f"CPU ms/frame new {nc * 10:.3f} before {rc * 10:.3f} ({rc / nc:.1f}x); "
            f"CPU s per minute of 3 sensors at 4 Hz: new {nc / 100 * 720:.3f}, before "
            f"{rc / 100 * 720:.3f} (of both, pre-processing {fc / 100 * 720:.3f}: the features"
            f" of the frame, the same code in both; mixtures and ranks new "
            f"{(nc - fc) / 100 * 720:.3f}, before {(rc - fc) / 100 * 720:.3f})"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--memory-frames", type=int, default=1_000_000, help="frames for the memory check"
    )
    ap.add_argument("--repeat", type=int, default=50, help="repeats per latency figure")
    ap.add_argument("--fit-repeat", type=int, default=5, help="interleaved fits per figure")
    ap.add_argument("--score-repeat", type=int, default=15, help="interleaved score blocks")
    ap.add_argument("--speed-only", action="store_true", help="only the new-vs-before part")
    ap.add_argument("--score-only", action="store_true", help="... and of it only scoring")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)  # the sweep spans 75 distances: BIC takes 15
    if args.speed_only or args.score_only:
        speed_vs_reference(args.fit_repeat, args.score_repeat, fits=not args.score_only)
        return

    sweep = load_plane_sweep()
    h = sweep.histograms[4:]  # the first four captures touch the sensor (all-zero zone)
    train = h[::2][:75]
    assert len(train) == 75
    queries = h[1::2]
    print(f"data: {len(train)} real frames to fit, {len(queries)} real frames to score\n")

    same = {"selection": "bic", "frame_statistic": "joint"}  # the baselines' work
    t_ours = timed(lambda: SurfaceModel(**same).fit(train), 3)
    t_sk = timed(lambda: BaselineModel().fit(train), 1)
    t_np = timed(lambda: BaselineModel(grid=True).fit(train), 3)
    ours = SurfaceModel(**same).fit(train)
    sk, npg = BaselineModel().fit(train), BaselineModel(grid=True).fit(train)
    print(f"ours: {ours.n_components_} components, folds {ours.fold_components_.tolist()}")
    head = f"{'figure':<40}{'ours':>10}{'sklearn':>10}{'ratio':>8}{'np grid':>10}{'ratio':>8}"
    print(head)

    def row(name, o, a, b, fmt):
        print(
            f"{name:<40}{o:>10{fmt}}{a:>10{fmt}}{a / o if 'f/s' not in name else o / a:>7.1f}x"
            f"{b:>10{fmt}}{b / o if 'f/s' not in name else o / b:>7.1f}x"
        )

    row("fit, 75 frames, BIC + 5 fold models (s)", t_ours, t_sk, t_np, ".3f")
    one = queries[:1]
    lat_ours = timed(lambda: ours.deviation_probability(one), args.repeat)
    lat_sk = timed(lambda: sk.deviation_probability(one), max(5, args.repeat // 10))
    lat_np = timed(lambda: npg.deviation_probability(one), args.repeat)
    row("one frame -> probability (ms)", lat_ours * 1e3, lat_sk * 1e3, lat_np * 1e3, ".3f")
    models = [SurfaceModel(**same).fit(train) for _ in range(3)]
    three = [queries[i : i + 1] for i in range(3)]
    lat3 = timed(
        lambda: [m.deviation_probability(f) for m, f in zip(models, three, strict=True)],
        args.repeat,
    )
    row("three sensors, one frame each (ms)", lat3 * 1e3, 3e3 * lat_sk, 3e3 * lat_np, ".3f")
    batch = np.concatenate([queries] * 60)  # ~4,700 frames
    t_batch = timed(lambda: ours.deviation_probability(batch), 3)
    t_sk_b = timed(lambda: sk.deviation_probability(queries[:20]), 1) / 20 * len(batch)
    t_np_b = timed(lambda: npg.deviation_probability(queries), 3) / len(queries) * len(batch)
    row(
        "batch throughput (f/s)",
        len(batch) / t_batch,
        len(batch) / t_sk_b,
        len(batch) / t_np_b,
        ".0f",
    )
    print("(ratio: how many times faster ours is; the baselines' batch figures are per-frame")
    print(" sklearn on 20 frames and numpy grid on all 77, scaled to the batch)")
    p = ours.deviation_probability(queries)
    print(
        f"\nmax |P_ours - P_baseline| over {len(queries)} real frames: sklearn "
        f"{np.abs(p - sk.deviation_probability(queries)).max():.3f}, numpy grid "
        f"{np.abs(p - npg.deviation_probability(queries)).max():.3f}"
    )

    default = SurfaceModel().fit(train)
    t_def = timed(lambda: SurfaceModel().fit(train), 3)
    lat_def = timed(lambda: default.deviation_probability(one), args.repeat)
    t_def_b = timed(lambda: default.deviation_probability(batch), 3)
    print(
        f"\nSurfaceModel() defaults ({default.n_components_} components, folds "
        f"{default.fold_components_.tolist()}): fit {t_def:.3f} s, one frame "
        f"{lat_def * 1e3:.3f} ms, batch {len(batch) / t_def_b:.0f} frames/s"
    )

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
    speed_vs_reference(args.fit_repeat, args.score_repeat)


if __name__ == "__main__":
    main()
