"""Where ``sim --serial`` spends its CPU, thread by thread, and why frames are dropped.

Runs one ``run_sim_serial`` session in this process and reads each thread's CPU time
from ``/proc/self/task/*/stat`` (Linux) at the end, grouped by thread name; prints the
summary's drops per reason. Run: ``.venv/bin/python tests/benchmarks/bench_serial_sim.py
[--duration S] [--rays N]``. Figures are for the machine it runs on; compare runs made
in the same sitting (A/B), not with numbers from elsewhere.
"""

from __future__ import annotations

import argparse
import os
import re
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def thread_cpu_s() -> list[tuple[int, str, float]]:
    """``(thread id, name, CPU seconds user + system)`` of each live thread."""
    names = {t.native_id: t.name for t in threading.enumerate()}
    tick = os.sysconf("SC_CLK_TCK")
    out = []
    for task in Path("/proc/self/task").iterdir():
        try:
            stat = (task / "stat").read_text()
        except FileNotFoundError:  # a thread that just ended
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        cpu = (int(fields[11]) + int(fields[12])) / tick
        name = names.get(int(task.name), "other")
        out.append((int(task.name), re.sub(r"/dev/pts/\d+", "pts", name), cpu))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--rays", type=int, default=None)
    args = ap.parse_args()
    from robot_app.config import load_config
    from robot_app.serial_sim import run_sim_serial

    cfg = load_config(ROOT / "configs/sim.yaml")
    seen: dict[str, float] = {}
    by_id: dict[int, tuple[str, float]] = {}
    done = threading.Event()

    def sample():  # threads end before the session returns: keep each one's latest
        while not done.wait(0.5):
            for tid, name, cpu in thread_cpu_s():
                by_id[tid] = (name, cpu)

    sampler = threading.Thread(target=sample, name="bench-sampler", daemon=True)
    sampler.start()
    wall0, cpu0 = time.monotonic(), time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        s = run_sim_serial(
            cfg,
            world_path=ROOT / "configs/worlds/default.yaml",
            seed=0,
            duration_s=args.duration,
            log_dir=tmp,
            rays_per_zone=args.rays,
        )
    done.set()
    sampler.join()
    for name, cpu in by_id.values():
        seen[name] = seen.get(name, 0.0) + cpu
    wall, cpu = time.monotonic() - wall0, time.process_time() - cpu0
    print(f"wall {wall:.1f} s, process CPU {cpu:.1f} s ({cpu / wall:.2f} of a core)")
    for name, t in sorted(seen.items(), key=lambda kv: -kv[1]):
        print(f"  {name:28s} {t:6.2f} s  ({t / wall:.3f} of a core)")
    print("frames", s["frames"])
    print("dropped by reason", s["frames_dropped_by_reason"])
    print("frame age at command", s["frame_age_s"])


if __name__ == "__main__":
    main()
