"""Sensor mounts from world files: the roll follows the one zone table, and every shipped
world round-trips to the same solids."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from drivers.tmf8820 import zones as zone_table
from sim import zones
from sim.emulator import rotation_ypr
from sim.env import SimEnv
from sim.world import load_world, load_world_dict


@pytest.mark.parametrize("roll", [0.0, -90.0, 90.0, 180.0, 30.0])
def test_a_mounts_roll_puts_each_zone_where_the_zone_table_says(roll):
    w = load_world_dict(
        {
            "surface": [{"material": "tile", "rect": [-1, -1, 1, 1]}],
            "sensors": [
                {
                    "name": "s",
                    "at": [0.1, 0.05, 0.1],
                    "yaw_deg": 25,
                    "pitch_deg": 12,
                    "roll_deg": roll,
                }
            ],
        }
    )
    env = SimEnv(w, rays_per_zone=16)
    env.robot.place(0.3, -0.2, 40.0)
    pose = env.sensor_pose(w.sensors[0], jitter=False)
    dirs, _ = zones.stratified_directions(16)
    world_dirs = np.einsum("ij,zrj->zri", pose.rotation, dirs).mean(axis=1)
    # back into the mount's frame before the roll: yaw (robot's + mount's) and pitch only
    unrolled = rotation_ypr(np.radians(40.0 + 25.0), np.radians(12.0))
    d = world_dirs @ unrolled  # rows: R^T d
    az = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
    el = np.degrees(np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])))
    np.testing.assert_allclose(np.c_[az, el], zone_table.zone_centres_deg(roll), atol=0.1)


def test_the_lab_boards_roll_is_what_the_world_format_documents():
    import sim.world

    assert zone_table.LAB_BOARD_ROLL_DEG == -90.0
    assert "roll_deg: -90" in sim.world.__doc__


@pytest.mark.parametrize("path", sorted(str(p) for p in Path("configs/worlds").glob("*.yaml")))
def test_shipped_worlds_round_trip_to_the_same_solids(path):
    w = load_world(path)
    again = load_world_dict(yaml.safe_load(yaml.safe_dump(w.to_dict())), base_dir=w.base_dir)
    assert [(o.name, o.type, o.scattered) for o in again.obstacles] == [
        (o.name, o.type, o.scattered) for o in w.obstacles
    ]
    a, b = w.scene(), again.scene()
    for kind in ("boxes", "cylinders", "spheres"):
        assert getattr(a, kind) == getattr(b, kind)
    assert len(a.capsules) == len(b.capsules)
    for (pa, qa, ra, ma), (pb, qb, rb, mb) in zip(a.capsules, b.capsules, strict=True):
        assert (pa == pb).all() and (qa == qb).all() and (ra, ma) == (rb, mb)
    assert len(a.meshes) == len(b.meshes)
    for (ta, ma), (tb, mb) in zip(a.meshes, b.meshes, strict=True):
        assert ma == mb and np.array_equal(ta, tb)
    assert [(r.material, r.z_m, r.polygon.tolist()) for r in again.regions] == [
        (r.material, r.z_m, r.polygon.tolist()) for r in w.regions
    ]
    assert (again.robot, again.sensors, again.below) == (w.robot, w.sensors, w.below)
