import dataclasses

import pytest

from drivers.errors import EndOfStream, FrameLogError, SensorTimeout
from drivers.framelog import write_frames
from drivers.replay import ReplaySensor


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t

    def sleep(self, s):
        self.t += s


@pytest.fixture
def log_path(real_frames, tmp_path):
    frames = [
        dataclasses.replace(f, sensor=f"s{i % 2}", t_s=10.0 + 0.25 * i)
        for i, f in enumerate(real_frames[:20])
    ]
    write_frames(tmp_path / "r.tmflog", frames)
    return tmp_path / "r.tmflog", frames


def test_replays_one_sensor_as_fast_as_possible(log_path):
    path, frames = log_path
    with ReplaySensor(path, name="s1", realtime=False) as s:
        got = list(s)
    assert [g.measurement_num for g in got] == [
        f.measurement_num for f in frames if f.sensor == "s1"
    ]
    assert all(g.sensor == "s1" for g in got)


def test_realtime_keeps_the_recorded_spacing(log_path):
    path, _ = log_path
    clock = FakeClock()
    s = ReplaySensor(path, name="s0", realtime=True, speed=2.0, clock=clock, sleep=clock.sleep)
    times = [s.read_frame().t_s for _ in range(4)]
    assert [round(b - a, 6) for a, b in zip(times, times[1:])] == [0.25, 0.25, 0.25]  # 0.5 s / 2
    with pytest.raises(SensorTimeout):
        s.read_frame(timeout_s=0.1)


def test_end_of_log_and_loop(log_path):
    path, _ = log_path
    s = ReplaySensor(path, name="s0", realtime=False)
    for _ in range(10):
        s.read_frame()
    with pytest.raises(EndOfStream):
        s.read_frame()
    looped = ReplaySensor(path, name="s0", realtime=False, loop=True)
    assert len([looped.read_frame() for _ in range(25)]) == 25


def test_unknown_sensor_is_named(log_path):
    path, _ = log_path
    with pytest.raises(FrameLogError, match="no frames of sensor 'left'"):
        ReplaySensor(path, name="left")
