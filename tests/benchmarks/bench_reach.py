"""How far ahead the robot reacts: a straight approach to one edge or one object.

A world of one floor with a table edge (the floor ends) or one of the paper's objects
4 m ahead of the start, nothing else. The robot calibrates, drives straight at cruise
(the cruise stretch completes on the way), and the figure is the distance from the
robot's front edge to the edge (or to the object's near side) when a sensor is first
blocked (the budgeted test, ``robot_app.evidence``) within 1 m of it; a block farther
out is counted as a false one (nothing else is there). Per variant
(``--variant LABEL:KEY=VALUE,...``, the app's config keys), material and seed; the
median per target is printed beside each other variant's, measured in the same run.

    .venv/bin/python tests/benchmarks/bench_reach.py --variant 'one speed:calibration.speed_swing=0' \\
        --variant 'swing:' [--seeds 2] [--materials white_paper wood] [--targets edge tennis_ball]

The block is read off the policy as it steps (a wrapper of ``Policy.step`` in the
worker: the decisions record commands, not the evidence).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

TARGET_X_M = 4.0
FRONT_M = 0.17  # the shipped robot's radius: its front edge ahead of its centre
# how far each target's near side lies before its centre, as placed (yaw 0: a box's
# length along x; sim.objects.paper_object)
NEAR_SIDE_M = {
    "edge": 0.0,
    "tennis_ball": 0.0335,
    "bottle_cap": 0.015,
    "glove": 0.12,
    "fork": 0.095,
    "sd_card": 0.016,
}
FALSE_BEFORE_M = 1.0


def _world(target: str, material: str, seed: int) -> dict:
    end = TARGET_X_M if target == "edge" else 8.0
    doc = {
        "name": f"reach_{target}",
        "seed": seed,
        "surface": [{"material": material, "rect": [-1.5, -1.5, end, 1.5]}],
        "robot": {"start": [-0.35, 0.0, 0]},
    }
    if target != "edge":
        doc["obstacles"] = [{"type": "object", "kind": target, "at": [TARGET_X_M, 0.0, 0]}]
    return doc


def run_one(job: tuple) -> dict:
    """One approach: the distance at the first block within ``FALSE_BEFORE_M`` of the
    target, and how many blocks began farther out."""
    label, sets, target, material, seed, rays = job
    import robot_app.policy as pol
    from robot_app.sim_run import run_sim
    from tests.benchmarks.bench_false_stops import variant_config

    onsets: list[float] = []  # the robot's x whenever a sensor becomes blocked
    was = {"blocked": False}
    step = pol.Policy.step

    def watched(self, det, pose=None, **kw):
        cmd = step(self, det, pose, **kw)
        now = any(self.is_blocked(s) for s in self._blockers)
        if now and not was["blocked"]:
            onsets.append(self.pose[0])
        was["blocked"] = now
        return cmd

    cfg = variant_config(sets, label)
    pol.Policy.step = watched
    try:
        with tempfile.TemporaryDirectory() as tmp:
            world = Path(tmp) / "world.yaml"
            world.write_text(yaml.safe_dump(_world(target, material, seed)))
            s = run_sim(
                cfg, world_path=world, seed=seed, duration_s=40.0, log_dir=tmp, rays_per_zone=rays
            )
    finally:
        pol.Policy.step = step
    ahead = [TARGET_X_M - NEAR_SIDE_M[target] - (x + FRONT_M) for x in onsets]
    near = [d for d in ahead if d <= FALSE_BEFORE_M]
    return {
        "variant": label,
        "target": target,
        "material": material,
        "seed": seed,
        "blocked_at_m": near[0] if near else None,
        "false_blocks": sum(1 for d in ahead if d > FALSE_BEFORE_M),
        "falls": len(s.get("falls", [])),
        "collisions": len(s.get("collisions", [])),
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--variant",
        action="append",
        default=None,
        help="LABEL:SECTION.KEY=VALUE,... (default: the shipped config alone)",
    )
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--materials", nargs="*", default=["white_paper", "solid_carpet", "wood"])
    ap.add_argument(
        "--targets", nargs="*", default=["edge", "tennis_ball"], choices=sorted(NEAR_SIDE_M)
    )
    ap.add_argument("--rays", type=int, default=64)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    from tests.benchmarks.bench_false_stops import parse_variant, variant_config

    variants = [parse_variant(v) for v in (args.variant or ["default:"])]
    for label, sets in variants:  # a key or value the app refuses: said before any run
        variant_config(sets, label)
    jobs = [
        (label, sets, t, m, s, args.rays)
        for t in args.targets
        for m in args.materials
        for s in range(args.seeds)
        for label, sets in variants
    ]
    print(f"{len(jobs)} approaches on {args.workers} workers", file=sys.stderr, flush=True)
    rows = []
    with ProcessPoolExecutor(args.workers) as pool:
        for i, r in enumerate(pool.map(run_one, jobs), 1):
            rows.append(r)
            d = r["blocked_at_m"]
            print(
                f"[{i}/{len(jobs)}] {r['variant']:>12} {r['target']:>11} {r['material']:>16} "
                f"seed {r['seed']}: blocked {'never' if d is None else f'{d:.3f} m'} before "
                f"it; false blocks {r['false_blocks']}; falls {r['falls']}, collisions "
                f"{r['collisions']}",
                flush=True,
            )
    by = defaultdict(list)
    for r in rows:
        by[(r["target"], r["variant"])].append(r)
    print(
        "\ndistance from the front edge when first blocked (median [min-max]); false: "
        f"blocked more than {FALSE_BEFORE_M:g} m before it"
    )
    for target in args.targets:
        for label, _ in variants:
            rs = by[(target, label)]
            real = [r["blocked_at_m"] for r in rs if r["blocked_at_m"] is not None]
            false = sum(r["false_blocks"] for r in rs)
            never = sum(1 for r in rs if r["blocked_at_m"] is None)
            inc = sum(r["falls"] + r["collisions"] for r in rs)
            med = (
                f"{statistics.median(real):.3f} [{min(real):.3f}-{max(real):.3f}]" if real else "-"
            )
            print(
                f"  {target:>11} {label:>12}: {med} m over {len(real)}; false {false}, "
                f"never {never}, incidents {inc}"
            )


if __name__ == "__main__":
    main()
