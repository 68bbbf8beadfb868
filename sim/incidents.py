"""Falls and collisions: what ends an episode, as a record for the session log.

A **fall**: a drive wheel's or the caster's contact point (``RobotSpec.contact_points``)
is over no surface (``type: "edge"``) or over a drop deeper than the clearance
(``type: "divot"``). A **collision**: the footprint touches a part reaching above the
clearance (``type``: the obstacle's, e.g. ``box``, ``wall``, ``tennis_ball``, ``mesh``),
or a point of the outline is over a floor raised more than the clearance
(``type: "step"``). The robot stands on the floor at z = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

OUTLINE_POINTS = 16  # samples of the footprint's outline for raised floors


@dataclass(frozen=True)
class Incident:
    """``kind``: ``"collision"`` or ``"fall"``; ``type``: what was hit or fallen from;
    ``height_m``: the object's height, or the floor's step (negative for drops; ``-inf``
    off an edge with nothing below); ``position``: world ``(x_m, y_m)`` where it happened;
    ``name``: the obstacle's name, or ``surface[i]`` / ``edge``; ``contact``: the robot's
    part (``left_wheel``, ``right_wheel``, ``caster`` or ``footprint``)."""

    kind: str
    type: str
    height_m: float
    position: tuple[float, float]
    name: str
    contact: str

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "type": self.type,
            "height_m": self.height_m,
            "position": [self.position[0], self.position[1]],
            "name": self.name,
            "contact": self.contact,
        }

    def describe(self) -> str:
        x, y = self.position
        if self.kind == "fall":
            what = "off the edge" if self.type == "edge" else f"into {self.name}"
            depth = "" if not math.isfinite(self.height_m) else f" ({-self.height_m:.3f} m deep)"
            return f"fall: the {self.contact} went {what}{depth} at ({x:.3f}, {y:.3f})"
        return (
            f"collision with {self.name} ({self.type}, {self.height_m:.3f} m high) "
            f"at ({x:.3f}, {y:.3f})"
        )


def to_world(x: float, y: float, yaw_rad: float, points: np.ndarray) -> np.ndarray:
    """Robot-frame points ``(n, 2)`` at pose ``(x, y, yaw_rad)`` in world coordinates."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([x, y]) + points @ np.array([[c, s], [-s, c]])


def ground_incident(world, scene, x: float, y: float, yaw_rad: float) -> Incident | None:
    """The fall or step under the robot at pose ``(x, y, yaw_rad)``, or None."""
    spec = world.robot
    names, points = _robot_points(spec)
    xy = to_world(x, y, yaw_rad, points)
    top = scene.top_region(xy)  # one region lookup for the contacts and the outline
    z = scene.region_heights()[top]
    for k, name in enumerate(names):
        pos = (float(xy[k, 0]), float(xy[k, 1]))
        if top[k] < 0:
            depth = world.below[0] if world.below is not None else math.inf
            return Incident("fall", "edge", -depth, pos, "edge", name)
        if z[k] < -spec.clearance_m:
            return Incident("fall", "divot", float(z[k]), pos, f"surface[{top[k]}]", name)
    raised = np.flatnonzero((top >= 0) & (z > spec.clearance_m))
    if raised.size:
        k = int(raised[0])
        pos = (float(xy[k, 0]), float(xy[k, 1]))
        return Incident("collision", "step", float(z[k]), pos, f"surface[{top[k]}]", "footprint")
    return None


@lru_cache(maxsize=16)
def _robot_points(spec) -> tuple[list[str], np.ndarray]:
    """The names of a ``RobotSpec``'s contact points, and those points followed by the
    outline's, robot frame ``(n, 2)`` (cached: the same every step)."""
    points = np.concatenate([np.array(list(spec.contact_points().values())), _ring(spec.radius_m)])
    points.setflags(write=False)
    return list(spec.contact_points()), points


def _ring(radius_m: float) -> np.ndarray:
    a = np.linspace(0.0, 2 * math.pi, OUTLINE_POINTS, endpoint=False)
    return radius_m * np.stack([np.cos(a), np.sin(a)], axis=1)


def footprint_incident(hits, owners: dict, order: dict) -> Incident | None:
    """The collision among pymunk shape-query ``hits`` (``ShapeQueryInfo``) with the
    first-listed obstacle (``order``: obstacle id -> index), or None.

    ``owners``: footprint shape -> ``(obstacle, part)`` (``sim.space.build_space``)."""
    best = None
    for q in hits:
        if q.shape is None or q.shape not in owners:
            continue
        ob, _ = owners[q.shape]
        rank = order.get(id(ob), math.inf)
        if best is None or rank < best[0]:
            best = (rank, q, ob)
    if best is None:
        return None
    _, q, ob = best
    pts = q.contact_point_set.points
    if pts:
        pa, pb = pts[0].point_a, pts[0].point_b
        pos = (0.5 * (pa.x + pb.x), 0.5 * (pa.y + pb.y))
    else:
        bb = q.shape.bb
        pos = (0.5 * (bb.left + bb.right), 0.5 * (bb.bottom + bb.top))
    return Incident("collision", ob.type, float(ob.height_m()), pos, ob.name, "footprint")


def start_problem(world) -> str | None:
    """Why the robot cannot start where ``world.robot.start`` puts it, or None."""
    import pymunk

    from sim.space import build_space

    spec = world.robot
    x, y, yaw_deg = spec.start
    yaw = math.radians(yaw_deg)
    found = ground_incident(world, world.scene(), x, y, yaw)
    if found is not None:
        return f"the robot cannot start at {list(spec.start)}: {found.describe()}"
    space, owners = build_space(world.obstacles, spec.clearance_m, spec.height_m)
    body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
    body.position = (x, y)
    shape = pymunk.Circle(body, spec.radius_m)
    space.add(body, shape)
    order = {id(ob): i for i, ob in enumerate(world.obstacles)}
    found = footprint_incident(space.shape_query(shape), owners, order)
    if found is not None:
        return f"the robot starts inside an obstacle: {found.describe()}"
    return None
