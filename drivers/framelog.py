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

Counts are stored as the sensor sends them, three byte planes (24 bits, as on the wire),
which zlib squeezes well (about 1.6-3 KB a frame instead of 5). A frame with a count above
2^24 - 1, or a field that does not fit its slot, is refused at write time with
``FrameLogError``; nothing is ever stored cut short. One file may hold frames of several
sensors (each record names its sensor).

A record is *valid* if its length lies in ``[_MIN_PAYLOAD, _MAX_PAYLOAD]``, it ends within
the file and its CRC matches. Every record is written with one ``write`` and flushed, so a
``kill -9`` loses at most the record being written. Reading:

- an invalid record with no valid record anywhere after it (scanned byte by byte) is a
  *torn tail* (a cut write, or the zeros a power loss leaves): the reader stops there,
  sets ``torn_tail`` and ``torn_at`` and keeps every record before it;
- an invalid record with a valid one after it is *corruption*: ``FrameLogError`` naming
  the byte offset of the damage and of the next valid record. ``recover(src, dst)``
  copies every valid record to a new log and reports what it skipped.

Opening a log to append cuts a torn tail (and nothing else: the bytes cut hold no valid
record); a log corrupt before its end is refused, never cut.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivers.errors import FrameLogError
from drivers.tmf8820.frame import N_BINS, N_OBJECTS, N_ZONES, Frame

MAGIC = b"TMFLOG\x00\x01"
_REC = struct.Struct("<II")
_META = struct.Struct("<dBhIBB")
_META_FIELDS = (
    ("measurement_num", 0, 0xFF),
    ("temperature_c", -(1 << 15), (1 << 15) - 1),
    ("systick", 0, 0xFFFFFFFF),
    ("n_valid", 0, 0xFF),
    ("i2c_address", 0, 0xFF),
)
_PLANES = 3 * (N_ZONES + 1) * N_BINS
_MAX_COUNT = (1 << 24) - 1
_MIN_PAYLOAD = 8  # no zlib stream of a body is shorter; a zero-filled tail has length 0
_MAX_PAYLOAD = 1 << 20
_SCAN_CHUNK = 1 << 22


def _check_fits(frame: Frame) -> None:
    for name, lo, hi in _META_FIELDS:
        value = getattr(frame, name)
        if not isinstance(value, int | np.integer) or not lo <= value <= hi:
            raise FrameLogError(
                f"frame of {frame.sensor!r}: {name}={value!r} does not fit the log "
                f"(an integer in [{lo}, {hi}])"
            )
    for name, arr in (("reference", frame.reference), ("histograms", frame.histograms)):
        if arr.size and int(arr.max()) > _MAX_COUNT:
            where = np.unravel_index(int(arr.argmax()), arr.shape)
            raise FrameLogError(
                f"frame of {frame.sensor!r}: {name}{list(map(int, where))} = {int(arr.max())} "
                f"exceeds the 24-bit counts the sensor sends and the log stores (max {_MAX_COUNT})"
            )


def _body(frame: Frame) -> bytes:
    name = frame.sensor.encode("utf-8")
    if len(name) > 255:
        raise FrameLogError(f"sensor name too long for the log: {frame.sensor[:40]}...")
    _check_fits(frame)
    channels = np.vstack([frame.reference[None, :], frame.histograms]).astype("<u4")
    planes = np.stack([(channels >> (8 * p)) & 0xFF for p in range(3)]).astype(np.uint8)
    return b"".join(
        [
            bytes([len(name)]),
            name,
            _META.pack(
                float(frame.t_s),
                int(frame.measurement_num),
                int(frame.temperature_c),
                int(frame.systick),
                int(frame.n_valid),
                int(frame.i2c_address),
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


def _decode(path: Path, pos: int, payload: bytes) -> Frame:
    """The frame of a valid (CRC-checked) record; its content must parse too."""
    try:
        return _frame(zlib.decompress(payload))
    except (zlib.error, ValueError, IndexError, UnicodeDecodeError, struct.error) as err:
        raise FrameLogError(f"{path}: bad record at byte {pos}: {err}") from err


@dataclass
class ScanResult:
    metadata: dict
    good_end: int  # offset just after the last valid record
    torn_tail: bool
    records: int = 0


def _read_header(f, path: Path) -> tuple[dict, int]:
    f.seek(0)
    head = f.read(len(MAGIC) + 4)
    if len(head) < len(MAGIC) + 4 or head[: len(MAGIC)] != MAGIC:
        raise FrameLogError(f"{path}: not a frame log (bad magic at byte 0)")
    (n,) = struct.unpack("<I", head[len(MAGIC) :])
    if n > _MAX_PAYLOAD:
        raise FrameLogError(f"{path}: header at byte 0 claims {n} bytes of metadata")
    raw = f.read(n)
    try:
        meta = json.loads(raw.decode("utf-8")) if len(raw) == n else None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise FrameLogError(f"{path}: header metadata at byte 12 is not JSON ({err})") from err
    if not isinstance(meta, dict):
        raise FrameLogError(f"{path}: truncated or invalid header at byte 0")
    return meta, len(MAGIC) + 4 + n


def _valid_at(f, pos: int, size: int) -> bytes | None:
    """The payload of the record at ``pos`` if it is valid, else None."""
    if pos + _REC.size > size:
        return None
    f.seek(pos)
    length, crc = _REC.unpack(f.read(_REC.size))
    if not _MIN_PAYLOAD <= length <= _MAX_PAYLOAD or pos + _REC.size + length > size:
        return None
    payload = f.read(length)
    return payload if len(payload) == length and zlib.crc32(payload) == crc else None


def _next_valid(f, start: int, size: int) -> int | None:
    """Offset of the first valid record at or after ``start`` (any alignment), or None.

    Lengths at every offset are computed with numpy; only offsets whose length is
    plausible get their CRC checked, so a scan costs about a read of the file.
    """
    pos = start
    while pos + _REC.size <= size:
        f.seek(pos)
        chunk = f.read(min(_SCAN_CHUNK, size - pos))
        b = np.frombuffer(chunk, np.uint8).astype(np.uint32)
        m = len(b) - 3
        if m <= 0:
            return None
        lengths = b[:m] | (b[1 : m + 1] << 8) | (b[2 : m + 2] << 16) | (b[3 : m + 3] << 24)
        offsets = pos + np.arange(m, dtype=np.int64)
        plausible = (lengths >= _MIN_PAYLOAD) & (lengths <= _MAX_PAYLOAD)
        plausible &= offsets + _REC.size + lengths <= size
        for k in np.flatnonzero(plausible):
            q = pos + int(k)
            if _valid_at(f, q, size) is not None:
                return q
        pos += m
    return None


def _records(f, path: Path, start: int, size: int) -> Iterator[tuple[int, bytes | None]]:
    """Yields ``(offset, payload)`` of valid records; ``payload is None`` once, for a torn
    tail. Raises ``FrameLogError`` at an invalid record that a valid one follows."""
    pos = start
    while pos < size:
        payload = _valid_at(f, pos, size)
        if payload is None:
            later = _next_valid(f, pos + 1, size)
            if later is None:
                yield pos, None
                return
            raise FrameLogError(
                f"{path}: corrupt record at byte {pos} (a valid record follows at byte "
                f"{later}); drivers.framelog.recover() copies the valid records to a new log"
            )
        yield pos, payload
        pos += _REC.size + len(payload)


class FrameLogReader:
    """Iterate the frames of a log. ``torn_tail`` (and ``torn_at``, its byte offset) are
    set once the end is reached."""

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
            for pos, payload in _records(f, self.path, self._start, size):
                if payload is None:
                    self.torn_tail, self.torn_at = True, pos
                    return
                yield _decode(self.path, pos, payload)

    def read_all(self) -> list[Frame]:
        return list(self)


def scan(path: str | os.PathLike) -> ScanResult:
    """Check every record (CRC and content). Raises ``FrameLogError`` on corruption before
    the end; a torn tail is reported in the result."""
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as f:
        meta, start = _read_header(f, path)
        good, torn, n = start, False, 0
        for pos, payload in _records(f, path, start, size):
            if payload is None:
                torn = True
                break
            _decode(path, pos, payload)
            good, n = pos + _REC.size + len(payload), n + 1
    return ScanResult(meta, good, torn, n)


@dataclass(frozen=True)
class RecoveryReport:
    """What ``recover`` did. ``skipped`` holds ``(start, end)`` byte ranges of ``src``
    that held no valid record (damage, or a torn tail when it ends at the file's end)."""

    src: Path
    dst: Path
    frames: int
    skipped: tuple[tuple[int, int], ...] = field(default_factory=tuple)
    header_damaged: bool = False

    @property
    def bytes_skipped(self) -> int:
        return sum(b - a for a, b in self.skipped)


def recover(src: str | os.PathLike, dst: str | os.PathLike) -> RecoveryReport:
    """Copy every valid record of ``src`` into a new log ``dst``, skipping damage.

    A damaged header is replaced by one with empty metadata (reported). A record whose
    CRC is valid but whose content does not decode is skipped like damage. ``src`` is
    only read; ``dst`` must not exist.
    """
    src, dst = Path(src), Path(dst)
    if not src.is_file():
        raise FrameLogError(f"{src}: no such frame log")
    if dst.exists():
        raise FrameLogError(f"{dst}: exists; not overwriting a log")
    size = src.stat().st_size
    skipped: list[tuple[int, int]] = []
    frames = 0
    with open(src, "rb") as f:
        try:
            meta, pos = _read_header(f, src)
            damaged = False
        except FrameLogError:
            meta, pos, damaged = {}, 0, True
        with FrameLogWriter(dst, metadata={**meta, "recovered_from": str(src)}) as w:
            while pos < size:
                payload = _valid_at(f, pos, size)
                frame = None
                if payload is not None:
                    try:
                        frame = _frame(zlib.decompress(payload))
                    except (zlib.error, ValueError, IndexError, UnicodeDecodeError, struct.error):
                        frame = None
                if frame is not None:
                    w.write(frame)
                    frames += 1
                    pos += _REC.size + len(payload)
                    continue
                later = _next_valid(f, pos + 1, size)
                end = size if later is None else later
                if skipped and skipped[-1][1] == pos:
                    skipped[-1] = (skipped[-1][0], end)
                else:
                    skipped.append((pos, end))
                pos = end
    return RecoveryReport(src, dst, frames, tuple(skipped), damaged)


class FrameLogWriter:
    """Append frames to a log, one flushed ``write`` per frame. ``fsync=True`` also
    survives power loss, at a cost per frame.

    Opening an existing log checks it: a torn tail is cut (it holds no valid record);
    corruption before the end raises ``FrameLogError`` and leaves the file as it was.
    """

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
