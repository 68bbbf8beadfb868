"""The messages between ``RerunSink`` (the robot's process) and its view process.

One message is one ``Connection.send_bytes`` payload::

    b"RV1\\0" | header length (uint32, little-endian) | header (JSON, UTF-8) | array bytes

The header is ``{"kind": str, "fields": {...}, "arrays": [[name, dtype, shape], ...]}``;
the arrays' raw bytes follow in that order, C order, little-endian, of the plain numeric
dtypes in ``DTYPES`` only. No pickle: a message can only ever become JSON values and
numpy arrays of numbers. ``decode`` refuses anything else with ``ViewMessageError``
naming what was wrong (bad magic, a kind this end does not know, a dtype outside the
list, sizes that do not add up).

No rerun here: both ends import this module.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drivers.errors import RobotError

MAGIC = b"RV1\0"
_HEAD = struct.Struct("<4sI")
MAX_HEADER_BYTES = 1 << 20
MAX_ARRAYS = 16
MAX_DIMS = 4
DTYPES = frozenset({"|b1", "|u1", "<u2", "<u4", "<u8", "|i1", "<i2", "<i4", "<i8", "<f4", "<f8"})

# parent -> view process
TO_VIEW = frozenset(
    {
        "open",
        "start",
        "frame",
        "detection",
        "decision",
        "event",
        "pose",
        "model",
        "model_view",
        "local_map",
        "close",
    }
)
# view process -> parent
FROM_VIEW = frozenset({"ready", "failed", "error", "closed"})


class ViewMessageError(RobotError, ValueError):
    """A message between the robot's process and its view process is malformed."""


@dataclass(frozen=True)
class Message:
    kind: str
    fields: dict[str, Any] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)


def _plain(v: Any) -> Any:
    """JSON for what ``json`` does not know: numpy scalars and arrays, paths."""
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, Path):
        return str(v)
    raise TypeError(f"{type(v).__name__} is not a plain value")


def encode(
    kind: str, fields: dict[str, Any] | None = None, arrays: dict[str, Any] | None = None
) -> bytes:
    """One message as bytes (see the module docstring)."""
    if kind not in TO_VIEW and kind not in FROM_VIEW:
        raise ViewMessageError(f"view message: unknown kind {kind!r}")
    specs = []
    blobs = []
    for name, value in (arrays or {}).items():
        a = np.asarray(value)
        if a.dtype.byteorder == ">":
            a = a.astype(a.dtype.newbyteorder("<"))
        a = np.ascontiguousarray(a)
        if a.dtype.str not in DTYPES:
            raise ViewMessageError(
                f"view message {kind!r}: array {name!r} has dtype {a.dtype}; "
                f"only plain numbers are sent ({sorted(DTYPES)})"
            )
        specs.append([str(name), a.dtype.str, list(a.shape)])
        blobs.append(a.tobytes())
    try:
        header = json.dumps(
            {"kind": kind, "fields": fields or {}, "arrays": specs}, default=_plain
        ).encode()
    except (TypeError, ValueError) as err:
        raise ViewMessageError(f"view message {kind!r}: {err}") from err
    if len(header) > MAX_HEADER_BYTES:
        raise ViewMessageError(
            f"view message {kind!r}: header of {len(header)} bytes > {MAX_HEADER_BYTES}"
        )
    return b"".join([_HEAD.pack(MAGIC, len(header)), header, *blobs])


def decode(data: bytes, kinds: frozenset[str] = TO_VIEW) -> Message:
    """Bytes -> ``Message``; ``kinds``: the kinds this end accepts."""
    buf = memoryview(data)
    if len(buf) < _HEAD.size:
        raise ViewMessageError(f"view message: {len(buf)} bytes, shorter than its header")
    magic, n = _HEAD.unpack_from(buf)
    if magic != MAGIC:
        raise ViewMessageError(f"view message: bad magic {bytes(magic)!r}, expected {MAGIC!r}")
    if n > MAX_HEADER_BYTES or _HEAD.size + n > len(buf):
        raise ViewMessageError(
            f"view message: header length {n} does not fit the {len(buf)} bytes received"
        )
    try:
        head = json.loads(bytes(buf[_HEAD.size : _HEAD.size + n]))
    except (UnicodeDecodeError, ValueError) as err:
        raise ViewMessageError(f"view message: header is not JSON: {err}") from err
    if not isinstance(head, dict) or set(head) != {"kind", "fields", "arrays"}:
        raise ViewMessageError("view message: header must hold exactly kind, fields, arrays")
    kind, fields, specs = head["kind"], head["fields"], head["arrays"]
    if not isinstance(kind, str) or kind not in kinds:
        raise ViewMessageError(f"view message: unknown kind {kind!r}; known: {sorted(kinds)}")
    if not isinstance(fields, dict):
        raise ViewMessageError(f"view message {kind!r}: fields must be an object")
    if not isinstance(specs, list) or len(specs) > MAX_ARRAYS:
        raise ViewMessageError(f"view message {kind!r}: arrays must be a list of <= {MAX_ARRAYS}")
    arrays: dict[str, np.ndarray] = {}
    offset = _HEAD.size + n
    for spec in specs:
        name, dtype, shape = _array_spec(kind, spec)
        count = math.prod(shape)
        size = count * np.dtype(dtype).itemsize
        if offset + size > len(buf):
            raise ViewMessageError(
                f"view message {kind!r}: array {name!r} {dtype}{tuple(shape)} needs {size} "
                f"bytes, {len(buf) - offset} left"
            )
        arrays[name] = np.frombuffer(buf, dtype, count, offset).reshape(shape)
        offset += size
    if offset != len(buf):
        raise ViewMessageError(
            f"view message {kind!r}: {len(buf) - offset} bytes after the last array"
        )
    return Message(kind, fields, arrays)


def _array_spec(kind: str, spec: Any) -> tuple[str, str, list[int]]:
    ok = isinstance(spec, list) and len(spec) == 3
    if ok:
        name, dtype, shape = spec
        ok = (
            isinstance(name, str)
            and isinstance(dtype, str)
            and isinstance(shape, list)
            and len(shape) <= MAX_DIMS
            and all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape)
        )
    if not ok:
        raise ViewMessageError(f"view message {kind!r}: bad array entry {spec!r}")
    if dtype not in DTYPES:
        raise ViewMessageError(
            f"view message {kind!r}: array {name!r} has dtype {dtype!r}, not a plain number"
        )
    return name, dtype, shape
