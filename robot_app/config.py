"""The application's configuration: YAML -> typed, frozen dataclasses, validated once.

``configs/robot.yaml`` (the robot) and ``configs/sim.yaml`` (the simulator) share one
format; ``sim.yaml`` adds a ``sim:`` block and may leave out ``sensors`` (the world's
mounts are used). Every error is a ``ConfigError`` naming the file and the key path.

Format (lengths in metres, angles in degrees, times in seconds)::

    sensors:                       # one entry per TMF8820
      - name: centre
        port: /dev/ttyACM1         # a pyserial URL: a device, a pty path, loop://, socket://
        position_m: [0.16, 0.0, 0.10]   # robot frame: x forward, y left, z up
        yaw_deg: 0                 # left +
        pitch_deg: 17.1            # below the horizon (17.1: top edge of the view level)
        roll_deg: -90              # package roll about the optical axis, see
                                   # drivers/tmf8820/zones.py (-90: the lab's boards)
        range_m: 0.5               # detection range: one-way distance along each zone's
                                   # line of sight; sets the bin trim (norm_range="trim")
    range_m: 0.5                   # default for sensors that give none
    base: {type: create2, port: /dev/ttyUSB0, wheel_base_m: 0.235, deadline_s: 0.3,
           max_decel_mps2: 0.5}    # type: create2 | null (quoted or not)
    detector: {kind: histogram, target_fpr: 0.05, components: [1, 15], sigma: 5.0,
               random_state: 0}    # kind: histogram | peaks | distances
    calibration: {frames: 30, validation_frames: 15, max_frames: 90, speed_mps: 0.05,
                  speed_swing: 0.6, weave_deg: 30, time_limit_s: 60, cruise_frames: 40}
    policy: {cruise_mps: 0.2, ...}  # see PolicyConfig
    timeouts: {sensor_timeout_s: 1.0, reconnect_min_s: 0.5, reconnect_max_s: 8.0}
    log_dir: logs
    sim: {world: configs/worlds/default.yaml, seed: 0, duration_s: 60, rays_per_zone: 256}
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.errors import ConfigError
from drivers.schema import Reader, load_yaml
from robot_app.cruise_stretch import CRUISE_VALIDATION

DETECTORS = ("histogram", "peaks", "distances")
BASES = ("create2", "null", "sim")
DECISIONS = ("budget", "k_of_n")
DEFAULT_PITCH_DEG = 17.1


@dataclass(frozen=True)
class SensorConfig:
    name: str
    port: str | None = None
    position_m: tuple[float, float, float] = (0.16, 0.0, 0.10)
    yaw_deg: float = 0.0
    pitch_deg: float = DEFAULT_PITCH_DEG
    roll_deg: float = 0.0
    range_m: float = 0.5


@dataclass(frozen=True)
class BaseConfig:
    type: str = "null"
    port: str | None = None
    wheel_base_m: float = 0.235
    deadline_s: float = 0.3
    max_decel_mps2: float = 0.5


@dataclass(frozen=True)
class DetectorConfig:
    kind: str = "histogram"
    target_fpr: float = 0.05
    components: tuple[int, int] = (1, 15)
    sigma: float = 5.0
    random_state: int = 0


@dataclass(frozen=True)
class CalibrationConfig:
    """Collect ``frames`` per sensor driving forward at ``speed_mps``, fit, then check the
    models on the next ``validation_frames`` (never fitted on); a model that flags more of
    them than the budget allows is refitted with the validation frames added and checked
    on new ones, up to ``max_frames`` fitted, within ``time_limit_s`` (else refused,
    naming the sensor). ``validation_frames: 0`` skips the check (the paper's 30).
    ``cruise_frames``: then, driving on at cruise speed, that many frames per sensor of
    the same floor are collected and a model of them is added to each sensor's (the last
    10 check it): frames at cruise speed look smoother than the slow calibration's
    (``robot_app.cruise_stretch``); 0 turns it off. ``speed_swing``: the drive holds
    ``(1 -+ speed_swing) * speed_mps`` in turn, the changes ramped as the robot's later
    ones are, so the models see the base pitch as it speeds up and brakes
    (``robot_app.calibration_speed``); 0: one speed. ``weave_deg``: the drive's heading
    weaves this much either side of the start's, so the models see more of the floor
    than one line of it, once the straight start has shown each sensor's floor, and for
    as long as every frame stays a plane where that floor is (``robot_app.calibration_weave``);
    0: straight."""

    frames: int = 30
    speed_mps: float = 0.05
    speed_swing: float = 0.6
    weave_deg: float = 30.0
    time_limit_s: float = 60.0
    validation_frames: int = 15
    max_frames: int = 90
    cruise_frames: int = 40


@dataclass(frozen=True)
class PolicyConfig:
    """Reactive avoidance (see ``robot_app.policy``).

    ``decision: budget`` (default): a sensor is blocked when the evidence of its frames
    reaches the level that ``false_stops_per_hour`` allows (``robot_app.evidence``);
    ``decision: k_of_n``: when ``enter_k`` of its last ``enter_n`` frames deviate.
    ``clear_m`` clear frames in a row release it. ``learn_new_floors``: a deviation that
    is a plane where the floor is (another material) is driven onto and learned.
    ``cruise_mps`` is lowered to what stops the robot within the detection range
    (``Policy.max_cruise_mps``).
    """

    cruise_mps: float = 0.2
    slow_mps: float = 0.06
    turn_radps: float = 0.8
    backoff_mps: float = 0.08
    backoff_s: float = 1.5
    boxed_s: float = 6.0
    side_deg: float = 15.0
    zone_threshold: float = 0.95
    enter_k: int = 2
    enter_n: int = 3
    clear_m: int = 3
    latency_s: float = 0.05
    # a frame's points are placed with the robot's heading this long before its time
    # stamp: the middle of the sensor's integration (230 ms ending at the stamp in the
    # sim; on the robot add the I2C and serial transfer to half the period)
    frame_middle_s: float = 0.115
    frame_period_s: float = 0.35  # the robot's sensors: 2-4 frames/s (sim: its rate)
    clear_turn_s: float = 0.0
    turn_memory_s: float = 1.5
    decision: str = "budget"  # budget | k_of_n (enter_k of enter_n, an expert setting)
    false_stops_per_hour: float = 1.0  # the robot's budget of false stops on clear floor
    # a plane where the floor is, of another material: learn it (a model of its own,
    # robot_app.floor_union; README, "New floors")
    learn_new_floors: bool = True
    # the local map and the path check (robot_app.local_map, Policy): see policy.py
    map_object_s: float = 3.0
    map_missing_s: float = 8.0
    map_unseen_s: float = 20.0  # a confirmed spot near the robot is kept this long
    robot_radius_m: float = 0.17
    stop_margin_m: float = 0.03
    slow_margin_m: float = 0.10
    stop_gap_m: float = 0.08
    missing_margin_m: float = 0.06
    approach_s: float = 1.5
    beside_mps: float = 0.12
    max_turn_s: float = 3.0
    heading_radps: float = 0.25
    heading_weight: float = 0.5
    steer_around: bool = True  # steer round what is in the path when an arc is clear
    # steer back to the preferred heading with something beside the path too, along an
    # arc clear of it (off: only with both lanes clear, the old rule)
    steer_home_beside: bool = True
    # an arc (steering round, steering home beside something) may sweep the footprint
    # beside the stop lane only over floor a sensor's view held in the last this many
    # seconds (robot_app.seen_floor; 0: anywhere clear of the map's points)
    arc_seen_s: float = 5.0
    # a deviation with nothing located, from a sensor with a floor template, slows the
    # robot as one beside its path does (off, the default: Policy.lanes); on, it stops and
    # turns it as a located one does (more false stops after turns on wood; before arcs
    # kept to floor the views held, fewer incidents: README_false_stops.md, twelfth session)
    unlocated_stops: bool = False
    # speeding up, and slowing for anything but a stop, at most this (m/s^2): a base
    # pitches when it accelerates, and the sensors see the floor move (robot_app.ramp)
    accel_mps2: float = 0.1


@dataclass(frozen=True)
class TimeoutConfig:
    sensor_timeout_s: float = 1.0
    reconnect_min_s: float = 0.5
    reconnect_max_s: float = 8.0


@dataclass(frozen=True)
class SimConfig:
    world: str = "configs/worlds/default.yaml"
    seed: int = 0
    duration_s: float = 60.0
    rays_per_zone: int = 256
    sensor_rate_hz: float = 4.0


@dataclass(frozen=True)
class AppConfig:
    sensors: tuple[SensorConfig, ...] = ()
    range_m: float = 0.5
    base: BaseConfig = field(default_factory=BaseConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    timeouts: TimeoutConfig = field(default_factory=TimeoutConfig)
    log_dir: str = "logs"
    sim: SimConfig | None = None
    source: str = "<defaults>"

    def to_dict(self) -> dict[str, Any]:
        """The config as used, in the YAML form (written into every session log)."""
        d = dataclasses.asdict(self)
        d.pop("source")
        if d["sim"] is None:
            d.pop("sim")
        return _plain(d)

    def replace(self, **changes) -> AppConfig:
        return dataclasses.replace(self, **changes)


def _plain(v):
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    return v


# -- loading -----------------------------------------------------------------------------
def load_config(path: str | Path) -> AppConfig:
    """Read and validate a config file (``yaml.safe_load`` rules, duplicate keys refused)."""
    data = load_yaml(path, "config file")
    return config_from_dict({} if data is None else data, where=str(path))


def config_from_dict(data: Any, where: str = "<dict>") -> AppConfig:
    r = Reader(data, where, "")
    range_m = r.number("range_m", 0.5, min=0.05, max=1.5)
    sensors = tuple(_sensor(item, range_m) for item in r.items("sensors"))
    names = [s.name for s in sensors]
    if len(set(names)) != len(names):
        raise r.fail("sensors", f"sensor names must be unique, got {names}")
    cfg = AppConfig(
        sensors=sensors,
        range_m=range_m,
        base=_base(r.child("base")),
        detector=_detector(r.child("detector")),
        calibration=_calibration(r.child("calibration")),
        policy=_policy(r.child("policy")),
        timeouts=_timeouts(r.child("timeouts")),
        log_dir=r.string("log_dir", "logs"),
        sim=_sim(r.child("sim")),
        source=where,
    )
    r.done()
    _check_can_detect(cfg)
    _check_ports(cfg)
    return cfg


def _check_can_detect(cfg: AppConfig) -> None:
    """A frame is a deviation when its p-value is at most ``target_fpr``; with ``n``
    calibration frames the smallest p-value is ``1 / (n + 1)``. Fewer frames than that
    allows would make a robot that never sees anything: refused."""
    n, fpr = cfg.calibration.frames, cfg.detector.target_fpr
    if (n + 1) * fpr < 1.0 - 1e-12:
        need = math.ceil(1.0 / fpr - 1e-9) - 1
        raise ConfigError(
            f"{cfg.source}: calibration.frames {n} with detector.target_fpr {fpr:g}: the "
            f"smallest p-value, 1/{n + 1} = {1.0 / (n + 1):.3f}, is above target_fpr, so "
            f"nothing could ever be called a deviation (a blind robot); use frames >= {need} "
            f"or target_fpr >= {1.0 / (n + 1):.3f}"
        )


def _sensor(r: Reader, default_range: float) -> SensorConfig:
    s = SensorConfig(
        name=_name(r),
        port=r.string("port", None) if r.raw("port", None) is not None else None,
        position_m=tuple(r.vector("position_m", 3, [0.16, 0.0, 0.10])),
        yaw_deg=r.number("yaw_deg", 0.0, min=-180.0, max=180.0),
        pitch_deg=r.number("pitch_deg", DEFAULT_PITCH_DEG, min=-90.0, max=90.0),
        roll_deg=_roll(r),
        range_m=r.number("range_m", default_range, min=0.05, max=1.5),
    )
    if s.position_m[2] <= 0:
        raise r.fail(
            "position_m", f"the sensor must sit above the floor (z > 0), got {s.position_m[2]}"
        )
    r.done()
    return s


def _name(r: Reader) -> str:
    # it becomes a file name (models/<name>.npz): drivers.schema.name_problem's rule
    return r.name("name", what="a sensor name")


def port_identity(port: str) -> str:
    """What makes two ports the same device: a pyserial URL (``loop://``,
    ``socket://host:port``) as written, a device path with its symlinks resolved and
    doubled slashes and ``..`` collapsed (``/dev/serial/by-id/...`` is its ``/dev/ttyACM0``)."""
    if "://" in port:
        return port
    return os.path.realpath(os.path.expanduser(port))


def _check_ports(cfg: AppConfig) -> None:
    """Refuse one device named twice (two sensors, or a sensor and the base), however it
    is spelled: both readers would take each other's bytes."""
    keys = [(f"sensors[{i}].port", repr(s.name), s.port) for i, s in enumerate(cfg.sensors)]
    keys.append(("base.port", "the base", cfg.base.port if cfg.base.type == "create2" else None))
    seen: dict[str, tuple[str, str, str]] = {}
    for key, who, port in keys:
        if port is None:
            continue
        ident = port_identity(port)
        if ident in seen:
            first_key, first_who, first_port = seen[ident]
            spelled = (
                "" if first_port == port else f" ({first_port} and {port} are both {ident})"
            )
            raise ConfigError(
                f"{cfg.source}: {first_key} and {key}: {first_who} and {who} are both on port "
                f"{first_port}{spelled}; each sensor and the base need a port of their own"
            )
        seen[ident] = (key, who, port)


def _roll(r: Reader) -> float:
    roll = r.number("roll_deg", 0.0, min=-360.0, max=360.0)
    if abs(roll / 90.0 - round(roll / 90.0)) > 1e-9:
        raise r.fail("roll_deg", f"the package mounts at a multiple of 90 deg, got {roll}")
    return roll


def _base(r: Reader | None) -> BaseConfig:
    if r is None:
        return BaseConfig()
    # YAML reads an unquoted ``type: null`` as None: that is the null base too
    kind = "null" if r.raw("type", None) is None else r.string("type", choices=BASES)
    port = r.raw("port", None)
    b = BaseConfig(
        type=kind,
        port=None if port is None else r.string("port"),
        wheel_base_m=r.number("wheel_base_m", 0.235, min=0.05, max=2.0),
        deadline_s=r.number("deadline_s", 0.3, min=0.05, max=5.0),
        max_decel_mps2=r.number("max_decel_mps2", 0.5, min=0.05, max=10.0),
    )
    if kind == "create2" and b.port is None:
        raise r.fail("port", "a create2 base needs its serial port")
    r.done()
    return b


def _detector(r: Reader | None) -> DetectorConfig:
    if r is None:
        return DetectorConfig()
    comps = r.vector("components", 2, [1, 15])
    if not (
        comps[0] == int(comps[0]) and comps[1] == int(comps[1]) and 1 <= comps[0] <= comps[1] <= 64
    ):
        raise r.fail(
            "components",
            "expected [min, max] whole numbers with 1 <= min <= max <= 64, got "
            f"{r.raw('components', [1, 15])}",  # as written: [5, 1], not [5.0, 1.0]
        )
    d = DetectorConfig(
        kind=r.string("kind", "histogram", choices=DETECTORS),
        target_fpr=r.number("target_fpr", 0.05, min=1e-4, max=0.5),
        components=(int(comps[0]), int(comps[1])),
        sigma=r.number("sigma", 5.0, min=0.1, max=1000.0),
        random_state=r.integer("random_state", 0, min=0),
    )
    r.done()
    return d


def _calibration(r: Reader | None) -> CalibrationConfig:
    if r is None:
        return CalibrationConfig()
    frames = r.integer("frames", 30, min=5)
    c = CalibrationConfig(
        frames=frames,
        speed_mps=r.number("speed_mps", 0.05, min=0.0, max=0.3),
        speed_swing=r.number("speed_swing", 0.6, min=0.0, max=0.9),
        weave_deg=r.number("weave_deg", 30.0, min=0.0, max=45.0),
        time_limit_s=r.number("time_limit_s", 60.0, min=1.0, max=3600.0),
        validation_frames=r.integer("validation_frames", 15, min=0),
        max_frames=r.integer("max_frames", max(90, frames), min=5),
        cruise_frames=r.integer("cruise_frames", 40, min=0, max=1000),
    )
    if c.cruise_frames and c.cruise_frames <= CRUISE_VALIDATION + 4:
        raise r.fail(
            "cruise_frames",
            f"0 (off) or more than {CRUISE_VALIDATION + 4} (the last {CRUISE_VALIDATION} "
            f"check the refit), got {c.cruise_frames}",
        )
    if c.validation_frames and c.validation_frames < 5:
        raise r.fail("validation_frames", f"0 (no check) or at least 5, got {c.validation_frames}")
    if c.max_frames < c.frames:
        raise r.fail("max_frames", f"must be >= frames ({c.frames}), got {c.max_frames}")
    r.done()
    return c


def _policy(r: Reader | None) -> PolicyConfig:
    if r is None:
        return PolicyConfig()
    d = PolicyConfig()
    p = PolicyConfig(
        cruise_mps=r.number("cruise_mps", d.cruise_mps, min=0.0, max=0.5),
        slow_mps=r.number("slow_mps", d.slow_mps, min=0.0, max=0.5),
        turn_radps=r.number("turn_radps", d.turn_radps, min=0.05, max=4.0),
        backoff_mps=r.number("backoff_mps", d.backoff_mps, min=0.0, max=0.5),
        backoff_s=r.number("backoff_s", d.backoff_s, min=0.0, max=10.0),
        boxed_s=r.number("boxed_s", d.boxed_s, min=0.5, max=60.0),
        side_deg=r.number("side_deg", d.side_deg, min=0.0, max=60.0),
        zone_threshold=r.number("zone_threshold", d.zone_threshold, min=0.5, max=1.0),
        enter_k=r.integer("enter_k", d.enter_k, min=1),
        enter_n=r.integer("enter_n", d.enter_n, min=1),
        clear_m=r.integer("clear_m", d.clear_m, min=1),
        latency_s=r.number("latency_s", d.latency_s, min=0.0, max=2.0),
        frame_middle_s=r.number("frame_middle_s", d.frame_middle_s, min=0.0, max=2.0),
        frame_period_s=r.number("frame_period_s", d.frame_period_s, min=0.02, max=5.0),
        clear_turn_s=r.number("clear_turn_s", d.clear_turn_s, min=0.0, max=10.0),
        turn_memory_s=r.number("turn_memory_s", d.turn_memory_s, min=0.0, max=60.0),
        decision=r.string("decision", d.decision, choices=DECISIONS),
        false_stops_per_hour=r.number(
            "false_stops_per_hour", d.false_stops_per_hour, min=1e-3, max=3600.0
        ),
        learn_new_floors=r.boolean("learn_new_floors", d.learn_new_floors),
        map_object_s=r.number("map_object_s", d.map_object_s, min=0.0, max=60.0),
        map_missing_s=r.number("map_missing_s", d.map_missing_s, min=0.0, max=120.0),
        map_unseen_s=r.number("map_unseen_s", d.map_unseen_s, min=0.0, max=300.0),
        robot_radius_m=r.number("robot_radius_m", d.robot_radius_m, min=0.01, max=1.0),
        stop_margin_m=r.number("stop_margin_m", d.stop_margin_m, min=0.0, max=0.5),
        slow_margin_m=r.number("slow_margin_m", d.slow_margin_m, min=0.0, max=1.0),
        stop_gap_m=r.number("stop_gap_m", d.stop_gap_m, min=0.0, max=1.0),
        missing_margin_m=r.number("missing_margin_m", d.missing_margin_m, min=0.0, max=0.5),
        approach_s=r.number("approach_s", d.approach_s, min=0.1, max=20.0),
        beside_mps=r.number("beside_mps", d.beside_mps, min=0.0, max=0.5),
        max_turn_s=r.number("max_turn_s", d.max_turn_s, min=0.5, max=60.0),
        heading_radps=r.number("heading_radps", d.heading_radps, min=0.0, max=2.0),
        accel_mps2=r.number("accel_mps2", d.accel_mps2, min=0.0, max=20.0),
        heading_weight=r.number("heading_weight", d.heading_weight, min=0.0, max=10.0),
        steer_around=r.boolean("steer_around", d.steer_around),
        steer_home_beside=r.boolean("steer_home_beside", d.steer_home_beside),
        arc_seen_s=r.number("arc_seen_s", d.arc_seen_s, min=0.0, max=60.0),
        unlocated_stops=r.boolean("unlocated_stops", d.unlocated_stops),
    )
    if p.enter_k > p.enter_n:
        raise r.fail("enter_k", f"must be <= enter_n ({p.enter_n}), got {p.enter_k}")
    if p.slow_mps > p.cruise_mps:
        raise r.fail("slow_mps", f"must be <= cruise_mps ({p.cruise_mps}), got {p.slow_mps}")
    r.done()
    return p


def _timeouts(r: Reader | None) -> TimeoutConfig:
    if r is None:
        return TimeoutConfig()
    t = TimeoutConfig(
        sensor_timeout_s=r.number("sensor_timeout_s", 1.0, min=0.1, max=60.0),
        reconnect_min_s=r.number("reconnect_min_s", 0.5, min=0.01, max=60.0),
        reconnect_max_s=r.number("reconnect_max_s", 8.0, min=0.01, max=600.0),
    )
    if t.reconnect_max_s < t.reconnect_min_s:
        raise r.fail("reconnect_max_s", "must be >= reconnect_min_s")
    r.done()
    return t


def rays_problem(rays: int) -> str | None:
    """What is wrong with ``rays`` as the emulator's rays per zone, or None (the one rule
    for ``sim.rays_per_zone`` and the commands' ``--rays``)."""
    if not (0 < rays <= 4096 and math.isqrt(rays) ** 2 == rays):
        return "must be a square number from 1 to 4096"
    return None


def _sim(r: Reader | None) -> SimConfig | None:
    if r is None:
        return None
    rays = r.integer("rays_per_zone", 256)
    if (why := rays_problem(rays)) is not None:
        raise r.fail("rays_per_zone", f"{why}, got {rays}")
    s = SimConfig(
        world=r.string("world", "configs/worlds/default.yaml"),
        seed=r.integer("seed", 0, min=0),
        duration_s=r.number("duration_s", 60.0, min=0.1, max=86400.0),
        rays_per_zone=rays,
        sensor_rate_hz=r.number("sensor_rate_hz", 4.0, min=0.5, max=30.0),
    )
    r.done()
    return s
