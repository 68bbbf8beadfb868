"""Do the models know the floor, or only the line they were fitted on?

The open-floor false-stop runs (``bench_false_stops.py --only open``) drive straight for
the whole run: the sensors keep seeing the stripe of floor the calibration saw. A robot
that turns (at every wall, edge or object) looks at other parts of the same floor, and
from other headings. Here, per variant (``--variant LABEL:KEY=VALUE,...``, the app's
config keys), material and seed: the app calibrates as it does (a ``sim`` run on the
open floor ``configs/worlds/bench/open_MATERIAL.yaml`` until the cruise stretch is fitted
and the robot drives on), then the fitted models score still frames (no motion, no
mount tilt) rendered at ``--places`` random places 20 m round the start, at each of the
headings ``HEADINGS_DEG`` (+- 5 deg) from the calibration's, and on the calibration's
line (y = 0, heading 0). Printed: the share of frames each sensor's model flags, per
material and heading, median over seeds, each variant beside the others (one run).

The per-frame target is the detector's ``target_fpr`` (0.05 in ``configs/sim.yaml``);
the budgeted decision tolerates a few flags at the per-frame level, not a share like
0.7 (a sensor flagging most of its frames blocks within a few frames).

    .venv/bin/python tests/benchmarks/bench_floor_cover.py \\
        --variant 'straight:' --variant 'weave:calibration.weave_deg=20' [--seeds 3] \\
        [--materials wood tile] [--places 40] [--workers 2]
"""

from __future__ import annotations

import argparse
import statistics
import sys
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

MATERIALS = ("white_paper", "patterned_carpet", "solid_carpet", "tile", "wood", "dark_floor")
HEADINGS_DEG = (0, 45, 90, 180)
CALIBRATE_S = 40.0  # calibration, the cruise stretch and its fit, then driving
SPREAD_M = 20.0


def run_one(job: tuple) -> dict:
    label, sets, material, seed, places, rays = job
    from robot_app.runner import Runner, SimSource
    from robot_app.sim_run import prepare_sim
    from sim.backends import SimBase
    from tests.benchmarks.bench_false_stops import variant_config

    cfg = variant_config(sets, label)
    world = ROOT / f"configs/worlds/bench/open_{material}.yaml"
    su = prepare_sim(cfg, world_path=world, seed=seed, duration_s=CALIBRATE_S, rays_per_zone=rays)
    hub, core = su.hub, su.core
    core.pose_fn = hub.pose
    Runner(core, SimSource(hub), SimBase(hub), hub.clock, [], duration_s=CALIBRATE_S,
           pose=hub.pose).run()
    if core.state not in ("driving", "avoiding"):
        raise RuntimeError(f"{material} seed {seed} ({label}): not driving after "
                           f"{CALIBRATE_S:g} s (state {core.state})")
    env = hub.env
    mounts = env.world.sensors
    rng = np.random.default_rng(1000 + seed)
    out: dict[str, dict[str, float]] = {}
    seq = 10**6
    cases = [("line", 0)] + [(f"{h:+d}", h) for h in HEADINGS_DEG]
    for name, hdeg in cases:
        flags = defaultdict(int)
        for _ in range(places):
            if name == "line":
                x, y, yaw = rng.uniform(-SPREAD_M, 0.0), 0.0, 0.0
            else:
                x, y = rng.uniform(-SPREAD_M, SPREAD_M, 2)
                yaw = hdeg + rng.uniform(-5, 5)
            env.robot.place(x, y, yaw)
            env.tilt = type(env.tilt)()
            frames = env.emulator.render(
                [[env.sensor_pose(m, jitter=False)] for m in mounts],
                names=[m.name for m in mounts],
                t_s=0.0,
            )
            for f in frames:
                seq += 1
                flags[f.sensor] += int(core.detectors[f.sensor].detect(f, seq).is_deviation)
        out[name] = {s: flags[s] / places for s in (m.name for m in mounts)}
    return {"label": label, "material": material, "seed": seed, "rates": out}


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variant", action="append", default=[],
                    help="LABEL:KEY=VALUE[,KEY=VALUE...] (config overrides; 'LABEL:' = none)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--materials", nargs="+", default=list(MATERIALS), choices=MATERIALS)
    ap.add_argument("--places", type=int, default=40)
    ap.add_argument("--rays", type=int, default=64)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    from tests.benchmarks.bench_false_stops import parse_variant, variant_config

    variants = [parse_variant(v) for v in args.variant or ["default:"]]
    for label, sets in variants:  # a key or value the app refuses: said before any run
        variant_config(sets, label)
    jobs = [
        (label, sets, m, s, args.places, args.rays)
        for label, sets in variants
        for m in args.materials
        for s in range(args.seeds)
    ]
    print(f"{len(jobs)} calibrations, {args.places} places x {1 + len(HEADINGS_DEG)} cases each",
          flush=True)
    results = []
    with ProcessPoolExecutor(args.workers) as pool:
        for k, r in enumerate(pool.map(run_one, jobs), 1):
            results.append(r)
            worst = max(max(v.values()) for v in r["rates"].values())
            print(f"[{k}/{len(jobs)}] {r['label']:>10} {r['material']:>16} seed {r['seed']}: "
                  f"worst sensor share {worst:.2f}", flush=True)
    cases = ["line"] + [f"{h:+d}" for h in HEADINGS_DEG]
    print("\nshare of still frames flagged (median over seeds; the worst sensor / the mean "
          "of the three); 'line': on the calibration's line, else random places at that "
          "heading from the calibration's")
    print(f"{'material':>16} {'variant':>10} " + " ".join(f"{c:>11}" for c in cases))
    by = defaultdict(list)
    for r in results:
        by[(r["material"], r["label"])].append(r["rates"])
    for m in args.materials:
        for label, _ in variants:
            rs = by[(m, label)]
            cells = []
            for c in cases:
                worst = statistics.median(max(x[c].values()) for x in rs)
                mean = statistics.median(statistics.fmean(x[c].values()) for x in rs)
                cells.append(f"{worst:5.2f}/{mean:4.2f}")
            print(f"{m:>16} {label:>10} " + " ".join(f"{c:>11}" for c in cells))
    return results


if __name__ == "__main__":
    main()
