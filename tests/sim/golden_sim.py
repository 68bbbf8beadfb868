"""Reference outputs of the simulator, to check that a speed-up changes no result.

``record(world, seed)`` runs a fixed short scenario and returns what the simulator
produced: every frame of a ``SimEnv`` drive (histograms, on-sensor distances and
confidences, the reference channel, the frame's time and sensor), the robot's pose after
every step, the state of the one random generator at the end (the same random stream
consumed in the same order), and frames of all three sensors rendered in one call at
poses placed near obstacles, drops and faces (the emulator's multi-sensor path), with
the noise-free histograms (``TMF8820Emulator.expected``, float32) of those poses.

``python -m tests.sim.golden_sim`` (from the repository root) rewrites
``tests/sim/data/sim_golden.npz`` from the code that is checked out: run it only on the
code whose results are the reference (see ``tests/sim/test_sim_golden.py``).
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np

from sim.emulator import Pose
from sim.env import SimEnv
from sim.world import load_world

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(__file__).resolve().parent / "data" / "sim_golden.npz"
# default: the app's world (objects on a table top); table: drops on every side and the
# paper's small objects (boxes, cylinders, spheres, capsules); corridor: walls, a divot's
# faces, a cable; pyramid: triangle meshes
WORLDS = ("default", "table", "corridor", "pyramid")
SEEDS = (0, 1, 2)
DRIVE_STEPS = 20  # 1 s: 12 frames of 3 sensors at 4 Hz
# per world, robot poses (x, y, yaw_deg) from which one render of all three sensors is made
PLACED = {
    "default": [(0.85, 0.2, 10.0), (2.6, 0.6, 40.0)],
    "table": [(-0.25, 0.1, 0.0), (1.2, -0.7, -45.0)],
    "corridor": [(4.7, 0.2, 0.0), (6.4, 0.0, 10.0)],
    "pyramid": [(0.5, 0.0, 20.0), (1.2, -0.3, -20.0)],
}


def command(k: int) -> tuple[float, float]:
    """The drive's command at step ``k``: forward, weaving."""
    return (0.2, 0.8 * math.sin(k / 4.0))


def record(world: str, seed: int) -> dict[str, np.ndarray]:
    """What the simulator produces in the scenario of ``world`` (a name in
    ``configs/worlds``) with ``seed``."""
    w = load_world(ROOT / "configs" / "worlds" / f"{world}.yaml")
    env = SimEnv(w, seed=seed)
    names = [m.name for m in w.sensors]
    frames, poses, ends = [], [], []
    for k in range(DRIVE_STEPS):
        obs, _, term, _, info = env.step(command(k))
        poses.append(info["pose"])
        frames += sorted(obs.values(), key=lambda f: names.index(f.sensor))
        if term:
            ends.append(k)
            env.reset()
    # every sensor at once, from placed poses (the emulator's (s, 9, ...) path)
    lams, ambs, lam_zone_sum = [], [], []
    for x, y, yaw in PLACED[world]:
        env.robot.place(x, y, yaw)
        sensor_poses = [env.sensor_pose(m) for m in w.sensors]
        before = copy.deepcopy(env.rng.bit_generator.state)
        lam, amb = env.emulator.expected(sensor_poses)
        env.rng.bit_generator.state = before  # render draws the same jitter again
        lams.append(lam.astype(np.float32))
        ambs.append(amb)
        lam_zone_sum.append(lam.sum(axis=-1))
        frames += env.emulator.render(sensor_poses, names=names, t_s=9.0)
    # one sensor square to a plane far off (no hits beyond the last bin)
    frames += env.emulator.render([Pose(np.array([0.0, 0.0, 0.1]), np.eye(3))], names=["x"])
    return {
        "sensor": np.array([f.sensor for f in frames]),
        "t_s": np.array([f.t_s for f in frames]),
        "histograms": np.stack([f.histograms for f in frames]),
        "reference": np.stack([f.reference for f in frames]),
        "distances_mm": np.stack([f.distances_mm for f in frames]),
        "confidences": np.stack([f.confidences for f in frames]),
        "distances2_mm": np.stack([f.distances2_mm for f in frames]),
        "confidences2": np.stack([f.confidences2 for f in frames]),
        "poses": np.array(poses),
        "resets": np.array(ends, dtype=np.int64),
        "rng_state": np.array(repr(env.rng.bit_generator.state["state"])),
        "expected": np.stack(lams),
        "ambient": np.stack(ambs),
        "expected_zone_sums": np.stack(lam_zone_sum),
    }


# worlds with triangle meshes: Embree (embreex, optional) and the numpy path hit a mesh at
# ranges that differ in the last bits, so each has its own reference
MESH_WORLDS = ("pyramid",)


def mesh_backend() -> str:
    """``"embree"`` when the optional embreex is installed, else ``"numpy"``."""
    from sim.geometry import _embree

    return "numpy" if _embree(np.eye(3)[None]) is None else "embree"


def prefix(world: str) -> str:
    """The reference's key prefix of ``world`` for the mesh backend in use."""
    return f"{world}@{mesh_backend()}" if world in MESH_WORLDS else world


def reference_arrays() -> dict[str, np.ndarray]:
    out = {}
    for world in WORLDS:
        for seed in SEEDS:
            rec = record(world, seed)
            for key, value in rec.items():
                out[f"{prefix(world)}/{seed}/{key}"] = value
    return out


def main() -> None:
    """Rewrite the references of the mesh backend in use (keeping the other's): run it
    once with embreex installed and once without."""
    DATA.parent.mkdir(parents=True, exist_ok=True)
    keep = {}
    if DATA.exists():
        with np.load(DATA) as z:
            other = "numpy" if mesh_backend() == "embree" else "embree"
            keep = {k: z[k] for k in z.files if k.split("/", 1)[0].endswith(f"@{other}")}
    np.savez_compressed(DATA, **keep, **reference_arrays())
    print(f"wrote {DATA} ({DATA.stat().st_size / 1024:.0f} KB)")


if __name__ == "__main__":
    main()
