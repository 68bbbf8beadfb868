"""The calibration drive's heading: it weaves, so the models see more of the floor than
one line of it.

A floor's look changes from place to place (wood's planks, tile's grout, a carpet's
pattern), and a side sensor looking 30 deg off the drive sees the same stripe of it
for the whole of a straight drive. On simulated wood (planks of 12 cm along the drive)
models fitted on a straight 0.56 m drive flagged 80-98 % of a side sensor's still
frames at random places on the same floor, and none on the line they were fitted on
(``tests/benchmarks/bench_floor_cover.py``). Weaving, the sensors' views sweep sideways
by ``range * sin(amplitude)`` (25 cm at 0.5 m and the default 30 deg), wider than a
plank, and look across the floor at more angles. The price: a wider area must be clear
at the start, and the models get wider, so small things are seen later (README, "The
calibration drive weaves").

The heading follows ``weave_deg * sin(2 pi s / WAVELENGTH_M)`` of the distance ``s``
driven (so a stop during calibration does not turn it), with a proportional pull back
onto the curve. Distance is the commands integrated: those the core sends in answer to
frames (``Core.on_frame``; a replay gives the same ones), each held until the next but
for at most ``MAX_GAP_S`` (a Create 2 stops by itself when no command comes for 0.3 s;
an assumption for other bases), and replaced by the runner's zero command when it held
the robot (``Core.held``). The heading pulled on is the measured one where the core has
a pose (``turn``'s ``heading``), else the same commands integrated. Mean heading: that
of the start.
``weave_deg: 0`` drives straight (as before).

The weave is guarded (``robot_app.core``): it begins only once every sensor has
``GUARD_FRAMES`` frames of the straight start (``begin``), from which each sensor's floor
geometry is taken (``robot_app.floor_change``); a frame taken while weaving that is not a
plane where that floor is (a wall or an object coming into the wider view, an edge, the
floor ending) is left out, and the drive goes on straight (``stop``: pulled back onto the
start's heading; the frames on the way back, until within ``BACK_RAD`` of it, are left
out too). A return that only ends elsewhere than the floor's (nearer or farther) is
left out, and stops the weave when the sensor's next frame shows it again: textured
floors give one such frame now and then (``FloorGeometry.ends_only``); one that starts
nearer or is missing stops it at once. A wider view than the straight
drive's must not put into the models what the straight drive would not have.
"""

from __future__ import annotations

import math

WAVELENGTH_M = 0.3  # one left-right-left cycle of the drive
GAIN_PER_S = 2.0  # pull back onto the curve (a heading error of 0.1 rad: 0.2 rad/s)
MAX_RADPS = 1.0  # bounds the turn rate (blur within a 0.23 s frame: ~13 deg at most)
MAX_GAP_S = 0.3  # a command counts for at most this long (the Create 2's own deadline)
GUARD_FRAMES = 8  # straight frames per sensor before the weave begins (the guard's floor)
BACK_RAD = math.radians(2.0)  # once stopped: frames count again within this of the start


class CalibrationWeave:
    """``note(v, omega, t_s)`` each command sent (``replace_last`` when the one just
    noted was not what the base got); ``turn(v_mps)``: the turn rate to command with
    forward speed ``v_mps`` now."""

    def __init__(self, weave_deg: float) -> None:
        self._asked = math.radians(weave_deg)
        self.wanted = self._asked > 0
        self.amp = 0.0  # the amplitude now: 0 until ``begin``, and after ``stop``
        self.stopped = False
        self.s_m = 0.0  # distance driven (commanded)
        self._s0 = 0.0  # where the weave began
        self.heading = 0.0  # heading turned (commanded), relative to the start
        self._last: tuple[float, float, float] | None = None  # v, omega, t of the last sent

    @property
    def weaving(self) -> bool:
        return self.amp > 0

    def begin(self) -> None:
        """Start weaving from here (the straight start is behind)."""
        if self.wanted and not self.stopped and not self.weaving:
            self.amp, self._s0 = self._asked, self.s_m

    def stop(self) -> None:
        """Weave no more: back onto the start's heading, then straight."""
        self.amp, self.stopped = 0.0, True

    def note(self, v_mps: float, omega_radps: float, t_s: float) -> None:
        if not self.wanted:  # straight: nothing to follow (every frame's command passes here)
            return
        t_s = float(t_s)
        if self._last is not None:
            v, w, t0 = self._last
            dt = min(max(0.0, t_s - t0), MAX_GAP_S)
            self.s_m += abs(v) * dt
            self.heading += w * dt
            t_s = max(t_s, t0)  # a time that went back: the next gap counts from the later
        self._last = (float(v_mps), float(omega_radps), t_s)

    def replace_last(self, v_mps: float, omega_radps: float) -> None:
        """The command last noted was replaced by this one (the runner held the robot)."""
        if self._last is not None:
            self._last = (float(v_mps), float(omega_radps), self._last[2])

    def turn(self, v_mps: float, heading: float | None = None) -> float:
        """``heading``: the heading turned since the start as measured (a pose: the
        simulator's, odometry), if there is one; else the commands' (``self.heading``).
        The base follows a turn command late (its angular acceleration), so the commands'
        heading can end a few degrees off the true one."""
        if not self.wanted:
            return 0.0
        k = 2.0 * math.pi / WAVELENGTH_M
        s = self.s_m - self._s0
        goal = self.amp * math.sin(k * s)  # 0 before the weave begins and once it stopped
        slope = self.amp * k * math.cos(k * s)  # d(heading)/ds
        now = self.heading if heading is None else heading
        w = v_mps * slope + GAIN_PER_S * (goal - now) * (1.0 if v_mps > 0 else 0.0)
        return max(-MAX_RADPS, min(MAX_RADPS, w))
