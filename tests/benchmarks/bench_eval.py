"""Benchmark: the whole forward-facing study (dataset + eval), pooled vs one process.

Run: ``python -m tests.benchmarks.bench_eval [--repeats 100] [--rays 256]``

Generates the forward dataset (550 frames) and runs every experiment ``robot-app eval``
runs on it (Tables I-III, the fitting-samples curve with ``--repeats`` draws, detection
rate by distance, localisation), first with a process per core, then, as the baseline
measured in the same run, in this process alone. The budget is 180 s.
"""

from __future__ import annotations

import argparse
import logging
import os
import tempfile
import time
from pathlib import Path

from robot_app.evaluation.datasets import load_dataset, save_dataset
from robot_app.evaluation.run import evaluate
from robot_app.evaluation.simdata import generate

BUDGET_S = 180.0


def study(workers: int, repeats: int, rays: int) -> tuple[float, float, float]:
    t0 = time.perf_counter()
    frames, labels, meta = generate("forward", 0, rays_per_zone=rays, workers=workers)
    with tempfile.TemporaryDirectory() as tmp:
        save_dataset(Path(tmp) / "fw", frames, labels, meta)
        ds = load_dataset(Path(tmp) / "fw")
        t1 = time.perf_counter()
        sec = evaluate(ds, repeats=repeats, workers=workers)
    t2 = time.perf_counter()
    return t1 - t0, t2 - t1, sec["auroc"]["histogram"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--repeats", type=int, default=100)
    p.add_argument("--rays", type=int, default=256)
    args = p.parse_args()
    logging.getLogger("robot_app.detection").setLevel(logging.ERROR)
    w = len(os.sched_getaffinity(0))  # every core, whatever the load
    for label, workers in ((f"{w} processes", w), ("1 process (baseline)", 1)):
        load = os.getloadavg()[0]
        d, e, a = study(workers, args.repeats, args.rays)
        verdict = "within" if d + e < BUDGET_S else "OVER"
        print(
            f"{label:<22} dataset {d:6.1f} s  eval {e:6.1f} s  total {d + e:6.1f} s "
            f"({verdict} {BUDGET_S:.0f} s)  AUROC {a:.3f}  load average {load:.1f} -> "
            f"{os.getloadavg()[0]:.1f}"
        )


if __name__ == "__main__":
    main()
