"""The TMF8820 device class against a fake firmware on a real pty."""

import threading
import time

import pytest

from drivers.errors import SensorDisconnected, SensorTimeout
from drivers.tmf8820.device import TMF8820
from drivers.tmf8820.fake import FakeTMF8820
from drivers.tmf8820.protocol import encode_frame


def test_every_real_capture_comes_through_the_pty_bit_exact(real_frames):
    with FakeTMF8820(real_frames, fps=None) as fake, TMF8820(fake.port, name="s0") as dev:
        got = [dev.read_frame(timeout_s=2.0) for _ in real_frames]
    for a, b in zip(real_frames, got, strict=True):
        assert a.same_measurement(b)
    assert all(f.sensor == "s0" for f in got)
    assert all(b.t_s >= a.t_s for a, b in zip(got, got[1:]))
    st = dev.stats
    assert st.frames == 159 and st.frames_dropped == 0 and st.bad_lines == 0 and st.info_lines == 3


def test_paced_at_one_megabaud(real_frames):
    # 10.4 kB a frame at 100 kB/s: about 0.1 s each.
    with FakeTMF8820(real_frames[:6], fps=None, baud=1_000_000) as fake, TMF8820(fake.port) as dev:
        t = time.monotonic()
        got = [dev.read_frame(timeout_s=2.0) for _ in range(6)]
        elapsed = time.monotonic() - t
    assert all(a.same_measurement(b) for a, b in zip(real_frames[:6], got, strict=True))
    assert elapsed > 0.4


def test_stall_raises_sensor_timeout_then_frames_resume(real_frames):
    with FakeTMF8820(real_frames, fps=20, loop=True) as fake, TMF8820(fake.port) as dev:
        dev.read_frame()
        fake.stall(None)  # until resume(): how long the reads below take does not matter
        with pytest.raises(SensorTimeout, match="no complete frame"):
            while True:  # the frames in flight, then the timeout
                dev.read_frame(timeout_s=0.3)
        fake.resume()
        assert dev.read_frame(timeout_s=20.0).histograms.shape == (9, 128)


def test_unplug_raises_disconnected_within_the_timeout_and_reconnect_reports(real_frames):
    with FakeTMF8820(real_frames, fps=20, loop=True) as fake, TMF8820(fake.port) as dev:
        dev.read_frame()
        fake.unplug()
        with pytest.raises(SensorDisconnected):
            for _ in range(100):  # the frames in flight, then the disconnect (not timeouts)
                dev.read_frame(timeout_s=0.5)
        with pytest.raises(SensorDisconnected):
            dev.read_frame()
        with pytest.raises(SensorDisconnected, match="cannot open"):
            dev.reconnect()  # the pty is gone for good


def test_a_reconnect_after_the_unplug_never_opens_the_next_fake_given_the_same_pty(real_frames):
    """The kernel gives a closed pty's number to the next one opened; the port is a link of
    that device alone (like udev's by-id link), so the old reader's reopen fails instead of
    reading the new fake's bytes."""
    first = FakeTMF8820(real_frames, fps=20, loop=True).start()
    dev = TMF8820(first.port)
    dev.read_frame()
    first.stop()
    with pytest.raises(SensorDisconnected):  # the reader lets go of the pty: its number is free
        for _ in range(100):
            dev.read_frame(timeout_s=0.5)
    with FakeTMF8820(real_frames, fps=20, loop=True) as second:
        assert second.port != first.port
        with pytest.raises(SensorDisconnected, match="cannot open"):
            dev.reconnect()
        with TMF8820(second.port) as other:  # the new fake's own reader is alone on it
            other.read_frame()
    dev.close()


def test_garbage_drops_the_frame_counts_it_and_the_next_frame_arrives(real_frames):
    with FakeTMF8820(real_frames, fps=None, loop=True) as fake, TMF8820(fake.port) as dev:
        first = dev.read_frame()
        partial = "\n".join(encode_frame(real_frames[7])[:10]).encode()
        fake.inject(partial + b"\xff\xfe#Raw,65,3,1,2\n\x00garbage without end" * 3 + b"\n")
        got = [dev.read_frame(timeout_s=2.0) for _ in range(5)]
    assert all(g.histograms.shape == (9, 128) for g in got)
    assert dev.stats.bad_lines >= 1 and dev.stats.frames_dropped >= 1
    assert first.measurement_num != got[-1].measurement_num


def test_fault_knobs_drop_frames_but_never_corrupt_them(real_frames):
    by_num = {}
    for f in real_frames:
        by_num.setdefault(f.measurement_num, []).append(f)
    with (
        FakeTMF8820(
            real_frames,
            fps=None,
            garbage_rate=0.01,
            truncate_rate=0.01,
            drop_subpacket_rate=0.1,
            seed=3,
        ) as fake,
        TMF8820(fake.port) as dev,
    ):
        got = []
        try:
            while True:
                got.append(dev.read_frame(timeout_s=0.5))
        except SensorTimeout:
            pass
    assert 60 < len(got) < 159
    assert dev.stats.frames_dropped >= sum(fake.faults.values()) // 3
    for g in got:
        assert any(g.same_measurement(f) for f in by_num[g.measurement_num])


def test_three_sensors_at_full_rate_drop_nothing(real_frames):
    # Each fake sends as fast as its reader takes frames; three threads read at once.
    n = 150
    fakes = [FakeTMF8820(real_frames, fps=None, loop=True, seed=i).start() for i in range(3)]
    devs = [TMF8820(f.port, name=f"s{i}") for i, f in enumerate(fakes)]
    counts = [0, 0, 0]
    errors = []

    def read(i):
        try:
            for k in range(n):
                frame = devs[i].read_frame(timeout_s=2.0)
                assert frame.same_measurement(real_frames[k % len(real_frames)])
                counts[i] += 1
        except Exception as err:  # reported below
            errors.append(err)

    threads = [threading.Thread(target=read, args=(i,)) for i in range(3)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=60)
    for d, f in zip(devs, fakes, strict=True):
        d.close()
        f.stop()
    assert not errors, errors
    assert counts == [n, n, n]
    assert all(d.stats.frames_dropped == 0 and d.stats.bad_lines == 0 for d in devs)
    # the rate (far above the real 2-4 frames/s per sensor) is a benchmark's figure, not
    # a threshold here: under load it says nothing about correctness


def test_bad_port_is_a_clear_error():
    with pytest.raises(SensorDisconnected, match="cannot open /dev/does-not-exist"):
        TMF8820("/dev/does-not-exist")


def test_close_is_idempotent(real_frames):
    with FakeTMF8820(real_frames[:1], fps=None) as fake:
        dev = TMF8820(fake.port)
        dev.close()
        dev.close()
        with pytest.raises(SensorDisconnected, match="closed"):
            dev.read_frame()


class _CountingPoll:
    def __init__(self, poller):
        self.poller, self.calls = poller, 0

    def poll(self, timeout_ms):
        self.calls += 1
        return self.poller.poll(timeout_ms)


def test_an_idle_port_is_waited_on_not_polled_and_the_timeout_is_honoured(real_frames):
    with FakeTMF8820(real_frames, fps=20, loop=True) as fake, TMF8820(fake.port) as dev:
        dev.read_frame(timeout_s=2.0)
        assert dev._poller is not None  # a pty is a POSIX port: waited on with poll()
        fake.stall(5.0)
        time.sleep(0.2)  # let the frame in flight arrive
        while True:
            try:
                dev.read_frame(timeout_s=0.05)
            except SensorTimeout:
                break
        counting = dev._poller = _CountingPoll(dev._poller)
        t = time.monotonic()
        with pytest.raises(SensorTimeout):
            dev.read_frame(timeout_s=0.4)
        assert time.monotonic() - t >= 0.4
        assert counting.calls <= 2  # one wait for the whole timeout (not one per 0.1 s)


def test_a_frame_in_many_small_chunks_is_taken_chunk_by_chunk_with_its_arrival_time(
    real_frames,
):
    with FakeTMF8820(real_frames[:3], fps=None, baud=1_000_000) as fake, TMF8820(fake.port) as dev:
        counting = dev._poller = _CountingPoll(dev._poller)
        got = [dev.read_frame(timeout_s=2.0) for _ in range(3)]
        done = time.monotonic()
    assert all(a.same_measurement(b) for a, b in zip(real_frames[:3], got, strict=True))
    assert counting.calls >= 3 * 10  # ~10 kB a frame in 512-byte writes
    assert 0 <= done - got[-1].t_s < 0.5
