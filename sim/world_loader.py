"""Reading world files into ``sim.world_model.World``, refusing anything wrong with a clear error.

The format is documented in ``sim.world``. ``load_world(path)`` reads a file (through
``drivers.schema.load_yaml``: safe YAML, no duplicate keys, UTF-8 text, at most 1 MB) and
checks that the robot starts clear; ``load_world_dict(data)`` reads a document already
parsed. Every error is a ``ConfigError`` naming the file and the key.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from drivers.errors import ConfigError
from drivers.schema import Reader, load_yaml
from sim import mesh as meshes
from sim.materials import MATERIALS
from sim.objects import OBJECT_KINDS, paper_object
from sim.parts import Part, box, cable
from sim.world_model import Obstacle, Region, RobotSpec, SensorMount, World, default_mounts
from sim.zones import TOP_EDGE_DEG

BOUND_M = 1000.0  # every coordinate within +-1 km
MAX_SIZE_M = 100.0  # every size and height
MAX_SCATTER = 1000  # scattered objects in one world, all entries together
MAX_PARTS = 20_000  # solids in one world
OBSTACLE_TYPES = ("box", "cylinder", "sphere", "cable", "wall", "object", "mesh")


def load_world(path: str | Path, *, check_start: bool = True) -> World:
    """The world in the YAML file ``path``; mesh files are found relative to it.

    ``check_start``: refuse a robot that starts with a wheel or the caster off the
    surface or over a drop, or inside an obstacle (``sim.incidents.start_problem``).
    """
    path = Path(path)
    data = load_yaml(path, "world file")
    return load_world_dict(data, where=str(path), base_dir=path.parent, check_start=check_start)


def load_world_dict(
    data: dict,
    where: str = "<dict>",
    *,
    base_dir: str | Path | None = None,
    check_start: bool = False,
) -> World:
    """The world in an already parsed document ``data``; ``where`` names it in errors;
    ``base_dir``: where relative mesh files are (default: the current directory).
    ``check_start``: refuse a robot that starts off the surface, over a drop or inside
    an obstacle, as ``load_world`` (and so every command reading a world file) does;
    off by default here for documents built in code that place the robot themselves
    to take pictures (the datasets' captures, the cliff fit)."""
    r = Reader(data, where, "")
    name = r.string("name", "world")
    seed = r.integer("seed", 0, min=0, max=2**63 - 1)
    ambient = r.number("ambient", 1.0, min=0.0, max=1e3)
    regions = [_region(item) for item in r.items("surface")]
    if not regions:
        raise r.fail("surface", "needs at least one region to stand on")
    below = None
    b = r.child("below")
    if b is not None:
        below = (b.number("depth_m", min=0.001, max=MAX_SIZE_M), _material(b, "material", "wood"))
        b.done()
    robot = _robot(r.child("robot"))
    folder = Path(base_dir) if base_dir is not None else None
    obstacles = [_obstacle(item, i, folder, robot) for i, item in enumerate(r.items("obstacles"))]
    scatter = []
    total = 0
    for i, item in enumerate(r.items("scatter")):
        spec, placed = _scatter(item, i, MAX_SCATTER - total)
        total += len(placed)
        scatter.append(spec)
        obstacles.extend(placed)
    n_parts = sum(len(o.parts) for o in obstacles)
    if n_parts > MAX_PARTS:
        raise r.fail("obstacles", f"{n_parts} solids; at most {MAX_PARTS} are allowed")
    integration_s, instants = 0.23, 5
    f = r.child("frame")
    if f is not None:  # a frame integrates the sensor's path (sim.env.SimEnv)
        integration_s = f.number("integration_s", integration_s, min=0.0, max=10.0)
        instants = f.integer("instants", instants, min=1, max=64)
        f.done()
    sensor_items = r.items("sensors")
    sensors = [_sensor(item) for item in sensor_items] or default_mounts(robot)
    if len({m.name for m in sensors}) != len(sensors):
        raise r.fail("sensors", "sensor names must be unique")
    r.done()
    world = World(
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
        base_dir=None if folder is None else str(folder),
        frame_integration_s=integration_s,
        frame_instants=instants,
    )
    if check_start:
        from sim.incidents import start_problem

        problem = start_problem(world)
        if problem is not None:
            raise ConfigError(f"{where}: robot.start: {problem}")
    return world


def name_problem(name: str) -> str | None:
    """Why ``name`` cannot name a sensor (it names files: ``models/<name>.npz``), or None.

    The rule of the app's config (``robot_app/config.py``: 1-64 bytes of UTF-8 without
    slashes or control characters), with every control character (NUL included) and
    the names ``.`` and ``..`` refused too."""
    if not name or len(name.encode("utf-8", "surrogatepass")) > 64:
        return "1-64 bytes"
    if any(c in "/\\" or ord(c) < 32 or ord(c) == 127 for c in name) or name in (".", ".."):
        return "1-64 bytes without slashes or control characters, and not '.' or '..'"
    return None


def _material(r: Reader, key: str, default=...) -> str:
    return r.string(key, default, choices=MATERIALS)


def _region(r: Reader) -> Region:
    material = _material(r, "material")
    z = r.number("z_m", 0.0, min=-MAX_SIZE_M, max=0.5)
    if r.has("rect") == r.has("polygon"):
        raise r.fail("rect", "give exactly one of rect: [x0, y0, x1, y1] or polygon: [[x, y], ...]")
    if r.has("rect"):
        x0, y0, x1, y1 = r.vector("rect", 4, min=-BOUND_M, max=BOUND_M)
        if not (x1 > x0 and y1 > y0):
            raise r.fail("rect", f"needs x1 > x0 and y1 > y0, got {[x0, y0, x1, y1]}")
        poly = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    else:
        poly = np.array(r.points("polygon", 3, bound=BOUND_M))
    r.done()
    return Region(material, poly, z, dict(r.data))


def _obstacle(r: Reader, i: int, folder: Path | None, robot: RobotSpec) -> Obstacle:
    kind = r.string("type", choices=OBSTACLE_TYPES)
    obj = r.string("kind", choices=OBJECT_KINDS) if kind == "object" else None
    name = r.string("name", f"{obj or kind}{i}")
    if obj is not None:
        x, y, yaw = _at(r, yaw=True)
        parts = paper_object(obj, x, y, yaw)
    elif kind == "box":
        x, y, yaw = _at(r, yaw=True)
        length, width, height = _sizes(r, "size", 3)
        z0 = r.number("z_min_m", 0.0, min=0.0, max=MAX_SIZE_M)
        parts = [
            box(x, y, yaw, length, width, z0, z0 + height, _material(r, "material", "plastic"))
        ]
    elif kind == "cylinder":
        x, y, _ = _at(r)
        rad = r.number("radius_m", min=1e-4, max=MAX_SIZE_M)
        h = r.number("height_m", min=1e-4, max=MAX_SIZE_M)
        parts = [Part("cylinder", (x, y, rad, 0.0, h), _material(r, "material", "plastic"))]
    elif kind == "sphere":
        x, y, _ = _at(r)
        rad = r.number("radius_m", min=1e-4, max=MAX_SIZE_M)
        parts = [Part("sphere", (x, y, rad, rad), _material(r, "material", "felt"))]
    elif kind == "cable":
        rad = r.number("radius_m", 0.0035, min=1e-4, max=1.0)
        pts = r.points("points", bound=BOUND_M)
        parts = cable(pts, rad, _material(r, "material", "rubber"))
    elif kind == "mesh":
        parts = [_mesh(r, folder)]
    else:
        (ax, ay) = r.vector("from", 2, min=-BOUND_M, max=BOUND_M)
        (bx, by) = r.vector("to", 2, min=-BOUND_M, max=BOUND_M)
        thick = r.number("thickness_m", 0.05, min=0.001, max=MAX_SIZE_M)
        h = r.number("height_m", 1.0, min=0.01, max=MAX_SIZE_M)
        length = math.hypot(bx - ax, by - ay)
        if length <= 0:
            raise r.fail("to", "must differ from 'from'")
        yaw = math.degrees(math.atan2(by - ay, bx - ax))
        material = _material(r, "material", "painted_wall")
        parts = [box((ax + bx) / 2, (ay + by) / 2, yaw, length, thick, 0.0, h, material)]
    r.done()
    return Obstacle(name, dict(r.data), parts, type=obj or kind)


def _mesh(r: Reader, folder: Path | None) -> Part:
    file = r.string("file")
    x, y, yaw = _at(r, yaw=True)
    scale = r.number("scale", 1.0, min=1e-6, max=1e3)
    z_m = r.number("z_m", 0.0, min=-MAX_SIZE_M, max=MAX_SIZE_M)
    material = _material(r, "material", "plastic")
    path = Path(file) if folder is None else folder / file
    tri = meshes.place(meshes.load_triangles(path, r.location("file")), x, y, yaw, scale, z_m)
    if not (np.isfinite(tri).all() and np.abs(tri).max() <= BOUND_M):
        raise r.fail("scale", f"the placed mesh {file} reaches beyond +-{BOUND_M} m")
    return Part("mesh", (float(tri[:, :, 2].min()), float(tri[:, :, 2].max())), material, tri)


def _at(r: Reader, yaw: bool = False) -> tuple[float, float, float]:
    v = r.vector("at", (3, 2) if yaw else (2,), min=-BOUND_M, max=BOUND_M)
    return v[0], v[1], v[2] if len(v) == 3 else 0.0


def _sizes(r: Reader, key: str, n: int) -> list[float]:
    v = r.vector(key, n, max=MAX_SIZE_M)
    if not all(x > 0 for x in v):
        raise r.fail(key, f"every size must be > 0, got {v}")
    return v


def _scatter(r: Reader, i: int, room: int) -> tuple[dict, list[Obstacle]]:
    kinds = r.raw("kinds", list(OBJECT_KINDS[:-1]))
    if (
        not isinstance(kinds, list)
        or not kinds
        or not all(isinstance(k, str) and k in OBJECT_KINDS for k in kinds)
    ):
        raise r.fail("kinds", f"expected a list of object kinds from {list(OBJECT_KINDS)}")
    count = r.integer("count", min=0)
    if count > room:
        raise r.fail(
            "count",
            f"{count} objects would exceed the limit of {MAX_SCATTER} scattered objects "
            f"per world ({room} left)",
        )
    x0, y0, x1, y1 = r.vector("region", 4, min=-BOUND_M, max=BOUND_M)
    if not (x1 > x0 and y1 > y0):
        raise r.fail("region", f"needs x1 > x0 and y1 > y0, got {[x0, y0, x1, y1]}")
    seed = r.integer("seed", 0, min=0, max=2**63 - 1)
    r.done()
    rng = np.random.default_rng(seed)
    placed = []
    for k in range(count):
        kind = kinds[int(rng.integers(len(kinds)))]
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        yaw = rng.uniform(0, 360)
        placed.append(
            Obstacle(
                f"scatter{i}_{kind}{k}", {}, paper_object(kind, x, y, yaw), kind, scattered=True
            )
        )
    return dict(r.data), placed


def _robot(r: Reader | None) -> RobotSpec:
    if r is None:
        return RobotSpec()
    d = RobotSpec()
    start = r.vector("start", 3, [0.0, 0.0, 0.0], min=-BOUND_M, max=BOUND_M)
    radius = r.number("radius_m", d.radius_m, min=0.01, max=10.0)
    spec = RobotSpec(
        start=tuple(start),
        radius_m=radius,
        wheel_base_m=r.number("wheel_base_m", d.wheel_base_m, min=0.01, max=2 * radius),
        max_speed_mps=r.number("max_speed_mps", d.max_speed_mps, min=0.0, max=100.0),
        max_accel_mps2=r.number("max_accel_mps2", d.max_accel_mps2, min=0.01, max=1e3),
        max_omega_radps=r.number("max_omega_radps", d.max_omega_radps, min=0.0, max=1e3),
        clearance_m=r.number("clearance_m", d.clearance_m, min=0.0, max=1.0),
        height_m=r.number("height_m", d.height_m, min=0.01, max=10.0),
        vibration_deg=r.number("vibration_deg", d.vibration_deg, min=0.0, max=10.0),
        heave_mm=r.number("heave_mm", d.heave_mm, min=0.0, max=50.0),
        pitch_per_accel_deg=r.number(
            "pitch_per_accel_deg", d.pitch_per_accel_deg, min=0.0, max=20.0
        ),
        roll_per_accel_deg=r.number("roll_per_accel_deg", d.roll_per_accel_deg, min=0.0, max=20.0),
        wheel_x_m=r.number("wheel_x_m", d.wheel_x_m, min=-radius, max=radius),
        caster_x_m=r.number("caster_x_m", d.caster_x_m, min=-radius, max=radius),
    )
    r.done()
    return spec


def _sensor(r: Reader) -> SensorMount:
    name = r.string("name")
    problem = name_problem(name)
    if problem is not None:
        # the name becomes a file name (a session's models/<name>.npz)
        raise r.fail("name", f"a sensor name is {problem}, got {name!r}")
    at = r.vector("at", 3, min=-10.0, max=10.0)
    if at[2] <= 0.0:
        raise r.fail("at", f"the sensor is at z = {at[2]} m, on or below the floor (z must be > 0)")
    m = SensorMount(
        name,
        tuple(at),
        r.number("yaw_deg", 0.0, min=-360.0, max=360.0),
        r.number("pitch_deg", TOP_EDGE_DEG, min=-90.0, max=90.0),
        r.number("roll_deg", 0.0, min=-360.0, max=360.0),
    )
    r.done()
    return m
