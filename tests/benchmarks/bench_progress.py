"""Progress benchmark: does the robot go places? Before (another checkout's code, e.g.
main's) against after (this tree), on the shipped worlds, a few seeds, the same length.

Per run: share of driving time spent avoiding, net displacement, the farthest point from
the start, area covered (10 cm cells the centre visited), path length, falls and
collisions (by object and height), and the largest x reached (the corridor: does the
robot reach x = 6 m?), and where the time went: the share of the run's time under each
kind of command (``time_shares``: calibrating, learning or fitting; turning in place,
backing off; approaching something in the path, steering round it, slowed beside
something, clear; anything else), from the decisions' reasons. Each run is a subprocess with ``PYTHONPATH`` set to its checkout,
so "before" runs that checkout's policy and detector unchanged; the figures are computed
here from the decisions' true poses and states (``robot_app/progress.py`` of this tree,
loaded by path), the same way for both.

    .venv/bin/python tests/benchmarks/bench_progress.py --before /tmp/main-checkout \\
        [--seeds 2] [--duration 90] [--worlds configs/worlds/corridor.yaml ...] [--workers 1] \\
        [--rays 64]

``--rays``: the emulator's rays per zone for both codes (default: the config's, 256).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from collections import defaultdict
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _progress_module():
    spec = importlib.util.spec_from_file_location("_progress", ROOT / "robot_app/progress.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


SHARES = ("setup", "turning", "backing", "approaching", "steering", "beside", "clear", "other")


def share_of(state: str, reason: str) -> str:
    """The kind of command (``SHARES``) a decision's state and reason say."""
    if state in ("calibrating", "fitting", "learning"):
        return "setup"
    if state == "avoiding":
        return "turning" if "turning" in reason else "backing" if "backing" in reason else "other"
    if state != "driving":
        return "other"
    for prefix, kind in (
        ("approaching", "approaching"),
        ("steering", "steering"),
        ("slow: a deviation beside", "beside"),
        ("beside the path", "beside"),
        ("clear", "clear"),
    ):
        if reason.startswith(prefix):
            return kind
    return "other"


def time_shares(decisions) -> dict[str, float]:
    """Share of the time from the first decision to the last under each kind of command."""
    spent = dict.fromkeys(SHARES, 0.0)
    for a, b in zip(decisions, decisions[1:]):
        spent[share_of(a.command.state, a.command.reason)] += b.t_s - a.t_s
    total = sum(spent.values())
    return {k: (v / total if total > 0 else 0.0) for k, v in spent.items()}


def worker(world: str, seed: int, duration: float, config: str, rays: int = 0) -> None:
    """Run one simulated session with whatever ``robot_app`` is first on the path; print
    one JSON line."""
    from robot_app.commands.common import load_sim_config
    from robot_app.sim_run import run_sim

    cfg = load_sim_config(Path(config))
    s = run_sim(
        cfg,
        world_path=world,
        seed=seed,
        duration_s=duration,
        log_dir=tempfile.mkdtemp(),
        keep_decisions=True,
        **({"rays_per_zone": rays} if rays > 0 else {}),
    )
    every = s.pop("_decisions")
    decs = [d for d in every if d.command.state in ("driving", "avoiding")]
    prog = _progress_module().progress(decs)
    xs = [d.pose[0] for d in decs if d.pose is not None]
    out = {
        "world": s["world"],
        "seed": seed,
        "distance_m": s["distance_m"],
        "sim_time_s": s["sim_time_s"],
        "reason": s["reason"],
        "falls": s["falls"],
        "collisions": s["collisions"],
        "max_x_m": max(xs) if xs else 0.0,
        "t_x6_s": next((d.t_s for d in decs if d.pose is not None and d.pose[0] >= 6.0), None),
        **{k: prog[k] for k in ("net_displacement_m", "max_displacement_m", "area_cells")},
        "avoiding_share": prog["avoiding_share"],
        "time_shares": time_shares(every),
    }
    print("RESULT " + json.dumps(out))


def run_one(job) -> dict:
    label, root, world, seed, duration, config, rays = job
    env = dict(os.environ, PYTHONPATH=str(root))
    cmd = [sys.executable, __file__, "--worker", world, str(seed), str(duration), config, str(rays)]
    p = subprocess.run(cmd, env=env, cwd=root, capture_output=True, text=True, check=False)
    line = next((ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")), None)
    if line is None:
        raise RuntimeError(f"{label} {world} {seed}: {p.stderr[-2000:]}")
    return {"code": label, **json.loads(line[7:])}


def report(runs: list[dict]) -> None:
    by = defaultdict(list)
    for r in runs:
        by[(r["world"], r["code"])].append(r)
    print(
        f"{'world':>10} {'code':>7} {'runs':>4} {'avoid %':>8} {'net m':>6} {'far m':>6} "
        f"{'cells':>6} {'path m':>7} {'max x':>6} {'falls':>5} {'coll':>4} {'coll>=2cm':>9}"
    )
    for (world, code), rs in sorted(by.items()):
        n = len(rs)
        coll = [c for r in rs for c in r["collisions"]]
        tall = [c for c in coll if c.get("height_m") is None or c["height_m"] >= 0.02]

        def mean(key, rs=rs, n=n):
            return sum(r[key] for r in rs) / n

        print(
            f"{world:>10} {code:>7} {n:4d} {100 * mean('avoiding_share'):8.0f} "
            f"{mean('net_displacement_m'):6.2f} {mean('max_displacement_m'):6.2f} "
            f"{mean('area_cells'):6.0f} {mean('distance_m'):7.2f} {mean('max_x_m'):6.2f} "
            f"{sum(len(r['falls']) for r in rs):5d} {len(coll):4d} {len(tall):9d}"
        )
    shared = [r for r in runs if "time_shares" in r]
    if shared:
        print("\nwhere the time went (mean share of each run, %):")
        print(f"{'world':>10} {'code':>7} " + " ".join(f"{k:>11}" for k in SHARES))
        for (world, code), rs in sorted(by.items()):
            rs = [r for r in rs if "time_shares" in r]
            if rs:
                cells = " ".join(
                    f"{100 * sum(r['time_shares'][k] for r in rs) / len(rs):11.0f}" for k in SHARES
                )
                print(f"{world:>10} {code:>7} {cells}")
    for code in sorted({r["code"] for r in runs}):
        cor = [r for r in runs if r["code"] == code and r["world"] == "corridor"]
        if cor:
            got = [r["t_x6_s"] for r in cor]
            print(f"corridor, {code}: reached x = 6 m in {got} s (None: not within the run)")
    for r in runs:
        for inc in r["falls"] + r["collisions"]:
            print(f"  {r['code']} {r['world']} seed {r['seed']}: {inc.get('message')}")


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--worker", nargs=5, metavar=("WORLD", "SEED", "DURATION", "CONFIG", "RAYS"))
    ap.add_argument("--before", type=Path, default=None, help="the checkout to compare with")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=90.0, help="simulated seconds a run")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--worlds", nargs="*", default=None)
    ap.add_argument("--json", type=Path, default=None, help="append each run here")
    ap.add_argument("--only", choices=("before", "after"), default=None)
    ap.add_argument("--config", default="configs/sim.yaml")
    ap.add_argument("--rays", type=int, default=0, help="rays per zone (0: the config's)")
    a = ap.parse_args()
    if a.worker:
        world, seed, duration, config, rays = a.worker
        worker(world, int(seed), float(duration), config, int(rays))
        return
    worlds = a.worlds or sorted(
        str(p.relative_to(ROOT)) for p in ROOT.glob("configs/worlds/*.yaml")
    )
    codes = [("after", ROOT)]
    if a.before is not None:
        codes.insert(0, ("before", a.before.resolve()))
    if a.only:
        codes = [c for c in codes if c[0] == a.only]
    jobs = [
        (label, root, str(ROOT / w), s, a.duration, str(ROOT / a.config), a.rays)
        for w in worlds
        for s in range(a.first_seed, a.first_seed + a.seeds)
        for label, root in codes
    ]
    runs = []
    with ThreadPoolExecutor(a.workers) as ex:
        for r in ex.map(run_one, jobs):
            runs.append(r)
            print(
                f"{r['code']:>6} {r['world']:>9} seed {r['seed']}: avoid "
                f"{100 * r['avoiding_share']:.0f}%, net {r['net_displacement_m']:.2f} m, "
                f"{r['area_cells']} cells, max x {r['max_x_m']:.2f}",
                flush=True,
            )
            if a.json:
                with a.json.open("a") as f:
                    f.write(json.dumps(r) + "\n")
    report(runs)


if __name__ == "__main__":
    main()
