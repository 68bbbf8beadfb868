"""A fake Create 2 on a pty: decodes the Open Interface bytes, records mode and wheels."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

from drivers.clock import Clock, MonotonicClock
from drivers.create2 import protocol as oi
from drivers.pty_device import PtyDevice

_MODES = {oi.START: "passive", oi.SAFE: "safe", oi.FULL: "full", oi.STOP: "off"}


@dataclass
class FakeCreate2State:
    mode: str = "off"
    left_mmps: int = 0
    right_mmps: int = 0
    history: list = field(default_factory=list)  # (t, opcode, args)
    unknown_opcodes: int = 0


class FakeCreate2:
    """A Create 2 on a pty: decodes the Open Interface bytes a ``Create2`` sends and
    records them in ``state`` (mode, wheel speeds, ``history`` of ``(t, opcode, args)``
    stamped with ``clock``). ``wait_for(predicate)`` waits for a state."""

    def __init__(self, *, clock: Clock | None = None) -> None:
        self._clock = clock if clock is not None else MonotonicClock()
        self._pty = PtyDevice()
        self.port = self._pty.port
        self.state = FakeCreate2State()
        self._decoder = oi.OIDecoder()
        self._stop = threading.Event()
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="fake-create2", daemon=True)

    def start(self) -> FakeCreate2:
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            data = self._pty.read(0.02)
            if not data:
                continue
            now = self._clock.now()
            with self._cond:
                for op, args in self._decoder.feed(data):
                    self.state.history.append((now, op, args))
                    if op in _MODES:
                        self.state.mode = _MODES[op]
                    elif op == oi.DRIVE_DIRECT:
                        self.state.left_mmps, self.state.right_mmps = args
                    else:
                        self.state.unknown_opcodes += 1
                self._cond.notify_all()

    def wait_for(self, predicate, timeout_s: float = 2.0) -> bool:
        """Wait until ``predicate(state)`` holds."""
        with self._cond:
            return self._cond.wait_for(lambda: predicate(self.state), timeout=timeout_s)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._pty.close()

    def __enter__(self) -> FakeCreate2:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
