import dataclasses

import pytest

from drivers.clock import ManualClock
from drivers.errors import EndOfStream, FrameLogError, SensorTimeout
from drivers.framelog import write_frames
from drivers.replay import MergedReplay, ReplaySensor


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
    clock = ManualClock(100.0)
    s = ReplaySensor(path, name="s0", realtime=True, speed=2.0, clock=clock)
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


# -- MergedReplay: every sensor, recorded order, recorded times --------------------------
@pytest.fixture
def two_logs(real_frames, tmp_path):
    """Three sensors over two logs, with ties between logs and out-of-file-order times."""
    a = [
        dataclasses.replace(f, sensor=f"s{i % 2}", t_s=20.0 + 0.25 * (i // 2))
        for i, f in enumerate(real_frames[:10])
    ]  # s0 and s1 at the same times
    b = [
        dataclasses.replace(f, sensor="s2", t_s=20.1 + 0.25 * i)
        for i, f in enumerate(real_frames[10:15])
    ]
    b[2] = dataclasses.replace(b[2], t_s=20.25)  # ties with s0/s1 at 20.25
    write_frames(tmp_path / "a.tmflog", a)
    write_frames(tmp_path / "b.tmflog", b)
    return [tmp_path / "a.tmflog", tmp_path / "b.tmflog"], a, b


def test_merged_replay_is_recorded_order_with_recorded_times(two_logs):
    paths, a, b = two_logs
    merged = MergedReplay(paths)
    got = list(merged)
    assert len(merged) == 15 and merged.sensors == ("s0", "s1", "s2") and merged.t0_s == 20.0
    expected = sorted(
        [(f.t_s, 0, k, f) for k, f in enumerate(a)] + [(f.t_s, 1, k, f) for k, f in enumerate(b)],
        key=lambda x: x[:3],
    )
    assert [(g.sensor, g.t_s) for g in got] == [(e[3].sensor, e[3].t_s) for e in expected]
    assert all(g.same_measurement(e[3]) for g, e in zip(got, expected, strict=True))
    at = [g.sensor for g in got if g.t_s == 20.25]
    assert at == ["s0", "s1", "s2"]  # ties: path order, then file order
    assert [(g.sensor, g.t_s) for g in MergedReplay(paths)] == [(g.sensor, g.t_s) for g in got]
    only = MergedReplay(paths, sensors=["s2"])
    assert [g.t_s for g in only] == sorted(f.t_s for f in b)
    with pytest.raises(FrameLogError, match="no frames of sensors"):
        MergedReplay(paths, sensors=["left"])


def test_views_keep_recorded_times_on_one_shared_start(two_logs):
    paths, a, _ = two_logs
    clock = ManualClock(500.0)
    views = MergedReplay(paths).views(realtime=True, clock=clock)
    assert set(views) == {"s0", "s1", "s2"}
    first = views["s2"].read_frame(timeout_s=5.0)  # recorded 20.1: 0.1 s after the shared start
    assert first.t_s == 20.1 and clock.now() == pytest.approx(500.1)
    f0 = views["s0"].read_frame(timeout_s=5.0)  # recorded 20.0: already due
    assert f0.t_s == 20.0 and clock.now() == pytest.approx(500.1)
    rest = {n: list(v) for n, v in views.items()}
    assert [f.t_s for f in rest["s1"]] == [f.t_s for f in a if f.sensor == "s1"]
    assert clock.now() == pytest.approx(500.0 + 21.1 - 20.0)  # the last frame, s2 at 21.1


def test_each_view_is_its_sensors_part_of_the_merged_order(two_logs):
    paths, _, _ = two_logs
    merged = MergedReplay(paths)
    for name, view in merged.views(realtime=False).items():
        mine = [f for f in merged if f.sensor == name]
        got = list(view)
        assert [f.t_s for f in got] == [f.t_s for f in mine]
        assert all(g.same_measurement(m) for g, m in zip(got, mine, strict=True))


def test_standalone_keep_time(log_path):
    path, frames = log_path
    s = ReplaySensor(path, name="s1", realtime=False, keep_time=True)
    assert [f.t_s for f in s] == [f.t_s for f in frames if f.sensor == "s1"]
