"""Create 2 faults the first fakes never made (issue 21): a link that stops taking bytes,
a sensor stream that goes silent, a cable pulled mid-run. Real driver, pty fake, real
bytes. No wall-clock thresholds: a call that must not block runs in a thread that is
given a generous time to return (blocking forever is the bug), and staleness is judged
on a ManualClock."""

from __future__ import annotations

import threading

import pytest

from drivers.clock import ManualClock
from drivers.create2 import protocol as oi
from drivers.create2.device import Create2
from drivers.create2.fake import FakeCreate2
from drivers.errors import DriverError

RETURNS_S = 20.0  # "it returned at all": far beyond any bounded wait the driver makes


def returns(fn, *args):
    """Run ``fn`` in a thread; ``(returned, result or exception)``."""
    out: dict = {}

    def call():
        try:
            out["value"] = fn(*args)
        except BaseException as err:  # handed back to the test
            out["value"] = err

    t = threading.Thread(target=call, daemon=True)
    t.start()
    t.join(RETURNS_S)
    return not t.is_alive(), out.get("value")


def until(predicate, limit_s=RETURNS_S):
    """Poll for a condition another thread brings about (the limit only ends a failing
    test)."""
    pause = threading.Event()
    for _ in range(int(limit_s / 0.005)):
        if predicate():
            return True
        pause.wait(0.005)
    return predicate()


def drives(fake):
    return [args for _, op, args in fake.state.history if op == oi.DRIVE_DIRECT]


def test_a_link_that_stops_reading_raises_on_the_next_write_instead_of_blocking():
    with FakeCreate2() as fake:
        base = Create2(fake.port, mode_pause_s=0.0, close_retry_s=0.0)
        base.drive(0.2, 0.0)
        assert fake.wait_for(lambda s: s.left_mmps == 200)
        fake.stop_reading()
        done, err = returns(base.drive, 0.1, 0.0)
        assert done, "drive() blocked on a link that takes no bytes"
        assert isinstance(err, DriverError) and fake.port in str(err) and "timed out" in str(err)
        with pytest.raises(DriverError, match="timed out"):
            base.check()  # the failure stays visible to the caller
        done, err = returns(base.close)
        assert done and err is None, "close() blocked on a link that takes no bytes"
        assert base.closed


def test_the_watchdog_is_not_held_up_by_a_blocked_write():
    """Before: a write blocked forever holding the command lock; the watchdog could not
    look, nothing was ever zeroed. Now the blocked write gives up, and once the link takes
    bytes again the watchdog's stop gets through."""
    clock = ManualClock()
    with FakeCreate2(clock=clock) as fake:
        base = Create2(fake.port, mode_pause_s=0.0, clock=clock, stream=False)
        base.drive(0.2, 0.0)
        assert fake.wait_for(lambda s: s.left_mmps == 200)
        fake.stop_reading()
        done, err = returns(base.drive, 0.2, 0.0)
        assert done and isinstance(err, DriverError)
        fake.resume_reading()
        clock.advance(base.deadline_s + 0.01)  # no command since: the watchdog stops
        assert fake.wait_for(lambda s: s.left_mmps == 0 and s.right_mmps == 0, 10.0)
        assert drives(fake)[-1] == (0, 0)
        base.close()


def test_close_on_a_failed_link_retries_the_stop_until_the_link_takes_it():
    with FakeCreate2() as fake:
        base = Create2(fake.port, mode_pause_s=0.0, close_retry_s=RETURNS_S)
        base.drive(0.2, 0.0)
        assert fake.wait_for(lambda s: s.left_mmps == 200)
        fake.stop_reading()
        with pytest.raises(DriverError, match="timed out"):
            base.drive(0.1, 0.0)
        closing = threading.Thread(target=base.close, daemon=True)
        closing.start()
        fake.resume_reading()
        assert fake.wait_for(lambda s: s.mode == "off" and s.left_mmps == 0, RETURNS_S)
        closing.join(RETURNS_S)
        assert not closing.is_alive()
        ops = [op for _, op, _ in fake.state.history]
        assert ops[-2:] == [oi.DRIVE_DIRECT, oi.STOP] and drives(fake)[-1] == (0, 0)


def test_a_silent_sensor_stream_is_a_driver_error_naming_the_port():
    clock = ManualClock()
    with FakeCreate2(clock=clock) as fake:
        base = Create2(fake.port, mode_pause_s=0.0, clock=clock, stream_timeout_s=0.5)
        while base.stream_age_s() is None:  # the first frame: one per 15 ms of the clock
            clock.advance(oi.STREAM_PERIOD_S)
            fake.wait_for(lambda s: s.frames_sent > 0, 0.05)
        base.check()  # fresh
        fake.silence_stream()
        n = fake.state.frames_sent
        # every frame sent has been parsed (one in flight would be stamped later)
        assert until(lambda: base.stream_stats.frames == n)
        clock.advance(0.3)
        base.check()  # not yet past the limit (the last frame is at most a step older)
        clock.advance(0.25)
        fake.wait_for(lambda s: False, 0.05)  # a frame would have been due many times
        assert fake.state.frames_sent == n
        with pytest.raises(DriverError, match=rf"{fake.port}: no sensor stream frame for"):
            base.check()
        base.close()
        assert fake.wait_for(lambda s: s.mode == "off" and s.left_mmps == 0)


def test_a_stream_that_never_starts_is_a_driver_error_too():
    clock = ManualClock()
    with FakeCreate2(clock=clock) as fake:
        fake.silence_stream()
        base = Create2(fake.port, mode_pause_s=0.0, clock=clock, stream_timeout_s=0.5)
        base.check()
        clock.advance(0.51)
        with pytest.raises(DriverError, match="no sensor stream frame since it was asked"):
            base.check()
        base.close()


def test_an_unplugged_create2_raises_driver_errors_not_termios_errors():
    with FakeCreate2() as fake:
        base = Create2(fake.port, mode_pause_s=0.0)
        base.drive(0.2, 0.0)
        assert fake.wait_for(lambda s: s.left_mmps == 200)
        fake.unplug()
        failures = []
        for _ in range(50):  # the first writes may still land in the OS buffer
            try:
                base.drive(0.2, 0.0)
            except DriverError as err:
                failures.append(err)
                break
            fake.wait_for(lambda s: False, 0.02)
        assert failures and fake.port in str(failures[0])
        with pytest.raises(DriverError, match=fake.port):
            base.check()
        done, err = returns(base.close)
        assert done and err is None  # close() raises nothing, whatever the port does
