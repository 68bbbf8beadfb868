"""The clock seam: ``now()`` and ``sleep()``, the only way the application reads time.

``MonotonicClock`` is the host's ``time.monotonic``; ``ManualClock`` is advanced by its
owner (the simulator steps it, replay sets it to each recorded time, tests move it by
hand); its ``sleep`` advances it at once, so nothing waits in simulated time.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds on this clock (monotonic; the origin is arbitrary)."""
        ...

    def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` on this clock (a no-op for ``seconds <= 0``)."""
        ...


class MonotonicClock:
    """The host's monotonic clock; ``sleep`` really sleeps."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class ManualClock:
    """A clock that moves only when told: ``advance``, ``set``, or ``sleep`` (which
    advances at once). Thread-safe; never goes backwards."""

    def __init__(self, start_s: float = 0.0) -> None:
        if not math.isfinite(start_s):
            raise ValueError(f"clock start must be finite, got {start_s}")
        self._t = float(start_s)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._t

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self.advance(seconds)

    def advance(self, seconds: float) -> None:
        if not (math.isfinite(seconds) and seconds >= 0):
            raise ValueError(f"a clock advances by a finite, non-negative time, got {seconds}")
        with self._lock:
            self._t += seconds

    def set(self, t_s: float) -> None:
        """Move to ``t_s`` (ignored if it lies in the past: the clock never goes back)."""
        if not math.isfinite(t_s):
            raise ValueError(f"clock time must be finite, got {t_s}")
        with self._lock:
            self._t = max(self._t, float(t_s))
