"""The runner: the one loop for the robot, the simulator and replay.

It is the only place that knows about time, threads and I/O. It takes frames from a
``FrameSource`` (hardware reader threads, the simulator, a recorded log), feeds the pure
``Core``, sends each command to the drive base, hands everything to the sinks (the
session log, the rerun view) and owns the shutdown: on SIGINT, SIGTERM or any exception
the motors are stopped first and the logs closed second.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

from drivers.base import DriveBase
from drivers.clock import Clock
from drivers.errors import (
    BaseSensorsSilent,
    DriverError,
    EndOfStream,
    SensorDisconnected,
    SensorTimeout,
)
from drivers.sensor import RangeSensor
from drivers.tmf8820.frame import Frame
from robot_app.core import Core
from robot_app.records import Command, Decision, Event

log = logging.getLogger(__name__)

LATENCY_WINDOW = 20_000  # frames kept for the latency figures (~30 min at 12 frames/s)
# How far past the first staleness deadline the runner wakes to tick (Core.tick judges
# staleness strictly after the limit, and a wakeup right at it would find nothing yet).
TICK_SLACK_S = 0.002
# Sink calls a sink may lack (the session log has none of them): ``local_map(t_s, read)``,
# the policy's local map, ``read()`` giving ``LocalMap.in_robot_frame``'s arrays.
OPTIONAL_SINK_CALLS = ("local_map",)
# How long the robot waits, stopped, for a drive base's silent sensor stream (bumpers,
# cliff sensors) to come back before the run ends as a hardware error.
BASE_SILENT_WAIT_S = 5.0
BASE_HELD = "the drive base's bumper and cliff sensors are silent: held stopped"


class Shutdown(BaseException):
    """Raised in the main thread by SIGTERM."""


@dataclass(frozen=True)
class SensorNotice:
    """A reader thread's word about its sensor: ``down`` (disconnected) or ``up``."""

    sensor: str
    kind: str  # "down" | "up"
    t_s: float
    message: str = ""
    after_seq: int | None = None  # replay: apply after this frame


# -- frame sources ---------------------------------------------------------------------
class FrameSource:
    """Frames (and notices) in processing order. ``next`` returns None on timeout and
    raises ``EndOfStream`` at the end."""

    def next(self, timeout_s: float) -> Frame | SensorNotice | None:
        raise NotImplementedError

    def close(self) -> None:
        pass


class SimSource(FrameSource):
    """Frames of a ``SimHub``: each read advances the simulated world."""

    def __init__(self, hub) -> None:
        self.hub = hub

    def next(self, timeout_s: float) -> Frame:
        return self.hub.next_frame()


class ReplaySource(FrameSource):
    """A recorded session's frames in recorded order, with its recorded notices."""

    def __init__(self, frames: Iterable[Frame], notices: Iterable[SensorNotice] = ()) -> None:
        self._frames: Iterator[Frame] = iter(frames)
        self._notices = sorted(notices, key=lambda n: -1 if n.after_seq is None else n.after_seq)
        self._seq = -1  # sequence number of the last frame handed out

    def next(self, timeout_s: float) -> Frame | SensorNotice:
        if self._notices and (
            self._notices[0].after_seq is None or self._notices[0].after_seq <= self._seq
        ):
            return self._notices.pop(0)
        try:
            frame = next(self._frames)
        except StopIteration:
            raise EndOfStream("end of the recorded session") from None
        self._seq += 1
        return frame


DROP_REASONS = {
    "repeated": "the sensor repeated its last frame (same result number, systick, counts)",
    "superseded": "a newer frame of the sensor came before the loop took this one",
    "too old": "older than sensor_timeout_s by the host's clock when the loop took it",
    "piled up while fitting": "came while the models were fitted",
    "garbled": "lost to bad or missing lines on the serial link (the parser's count)",
}
"""Why a frame of a hardware sensor never reached the core (``ThreadedSource.drops``)."""

_INFO_NOTICES = ("repeating", "fresh")  # a sensor's word about its frames, not its link


class ThreadedSource(FrameSource):
    """One reader thread per hardware sensor (like python-can's Notifier): a slow port
    never delays the others. A disconnected sensor is announced, then reopened with
    exponential backoff between ``reconnect_min_s`` and ``reconnect_max_s``.

    What reaches the loop is the freshest of each sensor's frames: a frame still waiting
    when a newer one of its sensor arrives is dropped ("superseded": the loop is behind,
    a sensor floods), so at most one frame per sensor waits, and none that the loop takes
    is older than ``max_age_s`` on the clock (its ``t_s`` is the host's receive time):
    older ones are dropped ("too old"). A frame identical to its sensor's previous one
    (``Frame.same_measurement``: result number, systick, counts) is a hung sensor
    repeating itself, not a measurement: it is dropped ("repeated"), so the core's
    staleness rule stops the robot, and the first repeat and the first fresh frame after
    are announced (notices ``repeating`` and ``fresh``). ``drops`` counts per sensor and
    reason (``DROP_REASONS``); ``dropped`` is the total per sensor."""

    def __init__(
        self,
        sensors: list[RangeSensor],
        clock: Clock,
        *,
        reconnect_min_s: float = 0.5,
        reconnect_max_s: float = 8.0,
        read_timeout_s: float = 0.5,
        max_age_s: float | None = None,
    ) -> None:
        self.sensors = sensors
        self.clock = clock
        self.min_s, self.max_s = reconnect_min_s, reconnect_max_s
        self.read_timeout_s = read_timeout_s
        self.max_age_s = max_age_s
        self._items: deque = deque()
        self._cond = threading.Condition()
        self.busy: str | None = None  # why the loop takes no frames now (a drop reason)
        self.drops: dict[str, dict[str, int]] = {
            s.name: dict.fromkeys(DROP_REASONS, 0) for s in sensors
        }
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._read, args=(s,), name=f"reader-{s.name}", daemon=True)
            for s in sensors
        ]
        for t in self._threads:
            t.start()

    @property
    def dropped(self) -> dict[str, int]:
        with self._cond:
            return {n: sum(d.values()) for n, d in self.drops.items()}

    def drop_report(self) -> dict[str, dict[str, int]]:
        """Per sensor, how many frames were dropped for each reason (the parser's count of
        frames lost to bad input as ``garbled``)."""
        with self._cond:
            out = {n: dict(d) for n, d in self.drops.items()}
        for s in self.sensors:
            out[s.name]["garbled"] = int(getattr(s.stats, "frames_dropped", 0))
        return out

    def _put(self, item) -> None:
        """Queue ``item``; a frame replaces its sensor's waiting frame, an info notice
        its sensor's waiting one of the same kind (so the queue is bounded by the
        sensors: a sensor alternating between repeats and fresh frames cannot fill it)."""
        with self._cond:
            sensor = item.sensor
            for i, old in enumerate(self._items):
                if old.sensor != sensor:
                    continue
                if isinstance(item, Frame) and isinstance(old, Frame):
                    del self._items[i]
                    self.drops[sensor][self.busy or "superseded"] += 1
                    break
                if _is_info(item) and _is_info(old) and item.kind == old.kind:
                    del self._items[i]
                    break
            self._items.append(item)
            self._cond.notify()

    def _count(self, sensor: str, reason: str) -> None:
        with self._cond:
            self.drops[sensor][reason] += 1

    def _read(self, s: RangeSensor) -> None:
        last: Frame | None = None
        repeats = 0
        while not self._stop.is_set():
            try:
                frame = s.read_frame(timeout_s=self.read_timeout_s)
            except SensorTimeout:
                continue
            except EndOfStream:
                self._put(SensorNotice(s.name, "down", self.clock.now(), "end of stream"))
                return
            except (SensorDisconnected, DriverError) as err:
                self._put(SensorNotice(s.name, "down", self.clock.now(), str(err)))
                if not self._reconnect(s):
                    return
                self._put(SensorNotice(s.name, "up", self.clock.now()))
                continue
            if last is not None and frame.same_measurement(last):
                self._count(s.name, "repeated")
                repeats += 1
                if repeats == 1:
                    self._put(
                        SensorNotice(
                            s.name,
                            "repeating",
                            frame.t_s,
                            f"{s.name}: the sensor repeats its last frame (result "
                            f"{frame.measurement_num}, systick {frame.systick}): not fresh",
                        )
                    )
                continue
            if repeats:
                self._put(
                    SensorNotice(
                        s.name,
                        "fresh",
                        frame.t_s,
                        f"{s.name}: a new frame after {repeats} repeated ones",
                    )
                )
                repeats = 0
            last = frame
            self._put(frame)

    def _reconnect(self, s: RangeSensor) -> bool:
        wait = self.min_s
        while not self._stop.wait(wait):
            try:
                s.reconnect()
                return True
            except DriverError as err:
                log.info(
                    "%s: reconnect failed (%s); next try in %.1f s",
                    s.name,
                    err,
                    min(wait * 2, self.max_s),
                )
                wait = min(wait * 2, self.max_s)
        return False

    def next(self, timeout_s: float) -> Frame | SensorNotice | None:
        end = time.monotonic() + max(timeout_s, 0.0)
        with self._cond:
            while True:
                while self._items:
                    item = self._items.popleft()
                    if isinstance(item, Frame) and self.max_age_s is not None:
                        if self.clock.now() - item.t_s > self.max_age_s:
                            self.drops[item.sensor]["too old"] += 1
                            continue
                    return item
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def drain_older_than(self, t_s: float) -> int:
        """Drop waiting frames older than ``t_s`` (they came while fitting)."""
        with self._cond:
            old = [x for x in self._items if isinstance(x, Frame) and x.t_s < t_s]
            for frame in old:
                self._items.remove(frame)
                self.drops[frame.sensor]["piled up while fitting"] += 1
            return len(old)

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        for s in self.sensors:
            s.close()


def drop_summary(source: ThreadedSource) -> dict[str, Any]:
    """The summary's ``frames_dropped`` (per sensor) and ``frames_dropped_by_reason``
    (per sensor, each reason of ``DROP_REASONS`` that dropped any)."""
    report = source.drop_report()
    return {
        "frames_dropped": {n: sum(d.values()) for n, d in report.items()},
        "frames_dropped_by_reason": {
            n: {k: v for k, v in d.items() if v} for n, d in report.items()
        },
    }


def _is_info(item) -> bool:
    return isinstance(item, SensorNotice) and item.kind in _INFO_NOTICES


# -- the loop --------------------------------------------------------------------------
@dataclass
class RunResult:
    # "duration", "end of stream", "fault", "hardware error", "calibrated", "interrupted",
    # "stop requested"
    reason: str
    decisions: list[Decision] = field(default_factory=list)
    faults: list[str] = field(default_factory=list)
    frames: dict[str, int] = field(default_factory=dict)
    duration_s: float = 0.0
    exit_code: int = 0
    # each time the base's own sensors went silent: {"from_s", "for_s", "resumed"}
    base_silences: list[dict] = field(default_factory=list)


class Runner:
    """Wires source -> core -> base -> sinks.

    ``pose`` (optional) returns the true pose for decisions (simulation); ``odometry`` the
    base's integrated pose; ``on_fitted(detectors)`` is called after the models are fitted
    (the session saves them); ``realtime`` paces a simulated clock to the wall clock;
    ``keep_decisions`` keeps them in memory (tests, replay's comparison); ``stop`` (an
    event) ends the run at the next frame or wakeup once set (reason "stop requested").

    The base's own sensors (``DriveBase.check`` raising ``BaseSensorsSilent``: a
    Create 2 whose stream went silent, bumps and cliffs unseen): the wheels are stopped
    at once and every command is held at zero (decisions say so: ``stopped``,
    ``BASE_HELD``) while the policy goes on; if the stream is back within
    ``base_silent_wait_s`` the robot drives on, else the run ends as a hardware error
    (exit 3) naming the device. An event marks each change (``stale``, then
    ``reconnect`` or the fault), with ``from_seq``: the first frame whose command it
    held (replay holds the same ones); ``RunResult.base_silences`` lists them.

    Waiting for a frame: until the first sensor could go stale (``Core.next_tick_s``,
    plus ``TICK_SLACK_S``), the end of ``duration_s``, or at most ``poll_s``, whichever
    comes first; the core is ticked when the wait ends without a frame. A fixed short
    poll woke the robot's main thread about 16 times a second for nothing (each wakeup
    of a timed wait costs ~0.1-0.2 ms of CPU on the 2-core VM).
    """

    def __init__(
        self,
        core: Core,
        source: FrameSource,
        base: DriveBase,
        clock: Clock,
        sinks: list[Any],
        *,
        duration_s: float | None = None,
        pose: Callable[[], tuple[float, float, float]] | None = None,
        on_fitted: Callable[[dict], None] | None = None,
        progress: Callable[[str], None] | None = None,
        realtime: bool = False,
        keep_decisions: bool = False,
        poll_s: float = 0.5,
        stop: threading.Event | None = None,
        base_silent_wait_s: float = BASE_SILENT_WAIT_S,
    ) -> None:
        self.core, self.source, self.base, self.clock = core, source, base, clock
        self.sinks = sinks
        self.duration_s = duration_s
        self.pose_fn = pose
        self.on_fitted = on_fitted
        self.progress = progress
        self.realtime = realtime
        self.keep = keep_decisions
        self.poll_s = poll_s
        self.stop = stop
        self.base_silent_wait_s = float(base_silent_wait_s)
        self._base_silent_since: float | None = None
        self.base_silences: list[dict] = []
        self.frames: dict[str, int] = {}
        self.last_command = Command(0.0, 0.0, core.state, "start")
        self._t0_s: float | None = None  # the run's start on its clock (for progress lines)
        # the latest frames' timings, bounded so that a long run does not grow
        self.latency_s: deque[float] = deque(maxlen=LATENCY_WINDOW)  # frame in -> command sent
        self.age_s: deque[float] = deque(maxlen=LATENCY_WINDOW)  # frame's age at its command

    def age_summary(self) -> dict[str, float]:
        """How old frames were, on the clock, when their command was sent (seconds)."""
        ages = sorted(self.age_s)
        if not ages:
            return {"median": 0.0, "max": 0.0}
        return {"median": ages[len(ages) // 2], "max": ages[-1]}

    def _emit(self, what: str, *args) -> None:
        for s in self.sinks:
            self._call(s, what, *args)

    def _call(self, s, what: str, *args) -> None:
        try:
            getattr(s, what)(*args)
        except Exception:  # a view must never take the robot down
            if getattr(s, "critical", False):
                raise
            log.exception("sink %s.%s failed", type(s).__name__, what)

    def _emit_frame(self, calls: list[tuple]) -> None:
        """One frame's records, sink by sink: the session log (first) has the frame and its
        decision before a view that may wait is called, so an interrupt while the view
        holds up the loop cannot leave a logged frame without its decision. A sink without
        an optional call (``OPTIONAL_SINK_CALLS``) is not given it."""
        for s in self.sinks:
            for what, *args in calls:
                if what in OPTIONAL_SINK_CALLS and not hasattr(s, what):
                    continue
                self._call(s, what, *args)

    def _map_reader(self, t_s: float) -> Callable[[], tuple]:
        """What a sink's ``local_map`` reads, when it wants it: the policy's local map at
        ``t_s`` in the robot frame (``LocalMap.in_robot_frame``), read from the policy
        as it is then (the sinks are called right after the frame's decision)."""
        policy = self.core.policy
        return lambda: policy.map.in_robot_frame(policy.pose, t_s)

    def _events(self) -> None:
        for ev in self.core.drain_events():
            log.info("%s: %s", ev.kind, ev.message)
            self._emit("event", ev)
            if self.progress and ev.kind in (
                "state",
                "calibration",
                "model",
                "fault",
                "disconnect",
                "reconnect",
            ):
                # run time, as the progress lines count it (the robot's clock is the
                # host's monotonic one, whose zero means nothing to a user)
                t = ev.t_s - self._t0_s if self._t0_s is not None else ev.t_s
                self.progress(f"[{t:8.2f} s] {ev.message}")

    def _send(self, cmd: Command, for_seq: int | None = None) -> Command:
        """Check the base, then send ``cmd`` (held at zero while the base's sensors are
        silent); returns the command sent. ``for_seq``: the frame it answers (None: the
        next one). A base that can no longer be trusted (a link that takes no bytes, a
        stream lost or silent past ``base_silent_wait_s``): ``DriverError`` ends the run."""
        if self._check_base(for_seq):
            cmd = Command(0.0, 0.0, "stopped", BASE_HELD)
            if for_seq is not None:
                self.core.held(cmd)  # a frame's command, held: replay holds the same
        self.base.drive(cmd.v_mps, cmd.omega_radps)
        self.last_command = cmd
        return cmd

    def _check_base(self, for_seq: int | None = None) -> bool:
        """Whether the base's own sensors are silent (the robot is held); the first time,
        the wheels are stopped here and then. ``DriverError`` if it cannot be trusted."""
        check = getattr(self.base, "check", None)
        if check is None:
            return False
        now = self.clock.now()
        seq = self.core.seq if for_seq is None else for_seq
        try:
            check()
        except BaseSensorsSilent as err:
            wait = self.base_silent_wait_s
            if self._base_silent_since is None:
                self._stop_motors()  # first: nothing else happens before the wheels stop
                self._base_silent_since = now
                since_start = now - (self._t0_s if self._t0_s is not None else now)
                self.base_silences.append({"from_s": since_start, "for_s": None, "resumed": False})
                self._base_event(
                    now,
                    "stale",
                    f"{err}; wheels stopped, waiting up to {wait:g} s for it to come back",
                    seq,
                )
            elif now - self._base_silent_since > wait:
                self.base_silences[-1]["for_s"] = now - self._base_silent_since
                raise DriverError(f"{err}; it did not come back within {wait:g} s") from err
            return True
        if self._base_silent_since is not None:
            gap = now - self._base_silent_since
            self.base_silences[-1].update(for_s=gap, resumed=True)
            self._base_silent_since = None
            hazards = self.base.hazards()
            if hazards:  # pressed meanwhile: this command stays held, the fault follows
                msg = f"the drive base's sensor stream is back after {gap:.2f} s: " + (
                    "; ".join(hazards)
                )
                self._base_event(now, "reconnect", msg, seq + 1)
                return True
            msg = f"the drive base's sensor stream is back after {gap:.2f} s: driving on"
            self._base_event(now, "reconnect", msg, seq)
        return False

    def _base_event(self, t_s: float, kind: str, message: str, seq: int) -> None:
        log.warning("%s", message)
        self._emit("event", Event(t_s, kind, message, {"device": "base", "from_seq": seq}))
        if self.progress:
            t = t_s - self._t0_s if self._t0_s is not None else t_s
            self.progress(f"[{t:8.2f} s] {message}")

    def _tick(self) -> None:
        """No frame for the core: judge staleness now, and check the base."""
        cmd = self.core.tick(self.clock.now())
        if cmd is not None:
            self._send(cmd)
        else:
            self._check_base()
        self._events()

    def run(self) -> RunResult:
        result = RunResult(reason="end of stream")
        prev_term = prev_int = None
        if threading.current_thread() is threading.main_thread():

            def _term(signum, frame):
                raise Shutdown()

            prev_term = signal.signal(signal.SIGTERM, _term)
            # a process started in the background by a script inherits SIGINT ignored
            prev_int = signal.signal(signal.SIGINT, signal.default_int_handler)
        t0 = self.clock.now()
        self._t0_s = t0
        wall0 = time.monotonic()
        try:
            result = self._loop(result, t0, wall0)
        except (KeyboardInterrupt, Shutdown) as err:
            self._stop_motors()
            result.reason = "interrupted"
            result.exit_code = 130 if isinstance(err, KeyboardInterrupt) else 143
            ev = Event(
                self.clock.now(),
                "state",
                f"{self.core.state} -> stopped: interrupted",
                {"signal": type(err).__name__},
            )
            self._emit("event", ev)
        except DriverError as err:
            # the drive base failed (a sensor's errors come as notices): motors first
            self._stop_motors()
            result.reason = "hardware error"
            result.exit_code = 3
            result.faults.append(str(err))
            self.core.fault(self.clock.now(), f"hardware error: {err}")
            self._events()
        except BaseException as err:
            self._stop_motors()
            msg = f"{type(err).__name__}: {err}"
            result.faults.append(msg)
            self._emit("event", Event(self.clock.now(), "fault", f"the loop failed: {msg}", {}))
            raise
        finally:
            self._stop_motors()
            if prev_term is not None:
                signal.signal(signal.SIGTERM, prev_term)
            if prev_int is not None:
                signal.signal(signal.SIGINT, prev_int)
            result.frames = dict(self.frames)
            result.base_silences = [dict(g) for g in self.base_silences]
            result.duration_s = self.clock.now() - t0
            known = [*result.faults, *(f"hardware error: {f}" for f in result.faults)]
            if self.core.fault_reason and self.core.fault_reason not in known:
                result.faults.append(self.core.fault_reason)
        return result

    def _stop_motors(self) -> None:
        try:
            self.base.stop()
        except Exception as err:
            log.error("could not stop the motors: %s", err)

    def _wait_s(self, now: float, t0: float) -> float:
        """How long to wait for the next frame (see the class docstring)."""
        wait = self.poll_s
        if self.duration_s is not None:
            wait = min(wait, t0 + self.duration_s - now)
        due = self.core.next_tick_s()
        if due is not None:
            wait = min(wait, due - now + TICK_SLACK_S)
        return max(wait, 0.0)

    def _hazard_fault(self, t_s: float, result: RunResult) -> bool:
        """The base's hazards (bump, wheel drop, cliff): motors stopped first, then a
        fault naming them. True when there were any. While the base's sensors are held
        silent they are checked first, so that a stream that came back with a bump pressed
        says so (the ``reconnect`` event) before the fault, whichever of a frame or a
        wakeup sees it first."""
        if self._base_silent_since is not None:
            self._check_base()
        hazards = self.base.hazards() if hasattr(self.base, "hazards") else ()
        if not hazards:
            return False
        self._stop_motors()
        self.core.fault(t_s, f"drive base reports: {'; '.join(hazards)}")
        self._events()
        result.reason = "fault"
        return True

    def _loop(self, result: RunResult, t0: float, wall0: float) -> RunResult:
        core = self.core
        while True:
            now = self.clock.now()
            if self.duration_s is not None and now - t0 >= self.duration_s:
                result.reason = "duration"
                return result
            if self.stop is not None and self.stop.is_set():
                result.reason = "stop requested"
                return result
            try:
                item = self.source.next(self._wait_s(now, t0))
            except EndOfStream:
                # the base may have ended it (a simulated fall ends the frames): said first
                if not self._hazard_fault(self.clock.now(), result):
                    result.reason = "end of stream"
                return result
            if item is None:
                if self._hazard_fault(self.clock.now(), result):  # no frames: still checked
                    return result
                self._tick()
                continue
            if isinstance(item, SensorNotice) and item.kind in _INFO_NOTICES:
                # the core never saw those frames: staleness does the rest
                self._emit("event", Event(item.t_s, "stale", item.message, {"sensor": item.sensor}))
                if self.progress:
                    self.progress(f"[{item.t_s - t0:8.2f} s] {item.message}")
                self._tick()
                continue
            if isinstance(item, SensorNotice):
                if item.kind == "down":
                    core.sensor_down(item.sensor, item.t_s, item.message)
                    self._send(Command(0.0, 0.0, "stopped", f"{item.sensor} disconnected"))
                    core.tick(item.t_s)
                else:
                    core.sensor_up(item.sensor, item.t_s)
                # the log needs to know where the notice fell among the frames
                for ev in core.events:
                    ev.data.setdefault("after_seq", core.seq - 1)
                self._events()
                continue

            frame = item
            t_in = time.perf_counter()
            seq, cmd = core.on_frame(frame)
            cmd = self._send(cmd, seq)
            self.latency_s.append(time.perf_counter() - t_in)
            self.age_s.append(self.clock.now() - frame.t_s)
            self.frames[frame.sensor] = self.frames.get(frame.sensor, 0) + 1
            pose = self.pose_fn() if self.pose_fn is not None else None
            odo = self.base.odometry() if hasattr(self.base, "odometry") else None
            dec = core.decision(seq, frame, cmd, pose=pose, odometry=odo)
            calls: list[tuple] = [("frame", seq, frame)]
            if frame.sensor in core.latest and core.latest[frame.sensor].seq == seq:
                d = core.detectors[frame.sensor]
                calls.append(("detection", core.latest[frame.sensor], frame, d.model))
            calls.append(("decision", dec))
            if pose is not None:
                calls.append(("pose", frame.t_s, pose))
            calls.append(("local_map", frame.t_s, self._map_reader(frame.t_s)))
            self._emit_frame(calls)
            if self.keep:
                result.decisions.append(dec)
            self._events()

            if cmd.state == "fitting":
                self._stop_motors()
                if hasattr(self.source, "busy"):  # the frames meanwhile: counted as such
                    self.source.busy = "piled up while fitting"
                try:
                    dets = core.fit(frame.t_s, progress=self.progress)
                finally:
                    if hasattr(self.source, "busy"):
                        self.source.busy = None
                self._events()
                if dets is not None:
                    for name, d in dets.items():
                        self._emit("model", name, d.model, d.summary())
                    if self.on_fitted is not None:
                        self.on_fitted(dets)
                    if hasattr(self.source, "drain_older_than"):
                        self.source.drain_older_than(self.clock.now() - 0.3)
                    if core.calibrate_only:
                        result.reason = "calibrated"
                        return result
            if core.state == "fault":
                self._stop_motors()
                result.reason = "fault"
                result.exit_code = 3
                return result
            if self._hazard_fault(frame.t_s, result):
                return result
            if self.realtime:
                ahead = (self.clock.now() - t0) - (time.monotonic() - wall0)
                if ahead > 0:
                    time.sleep(ahead)
