"""A short-lived local map of located deviations, moved with odometry. Pure: no clock.

Points are kept in the odometry frame (the frame of the poses given: the simulator's
true pose, the base's wheel odometry, or the policy's own integrated commands) and read
back in the robot's frame at the current pose, so an object that leaves the field of
view as the robot turns is still there. Time comes only from the callers' ``t_s``.

- ``observe(sensor, t_s, pose, points, view)``: one sensor's frame. ``points`` are
  ``MapPoint``s in the robot frame (empty when the sensor sees the clear floor); first
  every older point inside that sensor's current view (``View``: the annulus of floor it
  sees, within its azimuth span) is dropped, since the sensor looks there now and would
  report it again, then the new points are added.
- Points are forgotten after ``object_s`` (objects, walls, deviations of unknown
  range), or ``missing_s`` (missing returns: cliffs and divots stay longer; an edge that
  has gone out of view is still an edge), counted from when they were last reported.
  With ``unseen_s`` longer than those, a spot reported by ``CONFIRMED`` frames (each
  report within ``CONFIRM_M`` of an earlier one, in the odometry frame) and within
  ``near_m`` of the robot is kept up to ``unseen_s``, in a sensor's view or out of it:
  out of view (under the view's near edge, where a small object is once the robot is
  close; beside the robot after a turn) it cannot be seen again, and in view a sensor at
  its detection limit (a 1.2 cm cap 0.2-0.3 m away) misses it in some frames, so its not
  reporting the spot for ``object_s`` does not show that it has gone (with that rule,
  caps reported in two frames were forgotten 3 s later while beside the robot, and
  touched, in 3 of 49 shipped-world runs; none with this). Farther out the times hold
  everywhere: the robot turns toward a point there, and sees it, before it can reach it.
  A spot reported once is not kept so: a false deviation seldom is reported twice at one
  spot, and kept it held the robot turning beside nothing. Without a pose (``forget``
  called with the time only) the times hold everywhere.
- A point under the robot's body (within ``body_m`` of its centre) is dropped: the robot
  stands there, so nothing it could hit is (a false deviation, or a floor it drove onto).
- The map holds at most ``max_points``. Over that, the oldest points go first, but a
  confirmed spot near the robot (the ones kept up to ``unseen_s``) only after every
  other point: beside a chair and a wall the map filled up (400 points in a few
  seconds of three sensors' located zones) and the oldest-first cap dropped a chair
  leg beside the robot, out of every view, 7 s after it was last seen; the robot then
  drove into it (the shipped default world, seed 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MISSING = "missing"
UNKNOWN = "unknown"  # a deviating zone with no range read (Policy.points_of)
CONFIRM_M = 0.06  # earlier reports this near in the odometry frame: the same spot
CONFIRMED = 2  # reports of a spot before it is kept near the robot (unseen_s)


@dataclass(frozen=True)
class MapPoint:
    """A located deviation: ``x_m``, ``y_m`` (robot frame when given, odometry frame when
    stored), ``kind`` (``object``, ``missing``, ``unknown``), ``sigma_m``, the sensor
    and zone that saw it, ``t_s`` when it was seen, and ``z_m``, how high the ray met it
    (what the view can still see of it from nearer)."""

    x_m: float
    y_m: float
    kind: str
    sigma_m: float = 0.0
    sensor: str = ""
    zone: int = -1
    t_s: float = 0.0
    z_m: float = 0.0  # height above the floor where the ray met it (0: on the floor)
    seen: int = 1  # frames that reported this spot (within CONFIRM_M), up to CONFIRMED


@dataclass(frozen=True)
class View:
    """Where a sensor sees the floor, robot frame: from ``origin`` (x, y) toward
    ``yaw_deg`` +- ``half_width_deg``, horizontally from ``near_m`` to ``far_m``.
    ``height_m``: the sensor's height; with it, a point ``z`` (>= 0) above the floor is
    seen from nearer (the view's bottom edge passes ``z`` high at ``near_m * (1 - z / h)``)."""

    origin: tuple[float, float]
    yaw_deg: float
    half_width_deg: float
    near_m: float
    far_m: float
    height_m: float = 0.0

    def contains(self, x: np.ndarray, y: np.ndarray, z: np.ndarray | None = None) -> np.ndarray:
        dx, dy = np.asarray(x) - self.origin[0], np.asarray(y) - self.origin[1]
        r = np.hypot(dx, dy)
        az = np.degrees(np.arctan2(dy, dx)) - self.yaw_deg
        az = (az + 180.0) % 360.0 - 180.0
        near = self.near_m
        if z is not None and self.height_m > 0:
            near = near * np.clip(1.0 - np.asarray(z, float) / self.height_m, 0.0, 1.0)
        return (r >= near) & (r <= self.far_m) & (np.abs(az) <= self.half_width_deg)

    def x_span_m(self) -> float:
        """How far the view reaches along the robot's x (heading), from its nearest floor
        point to its farthest: driving straight that far moves the whole view past a line
        across the path that was anywhere in it."""
        az = np.radians(self.yaw_deg + np.linspace(-self.half_width_deg, self.half_width_deg, 33))
        x = np.concatenate([self.near_m * np.cos(az), self.far_m * np.cos(az)])
        return float(x.max() - x.min())


def to_odom(pose: tuple[float, float, float], x, y):
    """Robot-frame ``(x, y)`` (floats or arrays) in the odometry frame at ``pose``."""
    px, py, th = pose
    c, s = math.cos(th), math.sin(th)
    return px + c * x - s * y, py + s * x + c * y


def wrap_rad(a: float) -> float:
    """An angle (rad) brought into [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def to_robot(pose: tuple[float, float, float], x: np.ndarray, y: np.ndarray):
    px, py, th = pose
    c, s = math.cos(th), math.sin(th)
    dx, dy = np.asarray(x) - px, np.asarray(y) - py
    return c * dx + s * dy, -s * dx + c * dy


class LocalMap:
    """See the module docstring."""

    def __init__(
        self,
        object_s: float = 3.0,
        missing_s: float = 8.0,
        max_points: int = 400,
        unseen_s: float = 0.0,
        near_m: float = 0.0,
        body_m: float = 0.0,
    ):
        self.object_s, self.missing_s, self.max_points = object_s, missing_s, max_points
        self.unseen_s, self.near_m, self.body_m = unseen_s, near_m, body_m
        self.points: list[MapPoint] = []  # odometry frame

    def _ttl(self, p: MapPoint) -> float:
        return self.missing_s if p.kind == MISSING else self.object_s

    def _near_confirmed(self, pose: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
        """Each point's distance from the robot's centre, and whether it is a confirmed
        spot within ``near_m`` (the ones kept up to ``unseen_s``, and dropped last)."""
        xs = np.array([p.x_m for p in self.points])
        ys = np.array([p.y_m for p in self.points])
        dist = np.hypot(*to_robot(pose, xs, ys))
        confirmed = np.array([p.seen >= CONFIRMED for p in self.points])
        return dist, (dist <= self.near_m) & confirmed

    def forget(self, now_s: float, pose: tuple[float, float, float] | None = None) -> None:
        """Forget the points past their TTL, except (with a pose) a confirmed spot within
        ``near_m`` of the robot, kept up to ``unseen_s``; every point past ``unseen_s``;
        and (with a pose) those under the robot's body."""
        if not self.points:
            return
        age = np.array([now_s - p.t_s for p in self.points])
        ttl = np.array([self._ttl(p) for p in self.points])
        # past its TTL a point goes unless it is a confirmed spot near the robot
        forgettable = np.ones(age.size, bool)
        under = np.zeros(age.size, bool)
        if pose is not None:
            dist, kept_near = self._near_confirmed(pose)
            under = dist < self.body_m
            forgettable = ~kept_near
        drop = ((age >= ttl) & forgettable) | (age >= np.maximum(ttl, self.unseen_s)) | under
        if drop.any():
            self.points = [p for p, d in zip(self.points, drop, strict=True) if not d]

    def observe(
        self,
        t_s: float,
        pose: tuple[float, float, float],
        points: list[MapPoint],
        view: View | None = None,
    ) -> None:
        """One sensor's frame: forget (``forget(t_s, pose)``), drop the older points
        inside ``view`` if given (the sensor would report them again), add ``points``
        (robot frame)."""
        self.forget(t_s, pose)
        if view is not None and self.points:
            xs = np.array([p.x_m for p in self.points])
            ys = np.array([p.y_m for p in self.points])
            rx, ry = to_robot(pose, xs, ys)
            seen = view.contains(rx, ry)
            self.points = [p for p, s in zip(self.points, seen, strict=True) if not s]
        old = [q for q in self.points if q.t_s < t_s]
        ox_old = np.array([q.x_m for q in old])
        oy_old = np.array([q.y_m for q in old])
        for p in points:
            ox, oy = to_odom(pose, p.x_m, p.y_m)
            near = np.flatnonzero(np.hypot(ox_old - ox, oy_old - oy) <= CONFIRM_M)
            # a zone marked but not located is put where its ray meets the floor, the
            # same place frame after frame: two such reports do not confirm each other
            # (one beside a located report does)
            base = (
                q.seen for q in (old[i] for i in near) if p.kind != UNKNOWN or q.kind != UNKNOWN
            )
            seen = min(1 + max(base, default=0), CONFIRMED)
            self.points.append(
                MapPoint(ox, oy, p.kind, p.sigma_m, p.sensor, p.zone, t_s, p.z_m, seen)
            )
        self._cap(pose)

    def _cap(self, pose: tuple[float, float, float]) -> None:
        """Keep at most ``max_points``: the oldest go first, confirmed spots within
        ``near_m`` of the robot last (the list stays in the order points came)."""
        over = len(self.points) - self.max_points
        if over <= 0:
            return
        _, keep_last = self._near_confirmed(pose)
        t = np.array([p.t_s for p in self.points])
        drop = np.zeros(len(self.points), bool)
        drop[np.lexsort((t, keep_last))[:over]] = True  # the others first, oldest first
        self.points = [p for p, d in zip(self.points, drop, strict=True) if not d]

    def drop_guesses(self, sensor: str) -> None:
        """Drop ``sensor``'s points of unknown range (zones it marked as deviating, put
        where their rays meet the floor): called when the sensor is released, no longer
        deviating, so its guesses of where the deviation was go with it."""
        self.points = [p for p in self.points if not (p.sensor == sensor and p.kind == UNKNOWN)]

    def live(self, now_s: float) -> list[MapPoint]:
        """The points still remembered at ``now_s``: the longest a point is kept is its
        TTL, or ``unseen_s`` if longer (of each kind once: a decision asks several times
        over up to 400 points)."""
        life_missing = max(self.missing_s, self.unseen_s)
        life_other = max(self.object_s, self.unseen_s)
        return [
            p
            for p in self.points
            if now_s - p.t_s < (life_missing if p.kind == MISSING else life_other)
        ]

    def in_robot_frame(
        self, pose: tuple[float, float, float], now_s: float, live: list[MapPoint] | None = None
    ) -> tuple[np.ndarray, np.ndarray, list[str], np.ndarray]:
        """``(x, y, kinds, age_s)`` of every point still remembered, robot frame (of
        ``live``, ``live(now_s)`` when the caller has it already)."""
        keep = self.live(now_s) if live is None else live
        if not keep:
            e = np.zeros(0)
            return e, e, [], e
        x, y = to_robot(pose, np.array([p.x_m for p in keep]), np.array([p.y_m for p in keep]))
        return x, y, [p.kind for p in keep], np.array([now_s - p.t_s for p in keep])
