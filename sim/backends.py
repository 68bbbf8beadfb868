"""The simulator behind the drivers' interfaces: one ``RangeSensor`` per mount and a
``DriveBase``, all over one ``SimEnv``.

``SimHub`` owns the environment and the latest command. Reading a frame advances the
world under that command until the frame is due, so a headless run is deterministic and
as fast as the emulator renders; the hub's ``ManualClock`` follows simulated time. A
collision or fall ends the episode: the base then reports it through ``hazards()``, as a
Create 2 reports a bump or a wheel drop, and the sensors raise ``EndOfStream``.
"""

from __future__ import annotations

import dataclasses
from collections import deque

from drivers.base import HAZARDS, DriveBase
from drivers.clock import ManualClock
from drivers.errors import DriverError, EndOfStream, SensorDisconnected, SensorTimeout
from drivers.sensor import RangeSensor, SensorStats
from drivers.tmf8820.frame import Frame
from sim.env import SimEnv


class SimHub:
    """One ``SimEnv`` shared by the sensors and the base of a simulated robot."""

    def __init__(self, env: SimEnv, clock: ManualClock | None = None) -> None:
        self.env = env
        self.clock = clock or ManualClock(env.t_s)
        self.command = (0.0, 0.0)
        self.names = [m.name for m in env.world.sensors]
        self._pending: dict[str, deque[Frame]] = {n: deque() for n in self.names}
        self.incident: dict | None = None
        self.distance_m = 0.0
        self._last_xy = self.pose()[:2]

    def pose(self) -> tuple[float, float, float]:
        s = self.env.robot.state
        return (s.x_m, s.y_m, s.yaw_rad)

    def _step(self) -> None:
        if self.incident is not None:
            raise EndOfStream(f"simulation ended: {self.incident['message']}")
        obs, _reward, terminated, _truncated, info = self.env.step(self.command)
        for name, frame in sorted(obs.items(), key=lambda kv: kv[1].t_s):
            self._pending[name].append(frame)
        self.clock.set(self.env.t_s)
        x, y, _ = self.pose()
        self.distance_m += ((x - self._last_xy[0]) ** 2 + (y - self._last_xy[1]) ** 2) ** 0.5
        self._last_xy = (x, y)
        if terminated:
            incident = dict(info["incident"])
            incident["message"] = info.get("reason") or incident["kind"]
            incident["t_s"] = self.env.t_s
            self.incident = incident

    def next_frame(self) -> Frame:
        """The next frame of any sensor, in simulated-time order."""
        while True:
            due = [(q[0].t_s, i, n) for i, (n, q) in enumerate(self._pending.items()) if q]
            if due:
                return self._pending[min(due)[2]].popleft()
            self._step()

    def read(self, name: str, timeout_s: float) -> Frame:
        """The next frame of one sensor, within ``timeout_s`` of simulated time."""
        deadline = self.env.t_s + timeout_s
        while not self._pending[name]:
            if self.env.t_s >= deadline:
                raise SensorTimeout(f"{name}: no simulated frame within {timeout_s} s")
            self._step()
        return self._pending[name].popleft()


class SimSensor(RangeSensor):
    """One emulated TMF8820 of a ``SimHub`` (frames carry simulated time)."""

    def __init__(self, hub: SimHub, name: str) -> None:
        if name not in hub.names:
            raise DriverError(f"the simulated robot has no sensor {name!r} (it has {hub.names})")
        super().__init__(name)
        self.hub = hub
        self._stats = SensorStats()

    @property
    def stats(self) -> SensorStats:
        return dataclasses.replace(self._stats)

    def _read_frame(self, timeout_s: float) -> Frame:
        frame = self.hub.read(self.name, timeout_s)
        self._stats.frames += 1
        return frame

    def _reconnect(self) -> None:
        if self.closed:
            raise SensorDisconnected(f"{self.name}: sensor is closed")


class SimBase(DriveBase):
    """The simulated robot's wheels: commands go to the hub; incidents are hazards."""

    def __init__(self, hub: SimHub) -> None:
        super().__init__()
        self.hub = hub

    def drive(self, v_mps: float, omega_radps: float) -> None:
        if self._closed:
            raise DriverError("simulated base is closed")
        if not (abs(v_mps) < float("inf") and abs(omega_radps) < float("inf")):
            raise DriverError(f"velocities must be finite, got v={v_mps}, omega={omega_radps}")
        self.hub.command = (float(v_mps), float(omega_radps))

    def _stop_for_close(self) -> None:
        self.hub.command = (0.0, 0.0)

    def hazards(self) -> tuple[str, ...]:
        """The incident as a Create 2 would report it: a collision is a bump, a wheel
        over a drop a wheel drop, the caster over a drop the front cliff sensors."""
        inc = self.hub.incident
        if inc is None:
            return ()
        if inc["kind"] == "collision":
            found = {"bump_left", "bump_right"}
        elif inc.get("contact") == "left_wheel":
            found = {"wheel_drop_left"}
        elif inc.get("contact") == "right_wheel":
            found = {"wheel_drop_right"}
        else:
            found = {"cliff_front_left", "cliff_front_right"}
        return tuple(h for h in HAZARDS if h in found)

    def odometry(self) -> tuple[float, float, float] | None:
        return None
