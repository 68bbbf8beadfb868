"""Benchmark: rendering three TMF8820 frames, and the simulator's real-time factor.

Run from the repository root: ``python -m tests.benchmarks.bench_sim [--world
configs/worlds/default.yaml]`` (``-m`` so that the checkout's code is what runs)

Baselines, measured in the same run on the same rays: casting each ray through pymunk
one at a time (``segment_query_first`` from the sensor to where the ray meets the floor,
against every obstacle footprint) - the obvious way to use the physics engine as the ray
caster - written plainly and as a lean loop (ends computed in numpy first, only the
queries in the loop). Note that pymunk solves a smaller problem: 2D footprints, no
heights, no floor levels or faces, no materials or normals. Ours casts all rays at once
in numpy against the 3D solids.

Meshes: the same rays against triangle meshes (the lab's pyramid, 22 triangles, and an
icosphere of 1280), our numpy Moller-Trumbore with culling against Embree (``embreex``
through ``trimesh``, when installed: ``pip install trimesh embreex``).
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
        out[i] = (
            q.alpha * min(t_floor, 3.0) if q is not None else (t_floor if d[i, 2] < 0 else np.inf)
        )
    return out


def pymunk_cast_lean(space: pymunk.Space, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The same, with everything but the queries done in numpy up front."""
    with np.errstate(divide="ignore"):
        t_floor = np.where(d[:, 2] < 0, -o[:, 2] / d[:, 2], np.inf)
    reach = np.minimum(t_floor, 3.0)
    start = o[:, :2].tolist()
    end = (o[:, :2] + reach[:, None] * d[:, :2]).tolist()
    filt = pymunk.ShapeFilter()
    query = space.segment_query_first
    alpha = [
        q.alpha if (q := query(a, b, 0.0, filt)) is not None else np.nan
        for a, b in zip(start, end, strict=True)
    ]
    alpha = np.array(alpha)
    return np.where(np.isnan(alpha), t_floor, alpha * reach)


def bench_meshes(o: np.ndarray, d: np.ndarray, groups: list[slice]) -> list[str]:
    """Rows of the mesh table: ours against Embree on the same rays."""
    from robot_app.emulator_fit.posed import shared_data_dir
    from sim.geometry import Scene

    try:
        import trimesh
    except ImportError:
        return ["meshes: trimesh not installed, no mesh comparison"]
    meshes = {"icosphere 1280": trimesh.creation.icosphere(subdivisions=3, radius=0.15)}
    stl = shared_data_dir() / "lcspc-pyramid/pyramid2.stl"
    if stl.is_file():
        meshes["pyramid 22"] = trimesh.load(stl)
    try:
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        has_embree = True
    except ImportError:
        has_embree = False
    rows = []
    centre = o[0] + 0.4 * d[len(d) // 2]
    for name, mesh in meshes.items():
        mesh = mesh.copy()
        if name.startswith("pyramid"):  # put the apex 0.15 m in front of the middle sensor
            mesh.apply_translation(centre - mesh.bounds.mean(axis=0))
        else:
            mesh.apply_translation(centre)
        times, ts = {}, {}
        for engine in ("numpy", "embree"):
            if engine == "embree" and not has_embree:
                continue
            scene = Scene(use_embree=engine == "embree")
            scene.meshes.append((np.asarray(mesh.triangles), scene.material_index("white")))
            scene.cast(o, d, groups=groups)
            t = time.perf_counter()
            for _ in range(5):
                ts[engine] = scene.cast(o, d, groups=groups).t
            times[engine] = 1e3 * (time.perf_counter() - t) / 5
        if has_embree:
            ray = RayMeshIntersector(mesh)
            ray.intersects_first(o, d)
            t = time.perf_counter()
            for _ in range(5):
                ray.intersects_first(o, d)
            times["raw"] = 1e3 * (time.perf_counter() - t) / 5
            a, b = ts["numpy"], ts["embree"]
            agree = float(np.mean((a == b) | (np.abs(a - b) < 1e-6)))
            rows.append(
                f"{'mesh ' + name + ': Embree in Scene.cast (ms)':<50}{times['embree']:>10.2f}"
                f"{times['numpy']:>10.2f}{times['numpy'] / times['embree']:>7.1f}x"
                f"   (numpy Moller-Trumbore as baseline; same hits {agree:.4f};"
                f" bare Embree intersects_first {times['raw']:.2f} ms)"
            )
        else:
            rows.append(f"{'mesh ' + name + ': numpy (ms), no embree':<50}{times['numpy']:>10.2f}")
    return rows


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
    # the loop's case: each sensor at its own phase, so one sensor per render
    times = []
    for k in range(args.frames):
        i = k % len(poses)
        t = time.perf_counter()
        env.emulator.render([poses[i]], names=[names[i]])
        times.append(time.perf_counter() - t)
    render1_ms = 1e3 * float(np.median(times))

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
    t = time.perf_counter()
    pymunk_cast_lean(space, o, d)
    lean_cast_ms = 1e3 * (time.perf_counter() - t)
    mesh_rows = bench_meshes(o, d, groups)

    # headless real-time factor: drive a slow circle, every sensor at 4 Hz
    env = SimEnv(world, rays_per_zone=args.rays, seed=0, max_time_s=1e9)
    steps, t = 0, time.perf_counter()
    while env.t_s < 30.0:
        _, _, term, _, _ = env.step((0.05, 0.3))
        steps += 1
        if term:
            env.reset()
    wall = time.perf_counter() - t
    n_rays = o.shape[0]
    print(
        f"world {world.name}: {len(world.obstacles)} obstacles, {len(poses)} sensors x 9 zones x {args.rays} rays = {n_rays} rays"
    )
    print(f"{'figure':<50}{'ours':>10}{'baseline':>10}{'ratio':>8}")
    print("(pymunk baselines solve a smaller problem: 2D, no heights, floors or materials)")
    print(
        f"{'cast every ray once (ms)':<50}{ours_cast_ms:>10.2f}{base_cast_ms:>10.1f}{base_cast_ms / ours_cast_ms:>7.1f}x"
    )
    print(
        f"{'  against a lean pymunk loop (2D only)':<50}{ours_cast_ms:>10.2f}{lean_cast_ms:>10.1f}{lean_cast_ms / ours_cast_ms:>7.1f}x"
    )
    print(f"{'render one frame of three sensors (ms)':<50}{render_ms:>10.2f}{'-':>10}")
    print(f"{'render one sensor (ms), as the loop does':<50}{render1_ms:>10.2f}{'-':>10}")
    print("\n".join(mesh_rows))
    print(f"{'headless real-time factor, 30 s simulated':<50}{30.0 / wall:>9.1f}x")


if __name__ == "__main__":
    main()
