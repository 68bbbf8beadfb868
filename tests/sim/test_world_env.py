import dataclasses
import math
from pathlib import Path

import numpy as np
import pymunk
import pytest
import yaml

from drivers.errors import ConfigError, SimError
from drivers.tmf8820.device import TMF8820
from drivers.tmf8820.fake import FakeTMF8820
from sim.bridge import FirmwareFeed
from sim.env import SimEnv
from sim.world import load_world, load_world_dict

WORLDS = sorted(str(p) for p in Path("configs/worlds").glob("*.yaml"))


@pytest.mark.parametrize("path", WORLDS)
def test_shipped_worlds_load_and_round_trip(path):
    w = load_world(path)
    again = load_world_dict(yaml.safe_load(yaml.safe_dump(w.to_dict())), base_dir=w.base_dir)
    assert again.to_dict() == w.to_dict()
    assert len(again.obstacles) == len(w.obstacles)
    assert [m.name for m in w.sensors] == ["right", "centre", "left"]


def _write(tmp_path, data):
    p = tmp_path / "w.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.update(colour="red"), "w.yaml: colour: unknown key"),
        (
            lambda d: d["surface"][0].update(material="lava"),
            r"surface\[0\].material: must be one of",
        ),
        (lambda d: d["robot"].update(radius_m=-1), r"robot.radius_m: must be >= 0.01"),
        (
            lambda d: d["obstacles"].append({"type": "box", "at": [1, 2]}),
            r"obstacles\[0\].size: is required",
        ),
        (
            lambda d: d["obstacles"].append({"type": "object", "kind": "piano", "at": [1, 2, 0]}),
            r"obstacles\[0\].kind",
        ),
        (lambda d: d.update(surface=[]), "surface: needs at least one region"),
        (lambda d: d["robot"].update(start="here"), r"robot.start: expected a list of 3 numbers"),
    ],
)
def test_bad_world_files_name_the_file_and_key(tmp_path, edit, message):
    data = {
        "name": "t",
        "surface": [{"material": "tile", "rect": [0, 0, 1, 1]}],
        "obstacles": [],
        "robot": {"start": [0.5, 0.5, 0]},
    }
    edit(data)
    with pytest.raises(ConfigError, match=message):
        load_world(_write(tmp_path, data))


def test_not_yaml_and_missing(tmp_path):
    (tmp_path / "x.yaml").write_text("a: [1, 2")
    with pytest.raises(ConfigError, match=r"x\.yaml: world file is not valid YAML"):
        load_world(tmp_path / "x.yaml")
    with pytest.raises(ConfigError, match="cannot read"):
        load_world(tmp_path / "none.yaml")


def _run(env, command, max_steps=2000):
    for _ in range(max_steps):
        _, reward, term, trunc, info = env.step(command)
        assert reward == 0.0
        if term or trunc:
            return term, trunc, info
    raise AssertionError("episode did not end")


def test_driving_into_an_object_is_a_collision():
    env = SimEnv(load_world("configs/worlds/default.yaml"), rays_per_zone=16)
    term, trunc, info = _run(env, (0.3, 0.0))
    assert term and not trunc and info["reason"].startswith("collision with bottle_cap")
    assert info["incident"]["kind"] == "collision"
    assert info["incident"]["type"] == "bottle_cap"
    with pytest.raises(SimError, match="episode is over"):
        env.step((0.1, 0.0))


def test_driving_off_the_table_is_a_fall_and_time_runs_out():
    world = load_world("configs/worlds/cliff.yaml")
    world = dataclasses.replace(world, robot=dataclasses.replace(world.robot, start=(0.0, 0.0, 0.0)))
    env = SimEnv(world, rays_per_zone=16)
    term, _, info = _run(env, (0.3, 0.0))
    # the caster, 0.13 m ahead of the centre, goes over the edge at x = 0.8 first
    assert term and info["reason"].startswith("fall")
    # (one step moves 0.3 m/s x 0.05 s)
    assert info["incident"]["contact"] == "caster" and info["incident"]["type"] == "edge"
    assert 0.8 - 0.13 <= info["pose"][0] < 0.8 - 0.13 + 0.015
    assert info["incident"]["position"][0] >= 0.8 and info["incident"]["height_m"] == -0.75
    env = SimEnv(load_world("configs/worlds/cliff.yaml"), rays_per_zone=16, max_time_s=1.0)
    term, trunc, _ = _run(env, (0.0, 0.5))
    assert trunc and not term


def test_sensors_run_at_their_rate_and_episodes_are_deterministic():
    def episode(seed):
        env = SimEnv(load_world("configs/worlds/floors.yaml"), rays_per_zone=16, seed=seed)
        frames = []
        for _ in range(40):  # 2 s
            obs, *_ = env.step((0.2, 0.1))
            frames.extend(obs.values())
        return frames

    a, b, c = episode(3), episode(3), episode(4)
    assert len(a) == 3 * 8  # 3 sensors x 4 Hz x 2 s
    assert all(x.same_measurement(y) and x.t_s == y.t_s for x, y in zip(a, b, strict=True))
    assert not all(x.same_measurement(y) for x, y in zip(a, c, strict=True))


def test_ray_caster_agrees_with_pymunk_on_footprints():
    # Vertical extrusions only (boxes, cylinders, walls): a horizontal ray low down sees
    # their footprint, which is what pymunk holds (a sphere's cross-section is smaller).
    w = load_world_dict(
        {
            "surface": [{"material": "tile", "rect": [-1, -1, 3, 1]}],
            "obstacles": [
                {"type": "object", "kind": "glove", "at": [1.6, -0.3, 40]},
                {"type": "object", "kind": "bottle_cap", "at": [2.1, 0.1, 0]},
                {"type": "object", "kind": "chair", "at": [0.9, -0.5, 10]},
                {"type": "box", "at": [0.3, 0.5, 20], "size": [0.3, 0.1, 0.2]},
                {"type": "cylinder", "at": [1.2, 0.4], "radius_m": 0.08, "height_m": 0.3},
                {"type": "wall", "from": [-0.5, 0.95], "to": [3.0, 0.95]},
            ],
        }
    )
    scene, (space, _) = w.scene(), w.space()
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(300):
        o = np.array([rng.uniform(-0.4, 2.8), rng.uniform(-0.9, 0.9), 0.004])
        a = rng.uniform(0, 2 * math.pi)
        d = np.array([math.cos(a), math.sin(a), 0.0])
        ours = scene.cast(o[None], d[None])
        end = o[:2] + 3.0 * d[:2]
        q = space.segment_query_first(tuple(o[:2]), tuple(end), 0.0, pymunk.ShapeFilter())
        if space.point_query_nearest(tuple(o[:2]), 0.0, pymunk.ShapeFilter()) is not None:
            continue  # started inside a footprint
        if q is None:
            continue  # pymunk's space holds only what the robot can hit; ours holds more
        checked += 1
        assert ours.t[0] == pytest.approx(q.alpha * 3.0, abs=2e-3)
    assert checked > 30


def test_the_real_driver_reads_the_simulator_through_a_pty():
    env = SimEnv(load_world("configs/worlds/default.yaml"), rays_per_zone=16)
    feed = FirmwareFeed(env, "centre")
    with FakeTMF8820(feed, fps=None) as fake, TMF8820(fake.port, name="centre") as dev:
        got = [dev.read_frame(timeout_s=3.0) for _ in range(5)]
    assert all(g.same_measurement(s) for g, s in zip(got, feed.sent[:5]))
    with pytest.raises(KeyError, match="no sensor 'rear'"):
        FirmwareFeed(env, "rear")


@pytest.mark.parametrize("world", ["floors", "default", "cliff"])
def test_culling_by_sensor_never_changes_a_hit(world):
    # floors: scattered objects, a divot, five floors; default: a wall, a chair, a table
    # edge; cliff: the floor ends
    w = load_world(f"configs/worlds/{world}.yaml")
    env = SimEnv(w, rays_per_zone=64, seed=1)
    scene = w.scene()
    from sim import zones

    dirs, _ = zones.stratified_directions(64, np.random.default_rng(0))
    for x in (0.0, 1.5, 3.0, 4.5):
        env.robot.place(x, 0.0, 0.0)
        poses = [env.sensor_pose(m, jitter=False) for m in w.sensors]
        d = np.concatenate(
            [np.einsum("ij,zrj->zri", p.rotation, dirs).reshape(-1, 3) for p in poses]
        )
        o = np.concatenate([np.repeat(p.position[None], 9 * 64, 0) for p in poses])
        groups = [slice(k * 576, (k + 1) * 576) for k in range(3)]
        a, b = scene.cast(o, d), scene.cast(o, d, groups=groups)
        np.testing.assert_array_equal(a.t, b.t)
        np.testing.assert_array_equal(a.material, b.material)
        np.testing.assert_allclose(a.normal, b.normal)
