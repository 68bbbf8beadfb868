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
from robot_app.progress import ProgressSink
from robot_app.runner import Runner, SimSource
from robot_app.session import (
    Counter,
    build_policy,
    check_config_sensors,
    check_ranges,
    close_sinks,
    make_log,
    mounts_for,
    sensors_from_world,
    start_sinks,
    summarise,
)

log = logging.getLogger(__name__)


@dataclasses.dataclass
class SimSetup:
    """What a simulated session is made of (shared by ``run_sim`` and ``--serial``)."""

    cfg: AppConfig
    world: Any
    sensors: list
    hub: Any
    core: Core
    cruise_mps: float
    rate_hz: float
    rays: int

    def run_block(self, world_path, seed: int, duration_s: float) -> dict[str, Any]:
        """The run's facts for the session's ``config.yaml`` (replay reads them)."""
        return {
            "world": str(world_path),
            "seed": seed,
            "duration_s": duration_s,
            "rays_per_zone": self.rays,
            "sensor_rate_hz": self.rate_hz,
            "detector": self.cfg.detector.kind,
            "decel_mps2": self.world.robot.max_accel_mps2,
        }

    def info(self, mode: str, session) -> dict[str, Any]:
        return {
            "mode": mode,
            "sensors": [dataclasses.asdict(s) for s in self.sensors],
            "world": self.world,
            "config": self.cfg.to_dict(),
            "cruise_mps": self.cruise_mps,
            "log_dir": str(session.dir),
        }

    def incidents(self) -> dict[str, list[dict]]:
        inc = self.hub.incident
        kind = inc.get("kind") if inc else None
        return {
            "collisions": [_incident(inc)] if kind == "collision" else [],
            "falls": [_incident(inc)] if kind == "fall" else [],
        }


def prepare_sim(
    cfg: AppConfig,
    *,
    world_path: str | Path,
    seed: int,
    duration_s: float,
    detector: str | None = None,
    rays_per_zone: int | None = None,
) -> SimSetup:
    """Load the world, take its mounts with the config's ranges, build the simulator, the
    bounded policy and the core."""
    from sim.backends import SimHub
    from sim.env import SimEnv
    from sim.world import load_world

    if detector is not None:
        cfg = cfg.replace(detector=dataclasses.replace(cfg.detector, kind=detector))
    world = load_world(world_path)
    sensors = sensors_from_world(world, cfg)
    check_config_sensors(cfg, sensors, f"the world {world_path}")
    if not sensors:
        raise ConfigError(f"{world_path}: the world's robot has no sensors")
    check_ranges(sensors)
    cfg = cfg.replace(sensors=tuple(sensors))  # the log records the mounts as used
    rate = cfg.sim.sensor_rate_hz if cfg.sim else 4.0
    rays = rays_per_zone or (cfg.sim.rays_per_zone if cfg.sim else 256)
    env = SimEnv(
        world, rays_per_zone=rays, sensor_rate_hz=rate, max_time_s=duration_s + 3600.0, seed=seed
    )
    policy, cruise = build_policy(
        cfg, mounts_for(sensors), frame_period_s=1.0 / rate, decel_mps2=world.robot.max_accel_mps2
    )
    core = Core(cfg, policy, [s.name for s in sensors], {s.name: s.range_m for s in sensors})
    return SimSetup(cfg, world, sensors, SimHub(env), core, cruise, rate, rays)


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
    from sim.backends import SimBase

    su = prepare_sim(
        cfg,
        world_path=world_path,
        seed=seed,
        duration_s=duration_s,
        detector=detector,
        rays_per_zone=rays_per_zone,
    )
    hub, core = su.hub, su.core
    core.pose_fn = hub.pose  # the policy's map moves with the true pose
    base = SimBase(hub)
    session = make_log(
        su.cfg, "sim", log_dir, extra_config={"sim_run": su.run_block(world_path, seed, duration_s)}
    )
    counter, prog = Counter(), ProgressSink()
    all_sinks = [session, counter, prog, *(sinks or [])]
    start_sinks(all_sinks, su.info("sim", session))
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
    summary = summarise(
        result,
        runner,
        {
            "mode": "sim",
            "world": su.world.name,
            "world_file": str(world_path),
            "seed": seed,
            "distance_m": hub.distance_m,
            "sim_time_s": hub.env.t_s,
            **su.incidents(),
            **counter.summary(su.cfg, su.cruise_mps, session),
            **prog.summary(),
        },
    )
    if hub.incident is not None and result.exit_code == 0:
        # a collision or fall is the simulated robot's fault (a bump or wheel drop on the
        # Create 2 is one): the run ends on it and exits 3
        summary["reason"] = hub.incident["kind"]
        summary["exit_code"] = 3
        summary["faults"] = [*summary["faults"], str(hub.incident.get("message", ""))]
    session.write_summary(summary)
    close_sinks(all_sinks)
    if keep_decisions:
        summary["_decisions"] = result.decisions
    return summary


def _incident(inc: dict) -> dict:
    return {
        "type": inc.get("type", "unknown"),
        "height_m": inc.get("height_m"),
        "position": list(inc.get("position", [])),
        "name": inc.get("name", ""),
        "contact": inc.get("contact", ""),
        "t_s": inc.get("t_s"),
        "message": inc.get("message", ""),
    }
