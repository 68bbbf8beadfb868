"""A fake Create 2 on a pty: decodes the Open Interface bytes it receives, records the
mode and wheel speeds, and sends the sensor stream the robot would send.

Once asked (Stream, opcode 148) it sends a stream frame of the requested packets every
15 ms of its clock: bumps and wheel drops, cliff sensors (knobs ``set_bump``,
``set_wheel_drop``, ``set_cliff``) and encoder counts integrated from the wheel speeds on
the same clock (508.8 counts a revolution of a 72 mm wheel, signed 16-bit, wrapping).
Like the real robot in Safe mode, a cliff or a wheel drop stops the motors and drops to
Passive, where Drive Direct is ignored until Safe or Full again (``safe_mode_reacts``).

Faults on demand: ``stop_reading()`` (the robot takes no more bytes: the driver's writes
block, as when the robot is off behind its USB adapter; ``resume_reading()`` ends it),
``silence_stream()`` (no more
stream frames, the link otherwise fine; ``resume_stream()`` sends them again),
``unplug()`` (the cable is pulled).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

from drivers.clock import Clock, MonotonicClock
from drivers.create2 import protocol as oi
from drivers.pty_device import PtyDevice

_MODES = {oi.START: "passive", oi.SAFE: "safe", oi.FULL: "full", oi.STOP: "off"}


@dataclass
class FakeCreate2State:
    """What the fake has received and what its motors and sensors do now.

    ``left_mmps``/``right_mmps`` are the motors (zeroed by Stop and by Safe mode's own
    reaction); ``last_speeds`` is the last Drive Direct received, ``(left, right)`` mm/s
    (None before the first); ``history`` every command as ``(t, opcode, args)`` on the
    fake's clock.
    """

    mode: str = "off"
    left_mmps: int = 0
    right_mmps: int = 0
    last_speeds: tuple[int, int] | None = None
    history: list = field(default_factory=list)
    unknown_opcodes: int = 0
    stream_ids: tuple[int, ...] = ()
    streaming: bool = False
    frames_sent: int = 0
    bump: tuple[bool, bool] = (False, False)  # left, right
    wheel_drop: tuple[bool, bool] = (False, False)  # left, right
    cliff: tuple[bool, bool, bool, bool] = (False, False, False, False)  # L, FL, FR, R
    left_counts: float = 0.0
    right_counts: float = 0.0

    @property
    def commands(self) -> list[tuple[int, tuple]]:
        """Every command received, ``(opcode, args)``, in order."""
        return [(op, args) for _, op, args in self.history]

    def values(self) -> dict[int, int]:
        bits = (
            int(self.bump[1])
            | int(self.bump[0]) << 1
            | int(self.wheel_drop[1]) << 2
            | int(self.wheel_drop[0]) << 3
        )
        table = {
            oi.BUMPS_WHEEL_DROPS: bits,
            oi.CLIFF_LEFT: int(self.cliff[0]),
            oi.CLIFF_FRONT_LEFT: int(self.cliff[1]),
            oi.CLIFF_FRONT_RIGHT: int(self.cliff[2]),
            oi.CLIFF_RIGHT: int(self.cliff[3]),
            oi.LEFT_ENCODER: round(self.left_counts),
            oi.RIGHT_ENCODER: round(self.right_counts),
        }
        return {pid: table[pid] for pid in self.stream_ids}


class FakeCreate2:
    """A Create 2 on a pty (``port``): ``start()`` (or ``with``) runs it, ``stop()`` ends
    it. ``state`` is a ``FakeCreate2State``; ``wait_for(predicate)`` waits until
    ``predicate(state)`` holds. The stream and the encoders run on ``clock`` (default
    the host's monotonic clock); the fake only reads it, so with a ``ManualClock`` frames
    come as its owner advances it (one frame per 15 ms step, a late one carries the whole
    step's encoder counts). ``corrupt_every`` sends every n-th frame with a bad checksum.
    """

    def __init__(
        self,
        *,
        clock: Clock | None = None,
        safe_mode_reacts: bool = True,
        corrupt_every: int = 0,
    ) -> None:
        self._clock = clock if clock is not None else MonotonicClock()
        self.safe_mode_reacts = safe_mode_reacts
        self.corrupt_every = corrupt_every
        self._pty = PtyDevice()
        self.port = self._pty.port
        self.state = FakeCreate2State()
        self._decoder = oi.OIDecoder()
        self._stop = threading.Event()
        self._cond = threading.Condition()
        self._reading = True
        self.stream_silent = False
        self._t_motion = self._clock.now()
        self._threads = [
            threading.Thread(target=self._run, name="fake-create2", daemon=True),
            threading.Thread(target=self._emit, name="fake-create2-stream", daemon=True),
        ]

    def start(self) -> FakeCreate2:
        for t in self._threads:
            t.start()
        return self

    # -- knobs -------------------------------------------------------------------------
    def set_bump(self, left: bool, right: bool) -> None:
        with self._cond:
            self.state.bump = (bool(left), bool(right))

    def set_wheel_drop(self, left: bool, right: bool) -> None:
        with self._cond:
            self.state.wheel_drop = (bool(left), bool(right))
            self._safety()

    def set_cliff(
        self,
        left: bool = False,
        front_left: bool = False,
        front_right: bool = False,
        right: bool = False,
    ) -> None:
        with self._cond:
            self.state.cliff = (bool(left), bool(front_left), bool(front_right), bool(right))
            self._safety()

    # -- faults ------------------------------------------------------------------------
    def stop_reading(self) -> None:
        """Take no more bytes: what was received stays the last command, and the driver's
        next write blocks (until its write timeout)."""
        self._reading = False
        self._pty.block_writes()

    def resume_reading(self) -> None:
        """Take bytes again (what the driver wrote meanwhile and gave up on is gone)."""
        self._pty.unblock_writes()
        self._reading = True

    def silence_stream(self) -> None:
        """Send no more stream frames (the motors and the command link go on)."""
        self.stream_silent = True

    def resume_stream(self) -> None:
        """Send stream frames again (if it was asked for one)."""
        self.stream_silent = False

    def unplug(self) -> None:
        """Pull the cable: the driver's next read or write fails."""
        self._pty.unplug()

    # -- the robot ---------------------------------------------------------------------
    def _safety(self) -> None:
        """Safe mode: a cliff or a wheel drop stops the motors, the OI goes Passive."""
        s = self.state
        if self.safe_mode_reacts and s.mode == "safe" and (any(s.cliff) or any(s.wheel_drop)):
            self._integrate()
            s.mode, s.left_mmps, s.right_mmps = "passive", 0, 0

    def _integrate(self) -> None:
        """Encoder counts for the motion since the last call, on the fake's clock."""
        now = self._clock.now()
        dt = max(0.0, now - self._t_motion)
        self._t_motion = now
        per_mm = 1.0 / (oi.M_PER_COUNT * 1000.0)
        s = self.state
        s.left_counts = _wrap(s.left_counts + s.left_mmps * dt * per_mm)
        s.right_counts = _wrap(s.right_counts + s.right_mmps * dt * per_mm)

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self._reading or self._pty.unplugged:
                self._stop.wait(0.02)
                continue
            data = self._pty.read(0.1)
            if not data:
                continue
            with self._cond:
                now = self._clock.now()
                for op, args in self._decoder.feed(data):
                    self._command(now, op, args)
                self._cond.notify_all()

    def _command(self, now: float, op: int, args: tuple) -> None:
        s = self.state
        s.history.append((now, op, args))
        if op in _MODES:
            self._integrate()
            s.mode = _MODES[op]
            if op == oi.STOP:
                s.left_mmps = s.right_mmps = 0
                s.streaming = False
            self._safety()
        elif op == oi.DRIVE_DIRECT:
            s.last_speeds = args
            if s.mode in ("safe", "full"):
                self._integrate()
                s.left_mmps, s.right_mmps = args
        elif op == oi.STREAM:
            if s.mode != "off" and all(pid in oi.PACKET_BYTES for pid in args):
                s.stream_ids, s.streaming = args, bool(args)
        elif op == oi.PAUSE_RESUME:
            s.streaming = bool(args[0]) and bool(s.stream_ids) and s.mode != "off"
        else:
            s.unknown_opcodes += 1

    def _emit(self) -> None:
        next_t = self._clock.now() + oi.STREAM_PERIOD_S
        # the host's clock: sleep to the due time (one wakeup a frame); any other clock
        # is looked at every 5 ms
        slice_s = math.inf if isinstance(self._clock, MonotonicClock) else 0.005
        while not self._stop.is_set():
            now = self._clock.now()
            if now < next_t:
                self._stop.wait(min(next_t - now, slice_s))
                continue
            next_t = max(next_t + oi.STREAM_PERIOD_S, now)
            with self._cond:
                if not self.state.streaming or self.stream_silent or self._pty.unplugged:
                    continue
                self._integrate()
                frame = oi.encode_stream_frame(self.state.values())
                self.state.frames_sent += 1
                n = self.state.frames_sent
                self._cond.notify_all()
            if self.corrupt_every and n % self.corrupt_every == 0:
                frame = frame[:-1] + bytes([(frame[-1] + 1) & 0xFF])
            if self._pty.reader_present() and not self._pty.write(frame, self._stop):
                return

    def wait_for(self, predicate, timeout_s: float = 2.0) -> bool:
        """Wait until ``predicate(state)`` holds."""
        with self._cond:
            return self._cond.wait_for(lambda: predicate(self.state), timeout=timeout_s)

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            if t.is_alive():
                t.join(timeout=2.0)
        self._pty.close()

    def __enter__(self) -> FakeCreate2:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def _wrap(counts: float) -> float:
    """Keep counts in the signed 16-bit range the robot reports (it wraps)."""
    return (counts + 32768.0) % 65536.0 - 32768.0
