"""The YAML world: floor regions, drops, obstacles, light, the robot and its sensors.

Format (every length in metres, angles in degrees; see ``configs/worlds/``)::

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
    scatter:                     # seeded random placement of the paper's objects
      - {kinds: [bottle_cap, fork], count: 5, region: [x0, y0, x1, y1], seed: 1}
    robot: {start: [x, y, yaw], radius_m: 0.17, wheel_base_m: 0.235, max_speed_mps: 0.5,
            max_accel_mps2: 1.0, max_omega_radps: 2.0, clearance_m: 0.01, height_m: 0.09,
            vibration_deg: 0.3}
    sensors:                     # optional; default: three looking forward at -30, 0, +30
      - {name: centre, at: [x, y, z], yaw_deg: 0, pitch_deg: 17.1, roll_deg: 0}

``pitch_deg`` is how far the sensor's axis points below the horizon; the default puts the
top edge of the field of view parallel to the floor (sensor-facts.md: the paper's "60 deg
incidence" and "top edge parallel" disagree; the top-edge reading is used). Unknown keys
and bad values raise ``ConfigError`` naming the file and the key. ``World.to_dict()``
round-trips through ``load_world_dict``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pymunk
import yaml

from drivers.errors import ConfigError
from sim.geometry import Scene
from sim.materials import MATERIALS
from sim.schema import Reader
from sim.zones import TOP_EDGE_DEG

OBJECT_KINDS = ("bottle_cap", "cable", "chair", "fork", "glove", "sd_card", "tennis_ball", "wall")
OBSTACLE_CATEGORY = 0b10
ROBOT_CATEGORY = 0b01


@dataclass(frozen=True)
class Part:
    """One solid: ``kind`` in box/cylinder/sphere/capsule with its numbers and material."""

    kind: str
    values: tuple
    material: str


@dataclass
class Obstacle:
    name: str
    spec: dict
    parts: list[Part]

    def height_m(self) -> float:
        return max(_top(p) for p in self.parts)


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
    roll_deg: float = 0.0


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

    # -- views ----------------------------------------------------------------------
    def scene(self) -> Scene:
        s = Scene()
        for r in self.regions:
            s.regions.append((r.z_m, r.polygon, s.material_index(r.material)))
        if self.below is not None:
            s.below = (-self.below[0], s.material_index(self.below[1]))
        for ob in self.obstacles:
            for p in ob.parts:
                m = s.material_index(p.material)
                if p.kind == "box":
                    s.boxes.append((*p.values, m))
                elif p.kind == "cylinder":
                    s.cylinders.append((*p.values, m))
                elif p.kind == "sphere":
                    s.spheres.append((*p.values, m))
                else:
                    a, b, r = p.values
                    s.capsules.append((np.array(a), np.array(b), r, m))
        return s

    def space(self) -> tuple[pymunk.Space, dict]:
        """A pymunk space with a static footprint for every part the robot can hit."""
        space = pymunk.Space()
        names: dict = {}
        filt = pymunk.ShapeFilter(categories=OBSTACLE_CATEGORY)
        for ob in self.obstacles:
            for p in ob.parts:
                if _top(p) <= self.robot.clearance_m or _bottom(p) >= self.robot.height_m:
                    continue  # the robot drives over it, or under it
                shape = _footprint(space.static_body, p)
                shape.filter = filt
                space.add(shape)
                names[shape] = ob.name
        return space, names

    def to_dict(self) -> dict:
        out = {
            "name": self.name,
            "seed": self.seed,
            "ambient": self.ambient,
            "surface": [r.spec for r in self.regions],
            "obstacles": [o.spec for o in self.obstacles if not o.name.startswith("scatter")],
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


# -- loading ------------------------------------------------------------------------
def load_world(path: str | Path) -> World:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{path}: cannot read world file: {err}") from err
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML: {err}") from err
    return load_world_dict(data, where=str(path))


def load_world_dict(data: dict, where: str = "<dict>") -> World:
    r = Reader(data, where, "")
    name = r.string("name", "world")
    seed = r.integer("seed", 0, min=0)
    ambient = r.number("ambient", 1.0, min=0.0)
    regions = [_region(item) for item in r.items("surface")]
    if not regions:
        raise r.fail("surface", "needs at least one region to stand on")
    below = None
    b = r.child("below")
    if b is not None:
        below = (b.number("depth_m", min=0.001), _material(b, "material", "wood"))
        b.done()
    obstacles = [_obstacle(item, i) for i, item in enumerate(r.items("obstacles"))]
    scatter = []
    for i, item in enumerate(r.items("scatter")):
        spec, placed = _scatter(item, i)
        scatter.append(spec)
        obstacles.extend(placed)
    robot = _robot(r.child("robot"))
    sensor_items = r.items("sensors")
    sensors = [_sensor(item) for item in sensor_items] or default_mounts(robot)
    if len({m.name for m in sensors}) != len(sensors):
        raise r.fail("sensors", "sensor names must be unique")
    r.done()
    return World(
        name,
        seed,
        ambient,
        regions,
        below,
        obstacles,
        robot,
        sensors,
        scatter,
        explicit_sensors=bool(sensor_items),
        source=where,
    )


def _material(r: Reader, key: str, default=...) -> str:
    return r.string(key, default, choices=MATERIALS)


def _region(r: Reader) -> Region:
    material = _material(r, "material")
    z = r.number("z_m", 0.0, max=0.5)
    if r.has("rect") == r.has("polygon"):
        raise r.fail("rect", "give exactly one of rect: [x0, y0, x1, y1] or polygon: [[x, y], ...]")
    if r.has("rect"):
        x0, y0, x1, y1 = r.vector("rect", 4)
        if not (x1 > x0 and y1 > y0):
            raise r.fail("rect", "needs x1 > x0 and y1 > y0")
        poly = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    else:
        poly = np.array(r.points("polygon", 3))
    r.done()
    return Region(material, poly, z, dict(r.data))


def _obstacle(r: Reader, i: int) -> Obstacle:
    kind = r.string("type", choices=("box", "cylinder", "sphere", "cable", "wall", "object"))
    obj = r.string("kind", choices=OBJECT_KINDS) if kind == "object" else None
    name = r.string("name", f"{obj or kind}{i}")
    if obj is not None:
        x, y, yaw = _at(r, yaw=True)
        parts = paper_object(obj, x, y, yaw)
    elif kind == "box":
        x, y, yaw = _at(r, yaw=True)
        length, width, height = r.vector("size", 3)
        z0 = r.number("z_min_m", 0.0, min=0.0)
        parts = [
            _box(x, y, yaw, length, width, z0, z0 + height, _material(r, "material", "plastic"))
        ]
    elif kind == "cylinder":
        x, y, _ = _at(r)
        rad, h = r.number("radius_m", min=1e-4), r.number("height_m", min=1e-4)
        parts = [Part("cylinder", (x, y, rad, 0.0, h), _material(r, "material", "plastic"))]
    elif kind == "sphere":
        x, y, _ = _at(r)
        rad = r.number("radius_m", min=1e-4)
        parts = [Part("sphere", (x, y, rad, rad), _material(r, "material", "felt"))]
    elif kind == "cable":
        rad = r.number("radius_m", 0.0035, min=1e-4)
        parts = _cable(r.points("points"), rad, _material(r, "material", "rubber"))
    else:
        (ax, ay), (bx, by) = r.vector("from", 2), r.vector("to", 2)
        thick, h = r.number("thickness_m", 0.05, min=0.001), r.number("height_m", 1.0, min=0.01)
        length = math.hypot(bx - ax, by - ay)
        if length <= 0:
            raise r.fail("to", "must differ from 'from'")
        yaw = math.degrees(math.atan2(by - ay, bx - ax))
        parts = [
            _box(
                (ax + bx) / 2,
                (ay + by) / 2,
                yaw,
                length,
                thick,
                0.0,
                h,
                _material(r, "material", "painted_wall"),
            )
        ]
    r.done()
    return Obstacle(name, dict(r.data), parts)


def _at(r: Reader, yaw: bool = False) -> tuple[float, float, float]:
    v = r.vector("at", (3, 2) if yaw else (2,))
    return v[0], v[1], v[2] if len(v) == 3 else 0.0


def _scatter(r: Reader, i: int) -> tuple[dict, list[Obstacle]]:
    kinds = r.raw("kinds", list(OBJECT_KINDS[:-1]))
    if not isinstance(kinds, list) or not kinds or any(k not in OBJECT_KINDS for k in kinds):
        raise r.fail("kinds", f"expected a list of object kinds from {list(OBJECT_KINDS)}")
    count = r.integer("count", min=0)
    x0, y0, x1, y1 = r.vector("region", 4)
    seed = r.integer("seed", 0, min=0)
    r.done()
    rng = np.random.default_rng(seed)
    placed = []
    for k in range(count):
        kind = kinds[int(rng.integers(len(kinds)))]
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        yaw = rng.uniform(0, 360)
        placed.append(Obstacle(f"scatter{i}_{kind}{k}", {}, paper_object(kind, x, y, yaw)))
    return dict(r.data), placed


def _robot(r: Reader | None) -> RobotSpec:
    if r is None:
        return RobotSpec()
    start = r.vector("start", 3, [0.0, 0.0, 0.0])
    spec = RobotSpec(
        start=tuple(start),
        radius_m=r.number("radius_m", 0.17, min=0.01),
        wheel_base_m=r.number("wheel_base_m", 0.235, min=0.01),
        max_speed_mps=r.number("max_speed_mps", 0.5, min=0.0),
        max_accel_mps2=r.number("max_accel_mps2", 1.0, min=0.01),
        max_omega_radps=r.number("max_omega_radps", 2.0, min=0.0),
        clearance_m=r.number("clearance_m", 0.01, min=0.0),
        height_m=r.number("height_m", 0.09, min=0.01),
        vibration_deg=r.number("vibration_deg", 0.3, min=0.0),
    )
    r.done()
    return spec


def _sensor(r: Reader) -> SensorMount:
    m = SensorMount(
        r.string("name"),
        tuple(r.vector("at", 3)),
        r.number("yaw_deg", 0.0),
        r.number("pitch_deg", TOP_EDGE_DEG, min=-90.0, max=90.0),
        r.number("roll_deg", 0.0),
    )
    r.done()
    return m


# -- the paper's objects at real sizes ------------------------------------------------
def _box(x, y, yaw_deg, length, width, z0, z1, material) -> Part:
    return Part("box", (x, y, math.radians(yaw_deg), length / 2, width / 2, z0, z1), material)


def _cable(points, radius, material) -> list[Part]:
    return [
        Part("capsule", ((a[0], a[1], radius), (b[0], b[1], radius), radius), material)
        for a, b in itertools.pairwise(points)
    ]


def paper_object(kind: str, x: float, y: float, yaw_deg: float = 0.0) -> list[Part]:
    """The paper's eight obstacles (Fig. 5) as solids, at their real sizes."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))

    def at(u, v):
        return x + c * u - s * v, y + s * u + c * v

    if kind == "bottle_cap":
        return [Part("cylinder", (x, y, 0.015, 0.0, 0.012), "plastic")]
    if kind == "sd_card":
        return [_box(x, y, yaw_deg, 0.032, 0.024, 0.0, 0.0021, "plastic")]
    if kind == "fork":
        return [_box(x, y, yaw_deg, 0.19, 0.025, 0.0, 0.012, "metal")]
    if kind == "glove":
        return [_box(x, y, yaw_deg, 0.24, 0.11, 0.0, 0.03, "fabric")]
    if kind == "tennis_ball":
        return [Part("sphere", (x, y, 0.0335, 0.0335), "felt")]
    if kind == "cable":
        u = np.linspace(-0.25, 0.25, 9)
        pts = [at(a, 0.04 * math.sin(12 * a)) for a in u]
        return _cable(pts, 0.0035, "rubber")
    if kind == "chair":
        legs = [
            Part("cylinder", (*at(du, dv), 0.012, 0.0, 0.45), "metal")
            for du in (-0.2, 0.2)
            for dv in (-0.2, 0.2)
        ]
        return legs + [_box(x, y, yaw_deg, 0.44, 0.44, 0.43, 0.47, "plastic")]
    if kind == "wall":
        return [_box(x, y, yaw_deg + 90.0, 1.5, 0.05, 0.0, 1.0, "painted_wall")]
    raise ConfigError(f"unknown object kind {kind!r}; known: {list(OBJECT_KINDS)}")


def _top(p: Part) -> float:
    if p.kind == "box":
        return p.values[6]
    if p.kind == "cylinder":
        return p.values[4]
    if p.kind == "sphere":
        return p.values[3] + p.values[2]
    return max(p.values[0][2], p.values[1][2]) + p.values[2]


def _bottom(p: Part) -> float:
    if p.kind == "box":
        return p.values[5]
    if p.kind == "cylinder":
        return p.values[3]
    if p.kind == "sphere":
        return p.values[3] - p.values[2]
    return min(p.values[0][2], p.values[1][2]) - p.values[2]


def _footprint(body: pymunk.Body, p: Part) -> pymunk.Shape:
    if p.kind == "box":
        x, y, yaw, hx, hy = p.values[:5]
        c, s = math.cos(yaw), math.sin(yaw)
        corners = [
            (x + c * u - s * v, y + s * u + c * v)
            for u, v in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))
        ]
        return pymunk.Poly(body, corners)
    if p.kind in ("cylinder", "sphere"):
        return pymunk.Circle(body, p.values[2], (p.values[0], p.values[1]))
    a, b, r = p.values
    return pymunk.Segment(body, (a[0], a[1]), (b[0], b[1]), r)
