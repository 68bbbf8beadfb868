"""The contract tests (tests/drivers/contract.py) on every backend in ``drivers``."""

import dataclasses

import pytest

from drivers.base import NullBase
from drivers.create2.device import Create2
from drivers.create2.fake import FakeCreate2
from drivers.framelog import write_frames
from drivers.replay import ReplaySensor
from drivers.tmf8820.device import TMF8820
from drivers.tmf8820.fake import FakeTMF8820
from tests.drivers.contract import DriveBaseContract, SensorContract


class TestTMF8820Contract(SensorContract):
    @pytest.fixture
    def make(self, real_frames):
        fakes = []

        def _make():
            fake = FakeTMF8820(real_frames[:20], fps=None, loop=True).start()
            fakes.append(fake)
            return TMF8820(fake.port, name="left")

        yield _make
        for fake in fakes:
            fake.stop()


class TestReplaySensorContract(SensorContract):
    @pytest.fixture
    def make(self, real_frames, tmp_path):
        frames = [dataclasses.replace(f, t_s=5.0 + 0.25 * i) for i, f in enumerate(real_frames[:8])]
        write_frames(tmp_path / "c.tmflog", frames)
        return lambda: ReplaySensor(tmp_path / "c.tmflog", name="centre", realtime=False)


class TestCreate2Contract(DriveBaseContract):
    @pytest.fixture
    def make(self):
        fakes = []

        def _make():
            fake = FakeCreate2().start()
            fakes.append(fake)
            base = Create2(fake.port, mode_pause_s=0.0)
            base.fake = fake  # for wheels_stopped
            return base

        yield _make
        for fake in fakes:
            fake.stop()

    def wheels_stopped(self, base):
        return base.fake.wait_for(lambda s: (s.left_mmps, s.right_mmps) == (0, 0))


class TestNullBaseContract(DriveBaseContract):
    @pytest.fixture
    def make(self):
        return NullBase

    def wheels_stopped(self, base):
        return base.commands[-1] == (0.0, 0.0)
