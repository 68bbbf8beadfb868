"""The simulator's sensor and base backends pass the drivers' contract tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from sim.backends import SimBase, SimHub, SimSensor
from sim.env import SimEnv
from sim.world import load_world
from tests.drivers.contract import DriveBaseContract, SensorContract

WORLD = Path(__file__).resolve().parents[2] / "configs/worlds/default.yaml"


def _hub():
    return SimHub(SimEnv(load_world(WORLD), rays_per_zone=16, seed=0))


class TestSimSensorContract(SensorContract):
    @pytest.fixture
    def make(self):
        yield lambda: SimSensor(_hub(), "centre")


class TestSimBaseContract(DriveBaseContract):
    @pytest.fixture
    def make(self):
        yield lambda: SimBase(_hub())

    def wheels_stopped(self, base):
        return base.hub.command == (0.0, 0.0)


def test_reading_a_frame_advances_the_world_under_the_command():
    hub = _hub()
    base, sensor = SimBase(hub), SimSensor(hub, "centre")
    x0 = hub.pose()[0]
    base.drive(0.2, 0.0)
    frames = [sensor.read_frame(1.0) for _ in range(8)]
    assert hub.pose()[0] > x0 + 0.2  # about 2 s of simulated driving
    assert [f.t_s for f in frames] == sorted(f.t_s for f in frames)
    assert hub.clock.now() == pytest.approx(hub.env.t_s)


def test_a_collision_is_reported_as_a_bump():
    hub = _hub()
    base, sensor = SimBase(hub), SimSensor(hub, "centre")
    base.drive(0.3, 0.0)  # straight at the tennis ball's side, then the bottle cap
    from drivers.errors import EndOfStream

    with pytest.raises(EndOfStream):
        for _ in range(400):
            sensor.read_frame(1.0)
    assert hub.incident is not None and hub.incident["kind"] in ("collision", "fall")
    assert base.hazards()
