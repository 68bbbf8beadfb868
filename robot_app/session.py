"""Sessions: the same runner put together for the simulator, the robot, or a recording.

``SimSession``, ``RobotSession`` and ``replay_session`` differ only in the backends they
plug in (architecture.md): a ``SimHub`` or hardware drivers or a recorded log for frames,
a simulated, Create 2 or null base for commands. Each writes a session log
(``robot_app.logbook``) and returns its summary.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from drivers.errors import ConfigError
from drivers.schema import check_name
from robot_app.config import AppConfig, SensorConfig
from robot_app.logbook import SessionLog, new_session_dir
from robot_app.policy import Mount, Policy, max_cruise_mps
from robot_app.runner import Runner, RunResult

log = logging.getLogger(__name__)


def mounts_for(sensors: list[SensorConfig]) -> list[Mount]:
    """The policy's mounts; every sensor name is checked first with the config's rule
    for names that become file names (``models/<name>.npz``), whichever loader made it."""
    check_sensor_names(sensors)
    return [
        Mount(s.name, tuple(s.position_m), s.yaw_deg, s.pitch_deg, s.roll_deg, s.range_m)
        for s in sensors
    ]


def check_sensor_names(sensors: list[SensorConfig], where: str = "sensors") -> None:
    """``ConfigError`` for a sensor name that cannot be a file name (``../x``, ``/x``,
    NUL, newline: ``drivers.schema.check_name``) or that two sensors share."""
    seen: set[str] = set()
    for i, s in enumerate(sensors):
        check_name(s.name, f"{where}[{i}].name", "a sensor name")
        if s.name in seen:
            raise ConfigError(f"{where}[{i}].name: two sensors are named {s.name!r}")
        seen.add(s.name)


def sensors_from_world(world, cfg: AppConfig) -> list[SensorConfig]:
    """The world's mounts, with each sensor's range from the config (by name) or its
    default ``range_m``; their names checked (``check_sensor_names``)."""
    by_name = {s.name: s for s in cfg.sensors}
    out = []
    for m in world.sensors:
        rng = by_name[m.name].range_m if m.name in by_name else cfg.range_m
        out.append(
            SensorConfig(m.name, None, tuple(m.position), m.yaw_deg, m.pitch_deg, m.roll_deg, rng)
        )
    check_sensor_names(out, f"{getattr(world, 'source', None) or 'the world'}: sensors")
    return out


def build_policy(
    cfg: AppConfig, mounts: list[Mount], *, frame_period_s: float, decel_mps2: float
) -> tuple[Policy, float]:
    front = max((m.position_m[0] for m in mounts), default=0.0)
    bound = max_cruise_mps(
        mounts,
        cfg.policy,
        frame_period_s=frame_period_s,
        decel_mps2=decel_mps2,
        robot_front_m=front,
    )
    cruise = min(cfg.policy.cruise_mps, bound)
    if cruise < cfg.policy.cruise_mps:
        log.warning(
            "cruise speed lowered from %.3f to %.3f m/s so that the robot stops "
            "within its detection range",
            cfg.policy.cruise_mps,
            cruise,
        )
    return Policy(mounts, cfg.policy, cruise_mps=cruise, frame_period_s=frame_period_s), cruise


def summarise(result: RunResult, runner: Runner, extra: dict[str, Any]) -> dict[str, Any]:
    lat = np.array(runner.latency_s) * 1e3 if runner.latency_s else np.zeros(1)
    dropped = extra.pop("frames_dropped", {})
    sensors = sorted(set(result.frames) | set(dropped) | set(runner.core.sensors))
    out = {
        "reason": result.reason,
        "exit_code": result.exit_code,
        "duration_s": result.duration_s,
        "frames": {s: result.frames.get(s, 0) for s in sensors},
        "frames_dropped": {s: int(dropped.get(s, 0)) for s in sensors},
        "faults": list(result.faults),
        "floors_learned": int(getattr(runner.core, "floors_learned", 0)),
        "cruise_model": runner.core.cruise_model(),
        "latency_ms": {
            "median": float(np.median(lat)),
            "p99": float(np.percentile(lat, 99)),
            "max": float(lat.max()),
        },
    }
    if result.base_silences:  # the drive base's own sensors went silent: when, how long
        out["base_sensors_silent"] = [dict(g) for g in result.base_silences]
    out.update(extra)
    return out


class Counter:
    """Counts stops and avoidance manoeuvres, and the distance driven (from odometry when
    the base has it, else the commanded speed integrated over time), from the decisions."""

    def __init__(self) -> None:
        self.avoid_entries = 0
        self.stops = 0
        self.distance_m = 0.0
        self.distance_from = "commands"
        self._prev: str | None = None
        self._prev_v = None
        self._last = None

    def decision(self, dec) -> None:
        last, self._last = self._last, dec
        if last is not None:
            if dec.odometry is not None and last.odometry is not None:
                self.distance_from = "odometry"
                self.distance_m += math.hypot(
                    dec.odometry[0] - last.odometry[0], dec.odometry[1] - last.odometry[1]
                )
            else:
                self.distance_m += abs(last.command.v_mps) * max(0.0, dec.t_s - last.t_s)
        st = dec.command.state
        if st == "avoiding" and self._prev != "avoiding":
            self.avoid_entries += 1
        moving = abs(dec.command.v_mps) > 1e-9
        if self._prev_v is True and not moving and st != "fitting":  # fitting: planned
            self.stops += 1
        self._prev, self._prev_v = st, moving

    def summary(self, cfg: AppConfig, cruise_mps: float, session) -> dict[str, Any]:
        """The summary keys every mode shares."""
        return {
            "detector": cfg.detector.kind,
            "cruise_mps": cruise_mps,
            "avoidance_entries": self.avoid_entries,
            "stops": self.stops,
            "log_dir": str(session.dir),
        }

    def __getattr__(self, name: str) -> Callable[..., None]:  # the other sink methods
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *a, **k: None


def start_sinks(sinks: list[Any], info: dict[str, Any]) -> None:
    for s in sinks:
        s.start(info)


def close_sinks(sinks: list[Any]) -> None:
    """Close every sink; one that fails is logged and the others still close."""
    for s in sinks:
        try:
            s.close()
        except Exception:
            log.exception("closing %s", type(s).__name__)


def make_log(
    cfg: AppConfig, mode: str, log_dir: str | None, extra_config: dict | None = None
) -> SessionLog:
    d = new_session_dir(log_dir or cfg.log_dir, mode)
    used = cfg.to_dict()
    if extra_config:
        used.update(extra_config)
    return SessionLog(d, used)


def distance_of(path: list[tuple[float, float, float]]) -> float:
    if len(path) < 2:
        return 0.0
    xy = np.array([p[:2] for p in path])
    return float(np.hypot(*np.diff(xy, axis=0).T).sum())


def check_ranges(sensors: list[SensorConfig]) -> None:
    for s in sensors:
        if not (math.isfinite(s.range_m) and s.range_m > s.position_m[2]):
            raise ConfigError(
                f"sensor {s.name!r}: range_m {s.range_m} m does not reach the floor from "
                f"{s.position_m[2]} m up"
            )


def check_config_sensors(
    cfg: AppConfig, mounts: list[SensorConfig], owner: str, where: str = "in simulation"
) -> None:
    """A config's ``sensors`` in a run whose mounts are given (the world's, the
    recording's): only each one's ``range_m`` is used, by name. A name that is not a
    mount's is a ``ConfigError`` naming the file and both lists; a field set (not its
    default) to other than the mount's is ignored, and a warning says which."""
    names = [m.name for m in mounts]
    unknown = [s.name for s in cfg.sensors if s.name not in names]
    if unknown:
        raise ConfigError(
            f"{cfg.source}: sensors: {', '.join(unknown)} "
            f"{'is not a sensor' if len(unknown) == 1 else 'are not sensors'} of {owner} "
            f"(its sensors: {', '.join(names)}); {where} a config sensor only sets the "
            "range_m of the sensor of its name"
        )
    default, by_name = SensorConfig(""), {m.name: m for m in mounts}
    ignored = [
        f"{s.name}.{f.name}"
        for s in cfg.sensors
        for f in dataclasses.fields(SensorConfig)
        if f.name not in ("name", "range_m")
        and getattr(s, f.name) != getattr(default, f.name)
        and getattr(s, f.name) != getattr(by_name[s.name], f.name)
    ]
    if ignored:
        log.warning(
            "%s: %s only range_m of each config sensor is used (the mounts are those of "
            "%s); ignored: %s",
            cfg.source,
            where,
            owner,
            ", ".join(ignored),
        )


__all__ = [
    "Counter",
    "build_policy",
    "check_config_sensors",
    "check_ranges",
    "check_sensor_names",
    "close_sinks",
    "distance_of",
    "make_log",
    "mounts_for",
    "sensors_from_world",
    "start_sinks",
    "summarise",
]
