"""Every device and fake takes a ``drivers.clock`` clock: frames are stamped with it, the
Create 2 deadline is measured on it, the fakes pace and stamp with it."""

import time

import pytest

from drivers.clock import ManualClock
from drivers.create2 import protocol as oi
from drivers.create2.device import Create2
from drivers.create2.fake import FakeCreate2
from drivers.tmf8820.device import TMF8820
from drivers.tmf8820.fake import FakeTMF8820


def test_tmf8820_stamps_frames_with_its_clock(real_frames):
    clock = ManualClock(1000.0)
    with (
        FakeTMF8820(real_frames[:3], fps=None) as fake,
        TMF8820(fake.port, clock=clock) as dev,
    ):
        a = dev.read_frame(timeout_s=2.0)
        clock.advance(2.5)
        b = dev.read_frame(timeout_s=2.0)
    assert a.t_s == 1000.0 and b.t_s == 1002.5


def test_a_still_manual_clock_does_not_make_a_read_wait_forever(real_frames):
    from drivers.errors import SensorTimeout

    with FakeTMF8820([], fps=None) as fake, TMF8820(fake.port, clock=ManualClock()) as dev:
        t = time.monotonic()
        with pytest.raises(SensorTimeout):
            dev.read_frame(timeout_s=0.2)
        assert time.monotonic() - t < 2.0


def test_fake_tmf8820_paces_on_its_clock_and_never_moves_it(real_frames):
    from drivers.errors import SensorTimeout

    clock = ManualClock(0.0)
    with FakeTMF8820(real_frames[:5], fps=2.0, clock=clock) as fake, TMF8820(fake.port) as dev:
        dev.read_frame(timeout_s=2.0)  # due at once
        with pytest.raises(SensorTimeout):  # the next is due at 0.5 s of the clock
            dev.read_frame(timeout_s=0.3)
        assert clock.now() == 0.0 and fake.frames_sent == 1
        clock.advance(0.5)
        dev.read_frame(timeout_s=2.0)
        clock.advance(10.0)  # far behind: the one due is sent, then the pace restarts
        got = [dev.read_frame(timeout_s=2.0) for _ in range(2)]
        with pytest.raises(SensorTimeout):
            dev.read_frame(timeout_s=0.3)
        clock.advance(0.5)
        got.append(dev.read_frame(timeout_s=2.0))
    assert len(got) == 3 and fake.frames_sent == 5 and clock.now() == 11.0


def test_create2_deadline_runs_on_the_injected_clock():
    clock = ManualClock(0.0)
    with FakeCreate2(clock=clock) as fake:
        base = Create2(fake.port, deadline_s=0.3, mode_pause_s=0.1, clock=clock)
        assert clock.now() == pytest.approx(0.2)  # the two mode pauses, on the clock
        base.drive(0.1, 0.0)
        assert fake.wait_for(lambda s: s.left_mmps == 100)
        time.sleep(0.45)  # host time past the deadline: the clock stood still, no stop
        assert base.deadline_stops == 0 and fake.state.left_mmps == 100
        clock.advance(0.31)
        assert fake.wait_for(lambda s: s.left_mmps == 0, timeout_s=1.0)  # the real watchdog
        assert base.deadline_stops == 1
        base.close()
        assert fake.wait_for(lambda s: s.mode == "off")
    stamps = [h[0] for h in fake.state.history]
    assert stamps == sorted(stamps) and stamps[-1] == pytest.approx(0.51)
    assert [h[1] for h in fake.state.history][-1] == oi.STOP


def test_fake_tmf8820_pace_does_not_depend_on_when_its_thread_runs(real_frames):
    """The reader may get a frame and advance the clock before the fake's thread runs
    again (a loaded machine): the next frame's due time is fixed by the clock as the frame
    went out, so the same frames come out. Here the thread is held after every send."""
    from drivers.errors import SensorTimeout

    class SlowThread(FakeTMF8820):
        def _send(self, data: bytes) -> bool:
            ok = super()._send(data)
            time.sleep(0.2)  # descheduled after the write
            return ok

    clock = ManualClock(0.0)
    with SlowThread(real_frames[:5], fps=2.0, clock=clock) as fake, TMF8820(fake.port) as dev:
        dev.read_frame(timeout_s=2.0)
        clock.advance(0.5)
        dev.read_frame(timeout_s=2.0)
        clock.advance(10.0)  # before the fake looked at the clock after the last send
        got = [dev.read_frame(timeout_s=2.0) for _ in range(2)]
        with pytest.raises(SensorTimeout):
            dev.read_frame(timeout_s=0.6)
    assert len(got) == 2 and fake.frames_sent == 4
