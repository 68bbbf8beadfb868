"""What the live view draws, as plain numpy: zone footprints on the floor, the world map,
colours. No rerun here (``robot_app.viz.sink`` logs these), so it is unit-testable alone.

Frames: the world is x right, y up (metres); the robot frame is x forward, y left, z up;
a sensor's own frame is x along its axis, y left, z up before its roll. Zone directions
come from the one zone table (``drivers.tmf8820.zones``): each zone's angular extent at
roll 0, turned by the mount's roll about the optical axis exactly as
``zone_centres_deg(roll)`` turns the centres, then pitched down and yawed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from drivers.tmf8820 import zones
from robot_app.policy import LATERAL_M

N_ZONES = zones.N_ZONES

# -- colours ------------------------------------------------------------------------
MATERIAL_RGB = {
    "white": (245, 245, 245),
    "white_paper": (232, 230, 220),
    "patterned_carpet": (150, 95, 125),
    "solid_carpet": (96, 112, 150),
    "tile": (196, 198, 188),
    "wood": (176, 126, 76),
    "metal": (150, 155, 165),
    "plastic": (70, 140, 200),
    "felt": (200, 220, 60),
    "fabric": (120, 90, 160),
    "rubber": (40, 40, 40),
    "painted_wall": (215, 205, 190),
}
BELOW_SHADE = 0.35  # the floor under a table edge, drawn this much darker


def material_rgb(name: str) -> tuple[int, int, int]:
    """A fixed colour per material (unknown names get a stable colour of their own)."""
    if name in MATERIAL_RGB:
        return MATERIAL_RGB[name]
    h = sum((i + 1) * ord(c) for i, c in enumerate(name))
    return (80 + h % 150, 80 + (h // 7) % 150, 80 + (h // 49) % 150)


_GREEN = np.array([40, 170, 70], float)
_YELLOW = np.array([240, 200, 40], float)
_RED = np.array([225, 30, 30], float)
GREY = (150, 150, 150, 160)


def probability_rgba(p: np.ndarray, threshold: float, alpha: int = 200) -> np.ndarray:
    """Deviation probability -> colour ``(..., 4) uint8``: green at 0 through yellow just
    below ``threshold``, red at or above it (where the detector calls a deviation)."""
    p = np.clip(np.nan_to_num(np.asarray(p, float), nan=0.0), 0.0, 1.0)
    thr = float(threshold) if 0.0 < float(threshold) <= 1.0 else 1.0
    s = np.clip(p / thr, 0.0, 1.0)[..., None]
    rgb = _GREEN + (_YELLOW - _GREEN) * s
    rgb = np.where((p >= thr)[..., None], _RED, rgb)
    out = np.empty((*p.shape, 4), np.uint8)
    out[..., :3] = np.round(rgb).astype(np.uint8)
    out[..., 3] = alpha
    return out


# -- zones --------------------------------------------------------------------------
def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def mount_rotation(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """Sensor frame -> robot frame: roll about the optical axis, then pitch *down* by
    ``pitch_deg``, then yaw (left +)."""
    y, p = math.radians(yaw_deg), math.radians(pitch_deg)
    cy, sy, cp, sp = math.cos(y), math.sin(y), math.cos(p), math.sin(p)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
    ry = np.array([[cp, 0, sp], [0, 1.0, 0], [-sp, 0, cp]])  # +pitch tips x down
    return rz @ ry @ _rot_x(math.radians(roll_deg))


def zone_boundary_dirs(z: int, per_edge: int = 4) -> np.ndarray:
    """Unit directions ``(4 * per_edge, 3)`` around zone ``z``'s edge at roll 0."""
    az0, az1, el0, el1 = zone_extent_deg(z)
    t = np.linspace(0.0, 1.0, per_edge, endpoint=False)
    az = np.concatenate([az0 + (az1 - az0) * t, np.full(per_edge, az1),
                         az1 - (az1 - az0) * t, np.full(per_edge, az0)])  # fmt: skip
    el = np.concatenate([np.full(per_edge, el0), el0 + (el1 - el0) * t,
                         np.full(per_edge, el1), el1 - (el1 - el0) * t])  # fmt: skip
    a, e = np.radians(az), np.radians(el)
    return np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=1)


def zone_extent_deg(z: int) -> tuple[float, float, float, float]:
    return zones.zone_extent_deg(z)


def zone_centre_dir(z: int, roll_deg: float) -> np.ndarray:
    """The unit direction of zone ``z``'s centre in the sensor's unrolled frame (from
    ``zones.zone_centres_deg``)."""
    az, el = np.radians(zones.zone_centres_deg(roll_deg)[z])
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def floor_points(origin: np.ndarray, dirs: np.ndarray, range_m: float) -> np.ndarray:
    """Where rays from ``origin`` (robot frame, z up from the floor) meet the floor
    ``z = 0``, ``(n, 2)``; a ray that would reach it beyond ``range_m`` along its line of
    sight (or never) ends at ``range_m``, drawn at that point's place on the floor."""
    dz = dirs[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(dz < -1e-9, -origin[2] / dz, np.inf)
    t = np.minimum(t, range_m)
    return origin[None, :2] + t[:, None] * dirs[:, :2]


def zone_footprints(sensor: Mapping[str, Any], range_m: float | None = None) -> list[np.ndarray]:
    """Per zone, its outline on the floor in the robot frame, ``(k, 2)`` each (closed: the
    first point repeated at the end). ``sensor`` has ``position`` (x, y, z), ``yaw_deg``,
    ``pitch_deg`` (below the horizon), ``roll_deg`` and ``range_m``."""
    origin = np.asarray(sensor.get("position", (0.0, 0.0, 0.1)), float)
    rng = float(range_m if range_m is not None else sensor.get("range_m") or 1.0)
    rot = mount_rotation(
        float(sensor.get("yaw_deg", 0.0)),
        float(sensor.get("pitch_deg", 0.0)),
        float(sensor.get("roll_deg", 0.0)),
    )
    out = []
    for z in range(N_ZONES):
        pts = floor_points(origin, zone_boundary_dirs(z) @ rot.T, rng)
        out.append(np.vstack([pts, pts[:1]]))
    return out


def zone_centres_floor(sensor: Mapping[str, Any], range_m: float | None = None) -> np.ndarray:
    """``(9, 2)`` where each zone's centre ray meets the floor, robot frame."""
    origin = np.asarray(sensor.get("position", (0.0, 0.0, 0.1)), float)
    rng = float(range_m if range_m is not None else sensor.get("range_m") or 1.0)
    roll = float(sensor.get("roll_deg", 0.0))
    rot = mount_rotation(
        float(sensor.get("yaw_deg", 0.0)), float(sensor.get("pitch_deg", 0.0)), 0.0
    )
    dirs = np.stack([zone_centre_dir(z, roll) for z in range(N_ZONES)])
    return floor_points(origin, dirs @ rot.T, rng)


def image_roll(roll_deg: float) -> float:
    """The nearest multiple of 90 deg (the 3x3 image needs one)."""
    return float(90.0 * round(float(roll_deg) / 90.0))


def zone_image_grid(roll_deg: float) -> np.ndarray:
    """``(3, 3)`` zone indices as the zones look out through the sensor (row 0 top,
    column 0 left), for the mount's roll rounded to a quarter turn."""
    return zones.zone_grid(image_roll(roll_deg))


# -- the robot ----------------------------------------------------------------------
def circle(x: float, y: float, r: float, n: int = 32) -> np.ndarray:
    a = np.linspace(0.0, 2 * math.pi, n + 1)
    return np.stack([x + r * np.cos(a), y + r * np.sin(a)], axis=1)


def to_world(points: np.ndarray, pose: Sequence[float]) -> np.ndarray:
    """Robot-frame points ``(n, 2)`` -> world, for ``pose = (x_m, y_m, yaw_rad)``."""
    x, y, yaw = (float(v) for v in pose)
    c, s = math.cos(yaw), math.sin(yaw)
    p = np.asarray(points, float)
    return np.stack([x + c * p[:, 0] - s * p[:, 1], y + s * p[:, 0] + c * p[:, 1]], axis=1)


class Trail:
    """The robot's path as a list of strips of at most ``strip_len`` points; a point is
    kept when the robot moved ``min_step_m`` from the last. ``add`` returns the index of
    the strip that changed (or None): only that one needs logging again, so the cost of
    a pose stays bounded however long the run."""

    def __init__(self, min_step_m: float = 0.02, strip_len: int = 100) -> None:
        self.min_step_m = min_step_m
        self.strip_len = strip_len
        self.strips: list[list[tuple[float, float]]] = []

    def add(self, x: float, y: float) -> int | None:
        if not (math.isfinite(x) and math.isfinite(y)):
            return None
        if self.strips:
            lx, ly = self.strips[-1][-1]
            if math.hypot(x - lx, y - ly) < self.min_step_m:
                return None
            if len(self.strips[-1]) >= self.strip_len:
                self.strips.append([(lx, ly)])  # the next strip starts where this one ends
        else:
            self.strips.append([])
        self.strips[-1].append((x, y))
        return len(self.strips) - 1

    @property
    def n_points(self) -> int:
        return sum(len(s) for s in self.strips)


# -- the world ----------------------------------------------------------------------
def part_outline(part) -> tuple[np.ndarray, float]:
    """A solid's footprint as a closed strip ``(k, 2)`` and a line radius (capsules are
    drawn as their axis with their radius; others with a thin line)."""
    v = part.values
    if part.kind == "box":
        x, y, yaw, hx, hy = v[:5]
        corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]])
        return to_world(corners, (x, y, yaw)), 0.0
    if part.kind in ("cylinder", "sphere"):
        return circle(v[0], v[1], v[2], 24), 0.0
    a, b, r = v
    return np.array([[a[0], a[1]], [b[0], b[1]]], float), float(r)


def obstacle_centre(obstacle) -> tuple[float, float]:
    pts = np.vstack([part_outline(p)[0] for p in obstacle.parts])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return float((lo[0] + hi[0]) / 2), float((lo[1] + hi[1]) / 2)


def obstacle_strips(obstacle) -> tuple[list[np.ndarray], list[float]]:
    """Outlines of an obstacle's parts; consecutive capsules (a cable) become one strip."""
    strips: list[np.ndarray] = []
    radii: list[float] = []
    for p in obstacle.parts:
        pts, r = part_outline(p)
        if p.kind == "capsule" and strips and radii[-1] == r and r > 0:
            if np.allclose(strips[-1][-1], pts[0]):
                strips[-1] = np.vstack([strips[-1], pts[1:]])
                continue
        strips.append(pts)
        radii.append(r)
    return strips, radii


def world_bounds(world, margin_m: float = 0.1) -> tuple[float, float, float, float]:
    pts = np.vstack([r.polygon for r in world.regions])
    x0, y0 = pts.min(axis=0) - margin_m
    x1, y1 = pts.max(axis=0) + margin_m
    return float(x0), float(y0), float(x1), float(y1)


def floor_image(world, max_px: int = 700) -> tuple[np.ndarray, tuple[float, float], float]:
    """The floor seen from above, ``(h, w, 4) uint8`` RGBA: each region in its material's
    colour (the topmost region wins, as in the simulator), regions below the floor
    darker by their depth; where there is no surface, the floor below a table edge
    (``world.below``) much darker, or transparent. Returns the image, the world
    position of its top-left corner and the metres per pixel; row 0 is the largest y."""
    x0, y0, x1, y1 = world_bounds(world)
    res = max((x1 - x0) / max_px, (y1 - y0) / max_px, 0.002)
    w, h = math.ceil((x1 - x0) / res), math.ceil((y1 - y0) / res)
    xs = x0 + (np.arange(w) + 0.5) * res
    ys = y1 - (np.arange(h) + 0.5) * res
    gx, gy = np.meshgrid(xs, ys)
    xy = np.stack([gx.ravel(), gy.ravel()], axis=1)
    top = world.scene().top_region(xy)
    lut = np.zeros((len(world.regions) + 1, 4), np.uint8)
    for i, r in enumerate(world.regions):
        shade = 1.0 if r.z_m >= 0 else max(0.45, 1.0 + 8.0 * r.z_m)  # 2 cm deep: 0.84
        lut[i, :3] = np.round(np.array(material_rgb(r.material)) * shade).astype(np.uint8)
        lut[i, 3] = 255
    if world.below is not None:
        lut[-1, :3] = np.round(np.array(material_rgb(world.below[1])) * BELOW_SHADE)
        lut[-1, 3] = 255
    return lut[top].reshape(h, w, 4), (x0, y1), res


def surface_edges(world, step_m: float = 0.01, eps_m: float = 0.005) -> list[dict[str, Any]]:
    """The places where the floor ends or steps down by more than the robot's clearance:
    along every region's outline, samples whose two sides differ. Returns strips
    ``{"points": (k, 2), "kind": "edge"|"step", "drop_m": float}``; ``drop_m`` is the
    depth on the low side (``world.below``'s depth past a table edge, inf over nothing)."""
    scene = world.scene()
    clearance = world.robot.clearance_m
    below = world.below[0] if world.below is not None else math.inf
    out: list[dict[str, Any]] = []
    for region in world.regions:
        poly = np.asarray(region.polygon, float)
        for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
            length = float(np.hypot(*(b - a)))
            if length <= 0:
                continue
            n = max(2, math.ceil(length / step_m) + 1)
            t = np.linspace(0.0, 1.0, n)
            q = a + t[:, None] * (b - a)
            normal = np.array([b[1] - a[1], a[0] - b[0]]) / length
            za = scene.surface_z(q + eps_m * normal)
            zb = scene.surface_z(q - eps_m * normal)
            edge = np.isnan(za) != np.isnan(zb)
            drop = np.where(edge, below, np.abs(np.nan_to_num(za) - np.nan_to_num(zb)))
            step = ~edge & ~np.isnan(za) & (drop > clearance)
            for flag, kind in ((edge, "edge"), (step, "step")):
                out.extend(_runs(q, flag, kind, drop))
    return out


def _runs(q: np.ndarray, flag: np.ndarray, kind: str, drop: np.ndarray) -> list[dict]:
    out = []
    idx = np.flatnonzero(flag)
    if idx.size == 0:
        return out
    splits = np.flatnonzero(np.diff(idx) > 1) + 1
    for run in np.split(idx, splits):
        if run.size >= 2:
            out.append({"points": q[run], "kind": kind, "drop_m": float(np.max(drop[run]))})
    return out


# -- the local map and the path check ---------------------------------------------------
MAP_KINDS = ("object", "missing", "unknown")  # robot_app.local_map's kinds, in code order
MAP_RGB = {"object": (230, 40, 40), "missing": (140, 40, 210), "unknown": (240, 150, 20)}
MAP_LABEL = {"object": "object", "missing": "cliff/divot", "unknown": "deviation"}


def map_points_rgba(kinds: np.ndarray, age_s: np.ndarray, ttl_s: np.ndarray) -> np.ndarray:
    """``(n, 4) uint8``: each located deviation in its kind's colour (``MAP_RGB``, by
    index into ``MAP_KINDS``), fading from opaque when seen to a quarter when forgotten."""
    k = np.clip(np.asarray(kinds, int), 0, len(MAP_KINDS) - 1)
    rgb = np.array([MAP_RGB[n] for n in MAP_KINDS], np.uint8)[k]
    ttl = np.maximum(np.asarray(ttl_s, float), 1e-9)
    left = np.clip(1.0 - np.asarray(age_s, float) / ttl, 0.0, 1.0)
    alpha = np.round(64 + 191 * left).astype(np.uint8)
    return np.concatenate([rgb.reshape(-1, 3), alpha.reshape(-1, 1)], axis=1)


PATH_ZONE_RGB = {
    "stop": (220, 30, 30),
    "stop (missing returns)": (140, 40, 210),
    "approach": (240, 150, 20),
    "beside left": (230, 200, 40),
    "beside right": (230, 200, 40),
}


def path_zones(policy: Mapping[str, Any], cruise_mps: float, n: int = 24) -> dict[str, np.ndarray]:
    """The policy's path check (``robot_app.policy``, ``Policy._lane_gaps`` and
    ``_decide``) as closed outlines in the robot frame, ``name -> (k, 2)``, from the
    config's ``policy`` section (``robot_radius_m``, ``stop_margin_m``,
    ``slow_margin_m``, ``stop_gap_m``, ``missing_margin_m``, ``approach_s``) and the
    bounded cruise speed:

    - ``stop``: the round footprint swept ahead until ``stop_gap_m`` past its front edge,
      ``stop_margin_m`` wider on each side (the stop lane); a point in it stops the robot
      and turns it in place;
    - ``stop (missing returns)``: the same, ``missing_margin_m`` further (a cliff or
      divot counts that much nearer);
    - ``approach``: the stop lane on until the speed bound ``gap / approach_s`` reaches
      the cruise speed: a point in it slows the robot;
    - ``beside left`` / ``beside right``: the slow lane, ``slow_margin_m`` beside the
      footprint and as far ahead as the approach: a point in it slows the robot to
      ``beside_mps`` without turning it.
    """
    r = float(policy["robot_radius_m"])
    w = r + float(policy["stop_margin_m"])
    slow_w = r + float(policy["slow_margin_m"])
    gap = float(policy["stop_gap_m"])
    reach = float(policy["approach_s"]) * max(float(cruise_mps), 0.0)
    # the front edge, left to right, as the policy counts it: the footprint's circle with
    # each half moved LATERAL_M out from the centre line (a point there counts that much
    # nearer it), flat between; within the lane (|y| <= w)
    lat = LATERAL_M
    phi = np.linspace(math.pi / 2, 0.0, n + 1)
    half = np.stack([r * np.cos(phi), r * np.sin(phi) + lat], axis=1)
    front = np.vstack([half, half[::-1] * [1.0, -1.0]])
    front = front[np.abs(front[:, 1]) < w]
    side = max(w - lat, 0.0)
    edge_w = math.sqrt(max(r * r - side * side, 0.0))  # the edge's x at the lane's sides

    def lane(ahead_m: float) -> np.ndarray:
        """The stop lane up to ``ahead_m`` past the front edge: straight beside the
        footprint (where ``|y| > r + LATERAL_M`` the edge is at x = 0), round in front."""
        top = np.vstack(
            [[ahead_m + edge_w, w], front + [ahead_m, 0.0], [ahead_m + edge_w, -w]]
        )
        return np.vstack([[-r, w], top, [-r, -w], [-r, w]])

    far = r + reach + gap  # how far ahead the slow lane reaches (its points' x)
    out = {
        "stop": lane(gap),
        "stop (missing returns)": lane(gap + float(policy["missing_margin_m"])),
        "approach": lane(gap + reach),
    }
    if slow_w > w:
        for name, s in (("beside left", 1.0), ("beside right", -1.0)):
            out[name] = np.array(
                [[-r, s * w], [far, s * w], [far, s * slow_w], [-r, s * slow_w], [-r, s * w]]
            )
    return out
