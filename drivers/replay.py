"""Replay of frame logs: ``ReplaySensor`` (one sensor, like hardware) and
``MergedReplay`` (every sensor of one or more logs, in recorded-time order).

A log's frames carry the ``t_s`` they were recorded with. ``MergedReplay`` hands them out
in that order with their recorded times, so a runner fed from it sees exactly what it saw
when recording, and its decisions can be reproduced. ``ReplaySensor`` plays one sensor's
frames through the ``RangeSensor`` interface; with ``keep_time=True`` frames keep their
recorded ``t_s``, otherwise (the default, as before) they are re-stamped with the replay
clock like frames from hardware. Pacing (``realtime``) is separate from stamping: it
keeps the recorded spacing, scaled by ``speed``, on ``clock`` (``drivers.clock``).
"""

from __future__ import annotations

import dataclasses
import os
import threading
from collections.abc import Iterable, Iterator, Sequence

from drivers.clock import Clock, MonotonicClock
from drivers.errors import EndOfStream, FrameLogError, SensorTimeout
from drivers.framelog import FrameLogReader
from drivers.sensor import RangeSensor, SensorStats
from drivers.tmf8820.frame import Frame


class _Timeline:
    """The shared start of a replay: recorded ``t0_s`` is played at the clock time of the
    first read of any sensor on this timeline."""

    def __init__(self, t0_s: float, speed: float, clock: Clock) -> None:
        if not (isinstance(speed, int | float) and speed > 0 and speed < float("inf")):
            raise FrameLogError(f"replay speed must be a finite number > 0, got {speed!r}")
        self.t0_s, self.speed, self.clock = t0_s, float(speed), clock
        self._start: float | None = None
        self._lock = threading.Lock()

    def due(self, t_s: float) -> float:
        """Clock time at which a frame recorded at ``t_s`` is due."""
        with self._lock:
            if self._start is None:
                self._start = self.clock.now()
            return self._start + (t_s - self.t0_s) / self.speed


class ReplaySensor(RangeSensor):
    """One sensor of a frame log, played back through the ``RangeSensor`` interface.

    ``name`` picks the sensor (and names the frames; ``source_sensor`` picks another
    recorded name to play under ``name``); a log of one sensor needs neither.
    ``realtime=True`` keeps the recorded spacing (divided by ``speed``) on ``clock``
    (default the host's monotonic clock; a ``ManualClock`` makes the waits instant),
    ``realtime=False`` hands frames out as fast as they are asked for. ``keep_time=True``
    keeps each frame's recorded ``t_s``; otherwise it is re-stamped with ``clock.now()``.
    At the end ``read_frame`` raises ``EndOfStream`` (iteration simply ends) unless
    ``loop`` (which plays the log again, later by one log length plus a mean period).
    ``torn_tail`` tells whether the log ended in a torn record. ``reconnect`` carries on.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        name: str | None = None,
        source_sensor: str | None = None,
        realtime: bool = True,
        speed: float = 1.0,
        loop: bool = False,
        keep_time: bool = False,
        clock: Clock | None = None,
    ) -> None:
        reader = FrameLogReader(path)
        frames = _pick(
            reader.read_all(), source_sensor if source_sensor is not None else name, path
        )
        clock = clock if clock is not None else MonotonicClock()
        self._setup(frames, name or frames[0].sensor, realtime, loop, keep_time)
        self.torn_tail = reader.torn_tail
        self._timeline = _Timeline(frames[0].t_s, speed, clock)

    @classmethod
    def _view(
        cls, frames: Sequence[Frame], name: str, timeline: _Timeline, realtime: bool
    ) -> ReplaySensor:
        self = cls.__new__(cls)
        self._setup(list(frames), name, realtime, False, True)
        self.torn_tail = False
        self._timeline = timeline
        return self

    def _setup(
        self, frames: list[Frame], name: str, realtime: bool, loop: bool, keep_time: bool
    ) -> None:
        RangeSensor.__init__(self, name)
        self._frames = frames
        self.realtime, self.loop, self.keep_time = realtime, loop, keep_time
        self._i = 0
        self._lap_offset = 0.0
        self._stats = SensorStats()

    @property
    def speed(self) -> float:
        return self._timeline.speed

    @property
    def stats(self) -> SensorStats:
        return dataclasses.replace(self._stats)

    def __len__(self) -> int:
        return len(self._frames)

    def _read_frame(self, timeout_s: float) -> Frame:
        if self._i >= len(self._frames):
            if not self.loop:
                raise EndOfStream(f"{self.name}: end of the replayed log")
            self._lap_offset += self._frames[-1].t_s - self._frames[0].t_s + self._mean_period()
            self._i = 0
        frame = self._frames[self._i]
        t_s = frame.t_s + self._lap_offset
        clock = self._timeline.clock
        due = self._timeline.due(t_s)
        if self.realtime:
            wait = due - clock.now()
            if wait > timeout_s:
                clock.sleep(timeout_s)
                raise SensorTimeout(f"{self.name}: next replayed frame is {wait:.2f} s away")
            if wait > 0:
                clock.sleep(wait)
        self._i += 1
        self._stats.frames += 1
        return dataclasses.replace(
            frame, sensor=self.name, t_s=t_s if self.keep_time else clock.now()
        )

    def _reconnect(self) -> None:
        """A log cannot vanish once read: reconnecting carries on where it was."""
        self._stats.reconnects += 1

    def _mean_period(self) -> float:
        if len(self._frames) < 2:
            return 0.25
        return (self._frames[-1].t_s - self._frames[0].t_s) / (len(self._frames) - 1)


def _pick(frames: list[Frame], wanted: str | None, path) -> list[Frame]:
    if wanted is not None and any(f.sensor == wanted for f in frames):
        frames = [f for f in frames if f.sensor == wanted]
    elif wanted is not None and len({f.sensor for f in frames}) > 1:
        names = sorted({f.sensor for f in frames})
        raise FrameLogError(f"{path}: no frames of sensor {wanted!r} (it holds {names})")
    if not frames:
        raise FrameLogError(f"{path}: holds no frames")
    return frames


class MergedReplay:
    """Every frame of one or more logs in recorded-time order, with recorded ``t_s``.

    ``paths``: one log or several (a session split over files, or one file per sensor).
    Frames are ordered by ``t_s``; equal times keep the order of ``paths`` and, within a
    log, of the file (a stable sort), so the order is the same on every run. ``sensors``
    limits the replay to those names. Iterating yields the ``Frame`` records themselves;
    a runner that keeps a ``ManualClock`` sets it to each frame's ``t_s``.

    ``views()`` gives one ``ReplaySensor`` per sensor (``keep_time=True``) on one shared
    timeline: every view's frames keep their recorded ``t_s``, and with ``realtime`` the
    recorded start ``t0_s`` is played at the first read of any view.
    """

    def __init__(
        self,
        paths: str | os.PathLike | Iterable[str | os.PathLike],
        *,
        sensors: Iterable[str] | None = None,
    ) -> None:
        if isinstance(paths, str | os.PathLike):
            paths = [paths]
        self.paths = tuple(paths)
        if not self.paths:
            raise FrameLogError("MergedReplay needs at least one frame log")
        frames: list[Frame] = []
        self.torn_tails: dict[str, bool] = {}
        for p in self.paths:
            reader = FrameLogReader(p)
            frames.extend(reader.read_all())
            self.torn_tails[str(p)] = reader.torn_tail
        if sensors is not None:
            wanted = set(sensors)
            missing = wanted - {f.sensor for f in frames}
            if missing:
                raise FrameLogError(f"{list(self.paths)}: no frames of sensors {sorted(missing)}")
            frames = [f for f in frames if f.sensor in wanted]
        if not frames:
            raise FrameLogError(f"{list(self.paths)}: hold no frames")
        frames.sort(key=lambda f: f.t_s)  # stable: ties keep path and file order
        self.frames: tuple[Frame, ...] = tuple(frames)
        self.t0_s = frames[0].t_s
        self.sensors: tuple[str, ...] = tuple(dict.fromkeys(f.sensor for f in frames))

    def __iter__(self) -> Iterator[Frame]:
        return iter(self.frames)

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def duration_s(self) -> float:
        return self.frames[-1].t_s - self.t0_s

    def views(
        self, *, realtime: bool = False, speed: float = 1.0, clock: Clock | None = None
    ) -> dict[str, ReplaySensor]:
        """One ``ReplaySensor`` per sensor, keeping recorded times, on one timeline."""
        timeline = _Timeline(self.t0_s, speed, clock if clock is not None else MonotonicClock())
        return {
            name: ReplaySensor._view(
                [f for f in self.frames if f.sensor == name], name, timeline, realtime
            )
            for name in self.sensors
        }
