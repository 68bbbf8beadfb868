"""``Frame``: one complete measurement of one TMF8820 in 3x3 mode."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from drivers.errors import ProtocolError

N_ZONES = 9
N_BINS = 128
N_OBJECTS = 9  # first-object (and second-object) result pairs used in 3x3 mode

_ARRAYS = {
    "histograms": ((N_ZONES, N_BINS), np.uint32),
    "reference": ((N_BINS,), np.uint32),
    "distances_mm": ((N_OBJECTS,), np.uint16),
    "confidences": ((N_OBJECTS,), np.uint8),
    "distances2_mm": ((N_OBJECTS,), np.uint16),
    "confidences2": ((N_OBJECTS,), np.uint8),
}


@dataclass(frozen=True, eq=False)
class Frame:
    """One measurement: 9 zone histograms, the reference histogram and the results.

    Attributes
    ----------
    sensor : str
        The sensor's name from the config (every TMF8820 reports I2C address 65).
    t_s : float
        The capturing clock's time (``drivers.clock``: the host's monotonic clock on the
        robot, simulated time in simulation) when the frame completed (its ``#Obj`` line
        arrived). A frame log keeps it as recorded.
    histograms : uint32 (9, 128)
        Zone histograms, zones 1..9 in firmware channel order (24-bit counts).
    reference : uint32 (128,)
        Channel 0, the internal reference pulse.
    distances_mm, confidences : uint16 (9,), uint8 (9,)
        First object per zone (0 mm / 0 confidence: nothing found).
    distances2_mm, confidences2 : uint16 (9,), uint8 (9,)
        Second object per zone.
    measurement_num : int
        The sensor's 8-bit result number (wraps at 256).
    temperature_c, systick, n_valid, i2c_address : int
        As reported on the ``#Obj`` line.

    Arrays are converted to the documented dtype and made read-only.
    """

    sensor: str
    t_s: float
    histograms: np.ndarray
    reference: np.ndarray
    distances_mm: np.ndarray
    confidences: np.ndarray
    distances2_mm: np.ndarray = field(default_factory=lambda: np.zeros(N_OBJECTS, np.uint16))
    confidences2: np.ndarray = field(default_factory=lambda: np.zeros(N_OBJECTS, np.uint8))
    measurement_num: int = 0
    temperature_c: int = 0
    systick: int = 0
    n_valid: int = 0
    i2c_address: int = 65

    def __post_init__(self) -> None:
        for name, (shape, dtype) in _ARRAYS.items():
            raw = np.asarray(getattr(self, name))
            if raw.shape != shape:
                raise ProtocolError(f"Frame.{name} must have shape {shape}, got {raw.shape}")
            info = np.iinfo(dtype)
            if raw.size and (raw.min() < info.min or raw.max() > info.max):
                raise ProtocolError(f"Frame.{name} values do not fit {np.dtype(dtype).name}")
            arr = np.array(raw, dtype=dtype)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def same_measurement(self, other: Frame) -> bool:
        """True if every measured field (all but ``sensor`` and ``t_s``) is identical."""
        return all(np.array_equal(getattr(self, n), getattr(other, n)) for n in _ARRAYS) and all(
            getattr(self, n) == getattr(other, n)
            for n in ("measurement_num", "temperature_c", "systick", "n_valid", "i2c_address")
        )


def stack_histograms(frames: list[Frame]) -> np.ndarray:
    """``(n, 9, 128)`` uint32 histograms of a list of frames."""
    if not frames:
        return np.zeros((0, N_ZONES, N_BINS), np.uint32)
    return np.stack([f.histograms for f in frames])


def stack_distances(frames: list[Frame]) -> np.ndarray:
    """``(n, 9)`` first-object distances in mm of a list of frames."""
    if not frames:
        return np.zeros((0, N_OBJECTS), np.uint16)
    return np.stack([f.distances_mm for f in frames])
