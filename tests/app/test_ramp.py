"""The velocity ramp: forward speed changes at most ``accel_mps2`` per second, both ways,
except that a command to stand passes at once and a reversal starts from rest."""

from __future__ import annotations

import numpy as np
import pytest

from robot_app.ramp import SpeedRamp
from robot_app.records import Command


def drive(v, state="driving"):
    return Command(v, 0.0, state, "test")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_no_step_exceeds_the_acceleration_and_stops_are_at_once(seed):
    rng = np.random.default_rng(seed)
    ramp = SpeedRamp(0.25)
    t, last = 0.0, 0.0
    for _ in range(400):
        dt = rng.uniform(0.01, 0.3)
        t += dt
        want = float(rng.choice([0.0, 0.05, 0.2, -0.1]))
        got = ramp.apply(drive(want), t).v_mps
        if want == 0.0:
            assert got == 0.0  # a stop is never ramped
        else:
            assert got * want >= 0  # never the wrong way (0 at the first command: no time yet)
            base = abs(last) if last * want > 0 else 0.0  # reversing: from rest
            lo, hi = sorted((base, abs(want)))
            assert lo - 1e-12 <= abs(got) <= hi + 1e-12  # from where it was toward the ask
            assert abs(abs(got) - base) <= 0.25 * dt + 1e-9
        last = got


def test_it_reaches_the_asked_speed_and_passes_the_command_through():
    ramp = SpeedRamp(0.25)
    speeds = [ramp.apply(drive(0.2), 0.1 * i).v_mps for i in range(20)]
    assert speeds[0] == 0.0 and speeds[1] == pytest.approx(0.025, abs=1e-12)
    assert speeds[-1] == 0.2
    cmd = drive(0.2)
    assert ramp.apply(cmd, 2.1) is cmd  # at speed: the command itself


def test_off_when_the_acceleration_is_zero():
    ramp = SpeedRamp(0.0)
    assert ramp.apply(drive(0.3), 0.0).v_mps == 0.3
