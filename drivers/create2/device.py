"""``Create2``: the drive base over the Open Interface, with a command deadline.

Opening sends Start then Safe with a pause after each (``mode_pause_s``; the OI needs
time to change mode, 0.1 s is a conservative choice). No wheel moves until ``drive``.
A watchdog thread sends zero wheel speeds if no command arrived within ``deadline_s``
(default 0.3 s): a hung controller cannot leave the robot driving. ``deadline_s`` must be
a finite number in [0.05, 2.0] s and ``mode_pause_s`` in [0, 2.0] s (NaN, None, zero or
a negative deadline would silence or spin the watchdog: ``DriverError``); ``drive``
refuses non-finite velocities with ``DriverError`` and sends nothing. ``close()`` sends zero
speeds, then Stop, and closes the port, on every path.

Time: the deadline is measured on ``clock`` (``drivers.clock``; default the host's
monotonic clock, in simulation the simulated one), and the mode pauses are
``clock.sleep``. The watchdog stays a real thread that looks every
``min(0.05, deadline_s / 4)`` s of host time, so a hung caller is caught on the robot
and a manual clock moved past the deadline is caught within one look.
"""

from __future__ import annotations

import logging
import threading

import serial

from drivers.base import DriveBase, check_velocities, finite_in, wheel_speeds
from drivers.clock import Clock, MonotonicClock
from drivers.create2 import protocol as oi
from drivers.errors import DriverError

log = logging.getLogger(__name__)

MIN_DEADLINE_S = 0.05  # below this the serial write itself takes a good part of it
MAX_DEADLINE_S = 2.0  # at 0.5 m/s, a metre unwatched
MAX_MODE_PAUSE_S = 2.0


class Create2(DriveBase):
    """An iRobot Create 2 on a serial port (``port``: a path or a pyserial URL; or an
    injected ``transport``), driven with Drive Direct, stopped by its own deadline
    watchdog when commands stop coming. ``deadline_stops`` counts the watchdog's stops."""

    def __init__(
        self,
        port: str,
        *,
        wheel_base_m: float = 0.235,
        baudrate: int = 115200,
        deadline_s: float = 0.3,
        mode_pause_s: float = 0.1,
        full_mode: bool = False,
        transport: serial.SerialBase | None = None,
        clock: Clock | None = None,
    ) -> None:
        super().__init__()
        self._clock = clock if clock is not None else MonotonicClock()
        self.wheel_base_m = finite_in("wheel_base_m", wheel_base_m, 0.0, 10.0, lo_open=True)
        self.deadline_s = finite_in("deadline_s", deadline_s, MIN_DEADLINE_S, MAX_DEADLINE_S)
        mode_pause_s = finite_in("mode_pause_s", mode_pause_s, 0.0, MAX_MODE_PAUSE_S)
        self.port = port
        self._lock = threading.Lock()
        try:
            self._serial = transport or serial.serial_for_url(port, baudrate=baudrate, timeout=0.1)
        except (serial.SerialException, OSError, ValueError) as err:
            raise DriverError(f"Create 2: cannot open {port}: {err}") from err
        self._write(bytes([oi.START]))
        self._clock.sleep(mode_pause_s)
        self._write(bytes([oi.FULL if full_mode else oi.SAFE]))
        self._clock.sleep(mode_pause_s)
        self._last_command = self._clock.now()
        self._zeroed = True
        self.deadline_stops = 0
        self._stop_watchdog = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name="create2-deadline", daemon=True)
        self._watchdog.start()

    def _write(self, data: bytes) -> None:
        try:
            with self._lock:
                self._serial.write(data)
                self._serial.flush()
        except (serial.SerialException, OSError) as err:
            raise DriverError(f"Create 2: write to {self.port} failed: {err}") from err

    def drive(self, v_mps: float, omega_radps: float) -> None:
        if self._closed:
            raise DriverError("Create 2 is closed")
        check_velocities(v_mps, omega_radps)
        w = wheel_speeds(v_mps, omega_radps, self.wheel_base_m)
        left, right = oi.clamp_wheels(w.left_mps, w.right_mps)
        self._write(oi.drive_direct(left, right))
        self._last_command = self._clock.now()
        self._zeroed = left == 0 and right == 0

    def _watch(self) -> None:
        period = min(0.05, self.deadline_s / 4)
        while not self._stop_watchdog.wait(period):
            if not self._zeroed and self._clock.now() - self._last_command > self.deadline_s:
                log.warning("Create 2: no command for %.2f s, stopping the wheels", self.deadline_s)
                self._zeroed = True
                self.deadline_stops += 1
                try:
                    self._write(oi.drive_direct(0, 0))
                except DriverError as err:
                    log.error("%s", err)

    def _stop_for_close(self) -> None:
        self._stop_watchdog.set()
        try:
            self._write(oi.drive_direct(0, 0))
            self._write(bytes([oi.STOP]))
        except DriverError as err:
            log.error("Create 2: could not stop the wheels on close: %s", err)

    def _close(self) -> None:
        if self._watchdog.is_alive():
            self._watchdog.join(timeout=1.0)
        try:
            self._serial.close()
        except (serial.SerialException, OSError):
            pass
