"""``ReplaySensor``: a frame log played back as if it were the hardware.

Same interface as ``TMF8820``. ``realtime=True`` keeps the recorded spacing between frames
(scaled by ``speed``) on the host's monotonic clock; ``realtime=False`` hands frames out as
fast as they are asked for. A frame's ``t_s`` is re-stamped with the replay clock, so the
runner sees the same kind of times as from hardware. At the end of the log
``read_frame`` raises ``EndOfStream`` (iteration simply ends) unless ``loop``.
"""

from __future__ import annotations

import dataclasses
import time

from drivers.errors import EndOfStream, FrameLogError, SensorTimeout
from drivers.framelog import FrameLogReader
from drivers.sensor import RangeSensor, SensorStats
from drivers.tmf8820.frame import Frame


class ReplaySensor(RangeSensor):
    def __init__(
        self,
        path,
        *,
        name: str | None = None,
        source_sensor: str | None = None,
        realtime: bool = True,
        speed: float = 1.0,
        loop: bool = False,
        clock=time.monotonic,
        sleep=time.sleep,
    ) -> None:
        reader = FrameLogReader(path)
        frames = reader.read_all()
        wanted = source_sensor if source_sensor is not None else name
        if wanted is not None and any(f.sensor == wanted for f in frames):
            frames = [f for f in frames if f.sensor == wanted]
        elif wanted is not None and len({f.sensor for f in frames}) > 1:
            names = sorted({f.sensor for f in frames})
            raise FrameLogError(f"{path}: no frames of sensor {wanted!r} (it holds {names})")
        if not frames:
            raise FrameLogError(f"{path}: holds no frames")
        super().__init__(name or frames[0].sensor)
        if not speed > 0:
            raise FrameLogError(f"replay speed must be > 0, got {speed}")
        self._frames = frames
        self.torn_tail = reader.torn_tail
        self.realtime, self.speed, self.loop = realtime, speed, loop
        self._clock, self._sleep = clock, sleep
        self._i = 0
        self._t0_host: float | None = None
        self._t0_log = frames[0].t_s
        self._lap_offset = 0.0
        self._stats = SensorStats()

    @property
    def stats(self) -> SensorStats:
        return dataclasses.replace(self._stats)

    def __len__(self) -> int:
        return len(self._frames)

    def _read_frame(self, timeout_s: float) -> Frame:
        if self._i >= len(self._frames):
            if not self.loop:
                raise EndOfStream(f"{self.name}: end of the replayed log")
            self._lap_offset += self._frames[-1].t_s - self._t0_log + self._mean_period()
            self._i = 0
        frame = self._frames[self._i]
        now = self._clock()
        if self._t0_host is None:
            self._t0_host = now
        if self.realtime:
            due = self._t0_host + (frame.t_s - self._t0_log + self._lap_offset) / self.speed
            wait = due - now
            if wait > timeout_s:
                self._sleep(timeout_s)
                raise SensorTimeout(f"{self.name}: next replayed frame is {wait:.2f} s away")
            if wait > 0:
                self._sleep(wait)
        self._i += 1
        self._stats.frames += 1
        return dataclasses.replace(frame, sensor=self.name, t_s=self._clock())

    def _reconnect(self) -> None:
        """A log cannot vanish once read: reconnecting carries on where it was."""
        self._stats.reconnects += 1

    def _mean_period(self) -> float:
        if len(self._frames) < 2:
            return 0.25
        return (self._frames[-1].t_s - self._t0_log) / (len(self._frames) - 1)
