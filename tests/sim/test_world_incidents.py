"""SimEnv's contract (Gymnasium's five-value step) and its incidents: falls at the wheels'
and the caster's contact points, collisions of the footprint with anything taller than
the clearance."""

import math

import numpy as np
import pytest

from sim.env import SimEnv
from sim.incidents import start_problem
from sim.world import RobotSpec, load_world, load_world_dict


def _world(surface=None, obstacles=(), start=(0.0, 0.0, 0.0), **robot):
    return load_world_dict(
        {
            "surface": surface or [{"material": "tile", "rect": [-1, -1, 3, 1]}],
            "obstacles": list(obstacles),
            "robot": {"start": list(start), **robot},
        },
        check_start=True,
    )


def _drive(env, command, max_steps=1000):
    for _ in range(max_steps):
        obs, reward, term, trunc, info = env.step(command)
        assert reward == 0.0 and isinstance(obs, dict)
        if term or trunc:
            return term, info
    return False, info


def test_reset_and_step_follow_gymnasium():
    env = SimEnv(_world(), rays_per_zone=4, max_time_s=0.5)
    obs, info = env.reset(seed=5)
    assert obs == {}
    assert set(info) == {"t_s", "pose", "v_mps", "omega_radps", "incident", "reason"}
    assert info["t_s"] == 0.0 and info["pose"] == (0.0, 0.0, 0.0) and info["incident"] is None
    out = env.step((0.1, 0.0))
    assert len(out) == 5
    obs, reward, term, trunc, info = out
    assert reward == 0.0 and term is False and trunc is False
    assert info["t_s"] == pytest.approx(0.05) and info["pose"][0] > 0
    term, info = _drive(env, (0.0, 0.0))
    assert not term and info["t_s"] >= 0.5 and info["incident"] is None


def test_robot_spec_contact_points():
    s = RobotSpec()
    assert s.contact_points() == {
        "left_wheel": (0.0, 0.1175),
        "right_wheel": (0.0, -0.1175),
        "caster": (0.13, 0.0),
    }
    w = _world(wheel_x_m=-0.02, caster_x_m=0.1)
    assert w.robot.contact_points()["caster"] == (0.1, 0.0)
    assert w.robot.contact_points()["left_wheel"] == (-0.02, 0.1175)


@pytest.mark.parametrize("side", [1, -1])
def test_a_wheel_over_a_side_edge_is_a_fall_before_the_centre_leaves(side):
    # the table's side edge at y = +-0.2; driving 30 deg towards it
    w = _world(
        surface=[{"material": "wood", "rect": [-1, -0.2, 3, 0.2]}],
        start=(0.0, 0.0, 30.0 * side),
    )
    w.below = (0.75, "wood")
    term, info = _drive(SimEnv(w, rays_per_zone=4), (0.2, 0.0))
    inc = info["incident"]
    assert term and inc["kind"] == "fall" and inc["type"] == "edge"
    assert inc["contact"] == ("left_wheel" if side > 0 else "right_wheel")
    assert inc["height_m"] == -0.75 and abs(inc["position"][1]) >= 0.2
    assert abs(info["pose"][1]) < 0.2 - 0.09  # the centre is still 9 cm in from the edge


def test_an_edge_with_nothing_below_is_an_infinite_drop():
    term, info = _drive(SimEnv(_world(start=(2.5, 0.0, 0.0)), rays_per_zone=4), (0.3, 0.0))
    assert term and info["incident"]["type"] == "edge" and info["incident"]["contact"] == "caster"
    assert info["incident"]["height_m"] == -math.inf


@pytest.mark.parametrize(("depth", "falls"), [(0.03, True), (0.005, False)])
def test_a_divot_deeper_than_the_clearance_is_a_fall(depth, falls):
    surface = [
        {"material": "tile", "rect": [-1, -1, 3, 1]},
        {"material": "tile", "rect": [0.8, -0.5, 1.2, 0.5], "z_m": -depth},
    ]
    env = SimEnv(_world(surface=surface), rays_per_zone=4, max_time_s=8.0)
    term, info = _drive(env, (0.3, 0.0))
    assert term is falls
    if falls:
        inc = info["incident"]
        assert inc["kind"] == "fall" and inc["type"] == "divot" and inc["name"] == "surface[1]"
        assert inc["height_m"] == pytest.approx(-depth) and inc["contact"] == "caster"
        assert 0.8 <= inc["position"][0] < 0.82
    else:
        assert info["pose"][0] > 1.5  # drove across it


def test_a_raised_floor_is_a_step_collision():
    surface = [
        {"material": "tile", "rect": [-1, -1, 3, 1]},
        {"material": "wood", "rect": [1.0, -1, 3, 1], "z_m": 0.05},
    ]
    term, info = _drive(SimEnv(_world(surface=surface), rays_per_zone=4), (0.3, 0.0))
    inc = info["incident"]
    assert term and inc["kind"] == "collision" and inc["type"] == "step"
    assert inc["height_m"] == pytest.approx(0.05) and inc["position"][0] >= 1.0
    assert info["pose"][0] == pytest.approx(1.0 - 0.17, abs=0.016)


@pytest.mark.parametrize(
    ("obstacle", "type_", "height"),
    [
        ({"type": "wall", "from": [1.0, -1], "to": [1.0, 1]}, "wall", 1.0),
        ({"type": "object", "kind": "wall", "at": [1.0, 0.0, 0]}, "wall", 1.0),
        ({"type": "object", "kind": "tennis_ball", "at": [1.0, 0.05, 0]}, "tennis_ball", 0.067),
        ({"type": "object", "kind": "bottle_cap", "at": [1.0, -0.05, 0]}, "bottle_cap", 0.012),
        ({"type": "object", "kind": "glove", "at": [1.0, 0.0, 90]}, "glove", 0.03),
        ({"type": "object", "kind": "chair", "at": [1.2, 0.2, 0]}, "chair", 0.47),
        ({"type": "box", "at": [1.0, 0.0], "size": [0.1, 0.1, 0.05]}, "box", 0.05),
        (
            {"type": "cylinder", "at": [1.0, 0.1], "radius_m": 0.02, "height_m": 0.3},
            "cylinder",
            0.3,
        ),
        ({"type": "cable", "points": [[1.0, -0.5], [1.0, 0.5]], "radius_m": 0.006}, "cable", 0.012),
    ],
)
def test_footprint_contact_with_anything_taller_than_the_clearance_is_a_collision(
    obstacle, type_, height
):
    w = _world(obstacles=[{"name": "it", **obstacle}])
    term, info = _drive(SimEnv(w, rays_per_zone=4, max_time_s=10.0), (0.3, 0.0))
    inc = info["incident"]
    assert term and inc["kind"] == "collision" and inc["contact"] == "footprint"
    assert inc["type"] == type_ and inc["name"] == "it"
    assert inc["height_m"] == pytest.approx(height)
    x, y = info["pose"][:2]
    # the contact is on the robot's outline
    assert math.hypot(inc["position"][0] - x, inc["position"][1] - y) == pytest.approx(
        0.17, abs=0.02
    )


@pytest.mark.parametrize(
    "obstacle",
    [
        {"type": "object", "kind": "sd_card", "at": [1.0, 0.0, 0]},  # 2 mm: under the clearance
        {"type": "box", "at": [1.0, 0.0], "size": [0.3, 0.3, 0.1], "z_min_m": 0.2},  # above
        {"type": "cable", "points": [[1.0, -0.5], [1.0, 0.5]], "radius_m": 0.004},  # 8 mm
    ],
)
def test_what_is_lower_than_the_clearance_or_higher_than_the_robot_is_passed(obstacle):
    env = SimEnv(_world(obstacles=[obstacle]), rays_per_zone=4, max_time_s=7.0)
    term, info = _drive(env, (0.3, 0.0))
    assert not term and info["pose"][0] > 1.5


@pytest.mark.slow
def test_episodes_are_deterministic_over_seeds_including_the_incident():
    w = load_world("configs/worlds/floors.yaml")

    def episode(seed):
        env = SimEnv(w, rays_per_zone=9, seed=seed)
        frames, info = [], None
        for k in range(200):
            obs, _, term, _, info = env.step((0.25, 0.4 * math.sin(k / 9)))
            frames.extend(obs.values())
            if term:
                break
        return frames, info

    for seed in (0, 1, 2):
        (fa, ia), (fb, ib) = episode(seed), episode(seed)
        assert len(fa) == len(fb) > 0
        assert all(x.same_measurement(y) and x.t_s == y.t_s for x, y in zip(fa, fb))
        assert ia == ib
    other, _ = episode(3)
    assert not all(x.same_measurement(y) for x, y in zip(fa, other))


def test_reset_replays_the_same_episode():
    env = SimEnv(load_world("configs/worlds/default.yaml"), rays_per_zone=9, seed=4)
    runs = []
    for _ in range(2):
        env.reset(seed=4)
        frames = []
        for _ in range(12):
            obs, *_ = env.step((0.2, 0.0))
            frames.extend(obs.values())
        runs.append(frames)
    assert (
        all(x.same_measurement(y) for x, y in zip(*runs)) and len(runs[0]) == 7
    )  # 0.6 s: 3 + 2 + 2 phased frames


WORLDS = ["default", "cliff", "floors", "table", "room", "corridor", "pyramid"]


@pytest.mark.parametrize("name", WORLDS)
def test_every_shipped_world_starts_clear(name):
    w = load_world(f"configs/worlds/{name}.yaml")
    assert start_problem(w) is None
    env = SimEnv(w, rays_per_zone=4)
    _, _, term, _, info = env.step((0.0, 0.0))
    assert not term and info["incident"] is None
    # the scene's surface under the start is the floor the robot stands on
    x, y, _ = w.robot.start
    assert env.scene.surface_z(np.array([[x, y]]))[0] == 0.0
