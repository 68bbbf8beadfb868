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

Issue 20, before and after in the same run: the sampling variance over the Poisson
variance per bin with signal (``sim.sampling``) on the shipped worlds' clear floors (each
floor material under the default sensors) and at the golden test's placed poses beside
objects, drops and faces; "before" is the emulator's old sampling (``sampling="shared"``:
one plain jitter per call, one range per ray) at the old default 256 rays, "after" the
default (``footprint``) at ``--rays``. Render time per three-sensor frame: before, one pose
per sensor and the old sampling; after, each sensor's 5-instant path (``SimEnv``).
``--mount``: a sensitivity table of the mount's amplitudes (``sim.mount``): how much
frame-to-frame spread driving on carpet adds against the scale of the amplitudes.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # this checkout's code and tests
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


FLOORS = ("white_paper", "patterned_carpet", "solid_carpet", "tile", "wood")


def variance_rows(rays: int, draws: int = 12) -> list[str]:
    """Issue 20's table: sampling / Poisson variance per bin with signal, before/after."""
    from sim.sampling import summary, variance_ratio
    from sim.world import load_world_dict
    from tests.sim.golden_sim import PLACED

    rows = [f"{'sampling / Poisson variance per bin':<42}{'before (shared, 256)':>24}{'after':>22}"]

    def both(make_env, pose_sets):
        out = []
        for sampling, n in (("shared", 256), ("footprint", rays)):
            env = make_env(n)
            env.emulator.sampling = sampling
            r = np.concatenate([variance_ratio(env.emulator, p(env), draws) for p in pose_sets])
            out.append(summary(r))
        return out

    def cell(s):
        return f"med {s['median']:.3f} max {s['max']:7.2f}"

    for material in FLOORS:
        w = load_world_dict(
            {"name": "f", "surface": [{"material": material, "rect": [-5, -5, 5, 5]}]}
        )
        b, a = both(
            lambda n, w=w: SimEnv(w, rays_per_zone=n, seed=0),
            [lambda env: [env.sensor_pose(m, jitter=False) for m in env.world.sensors]],
        )
        rows.append(f"{'  clear floor ' + material:<42}{cell(b):>24}{cell(a):>22}")
    for name, placed in PLACED.items():
        w = load_world(f"configs/worlds/{name}.yaml")

        def at(x, y, yaw):
            def poses(env):
                env.robot.place(x, y, yaw)
                return [env.sensor_pose(m, jitter=False) for m in env.world.sensors]

            return poses

        b, a = both(lambda n, w=w: SimEnv(w, rays_per_zone=n, seed=0), [at(*p) for p in placed])
        rows.append(f"{'  objects/edges, world ' + name:<42}{cell(b):>24}{cell(a):>22}")
    return rows


def mount_rows(rays: int) -> list[str]:
    """The mount's sensitivity: frame-to-frame spread of driving frames on carpet (per
    bin with signal, variance over the mean count: 1 is shot noise) against a scale on
    ``vibration_deg``/``heave_mm``/``*_per_accel_deg``."""
    import dataclasses

    from sim.world import load_world_dict

    rows = [f"{'mount amplitude scale':<28}{'spread/shot median':>20}{'p90':>10}"]
    for scale in (0.0, 0.5, 1.0, 2.0, 4.0):
        w = load_world_dict(
            {"name": "f", "surface": [{"material": "solid_carpet", "rect": [-50, -5, 50, 5]}]}
        )
        r = w.robot
        w.robot = dataclasses.replace(
            r,
            vibration_deg=r.vibration_deg * scale,
            heave_mm=r.heave_mm * scale,
            pitch_per_accel_deg=r.pitch_per_accel_deg * scale,
            roll_per_accel_deg=r.roll_per_accel_deg * scale,
        )
        env = SimEnv(w, rays_per_zone=rays, seed=0, max_time_s=1e9)
        frames = []
        while len(frames) < 60:
            obs, *_ = env.step((0.2, 0.0))
            frames += [f.histograms for f in obs.values() if f.sensor == "centre"]
        h = np.stack(frames[10:]).astype(np.float64)
        mean, var = h.mean(axis=0), h.var(axis=0, ddof=1)
        sig = mean > np.median(mean) + 5
        ratio = var[sig] / mean[sig]
        rows.append(f"{scale:<28.1f}{np.median(ratio):>20.2f}{np.percentile(ratio, 90):>10.2f}")
    rows.append(
        "(false stops per hour and detection range against the amplitude need the app's"
        " detector and policy: not measured here)"
    )
    return rows


def render_rows(world, rays: int, frames: int) -> list[str]:
    """Render time per three-sensor frame, before/after, interleaved in one run."""
    env = SimEnv(world, rays_per_zone=rays, seed=0)
    for _ in range(6):  # a path to integrate over: driving at 0.2 m/s
        env.step((0.2, 0.0))
    names = [m.name for m in world.sensors]
    still = [env.sensor_pose(m) for m in world.sensors]
    paths = [env.sensor_path(m) for m in world.sensors]
    old = SimEnv(world, rays_per_zone=256, seed=0).emulator
    old.sampling = "shared"
    new = env.emulator
    old.render(still, names=names)
    new.render(paths, names=names)
    t_old, t_new = [], []
    for _ in range(frames):
        t = time.perf_counter()
        old.render(still, names=names)
        t_old.append(time.perf_counter() - t)
        t = time.perf_counter()
        new.render(paths, names=names)
        t_new.append(time.perf_counter() - t)
    a, b = 1e3 * float(np.median(t_new)), 1e3 * float(np.median(t_old))
    return [
        f"{'render a three-sensor frame (ms), median':<50}{a:>10.2f}{b:>10.2f}{a / b:>7.2f}x"
        f"   (after: footprint, {rays} rays, 5-instant paths; before: shared jitter, 256,"
        " one pose)"
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", default="configs/worlds/default.yaml")
    ap.add_argument("--rays", type=int, default=256, help="rays per zone (a square number)")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--no-variance", action="store_true", help="skip the variance table")
    ap.add_argument("--mount", action="store_true", help="print the mount sensitivity table")
    args = ap.parse_args()
    world = load_world(args.world)
    print("\n".join(render_rows(world, args.rays, args.frames)))
    if not args.no_variance:
        print("\n".join(variance_rows(args.rays)))
    if args.mount:
        print("\n".join(mount_rows(args.rays)))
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
