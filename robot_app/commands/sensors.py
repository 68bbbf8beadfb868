"""``robot-app sensors``: set a robot's distance sensors up and check each mount's roll.

Lists the configured sensors, shows each one's live zones (the on-sensor distance of
every zone, laid out as the zones look out through the sensor for the configured roll),
then walks you through a check per sensor: keep its view clear, then cover the LEFT half
of its view (left as seen from behind the sensor, looking the way it looks; a hand or a
card 1-3 cm in front of it). The zones whose floor return vanished are compared with the
ones the configured ``roll_deg`` puts on the left: PASS, or FAIL with the roll that
explains what was seen. ``--rerun`` also streams the frames to the viewer.

Exit codes: 0 every check passed (or ``--no-check``), 1 a check failed, 2 a usage or
config error, 3 a sensor could not be opened or read.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from drivers.errors import ConfigError, DriverError
from drivers.tmf8820.zones import N_ZONES, zone_centres_deg, zone_grid

SIDE_DEG = 3.0  # a zone whose centre is this far left (right) of the axis is on that side
DROP_FRACTION = 0.5  # a zone "dropped" when it lost at least this share of its floor return
NEAR_BINS = 16  # bins before this (< ~5 cm) hold the cover's own return, not the floor's
QUARTER_ROLLS = (0.0, 90.0, 180.0, -90.0)


# -- the check, pure -------------------------------------------------------------------
@dataclass(frozen=True)
class RollCheck:
    """What covering the left half of one sensor's view showed.

    ``drop`` (9,) is each zone's lost share of its floor return (nan: the zone saw no
    floor return while clear); ``dropped`` the zones that lost at least
    ``DROP_FRACTION``; ``expected_left``/``expected_right`` the zones the configured roll
    puts on each side; ``matching_rolls`` the quarter-turn rolls whose left side is
    exactly what dropped (the right side not).
    """

    sensor: str
    roll_deg: float
    drop: np.ndarray
    dropped: tuple[int, ...]
    expected_left: tuple[int, ...]
    expected_right: tuple[int, ...]
    passed: bool
    matching_rolls: tuple[float, ...]

    @property
    def message(self) -> str:
        left = _zones(self.expected_left)
        if self.passed:
            return (
                f"PASS: zones {_zones(self.dropped)} dropped; roll_deg {self.roll_deg:g} puts "
                f"{left} on the left"
            )
        if not self.dropped:
            return (
                "FAIL: no zone lost its floor return; was the left half of the view covered "
                "(1-3 cm in front of the sensor)?"
            )
        hint = (
            "; the config's roll_deg should be "
            + " or ".join(f"{r:g}" for r in self.matching_rolls)
            if self.matching_rolls
            else "; no quarter-turn roll explains this: cover exactly one half and retry"
        )
        return (
            f"FAIL: zones {_zones(self.dropped)} dropped, but roll_deg {self.roll_deg:g} puts "
            f"{left} on the left and {_zones(self.expected_right)} on the right{hint}"
        )


def _zones(z: Sequence[int]) -> str:
    return "{" + ", ".join(str(int(v)) for v in sorted(z)) + "}" if len(z) else "{}"


def side_zones(roll_deg: float) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The zones looking left and right of the sensor's axis for a mount's roll (from the
    zone table's centres; any roll, not only quarter turns)."""
    az = zone_centres_deg(roll_deg)[:, 0]
    left = tuple(int(z) for z in np.flatnonzero(az > SIDE_DEG))
    right = tuple(int(z) for z in np.flatnonzero(az < -SIDE_DEG))
    return left, right


def floor_return_drop(before: np.ndarray, after: np.ndarray, sigma: float = 5.0) -> np.ndarray:
    """Per zone, the share of the clear view's floor return that is gone after covering.

    ``before``, ``after``: raw histograms ``(n, 9, bins)``. Each histogram's ambient level
    is removed; the floor return is the clear mean's bins (from ``NEAR_BINS`` on) within
    half of its peak; the drop is ``1 - after / before`` summed over those bins, in
    [0, 1] (nan where the clear view had no return: a peak under five times the shot
    noise of the ambient level)."""
    from robot_app.detection.ambient import ambient_level  # not the whole package

    b, a = (np.asarray(x, float) for x in (before, after))
    if b.ndim != 3 or a.ndim != 3 or b.shape[1:] != a.shape[1:] or len(b) == 0 or len(a) == 0:
        raise ValueError(
            f"expected two stacks of histograms (n, zones, bins), got {b.shape} and {a.shape}"
        )
    amb_b = ambient_level(b, sigma)
    net_b = np.clip(b - amb_b[..., None], 0, None).mean(axis=0)
    noise = 5.0 * np.sqrt(amb_b.mean(axis=0) + 1.0)  # a return stands out of shot noise
    net_a = np.clip(a - ambient_level(a, sigma)[..., None], 0, None).mean(axis=0)
    out = np.full(b.shape[1], np.nan)
    for z in range(b.shape[1]):
        far = net_b[z, NEAR_BINS:]
        if far.size == 0 or far.max() <= noise[z]:
            continue  # no floor return to lose
        window = far >= 0.5 * far.max()
        base = far[window].sum()
        got = net_a[z, NEAR_BINS:][window].sum()
        out[z] = float(np.clip(1.0 - got / base, 0.0, 1.0))
    return out


def check_roll(
    before: np.ndarray, after: np.ndarray, roll_deg: float, *, sensor: str = ""
) -> RollCheck:
    """Clear frames, frames with the left half covered, the configured roll -> verdict."""
    drop = floor_return_drop(before, after)
    dropped = tuple(int(z) for z in np.flatnonzero(np.nan_to_num(drop) >= DROP_FRACTION))
    left, right = side_zones(roll_deg)

    def explains(lft, rgt) -> bool:
        return bool(lft) and set(lft) <= set(dropped) and not set(rgt) & set(dropped)

    matching = tuple(r for r in QUARTER_ROLLS if explains(*side_zones(r)))
    return RollCheck(
        sensor, float(roll_deg), drop, dropped, left, right, explains(left, right), matching
    )


def zone_layout(values: Sequence[Any], roll_deg: float, width: int = 7) -> list[str]:
    """Three text rows of per-zone values as the zones look out through the sensor."""
    grid = zone_grid(90.0 * round(roll_deg / 90.0))
    return ["".join(f"{values[z]!s:>{width}}" for z in row) for row in grid]


# -- the command -----------------------------------------------------------------------
def add_parser(sub) -> None:
    p = sub.add_parser(
        "sensors",
        help="list the configured sensors, show their live zones, check each mount's roll",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", type=Path, default=Path("configs/robot.yaml"),
                   help="robot config (configs/robot.yaml)")  # fmt: skip
    p.add_argument("--rerun", metavar="SPEC", default=None,
                   help="also show them in rerun: spawn | connect[=URL] | save=PATH")  # fmt: skip
    p.add_argument("--sensor", action="append", default=None, metavar="NAME",
                   help="only this sensor (repeatable)")  # fmt: skip
    p.add_argument("--frames", type=int, default=8, help="frames per step of the check (8)")
    p.add_argument("--settle", type=float, default=1.0,
                   help="seconds of frames skipped after each prompt (1.0)")  # fmt: skip
    p.add_argument("--no-check", action="store_true", help="only list and show the live zones")
    p.set_defaults(run=run)


def _load_config(path: Path):
    from robot_app.config import load_config

    return load_config(path)


def _open_sensor(s):
    from drivers.tmf8820.device import TMF8820

    return TMF8820(s.port, name=s.name)


def _sensor_info(s) -> dict[str, Any]:
    return {
        "name": s.name,
        "roll_deg": float(s.roll_deg),
        "yaw_deg": float(s.yaw_deg),
        "pitch_deg": float(s.pitch_deg),
        "position": tuple(float(v) for v in s.position_m),
        "range_m": float(s.range_m),
    }


class _Session:
    """Reads frames from one sensor, numbers them and hands them to the view."""

    def __init__(self, sink, timeout_s: float = 2.0) -> None:
        self.sink = sink
        self.seq = 0
        self.last_t_s = 0.0
        self.timeout_s = timeout_s

    def read(self, dev):
        fr = dev.read_frame(timeout_s=self.timeout_s)
        self.seq += 1
        self.last_t_s = float(fr.t_s)
        if self.sink is not None:
            self.sink.frame(self.seq, fr)
        return fr

    def capture(self, dev, n: int, settle_s: float) -> np.ndarray:
        end = time.monotonic() + settle_s
        while time.monotonic() < end:  # what queued up while the user moved
            self.read(dev)
        return np.stack([self.read(dev).histograms for _ in range(n)])

    def say(self, kind: str, text: str) -> None:
        if self.sink is not None:
            from robot_app.records import Event

            self.sink.event(Event(self.last_t_s, kind, text))


def run(
    args: argparse.Namespace,
    *,
    load_config: Callable[[Path], Any] = _load_config,
    open_sensor: Callable[[Any], Any] = _open_sensor,
    ask: Callable[[str], str] = input,
) -> int:
    """The command; ``load_config``, ``open_sensor`` and ``ask`` are seams for tests."""

    def answer(prompt: str) -> str:
        try:
            return ask(prompt)
        except EOFError:  # stdin at its end: no one to answer (a pipe, </dev/null, cron)
            print()  # end the prompt's line
            raise ConfigError(
                "the roll check needs answers on a terminal (stdin ended); use --no-check "
                "to only list the sensors and show their live zones"
            ) from None

    try:
        return _run(args, load_config, open_sensor, answer)
    except ConfigError as err:
        print(f"robot-app: error: {err}", file=sys.stderr)
        return 2


def _run(args, load_config, open_sensor, ask) -> int:
    if args.frames < 2:
        raise ConfigError(f"--frames {args.frames}: need at least 2 frames per step")
    if not args.settle >= 0:
        raise ConfigError(f"--settle {args.settle}: must be >= 0 seconds")
    spec = None
    if args.rerun is not None:
        from robot_app import viz

        spec = viz.parse_rerun_spec(args.rerun)
    cfg = load_config(Path(args.config))
    sensors = list(cfg.sensors)
    if args.sensor:
        unknown = sorted(set(args.sensor) - {s.name for s in sensors})
        if unknown:
            raise ConfigError(
                f"{args.config}: no sensor {', '.join(unknown)}; "
                f"configured: {', '.join(s.name for s in sensors)}"
            )
        sensors = [s for s in sensors if s.name in args.sensor]
    if not sensors:
        raise ConfigError(f"{args.config}: no sensors configured")
    for s in sensors:
        if not s.port:
            raise ConfigError(f"{args.config}: sensor {s.name} has no port (sensors[].port)")

    print(f"{len(sensors)} sensor(s) in {args.config}:")
    head = f"  {'name':<10}{'port':<28}{'roll':>6}{'yaw':>6}{'pitch':>7}  {'position m':<22}"
    print(head + f"{'range m':>8}")
    for s in sensors:
        pos = "(" + ", ".join(f"{v:.3f}" for v in s.position_m) + ")"
        print(
            f"  {s.name:<10}{s.port:<28}{s.roll_deg:>6g}{s.yaw_deg:>6g}{s.pitch_deg:>7g}  "
            f"{pos:<22}{s.range_m:>8g}"
        )

    sink = None
    if spec is not None:
        from robot_app import viz

        sink = viz.RerunSink(spec)
        sink.start({"mode": "setup", "sensors": [_sensor_info(s) for s in sensors],
                    "world": None, "config": {"path": str(args.config)}})  # fmt: skip
    session = _Session(sink)
    devices: dict[str, Any] = {}
    results: list[RollCheck] = []
    try:
        for s in sensors:
            try:
                devices[s.name] = open_sensor(s)
                fr = session.read(devices[s.name])
            except DriverError as err:
                print(f"robot-app: error: sensor {s.name} on {s.port}: {err}", file=sys.stderr)
                return 3
            print(f"\n{s.name}: live zones, on-sensor distance in mm, as the zones look out "
                  f"(roll {s.roll_deg:g}):")  # fmt: skip
            for row in zone_layout([int(d) for d in fr.distances_mm], s.roll_deg):
                print("   " + row)
        if args.no_check:
            return 0
        print("\nRoll check: for each sensor, clear view, then the LEFT half covered.")
        print("(left as seen from behind the sensor, looking the way it looks)")
        for s in sensors:
            dev = devices[s.name]
            try:
                ask(f"\n[{s.name}] keep its view clear (floor only, nothing within "
                    f"{s.range_m:g} m), then press Enter ")  # fmt: skip
                before = session.capture(dev, args.frames, args.settle)
                ask(f"[{s.name}] now cover the LEFT half of its view, 1-3 cm in front of "
                    "the sensor, then press Enter ")  # fmt: skip
                after = session.capture(dev, args.frames, args.settle)
            except DriverError as err:
                print(f"robot-app: error: sensor {s.name}: {err}", file=sys.stderr)
                return 3
            res = check_roll(before, after, s.roll_deg, sensor=s.name)
            results.append(res)
            pct = [("-" if math.isnan(v) else f"{v * 100:.0f}%") for v in res.drop]
            print(f"[{s.name}] floor return lost per zone, as the zones look:")
            for row in zone_layout(pct, s.roll_deg):
                print("   " + row)
            print(f"[{s.name}] {res.message}")
            session.say("info" if res.passed else "fault", f"roll check {s.name}: {res.message}")
            ask(f"[{s.name}] uncover the sensor, then press Enter ")
    finally:
        for dev in devices.values():
            dev.close()
        if sink is not None:
            sink.close()
    print("\nsummary:")
    for r in results:
        print(f"  {r.sensor:<10}{'PASS' if r.passed else 'FAIL'}")
    return 0 if all(r.passed for r in results) else 1


__all__ = ["N_ZONES", "RollCheck", "check_roll", "floor_return_drop", "run", "side_zones"]
