import time

import pytest

from drivers.base import NullBase, wheel_speeds
from drivers.create2 import protocol as oi
from drivers.create2.device import Create2
from drivers.create2.fake import FakeCreate2
from drivers.errors import DriverError


def test_drive_direct_bytes_are_exact():
    assert oi.drive_direct(-100, 200) == bytes([145, 0x00, 0xC8, 0xFF, 0x9C])
    assert oi.drive_direct(500, -500) == bytes([145, 0xFE, 0x0C, 0x01, 0xF4])
    with pytest.raises(ValueError):
        oi.drive_direct(501, 0)


def test_clamp_keeps_the_turn():
    assert oi.clamp_wheels(0.2, 0.3) == (200, 300)
    assert oi.clamp_wheels(0.6, 1.0) == (300, 500)
    assert oi.clamp_wheels(-1.0, 0.5) == (-500, 250)


def test_kinematics():
    w = wheel_speeds(0.2, 1.0, 0.235)
    assert w.left_mps == pytest.approx(0.0825) and w.right_mps == pytest.approx(0.3175)


def test_open_drive_deadline_and_close_through_a_pty():
    with FakeCreate2() as fake:
        base = Create2(fake.port, deadline_s=0.3, mode_pause_s=0.01)
        assert fake.wait_for(lambda s: s.mode == "safe")
        assert fake.state.left_mmps == 0 and fake.state.right_mmps == 0  # nothing moved yet
        t = time.monotonic()  # before the command: the deadline counts from after it
        base.drive(0.2, 0.5)  # wheels 0.2 -+ 0.5 * 0.235 / 2
        assert fake.wait_for(lambda s: (s.left_mmps, s.right_mmps) == (141, 259))
        assert fake.wait_for(lambda s: s.left_mmps == 0 and s.right_mmps == 0, timeout_s=20.0)
        # not before the deadline (a lower bound holds under any load; how much later is
        # the scheduler's business: tests/drivers/test_clock_injection.py pins it down on
        # a manual clock)
        assert time.monotonic() - t >= 0.3
        assert base.deadline_stops == 1
        base.drive(0.1, 0.0)
        assert fake.wait_for(lambda s: s.left_mmps == 100)
        base.close()
        assert fake.wait_for(lambda s: s.mode == "off")
        ops = [h[1] for h in fake.state.history]
        assert ops[:2] == [oi.START, oi.SAFE] and ops[-2:] == [oi.DRIVE_DIRECT, oi.STOP]
        assert fake.state.history[-2][2] == (0, 0)
        base.close()  # idempotent
        with pytest.raises(DriverError, match="closed"):
            base.drive(0.1, 0.0)


def test_an_exception_inside_the_context_still_stops_the_wheels():
    with FakeCreate2() as fake:
        with pytest.raises(RuntimeError), Create2(fake.port, mode_pause_s=0.01) as base:
            base.drive(0.3, 0.0)
            fake.wait_for(lambda s: s.left_mmps == 300)
            raise RuntimeError("controller crashed")
        assert fake.wait_for(lambda s: s.mode == "off" and s.left_mmps == 0)


def test_null_base_records():
    with NullBase() as b:
        b.drive(0.1, 0.2)
    assert b.commands == [(0.1, 0.2), (0.0, 0.0)]
