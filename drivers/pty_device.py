"""A pty pair that behaves like a USB serial device, for the device emulators.

The emulator writes to the master side; the code under test opens ``port`` (the slave's
path) with pyserial exactly as it would open ``/dev/ttyACM0``. Closing the master is what
a USB unplug looks like to the reader (pyserial raises ``SerialException``).
"""

from __future__ import annotations

import os
import select
import threading
import tty


class PtyDevice:
    """Owns a pty pair. ``write`` blocks politely (select with a stop check)."""

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        tty.setraw(self._master)
        self.port = os.ttyname(self._slave)
        self._lock = threading.Lock()
        self.unplugged = False

    def write(self, data: bytes, stop: threading.Event) -> bool:
        """Write all of ``data``; False if stopped or unplugged first."""
        view = memoryview(data)
        while view:
            if stop.is_set() or self.unplugged:
                return False
            try:
                _, w, _ = select.select([], [self._master], [], 0.05)
                if not w:
                    continue
                with self._lock:
                    if self.unplugged:
                        return False
                    n = os.write(self._master, view[:4096])
            except OSError:
                return False
            view = view[n:]
        return True

    def read(self, timeout_s: float = 0.05) -> bytes:
        """Bytes the code under test wrote to the device (for fakes that listen)."""
        if self.unplugged:
            return b""
        try:
            r, _, _ = select.select([self._master], [], [], timeout_s)
            return os.read(self._master, 4096) if r else b""
        except OSError:
            return b""

    def unplug(self) -> None:
        """Close the master side: the reader's next read fails like a pulled cable."""
        with self._lock:
            if not self.unplugged:
                self.unplugged = True
                os.close(self._master)

    def close(self) -> None:
        self.unplug()
        try:
            os.close(self._slave)
        except OSError:
            pass
