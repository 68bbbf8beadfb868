"""Emulated frames through the real serial stack: a frame source for the fake firmware.

``FirmwareFeed(env, sensor)`` is a callable ``i -> Frame`` that ``FakeTMF8820`` accepts:
each call renders the named sensor at the robot's current pose. So the real driver
(``drivers.tmf8820.TMF8820`` on the pty) reads what the simulator's sensor sees.
"""

from __future__ import annotations

import threading

from drivers.tmf8820.frame import Frame
from sim.env import SimEnv


class FirmwareFeed:
    def __init__(self, env: SimEnv, sensor: str) -> None:
        mounts = {m.name: m for m in env.world.sensors}
        if sensor not in mounts:
            raise KeyError(f"no sensor {sensor!r}; the world has {sorted(mounts)}")
        self.env, self.mount = env, mounts[sensor]
        self._lock = threading.Lock()  # the fake calls from its own thread
        self.sent: list[Frame] = []

    def __call__(self, i: int) -> Frame:
        with self._lock:
            path = self.env.sensor_path(self.mount)  # the frame integrates its motion
            frame = self.env.emulator.render([path], names=[self.mount.name], t_s=self.env.t_s)[0]
            self.sent.append(frame)
            return frame
