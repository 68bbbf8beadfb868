"""The world's data model: floor regions, drops, obstacles, light, the robot and its sensors.

The file format and its rules are documented in ``sim.world``; ``sim.world_loader`` reads
files into these classes. This module imports neither (the loader depends on the model,
not both ways).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.geometry import Scene
from sim.parts import Part
from sim.zones import TOP_EDGE_DEG


@dataclass
class Obstacle:
    """A named obstacle: its ``spec`` (the file's mapping, for ``to_dict``), its parts and
    its ``type`` (box, cylinder, sphere, cable, wall, mesh, or an object kind such as
    ``tennis_ball``); ``scattered`` ones were placed by a ``scatter`` entry."""

    name: str
    spec: dict
    parts: list[Part]
    type: str = "box"
    scattered: bool = False

    def height_m(self) -> float:
        return max(p.top_m() for p in self.parts)


@dataclass
class Region:
    material: str
    polygon: np.ndarray
    z_m: float
    spec: dict


@dataclass(frozen=True)
class SensorMount:
    name: str
    position: tuple[float, float, float]  # robot frame: x forward, y left, z up
    yaw_deg: float
    pitch_deg: float  # below the horizon
    roll_deg: float = 0.0  # about the optical axis, drivers/tmf8820/zones.py's convention


@dataclass(frozen=True)
class RobotSpec:
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)  # x, y, yaw_deg
    radius_m: float = 0.17
    wheel_base_m: float = 0.235
    max_speed_mps: float = 0.5
    max_accel_mps2: float = 1.0
    max_omega_radps: float = 2.0
    clearance_m: float = 0.01
    height_m: float = 0.09
    # the mount's rocking sd on carpet at 0.2 m/s (sim.mount), and of its height: off by
    # default. No source for the amplitude; at the assumed 0.3 deg (0.5 mm) the rocking,
    # which scales with speed, is 4x smaller on the 0.05 m/s calibration drive than at
    # cruise, and the models call cruising frames deviations (open solid carpet, 120 s:
    # 15 false avoidances against 0 without it). A world sets it: robot: {vibration_deg}.
    vibration_deg: float = 0.0
    heave_mm: float = 0.0
    pitch_per_accel_deg: float = 0.5  # pitch per m/s^2 of acceleration (sim.mount)
    roll_per_accel_deg: float = 0.5  # roll per m/s^2 of lateral acceleration
    wheel_x_m: float = 0.0  # the drive wheels' contact points, ahead of the centre
    caster_x_m: float = 0.13  # the caster's contact point, ahead of the centre

    def contact_points(self) -> dict[str, tuple[float, float]]:
        """Robot-frame ``(x, y)`` of what the robot stands on: ``left_wheel``,
        ``right_wheel`` (``wheel_base_m / 2`` to each side) and ``caster``."""
        half = self.wheel_base_m / 2
        return {
            "left_wheel": (self.wheel_x_m, half),
            "right_wheel": (self.wheel_x_m, -half),
            "caster": (self.caster_x_m, 0.0),
        }


def default_mounts(robot: RobotSpec, height_m: float = 0.10) -> list[SensorMount]:
    """Three sensors on the robot's front edge at yaw -30, 0, +30 deg, 10 cm up."""
    out = []
    for name, yaw in (("right", -30.0), ("centre", 0.0), ("left", 30.0)):
        r = robot.radius_m - 0.01
        a = math.radians(yaw)
        out.append(
            SensorMount(name, (r * math.cos(a), r * math.sin(a), height_m), yaw, TOP_EDGE_DEG)
        )
    return out


@dataclass
class World:
    name: str
    seed: int
    ambient: float
    regions: list[Region]
    below: tuple[float, str] | None  # (depth_m, material)
    obstacles: list[Obstacle]
    robot: RobotSpec
    sensors: list[SensorMount]
    scatter: list[dict] = field(default_factory=list)
    explicit_sensors: bool = False
    source: str = "<dict>"
    base_dir: str | None = None  # where mesh files are found (the world file's folder)
    # a frame integrates the sensor's path: over this long, from this many poses (sim.env)
    frame_integration_s: float = 0.23
    frame_instants: int = 5

    def scene(self) -> Scene:
        from sim.world_scene import build_scene

        return build_scene(self)

    def space(self):
        """``(space, names)``: a pymunk space with a static footprint for every part the
        robot can hit, and footprint shape -> obstacle name (``sim.space.build_space``
        gives the obstacles and parts themselves)."""
        from sim.space import build_space

        space, owners = build_space(self.obstacles, self.robot.clearance_m, self.robot.height_m)
        return space, {shape: ob.name for shape, (ob, _) in owners.items()}

    def to_dict(self) -> dict:
        out = {
            "name": self.name,
            "seed": self.seed,
            "ambient": self.ambient,
            "surface": [r.spec for r in self.regions],
            "obstacles": [o.spec for o in self.obstacles if not o.scattered],
            "robot": {
                "start": list(self.robot.start),
                **{
                    k: getattr(self.robot, k)
                    for k in RobotSpec.__dataclass_fields__
                    if k != "start"
                },
            },
        }
        if self.below is not None:
            out["below"] = {"depth_m": self.below[0], "material": self.below[1]}
        if (self.frame_integration_s, self.frame_instants) != (0.23, 5):
            out["frame"] = {
                "integration_s": self.frame_integration_s,
                "instants": self.frame_instants,
            }
        if self.scatter:
            out["scatter"] = self.scatter
        if self.explicit_sensors:
            out["sensors"] = [
                {
                    "name": m.name,
                    "at": list(m.position),
                    "yaw_deg": m.yaw_deg,
                    "pitch_deg": m.pitch_deg,
                    "roll_deg": m.roll_deg,
                }
                for m in self.sensors
            ]
        return out
