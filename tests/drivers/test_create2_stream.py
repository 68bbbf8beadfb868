"""The Create 2 sensor stream: golden bytes, a resynchronising parser, odometry, and the
device and its fake on a real pty (the robot's byte stream, not a mock)."""

import contextlib
import math
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.base import HAZARDS
from drivers.clock import ManualClock
from drivers.create2 import protocol as oi
from drivers.create2.device import Create2, Odometry
from drivers.create2.fake import FakeCreate2

GOLDEN = bytes([19, 8, 7, 6, 43, 255, 254, 44, 1, 44, 87])  # 7=0b0110, left -2, right 300


def _until(predicate, timeout_s=2.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


# -- pure protocol -------------------------------------------------------------------------
def test_golden_commands_and_frames():
    assert oi.stream_command() == bytes([148, 7, 7, 9, 10, 11, 12, 43, 44])
    assert oi.pause_resume(False) == bytes([150, 0]) and oi.pause_resume(True) == bytes([150, 1])
    assert oi.checksum(bytes([19, 5, 29, 2, 25, 13, 0])) == 163  # the OI spec's example
    assert oi.encode_stream_frame({7: 0b0110, 43: -2, 44: 300}) == GOLDEN
    assert oi.encode_stream_frame({43: 32768}) == oi.encode_stream_frame({43: -32768})  # wraps
    with pytest.raises(ValueError):
        oi.stream_command([29])
    with pytest.raises(ValueError):
        oi.encode_stream_frame({99: 1})


def test_parse_golden_and_hazard_names():
    (packet,) = oi.StreamParser().feed(GOLDEN)
    assert packet.values == {7: 6, 43: -2, 44: 300}
    assert packet.hazards() == ("bump_left", "wheel_drop_right")
    every = {7: 0b1111, 9: 1, 10: 1, 11: 1, 12: 1}
    assert oi.hazards_of(every) == HAZARDS and len(HAZARDS) == 8
    assert oi.hazards_of({7: 0, 9: 0, 43: 5}) == ()


def test_bad_checksum_false_headers_and_split_frames_resynchronise():
    good = [oi.encode_stream_frame({7: i % 16, 43: 19 * i, 44: -i}) for i in range(6)]
    bad = bytearray(good[1])
    bad[-1] ^= 0x55
    stream = b"\x13\x03\x13" + good[0] + bytes(bad) + b"\x13\xff" + b"".join(good[2:])
    stats = oi.StreamStats()
    parser = oi.StreamParser(stats)
    out = []
    for k in range(0, len(stream), 3):  # three bytes at a time: frames split anywhere
        out += parser.feed(stream[k : k + 3])
    assert [p.values for p in out] == [
        oi.StreamParser().feed(g)[0].values for g in good if g != good[1]
    ]
    assert stats.frames == 5 and stats.bad_frames >= 2


@settings(max_examples=200, deadline=None)
@given(
    frames=st.lists(
        st.tuples(st.integers(0, 15), st.integers(-32768, 32767), st.integers(-32768, 32767)),
        min_size=1,
        max_size=8,
    ),
    junk=st.lists(
        st.binary(max_size=12).map(lambda b: b.replace(b"\x13", b"")), min_size=9, max_size=9
    ),
    chunk=st.integers(1, 40),
)
def test_every_frame_between_junk_is_found(frames, junk, chunk):
    encoded = [oi.encode_stream_frame({7: b, 43: left, 44: right}) for b, left, right in frames]
    stream = b"".join(j + e for j, e in zip(junk, encoded)) + junk[-1]
    parser = oi.StreamParser()
    out = []
    for k in range(0, len(stream), chunk):
        out += parser.feed(stream[k : k + chunk])
    assert [(p.values[7], p.values[43], p.values[44]) for p in out] == frames


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=400))
def test_random_bytes_never_raise(data):
    for p in oi.StreamParser().feed(data):
        assert set(p.values) <= set(oi.PACKET_BYTES)


def test_encoder_wrap_and_odometry():
    assert oi.encoder_delta(-32768 + 5, 32767 - 5) == 11
    assert oi.encoder_delta(32767 - 5, -32768 + 5) == -11
    odo = Odometry(0.235)
    odo.update(32000, 32000)
    odo.update(32000 + 1000 - 65536, 32000 + 1000 - 65536)  # both wrapped
    assert odo.pose() == pytest.approx((1000 * oi.M_PER_COUNT, 0.0, 0.0))
    odo = Odometry(0.235)
    odo.update(0, 0)
    n = round(0.5 * 0.235 / oi.M_PER_COUNT)  # turn in place by about 1 rad
    odo.update(-n, n)
    assert odo.yaw_rad == pytest.approx(2 * n * oi.M_PER_COUNT / 0.235) and abs(odo.x_m) < 1e-12
    assert oi.M_PER_COUNT == pytest.approx(math.pi * 0.072 / 508.8)


# -- device and fake on a pty ---------------------------------------------------------------
def test_the_device_asks_for_the_stream_and_reports_hazards():
    with FakeCreate2() as fake, Create2(fake.port, mode_pause_s=0.0, deadline_s=2.0) as base:
        assert fake.wait_for(lambda s: s.streaming and s.stream_ids == oi.STREAM_IDS)
        assert _until(lambda: base.odometry() is not None)
        assert base.hazards() == () and base.stream_age_s() < 1.0
        fake.set_bump(True, False)
        assert _until(lambda: base.hazards() == ("bump_left",))
        fake.set_bump(False, False)
        base.drive(0.1, 0.0)
        assert fake.wait_for(lambda s: s.left_mmps == 100)
        fake.set_cliff(front_right=True)
        assert _until(lambda: base.hazards() == ("cliff_front_right",))
        # the robot's own Safe-mode reaction; the driver only reports
        assert fake.wait_for(lambda s: s.mode == "passive" and s.left_mmps == 0)
        assert fake.state.last_speeds == (100, 100)
        fake.set_cliff()
        fake.set_wheel_drop(False, True)
        assert _until(lambda: base.hazards() == ("wheel_drop_right",))
    assert fake.state.last_speeds == (0, 0)  # close sent a stop
    assert fake.state.commands[-2:] == [(oi.DRIVE_DIRECT, (0, 0)), (oi.STOP, ())]
    assert base.stream_stats.frames >= 4 and base.stream_stats.bad_frames == 0


def _step(fake, clock, dt):
    n = fake.state.frames_sent
    clock.advance(dt)
    assert fake.wait_for(lambda s: s.frames_sent > n)


@contextlib.contextmanager
def _on_a_manual_clock():
    """A fake on a manual clock, a device reading its stream (host-time deadline 2 s)."""
    clock = ManualClock(0.0)
    with (
        FakeCreate2(clock=clock) as fake,
        Create2(fake.port, mode_pause_s=0.0, deadline_s=2.0) as base,
    ):
        assert fake.wait_for(lambda s: s.streaming)
        _step(fake, clock, 0.015)
        assert _until(lambda: base.odometry() is not None)
        yield fake, base, clock


def _drive_for(fake, base, clock, v_mps, omega_radps, steps, dt):
    """Command, step the fake's clock, and return the odometry once every frame is read."""
    for k in range(steps):
        if k % 10 == 0:
            n = len(fake.state.history)
            base.drive(v_mps, omega_radps)  # also keeps the deadline fed
            assert fake.wait_for(lambda s, n=n: len(s.history) > n)
        _step(fake, clock, dt)
    n = fake.state.frames_sent
    assert _until(lambda: base.stream_stats.frames >= n)
    return base.odometry()


def test_odometry_from_the_fakes_encoders_on_a_manual_clock():
    with _on_a_manual_clock() as (fake, base, clock):
        x, y, yaw = _drive_for(fake, base, clock, 0.2, 0.0, 10, 0.1)
        assert fake.state.left_mmps == fake.state.right_mmps == 200
        assert x == pytest.approx(0.2, abs=0.002) and abs(y) < 1e-9 and abs(yaw) < 1e-9
        x2, y2, yaw2 = _drive_for(fake, base, clock, 0.0, 1.0, 10, 0.1)  # wheels -+117.5 mm/s
        assert (fake.state.left_mmps, fake.state.right_mmps) == (-118, 118)
        assert yaw2 == pytest.approx(2 * 0.118 / 0.235, abs=0.01)  # rounded to mm/s
        assert x2 == pytest.approx(x, abs=0.002) and abs(y2) < 0.002


def test_encoders_wrap_over_a_long_drive_and_odometry_follows():
    with _on_a_manual_clock() as (fake, base, clock):
        x, y, _ = _drive_for(fake, base, clock, 0.5, 0.0, 40, 1.0)  # 20 m: counts wrap once
    assert x == pytest.approx(20.0, abs=0.01) and abs(y) < 1e-6


def test_bad_checksums_on_the_wire_are_dropped_and_counted():
    with (
        FakeCreate2(corrupt_every=3) as fake,
        Create2(fake.port, mode_pause_s=0.0, deadline_s=2.0) as base,
    ):
        assert _until(lambda: base.stream_stats.bad_frames >= 3 and base.stream_stats.frames >= 6)
        fake.set_bump(False, True)
        assert _until(lambda: base.hazards() == ("bump_right",))


def test_stream_can_be_off():
    with FakeCreate2() as fake, Create2(fake.port, mode_pause_s=0.0, stream=False) as base:
        assert fake.wait_for(lambda s: s.mode == "safe")
        time.sleep(0.05)
        assert not fake.state.streaming and base.odometry() is None and base.stream_age_s() is None
