"""Benchmark: scoring frames to p-values, this checkout against a git revision, in one run.

Run from the repository root:
``python -m tests.benchmarks.bench_scoring [--rev REV] [--seeds 0 1 2] [--repeat N]``

What is timed is the loop's detection call (``detect``) of three sensors (right, centre,
left), fitted as the app fits them (the detector config's defaults, range 0.5 m) on
emulated solid carpet: (a) one member, the calibration floor (30 frames), and (b) a
``FloorUnion`` of two, that floor and a second model fitted on 30 other frames of the
same floor (what a normal run holds after the cruise-speed model is added). The
held-out frames are clear floor (scoring only: what the budget of issue 22 is about) and,
timed apart, frames with a wall ahead (deviating, so also located).

"Before" is ``--rev`` (default ``HEAD``: commit first, then compare against the commit
before the change) extracted with ``git archive`` into a temporary folder; each side
runs in a worker process of its own that imports only its own ``robot_app`` and
``drivers``. The workers take turns block by block (a block: every held-out frame of
every sensor once), each timing its block in process CPU time; figures are medians over
blocks, scaled to a minute of three sensors at 4 Hz (720 frames). Then both workers
return every detection of every seed's frames (JSON, floats as ``repr``) and they are
compared: log p-values within ``--rtol``, deviation flags, p-values, zone probabilities
(to 1e-12) and located deviations.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
SENSORS = ("right", "centre", "left")
RANGE_M = 0.5
FIT_FRAMES = 30
FRAMES_PER_MINUTE = 3 * 4 * 60


# -- the worker: one side's code ------------------------------------------------------
def worker(code_root: str, data: str) -> None:
    """Fit the detectors of every seed, then answer ``run <members>``, ``results`` and
    ``quit`` on stdin (one line each; answers are one JSON line on stdout)."""
    sys.path.insert(0, code_root)
    import logging

    from robot_app.config import DetectorConfig
    from robot_app.floor_union import FloorUnion
    from robot_app.sensor_models import SensorDetector

    logging.basicConfig(level=logging.ERROR)

    arrays = np.load(data)
    seeds = sorted({int(k.split("_")[1]) for k in arrays.files})
    setups = {}
    for seed in seeds:
        one, two, queries = {}, {}, {}
        for s in SENSORS:
            fit = arrays[f"seed_{seed}_{s}_fit"]
            a = SensorDetector.fit(
                s, "histogram", DetectorConfig(), RANGE_M, as_frames(s, fit[:FIT_FRAMES])
            )
            b = SensorDetector.fit(
                s, "histogram", DetectorConfig(), RANGE_M, as_frames(s, fit[FIT_FRAMES:])
            )
            one[s], two[s] = a, FloorUnion([a, b])
            queries[s] = {
                kind: as_frames(s, arrays[f"seed_{seed}_{s}_{kind}"]) for kind in ("clear", "wall")
            }
        setups[seed] = {1: one, 2: two}, queries
    module = sys.modules["robot_app"].__file__
    print(json.dumps({"ready": True, "robot_app": module}), flush=True)

    def block(seed: int, members: int, kind: str) -> list:
        dets, queries = setups[seed]
        out = []
        for i in range(len(queries[SENSORS[0]][kind])):
            for s in SENSORS:
                out.append(dets[members][s].detect(queries[s][kind][i], i))
        return out

    for line in sys.stdin:
        cmd = line.split()
        if cmd[0] == "run":
            c = time.process_time()
            block(seeds[0], int(cmd[1]), cmd[2])
            print(json.dumps({"cpu_s": time.process_time() - c}), flush=True)
        elif cmd[0] == "results":
            res = {
                f"{seed}/{m}": [
                    _as_plain(d) for kind in ("clear", "wall") for d in block(seed, m, kind)
                ]
                for seed in seeds
                for m in (1, 2)
            }
            print(json.dumps(res), flush=True)
        else:
            return


def as_frames(sensor: str, h: np.ndarray) -> list:
    """Histograms ``(n, 9, 128)`` as the sensor's frames, 4 Hz apart."""
    from drivers.tmf8820.frame import Frame

    zeros = np.zeros(9)
    return [
        Frame(
            sensor,
            0.25 * i,
            hh,
            np.zeros(128, np.uint32),
            zeros.astype(np.uint16),
            zeros.astype(np.uint8),
        )
        for i, hh in enumerate(h)
    ]


def _as_plain(d) -> dict:
    return {
        "log_p": repr(d.log_p_value),
        "p": repr(1.0 - d.probability),
        "dev": bool(d.is_deviation),
        "zone_p": [repr(float(v)) for v in d.zone_probability],
        "ll": repr(d.log_likelihood),
        "hash": d.model_hash,
        "located": [x.to_dict() for x in d.located],
    }


# -- the parent ---------------------------------------------------------------------------
class Worker:
    def __init__(self, code_root: Path, data: Path) -> None:
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tests.benchmarks.bench_scoring",
                "--worker",
                str(code_root),
                str(data),
            ],
            cwd=ROOT,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        self.hello = self._answer()

    def ask(self, line: str):
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return self._answer()

    def _answer(self):
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("the worker ended early (see its stderr above)")
        return json.loads(line)

    def close(self) -> None:
        self.proc.stdin.write("quit\n")
        self.proc.stdin.close()
        self.proc.wait(timeout=30)


def make_data(path: Path, seeds: list[int], n_clear: int, n_wall: int) -> None:
    from tests.detection.sim_frames import floor_frames

    arrays = {}
    for seed in seeds:
        for k, s in enumerate(SENSORS):
            base = 100 * seed + 10 * k
            h = floor_frames(2 * FIT_FRAMES + n_clear, base, sensor=s)
            wall = floor_frames(n_wall, base + 5, sensor=s, kind="wall", ahead_m=(0.1, 0.3))
            arrays[f"seed_{seed}_{s}_fit"] = h[: 2 * FIT_FRAMES]
            arrays[f"seed_{seed}_{s}_clear"] = h[2 * FIT_FRAMES :]
            arrays[f"seed_{seed}_{s}_wall"] = wall
    np.savez(path, **arrays)


def compare(before: list, now: list, rtol: float) -> tuple[bool, str]:
    """Whether two runs' detections agree, and the largest differences."""
    lp_a = np.array([float(d["log_p"]) for d in before])
    lp_b = np.array([float(d["log_p"]) for d in now])
    zp_a = np.array([[float(v) for v in d["zone_p"]] for d in before])
    zp_b = np.array([[float(v) for v in d["zone_p"]] for d in now])
    ll_a = np.array([float(d["ll"]) for d in before])
    ll_b = np.array([float(d["ll"]) for d in now])
    ok = (
        np.allclose(lp_b, lp_a, rtol=rtol, atol=0.0)
        and np.allclose(ll_b, ll_a, rtol=rtol, atol=0.0)
        and np.allclose(zp_b, zp_a, rtol=0.0, atol=1e-12)
        and all(a[k] == b[k] for a, b in zip(before, now, strict=True) for k in ("dev", "p"))
        and all(a["hash"] == b["hash"] for a, b in zip(before, now, strict=True))
        and _located_close(before, now, rtol)
    )
    rel = np.max(np.abs(lp_b - lp_a) / np.maximum(np.abs(lp_a), 1e-300))
    dev = sum(d["dev"] for d in now)
    return ok, f"max rel |d log p| {rel:.1e}, {dev}/{len(now)} deviating"


def _located_close(before: list, now: list, rtol: float) -> bool:
    for a, b in zip(before, now, strict=True):
        if len(a["located"]) != len(b["located"]):
            return False
        for x, y in zip(a["located"], b["located"], strict=True):
            if (x["zone"], x["kind"]) != (y["zone"], y["kind"]):
                return False
            if not all(np.isclose(x[k], y[k], rtol=rtol, atol=0.0) for k in ("range_m", "bin")):
                return False
    return True


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", default="HEAD", help="the code before (a git revision)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--clear", type=int, default=30, help="held-out clear frames per sensor")
    ap.add_argument("--wall", type=int, default=10, help="held-out frames with a wall ahead")
    ap.add_argument("--repeat", type=int, default=15, help="interleaved blocks per figure")
    ap.add_argument("--rtol", type=float, default=1e-9, help="tolerance on log p-values")
    ap.add_argument("--worker", nargs=2, metavar=("CODE_ROOT", "DATA"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(*args.worker)
        return
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old_root = tmp / "before"
        old_root.mkdir()
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", args.rev, "robot_app", "drivers"],
            check=True,
            capture_output=True,
        ).stdout
        (tmp / "before.tar").write_bytes(archive)
        with tarfile.open(tmp / "before.tar") as tar:
            tar.extractall(old_root, filter="data")
        t0 = time.perf_counter()
        make_data(tmp / "frames.npz", args.seeds, args.clear, args.wall)
        workers = {
            "before": Worker(old_root, tmp / "frames.npz"),
            "now": Worker(ROOT, tmp / "frames.npz"),
        }
        print(
            f"{len(SENSORS)} sensors, seeds {args.seeds}: {FIT_FRAMES} + {FIT_FRAMES} emulated "
            f"carpet frames fitted per sensor, {args.clear} clear + {args.wall} wall-ahead "
            f"frames held out ({time.perf_counter() - t0:.0f} s); before = {args.rev} "
            f"({workers['before'].hello['robot_app']}), now = "
            f"{workers['now'].hello['robot_app']}"
        )
        cases = [(kind, m) for kind in ("clear", "wall") for m in (1, 2)]
        cpu = {(w, c): [] for w in workers for c in cases}
        for w in workers.values():  # warm up
            for kind, m in cases:
                w.ask(f"run {m} {kind}")
        for r in range(args.repeat):
            for kind, m in cases:
                order = list(workers) if r % 2 == 0 else list(workers)[::-1]
                for name in order:
                    cpu[(name, (kind, m))].append(workers[name].ask(f"run {m} {kind}")["cpu_s"])
        print(
            f"\nprocess CPU s per minute of three sensors at 4 Hz ({FRAMES_PER_MINUTE} frames), "
            f"median of {args.repeat} interleaved blocks (each sensor's frames of the kind once); "
            "ratio = before / now"
        )
        print(f"{'frames':<34}{'floors':>7}{'before':>8}{'now':>8}{'ratio':>8}")
        label = {
            "clear": f"clear floor ({args.clear}/sensor): score",
            "wall": f"wall ahead ({args.wall}/sensor): + locate",
        }
        for kind, m in cases:
            per = args.clear if kind == "clear" else args.wall
            scale = FRAMES_PER_MINUTE / (len(SENSORS) * per)
            b = float(np.median(cpu[("before", (kind, m))])) * scale
            a = float(np.median(cpu[("now", (kind, m))])) * scale
            print(f"{label[kind]:<34}{m:>7}{b:>8.3f}{a:>8.3f}{b / a:>7.2f}x")
        res = {name: w.ask("results") for name, w in workers.items()}
        for w in workers.values():
            w.close()
    print(f"\nsame results (log p and log-likelihood rtol {args.rtol:g}, zone p 1e-12, flags):")
    all_ok = True
    for key in res["before"]:
        ok, what = compare(res["before"][key], res["now"][key], args.rtol)
        all_ok &= ok
        seed, m = key.split("/")
        print(f"  seed {seed}, {m} floor(s): {ok} ({what})")
    sys.exit(0 if all_ok else 1)


if __name__ == "__main__":
    main()
