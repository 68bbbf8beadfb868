"""Session logs: everything a run saw and did, in one folder, readable after a crash.

``logs/<UTC time>-<mode>/`` holds:

- ``config.yaml``: the configuration as used;
- ``models/<sensor>.npz``: the fitted (or loaded) models;
- ``frames.tmflog``: every frame the loop processed, all sensors in processing order
  (the drivers' frame log: CRC per record, flushed per frame);
- ``decisions.jsonl``: one line per decision (``t_s``, state, command, per sensor the
  probability and zone probabilities, in simulation the true ``pose``);
- ``events.jsonl``: state changes, faults, reconnects, calibration progress;
- ``summary.json``: written at the end (``duration_s``, ``distance_m``, per sensor
  ``frames`` and ``frames_dropped``, ``faults``; in simulation ``world``, ``seed``,
  ``collisions``, ``falls``).

Every line is written whole and flushed, so after a ``kill -9`` the log replays up to its
last complete record: ``read_jsonl`` skips a torn last line (and only a last line).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from drivers.errors import FrameLogError
from drivers.framelog import FrameLogWriter
from drivers.schema import check_name
from robot_app.records import Decision, Detection, Event

log = logging.getLogger(__name__)

FRAMES = "frames.tmflog"
DECISIONS = "decisions.jsonl"
EVENTS = "events.jsonl"
SUMMARY = "summary.json"
CONFIG = "config.yaml"
MODELS = "models"


def new_session_dir(log_dir: str | Path, mode: str) -> Path:
    """A fresh ``<log_dir>/<UTC time>-<mode>`` folder (suffixed if the name is taken)."""
    root = Path(log_dir)
    check_name(mode, f"{root}", "a session mode")  # it becomes the folder's name
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S.%fZ")
    for k in range(1000):
        path = root / (f"{stamp}-{mode}" + (f"-{k}" if k else ""))
        try:
            path.mkdir(parents=True, exist_ok=False)
            return path
        except FileExistsError:
            continue
        except OSError as err:
            raise FrameLogError(f"{root}: cannot create a session log folder: {err}") from err
    raise FrameLogError(f"{root}: cannot find a free session folder name")


def _plain(v):
    """``json.dumps``'s ``default``: numpy scalars and arrays as Python numbers and lists
    (a record may carry a ``np.float32`` or ``np.int64`` from a detector or a driver)."""
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"{type(v).__name__} is not JSON serialisable")


def _finite(v):
    if isinstance(v, np.generic | np.ndarray):
        v = _plain(v)
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    return v


@contextlib.contextmanager
def _naming(path: Path):
    """An OSError from writing the log (a full disk) names the file it could not write."""
    try:
        yield
    except OSError as err:
        if err.filename:
            raise
        why = f"{err.strerror or err} (writing the session log)"
        raise OSError(err.errno, why, str(path)) from err


class _Lines:
    def __init__(self, path: Path) -> None:
        self.path = path
        self._f = open(path, "a", encoding="utf-8")

    def write(self, record: dict[str, Any]) -> None:
        try:
            line = json.dumps(record, separators=(",", ":"), allow_nan=False, default=_plain)
        except ValueError:  # a NaN or infinity somewhere: JSON has none, write null
            line = json.dumps(_finite(record), separators=(",", ":"), default=_plain)
        with _naming(self.path):
            self._f.write(line + "\n")
            self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


class SessionLog:
    """A ``SessionSink`` that writes the session folder.

    ``critical``: a write it cannot make (a full disk) ends the run, motors stopped
    first, with an error naming the file: a robot that drives on without its log loses
    what it did, and its replay."""

    critical = True

    def __init__(self, directory: Path, config: dict[str, Any], *, fsync: bool = False) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / MODELS).mkdir(exist_ok=True)
        (self.dir / CONFIG).write_text(yaml.safe_dump(config, sort_keys=False), encoding="utf-8")
        self.frames = FrameLogWriter(
            self.dir / FRAMES, metadata={"session": self.dir.name}, fsync=fsync
        )
        self._decisions = _Lines(self.dir / DECISIONS)
        self._events = _Lines(self.dir / EVENTS)
        self.closed = False

    @property
    def models_dir(self) -> Path:
        return self.dir / MODELS

    # -- SessionSink -------------------------------------------------------------------
    def start(self, info: dict[str, Any]) -> None:
        pass

    def frame(self, seq: int, frame) -> None:
        with _naming(self.frames.path):
            self.frames.write(frame)

    def detection(self, det: Detection, frame, model) -> None:
        pass

    def decision(self, dec: Decision) -> None:
        self._decisions.write(dec.to_dict())

    def event(self, ev: Event) -> None:
        self._events.write(ev.to_dict())

    def pose(self, t_s: float, pose) -> None:
        pass

    def model(self, sensor: str, model, summary: dict[str, Any]) -> None:
        pass

    def write_summary(self, summary: dict[str, Any]) -> Path:
        path = self.dir / SUMMARY
        tmp = path.with_suffix(".json.tmp")
        with _naming(path):
            tmp.write_text(json.dumps(_finite(summary), indent=2) + "\n", encoding="utf-8")
            os.replace(tmp, path)
        return path

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        for f in (self.frames, self._decisions, self._events):
            try:
                f.close()
            except OSError as err:  # a full disk must not stop the shutdown
                log.error("closing the session log: %s", err)


def check_session_dir(logdir: Path) -> None:
    """``FrameLogError`` unless ``logdir`` is an existing folder (before its contents are
    looked for: "no config.yaml" about a path that does not exist misleads)."""
    if not logdir.exists():
        raise FrameLogError(f"{logdir}: no such session folder (it does not exist)")
    if not logdir.is_dir():
        raise FrameLogError(f"{logdir}: not a session folder (it is a file)")


MAX_LINE_BYTES = 1 << 20  # a decision of several sensors is a few kB; an event less


def read_jsonl(path: Path, *, max_line_bytes: int = MAX_LINE_BYTES) -> list[dict[str, Any]]:
    """Records of a JSON-lines file; a torn *last* line (a crash mid-write) is skipped,
    a bad line before the end is an error naming the line. Read line by line with a
    bound: a line longer than ``max_line_bytes`` (a runaway or hostile tail, whatever its
    size) is damage, an error naming its line number, found without holding it."""
    path = Path(path)
    if not path.is_file():
        raise FrameLogError(f"{path}: no such file")
    out = []
    pending: tuple[int, bytes] | None = None  # a line that did not parse: torn if last
    blank: int | None = None  # the first empty line since the last record
    with path.open("rb") as f:
        number = 0
        while True:
            raw = f.readline(max_line_bytes + 1)
            if not raw:
                break
            number += 1
            if len(raw) > max_line_bytes:
                raise FrameLogError(
                    f"{path}: line {number} is longer than {max_line_bytes} bytes (damaged, "
                    "or not a session log's file)"
                )
            line = raw[:-1] if raw.endswith(b"\n") else raw
            if not line:  # empty: fine at the end, an error before a record
                blank = number if blank is None else blank
                continue
            if pending is not None:  # a bad line with more after it: not a torn tail
                raise _bad_line(path, *pending)
            if blank is not None:
                raise _bad_line(path, blank, b"")
            try:
                out.append(json.loads(line.decode("utf-8", errors="replace")))
            except json.JSONDecodeError:
                pending = (number, line)
    if pending is not None:
        log.warning("%s: skipping a torn last line (%d bytes)", path, len(pending[1]))
    return out


def _bad_line(path: Path, number: int, line: bytes) -> FrameLogError:
    try:
        json.loads(line.decode("utf-8", errors="replace"))
    except json.JSONDecodeError as err:
        return FrameLogError(f"{path}: line {number} is not JSON: {err}")
    return FrameLogError(f"{path}: line {number} is not JSON")


def read_decisions(session: Path) -> list[Decision]:
    """The session's decisions; a line with a missing key or a wrong type is a
    ``FrameLogError`` naming the file, the line and the key."""
    return _records(Path(session) / DECISIONS, Decision.from_dict)


def read_events(session: Path) -> list[Event]:
    """The session's events; errors as ``read_decisions``'s."""
    return _records(Path(session) / EVENTS, Event.from_dict)


def _records(path: Path, from_dict):
    out = []
    for i, d in enumerate(read_jsonl(path)):  # record i is line i + 1 (no line is skipped
        try:  # but a torn last one)
            out.append(from_dict(d))
        except FrameLogError as err:
            raise FrameLogError(f"{path}: line {i + 1}: {err}") from err
    return out
