"""The calibration drive's speed: it changes as the robot's own speed changes later.

A base pitches when it speeds up or brakes (``robot_app.ramp``), and a sensor looking
down at a bright, even floor sees a pitch of a few hundredths of a degree: on the
simulated white paper the centre sensor flagged 8 of 10 frames while the robot sped up
from rest at the ramp's 0.1 m/s^2 (0.05 deg at the simulator's 0.5 deg per m/s^2), with
either model, the slow calibration's or the cruise one's, both fitted at a steady
speed. A model knows only what its frames showed, so the calibration drive shows it the
robot's own speed changes: around ``speed_mps`` it holds ``(1 - swing) * speed_mps``,
then ``(1 + swing) * speed_mps``, each for ``HOLD_S``, and the commands between them are
ramped at the policy's acceleration (the ``SpeedRamp`` does it), as every later change
of speed is. The mean speed (and the floor covered) stays ``speed_mps``; about a third
of the frames see the base pitched (half nose up, half nose down), the rest level.
``swing: 0`` drives at one speed (as before).

Pure: time is the frames' time, the speed sent is the caller's.
"""

from __future__ import annotations

HOLD_S = 1.0  # each of the two speeds is held this long once reached


class CalibrationSpeed:
    """``target(t_s, sent_mps)``: the speed to command now, given the speed last sent."""

    def __init__(self, speed_mps: float, swing: float) -> None:
        self.low = speed_mps * (1.0 - swing)
        self.high = speed_mps * (1.0 + swing)
        self.swing = swing
        self.speed_mps = speed_mps
        self._to_high = False  # from rest, to the low speed first
        self._since: float | None = None  # when the current target was reached

    def target(self, t_s: float, sent_mps: float) -> float:
        if self.swing <= 0:
            return self.speed_mps
        goal = self.high if self._to_high else self.low
        if abs(sent_mps - goal) > 1e-9:
            return goal
        if self._since is None:
            self._since = t_s
        if t_s - self._since < HOLD_S:
            return goal
        self._to_high, self._since = not self._to_high, None
        return self.high if self._to_high else self.low
