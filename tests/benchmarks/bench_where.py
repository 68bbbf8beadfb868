"""Benchmark: where the headless simulator's time goes, by part, beside another checkout.

    .venv/bin/python -m tests.benchmarks.bench_where [--before DIR] [--runs 3] [--duration 60]

One process per run (``--before DIR``: a checkout to compare, e.g. ``git worktree add
/tmp/old REV``; the runs of both take turns) runs ``robot-app sim`` on the default world
(the shipped config, its rays) and counts the thread CPU time spent *only* in each part
(a part's time excludes the parts called inside it):

- ``render``: the emulator's histograms (``TMF8820Emulator.render``);
- ``physics``: the rest of a simulator step (pymunk, the mount, the robot's motion);
- ``detect``: scoring and locating a frame (``SensorDetector.detect``, and
  ``FloorUnion.detect`` for a sensor with several floors);
- ``fit``: fitting models (``SensorDetector.fit``: calibration, the cruise model, new
  floors; ``FloorGeometry.fit``);
- ``policy``: ``Policy.step``;
- ``logging``: the session log's records (``SessionLog`` writes);
- ``other``: the rest of the main thread (the runner, the core's own logic, imports);
- ``threads``: the process's other threads (numpy's BLAS workers), which the parts,
  timed on the main thread, do not see.

It prints the median of each part over the runs, its share, the simulated seconds per
CPU second (the real-time factor of the whole process), and the ratio before / now.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
PARTS = ("render", "physics", "detect", "fit", "policy", "logging", "other", "threads")


def _instrument(targets: dict[str, list[tuple[object, str]]]) -> dict[str, float]:
    """Wrap each ``(owner, attribute)`` so that its thread CPU, less that of the wrapped
    calls inside it, adds to its part. Returns the totals (seconds), filled as it runs."""
    totals = dict.fromkeys(targets, 0.0)
    stack: list[list[float]] = []  # per active call: [children's time]

    def wrap(part, fn):
        def timed(*a, **kw):
            stack.append([0.0])
            t0 = time.thread_time()
            try:
                return fn(*a, **kw)
            finally:
                spent = time.thread_time() - t0
                children = stack.pop()[0]
                totals[part] += spent - children
                if stack:
                    stack[-1][0] += spent

        return timed

    for part, places in targets.items():
        for owner, name in places:
            raw = owner.__dict__[name]
            if isinstance(raw, classmethod):
                setattr(owner, name, classmethod(wrap(part, raw.__func__)))
            else:
                setattr(owner, name, wrap(part, raw))
    return totals


def child(duration: float) -> None:
    """One run in this process (the checkout first on ``sys.path``): a JSON line of the
    parts' seconds, the process CPU and the simulated seconds."""
    import logging
    import tempfile

    logging.disable(logging.WARNING)
    from robot_app.commands.common import load_sim_config
    from robot_app.floor_change import FloorGeometry
    from robot_app.floor_union import FloorUnion
    from robot_app.logbook import SessionLog
    from robot_app.policy import Policy
    from robot_app.sensor_models import SensorDetector
    from robot_app.sim_run import run_sim
    from sim.emulator import TMF8820Emulator
    from sim.env import SimEnv

    totals = _instrument(
        {
            "render": [(TMF8820Emulator, "render")],
            "physics": [(SimEnv, "step")],
            "detect": [(SensorDetector, "detect"), (FloorUnion, "detect")],
            "fit": [(SensorDetector, "fit"), (FloorGeometry, "fit")],
            "policy": [(Policy, "step")],
            "logging": [
                (SessionLog, n) for n in ("frame", "detection", "decision", "event", "pose")
            ],
        }
    )
    cfg = load_sim_config(Path("configs/sim.yaml"))
    with tempfile.TemporaryDirectory() as tmp:
        c0, m0 = time.process_time(), time.thread_time()
        s = run_sim(
            cfg,
            world_path="configs/worlds/default.yaml",
            seed=0,
            duration_s=duration,
            log_dir=tmp,
        )
        cpu, main = time.process_time() - c0, time.thread_time() - m0
    totals["other"] = main - sum(totals.values())
    totals["threads"] = cpu - main
    print(json.dumps({"parts": totals, "cpu": cpu, "sim_s": s["duration_s"]}))


def run_one(tree: Path, duration: float) -> dict:
    # this file's child() with the checkout's packages first on the path
    code = (
        f"import sys, importlib.util; sys.path.insert(0, {str(tree)!r});"
        f"spec = importlib.util.spec_from_file_location('bench_where', {__file__!r});"
        "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m);"
        f"m.child({duration!r})"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tree, capture_output=True, text=True, check=False
    )
    if out.returncode != 0:
        raise SystemExit(f"run in {tree} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path, help="another checkout, run in turn with this one")
    ap.add_argument("--runs", type=int, default=3, help="runs of each (median)")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds a run")
    args = ap.parse_args()
    if args.runs < 1 or args.duration <= 0:
        ap.error("--runs must be at least 1 and --duration positive")
    trees = {"now": ROOT}
    if args.before is not None:
        if not (args.before / "robot_app").is_dir():
            ap.error(f"--before {args.before}: not a checkout (no robot_app/ in it)")
        trees = {"before": args.before.resolve(), "now": ROOT}
    res: dict[str, list[dict]] = {k: [] for k in trees}
    for i in range(args.runs):
        for name, tree in trees.items():
            r = run_one(tree, args.duration)
            res[name].append(r)
            print(
                f"[{i + 1}/{args.runs}] {name:>6}: {r['cpu']:.2f} CPU s for "
                f"{r['sim_s']:.0f} simulated s",
                flush=True,
            )
    med = {}
    for name, rs in res.items():
        med[name] = {p: float(np.median([r["parts"][p] for r in rs])) for p in PARTS}
        med[name]["cpu"] = float(np.median([r["cpu"] for r in rs]))
        med[name]["sim_s"] = float(np.median([r["sim_s"] for r in rs]))
    print(
        f"\nthread CPU s by part, median of {args.runs} runs of {args.duration:g} simulated s"
        " (default world, the shipped config)"
    )
    head = "".join(f"{n:>16}" for n in trees)
    print(f"{'part':<10}{head}" + ("   before/now" if len(trees) > 1 else ""))
    for p in (*PARTS, "cpu"):
        cells = "".join(
            f"{med[n][p]:9.2f} ({100 * med[n][p] / med[n]['cpu']:3.0f}%)" for n in trees
        )
        ratio = ""
        if len(trees) > 1:
            ratio = f"{med['before'][p] / med['now'][p]:10.2f}x" if med["now"][p] > 0 else "       n/a"
        print(f"{p:<10}{cells}{ratio}")
    for n in trees:
        print(f"{n}: {med[n]['sim_s'] / med[n]['cpu']:.1f} simulated s per CPU s (target 50x)")


if __name__ == "__main__":
    main()
