"""Benchmark: the robot's work per frame, this checkout against the code before the speed-up.

Run from the repository root: ``python -m tests.benchmarks.bench_frame_path [--rev REV]``

Per frame the loop scores the frame (``SensorDetector.detect``: the features, every fold
model, and locating the deviation in a deviating frame) and, with floor learning on,
checks it against the floor's geometry (``FloorGeometry.check``). Three detectors (right,
centre, left) are fitted as the app fits them (the detector config's defaults, range 0.5
m) on emulated solid-carpet frames; held-out frames, clear and with a wall ahead, are
then processed one call per frame, the three sensors in turn.

"Before" is this checkout with the modules the speed-up changed (``OLD_MODULES``)
replaced by their text at ``--rev`` (default ``cab29e1``), read with ``git show`` when
the benchmark runs: while the old code runs, every name in a loaded module that is bound
to one of the current modules' functions or classes points at the old module's instead.
The two take turns block by block (a block: each sensor's frames once), figures are
medians over blocks of the thread's CPU time, scaled to a minute of three sensors at 4 Hz
(720 frames), and the same frames' results are compared.
"""

from __future__ import annotations

import argparse
import contextlib
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # this checkout's code and tests

from robot_app.config import DetectorConfig
from robot_app.detection import zone_trims_for_range
from robot_app.floor_change import FloorGeometry
from robot_app.sensor_models import SensorDetector
from tests.benchmarks.bench_detection import interleaved
from tests.benchmarks.bench_scoring import as_frames
from tests.detection.sim_frames import floor_frames

ROOT = Path(__file__).resolve().parents[2]
OLD_MODULES = (
    "robot_app.detection.ambient",
    "robot_app.detection.preprocess",
    "robot_app.floor_change",
)
SENSORS = ("right", "centre", "left")
RANGE_M = 0.5
FRAMES_PER_MINUTE = 3 * 4 * 60


def old_modules(rev: str) -> dict[str, types.ModuleType]:
    """``OLD_MODULES`` as they were at ``rev``, each a module of its own (named
    ``<name>@<rev>``) whose imports are this checkout's."""
    out = {}
    for name in OLD_MODULES:
        path = name.replace(".", "/") + ".py"
        src = subprocess.run(
            ["git", "-C", str(ROOT), "show", f"{rev}:{path}"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        mod = types.ModuleType(f"{name}@{rev}")
        mod.__package__ = name.rpartition(".")[0]  # its relative imports: this checkout's
        mod.__file__ = f"{rev}:{path}"
        sys.modules[mod.__name__] = mod  # (dataclasses look their module up)
        exec(compile(src, mod.__file__, "exec"), mod.__dict__)
        out[name] = mod
    return out


@contextlib.contextmanager
def swapped(old: dict[str, types.ModuleType]):
    """Within: the old modules' functions and classes wherever the current ones are bound
    (in this checkout's loaded modules and in the old modules themselves)."""
    current = {}
    for name, mod in old.items():
        for key, value in vars(mod).items():
            now = getattr(sys.modules[name], key, None)
            if (
                callable(value)
                and getattr(value, "__module__", None) == mod.__name__
                and now is not None
            ):
                current[id(now)] = (now, value)
    holders = [m for n, m in list(sys.modules.items()) if n.startswith(("robot_app", "tests"))]
    changed = []
    for m in [*holders, *old.values()]:
        for key, value in list(vars(m).items()):
            pair = current.get(id(value))
            if pair is not None and pair[0] is value:
                changed.append((m, key, value))
                setattr(m, key, pair[1])
    try:
        yield
    finally:
        for m, key, value in changed:
            setattr(m, key, value)


def per_frame(detectors, floors, frames, check_floor: bool):
    """The loop's work on every frame once; returns what it decided."""
    out = []
    for i in range(len(frames[SENSORS[0]])):
        for s in SENSORS:
            f = frames[s][i]
            d = detectors[s].detect(f, i)
            why = floors[s].check(f.histograms) if check_floor else None
            out.append((d.probability, d.is_deviation, d.located, why))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", default="cab29e1", help="the code before (a git revision)")
    ap.add_argument("--fit-frames", type=int, default=60)
    ap.add_argument("--frames", type=int, default=40, help="held-out frames per sensor")
    ap.add_argument("--repeat", type=int, default=15, help="interleaved blocks per figure")
    args = ap.parse_args()
    old = old_modules(args.rev)
    t0 = time.perf_counter()
    n_fit, n = args.fit_frames, args.frames
    clear, wall, fit_h, detectors = {}, {}, {}, {}
    for k, s in enumerate(SENSORS):
        h = floor_frames(n_fit + n, 10 + k, sensor=s)
        fit_h[s] = h[:n_fit]
        detectors[s] = SensorDetector.fit(
            s, "histogram", DetectorConfig(), RANGE_M, as_frames(s, h[:n_fit])
        )
        clear[s] = as_frames(s, h[n_fit:])
        wall[s] = as_frames(s, floor_frames(n, 20 + k, sensor=s, kind="wall", ahead_m=(0.1, 0.3)))
    stops = np.array([t[1] for t in zone_trims_for_range(RANGE_M)])
    floors_new = {s: FloorGeometry.fit(fit_h[s], stops) for s in SENSORS}
    with swapped(old):
        floors_old = {
            s: old["robot_app.floor_change"].FloorGeometry.fit(fit_h[s], stops) for s in SENSORS
        }
    print(
        f"{len(SENSORS)} sensors: {n_fit} emulated carpet frames fitted, {n} held out per "
        f"sensor clear and {n} with a wall ahead ({time.perf_counter() - t0:.0f} s); "
        f"before = {', '.join(OLD_MODULES)} at {args.rev}"
    )

    def run_old(frames, check):
        with swapped(old):
            return per_frame(detectors, floors_old, frames, check)

    print(
        f"\nthread CPU s per minute of three sensors at 4 Hz ({FRAMES_PER_MINUTE} frames), "
        f"median of {args.repeat} interleaved blocks; ratio = before / now"
    )
    print(f"{'frames':<34}{'now':>8}{'before':>8}{'ratio':>8}  same results")
    for label, frames, check in (
        ("clear, score", clear, False),
        ("clear, score + floor check", clear, True),
        ("wall ahead, score + locate", wall, False),
        ("wall ahead, + floor check", wall, True),
    ):
        r = interleaved(
            {
                "now": lambda frames=frames, check=check: per_frame(
                    detectors, floors_new, frames, check
                ),
                "before": lambda frames=frames, check=check: run_old(frames, check),
            },
            args.repeat,
        )
        per_min = FRAMES_PER_MINUTE / (len(SENSORS) * n)
        now, before = r["now"][1] * per_min, r["before"][1] * per_min
        a = per_frame(detectors, floors_new, frames, check)
        b = run_old(frames, check)
        dp = max(abs(x[0] - y[0]) for x, y in zip(a, b, strict=True))
        same = all(x[1:] == y[1:] for x, y in zip(a, b, strict=True))
        deviating = sum(x[1] for x in a)
        print(
            f"{label:<34}{now:>8.3f}{before:>8.3f}{before / now:>7.2f}x  {same} (max |d P| "
            f"{dp:.1e}; {deviating}/{len(a)} frames deviating)"
        )


if __name__ == "__main__":
    main()
