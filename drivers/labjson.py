"""Importer for the lab's public JSON captures (the format of the shared plane sweep).

One JSON list (optionally gzip-compressed, ``.json.gz``); each element is one capture:
``hists`` 9x128, ``reference_hist`` 128, ``distances`` a one-element list with the parsed
``#Obj`` line (``depths_1``, ``confs_1``, ``depths_2``, ``confs_2``, ``measurement_num``,
``temperature``, ``num_valid_results``, ``tick``, ``I2C_address``), and optional
bookkeeping (``dist_to_plane`` metres, ``pose`` 4x4, ``time_captured``, ``joint_angles``).
A malformed capture raises ``FrameLogError`` naming the file, the capture and the key.

The read is bounded: at most ``max_bytes`` (default 256 MB, about 14,000 captures) of
text, and a file that is not text (a NUL byte: ``/dev/zero``, a binary file) or does not
start like a JSON list is refused within its first chunk, naming the file.
"""

from __future__ import annotations

import gzip
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.errors import FrameLogError, ProtocolError
from drivers.tmf8820.frame import Frame


@dataclass(frozen=True)
class LabCapture:
    """A capture: its ``frame`` and the lab's ground truth, where the file has it."""

    frame: Frame
    dist_to_plane_m: float | None
    pose: np.ndarray | None


MAX_BYTES = 256 << 20
_CHUNK = 1 << 20


def read_lab_json(
    path: str | Path, *, sensor: str = "lab", max_bytes: int = MAX_BYTES
) -> list[LabCapture]:
    """Read every capture of a lab JSON file, in file order.

    ``t_s`` of each frame is its index in seconds (the file's own times are wall-clock
    strings, not host monotonic time).
    """
    path = Path(path)
    try:
        text = _read_text(path, max_bytes)
        data = json.loads(text)
    except (OSError, EOFError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise FrameLogError(f"{path}: cannot read lab JSON ({err})") from err
    if not isinstance(data, list):
        raise FrameLogError(f"{path}: expected a JSON list of captures, got {type(data).__name__}")
    return [_capture(path, i, c, sensor) for i, c in enumerate(data)]


def _read_text(path: Path, max_bytes: int) -> str:
    """The file's text, refusing binary data and anything above ``max_bytes`` early."""
    opener = gzip.open if path.suffix == ".gz" else open
    parts, total = [], 0
    with opener(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            if not parts:
                head = chunk.lstrip(b"\xef\xbb\xbf \t\r\n")
                if head and head[:1] != b"[":
                    raise FrameLogError(
                        f"{path}: cannot read lab JSON (a list of captures starts with '[', "
                        f"this file with {head[:8]!r})"
                    )
            nul = chunk.find(b"\x00")
            if nul >= 0:
                raise FrameLogError(f"{path}: binary data (a NUL byte at byte {total + nul})")
            total += len(chunk)
            if total > max_bytes:
                raise FrameLogError(
                    f"{path}: larger than {max_bytes} bytes; not reading a capture file that big"
                )
            parts.append(chunk)
    return b"".join(parts).decode("utf-8")


def _capture(path: Path, i: int, c: object, sensor: str) -> LabCapture:
    where = f"{path}: capture {i}"
    if not isinstance(c, dict):
        raise FrameLogError(f"{where}: expected an object, got {type(c).__name__}")
    try:
        obj = c["distances"][0]
        frame = Frame(
            sensor=sensor,
            t_s=float(i),
            histograms=_ints(c["hists"], where, "hists"),
            reference=_ints(c["reference_hist"], where, "reference_hist"),
            distances_mm=_ints(obj["depths_1"], where, "distances[0].depths_1"),
            confidences=_ints(obj["confs_1"], where, "distances[0].confs_1"),
            distances2_mm=_ints(obj["depths_2"], where, "distances[0].depths_2"),
            confidences2=_ints(obj["confs_2"], where, "distances[0].confs_2"),
            measurement_num=int(obj["measurement_num"]),
            temperature_c=int(obj["temperature"]),
            systick=int(obj["tick"]),
            n_valid=int(obj["num_valid_results"]),
            i2c_address=int(obj["I2C_address"]),
        )
    except KeyError as err:
        raise FrameLogError(f"{where}: missing key {err}") from err
    except (IndexError, TypeError, ValueError, ProtocolError) as err:
        raise FrameLogError(f"{where}: {err}") from err
    dist = c.get("dist_to_plane")
    if dist is not None and not (isinstance(dist, int | float) and math.isfinite(dist)):
        raise FrameLogError(f"{where}: dist_to_plane must be a number, got {dist!r}")
    pose = c.get("pose")
    if pose is not None:
        try:
            pose = np.asarray(pose, dtype=np.float64).reshape(4, 4)
        except (TypeError, ValueError) as err:
            raise FrameLogError(f"{where}: pose must be 4x4 numbers ({err})") from err
    return LabCapture(frame=frame, dist_to_plane_m=None if dist is None else float(dist), pose=pose)


def _ints(value: object, where: str, key: str) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype.kind not in "iu":
        raise FrameLogError(f"{where}: {key} must hold integers, got {arr.dtype}")
    return arr
