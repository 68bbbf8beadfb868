"""The one interface every drive base implements (Create 2, simulator, null).

Contract (style.md): nothing moves in a constructor or destructor; ``stop()`` and
``close()`` always leave the wheels stopped; ``close()`` is idempotent; a base is a
context manager whose exit stops the motors on every path, exceptions included.
"""

from __future__ import annotations

import abc
import logging
import math
from dataclasses import dataclass

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class WheelSpeeds:
    left_mps: float
    right_mps: float


def wheel_speeds(v_mps: float, omega_radps: float, wheel_base_m: float) -> WheelSpeeds:
    """Differential drive: left = v - omega*b/2, right = v + omega*b/2 (omega > 0: left turn)."""
    if not (math.isfinite(v_mps) and math.isfinite(omega_radps)):
        raise ValueError(f"velocities must be finite, got v={v_mps}, omega={omega_radps}")
    half = 0.5 * omega_radps * wheel_base_m
    return WheelSpeeds(v_mps - half, v_mps + half)


class DriveBase(abc.ABC):
    def __init__(self) -> None:
        self._closed = False

    @abc.abstractmethod
    def drive(self, v_mps: float, omega_radps: float) -> None:
        """Command linear (m/s, forward > 0) and angular (rad/s, left > 0) velocity."""

    def stop(self) -> None:
        self.drive(0.0, 0.0)

    def _close(self) -> None:  # noqa: B027 - optional hook
        """Release resources after the wheels were stopped."""

    def close(self) -> None:
        if self._closed:
            return
        try:
            self._stop_for_close()
        finally:
            self._closed = True
            self._close()

    def _stop_for_close(self) -> None:
        self.stop()

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class NullBase(DriveBase):
    """No motors: records and logs what it would have done (sensor-only runs)."""

    def __init__(self) -> None:
        super().__init__()
        self.commands: list[tuple[float, float]] = []

    def drive(self, v_mps: float, omega_radps: float) -> None:
        if self._closed:
            return
        self.commands.append((float(v_mps), float(omega_radps)))
        log.debug("null base: v=%.3f m/s omega=%.3f rad/s", v_mps, omega_radps)
