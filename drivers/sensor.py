"""The one interface every range-sensor backend implements (hardware, simulator, replay).

Like python-can's bus: the base class owns the public contract (lifecycle, context
manager, iteration, statistics, argument checks); a backend fills small private hooks:

- ``_read_frame(timeout_s)`` (required): the next ``Frame``, named ``self.name``, with a
  finite ``t_s`` that never goes back; raise ``SensorTimeout`` if none came within
  ``timeout_s`` (already checked: finite, >= 0), ``SensorDisconnected`` if the source
  vanished, ``EndOfStream`` if a finite source ended;
- ``stats`` (required): a ``SensorStats``;
- ``_reconnect()`` (optional): reopen the source after ``SensorDisconnected``; raise
  ``SensorDisconnected`` if it is still gone. The default raises ``DriverError``
  (this backend cannot reconnect);
- ``_close()`` (optional): release resources; called once.

After ``close()`` every backend behaves the same (the base class sees to it):
``read_frame`` raises ``SensorDisconnected``, ``reconnect`` raises ``DriverError``,
``close`` does nothing. ``tests/drivers/contract.py`` checks all of this on a backend.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Iterator
from dataclasses import dataclass

from drivers.base import is_real_number
from drivers.errors import DriverError, EndOfStream, SensorDisconnected
from drivers.tmf8820.frame import Frame
from drivers.tmf8820.protocol import ParserStats


@dataclass
class SensorStats(ParserStats):
    """The parser's counts plus what the device itself sees."""

    bytes_read: int = 0
    reconnects: int = 0


class RangeSensor(abc.ABC):
    """A source of ``Frame`` records for one named sensor."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._closed = False

    @property
    @abc.abstractmethod
    def stats(self) -> SensorStats: ...

    def read_frame(self, timeout_s: float = 1.0) -> Frame:
        """The next complete frame.

        Raises ``SensorTimeout``, ``SensorDisconnected``, or ``EndOfStream`` (a finite
        source such as a replayed log has ended); ``DriverError`` if ``timeout_s`` is not
        a finite number >= 0 (NaN would never time out).
        """
        if self._closed:
            raise SensorDisconnected(f"{self.name}: sensor is closed")
        if not (is_real_number(timeout_s) and math.isfinite(timeout_s) and timeout_s >= 0):
            raise DriverError(
                f"{self.name}: read_frame timeout_s must be a finite number >= 0, got {timeout_s!r}"
            )
        return self._read_frame(float(timeout_s))

    @abc.abstractmethod
    def _read_frame(self, timeout_s: float) -> Frame: ...

    def reconnect(self) -> None:
        """Reopen the source after ``SensorDisconnected`` (state from before is dropped).

        Raises ``SensorDisconnected`` if the source is still gone, ``DriverError`` if the
        sensor was closed (closing is final: make a new one) or cannot reconnect.
        """
        if self._closed:
            raise DriverError(f"{self.name}: sensor is closed; a closed sensor is not reopened")
        self._reconnect()

    def _reconnect(self) -> None:
        raise DriverError(f"{self.name}: {type(self).__name__} cannot reconnect")

    def _close(self) -> None:  # noqa: B027 - optional hook
        """Release the backend's resources (called once)."""

    def close(self) -> None:
        """Idempotent."""
        if not self._closed:
            self._closed = True
            self._close()

    @property
    def closed(self) -> bool:
        return self._closed

    def __iter__(self) -> Iterator[Frame]:
        """Frames until the backend ends (replay: end of log); other errors propagate."""
        while True:
            try:
                frame = self.read_frame()
            except EndOfStream:
                return
            yield frame

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
