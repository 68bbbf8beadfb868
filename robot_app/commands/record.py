"""``robot-app record``: capture a labelled dataset with a real TMF8820, for ``robot-app eval``.

The sensor's port comes from ``--port URL`` (``/dev/ttyACM0``, a pty path, any pyserial
URL) or from ``--config FILE``, a YAML file whose ``sensors[0].port`` (or top-level
``port``) names it; ``sensors[0].roll_deg`` (default 0) is the mount's roll, used to
locate objects by zone column. For example::

    sensors:
      - {port: /dev/ttyACM0, roll_deg: 0}

It asks for the surface and the object (``none`` for the bare surface; then the distance
to the object in metres, blank if unknown), then captures one frame each time you press
Enter (``l`` + Enter: new labels; ``q`` or end of input: finish). Each capture is a frame
that arrived after you pressed Enter. Bare-surface captures alternate between the ``fit``
and ``test`` splits per surface (the paper fits on half); object captures are ``test``.
For a cliff study label the captures at the edge ``cliff`` with their distance to the
edge, and pass ``--kind cliff`` (or ``forward``, ``topdown``) so that ``eval`` sets the
paper's figures beside yours. Every capture is appended to ``frames.tmflog`` and
``labels.jsonl`` at once, so an interrupted session loses nothing; recording into an
existing dataset continues it.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from pathlib import Path

from drivers.errors import ConfigError, DriverError, FrameLogError
from drivers.framelog import FrameLogReader, FrameLogWriter
from drivers.schema import load_yaml
from robot_app.evaluation.datasets import (
    EMPTY,
    FRAMES_FILE,
    LABELS_FILE,
    label_row,
    read_labels,
)

FRESH_TIMEOUT_S = 5.0


def add_parser(sub) -> None:
    p = sub.add_parser(
        "record",
        help="capture a labelled dataset with the real sensor (prompts for labels)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--config", type=Path, help="YAML with sensors[0].port (or port)")
    src.add_argument("--port", help="the sensor's serial port or pyserial URL")
    p.add_argument("--out", type=Path, required=True, help="dataset directory")
    p.add_argument(
        "--kind",
        choices=("recorded", "forward", "topdown", "cliff"),
        default="recorded",
        help="which of the paper's studies this redoes: eval then shows the paper's figures",
    )
    p.add_argument("--baud", type=int, default=1_000_000, help="serial baud rate (1000000)")
    p.add_argument(
        "--timeout", type=float, default=FRESH_TIMEOUT_S, help="seconds to wait for a frame"
    )
    p.set_defaults(run=run)


def read_config(path: Path) -> tuple[str, float]:
    """``(port, roll_deg)`` from a YAML config; a clear ``ConfigError`` otherwise."""
    data = load_yaml(path, "config")
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping with sensors[0].port or port")
    sensors = data.get("sensors")
    entry = data
    where = "port"
    if sensors is not None:
        if not isinstance(sensors, list) or not sensors or not isinstance(sensors[0], dict):
            raise ConfigError(f"{path}: sensors: expected a list of mappings")
        entry, where = sensors[0], "sensors[0].port"
    port = entry.get("port")
    if not isinstance(port, str) or not port:
        raise ConfigError(f"{path}: {where}: expected the sensor's port (a string)")
    roll = entry.get("roll_deg", 0.0)
    if not isinstance(roll, int | float) or not math.isfinite(roll):
        raise ConfigError(f"{path}: roll_deg: expected a number of degrees, got {roll!r}")
    return port, float(roll)


def _ask(prompt: str, current: str | None) -> str | None:
    """A line from the user; blank keeps ``current``; ``None`` at end of input."""
    shown = f" [{current}]" if current else ""
    try:
        ans = input(f"{prompt}{shown}: ").strip()
    except EOFError:
        return None
    return ans or current or ""


def _labels(state: dict) -> bool:
    """Ask for surface, object, distance; False at end of input."""
    while True:
        s = _ask("surface", state.get("surface"))
        if s is None:
            return False
        if s:
            break
        print("a surface name is needed (e.g. tile)")
    obj = _ask("object (none = bare surface)", state.get("object") or EMPTY)
    if obj is None:
        return False
    dist = None
    if obj != EMPTY:
        while True:
            d = _ask("distance to the object in m (blank: unknown)", None)
            if d is None:
                return False
            if not d:
                break
            try:
                dist = float(d)
                if not 0 < dist < 10:
                    raise ValueError
                break
            except ValueError:
                print(f"not a distance in metres: {d!r}")
    state.update(surface=s, object=obj, distance_m=dist)
    return True


def _existing(out: Path) -> list[dict]:
    """The label rows of a dataset being continued, checked against its frame log."""
    rows = read_labels(out / LABELS_FILE)
    frames = FrameLogReader(out / FRAMES_FILE) if (out / FRAMES_FILE).exists() else None
    n = sum(1 for _ in frames) if frames is not None else 0
    if n != len(rows):
        raise FrameLogError(
            f"{out}: {n} frames but {len(rows)} label rows; fix or move the dataset first"
        )
    return rows


def _fresh_frame(sensor, timeout_s: float):
    """The first frame completed after now (the firmware streams; older ones are stale)."""
    t_req = time.monotonic()
    deadline = t_req + timeout_s
    while True:
        frame = sensor.read_frame(timeout_s=max(0.05, deadline - time.monotonic()))
        if frame.t_s >= t_req:
            return frame
        if time.monotonic() > deadline:
            from drivers.errors import SensorTimeout

            raise SensorTimeout(f"no fresh frame within {timeout_s:.1f} s")


def run(args: argparse.Namespace) -> int:
    from drivers.tmf8820.device import TMF8820
    from robot_app.commands import common

    common.check_min("--baud", args.baud, 0, strict=True)
    common.check_min("--timeout", args.timeout, 0, strict=True)
    if args.config is not None:
        port, roll = read_config(args.config)
    else:
        port, roll = args.port, 0.0
    out: Path = args.out
    rows: list[dict] = []
    if (out / LABELS_FILE).exists():
        rows = _existing(out)
        print(f"continuing {out}: {len(rows)} captures so far")
    out.mkdir(parents=True, exist_ok=True)
    counts = Counter((r["surface"], r["object"]) for r in rows)
    empties = Counter(r["surface"] for r in rows if r["object"] == EMPTY)
    meta = {"kind": args.kind, "roll_deg": roll, "port": port, "generator": "robot-app record"}
    try:
        sensor = TMF8820(port, baudrate=args.baud)
    except DriverError as err:
        print(f"robot-app: error: {err}", file=sys.stderr)
        return 3
    n = len(rows)
    state: dict = {}
    try:
        with (
            sensor,
            FrameLogWriter(out / FRAMES_FILE, metadata=meta) as log_,
            open(out / LABELS_FILE, "a", encoding="utf-8") as labels,
        ):
            if not _labels(state):
                print("no labels given; nothing captured")
                return 0
            while True:
                try:
                    cmd = input("Enter: capture, l: new labels, q: quit > ").strip().lower()
                except EOFError:
                    break
                if cmd == "q":
                    break
                if cmd == "l":
                    if not _labels(state):
                        break
                    continue
                if cmd:
                    print(f"unknown command {cmd!r}")
                    continue
                frame = _fresh_frame(sensor, args.timeout)
                s, o = state["surface"], state["object"]
                split = "test"
                if o == EMPTY:
                    split = "fit" if empties[s] % 2 == 0 else "test"
                    empties[s] += 1
                log_.write(frame)
                row = label_row(n, s, o, state["distance_m"], split)
                labels.write(json.dumps(row, sort_keys=True) + "\n")
                labels.flush()
                n += 1
                counts[(s, o)] += 1
                print(f"capture {n}: {s} / {o} ({split}); {counts[(s, o)]} of this label")
    except DriverError as err:
        print(f"robot-app: sensor error: {err}; {n} captures kept in {out}", file=sys.stderr)
        return 3
    print(f"{n} captures in {out}")
    for (s, o), k in sorted(counts.items()):
        print(f"  {s:<18} {o:<14} {k}")
    return 0
