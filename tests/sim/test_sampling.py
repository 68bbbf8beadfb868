"""Issue 20: what varies between emulated frames of a static scene is shot noise, not the
emulator's ray sampling; frames integrate the sensor's motion; the mount moves."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.emulator import Pose, TMF8820Emulator
from sim.env import SimEnv
from sim.sampling import variance_ratio
from sim.world_loader import load_world_dict

SEEDS = (0, 1, 2)
# the paper's five floors (planks and grout averaged over each ray's patch of the floor)
FLOORS = ("white_paper", "patterned_carpet", "solid_carpet", "tile", "wood")
RATIO_MAX = 0.1  # issue 20: sampling variance at most 10% of the Poisson variance
DRAWS = 12


ROCKING = {"vibration_deg": 0.3, "heave_mm": 0.5}  # the assumed amplitudes (off by default)


def _floor_world(material: str, seed: int, robot: dict | None = None):
    doc = {"name": "f", "seed": seed, "surface": [{"material": material, "rect": [-5, -5, 5, 5]}]}
    if robot:
        doc["robot"] = robot
    return load_world_dict(doc)


@pytest.mark.parametrize("material", FLOORS)
@pytest.mark.parametrize("seed", SEEDS)
def test_the_sampling_variance_of_a_clear_floor_is_a_tenth_of_shot_noise(material, seed):
    """Every bin with signal of the three default sensors over the floor, default rays.
    Tolerance: the ratio is estimated from DRAWS draws (a chi-square with 11 degrees of
    freedom: a true 0.03 reads above 0.06 in fewer than 1 in 100 bins), and the bound
    is the issue's 0.1 itself."""
    w = _floor_world(material, seed)
    env = SimEnv(w, seed=seed)
    poses = [env.sensor_pose(m, jitter=False) for m in w.sensors]
    ratio = variance_ratio(env.emulator, poses, DRAWS)
    assert ratio.size > 100
    assert ratio.max() <= RATIO_MAX, (material, seed, float(ratio.max()))


def test_the_old_shared_jitter_fails_the_same_bound():
    """The check can fail: the emulator before issue 20 (one plain jitter per call, one
    range per ray) is far above it on the same floor."""
    w = _floor_world("white_paper", 0)
    env = SimEnv(w, seed=0)
    env.emulator.sampling = "shared"
    poses = [env.sensor_pose(m, jitter=False) for m in w.sensors]
    assert variance_ratio(env.emulator, poses, DRAWS).max() > 10 * RATIO_MAX


@pytest.mark.parametrize("seed", SEEDS)
def test_sensors_rendered_in_one_call_draw_their_own_rays(seed):
    w = _floor_world("solid_carpet", seed)
    emu = TMF8820Emulator(w.scene(), rays_per_zone=64, seed=seed)
    pose = SimEnv(w, seed=seed).sensor_pose(w.sensors[1], jitter=False)
    for sampling in ("footprint", "jitter"):
        emu.sampling = sampling
        imp, _ = emu.impulses([pose, pose])
        assert not np.array_equal(imp[0], imp[1]), sampling  # independent draws
    emu.sampling = "shared"
    imp, _ = emu.impulses([pose, pose])
    np.testing.assert_array_equal(imp[0], imp[1])  # the old behaviour, kept to compare


def test_a_frame_integrates_the_path_a_wall_ahead_smears_over_the_distance_driven():
    """A sensor driving at a wall during the frame: the return spreads over the bins it
    moved through; the path's mean lands where the mid-frame pose puts it."""
    from sim.emulator import plane_scene

    emu = TMF8820Emulator(plane_scene(0.6, 0.0, "white"), rays_per_zone=64, seed=0, pileup=False)
    still = [Pose(np.array([0.04, 0.0, 0.0]), np.eye(3))]
    path = [Pose(np.array([x, 0.0, 0.0]), np.eye(3)) for x in np.linspace(0.0, 0.08, 5)]
    a, _ = emu.expected(still)
    b, _ = emu.expected([path])
    bins = np.arange(a.shape[-1])
    for z in range(9):
        wa, wb = a[0, z] - a[0, z].min(), b[0, z] - b[0, z].min()
        mean_a, mean_b = (bins * wa).sum() / wa.sum(), (bins * wb).sum() / wb.sum()
        sd_a = math.sqrt((wa * (bins - mean_a) ** 2).sum() / wa.sum())
        sd_b = math.sqrt((wb * (bins - mean_b) ** 2).sum() / wb.sum())
        assert abs(mean_a - mean_b) < 0.3, z  # bins: the same centre (within the step)
        assert sd_b > sd_a + 0.3, z  # 8 cm of travel is ~6 bins of smear
        assert abs(wa.sum() - wb.sum()) / wa.sum() < 0.05, z  # the same light


def _drive(env, commands):
    poses = []
    for cmd in commands:
        env.step(cmd)
        poses.append(env.sensor_pose(env.world.sensors[1]))
    return poses


def _pitch_down(pose: Pose) -> float:
    return math.asin(-pose.rotation[2, 0])  # the x axis' drop below the horizon


@pytest.mark.parametrize("seed", SEEDS)
def test_the_mount_stays_still_at_rest_and_rocks_while_driving(seed):
    w = _floor_world("solid_carpet", seed, ROCKING)
    env = SimEnv(w, seed=seed, rays_per_zone=4)
    rest = [_pitch_down(p) for p in _drive(env, [(0.0, 0.0)] * 20)]
    assert np.ptp(rest) == 0.0  # standing still: no rocking
    base = rest[0]
    driving = np.array([_pitch_down(p) for p in _drive(env, [(0.2, 0.0)] * 80)[20:]]) - base
    sd = math.degrees(float(np.std(driving)))
    assert 0.1 < sd < 0.6, sd  # vibration_deg 0.3 on carpet at 0.2 m/s (sim.mount)


@pytest.mark.parametrize("seed", SEEDS)
def test_speeding_up_pitches_the_nose_up_and_a_hard_floor_rocks_less(seed):
    carpet = SimEnv(_floor_world("solid_carpet", seed, ROCKING), seed=seed, rays_per_zone=4)
    tile = SimEnv(_floor_world("tile", seed, ROCKING), seed=seed, rays_per_zone=4)
    base = _pitch_down(carpet.sensor_pose(carpet.world.sensors[1], jitter=False))
    for _ in range(4):  # 1 m/s^2 for 0.2 s: the suspension (a 0.15 s lag) has followed
        carpet.step((0.5, 0.0))  # to 74 %, 0.37 deg nose up at 0.5 deg per m/s^2
    assert _pitch_down(carpet.sensor_pose(carpet.world.sensors[1])) - base < -math.radians(0.2)
    sds = []
    for env in (SimEnv(_floor_world("solid_carpet", seed, ROCKING), seed=seed, rays_per_zone=4), tile):
        p = np.array([_pitch_down(q) for q in _drive(env, [(0.2, 0.0)] * 100)[20:]])
        sds.append(float(np.std(p)))
    assert sds[1] < 0.6 * sds[0], sds  # ROUGHNESS: tile 0.4 of carpet


def test_the_mount_amplitudes_are_world_file_keys():
    w = load_world_dict(
        {
            "name": "f",
            "surface": [{"material": "tile", "rect": [-5, -5, 5, 5]}],
            "robot": {"vibration_deg": 0.0, "heave_mm": 0.0, "pitch_per_accel_deg": 0.0},
        }
    )
    env = SimEnv(w, seed=0, rays_per_zone=4)
    p0 = env.sensor_pose(w.sensors[1], jitter=False).rotation
    env.step((0.5, 0.0))
    np.testing.assert_allclose(env.sensor_pose(w.sensors[1]).rotation, p0, atol=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("material", ["tile", "wood"])
def test_planks_and_grout_over_a_patch_are_the_mean_of_its_points(seed, material):
    """The area average (``Texture.albedo`` with an extent) against the mean of a fine grid
    of point values over the same patch; the smooth texture held at the centre. Within
    0.01 of the albedo (the grid's own resolution: 400 points a patch)."""
    from sim.materials import Texture, get_material

    tex = Texture(get_material(material), seed=seed)
    rng = np.random.default_rng(seed)
    n = 200
    centre = rng.uniform(-1, 1, (n, 2))
    extent = rng.uniform(0.0005, 0.03, (n, 2))
    area = tex.albedo(centre, centre, extent)
    g = (np.arange(20) + 0.5) / 20 - 0.5
    gx, gy = np.meshgrid(g, g)
    pts = centre[:, None, :] + np.stack([gx.ravel(), gy.ravel()], 1)[None] * extent[:, None, :]
    flat = pts.reshape(-1, 2)
    point = tex.albedo(flat, np.repeat(centre, 400, axis=0)).reshape(n, 400).mean(axis=1)
    np.testing.assert_allclose(area, point, atol=0.01 * get_material(material).albedo * 3)
    assert np.ptp(area) > 0  # the structure is there


def test_the_frame_integration_is_a_world_file_key_and_round_trips():
    """Reachable from the CLI through ``--world``: ``frame: {integration_s, instants}``."""
    import yaml

    doc = {
        "name": "f",
        "surface": [{"material": "tile", "rect": [-5, -5, 5, 5]}],
        "frame": {"integration_s": 0.1, "instants": 3},
    }
    w = load_world_dict(doc)
    env = SimEnv(w, seed=0, rays_per_zone=4)
    assert (env.integration_s, env.instants) == (0.1, 3)
    for _ in range(12):  # up to speed (1 m/s^2)
        env.step((0.3, 0.0))
    path = env.sensor_path(w.sensors[1])
    xs = [p.position[0] for p in path]
    # instants at 1/6, 3/6, 5/6 of the 0.1 s: 2/3 of 0.1 s at 0.3 m/s = 2 cm apart
    assert len(path) == 3 and xs[-1] - xs[0] == pytest.approx(0.02, abs=1e-6)
    again = load_world_dict(yaml.safe_load(yaml.safe_dump(w.to_dict())))
    assert (again.frame_integration_s, again.frame_instants) == (0.1, 3)
    from drivers.errors import ConfigError

    with pytest.raises(ConfigError, match=r"frame\.instants"):
        load_world_dict({**doc, "frame": {"instants": 0}})
