"""Calibrate, then drive, in the simulator: the runner with the simulator's backends.

Headless and as fast as the emulator renders (``realtime=False``), deterministic for a
seed. The true pose goes into every decision; collisions and falls end the run and go into
the summary with the object's type, height and position.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from drivers.errors import ConfigError
from robot_app.calibration import save_models
from robot_app.config import AppConfig
from robot_app.core import Core
from robot_app.runner import Runner, SimSource
from robot_app.session import (
    Counter,
    build_policy,
    check_ranges,
    make_log,
    mounts_for,
    sensors_from_world,
    summarise,
)

log = logging.getLogger(__name__)


def run_sim(
    cfg: AppConfig,
    *,
    world_path: str | Path,
    seed: int,
    duration_s: float,
    log_dir: str | None = None,
    realtime: bool = False,
    detector: str | None = None,
    rays_per_zone: int | None = None,
    sinks: list[Any] | None = None,
    progress: Callable[[str], None] | None = None,
    keep_decisions: bool = False,
) -> dict[str, Any]:
    """Run one simulated session; returns its summary (also written to the log)."""
    from sim.backends import SimBase, SimHub
    from sim.env import SimEnv
    from sim.world import load_world

    if detector is not None:
        cfg = cfg.replace(detector=dataclasses.replace(cfg.detector, kind=detector))
    sim_cfg = cfg.sim
    world = load_world(world_path)
    sensors = sensors_from_world(world, cfg)
    check_ranges(sensors)
    if not sensors:
        raise ConfigError(f"{world_path}: the world's robot has no sensors")
    cfg = cfg.replace(sensors=tuple(sensors))  # the log records the mounts as used
    rate = sim_cfg.sensor_rate_hz if sim_cfg else 4.0
    rays = rays_per_zone or (sim_cfg.rays_per_zone if sim_cfg else 256)
    env = SimEnv(
        world, rays_per_zone=rays, sensor_rate_hz=rate, max_time_s=duration_s + 3600.0, seed=seed
    )
    hub = SimHub(env)
    base = SimBase(hub)
    mounts = mounts_for(sensors)
    policy, cruise = build_policy(
        cfg, mounts, frame_period_s=1.0 / rate, decel_mps2=world.robot.max_accel_mps2
    )
    ranges = {s.name: s.range_m for s in sensors}
    core = Core(cfg, policy, [s.name for s in sensors], ranges)
    session = make_log(
        cfg,
        "sim",
        log_dir,
        extra_config={
            "sim_run": {
                "world": str(world_path),
                "seed": seed,
                "duration_s": duration_s,
                "rays_per_zone": rays,
                "sensor_rate_hz": rate,
                "detector": cfg.detector.kind,
                "decel_mps2": world.robot.max_accel_mps2,
            }
        },
    )
    counter = Counter()
    all_sinks = [session, counter, *(sinks or [])]
    info = {
        "mode": "sim",
        "sensors": [dataclasses.asdict(s) for s in sensors],
        "world": world,
        "config": cfg.to_dict(),
        "cruise_mps": cruise,
        "log_dir": str(session.dir),
    }
    for s in all_sinks:
        s.start(info)
    runner = Runner(
        core,
        SimSource(hub),
        base,
        hub.clock,
        all_sinks,
        duration_s=duration_s,
        pose=hub.pose,
        on_fitted=lambda dets: save_models(session.models_dir, dets, core.calibration_frames()),
        progress=progress,
        realtime=realtime,
        keep_decisions=keep_decisions,
    )
    try:
        result = runner.run()
    finally:
        base.close()
    inc = hub.incident
    collisions = [_incident(inc)] if inc and inc.get("kind") == "collision" else []
    falls = [_incident(inc)] if inc and inc.get("kind") == "fall" else []
    summary = summarise(
        result,
        runner,
        {
            "mode": "sim",
            "world": world.name,
            "world_file": str(world_path),
            "seed": seed,
            "detector": cfg.detector.kind,
            "cruise_mps": cruise,
            "distance_m": hub.distance_m,
            "sim_time_s": env.t_s,
            "collisions": collisions,
            "falls": falls,
            "avoidance_entries": counter.avoid_entries,
            "stops": counter.stops,
            "log_dir": str(session.dir),
        },
    )
    if inc is not None and result.exit_code == 0:
        summary["reason"] = inc["kind"]
    session.write_summary(summary)
    for s in all_sinks:
        s.close()
    if keep_decisions:
        summary["_decisions"] = result.decisions
    return summary


def _incident(inc: dict) -> dict:
    return {
        "type": inc.get("type", "unknown"),
        "height_m": inc.get("height_m"),
        "position": list(inc.get("position", [])),
        "name": inc.get("name", ""),
        "t_s": inc.get("t_s"),
        "message": inc.get("message", ""),
    }
