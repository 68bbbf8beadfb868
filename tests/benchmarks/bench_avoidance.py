"""Avoidance benchmark: every shipped world x seeds x simulated minutes, for the histogram
detector and for the same policy fed by each distance-only baseline.

Reports, per detector: distance covered, falls and collisions (per 100 m, by object type
and height), and the distance against obstacle-free runs of the same length: the same
worlds without their objects (walls, floors and edges kept), and an open floor. A run
ends at its first incident. Runs on a process pool.

    .venv/bin/python tests/benchmarks/bench_avoidance.py [--seeds 10] [--minutes 3] [--rays 256]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

DETECTORS = ("histogram", "peaks", "distances")
OPEN_FLOOR = """
name: open_floor
seed: 0
surface:
  - {material: solid_carpet, rect: [-1.0, -30.0, 60.0, 30.0]}
robot: {start: [0.0, 0.0, 0]}
"""


def stripped(world: str, out_dir: Path) -> str:
    """The same world without its objects (walls, floors, drops and edges kept): what an
    obstacle-free run in that world covers."""
    import yaml

    from drivers.schema import load_yaml

    doc = load_yaml(world)
    doc["obstacles"] = [o for o in doc.get("obstacles") or [] if o.get("type") == "wall"]
    doc.pop("scatter", None)
    doc["name"] = f"{doc.get('name', Path(world).stem)}_empty"
    path = out_dir / f"{Path(world).stem}_empty.yaml"
    path.write_text(yaml.safe_dump(doc))
    return str(path)


def one(job):
    world, seed, detector, duration, rays, config = job
    from robot_app.commands.common import load_sim_config
    from robot_app.sim_run import run_sim

    cfg = load_sim_config(Path(config))
    s = run_sim(
        cfg,
        world_path=world,
        seed=seed,
        duration_s=duration,
        log_dir=tempfile.mkdtemp(),
        detector=detector,
        rays_per_zone=rays,
    )
    keys = (
        "world",
        "seed",
        "detector",
        "distance_m",
        "collisions",
        "falls",
        "reason",
        "sim_time_s",
        "avoidance_entries",
        "stops",
    )
    return {k: s[k] for k in keys}


def _counted(r: dict) -> bool:
    return r["world"] != "open_floor" and not r["world"].endswith("_empty")


def report(runs: list[dict], worlds: list[str], detectors=DETECTORS) -> None:
    free = {r["detector"]: r["distance_m"] for r in runs if r["world"] == "open_floor"}
    # the same worlds without their objects: the distance an obstacle-free run there covers
    empty: dict[str, float] = defaultdict(float)
    for r in runs:
        if r["world"].endswith("_empty"):
            empty[r["detector"]] += r["distance_m"]
    print(
        f"{'detector':>10} {'distance m':>11} {'per run':>8} {'vs free':>8} {'falls':>6} "
        f"{'coll.':>6} {'coll>=2cm':>9} {'incid./100m':>11} {'vs empty':>8}  "
        "incidents by object (height m)"
    )
    n_worlds = max(len(worlds), 1)
    for d in detectors:
        rs = [r for r in runs if r["detector"] == d and _counted(r)]
        dist = sum(r["distance_m"] for r in rs)
        falls = [f for r in rs for f in r["falls"]]
        coll = [c for r in rs for c in r["collisions"]]
        tall = [c for c in coll if c.get("height_m") is None or c["height_m"] >= 0.02]
        by: dict[str, int] = defaultdict(int)
        for c in coll + falls:
            by[f"{c.get('type')}({c.get('height_m')})"] += 1
        per = dist / max(len(rs), 1)
        inc = 100.0 * (len(falls) + len(coll)) / max(dist, 1e-9)
        vs_empty = per / max(empty.get(d, 0.0) / n_worlds, 1e-9)
        print(
            f"{d:>10} {dist:11.1f} {per:8.2f} {per / max(free.get(d, 0.0), 1e-9):8.0%} "
            f"{len(falls):6d} {len(coll):6d} {len(tall):9d} {inc:11.2f} {vs_empty:8.0%}  {dict(by)}"
        )
    print()
    for d in detectors:
        per_world: dict[str, list[float]] = defaultdict(list)
        for r in runs:
            if r["detector"] == d and _counted(r):
                per_world[r["world"]].append(r["distance_m"])
        cells = ", ".join(f"{w} {sum(v):.1f} m" for w, v in sorted(per_world.items()))
        print(f"per world ({d}): {cells}")
    print(
        "the same worlds without their objects (one run each): "
        + ", ".join(f"{k} {v / n_worlds:.2f} m a run" for k, v in empty.items())
    )
    print(
        "obstacle-free open floor, same length: "
        + ", ".join(f"{k} {v:.2f} m" for k, v in free.items())
    )
    clear = [r for r in runs if r["world"] == "open_floor"]
    rates = [
        f"{r['detector']} {600.0 * r['avoidance_entries'] / max(r['sim_time_s'], 1e-9):.1f}"
        for r in clear
    ]
    print("false avoidance on the clear open floor, per 10 simulated min: " + ", ".join(rates))


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=0, help="tune on other seeds than you report")
    ap.add_argument("--minutes", type=float, default=3.0)
    ap.add_argument("--rays", type=int, default=256)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--worlds", nargs="*", default=None, help="world files (default: all shipped)")
    ap.add_argument("--json", type=Path, default=None, help="append each run here (JSON lines)")
    ap.add_argument("--config", type=Path, default=ROOT / "configs/sim.yaml", help="the app config")
    ap.add_argument("--detectors", nargs="*", default=list(DETECTORS), choices=DETECTORS)
    args = ap.parse_args()
    worlds = args.worlds or sorted(str(p) for p in (ROOT / "configs/worlds").glob("*.yaml"))
    open_floor = Path(tempfile.mkdtemp()) / "open_floor.yaml"
    open_floor.write_text(OPEN_FLOOR)
    duration = 60.0 * args.minutes
    jobs = [  # interleaved, so that a cut-short run has all detectors alike
        (w, s, d, duration, args.rays, str(args.config))
        for s in range(args.first_seed, args.first_seed + args.seeds)
        for w in worlds
        for d in args.detectors
    ]
    jobs += [(str(open_floor), 0, d, duration, args.rays, str(args.config)) for d in args.detectors]
    empty = [stripped(w, open_floor.parent) for w in worlds]
    jobs += [
        (e, 0, d, duration, args.rays, str(args.config)) for d in args.detectors for e in empty
    ]
    t0 = time.monotonic()
    runs = []
    with ProcessPoolExecutor(args.workers) as pool:
        for i, r in enumerate(pool.map(one, jobs, chunksize=1), 1):
            runs.append(r)
            if args.json:  # as it goes, so a cut-short run still leaves its results
                with args.json.open("a") as f:
                    f.write(json.dumps(r, default=str) + "\n")
            print(
                f"[{i}/{len(jobs)}] {r['world']:>12} seed {r['seed']:2d} {r['detector']:>9}: "
                f"{r['distance_m']:6.2f} m, {r['reason']}",
                file=sys.stderr,
                flush=True,
            )
    print(
        f"\n{len(worlds)} worlds x {args.seeds} seeds x {args.minutes:g} simulated min, "
        f"{args.rays} rays/zone; {time.monotonic() - t0:.0f} s wall\n"
    )
    report(runs, worlds, args.detectors)


if __name__ == "__main__":
    main()
