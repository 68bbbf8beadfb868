"""``Create2``: the drive base over the Open Interface, with a command deadline and the
robot's sensor stream.

Opening sends Start then Safe with a pause after each (``mode_pause_s``; the OI needs
time to change mode, 0.1 s is a conservative choice), then asks for the sensor stream
(``stream=True``: bumps and wheel drops, the four cliff sensors, both wheel encoders,
every 15 ms). No wheel moves until ``drive``. A watchdog thread sends zero wheel speeds
if no command arrived within ``deadline_s`` (default 0.3 s): a hung controller cannot
leave the robot driving. ``deadline_s`` must be a finite number in [0.05, 2.0] s and
``mode_pause_s`` in [0, 2.0] s (NaN, None, zero or a negative deadline would silence or
spin the watchdog: ``DriverError``); ``drive`` refuses non-finite velocities with
``DriverError`` and sends nothing. ``close()`` sends zero speeds, then Stop, and closes
the port, on every path.

No call blocks for long on a link that stopped taking bytes (a robot switched off
behind its USB adapter, a full buffer): every write has ``write_timeout_s`` (default
0.1 s; a Drive Direct takes 0.4 ms at 115200 baud), and a write that times out, or any
error of the port (an unplugged cable: pyserial's ``SerialException``, ``OSError``,
``termios.error``), is a ``DriverError`` naming the port. The port is never drained
(``tcdrain`` has no timeout) nor flushed (that would drop a stop still queued). Once a
write failed, the link is ``failed`` and ``check()`` says so; the stop on close still
tries, each write bounded the same way (a real port's close may then wait the kernel's
``closing_wait`` for bytes that cannot leave: bounded, 30 s by default).

A reader thread parses the stream (``protocol.StreamParser``): ``hazards()`` gives the
bumpers, wheel drops and cliff sensors of the latest frame, ``odometry()`` the pose
integrated from the encoder counts (wrap-safe), ``stream_age_s()`` how old the latest
frame is, and ``check()`` raises ``DriverError`` when the stream is lost or the link
failed, and ``BaseSensorsSilent`` (a ``DriverError``) while it is silent for more than
``stream_timeout_s`` (default 1 s, 66 frames; bumpers and cliff sensors unseen; it
clears by itself when frames come again). The driver reports; what to do about it is the caller's
policy. (In Safe mode the robot itself also stops and drops to Passive on a cliff or
wheel drop.)

Time: the deadline is measured on ``clock`` (``drivers.clock``; default the host's
monotonic clock, in simulation the simulated one), and the mode pauses are
``clock.sleep``. The watchdog stays a real thread that looks every
``min(0.05, deadline_s / 4)`` s of host time, so a hung caller is caught on the robot
and a manual clock moved past the deadline is caught within one look.
"""

from __future__ import annotations

import logging
import math
import os
import select
import termios
import threading
import time

import serial

try:
    from serial.serialposix import Serial as _PosixSerial
except ImportError:  # not a POSIX host: pyserial's own timed write
    _PosixSerial = None

from drivers.base import DriveBase, check_velocities, finite_in, wheel_speeds
from drivers.clock import Clock, MonotonicClock
from drivers.create2 import protocol as oi
from drivers.errors import BaseSensorsSilent, DriverError

log = logging.getLogger(__name__)

MIN_DEADLINE_S = 0.05  # below this the serial write itself takes a good part of it
MAX_DEADLINE_S = 2.0  # at 0.5 m/s, a metre unwatched
MAX_MODE_PAUSE_S = 2.0
# Errors of a port that vanished or stopped: pyserial's own, the OS's, and termios.error
# (not an OSError) from the ioctls pyserial makes.
PORT_ERRORS = (serial.SerialException, OSError, termios.error)
STOP = bytes([oi.STOP])


def _write_posix(fd: int | None, data: bytes, timeout_s: float) -> None:
    """All of ``data`` to a POSIX port's (non-blocking) descriptor, or
    ``SerialTimeoutException`` if some of it is still unwritten after ``timeout_s``.
    pyserial's own timed write also gives up when the time ran out *after* the bytes
    were written (a thread that lost the CPU for a moment): a false fault."""
    if fd is None:
        raise serial.SerialException("port not open")
    view = memoryview(data)
    end = time.monotonic() + timeout_s
    while True:
        try:
            view = view[os.write(fd, view) :]
        except BlockingIOError:
            pass
        if not view:
            return
        left = end - time.monotonic()
        if left <= 0:
            raise serial.SerialTimeoutException(
                f"{len(data) - len(view)} of {len(data)} bytes written in {timeout_s:g} s"
            )
        select.select([], [fd], [], left)


class Odometry:
    """Differential-drive dead reckoning from raw encoder counts (midpoint rule)."""

    def __init__(self, wheel_base_m: float, m_per_count: float = oi.M_PER_COUNT) -> None:
        self.wheel_base_m, self.m_per_count = wheel_base_m, m_per_count
        self._last: tuple[int, int] | None = None
        self.x_m = self.y_m = self.yaw_rad = 0.0

    def update(self, left_counts: int, right_counts: int) -> None:
        if self._last is not None:
            dl = oi.encoder_delta(left_counts, self._last[0]) * self.m_per_count
            dr = oi.encoder_delta(right_counts, self._last[1]) * self.m_per_count
            ds, dyaw = 0.5 * (dl + dr), (dr - dl) / self.wheel_base_m
            mid = self.yaw_rad + 0.5 * dyaw
            self.x_m += ds * math.cos(mid)
            self.y_m += ds * math.sin(mid)
            self.yaw_rad = math.remainder(self.yaw_rad + dyaw, math.tau)
        self._last = (left_counts, right_counts)

    @property
    def started(self) -> bool:
        return self._last is not None

    def pose(self) -> tuple[float, float, float]:
        return (self.x_m, self.y_m, self.yaw_rad)


class Create2(DriveBase):
    """An iRobot Create 2 on a serial port (``port``: a path or a pyserial URL; or an
    injected ``transport``), driven with Drive Direct, stopped by its own deadline
    watchdog when commands stop coming, reading the robot's sensor stream.
    ``deadline_stops`` counts the watchdog's stops, ``stream_stats`` the stream frames
    (good, bad, bytes skipped)."""

    def __init__(
        self,
        port: str,
        *,
        wheel_base_m: float = 0.235,
        baudrate: int = 115200,
        deadline_s: float = 0.3,
        mode_pause_s: float = 0.1,
        full_mode: bool = False,
        stream: bool = True,
        stream_timeout_s: float = 1.0,
        write_timeout_s: float = 0.1,
        close_retry_s: float = 1.0,
        transport: serial.SerialBase | None = None,
        clock: Clock | None = None,
    ) -> None:
        super().__init__()
        self._clock = clock if clock is not None else MonotonicClock()
        self.wheel_base_m = finite_in("wheel_base_m", wheel_base_m, 0.0, 10.0, lo_open=True)
        self.deadline_s = finite_in("deadline_s", deadline_s, MIN_DEADLINE_S, MAX_DEADLINE_S)
        mode_pause_s = finite_in("mode_pause_s", mode_pause_s, 0.0, MAX_MODE_PAUSE_S)
        self.stream_timeout_s = finite_in("stream_timeout_s", stream_timeout_s, 0.05, 10.0)
        self.write_timeout_s = finite_in("write_timeout_s", write_timeout_s, 0.001, 1.0)
        self.close_retry_s = finite_in("close_retry_s", close_retry_s, 0.0, 60.0)
        self.port = port
        self.failed: str | None = None  # why the link failed (a write), None while it works
        self._lock = threading.Lock()  # one writer at a time on the port
        self._cmd_lock = threading.Lock()  # a command and its bookkeeping, vs the watchdog
        self._state_lock = threading.Lock()  # what the reader thread last parsed
        self.stream_stats = oi.StreamStats()
        self._parser = oi.StreamParser(self.stream_stats)
        self._odometry = Odometry(self.wheel_base_m)
        self._latest: dict[int, int] = {}
        self._latest_t: float | None = None
        self.stream_error: str | None = None
        try:
            self._serial = transport or serial.serial_for_url(
                port, baudrate=baudrate, timeout=0.1, write_timeout=self.write_timeout_s
            )
        except (*PORT_ERRORS, ValueError) as err:
            raise DriverError(f"Create 2: cannot open {port}: {err}") from err
        self._stream = stream
        self._write(bytes([oi.START]))
        self._clock.sleep(mode_pause_s)
        self._write(bytes([oi.FULL if full_mode else oi.SAFE]))
        self._clock.sleep(mode_pause_s)
        self._last_command = self._clock.now()
        self._zeroed = True
        self.deadline_stops = 0
        self._stop_threads = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name="create2-deadline", daemon=True)
        self._watchdog.start()
        self._reader: threading.Thread | None = None
        if stream:
            self._reader = threading.Thread(target=self._read, name="create2-stream", daemon=True)
            self._reader.start()
            self._write(oi.stream_command(oi.STREAM_IDS))
        self._stream_asked_t = self._clock.now()

    def _write(self, data: bytes) -> None:
        """All of ``data`` to the port within ``write_timeout_s``, or ``DriverError``.
        Not drained (``flush`` is ``tcdrain``, which has no timeout): the OS sends it."""
        try:
            with self._lock:
                fd = getattr(self._serial, "fd", None)
                if _PosixSerial is not None and isinstance(self._serial, _PosixSerial):
                    _write_posix(fd, data, self.write_timeout_s)
                else:
                    n = self._serial.write(data)
                    if n is not None and n != len(data):
                        raise serial.SerialTimeoutException(f"wrote {n} of {len(data)} bytes")
        except serial.SerialTimeoutException as err:
            self.failed = (
                f"Create 2 on {self.port}: a write timed out after {self.write_timeout_s:g} s "
                "(the link takes no bytes: robot off, or the adapter stalled)"
            )
            raise DriverError(self.failed) from err
        except PORT_ERRORS as err:
            self.failed = f"Create 2 on {self.port}: write failed (unplugged?): {err}"
            raise DriverError(self.failed) from err

    def drive(self, v_mps: float, omega_radps: float) -> None:
        if self._closed:
            raise DriverError("Create 2 is closed")
        check_velocities(v_mps, omega_radps)
        w = wheel_speeds(v_mps, omega_radps, self.wheel_base_m)
        left, right = oi.clamp_wheels(w.left_mps, w.right_mps)
        with self._cmd_lock:
            self._write(oi.drive_direct(left, right))
            self._last_command = self._clock.now()
            self._zeroed = left == 0 and right == 0

    def _watch(self) -> None:
        period = min(0.05, self.deadline_s / 4)
        while not self._stop_threads.wait(period):
            with self._cmd_lock:
                late = self._clock.now() - self._last_command > self.deadline_s
                if self._zeroed or not late:
                    continue
                log.warning("Create 2: no command for %.2f s, stopping the wheels", self.deadline_s)
                self.deadline_stops += 1
                try:
                    self._write(oi.drive_direct(0, 0))
                    self._zeroed = True
                except DriverError as err:  # not zeroed: the next look tries again
                    log.error("%s", err)

    # -- the sensor stream -------------------------------------------------------------
    def _read(self) -> None:
        while not self._stop_threads.is_set():
            try:
                data = self._serial.read(max(1, min(self._serial.in_waiting, 4096)))
            except (*PORT_ERRORS, TypeError, AttributeError) as err:
                if not self._stop_threads.is_set():
                    self.stream_error = f"Create 2 on {self.port}: sensor stream lost: {err}"
                    log.error("Create 2: %s", self.stream_error)
                return
            if not data:
                continue
            packets = self._parser.feed(data)
            if not packets:
                continue
            now = self._clock.now()
            with self._state_lock:
                for packet in packets:
                    self._latest.update(packet.values)
                    v = packet.values
                    if oi.LEFT_ENCODER in v and oi.RIGHT_ENCODER in v:
                        self._odometry.update(v[oi.LEFT_ENCODER], v[oi.RIGHT_ENCODER])
                self._latest_t = now

    def hazards(self) -> tuple[str, ...]:
        """Bumpers, wheel drops and cliff sensors active in the latest stream frame."""
        with self._state_lock:
            return oi.hazards_of(self._latest)

    def odometry(self) -> tuple[float, float, float] | None:
        """``(x_m, y_m, yaw_rad)`` from the encoders since the first stream frame; None
        before the first frame arrived or with ``stream=False``."""
        with self._state_lock:
            return self._odometry.pose() if self._odometry.started else None

    def stream_age_s(self) -> float | None:
        """Seconds on the clock since the latest stream frame (None: none yet)."""
        with self._state_lock:
            t = self._latest_t
        return None if t is None else self._clock.now() - t

    def check(self) -> None:
        """``DriverError`` if the link failed or the sensor stream was lost (a read
        error); ``BaseSensorsSilent`` (a ``DriverError``) if no stream frame came for
        ``stream_timeout_s`` (then bumps and cliffs go unseen; it may come back)."""
        if self.failed:
            raise DriverError(self.failed)
        if not self._stream:
            return
        if self.stream_error:
            raise DriverError(self.stream_error)
        age = self.stream_age_s()
        silent = self._clock.now() - self._stream_asked_t if age is None else age
        if silent > self.stream_timeout_s:
            what = "since it was asked for" if age is None else f"for {age:.2f} s"
            raise BaseSensorsSilent(
                f"Create 2 on {self.port}: no sensor stream frame {what} (limit "
                f"{self.stream_timeout_s:g} s): bumpers and cliff sensors unseen"
            )

    def _stop_for_close(self) -> None:
        """Zero speeds, then Stop. On a failed link both are tried again (each write
        bounded by ``write_timeout_s``) for up to ``close_retry_s`` of host time: a link
        that takes bytes again in that time still gets the stop."""
        self._stop_threads.set()
        end = time.monotonic() + (self.close_retry_s if self.failed else 0.0)
        pending = [("stop the wheels", oi.drive_direct(0, 0)), ("send Stop", STOP)]
        with self._cmd_lock:
            while pending:
                what, data = pending[0]
                try:
                    self._write(data)
                    pending.pop(0)
                    continue
                except DriverError as err:
                    timed_out = isinstance(err.__cause__, serial.SerialTimeoutException)
                    if timed_out and time.monotonic() < end:  # an unplugged port: no retry
                        time.sleep(0.01)
                        continue
                    log.error("Create 2: could not %s on close: %s", what, err)
                    pending.pop(0)
            self._zeroed = True

    def _close(self) -> None:
        for thread in (self._watchdog, self._reader):
            if thread is not None and thread.is_alive():
                thread.join(timeout=1.0)
        # Never flush the port's output: on a pty that throws away what the other side
        # has not read yet (our Stop), on a real port bytes not yet sent (an earlier stop);
        # what is queued leaves in order, the last command last.
        try:
            self._serial.close()
        except PORT_ERRORS:
            pass
