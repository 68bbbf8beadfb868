"""The world's data model: floor regions, drops, obstacles, light, the robot and its sensors.

Format of a world file (every length in metres, angles in degrees; see ``configs/worlds/``;
read by ``sim.world_loader``)::

    name: kitchen
    seed: 0                      # textures and scattering
    ambient: 1.0                 # room light; 1.0 ~ the real captures' (~183 counts/bin on white)
    surface:                     # walkable regions, later ones on top of earlier ones
      - {material: solid_carpet, rect: [x0, y0, x1, y1]}
      - {material: tile, polygon: [[x, y], ...], z_m: -0.02}   # a divot 2 cm deep
    below: {depth_m: 0.75, material: wood}   # under the edges (a table top); omit: nothing
    obstacles:
      - {type: box, at: [x, y, yaw], size: [length, width, height], material: plastic}
      - {type: cylinder, at: [x, y], radius_m: 0.05, height_m: 0.3, material: metal}
      - {type: sphere, at: [x, y], radius_m: 0.03, material: felt}
      - {type: cable, points: [[x, y], ...], radius_m: 0.003, material: rubber}
      - {type: wall, from: [x, y], to: [x, y], height_m: 1.0, thickness_m: 0.05}
      - {type: object, kind: tennis_ball, at: [x, y, yaw]}   # the paper's objects
      - {type: mesh, file: meshes/pyramid.stl, at: [x, y, yaw], scale: 1.0,
         material: plastic, z_m: 0.0}     # STL or OBJ, file relative to the world file
    scatter:                     # seeded random placement of the paper's objects
      - {kinds: [bottle_cap, fork], count: 5, region: [x0, y0, x1, y1], seed: 1}
    robot: {start: [x, y, yaw], radius_m: 0.17, wheel_base_m: 0.235, wheel_x_m: 0.0,
            caster_x_m: 0.13, max_speed_mps: 0.5, max_accel_mps2: 1.0,
            max_omega_radps: 2.0, clearance_m: 0.01, height_m: 0.09, vibration_deg: 0.3}
    sensors:                     # optional; default: three looking forward at -30, 0, +30
      - {name: centre, at: [x, y, z], yaw_deg: 0, pitch_deg: 17.1, roll_deg: 0}

Every obstacle may have a ``name`` (default: its kind and index). A mesh's own
coordinates are metres after ``scale`` (``scale: 0.001`` for a file in millimetres),
z up from the floor, turned by ``yaw`` about its z axis and moved to ``(x, y)`` and
``z_m`` up; at most ``sim.mesh.MAX_TRIANGLES`` triangles.

Sensors: ``at`` is in the robot frame (x forward, y left, z up from the floor; z must be
above the floor). ``pitch_deg`` is how far the sensor's axis points below the horizon;
the default puts the top edge of the field of view parallel to the floor (sensor-facts.md:
the paper's "60 deg incidence" and "top edge parallel" disagree; the top-edge reading is
used). ``roll_deg`` is the package's roll about its optical axis as defined in
``drivers/tmf8820/zones.py`` (the one zone table): roll 0 is the datasheet layout, and
the lab's boards are mounted at ``roll_deg: -90``; it must be within [-360, 360].

The robot: its footprint is a circle of ``radius_m``; it stands on its two drive wheels
(contact points ``wheel_x_m`` ahead of the centre, ``wheel_base_m / 2`` to each side) and
a caster ``caster_x_m`` ahead. It falls when one of those three points is over no
surface or over a drop deeper than ``clearance_m``; it collides when its footprint
touches a part reaching above ``clearance_m`` (and starting below ``height_m``), or when
a point of its outline is over a floor raised more than ``clearance_m``.

Refused with ``ConfigError`` naming the file and the key: unknown keys, bad types and
ranges, zero or negative sizes, non-finite numbers, inverted rectangles, more than
``MAX_SCATTER`` scattered objects, coordinates beyond ``BOUND_M``; and by ``load_world``
(files), a robot that starts with a contact point off the surface or over a drop, or
inside an obstacle. ``World.to_dict()`` round-trips exactly through ``load_world_dict``.

This module holds the data model; it re-exports the loader (``load_world``,
``load_world_dict``), the object catalogue (``paper_object``, ``OBJECT_KINDS``) and the
footprints (``sim.space``) for the modules that import them from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.geometry import Scene
from sim.objects import OBJECT_KINDS, paper_object  # noqa: F401 (re-exported)
from sim.parts import Part
from sim.space import OBSTACLE_CATEGORY, ROBOT_CATEGORY  # noqa: F401 (re-exported)
from sim.space import footprint as _footprint  # noqa: F401 (re-exported)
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
    vibration_deg: float = 0.3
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


def __getattr__(name: str):
    # the loader imports this module, so it is re-exported lazily
    if name in ("load_world", "load_world_dict"):
        from sim import world_loader

        return getattr(world_loader, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
