"""A pty pair that behaves like a USB serial device, for the device emulators.

The emulator writes to the master side; the code under test opens ``port`` with pyserial
exactly as it would open ``/dev/serial/by-id/...``: a link to the slave (``pts``) made for
this device alone, which goes away at the unplug like udev's by-id link. Closing the
master is what a USB unplug looks like to the reader (pyserial raises
``SerialException``). The kernel gives a closed pty's number to the next pty opened, so a
reader that reopened ``/dev/pts/N`` after an unplug could open another fake's device (two
readers stealing each other's bytes, in tests run side by side); through the link its
reopen fails, as it would with the cable out.

The emulator keeps no slave descriptor of its own, so it can tell whether a reader has the
port open (the master reports POLLHUP while nobody does). ``wait_for_reader`` waits for one
and then a little longer, because pyserial flushes the input buffer while it opens a port
and would throw away what was sent in that instant.
"""

from __future__ import annotations

import errno
import os
import select
import shutil
import tempfile
import termios
import threading
import time
import tty

_SETTLE_S = 0.05


class PtyDevice:
    def __init__(self) -> None:
        self._master, slave = os.openpty()
        tty.setraw(slave)
        tty.setraw(self._master)
        os.set_blocking(self._master, False)  # a write must never block while locked
        self.pts = os.ttyname(slave)
        os.close(slave)
        self._dir = tempfile.mkdtemp(prefix="ptydev-")
        self.port = os.path.join(self._dir, "tty")
        os.symlink(self.pts, self.port)
        self._lock = threading.Lock()
        self._poll = select.poll()
        self._poll.register(self._master, select.POLLHUP | select.POLLOUT)
        self.unplugged = False
        self._held: int | None = None  # a slave descriptor kept while writes are blocked

    def reader_present(self) -> bool:
        if self.unplugged:
            return False
        try:
            events = dict(self._poll.poll(0)).get(self._master, 0)
        except OSError:
            return False
        return not events & select.POLLHUP

    def wait_for_reader(self, stop: threading.Event, timeout_s: float | None = None) -> bool:
        """Block until someone opens the port (then settle); False if stopped or timed out."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not self.reader_present():
            if stop.is_set() or self.unplugged:
                return False
            if deadline is not None and time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        stop.wait(_SETTLE_S)
        return not stop.is_set()

    def write(self, data: bytes, stop: threading.Event) -> bool:
        """Write all of ``data``, waiting for a reader if there is none; False if stopped."""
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
            except BlockingIOError:
                continue
            except OSError as err:
                if err.errno == errno.EIO and not self.unplugged:
                    # the reader closed the port; a real device keeps going, so do we
                    if not self.wait_for_reader(stop):
                        return False
                    continue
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
            time.sleep(timeout_s)  # EIO: nobody has the port open yet
            return b""

    def block_writes(self) -> None:
        """From now on the code under test cannot write to the device: its writes block
        (a device that stopped taking bytes, a full adapter buffer). Suspends the slave's
        output (``tcflow TCOOFF``); the slave is held open for that, so a reader looks
        present from then on."""
        with self._lock:
            if self._held is None and not self.unplugged:
                self._held = os.open(self.port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
                termios.tcflow(self._held, termios.TCOOFF)

    def unblock_writes(self) -> None:
        """Undo ``block_writes``: the code under test's writes go through again."""
        with self._lock:
            if self._held is not None:
                termios.tcflow(self._held, termios.TCOON)
                os.close(self._held)
                self._held = None

    def unplug(self) -> None:
        """Close the master side: the reader's next read fails like a pulled cable."""
        with self._lock:
            if not self.unplugged:
                self.unplugged = True
                shutil.rmtree(self._dir, ignore_errors=True)  # the by-id link goes first
                os.close(self._master)
            if self._held is not None:
                os.close(self._held)
                self._held = None

    def close(self) -> None:
        self.unplug()
