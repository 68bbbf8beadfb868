"""Calibrate, then drive, on the robot: TMF8820s on serial ports, a Create 2 (or none).

One reader thread per sensor; the host's monotonic clock. On any exit (Ctrl-C, SIGTERM, a
fault, an exception) the motors are stopped first and the logs closed second: the
``Runner`` stops them, and the base's own ``close()`` (which also sends Stop) runs before
the session log closes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from drivers.base import DriveBase, NullBase
from drivers.clock import MonotonicClock
from drivers.errors import ConfigError, DriverError, ModelError
from robot_app.calibration import (
    CALIBRATION_FRAMES,
    INDEX,
    load_calibration_frames,
    load_models,
    save_models,
)
from robot_app.config import AppConfig
from robot_app.core import Core
from robot_app.progress import ProgressSink
from robot_app.records import Event
from robot_app.runner import BASE_SILENT_WAIT_S, Runner, ThreadedSource, drop_summary
from robot_app.session import (
    Counter,
    build_policy,
    check_ranges,
    close_sinks,
    make_log,
    mounts_for,
    start_sinks,
    summarise,
)

log = logging.getLogger(__name__)


def open_base(cfg: AppConfig) -> DriveBase:
    if cfg.base.type == "create2":
        from drivers.create2.device import Create2

        return Create2(
            cfg.base.port,
            wheel_base_m=cfg.base.wheel_base_m,
            deadline_s=cfg.base.deadline_s,
            # the bumpers and cliff sensors go stale like a range sensor does
            stream_timeout_s=cfg.timeouts.sensor_timeout_s,
        )
    if cfg.base.type == "null":
        return NullBase()
    raise ConfigError(
        f"{cfg.source}: base.type {cfg.base.type!r} is not a robot base (create2 or null)"
    )


def check_ports(cfg: AppConfig) -> None:
    """Every sensor has a port of its own (checked before any hardware is opened)."""
    seen: dict[str, str] = {}
    for s in cfg.sensors:
        if not s.port:
            raise ConfigError(f"{cfg.source}: sensors: {s.name!r} has no port")
        if s.port in seen:
            raise ConfigError(
                f"{cfg.source}: sensors: {seen[s.port]!r} and {s.name!r} are both on port "
                f"{s.port} (each sensor has a port of its own)"
            )
        seen[s.port] = s.name
    if cfg.base.type == "create2" and cfg.base.port in seen:
        raise ConfigError(
            f"{cfg.source}: base.port {cfg.base.port} is also sensor {seen[cfg.base.port]!r}'s port"
        )


def open_hardware(cfg: AppConfig, stack: contextlib.ExitStack) -> tuple[DriveBase, list]:
    """The base and every sensor, entered on ``stack``. If any cannot be opened, one
    ``DriverError`` names every one that could not (the ones that did close with the
    stack)."""
    from drivers.tmf8820.device import TMF8820

    errors: list[str] = []
    base = None
    try:
        base = stack.enter_context(open_base(cfg))
    except DriverError as err:
        errors.append(str(err))
    sensors = []
    for s in cfg.sensors:
        try:
            sensors.append(stack.enter_context(TMF8820(s.port, name=s.name)))
        except DriverError as err:
            errors.append(str(err))
    if errors:
        n = len(cfg.sensors) + 1
        raise DriverError(f"{len(errors)} of {n} devices cannot be opened: " + "; ".join(errors))
    return base, sensors


def build_core(
    cfg: AppConfig,
    detectors: dict | None,
    *,
    calibrate_only: bool = False,
    extra_calibration: dict | None = None,
) -> tuple[Core, float]:
    """The robot's ``Core`` (its policy from the config's mounts and base) and the cruise
    speed: what ``run_robot`` drives with, and what ``bench_app``'s probe times."""
    mounts = mounts_for(list(cfg.sensors))
    policy, cruise = build_policy(
        cfg, mounts, frame_period_s=cfg.policy.frame_period_s, decel_mps2=cfg.base.max_decel_mps2
    )
    core = Core(
        cfg,
        policy,
        [s.name for s in cfg.sensors],
        {s.name: s.range_m for s in cfg.sensors},
        detectors=detectors,
        calibrate_only=calibrate_only,
        extra_calibration=extra_calibration,
    )
    return core, cruise


def run_robot(
    cfg: AppConfig,
    *,
    models: Path | None = None,
    calibrate_only: bool = False,
    append: Path | None = None,
    duration_s: float | None = None,
    log_dir: str | None = None,
    sinks: list[Any] | None = None,
    progress: Callable[[str], None] | None = None,
    stop: threading.Event | None = None,
    base_silent_wait_s: float = BASE_SILENT_WAIT_S,
) -> dict[str, Any]:
    """One session on the robot; returns its summary. ``stop`` set ends it (like the
    end of ``duration_s``). ``base_silent_wait_s``: how long the robot waits, stopped,
    for the Create 2's silent sensor stream to come back (``Runner``)."""
    if not cfg.sensors:
        raise ConfigError(f"{cfg.source}: sensors: the robot needs at least one sensor")
    check_ranges(list(cfg.sensors))
    check_ports(cfg)
    names = [s.name for s in cfg.sensors]
    ranges = {s.name: s.range_m for s in cfg.sensors}
    kind = cfg.detector.kind
    detectors = load_models(models, names, kind=kind, ranges_m=ranges) if models else None
    # --append DIR: earlier floors' frames (none yet: DIR starts the multi-floor model)
    extra = None
    if append is not None and not (Path(append) / CALIBRATION_FRAMES).exists():
        if Path(append).exists() and not Path(append).is_dir():
            raise ConfigError(f"--append {append}: not a folder")
        if (Path(append) / INDEX).exists():
            raise ConfigError(
                f"--append {append}: has models but not their calibration frames "
                f"({CALIBRATION_FRAMES}): cannot add a floor to them"
            )
        msg = f"--append {append}: no models there yet; this floor starts a multi-floor model"
        log.warning(msg)
        if progress:
            progress(msg)
    elif append is not None:
        extra = load_calibration_frames(append)
        unknown = sorted(set(extra) - set(names))
        if unknown:
            raise ConfigError(
                f"{append}: holds calibration frames of sensors {unknown} that the config "
                f"{cfg.source} does not have ({names})"
            )
    core, cruise = build_core(
        cfg, detectors, calibrate_only=calibrate_only, extra_calibration=extra
    )
    mode = "calibrate" if calibrate_only else "robot"
    clock = MonotonicClock()
    session = make_log(
        cfg,
        mode,
        log_dir,
        extra_config={
            "robot_run": {
                "models": str(models) if models else None,
                "append": str(append) if append else None,
                "decel_mps2": cfg.base.max_decel_mps2,
            }
        },
    )
    if detectors:  # the session holds the models it drives with, so that it replays
        try:
            frames_used = load_calibration_frames(models)
        except ModelError:
            frames_used = {}
        save_models(session.models_dir, detectors, frames_used)
    counter, prog = Counter(), ProgressSink()
    all_sinks = [session, counter, prog, *(sinks or [])]

    def fitted(dets) -> None:
        frames = core.calibration_frames()
        save_models(session.models_dir, dets, frames)
        if append is not None:
            save_models(append, dets, frames)

    with contextlib.ExitStack() as stack:
        stack.callback(close_sinks, all_sinks)  # runs last: logs close after the motors stop
        try:
            base, sensors = open_hardware(cfg, stack)
        except DriverError as err:  # the folder says why the session never started
            session.event(Event(clock.now(), "fault", f"hardware error: {err}", {}))
            session.write_summary(
                {"reason": "hardware error", "exit_code": 3, "faults": [str(err)], "frames": {}}
            )
            raise
        source = ThreadedSource(
            sensors,
            clock,
            reconnect_min_s=cfg.timeouts.reconnect_min_s,
            reconnect_max_s=cfg.timeouts.reconnect_max_s,
            max_age_s=cfg.timeouts.sensor_timeout_s,
        )
        stack.callback(source.close)
        info = {
            "mode": mode,
            "sensors": [dataclasses.asdict(s) for s in cfg.sensors],
            "world": None,
            "config": cfg.to_dict(),
            "cruise_mps": cruise,
            "log_dir": str(session.dir),
        }
        start_sinks(all_sinks, info)
        if detectors:
            for name, d in detectors.items():
                for s in all_sinks:
                    s.model(name, d.model, d.summary())
        runner = Runner(
            core,
            source,
            base,
            clock,
            all_sinks,
            duration_s=duration_s,
            on_fitted=fitted,
            progress=progress,
            stop=stop,
            base_silent_wait_s=base_silent_wait_s,
        )
        result = runner.run()
        summary = summarise(
            result,
            runner,
            {
                "mode": mode,
                "detector": kind,
                "cruise_mps": cruise,
                "distance_m": counter.distance_m,
                "distance_from": counter.distance_from,
                "avoidance_entries": counter.avoid_entries,
                "stops": counter.stops,
                **prog.summary(),
                **drop_summary(source),
                "frame_age_s": runner.age_summary(),
                "models_dir": str(session.models_dir),
                "log_dir": str(session.dir),
            },
        )
        if result.reason == "fault" and result.exit_code == 0:
            summary["exit_code"] = 3
        session.write_summary(summary)
    return summary
