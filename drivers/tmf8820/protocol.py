"""The lab firmware's text stream: lines <-> ``Frame`` records. Pure: no I/O, no clock.

Stream (sensor-facts.md): 1,000,000 baud, lines end with ``\\n`` (``\\r\\n`` tolerated).
A frame is 30 ``#Raw`` lines, sub-packets 0..29, then one ``#Obj`` line:

- ``#Raw,<addr>,<n>,<v0>,...,<v127>``: channel ``n % 10`` (0 = reference, 1..9 = zones),
  byte plane ``n // 10`` (low, middle, high); a bin's count is ``lo + 256*mid + 65536*hi``.
- ``#Obj,<addr>,<result_number>,<temperature_C>,<n_valid>,<systick>,`` then 36
  ``<distance_mm>,<confidence>`` pairs: pairs 0..8 are the first object of zones 1..9,
  pairs 18..26 the second object.

A frame ends on its ``#Obj`` line and pairs it with the 30 sub-packets just before it.
Missing, repeated, out-of-order or malformed sub-packets, and lines whose I2C address
(7-bit) differs from the frame's sub-packet 0, drop the frame (counted); the
parser then resynchronises on the next sub-packet 0. Start-up lines (``#Vers``,
``FW downloaded``, ``Active range``) are skipped, ``#Err`` lines counted and logged.
Nothing here raises on bad input: every problem is counted in ``ParserStats``.
"""

from __future__ import annotations

import functools
import logging
import re
from dataclasses import dataclass

import numpy as np

from drivers.tmf8820.frame import N_BINS, N_OBJECTS, N_ZONES, Frame

log = logging.getLogger(__name__)

N_SUBPACKETS = 30
N_CHANNELS = 10
RAW_FIELDS = 3 + N_BINS
OBJ_FIELDS = 6 + 2 * 36
MAX_LINE_BYTES = 2048  # a #Raw line is at most ~530 bytes, an #Obj line ~480
INFO_PREFIXES = ("#Vers", "FW downloaded", "Active range")
STARTUP_LINES = ("#Vers,1.0.0.0", "FW downloaded", "Active range: 6E")
_SECOND_OBJECT_PAIR = 18


# -- encoding ----------------------------------------------------------------------
def encode_frame(frame: Frame) -> list[str]:
    """The 31 lines (without line endings) the firmware sends for ``frame``."""
    channels = np.vstack([frame.reference[None, :], frame.histograms]).astype(np.uint32)
    planes = [(channels >> (8 * p)) & 0xFF for p in range(3)]
    addr = frame.i2c_address
    lines = []
    for n in range(N_SUBPACKETS):
        values = planes[n // N_CHANNELS][n % N_CHANNELS]
        lines.append(f"#Raw,{addr},{n}," + ",".join(map(str, values.tolist())))
    pairs = np.zeros((36, 2), dtype=np.int64)
    pairs[:N_OBJECTS, 0] = frame.distances_mm
    pairs[:N_OBJECTS, 1] = frame.confidences
    pairs[_SECOND_OBJECT_PAIR : _SECOND_OBJECT_PAIR + N_OBJECTS, 0] = frame.distances2_mm
    pairs[_SECOND_OBJECT_PAIR : _SECOND_OBJECT_PAIR + N_OBJECTS, 1] = frame.confidences2
    head = [addr, frame.measurement_num, frame.temperature_c, frame.n_valid, frame.systick]
    lines.append("#Obj," + ",".join(map(str, head + pairs.ravel().tolist())))
    return lines


def encode_stream(frames, *, startup: bool = True) -> bytes:
    """Bytes of a whole stream (start-up lines first), ``\\n``-terminated."""
    lines = list(STARTUP_LINES) if startup else []
    for f in frames:
        lines.extend(encode_frame(f))
    return ("\n".join(lines) + "\n").encode("ascii")


# -- decoding ----------------------------------------------------------------------
@dataclass
class ParserStats:
    """What the parser has seen. ``frames_dropped`` counts frames lost to bad input."""

    frames: int = 0
    frames_dropped: int = 0
    bad_lines: int = 0
    resyncs: int = 0
    err_lines: int = 0
    info_lines: int = 0
    overlong_lines: int = 0


class LineSplitter:
    """Bytes -> complete lines, with a bounded buffer.

    ``readline`` on a serial port returns partial lines at its timeout, so the device keeps
    its own buffer here. A line longer than ``MAX_LINE_BYTES`` is discarded up to its end
    and counted: a flood of garbage without newlines cannot grow memory.
    """

    def __init__(self, stats: ParserStats, max_line: int = MAX_LINE_BYTES) -> None:
        self._buf = bytearray()
        self._discarding = False
        self._max = max_line
        self.stats = stats

    def feed(self, data: bytes) -> list[bytes]:
        lines = []
        start = 0
        while True:
            nl = data.find(b"\n", start)
            if nl < 0:
                break
            chunk = data[start:nl]
            if self._discarding:
                self._discarding = False
            elif len(self._buf) + len(chunk) > self._max:
                self.stats.overlong_lines += 1
            else:
                self._buf += chunk
                lines.append(bytes(self._buf))
            self._buf.clear()
            start = nl + 1
        rest = data[start:]
        if not self._discarding:
            if len(self._buf) + len(rest) > self._max:
                self.stats.overlong_lines += 1
                self._buf.clear()
                self._discarding = True
            else:
                self._buf += rest
        return lines

    def reset(self) -> None:
        self._buf.clear()
        self._discarding = False


class FrameAssembler:
    """Lines -> frames. ``feed(line, t_s)`` returns a ``Frame`` when one completes."""

    def __init__(self, sensor: str = "s0", stats: ParserStats | None = None) -> None:
        self.sensor = sensor
        self.stats = stats if stats is not None else ParserStats()
        self._planes = np.zeros((3, N_CHANNELS, N_BINS), dtype=np.uint32)
        self._next = 0  # next expected sub-packet; 30 = waiting for #Obj
        self._synced = True  # False after a fault, until a sub-packet 0 arrives
        self._addr = -1  # the I2C address of the frame being assembled

    def reset(self) -> None:
        """Forget any partial frame (after a reconnect)."""
        self._next = 0
        self._synced = True

    def _drop(self, why: str) -> None:
        if self._next > 0:
            self.stats.frames_dropped += 1
            log.debug("%s: frame dropped (%s)", self.sensor, why)
        if self._synced:
            self.stats.resyncs += 1
        self._next = 0
        self._synced = False

    def feed(self, raw: bytes | str, t_s: float) -> Frame | None:
        if isinstance(raw, bytes):
            if raw.startswith(b"#Raw,") and self._raw_fast(raw):
                return None
            try:
                line = raw.decode("ascii")
            except UnicodeDecodeError:
                self.stats.bad_lines += 1
                self._drop("undecodable line")
                return None
        else:
            line = raw
        line = line.rstrip("\r")
        if not line:
            return None
        if line.startswith("#Raw,"):
            self._raw(line)
            return None
        if line.startswith("#Obj,"):
            return self._obj(line, t_s)
        if line.startswith("#Err"):
            self.stats.err_lines += 1
            log.warning("%s: sensor reported %s", self.sensor, line[:80])
            self._drop("#Err line")
            return None
        if line.startswith(INFO_PREFIXES):
            self.stats.info_lines += 1
            log.info("%s: %s", self.sensor, line[:80])
            return None
        self.stats.bad_lines += 1
        self._drop("unknown line")
        return None

    def _raw_fast(self, raw: bytes) -> bool:
        """A well-formed ``#Raw`` line as bytes, taken without decoding: True if taken.

        Accepts a subset of what ``_raw`` accepts (only unsigned fields, every check
        passed) with the same result; anything else returns False untouched, for the
        general path to parse and count. Saves about a third of a line's parse.
        """
        if _RAW_FAST.fullmatch(raw) is None:
            return False
        parsed = np.fromstring(raw[5:].rstrip(b"\r"), dtype=np.int64, sep=",")
        if not (parsed[1] < N_SUBPACKETS and parsed[0] <= 127 and parsed[2:].max() <= 255):
            return False
        self._subpacket(int(parsed[1]), int(parsed[0]), parsed[2:])
        return True

    def _raw(self, line: str) -> None:
        parsed = _parse_ints(line, RAW_FIELDS)
        if parsed is None or not 0 <= parsed[1] < N_SUBPACKETS or not 0 <= parsed[0] <= 127:
            self.stats.bad_lines += 1  # 7-bit I2C address, sub-packet 0..29
            self._drop("malformed #Raw")
            return
        values = parsed[2:]
        if values.min() < 0 or values.max() > 255:
            self.stats.bad_lines += 1
            self._drop("#Raw value out of 0..255")
            return
        self._subpacket(int(parsed[1]), int(parsed[0]), values)

    def _subpacket(self, n: int, addr: int, values: np.ndarray) -> None:
        """A valid sub-packet ``n`` from ``addr``: place it, or drop the frame it breaks."""
        if n == 0:
            if self._next > 0:
                self._drop("sub-packet 0 before the frame ended")
            self._synced = True
            self._addr = addr
        elif not self._synced:
            return  # waiting for sub-packet 0
        elif n != self._next:
            self._drop(f"sub-packet {n} where {self._next} was due")
            return
        elif addr != self._addr:  # two devices' lines interleaved, or a damaged field
            self.stats.bad_lines += 1
            self._drop(f"sub-packet {n} from address {addr}, the frame's is {self._addr}")
            return
        self._planes[n // N_CHANNELS, n % N_CHANNELS] = values
        self._next = n + 1

    def _obj(self, line: str, t_s: float) -> Frame | None:
        if self._next != N_SUBPACKETS:
            if self._synced or self._next > 0:
                self._drop("#Obj before all 30 sub-packets")
            self._next = 0
            self._synced = False
            return None
        parsed = _parse_ints(line, OBJ_FIELDS)
        if parsed is None:
            self.stats.bad_lines += 1
            self._drop("malformed #Obj")
            return None
        addr, num, temp, n_valid, tick = (int(v) for v in parsed[:5])
        pairs = parsed[5:].reshape(36, 2)
        first = pairs[:N_OBJECTS]
        second = pairs[_SECOND_OBJECT_PAIR : _SECOND_OBJECT_PAIR + N_OBJECTS]
        ok = (
            0 <= num <= 255
            and 0 <= n_valid <= 255
            and 0 <= tick < 2**32
            and -128 <= temp <= 255
            and pairs[:, 0].min() >= 0
            and pairs[:, 0].max() <= 0xFFFF
            and pairs[:, 1].min() >= 0
            and pairs[:, 1].max() <= 255
        )
        if not ok or addr != self._addr:
            self.stats.bad_lines += 1
            self._drop("#Obj value out of range" if not ok else f"#Obj from address {addr}")
            return None
        p = self._planes
        counts = p[0] | (p[1] << 8) | (p[2] << 16)
        self._next = 0
        self.stats.frames += 1
        return Frame(
            sensor=self.sensor,
            t_s=t_s,
            histograms=counts[1:],
            reference=counts[0],
            distances_mm=first[:, 0],
            confidences=first[:, 1],
            distances2_mm=second[:, 0],
            confidences2=second[:, 1],
            measurement_num=num,
            temperature_c=temp,
            systick=tick,
            n_valid=n_valid,
            i2c_address=addr,
        )


# Strict decimal fields only: int() would also take "1_0", " 12" or "+3" from a damaged
# line. One compiled pattern per field count checks the whole line in one call (the
# per-field Python loop it replaces cost ~0.5 ms of CPU per frame in each reader thread).
_FIELD = r"(?:-[0-9]{1,11}|[0-9]{1,12})"


# The fast path's #Raw line (bytes): unsigned fields only, the same field count and
# digit limit, the same tolerated trailing \r (the general path strips them all).
_RAW_FAST = re.compile(rb"#Raw(?:,[0-9]{1,12}+){%d}\r*" % (RAW_FIELDS - 1))


@functools.cache
def _line_pattern(n_fields: int) -> re.Pattern[str]:
    return re.compile(rf"[^,]*(?:,{_FIELD}){{{n_fields - 1}}}", re.ASCII)


def _parse_ints(line: str, n_fields: int) -> np.ndarray | None:
    """The integer fields after the tag, or None if the count or any field is wrong."""
    if _line_pattern(n_fields).fullmatch(line) is None:
        return None
    if n_fields == 1:
        return np.empty(0, dtype=np.int64)
    # The pattern has checked every field, so the C parser reads them all.
    return np.fromstring(line.partition(",")[2], dtype=np.int64, sep=",")


def parse_stream(data: bytes, sensor: str = "s0") -> tuple[list[Frame], ParserStats]:
    """Every frame in a byte string (for tests, tools and benchmarks)."""
    stats = ParserStats()
    splitter = LineSplitter(stats)
    asm = FrameAssembler(sensor, stats)
    frames = []
    for line in splitter.feed(data):
        f = asm.feed(line, 0.0)
        if f is not None:
            frames.append(f)
    return frames, stats


__all__ = [
    "N_ZONES",
    "FrameAssembler",
    "LineSplitter",
    "ParserStats",
    "encode_frame",
    "encode_stream",
    "parse_stream",
]
