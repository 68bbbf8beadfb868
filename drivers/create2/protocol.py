"""Open Interface bytes for the iRobot Create 2 (the subset this robot needs). Pure.

Opcodes: Start 128, Safe 131, Full 132, Drive Direct 145 (right wheel then left wheel,
signed 16-bit big-endian mm/s, -500..500), Stop 173 (ends the OI session).
"""

from __future__ import annotations

import struct

START = 128
SAFE = 131
FULL = 132
DRIVE_DIRECT = 145
STOP = 173
MAX_WHEEL_MMPS = 500
DATA_BYTES = {START: 0, SAFE: 0, FULL: 0, DRIVE_DIRECT: 4, STOP: 0}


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


class OIDecoder:
    """Bytes the robot receives -> ``(opcode, args)`` commands. Unknown opcodes are kept."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[tuple[int, tuple]]:
        self._buf += data
        out = []
        while self._buf:
            op = self._buf[0]
            need = DATA_BYTES.get(op, 0)
            if len(self._buf) < 1 + need:
                break
            body = bytes(self._buf[1 : 1 + need])
            del self._buf[: 1 + need]
            if op == DRIVE_DIRECT:
                right, left = struct.unpack(">hh", body)
                out.append((op, (left, right)))
            else:
                out.append((op, ()))
        return out
