"""Replay a recorded session: its frames, in recorded order and times, through the same
core (calibration, detection, policy), and compare the decisions with the recorded ones.

With the session's own config the decisions must come out identical (``--check``);
another config (a shorter range, another detector) shows what would have happened. The
2D path is reconstructed in a pymunk world (empty, or ``--world``): the simulator's true
pose for sim sessions, the base's odometry or the integrated commands for robot sessions.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from drivers.base import NullBase
from drivers.clock import ManualClock
from drivers.errors import BaseSensorsSilent, ConfigError, FrameLogError, ModelFileError
from drivers.framelog import FrameLogReader
from drivers.schema import load_yaml
from robot_app.calibration import (
    CALIBRATION_FRAMES,
    INDEX,
    fit_detectors,
    load_calibration_frames,
    load_models,
    read_index,
)
from robot_app.config import AppConfig, config_from_dict
from robot_app.core import Core
from robot_app.logbook import (
    CONFIG,
    DECISIONS,
    EVENTS,
    FRAMES,
    MODELS,
    check_session_dir,
    read_decisions,
    read_events,
)
from robot_app.records import Decision, Event
from robot_app.runner import ReplaySource, Runner, SensorNotice
from robot_app.session import (
    Counter,
    build_policy,
    check_config_sensors,
    close_sinks,
    distance_of,
    make_log,
    mounts_for,
    start_sinks,
    summarise,
)

log = logging.getLogger(__name__)

RUN_KEYS = ("sim_run", "robot_run")
REPLAY_KEY = "replay_of"  # a replay's own session config: the session it replayed


def read_session_config(logdir: Path) -> tuple[AppConfig, dict[str, Any]]:
    """The config a session used, and its run block (``sim_run`` or ``robot_run``; a
    replay's session carries its original's, and ``replay_of``)."""
    return _read_config(Path(logdir) / CONFIG, "session config")


def _read_config(path: Path, what: str = "config file") -> tuple[AppConfig, dict[str, Any]]:
    """A config file, or a session's ``config.yaml`` (a copy of one, edited, may be given
    to ``replay --config``): its run block and ``replay_of`` are the session's own
    bookkeeping, not settings."""
    data = load_yaml(path, what)
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping")
    run = {}
    for k in RUN_KEYS:
        if k in data:
            block = data.pop(k) or {}
            if not isinstance(block, dict):
                raise ConfigError(f"{path}: {k}: expected a mapping, got {block!r}")
            run = dict(block, mode=k.split("_")[0])
    data.pop(REPLAY_KEY, None)
    return config_from_dict(data, where=str(path)), run


def notices_from_events(logdir: Path) -> list[SensorNotice]:
    out = []
    for ev in read_events(logdir):
        if ev.kind in ("disconnect", "reconnect") and "sensor" in ev.data:
            out.append(
                SensorNotice(
                    ev.data["sensor"],
                    "down" if ev.kind == "disconnect" else "up",
                    ev.t_s,
                    ev.message,
                    after_seq=ev.data.get("after_seq"),
                )
            )
    return out


class RecordedBase(NullBase):
    """The recording's drive base as far as the decisions need it: its sensor stream's
    silences (``Runner``'s events with ``device: base``), replayed by frame. ``check``
    raises ``BaseSensorsSilent`` for the frames whose commands the recording held, so
    the replayed decisions hold the same ones; ``seq()`` gives the frame being decided."""

    def __init__(self, events: list[Event], seq: Callable[[], int]) -> None:
        super().__init__()
        self._seq = seq
        self.spans: list[tuple[int, float]] = []
        start = None
        for ev in events:
            if ev.data.get("device") != "base" or not isinstance(ev.data.get("from_seq"), int):
                continue
            if ev.kind == "stale" and start is None:
                start = ev.data["from_seq"]
            elif ev.kind == "reconnect" and start is not None:
                self.spans.append((start, ev.data["from_seq"]))
                start = None
        if start is not None:
            self.spans.append((start, math.inf))

    def check(self) -> None:
        q = self._seq()
        if any(a <= q < b for a, b in self.spans):
            raise BaseSensorsSilent("the recorded drive base's sensors were silent")


def compare(recorded: list[Decision], replayed: list[Decision]) -> tuple[bool, str]:
    """Whether every decision equals the recorded one, made by the same models (each
    detection's ``model_hash``); the first difference if not."""
    for i, (a, b) in enumerate(zip(recorded, replayed, strict=False)):
        if (why := a.difference(b) or _model_difference(a, b)) is not None:
            return False, (
                f"decision {i} (seq {a.seq}, t {a.t_s:.3f} s, sensor {a.sensor}) differs: {why}"
            )
    if len(recorded) != len(replayed):
        return False, f"recorded {len(recorded)} decisions, replayed {len(replayed)}"
    return True, f"all {len(recorded)} decisions identical"


def _model_difference(a: Decision, b: Decision) -> str | None:
    """The first sensor whose detection was made by another model than recorded."""
    for name, d in a.detections.items():
        e = b.detections.get(name)
        if e is not None and d.model_hash != e.model_hash:
            return (
                f"{name}'s model: recorded model_hash {d.model_hash}, replayed {e.model_hash} "
                "(the session's models/ are not the models it drove with, or the replay "
                "fitted others)"
            )
    return None


def models_folder_difference(logdir: Path, recorded: list[Decision]) -> str | None:
    """Whether the session's ``models/`` still hold the models its decisions were made
    with: each sensor's model hash in ``models.json`` against the ``model_hash`` of its
    last recorded detection. None when they agree (or the session saved no models)."""
    d = Path(logdir) / MODELS
    if not (d / INDEX).exists():
        return None
    try:
        index = read_index(d)
    except ModelFileError as err:
        return f"{d}: {err}"
    last: dict[str, str] = {}
    for dec in recorded:
        for name, det in dec.detections.items():
            last[name] = det.model_hash
    for name, rec_hash in last.items():
        saved = index.get(name, {}).get("hash")
        if saved and saved != rec_hash:
            return (
                f"{d}: the model of {name!r} (hash {saved}) is not the one the session "
                f"drove with (its decisions record model_hash {rec_hash}): the models "
                "folder was replaced or changed"
            )
    return None


def torn_note(torn_at: int | None, frames: int) -> str:
    """What a torn frame log means for the replay, for the summary and ``--check``."""
    if torn_at is None:
        return ""
    return (
        f"the frame log {FRAMES} is torn at byte {torn_at} (a crash mid-write): "
        f"replayed the {frames} complete frames before it"
    )


def integrate_commands(
    decisions: list[Decision], start: tuple[float, float, float] = (0.0, 0.0, 0.0), robot_spec=None
) -> list[tuple[float, float, float]]:
    """The path the decisions' commands drive, with the robot's kinematics (speed, turn and
    acceleration limits), from ``start`` ``(x_m, y_m, yaw_deg)``."""
    import pymunk

    from sim.robot import Robot
    from sim.world import RobotSpec

    spec = robot_spec or RobotSpec()
    robot = Robot(dataclasses.replace(spec, start=tuple(start)), pymunk.Space())
    path = [robot.state]
    for a, b in itertools.pairwise(decisions):
        dt = max(0.0, b.t_s - a.t_s)
        steps = max(1, math.ceil(dt / 0.05))
        for _ in range(steps):
            robot.step(a.command.v_mps, a.command.omega_radps, dt / steps)
        path.append(robot.state)
    return [(s.x_m, s.y_m, s.yaw_rad) for s in path]


def path_contacts(path: list[tuple[float, float, float]], world) -> list[dict]:
    """Where the robot's footprint, placed along ``path``, meets the world's obstacles."""
    from sim.robot import Robot

    space, owners = world.space()
    robot = Robot(world.robot, space)
    out: list[dict] = []
    for x, y, yaw in path:
        robot.place(x, y, math.degrees(yaw))
        for shape in robot.contacts():
            out.append({"name": owners.get(shape, "obstacle"), "position": [x, y]})
    return out


def run_replay(
    logdir: Path,
    *,
    config: Path | None = None,
    world: Path | None = None,
    log_dir: str | None = None,
    realtime: bool = False,
    sinks: list[Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Replay one session; the summary holds ``check`` (bool) and ``check_message``."""
    logdir = Path(logdir)
    check_session_dir(logdir)
    for need in (CONFIG, FRAMES, DECISIONS, EVENTS):
        if not (logdir / need).exists():
            raise FrameLogError(f"{logdir}: not a session log (no {need})")
    rec_cfg, run = read_session_config(logdir)
    cfg = _read_config(Path(config))[0] if config is not None else rec_cfg
    if config is not None and not cfg.sensors:
        # the mounts are physical facts of the recording; the new config's range applies
        cfg = cfg.replace(
            sensors=tuple(dataclasses.replace(s, range_m=cfg.range_m) for s in rec_cfg.sensors)
        )
    elif config is not None and rec_cfg.sensors:
        # the mounts are physical facts of the recording; a config changes only ranges
        check_config_sensors(cfg, list(rec_cfg.sensors), f"the recording {logdir}", "in a replay")
        by_name = {s.name: s for s in cfg.sensors}
        cfg = cfg.replace(
            sensors=tuple(
                dataclasses.replace(s, range_m=by_name[s.name].range_m) if s.name in by_name else s
                for s in rec_cfg.sensors
            )
        )
    reader = FrameLogReader(logdir / FRAMES)
    frames = reader.read_all()
    if reader.torn_tail:
        log.warning(
            "%s: the frame log ends in a torn record (a crash); replaying what is complete", logdir
        )
    if not frames:
        raise FrameLogError(
            f"{logdir}: no frames to replay (the session never got to read one; its "
            "summary.json and events.jsonl say why)"
        )
    recorded = read_decisions(logdir)
    if recorded and len(frames) == recorded[-1].seq + 2:
        # the run stopped between writing its last frame and that frame's decision (an
        # interrupt or a crash): replay what the log holds complete
        log.warning(
            "%s: the last frame's decision was never written; replaying up to the last decision",
            logdir,
        )
        frames = frames[:-1]
    sensors = list(cfg.sensors)
    mounts = mounts_for(sensors)
    rate = float(run.get("sensor_rate_hz", 0.0)) or None
    period = 1.0 / rate if rate else cfg.policy.frame_period_s
    decel = float(run.get("decel_mps2", cfg.base.max_decel_mps2))
    policy, cruise = build_policy(cfg, mounts, frame_period_s=period, decel_mps2=decel)
    names, ranges = [s.name for s in sensors], {s.name: s.range_m for s in sensors}
    detectors = _saved_models(logdir, cfg, names, ranges) if run.get("models") else None
    core = Core(cfg, policy, names, ranges, detectors=detectors)
    clock = ManualClock(frames[0].t_s if frames else 0.0)
    source = _Clocked(ReplaySource(frames, notices_from_events(logdir)), clock)
    extra = {REPLAY_KEY: str(logdir)}
    if run:  # the recording's facts (sensor rate, deceleration): a replay replays the same
        extra[f"{run['mode']}_run"] = {k: v for k, v in run.items() if k != "mode"}
    session = make_log(cfg, "replay", log_dir, extra_config=extra)
    counter = Counter()
    all_sinks = [session, counter, *(sinks or [])]
    w = None
    if world is not None:
        from sim.world import load_world

        w = load_world(world)
    start_sinks(
        all_sinks,
        {
            "mode": "replay",
            "sensors": [dataclasses.asdict(s) for s in sensors],
            "world": w,
            "config": cfg.to_dict(),
            "cruise_mps": cruise,
            "log_dir": str(session.dir),
            "replay_of": str(logdir),
        },
    )
    rec_pose = {d.seq: d.pose for d in recorded if d.pose is not None}
    if run.get("mode") == "sim":  # the policy's map moved with the true pose (sim_run)
        core.pose_fn = lambda: rec_pose.get(core.seq - 1)
    base = RecordedBase(list(read_events(logdir)), lambda: core.seq - 1)
    runner = Runner(
        core,
        source,
        base,
        clock,
        all_sinks,
        pose=lambda: rec_pose.get(core.seq - 1),
        progress=progress,
        realtime=realtime,
        keep_decisions=True,
        base_silent_wait_s=math.inf,  # the recording's end says when the robot gave up
    )
    result = runner.run()
    ok, message = compare(recorded, result.decisions)
    if ok and (why := models_folder_difference(logdir, recorded)) is not None:
        ok, message = False, why
    torn = torn_note(reader.torn_at if reader.torn_tail else None, len(frames))
    if torn:
        message = f"{message}; {torn}"
    if rec_pose:
        path = [d.pose for d in recorded if d.pose is not None]
        path_kind = "true pose (simulation)"
    elif any(d.odometry for d in recorded):
        path = [d.odometry for d in recorded if d.odometry is not None]
        path_kind = "odometry"
    else:
        start = w.robot.start if w is not None else (0.0, 0.0, 0.0)
        path = integrate_commands(recorded, start, w.robot if w is not None else None)
        path_kind = "integrated commands"
    contacts = path_contacts(path, w) if w is not None else []

    summary = summarise(
        result,
        runner,
        {
            "mode": "replay",
            "replay_of": str(logdir),
            "config": str(config) if config else "as recorded",
            "check": ok,
            "check_message": message,
            "recorded_decisions": len(recorded),
            "torn_tail": reader.torn_tail,
            "torn_at": reader.torn_at if reader.torn_tail else None,
            "frame_log": torn or f"{FRAMES}: whole",
            "path_from": path_kind,
            "distance_m": distance_of(path),
            "path_contacts": contacts,
            **counter.summary(cfg, cruise, session),
        },
    )
    session.write_summary(summary)
    close_sinks(all_sinks)
    summary["_path"] = path
    return summary


def _saved_models(logdir: Path, cfg: AppConfig, names: list[str], ranges: dict[str, float]):
    """The models a session drove with from the start (``--models``: it has no calibration
    drive), from its own ``models/``: as saved when the config asks for the same kind and
    ranges, else refitted from the calibration frames saved with them."""
    d = Path(logdir) / MODELS
    try:
        return load_models(d, names, kind=cfg.detector.kind, ranges_m=ranges)
    except ModelFileError as err:
        if not (d / CALIBRATION_FRAMES).exists():
            raise ModelFileError(
                f"{logdir}: the session drove with saved models and has no calibration "
                f"frames to fit others from: {err}"
            ) from err
        log.warning(
            "%s: %s; refitting from the calibration frames saved with them", logdir.name, err
        )
    return fit_detectors(
        load_calibration_frames(d), kind=cfg.detector.kind, cfg=cfg.detector, ranges_m=ranges
    )


class _Clocked(ReplaySource):
    """A replay source that sets the replay clock to each frame's recorded time."""

    def __init__(self, inner: ReplaySource, clock: ManualClock) -> None:
        self.inner, self.clock = inner, clock

    def next(self, timeout_s: float):
        item = self.inner.next(timeout_s)
        self.clock.set(item.t_s)
        return item
