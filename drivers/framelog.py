"""The frame log: a compact, append-only file of ``Frame`` records. Writer and reader.

Layout (all little-endian)::

    file    := header record*
    header  := b"TMFLOG\\x00\\x01"  u32 json_len  json_len bytes of UTF-8 JSON (metadata)
    record  := u32 payload_len  u32 crc32(payload)  payload
    payload := zlib(body)
    body    := u8 name_len  name (UTF-8)  f64 t_s
               u8 measurement_num  i16 temperature_c  u32 systick  u8 n_valid  u8 i2c_address
               3 x 1280 bytes: the 10 channels x 128 bins of each byte plane (low, mid, high)
               9 x u16 distances_mm  9 x u8 confidences  9 x u16 distances2_mm  9 x u8 confidences2

Counts are stored as the sensor sends them, three byte planes, which zlib squeezes well
(about 3 KB a frame instead of 5). One file may hold frames of several sensors (each
record names its sensor). Every record is written with one ``write`` and flushed, so a
``kill -9`` loses at most the record being written. The reader stops at a torn tail (a
short or corrupt *last* record), reports it in ``torn_tail``, and keeps every complete
record; a corrupt record *before* the end is an error naming its offset, since frames
after it would otherwise be lost silently. Opening an existing log to append first cuts
such a torn tail off, so appending never buries garbage in the middle.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.errors import FrameLogError
from drivers.tmf8820.frame import N_BINS, N_OBJECTS, N_ZONES, Frame

MAGIC = b"TMFLOG\x00\x01"
_REC = struct.Struct("<II")
_META = struct.Struct("<dBhIBB")
_PLANES = 3 * (N_ZONES + 1) * N_BINS
_MAX_PAYLOAD = 1 << 20


def _body(frame: Frame) -> bytes:
    name = frame.sensor.encode("utf-8")
    if len(name) > 255:
        raise FrameLogError(f"sensor name too long for the log: {frame.sensor[:40]}...")
    channels = np.vstack([frame.reference[None, :], frame.histograms]).astype("<u4")
    planes = np.stack([(channels >> (8 * p)) & 0xFF for p in range(3)]).astype(np.uint8)
    return b"".join(
        [
            bytes([len(name)]),
            name,
            _META.pack(
                frame.t_s,
                frame.measurement_num,
                frame.temperature_c,
                frame.systick,
                frame.n_valid,
                frame.i2c_address,
            ),
            planes.tobytes(),
            frame.distances_mm.astype("<u2").tobytes(),
            frame.confidences.tobytes(),
            frame.distances2_mm.astype("<u2").tobytes(),
            frame.confidences2.tobytes(),
        ]
    )


def _frame(body: bytes) -> Frame:
    n = body[0]
    name = body[1 : 1 + n].decode("utf-8")
    pos = 1 + n
    t_s, num, temp, tick, n_valid, addr = _META.unpack_from(body, pos)
    pos += _META.size
    planes = np.frombuffer(body, np.uint8, _PLANES, pos).reshape(3, N_ZONES + 1, N_BINS)
    pos += _PLANES
    counts = planes[0].astype(np.uint32) | (planes[1].astype(np.uint32) << 8)
    counts |= planes[2].astype(np.uint32) << 16
    d1 = np.frombuffer(body, "<u2", N_OBJECTS, pos)
    c1 = np.frombuffer(body, np.uint8, N_OBJECTS, pos + 2 * N_OBJECTS)
    pos += 3 * N_OBJECTS
    d2 = np.frombuffer(body, "<u2", N_OBJECTS, pos)
    c2 = np.frombuffer(body, np.uint8, N_OBJECTS, pos + 2 * N_OBJECTS)
    if pos + 3 * N_OBJECTS != len(body):
        raise ValueError("record body has the wrong length")
    return Frame(
        sensor=name,
        t_s=t_s,
        histograms=counts[1:],
        reference=counts[0],
        distances_mm=d1,
        confidences=c1,
        distances2_mm=d2,
        confidences2=c2,
        measurement_num=num,
        temperature_c=temp,
        systick=tick,
        n_valid=n_valid,
        i2c_address=addr,
    )


@dataclass
class ScanResult:
    metadata: dict
    good_end: int  # offset just after the last complete record
    torn_tail: bool


def _read_header(f, path: Path) -> tuple[dict, int]:
    head = f.read(len(MAGIC) + 4)
    if len(head) < len(MAGIC) + 4 or head[: len(MAGIC)] != MAGIC:
        raise FrameLogError(f"{path}: not a frame log (bad magic)")
    (n,) = struct.unpack("<I", head[len(MAGIC) :])
    raw = f.read(n)
    try:
        meta = json.loads(raw.decode("utf-8")) if len(raw) == n else None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise FrameLogError(f"{path}: header metadata is not JSON ({err})") from err
    if not isinstance(meta, dict):
        raise FrameLogError(f"{path}: truncated or invalid header")
    return meta, len(MAGIC) + 4 + n


def _records(f, path: Path, start: int, size: int) -> Iterator[tuple[int, bytes | None]]:
    """Yields ``(offset, body)``; ``body is None`` once, for a torn tail."""
    pos = start
    f.seek(pos)
    while pos < size:
        head = f.read(_REC.size)
        if len(head) < _REC.size:
            yield pos, None
            return
        length, crc = _REC.unpack(head)
        payload = f.read(length) if length <= _MAX_PAYLOAD else b""
        end = pos + _REC.size + length
        ok = length <= _MAX_PAYLOAD and len(payload) == length and zlib.crc32(payload) == crc
        if not ok:
            if end >= size:
                yield pos, None
                return
            raise FrameLogError(
                f"{path}: corrupt record at byte {pos} (not at the end of the file)"
            )
        try:
            body = zlib.decompress(payload)
        except zlib.error as err:
            raise FrameLogError(f"{path}: record at byte {pos} does not decompress: {err}") from err
        yield pos, body
        pos = end


class FrameLogReader:
    """Iterate the frames of a log. ``torn_tail`` is set once the end is reached."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FrameLogError(f"{self.path}: no such frame log")
        with open(self.path, "rb") as f:
            self.metadata, self._start = _read_header(f, self.path)
        self.torn_tail = False
        self.torn_at: int | None = None

    def __iter__(self) -> Iterator[Frame]:
        size = self.path.stat().st_size
        with open(self.path, "rb") as f:
            for pos, body in _records(f, self.path, self._start, size):
                if body is None:
                    self.torn_tail, self.torn_at = True, pos
                    return
                try:
                    yield _frame(body)
                except (ValueError, IndexError, UnicodeDecodeError, struct.error) as err:
                    raise FrameLogError(f"{self.path}: bad record at byte {pos}: {err}") from err

    def read_all(self) -> list[Frame]:
        return list(self)


def scan(path: str | os.PathLike) -> ScanResult:
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as f:
        meta, start = _read_header(f, path)
        good, torn = start, False
        for _pos, body in _records(f, path, start, size):
            if body is None:
                torn = True
                break
            good = f.tell()
    return ScanResult(meta, good, torn)


class FrameLogWriter:
    """Append frames to a log, one flushed ``write`` per frame. ``fsync=True`` also
    survives power loss, at a cost per frame."""

    def __init__(
        self, path: str | os.PathLike, *, metadata: dict | None = None, fsync: bool = False
    ) -> None:
        self.path = Path(path)
        self.fsync = fsync
        self.frames_written = 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists() and self.path.stat().st_size > 0:
            info = scan(self.path)
            if info.torn_tail:
                with open(self.path, "r+b") as f:
                    f.truncate(info.good_end)
            self.metadata = info.metadata
            self._f = open(self.path, "ab")
        else:
            self.metadata = dict(metadata or {})
            raw = json.dumps(self.metadata, sort_keys=True).encode("utf-8")
            self._f = open(self.path, "wb")
            self._f.write(MAGIC + struct.pack("<I", len(raw)) + raw)
            self._f.flush()

    def write(self, frame: Frame) -> None:
        if self._f.closed:
            raise FrameLogError(f"{self.path}: writer is closed")
        payload = zlib.compress(_body(frame), 1)
        self._f.write(_REC.pack(len(payload), zlib.crc32(payload)) + payload)
        self._f.flush()
        if self.fsync:
            os.fsync(self._f.fileno())
        self.frames_written += 1

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    def __enter__(self) -> FrameLogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_frames(path: str | os.PathLike, frames, *, metadata: dict | None = None) -> int:
    """Write ``frames`` to a new log at ``path``; returns how many."""
    path = Path(path)
    if path.exists():
        raise FrameLogError(f"{path}: exists; not overwriting a log")
    with FrameLogWriter(path, metadata=metadata) as w:
        for f in frames:
            w.write(f)
        return w.frames_written
