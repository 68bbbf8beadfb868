"""Open Interface bytes for the iRobot Create 2 (the subset this robot needs). Pure.

Commands: Start 128, Safe 131, Full 132, Drive Direct 145 (right wheel then left wheel,
signed 16-bit big-endian mm/s, -500..500), Stream 148 (``[148][n][id 1]..[id n]``),
Pause/Resume Stream 150 (``[150][0 or 1]``), Stop 173 (ends the OI session).

The sensor stream (OI spec, "Stream"): every 15 ms the robot sends
``[19][n-bytes][id 1][data 1]..[id k][data k][checksum]``: n-bytes counts the bytes
between itself and the checksum; the checksum makes the low byte of the sum of every
byte from the header 19 to the checksum, inclusive, zero. Packets used here:

- 7, bumps and wheel drops (1 byte): bit 0 bump right, bit 1 bump left, bit 2 wheel drop
  right, bit 3 wheel drop left;
- 9, 10, 11, 12: cliff left, front left, front right, right (1 byte, 0 or 1);
- 43, 44: left and right encoder counts (signed 16-bit big-endian, wrapping).

Wheel geometry: 508.8 encoder counts a revolution of a 72 mm wheel, so one count is
``pi * 72 / 508.8`` mm (about 0.444 mm). ``StreamParser`` finds frames in any byte
stream: a frame whose checksum or layout is wrong is dropped (counted), and the parser
resynchronises on the next header byte after the bad frame's first byte.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from drivers.base import HAZARDS

START = 128
SAFE = 131
FULL = 132
DRIVE_DIRECT = 145
STREAM = 148
PAUSE_RESUME = 150
STOP = 173
MAX_WHEEL_MMPS = 500
DATA_BYTES = {START: 0, SAFE: 0, FULL: 0, DRIVE_DIRECT: 4, PAUSE_RESUME: 1, STOP: 0}

STREAM_HEADER = 19
BUMPS_WHEEL_DROPS = 7
CLIFF_LEFT, CLIFF_FRONT_LEFT, CLIFF_FRONT_RIGHT, CLIFF_RIGHT = 9, 10, 11, 12
LEFT_ENCODER, RIGHT_ENCODER = 43, 44
PACKET_BYTES = {
    BUMPS_WHEEL_DROPS: 1,
    CLIFF_LEFT: 1,
    CLIFF_FRONT_LEFT: 1,
    CLIFF_FRONT_RIGHT: 1,
    CLIFF_RIGHT: 1,
    LEFT_ENCODER: 2,
    RIGHT_ENCODER: 2,
}
_SIGNED = {LEFT_ENCODER, RIGHT_ENCODER}
STREAM_IDS = (7, 9, 10, 11, 12, 43, 44)
"""The packets ``Create2`` asks for: 17 bytes a frame, 1.1 kB/s at the 15 ms period."""
STREAM_PERIOD_S = 0.015
COUNTS_PER_REV = 508.8
WHEEL_DIAMETER_M = 0.072
M_PER_COUNT = math.pi * WHEEL_DIAMETER_M / COUNTS_PER_REV
_MAX_NBYTES = 2 * len(PACKET_BYTES) + sum(PACKET_BYTES.values())

_BITS_7 = (("bump_right", 0), ("bump_left", 1), ("wheel_drop_right", 2), ("wheel_drop_left", 3))
_CLIFFS = (
    ("cliff_left", CLIFF_LEFT),
    ("cliff_front_left", CLIFF_FRONT_LEFT),
    ("cliff_front_right", CLIFF_FRONT_RIGHT),
    ("cliff_right", CLIFF_RIGHT),
)


def clamp_wheels(left_mps: float, right_mps: float) -> tuple[int, int]:
    """mm/s for each wheel, scaled together so the faster one is within +-500.

    Scaling both (not clipping one) keeps the turn's direction and curvature.
    """
    left, right = left_mps * 1000.0, right_mps * 1000.0
    peak = max(abs(left), abs(right))
    if peak > MAX_WHEEL_MMPS:
        left, right = left * MAX_WHEEL_MMPS / peak, right * MAX_WHEEL_MMPS / peak
    return round(left), round(right)


def drive_direct(left_mmps: int, right_mmps: int) -> bytes:
    """``[145][right hi][right lo][left hi][left lo]``."""
    for v in (left_mmps, right_mmps):
        if not -MAX_WHEEL_MMPS <= v <= MAX_WHEEL_MMPS:
            raise ValueError(f"wheel speed {v} mm/s outside +-{MAX_WHEEL_MMPS}")
    return struct.pack(">Bhh", DRIVE_DIRECT, right_mmps, left_mmps)


def stream_command(packet_ids: Iterable[int] = STREAM_IDS) -> bytes:
    """``[148][n][id 1]..[id n]``: start streaming these packets every 15 ms."""
    ids = list(packet_ids)
    unknown = [i for i in ids if i not in PACKET_BYTES]
    if unknown or not ids:
        raise ValueError(f"packet ids must be some of {sorted(PACKET_BYTES)}, got {ids}")
    return bytes([STREAM, len(ids), *ids])


def pause_resume(on: bool) -> bytes:
    """``[150][1]`` resumes the stream, ``[150][0]`` pauses it."""
    return bytes([PAUSE_RESUME, 1 if on else 0])


def checksum(data: bytes) -> int:
    """The byte that makes ``sum(data) + checksum`` a multiple of 256."""
    return -sum(data) & 0xFF


def encode_stream_frame(values: Mapping[int, int]) -> bytes:
    """One stream frame holding ``values`` (packet id -> value) in the given order."""
    body = bytearray()
    for pid, value in values.items():
        n = PACKET_BYTES.get(pid)
        if n is None:
            raise ValueError(f"unknown packet id {pid}")
        fmt = ">h" if pid in _SIGNED else (">B" if n == 1 else ">H")
        if pid in _SIGNED:
            value = (int(value) + 0x8000) % 0x10000 - 0x8000  # encoders wrap
        body += bytes([pid]) + struct.pack(fmt, value)
    head = bytes([STREAM_HEADER, len(body)]) + bytes(body)
    return head + bytes([checksum(head)])


@dataclass(frozen=True)
class SensorPacket:
    """One decoded stream frame: packet id -> value (encoders signed)."""

    values: Mapping[int, int]

    def hazards(self) -> tuple[str, ...]:
        """Active hazards, named as in ``drivers.base.HAZARDS`` and in its order."""
        return hazards_of(self.values)


def hazards_of(values: Mapping[int, int]) -> tuple[str, ...]:
    """Hazard names for the packets in ``values`` (packets absent: no hazard)."""
    active = set()
    bits = values.get(BUMPS_WHEEL_DROPS, 0)
    for name, bit in _BITS_7:
        if bits >> bit & 1:
            active.add(name)
    for name, pid in _CLIFFS:
        if values.get(pid, 0):
            active.add(name)
    return tuple(h for h in HAZARDS if h in active)


@dataclass
class StreamStats:
    frames: int = 0
    bad_frames: int = 0  # checksum or layout wrong
    bytes_skipped: int = 0  # bytes dropped while looking for a header


class StreamParser:
    """Bytes from the robot -> ``SensorPacket`` frames. Never raises on bad input."""

    def __init__(self, stats: StreamStats | None = None) -> None:
        self.stats = stats if stats is not None else StreamStats()
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[SensorPacket]:
        self._buf += data
        out = []
        buf = self._buf
        while True:
            start = buf.find(STREAM_HEADER)
            if start < 0:
                self.stats.bytes_skipped += len(buf)
                buf.clear()
                break
            if start:
                self.stats.bytes_skipped += start
                del buf[:start]
            if len(buf) < 2:
                break
            n = buf[1]
            if not 0 < n <= _MAX_NBYTES:
                self._drop_one()
                continue
            if len(buf) < n + 3:
                break
            frame = bytes(buf[: n + 3])
            values = _decode_body(frame[2 : 2 + n]) if sum(frame) & 0xFF == 0 else None
            if values is None:
                self._drop_one()
                continue
            del buf[: n + 3]
            self.stats.frames += 1
            out.append(SensorPacket(values))
        return out

    def _drop_one(self) -> None:
        """A bad frame: skip its header byte and look for the next one."""
        self.stats.bad_frames += 1
        self.stats.bytes_skipped += 1
        del self._buf[:1]

    def reset(self) -> None:
        self._buf.clear()


def _decode_body(body: bytes) -> dict[int, int] | None:
    values: dict[int, int] = {}
    pos = 0
    while pos < len(body):
        pid = body[pos]
        n = PACKET_BYTES.get(pid)
        if n is None or pos + 1 + n > len(body) or pid in values:
            return None
        raw = body[pos + 1 : pos + 1 + n]
        values[pid] = struct.unpack(">h", raw)[0] if pid in _SIGNED else int.from_bytes(raw, "big")
        pos += 1 + n
    return values


def encoder_delta(new: int, old: int) -> int:
    """Counts moved from ``old`` to ``new`` across the signed 16-bit wrap."""
    return (new - old + 0x8000) % 0x10000 - 0x8000


class OIDecoder:
    """Bytes the robot receives -> ``(opcode, args)`` commands. Unknown opcodes are kept.

    Stream's arguments are its packet ids; Pause/Resume's is ``(on,)``.
    """

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[tuple[int, tuple]]:
        self._buf += data
        out = []
        while self._buf:
            op = self._buf[0]
            if op == STREAM:
                if len(self._buf) < 2 or len(self._buf) < 2 + self._buf[1]:
                    break
                n = self._buf[1]
                out.append((op, tuple(self._buf[2 : 2 + n])))
                del self._buf[: 2 + n]
                continue
            need = DATA_BYTES.get(op, 0)
            if len(self._buf) < 1 + need:
                break
            body = bytes(self._buf[1 : 1 + need])
            del self._buf[: 1 + need]
            if op == DRIVE_DIRECT:
                right, left = struct.unpack(">hh", body)
                out.append((op, (left, right)))
            elif op == PAUSE_RESUME:
                out.append((op, (body[0],)))
            else:
                out.append((op, ()))
        return out
