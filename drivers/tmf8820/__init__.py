"""The AMS TMF8820 behind the lab's microcontroller firmware: frames, line protocol, device.

Three layers (style.md): ``protocol`` turns text lines into ``Frame`` records and back
(pure, no I/O); the transport is a pyserial object from ``serial.serial_for_url``;
``device.TMF8820`` joins them. ``fake`` is a firmware emulator on a pty for tests.
"""

from .frame import N_BINS, N_ZONES, Frame

__all__ = ["N_BINS", "N_ZONES", "Frame"]
