"""Benchmark: rendering three TMF8820 frames, and the simulator's real-time factor.

Run: ``python tests/benchmarks/bench_sim.py [--world configs/worlds/default.yaml]``

Baseline, measured in the same run on the same rays: casting each ray through pymunk one
at a time (``segment_query_first`` from the sensor to where the ray meets the floor,
against every obstacle footprint) - the obvious way to use the physics engine as the
ray caster. Ours casts all rays at once in numpy against the 3D solids.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pymunk

from sim import zones
from sim.env import SimEnv
from sim.world import _footprint, load_world


def pymunk_cast(space: pymunk.Space, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """One ray at a time: ranges to the first footprint (or the floor) per ray."""
    out = np.full(o.shape[0], np.inf)
    filt = pymunk.ShapeFilter()
    for i in range(o.shape[0]):
        t_floor = -o[i, 2] / d[i, 2] if d[i, 2] < 0 else 3.0
        end = o[i, :2] + min(t_floor, 3.0) * d[i, :2]
        q = space.segment_query_first((o[i, 0], o[i, 1]), (end[0], end[1]), 0.0, filt)
        h = np.hypot(*d[i, :2])
        out[i] = (
            q.alpha * min(t_floor, 3.0) if q is not None else (t_floor if d[i, 2] < 0 else np.inf)
        )
        _ = h
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", default="configs/worlds/default.yaml")
    ap.add_argument("--rays", type=int, default=256, help="rays per zone (a square number)")
    ap.add_argument("--frames", type=int, default=60)
    args = ap.parse_args()
    world = load_world(args.world)
    env = SimEnv(world, rays_per_zone=args.rays, seed=0)
    poses = [env.sensor_pose(m) for m in world.sensors]
    names = [m.name for m in world.sensors]
    env.emulator.render(poses, names=names)  # warm up
    times = []
    for _ in range(args.frames):
        t = time.perf_counter()
        env.emulator.render(poses, names=names)
        times.append(time.perf_counter() - t)
    render_ms = 1e3 * float(np.median(times))

    # the same rays, cast both ways
    dirs, _ = zones.stratified_directions(args.rays, np.random.default_rng(0))
    d = np.concatenate([np.einsum("ij,zrj->zri", p.rotation, dirs).reshape(-1, 3) for p in poses])
    o = np.concatenate([np.repeat(p.position[None], 9 * args.rays, 0) for p in poses])
    scene = world.scene()
    groups = [slice(k * 9 * args.rays, (k + 1) * 9 * args.rays) for k in range(len(poses))]
    t = time.perf_counter()
    for _ in range(10):
        scene.cast(o, d, groups=groups)
    ours_cast_ms = 1e3 * (time.perf_counter() - t) / 10
    space = pymunk.Space()
    for ob in world.obstacles:
        for part in ob.parts:
            space.add(_footprint(space.static_body, part))
    t = time.perf_counter()
    pymunk_cast(space, o, d)
    base_cast_ms = 1e3 * (time.perf_counter() - t)

    # headless real-time factor: drive a slow circle, every sensor at 4 Hz
    env = SimEnv(world, rays_per_zone=args.rays, seed=0, max_time_s=1e9)
    steps, t = 0, time.perf_counter()
    while env.t_s < 30.0:
        _, term, _, _ = env.step((0.05, 0.3))
        steps += 1
        if term:
            env.reset()
    wall = time.perf_counter() - t
    n_rays = o.shape[0]
    print(
        f"world {world.name}: {len(world.obstacles)} obstacles, {len(poses)} sensors x 9 zones x {args.rays} rays = {n_rays} rays"
    )
    print(f"{'figure':<50}{'ours':>10}{'baseline':>10}{'ratio':>8}")
    print(
        f"{'cast every ray once (ms)':<50}{ours_cast_ms:>10.2f}{base_cast_ms:>10.1f}{base_cast_ms / ours_cast_ms:>7.1f}x"
    )
    print(f"{'render one frame of three sensors (ms)':<50}{render_ms:>10.2f}{'-':>10}")
    print(f"{'headless real-time factor, 30 s simulated':<50}{30.0 / wall:>9.1f}x")


if __name__ == "__main__":
    main()
