"""A fake TMF8820 + lab firmware on a pty: the exact text stream, at a frame rate.

Frames come from a list (a log, an import) or a callable ``frame_source(i) -> Frame``
(for example the simulator's emulator). Fault knobs, seeded and counted:
``garbage_rate`` (random bytes between lines), ``truncate_rate`` (a line cut short),
``drop_subpacket_rate`` (a sub-packet left out); and on demand ``stall(seconds)``
(``None``: until ``resume()``), ``repeat_last()`` (a hung sensor that sends its last
frame again and again, byte for byte, until ``resume()``), ``flood(factor)`` (``factor``
times the frame rate), ``inject(bytes)``, ``unplug()``. ``baud`` paces the bytes like
the real 1 Mbaud link (``None``: as fast as the reader takes them). With
``wait_for_reader`` (default) the firmware starts when a reader opens the port, so tests
see every byte; without it, it starts at once, like a board that was already running (the
reader then resyncs).

Pacing (``fps``) and ``stall`` run on ``clock`` (``drivers.clock``; default the host's
monotonic clock). The fake only reads the clock, never moves it: it waits (on host time,
in short slices) until the clock reaches the next frame's due time, so with a
``ManualClock`` it sends at the simulated rate its owner sets by advancing the clock.
``baud`` pacing stays on host time: it models bytes on a real wire.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence

import numpy as np

from drivers.clock import Clock, MonotonicClock
from drivers.pty_device import PtyDevice
from drivers.tmf8820.frame import Frame
from drivers.tmf8820.protocol import STARTUP_LINES, encode_frame

log = logging.getLogger(__name__)


class FakeTMF8820:
    """The lab firmware on a pty: sends ``frames`` (a list, or ``i -> Frame | None``; None
    ends the stream) as the exact text stream at ``fps`` frames a second on ``clock``,
    with the fault knobs above. ``port`` is the path a ``TMF8820`` opens; ``start()`` (or
    ``with``) runs it, ``stop()`` ends it and closes the pty; ``frames_sent`` and
    ``faults`` count what it did, ``finished`` is set when the stream ended."""

    def __init__(
        self,
        frames: Sequence[Frame] | Callable[[int], Frame | None],
        *,
        fps: float | None = 4.0,
        baud: int | None = None,
        startup: bool = True,
        loop: bool = False,
        wait_for_reader: bool = True,
        garbage_rate: float = 0.0,
        truncate_rate: float = 0.0,
        drop_subpacket_rate: float = 0.0,
        seed: int = 0,
        clock: Clock | None = None,
    ) -> None:
        self._source = frames
        self._clock = clock if clock is not None else MonotonicClock()
        self.fps = fps
        self.baud = baud
        self.startup = startup
        self.loop = loop
        self.wait_for_reader = wait_for_reader
        self.garbage_rate = garbage_rate
        self.truncate_rate = truncate_rate
        self.drop_subpacket_rate = drop_subpacket_rate
        self._rng = np.random.default_rng(seed)
        self._pty = PtyDevice()
        self.port = self._pty.port
        self._stop = threading.Event()
        self._stall_until = 0.0
        self._repeating = False
        self._last_bytes: bytes | None = None
        self._inject: list[bytes] = []
        self._lock = threading.Lock()
        self.frames_sent = 0
        self.faults = {"garbage": 0, "truncated": 0, "dropped_subpacket": 0}
        self.finished = threading.Event()
        self._thread = threading.Thread(
            target=self._run, name=f"fake-tmf8820-{self.port}", daemon=True
        )

    # -- control ---------------------------------------------------------------------
    def start(self) -> FakeTMF8820:
        self._thread.start()
        return self

    def stall(self, seconds: float | None) -> None:
        """Send nothing for ``seconds`` on the fake's clock (a hung microcontroller);
        ``None``: until ``resume()``."""
        self._stall_until = float("inf") if seconds is None else self._clock.now() + seconds

    def repeat_last(self) -> None:
        """From the next frame on, send the last frame sent again, byte for byte (same
        result number, systick and counts), at the same rate, until ``resume()``."""
        self._repeating = True

    def resume(self) -> None:
        """End a ``stall`` or ``repeat_last``: fresh frames again."""
        self._stall_until = 0.0
        self._repeating = False

    def flood(self, factor: float) -> None:
        """Send ``factor`` times as many frames a second (new ones, as fast as paced)."""
        if self.fps:
            self.fps *= factor

    def inject(self, data: bytes) -> None:
        """Send ``data`` before the next frame."""
        with self._lock:
            self._inject.append(data)

    def unplug(self) -> None:
        self._pty.unplug()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._pty.close()

    def __enter__(self) -> FakeTMF8820:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- the firmware ----------------------------------------------------------------
    def _frame(self, i: int) -> Frame | None:
        if callable(self._source):
            return self._source(i)
        if not self._source:
            return None
        if i >= len(self._source):
            if not self.loop:
                return None
            i %= len(self._source)
        return self._source[i]

    def _send(self, data: bytes) -> bool:
        if self.baud:
            ok = True
            step = 512
            for k in range(0, len(data), step):
                part = data[k : k + step]
                ok = self._pty.write(part, self._stop)
                if not ok:
                    return False
                time.sleep(len(part) * 10 / self.baud)  # 8N1: 10 bits a byte
            return ok
        return self._pty.write(data, self._stop)

    def _lines(self, frame: Frame) -> list[bytes]:
        out = []
        lines = encode_frame(frame)
        drop = -1
        if self.drop_subpacket_rate and self._rng.random() < self.drop_subpacket_rate:
            drop = int(self._rng.integers(0, 30))
            self.faults["dropped_subpacket"] += 1
        for k, line in enumerate(lines):
            if k == drop:
                continue
            b = line.encode("ascii")
            if self.truncate_rate and self._rng.random() < self.truncate_rate:
                b = b[: int(self._rng.integers(0, len(b)))]
                self.faults["truncated"] += 1
            if self.garbage_rate and self._rng.random() < self.garbage_rate:
                n = int(self._rng.integers(1, 64))
                b = self._rng.integers(0, 256, n, dtype=np.uint8).tobytes() + b
                self.faults["garbage"] += 1
            out.append(b + b"\n")
        return out

    def _run(self) -> None:
        try:
            if self.wait_for_reader and not self._pty.wait_for_reader(self._stop):
                return
            if self.startup:
                if not self._send(("\n".join(STARTUP_LINES) + "\n").encode()):
                    return
            i = 0
            next_t = self._clock.now()
            while not self._stop.is_set():
                self._wait_until(None)
                # the clock as this frame goes out, read before its bytes can reach a
                # reader: what the reader does next (advance the clock) cannot change
                # when the following frame is due
                now = self._clock.now()
                with self._lock:
                    pending, self._inject = self._inject, []
                for data in pending:
                    if not self._send(data):
                        return
                if self._repeating and self._last_bytes is not None:
                    data = self._last_bytes
                else:
                    frame = self._frame(i)
                    if frame is None:
                        break
                    data = self._last_bytes = b"".join(self._lines(frame))
                    i += 1
                if not self._send(data):
                    return
                self.frames_sent += 1
                if self.fps:
                    next_t += 1.0 / self.fps
                    if next_t > now:
                        self._wait_until(next_t)
                    else:  # far behind: the pace restarts from this frame's send time
                        next_t = now
        finally:
            self.finished.set()

    def _wait_until(self, t: float | None) -> None:
        """Wait until the clock reads ``t`` (None: the end of the stall, which ``resume``
        may bring forward); host-time slices, so ``stop()`` is never held up and a manual
        clock is only ever moved by its owner."""
        # the host's clock moves by itself: sleep to the due time (a stall in slices, so
        # that resume() ends it); any other clock is looked at in 10 ms slices
        whole = t is not None and isinstance(self._clock, MonotonicClock)
        while not self._stop.is_set():
            left = (self._stall_until if t is None else t) - self._clock.now()
            if left <= 0:
                return
            self._stop.wait(left if whole else min(left, 0.01))
