"""``robot-app dataset``: generate one of the paper's datasets in simulation.

Writes ``frames.tmflog`` (a frame log whose header holds the dataset's description) and
``labels.jsonl`` (one row per frame: index, surface, object, distance_m, split, and for
forward objects azimuth_deg) to ``--out``. The same ``--seed`` gives the same frames.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

from robot_app.commands import common
from robot_app.evaluation.datasets import save_dataset
from robot_app.evaluation.progress import ProgressBar
from robot_app.evaluation.simdata import KINDS, generate


def add_parser(sub) -> None:
    p = sub.add_parser(
        "dataset",
        help="generate the paper's forward, top-down or cliff dataset in simulation",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("kind", choices=KINDS)
    p.add_argument("--out", type=Path, required=True, help="directory to write (must be new)")
    p.add_argument("--seed", type=int, default=0, help="dataset seed (0)")
    p.add_argument("--rays", type=int, default=256, help="emulator rays per zone (256)")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes (default: every core when the machine is idle, else 1)",
    )
    p.set_defaults(run=run)


def make(kind: str, out: Path, seed: int, rays: int, workers: int | None) -> tuple[int, float]:
    """Generate and save; returns (frames, seconds)."""
    t0 = time.perf_counter()
    bar = ProgressBar(sys.stderr)
    frames, labels, meta = generate(
        kind,
        seed,
        rays_per_zone=rays,
        workers=workers,
        progress=lambda d, n: bar(f"dataset {kind}", d, n),
    )
    save_dataset(out, frames, labels, meta)
    return len(frames), time.perf_counter() - t0


def check_flags(args: argparse.Namespace) -> None:
    """The numeric flags ``dataset`` and ``eval --all`` share (``UsageError``, exit 2)."""
    common.check_min("--seed", args.seed, 0)
    common.check_rays("--rays", args.rays)
    common.check_min("--workers", args.workers, 1)


def run(args: argparse.Namespace) -> int:
    check_flags(args)
    n, dt = make(args.kind, args.out, args.seed, args.rays, args.workers)
    from robot_app.evaluation.datasets import load_dataset

    ds = load_dataset(args.out)
    counts = Counter(zip(ds.object, ds.split, strict=True))
    print(f"wrote {n} frames to {args.out} in {dt:.1f} s (seed {args.seed}, {args.rays} rays)")
    for (obj, split), k in sorted(counts.items()):
        print(f"  {obj:<12} {split:<5} {k}")
    return 0
