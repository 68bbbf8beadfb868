"""The one interface every drive base implements (Create 2, simulator, null).

Contract (style.md): nothing moves in a constructor or destructor; ``stop()`` and
``close()`` always leave the wheels stopped; ``close()`` is idempotent; a base is a
context manager whose exit stops the motors on every path, exceptions included. After
``close()``, ``drive`` raises ``DriverError`` and ``stop`` does nothing (the wheels were
stopped by ``close``). ``tests/drivers/contract.py`` checks all of this on a backend.

What a backend provides: ``drive(v_mps, omega_radps)`` (required; refuse non-finite
values with ``DriverError`` before sending anything: ``check_velocities``; raise
``DriverError`` once closed), and optionally ``_close()`` (release resources; the wheels
are already stopped), ``hazards()``, ``odometry()`` and ``check()`` (below). A base
reports what its own sensors see; it decides no policy.
"""

from __future__ import annotations

import abc
import logging
import math
import numbers
from dataclasses import dataclass

import numpy as np

from drivers.errors import DriverError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class WheelSpeeds:
    left_mps: float
    right_mps: float


def check_velocities(v_mps: float, omega_radps: float) -> None:
    """``DriverError`` unless both velocities are finite real numbers."""
    for name, value in (("v_mps", v_mps), ("omega_radps", omega_radps)):
        if not is_real_number(value) or not math.isfinite(value):
            raise DriverError(f"{name} must be a finite number, got {value!r}")


def is_real_number(value: object) -> bool:
    """A real number (Python or numpy), not a bool or a string."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def finite_in(name: str, value: object, lo: float, hi: float, *, lo_open: bool = False) -> float:
    """``value`` as a float if it is a finite number in ``[lo, hi]`` (``(lo, hi]`` with
    ``lo_open``); ``DriverError`` naming ``name`` otherwise (None, NaN, a string...)."""
    if not is_real_number(value):
        raise DriverError(f"{name} must be a number in [{lo}, {hi}], got {value!r}")
    value = float(value)
    low_ok = value > lo if lo_open else value >= lo
    if not (math.isfinite(value) and low_ok and value <= hi):
        bracket = "(" if lo_open else "["
        raise DriverError(f"{name} must be a finite number in {bracket}{lo}, {hi}], got {value!r}")
    return value


def wheel_speeds(v_mps: float, omega_radps: float, wheel_base_m: float) -> WheelSpeeds:
    """Differential drive: left = v - omega*b/2, right = v + omega*b/2 (omega > 0: left turn)."""
    check_velocities(v_mps, omega_radps)
    half = 0.5 * omega_radps * wheel_base_m
    return WheelSpeeds(v_mps - half, v_mps + half)


HAZARDS = (
    "bump_left",
    "bump_right",
    "wheel_drop_left",
    "wheel_drop_right",
    "cliff_left",
    "cliff_front_left",
    "cliff_front_right",
    "cliff_right",
)
"""Every hazard name a base may report, in this order."""


class DriveBase(abc.ABC):
    """A differential-drive base: velocity commands in, its own hazard sensors and
    odometry out. Subclasses implement ``drive``; see the module docstring."""

    def __init__(self) -> None:
        self._closed = False

    @abc.abstractmethod
    def drive(self, v_mps: float, omega_radps: float) -> None:
        """Command linear (m/s, forward > 0) and angular (rad/s, left > 0) velocity."""

    def stop(self) -> None:
        """Zero wheel speeds (a no-op once closed: ``close`` stopped them)."""
        if not self._closed:
            self.drive(0.0, 0.0)

    def hazards(self) -> tuple[str, ...]:
        """The hazards the base's own sensors report now, a subset of ``HAZARDS`` in its
        order (bumpers pressed, wheels dropped, cliff sensors over a drop). A base without
        such sensors reports ``()``."""
        return ()

    def odometry(self) -> tuple[float, float, float] | None:
        """``(x_m, y_m, yaw_rad)`` integrated from the base's wheel encoders since it was
        opened (x forward at the start, y to the left, yaw counter-clockwise), or None if
        the base has no encoders."""
        return None

    def check(self) -> None:  # noqa: B027 - optional hook
        """Raise ``DriverError`` (naming the device) if the base can no longer be trusted:
        its link takes no commands, or its own sensors went silent so that a bump or a
        cliff would go unseen. The runner calls it after every command; a base without
        such failure modes has nothing to check."""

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
        check_velocities(v_mps, omega_radps)
        if self._closed:
            raise DriverError("null base is closed")
        self.commands.append((float(v_mps), float(omega_radps)))
        log.debug("null base: v=%.3f m/s omega=%.3f rad/s", v_mps, omega_radps)
