"""``TMF8820``: the sensor behind the lab firmware on a serial port.

The transport is a pyserial object from ``serial.serial_for_url`` (a real port such as
``/dev/ttyACM0``, a pty path, ``loop://``), opened here or injected. The protocol layer
does all parsing; this class only moves bytes, keeps time and maps errors:

- no complete frame within the timeout -> ``SensorTimeout``;
- the port vanishes (unplugged cable; pyserial raises ``SerialException``, the OS
  ``OSError``) -> ``SensorDisconnected``, and ``reconnect()`` tries to open it again.

Time: a frame's ``t_s`` is ``clock.now()`` (``drivers.clock``; default the host's
monotonic clock, in simulation the simulated one) when its ``#Obj`` line arrived. The
``timeout_s`` of ``read_frame`` bounds a real wait on a real port, so it is measured on
the host's monotonic clock whatever ``clock`` is: a simulated clock that stands still
must not make a read wait forever.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import select
import time
from collections import deque

import serial

try:
    from serial.serialposix import Serial as _PosixSerial
except ImportError:  # not a POSIX host: every transport takes the generic path
    _PosixSerial = None

from drivers.clock import Clock, MonotonicClock
from drivers.errors import SensorDisconnected, SensorTimeout
from drivers.sensor import RangeSensor, SensorStats
from drivers.tmf8820.frame import Frame
from drivers.tmf8820.protocol import FrameAssembler, LineSplitter, ParserStats

log = logging.getLogger(__name__)

# Serial read timeout of a transport without a file descriptor (``loop://``, sockets,
# injected objects): the granularity of read_frame's own timeout there (it may return up
# to this much later). An idle reader wakes once per poll: three readers at 4 Hz measured
# 2.65% of a core at 0.02 s and 1.45% at 0.1 s (A/B, four rounds each, pty fakes).
# A POSIX port (a real one, a pty) is instead waited on with poll() until the data comes
# or read_frame's deadline passes: one wakeup per chunk the OS delivers, none while idle,
# and whatever has arrived is taken in one read (see _read_posix). Three readers at 4 Hz
# on the pty fakes: 1.9% -> 0.85% of a core (medians of six interleaved rounds, with
# the #Raw fast path); at 1 Mbaud pacing 3.4% -> 2.4% (two rounds, read path alone).
_POLL_S = 0.1
_READ_CHUNK = 16384


class TMF8820(RangeSensor):
    """One TMF8820 on one serial port. Identify sensors by port: all report address 65."""

    def __init__(
        self,
        port: str,
        *,
        name: str = "s0",
        baudrate: int = 1_000_000,
        transport: serial.SerialBase | None = None,
        clock: Clock | None = None,
    ) -> None:
        super().__init__(name)
        self.port = port
        self.baudrate = baudrate
        self._clock = clock if clock is not None else MonotonicClock()
        self._parser_stats = ParserStats()
        self._splitter = LineSplitter(self._parser_stats)
        self._assembler = FrameAssembler(name, self._parser_stats)
        self._ready: deque[Frame] = deque()
        self._bytes = 0
        self._reconnects = 0
        self._serial: serial.SerialBase | None = None
        self._poller: select.poll | None = None
        self._set_transport(transport if transport is not None else self._open())

    def _set_transport(self, ser: serial.SerialBase) -> None:
        """Use ``ser``; a POSIX port with a descriptor is waited on with ``poll``."""
        self._serial = ser
        self._poller = None
        fd = getattr(ser, "fd", None)
        if _PosixSerial is not None and isinstance(ser, _PosixSerial) and isinstance(fd, int):
            self._poller = select.poll()
            self._poller.register(fd, select.POLLIN | select.POLLPRI)

    def _open(self) -> serial.SerialBase:
        try:
            return serial.serial_for_url(self.port, baudrate=self.baudrate, timeout=_POLL_S)
        except (serial.SerialException, OSError, ValueError) as err:
            raise SensorDisconnected(f"{self.name}: cannot open {self.port}: {err}") from err

    @property
    def stats(self) -> SensorStats:
        parsed = dataclasses.asdict(self._parser_stats)
        return SensorStats(**parsed, bytes_read=self._bytes, reconnects=self._reconnects)

    def _read_posix(self, deadline: float) -> bytes:
        """What has arrived on the port's descriptor, waiting for it until ``deadline``
        (b"" when it passed). pyserial's own ``read`` would wake every ``_POLL_S`` while
        idle, and after idle take one byte first and the rest in a second read; this is
        what its read does inside (the same readiness-but-no-data disconnect check),
        without either."""
        left_ms = math.ceil(max(0.0, deadline - time.monotonic()) * 1e3)
        if not self._poller.poll(left_ms):
            return b""
        try:
            data = os.read(self._serial.fd, _READ_CHUNK)
        except BlockingIOError:  # readiness without data (EAGAIN): wait again
            return b""
        if not data:  # a vanished device reads as ready and empty (pyserial's check)
            raise serial.SerialException(
                "device reports readiness to read but returned no data "
                "(device disconnected or multiple access on port?)"
            )
        return data

    def _read_frame(self, timeout_s: float) -> Frame:
        deadline = time.monotonic() + timeout_s
        while not self._ready:
            if self._serial is None:
                raise SensorDisconnected(f"{self.name}: {self.port} is disconnected")
            try:
                if self._poller is not None:
                    data = self._read_posix(deadline)
                else:
                    data = self._serial.read(max(1, min(self._serial.in_waiting, _READ_CHUNK)))
            except (serial.SerialException, OSError, TypeError, AttributeError) as err:
                # TypeError/AttributeError: pyserial's internals after the fd vanished.
                self._lost(err)
            if data:
                self._bytes += len(data)
                now = self._clock.now()
                for line in self._splitter.feed(data):
                    frame = self._assembler.feed(line, now)
                    if frame is not None:
                        self._ready.append(frame)
            if not self._ready and time.monotonic() >= deadline:
                raise SensorTimeout(
                    f"{self.name}: no complete frame within {timeout_s:.2f} s on {self.port}"
                )
        return self._ready.popleft()

    def _lost(self, err: Exception) -> None:
        log.error("%s: %s disconnected: %s", self.name, self.port, err)
        self._drop_transport()
        raise SensorDisconnected(f"{self.name}: {self.port} disconnected: {err}") from err

    def _drop_transport(self) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            except (serial.SerialException, OSError):
                pass
        self._serial = None
        self._poller = None

    def _reconnect(self) -> None:
        """Close the port and open it again; raises ``SensorDisconnected`` if it is gone."""
        self._drop_transport()
        self._splitter.reset()
        self._assembler.reset()
        self._ready.clear()
        self._set_transport(self._open())
        self._reconnects += 1
        log.info("%s: reconnected to %s", self.name, self.port)

    def _close(self) -> None:
        self._drop_transport()
