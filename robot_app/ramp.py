"""The forward speed changes gently, except for a stop: a velocity ramp on the commands.

A base pitches when it speeds up or brakes (its tyres and suspension give: nose up when
speeding up, down when braking), and a sensor looking down at the floor sees the floor
move. A model calibrated at a steady speed calls a hard start a deviation, the robot then
slows for it, braking pitches the base again, and one false block becomes several (seen
on the simulated dark floor: 7 false avoidances in 4 minutes, 0 with the mount's
acceleration pitch off). On a floor as even as the simulated solid carpet the model is
tight enough that 0.25 m/s^2 (0.125 deg of pitch at the simulator's 0.5 deg per m/s^2)
still made 20 false avoidances in 2 minutes (seed 0; 0 with that pitch off); 0.1 m/s^2
(the default: 2 s from rest to the 0.2 m/s cruise) made none there or on the dark floor.
So the commanded forward speed moves toward what the policy
asks by at most ``accel_mps2`` per second, both ways (Nav2's velocity smoother does the
same), with one exception: a command to stand (``v = 0``: a stop, an in-place turn, a
fault, a stale sensor) is passed at once. Safety is not weakened: the stop distance the
cruise speed is bounded by (``policy.max_cruise_mps``) assumes a stop at the base's own
deceleration, and stops are not ramped; a reversal (backing off) starts from standstill.

Pure and replayable: time is the commands' time, and the state is the last speed sent.
"""

from __future__ import annotations

import dataclasses
import math

from robot_app.records import Command


class SpeedRamp:
    """``apply(cmd, t_s)`` returns ``cmd`` with its forward speed ramped from the last
    one sent. ``accel_mps2 <= 0`` turns the ramp off."""

    def __init__(self, accel_mps2: float) -> None:
        self.accel_mps2 = float(accel_mps2)
        self.v_mps = 0.0
        self.t_s: float | None = None

    def apply(self, cmd: Command, t_s: float) -> Command:
        dt = 0.0 if self.t_s is None else max(0.0, float(t_s) - self.t_s)
        self.t_s = float(t_s)
        target = float(cmd.v_mps)
        if self.accel_mps2 <= 0 or target == 0.0 or not math.isfinite(target):
            self.v_mps = target if math.isfinite(target) else 0.0
            return cmd
        sign = 1.0 if target > 0 else -1.0
        now = abs(self.v_mps) if self.v_mps * target > 0 else 0.0  # reversing: from rest
        step = self.accel_mps2 * dt
        speed = min(max(abs(target), now - step), now + step)
        self.v_mps = sign * speed
        if speed == abs(target):
            return cmd
        return dataclasses.replace(cmd, v_mps=self.v_mps)
