"""Reactive avoidance over a short-lived local map: detections in, ``Command`` out. Pure:
no I/O, no clock, no threads.

Time comes only from the detections' ``t_s``, and the pose from the caller (the
simulator's true pose, the base's odometry) or, when none is given, from the policy's own
commands integrated over time, so the same detections (and poses) always give the same
commands (``replay --check`` relies on it).

How it decides:

- **Blocked per sensor.** Each sensor has one *blocker* (``Policy._make_blocker``, by
  ``decision``). ``"budget"`` (default): blocked when the evidence accumulated over the
  sensor's frames reaches the level that the false-stop budget ``false_stops_per_hour``
  and the frame rate allow (``robot_app.evidence``: a Shiryaev-Roberts test over e-values
  of the frames' p-values); ``"k_of_n"`` (expert): once ``enter_k`` of its last
  ``enter_n`` frames deviate at the detector's per-frame level. Either way released after
  ``clear_m`` clear frames in a row. Its ``.blocked`` is what lets a sensor's deviations
  into the map: nothing a sensor reports counts before it is blocked.
- **Where.** A blocked sensor's located zones (``Detection.located``: the kind and range
  read from the histogram, ``robot_app.detection.locate``) become points in the robot's
  frame through the zone's centre ray and the mount (``Mount.zone_directions``). A
  deviating frame with no zone located (a loaded model has no floor template; or nothing
  departs clearly) puts its marked zones (``zone_threshold``, else the most deviating
  one) where their centre rays meet the floor, within the range (kind ``unknown``).
- **Memory.** The points go into a ``LocalMap`` in the odometry frame and are forgotten
  ``map_object_s`` (objects), ``map_missing_s`` (missing returns: cliffs, divots) after
  they were last reported; a spot reported in two frames and near the robot (the views'
  near edges plus the stop gap) is kept up to ``map_unseen_s``: beside the robot after
  a turn, or under the near edge of the view once it is close, no sensor sees it again,
  and in view a small object at the detection limit is missed in some frames.
  A sensor's points of unknown range (zones marked, put where their rays meet the floor)
  go when it is released: they were guesses of where its deviation was (after a false
  block on wood they turned the robot a second time).
  (The map can also drop the older points inside a sensor's view at each of its frames,
  ``CLEAR_VIEW``; off: small objects the detector sees only now and then were dropped
  while still there.)
- **The path check** (Nav2's collision monitor, with a round footprint of
  ``robot_radius_m``): the *stop lane* is the footprint swept straight ahead, widened by
  ``stop_margin_m``; the *slow lane* ``slow_margin_m`` more on each side. A point in the
  stop lane whose gap to the footprint's front edge is under ``stop_gap_m`` (missing
  returns count ``missing_margin_m`` nearer: the edge lies before where the floor went
  missing) stops the robot and turns it in place; a point further ahead in the lane
  bounds the speed so that it is reached no sooner than ``approach_s`` (not below
  ``slow_mps``); a point in the slow lane beside the robot bounds it to ``beside_mps``
  and does not turn it.
- **Steering round** (``steer_around``). While a point in the stop lane is still
  beyond the stop gap, the robot drives the gentlest of ``2 * STEER_ARCS`` arcs (length
  ``STEER_HORIZON_M``, heading change up to ``STEER_MAX_TURN_RAD``) whose swept
  footprint keeps every remembered point ``stop_margin_m + STEER_MARGIN_M`` clear (a
  point already nearer may not come nearer), counting how far it leaves the robot from
  its preferred heading; chosen again at every frame. Along its first ``ARC_SEEN_M`` an
  arc may sweep the footprint beside the stop lane only over floor that a sensor's view
  held in the last ``arc_seen_s`` (``robot_app.seen_floor``): beside the robot's front,
  out of every view (they span +-47 deg), the map holds only what the views saw on the
  way, so after a turn in place it knows nothing there (an arc from such a spot drove
  into a chair leg that was never in any view). With none clear it slows and turns
  in place (below), on the side it was steering to if that frees the lane.
- **Turning.** The side is picked once per turn from the map: the one whose smaller
  in-place turn frees the stop lane of every remembered point (a wall met at an angle:
  the short way round, along it), else away from the side with more points ahead; it is
  kept until the stop lane is clear by ``RELEASE_GAP_M`` more than the stop gap. An
  in-place turn lasts at most ``max_turn_s``; then the robot backs off straight for
  ``backoff_s`` and picks the freer side again (boxed in), unless the map remembers
  something in the lane behind it (seen before it turned): then it keeps turning, up to
  a whole turn (at ``turn_radps``), and then stops ("boxed in ... stopped") until the
  path clears: spinning on sees nothing new (the corner of four floors it cannot learn).
- **Going places.** The robot keeps a preferred heading: its heading when it first
  drives (less what the calibration's weave turned it, ``start_heading``), and again
  whenever an avoidance left it more than 90 deg from it (that way is blocked). With
  both lanes clear it steers back toward it (at most ``heading_radps``), and a turn's
  side counts ``heading_weight`` times how far it leaves the robot from it, so it
  passes an obstacle and goes on rather than wander back where it came from. Beside
  something (a corridor's wall in the slow lane) it steers back too, when that arc
  keeps the footprint clear of every remembered point (``steer_home_beside``): before,
  an avoidance that left the robot at an angle to a corridor had it drive on at that
  angle into the next avoidance.
- **How fast.** ``max_cruise_mps`` bounds the cruise speed so that the stopping distance
  - the frames the hysteresis waits, the loop's latency, and braking - is shorter than
  how far ahead the detection range reaches. The runner applies it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from drivers.tmf8820.zones import zone_centres_deg
from robot_app.config import PolicyConfig
from robot_app.evidence import SequentialBlocker, alarm_frames, frames_to_block
from robot_app.local_map import (
    CONFIRMED,
    MISSING,
    UNKNOWN,
    LocalMap,
    MapPoint,
    View,
    to_odom,
    to_robot,
    wrap_rad,
)
from robot_app.records import Command, Detection
from robot_app.seen_floor import SeenFloor

LEFT, CENTRE, RIGHT = "left", "centre", "right"
STOP_MARGIN_M = 0.05
LATERAL_M = 0.03  # how far a located point may lie nearer the centre line (the lanes)
LEAD_FRAMES = 3  # deviating frames before a block whose located points the block maps
CLEAR_VIEW = False  # whether a sensor's frame drops the older points in its view
RELEASE_GAP_M = 0.05  # once turning: the stop lane must be clear by this much more
TURN_STEP_DEG = 10.0  # the candidate turns when picking a side
HALF_FOV_DEG = 16.8  # the 3x3 zones' outer edge (drivers.tmf8820.zones.H_EDGES_DEG)
# steering round what is in the path (``Policy._steer_around``): arcs of this length
# (about how far ahead of the footprint the sensors see the floor), turning the heading by
# at most this much over it (the tightest arc leaves the views: it is chosen again at
# every frame, as the sensors turn with it), clear of every remembered point by the stop
# margin and this much more (a missing return: ``missing_margin_m`` more again)
STEER_HORIZON_M = 0.45
STEER_MAX_TURN_RAD = 1.5
STEER_MARGIN_M = 0.03
STEER_ARCS = 8  # candidate curvatures on each side
# an arc's sweep is tested against where the views have been (``arc_seen_s``) along its
# first this much, at the footprint's edge: it is chosen again at every frame, and by the
# time the robot is farther along, the sensors have turned with it to look there (the
# sharpest arc's far end lies beyond any view from the start of it)
ARC_SEEN_M = 0.25
_RIM = np.stack(
    [np.cos(np.linspace(0, 2 * np.pi, 12, endpoint=False)),
     np.sin(np.linspace(0, 2 * np.pi, 12, endpoint=False))],
    axis=1,
)


_ARC_LENGTH = np.linspace(0.0, STEER_HORIZON_M, 19)[1:]  # the centres tested along an arc
# the centres whose footprint edge is tested against where the views have been
_ARC_NEAR = (_ARC_LENGTH <= ARC_SEEN_M + 1e-9) & (np.arange(_ARC_LENGTH.size) % 2 == 1)


def _arc_centres(kk: float) -> tuple[np.ndarray, np.ndarray]:
    """The footprint's centres along the arc of curvature ``kk`` (1/m, + left; never 0),
    robot frame."""
    return np.sin(kk * _ARC_LENGTH) / kk, (1.0 - np.cos(kk * _ARC_LENGTH)) / kk


# the steering arcs (``Policy._steer_around``) in the order they are tried: the gentlest
# first, left before right; and their centres, one row each
_KMAX = STEER_MAX_TURN_RAD / STEER_HORIZON_M
_STEER_K = np.repeat(np.linspace(_KMAX / STEER_ARCS, _KMAX, STEER_ARCS), 2)
_STEER_KK = _STEER_K * np.tile([1.0, -1.0], STEER_ARCS)
_STEER_CX = np.stack([_arc_centres(kk)[0] for kk in _STEER_KK])
_STEER_CY = np.stack([_arc_centres(kk)[1] for kk in _STEER_KK])


def in_path(gap_m: float) -> str:
    """The reason text for the nearest point in the path, ``gap_m`` from the footprint's
    front edge. A gap below zero is a point the map keeps behind the front edge, in the
    lane of the robot's width (seen before the robot drove or turned up to it), or a
    missing return just ahead, which counts ``missing_margin_m`` nearer."""
    if gap_m <= -0.005:
        return f"in the path {-gap_m:.2f} m behind the front edge"
    return f"in the path {max(gap_m, 0.0):.2f} m ahead"


def _keep(x: np.ndarray, y: np.ndarray, kinds: list[str], mask: np.ndarray):
    """The points (robot frame, their kinds) where ``mask``."""
    return x[mask], y[mask], [k for k, m in zip(kinds, mask, strict=True) if m]


@dataclass(frozen=True)
class Mount:
    """Where a sensor sits and looks (robot frame: x forward, y left, z up)."""

    name: str
    position_m: tuple[float, float, float]
    yaw_deg: float
    pitch_deg: float
    roll_deg: float
    range_m: float

    def zone_directions(self) -> np.ndarray:
        """``(9, 3)`` unit direction of each zone's centre ray in the robot frame."""
        c = np.radians(zone_centres_deg(self.roll_deg))
        d = np.stack(
            [np.cos(c[:, 1]) * np.cos(c[:, 0]), np.cos(c[:, 1]) * np.sin(c[:, 0]), np.sin(c[:, 1])],
            axis=1,
        )
        p, y = math.radians(self.pitch_deg), math.radians(self.yaw_deg)
        x1 = d[:, 0] * math.cos(p) + d[:, 2] * math.sin(p)
        z1 = -d[:, 0] * math.sin(p) + d[:, 2] * math.cos(p)
        return np.stack(
            [
                x1 * math.cos(y) - d[:, 1] * math.sin(y),
                x1 * math.sin(y) + d[:, 1] * math.cos(y),
                z1,
            ],
            axis=1,
        )

    def zone_points(self, ranges_m: np.ndarray, zones: np.ndarray) -> np.ndarray:
        """``(n, 3)`` robot-frame points at one-way ``ranges_m`` along ``zones``' rays."""
        d = self.zone_directions()[np.asarray(zones, int)]
        return np.asarray(self.position_m) + np.asarray(ranges_m, float)[:, None] * d

    def floor_ranges_m(self) -> np.ndarray:
        """``(9,)`` one-way range at which each zone's centre ray meets the floor, capped
        at the detection range (a ray that never meets it within range: the range)."""
        dz = self.zone_directions()[:, 2]
        h = self.position_m[2]
        with np.errstate(divide="ignore"):
            r = np.where(dz < 0, h / np.maximum(-dz, 1e-9), np.inf)
        return np.minimum(r, self.range_m)

    def view(self) -> View:
        """The floor this sensor sees, robot frame (``local_map.View``)."""
        h = self.position_m[2]
        lowest = math.radians(min(self.pitch_deg + HALF_FOV_DEG, 89.0))  # the view's bottom
        near = h / math.tan(lowest) if lowest > 0 else 0.0
        far = math.sqrt(max(self.range_m**2 - h**2, 0.0))
        return View(tuple(self.position_m[:2]), self.yaw_deg, HALF_FOV_DEG, near, far, h)

    def zone_azimuths_deg(self) -> np.ndarray:
        """``(9,)`` azimuth (left +) of each zone's centre ray in the robot frame."""
        c = np.radians(zone_centres_deg(self.roll_deg))
        d = np.stack(
            [np.cos(c[:, 1]) * np.cos(c[:, 0]), np.cos(c[:, 1]) * np.sin(c[:, 0]), np.sin(c[:, 1])],
            axis=1,
        )
        p, y = math.radians(self.pitch_deg), math.radians(self.yaw_deg)
        # pitch down about y, then yaw about z (the roll is already in the zone table)
        x1, z1 = (
            d[:, 0] * math.cos(p) + d[:, 2] * math.sin(p),
            -d[:, 0] * math.sin(p) + d[:, 2] * math.cos(p),
        )
        del z1
        xw = x1 * math.cos(y) - d[:, 1] * math.sin(y)
        yw = x1 * math.sin(y) + d[:, 1] * math.cos(y)
        return np.degrees(np.arctan2(yw, xw))

    def reach_ahead_m(self, robot_front_m: float) -> float:
        """How far ahead of the robot's front a floor-level deviation enters the range."""
        x, _, h = self.position_m
        ground = math.sqrt(max(self.range_m**2 - h**2, 0.0))
        return x + ground * math.cos(math.radians(self.yaw_deg)) - robot_front_m


def max_cruise_mps(
    mounts: list[Mount],
    cfg: PolicyConfig,
    *,
    frame_period_s: float,
    decel_mps2: float,
    robot_front_m: float,
) -> float:
    """The fastest cruise that stops before a deviation first seen at the range's edge.

    Stopping distance ``v * (latency + k * period) + v^2 / (2 * decel)``, with ``k`` the
    frames the decision waits (``frames_to_decide``), must stay below the forward reach
    of the most forward-looking sensor minus ``STOP_MARGIN_M``.
    """
    if not mounts:
        return 0.0
    ahead = min(mounts, key=lambda m: abs(m.yaw_deg))
    room = ahead.reach_ahead_m(robot_front_m) - STOP_MARGIN_M
    if room <= 0:
        return 0.0
    t = cfg.latency_s + frames_to_decide(cfg, len(mounts), frame_period_s) * frame_period_s
    a = 1.0 / (2.0 * decel_mps2)
    return (-t + math.sqrt(t * t + 4 * a * room)) / (2 * a)


def frames_to_decide(cfg: PolicyConfig, n_sensors: int, frame_period_s: float) -> int:
    """Frames from the first deviating frame to a blocked sensor: ``enter_k``, or under
    the budget the frames in a row at p = 1e-6 (an object in range) that reach the alarm
    level (2 at 1 an hour, three sensors at 4 Hz)."""
    if cfg.decision == "k_of_n":
        return cfg.enter_k
    return frames_to_block(alarm_frames(cfg.false_stops_per_hour, n_sensors, frame_period_s))


class _Budget:
    """The sequential test at the false-stop budget (``decision: budget``)."""

    def __init__(self, cfg: PolicyConfig, threshold: float, release_p: float) -> None:
        self._s = SequentialBlocker(threshold, clear_m=cfg.clear_m, release_p=release_p)

    @property
    def blocked(self) -> bool:
        return self._s.blocked

    def update(self, det: Detection) -> None:
        log_p = det.log_p_value
        if not math.isfinite(log_p) or log_p > 0:  # a record without one (older logs)
            log_p = math.log(max(1.0 - det.probability, 1e-300))
        self._s.update_log_p(log_p)


class _Hysteresis:
    """``enter_k`` of the last ``enter_n`` frames deviate: blocked; ``clear_m`` clear in a
    row: released. ``update(det)`` takes a ``Detection``; ``.blocked`` is the state."""

    def __init__(self, k: int, n: int, m: int) -> None:
        self.k, self.m = k, m
        self.recent: deque[bool] = deque(maxlen=n)
        self.clear_run = 0
        self.blocked = False

    def update(self, det: Detection) -> None:
        deviating = bool(det.is_deviation)
        self.recent.append(deviating)
        self.clear_run = 0 if deviating else self.clear_run + 1
        if not self.blocked and sum(self.recent) >= self.k:
            self.blocked = True
        elif self.blocked and self.clear_run >= self.m:
            self.blocked = False
            self.recent.clear()


Pose = tuple[float, float, float]



class _ArcTest:
    """One decision's test of arcs forward against the map (``Policy._arc_clear``):
    called with a curvature ``kk``, whether the arc is clear."""

    def __init__(self, x: np.ndarray, y: np.ndarray, need: np.ndarray, looked, arc_seen) -> None:
        # an arc's centres lie within its length of the robot: a point farther than that
        # and its need cannot come within its need of any (left out of every test)
        near = np.hypot(x, y) <= _ARC_LENGTH[-1] + need + 1e-6
        self._x, self._y, self._need = x[near], y[near], need[near]
        self._looked, self._arc_seen = looked, arc_seen

    def _points_clear(self, cx: np.ndarray, cy: np.ndarray) -> np.ndarray:
        """``cx, cy (arcs, centres)`` -> (arcs,) whether no point comes within its need
        (``np.hypot`` of the offsets below it, exactly: squared distances decide where
        they are clear of the need by a relative 1e-9 either way, ``np.hypot`` the rest)."""
        dx = self._x[:, None, None] - cx[None]
        dy = self._y[:, None, None] - cy[None]
        nearest = (dx * dx + dy * dy).min(axis=2)  # (points, arcs)
        need = self._need[:, None]
        inside = nearest < (need * (1.0 - 1e-9)) ** 2
        hit = inside.any(axis=0)
        for i, a in np.argwhere(~inside & (nearest <= (need * (1.0 + 1e-9)) ** 2)):
            if not hit[a] and np.hypot(dx[i, a], dy[i, a]).min() < self._need[i]:
                hit[a] = True
        return ~hit

    def points_clear_steering(self) -> np.ndarray:
        """The point test of every steering arc (``_STEER_KK``'s order)."""
        return self._points_clear(_STEER_CX, _STEER_CY)

    def seen(self, cx: np.ndarray, cy: np.ndarray) -> bool:
        """The seen-floor test of the arc through the centres ``cx, cy``."""
        return self._looked is None or self._arc_seen(
            cx[_ARC_NEAR], cy[_ARC_NEAR], self._looked
        )

    def __call__(self, kk: float) -> bool:
        cx, cy = _arc_centres(kk)
        return bool(self._points_clear(cx[None], cy[None])[0]) and self.seen(cx, cy)


class Policy:
    """Avoidance over named sensors and a local map; see the module docstring.

    ``step(detection, pose=None)`` takes the newest detection of one sensor (and the
    robot's pose, odometry frame, when known) and returns the command for now.
    ``cruise_mps`` is the (already bounded) cruise speed.
    """

    def __init__(
        self,
        mounts: list[Mount],
        cfg: PolicyConfig,
        *,
        cruise_mps: float,
        frame_period_s: float | None = None,
        release_p: float = 0.05,
    ) -> None:
        self.cfg = cfg
        self.frame_period_s = float(frame_period_s or cfg.frame_period_s)
        self.release_p = float(release_p)
        self.alarm_frames = alarm_frames(
            cfg.false_stops_per_hour, max(len(mounts), 1), self.frame_period_s
        )
        self.cruise_mps = min(cruise_mps, cfg.cruise_mps)
        self.mounts = {m.name: m for m in mounts}
        self._sector = {}
        for m in mounts:
            az = m.zone_azimuths_deg()
            self._sector[m.name] = np.where(
                az > cfg.side_deg, LEFT, np.where(az < -cfg.side_deg, RIGHT, CENTRE)
            )
        self._floor_r = {m.name: m.floor_ranges_m() for m in mounts}
        self._views = {m.name: m.view() for m in mounts}
        # where the views have been lately (an arc sweeps beside the path only there)
        self._seen_floor = SeenFloor(cfg.arc_seen_s)
        # the local map keeps points out of view up to here from the centre: the views'
        # near edges (the farthest of them) + the stop gap
        self._map_near_m = cfg.stop_gap_m + max(
            (math.hypot(*v.origin) + v.near_m for v in self._views.values()), default=0.0
        )
        self._blockers = {m.name: self._make_blocker(m.name) for m in mounts}
        self.map = self._new_map()
        self.latest: dict[str, Detection] = {}
        # each sensor's deviating frames in a row before it is blocked: (t, pose, points
        # located); they go into the map with the frame that blocks it
        self._lead: dict[str, deque] = {m.name: deque(maxlen=LEAD_FRAMES) for m in mounts}
        # the sensors whose detections are located (a floor template): a deviation of
        # theirs with nothing located slows the robot (``unlocated_stops`` off)
        self._locates: set[str] = set()
        self.pose: Pose = (0.0, 0.0, 0.0)
        self._last_t: float | None = None
        self._last_cmd = Command(0.0, 0.0, "driving", "start")
        self._decision: dict | None = None  # what one decision has gathered (``step``)
        self._turn = 1.0  # +1 left, -1 right: kept while turning
        self._turn_since: float | None = None
        self._backoff_until: float | None = None
        self._heading: float | None = None  # the preferred heading (odometry frame)
        self._heading_offset = 0.0  # the first preferred heading: the heading then + this
        self._steered: float | None = None  # +1 / -1: the last command steered round

    def _new_map(self) -> LocalMap:
        """The local map: points near the robot (``_map_near_m``) kept up to
        ``map_unseen_s`` out of view; points under its body (the footprint less the stop
        margin) dropped."""
        c = self.cfg
        return LocalMap(
            c.map_object_s,
            c.map_missing_s,
            unseen_s=c.map_unseen_s,
            near_m=self._map_near_m,
            body_m=max(c.robot_radius_m - c.stop_margin_m, 0.0),
        )

    def _view_of(self, name: str) -> View | None:
        """The view whose older points a sensor's frame clears: None while
        ``CLEAR_VIEW`` is off (points live their time; in simulation, with the true pose,
        that kept small objects that the detector sees only now and then)."""
        return self._views[name] if CLEAR_VIEW else None

    def crossing_m(self) -> float:
        """How far the robot drives straight before every sensor's view has passed a
        boundary across its path that was in view when it started (``View.x_span_m``)."""
        return max((v.x_span_m() for v in self._views.values()), default=0.0)

    def _make_blocker(self, name: str) -> _Hysteresis | _Budget:
        """The per-sensor blocked state (``cfg.decision``): an object with ``update(det)``
        and ``.blocked``."""
        del name  # every sensor gets the same rule
        if self.cfg.decision == "k_of_n":
            return _Hysteresis(self.cfg.enter_k, self.cfg.enter_n, self.cfg.clear_m)
        return _Budget(self.cfg, self.alarm_frames, self.release_p)

    def reset_evidence(self) -> None:
        """Start every sensor's evidence afresh (new models: their p-values are new) and
        forget the map: after a new floor is learned it holds only that floor's points
        (learning starts only once the map has forgotten anything else)."""
        self._blockers = {name: self._make_blocker(name) for name in self.mounts}
        self.map = self._new_map()

    def start_heading(self, offset_rad: float) -> None:
        """The preferred heading, once the robot first drives, is its heading then plus
        ``offset_rad``: the calibration drive weaves (``robot_app.calibration_weave``) and
        ends off the heading it started with, which is the one to go on with."""
        self._heading_offset = float(offset_rad)

    def commanded(self, cmd: Command) -> None:
        """The command actually sent (the core's own commands, the ramp): what the dead
        reckoning integrates when no pose is given."""
        self._last_cmd = cmd

    def is_blocked(self, name: str) -> bool:
        return bool(self._blockers[name].blocked)

    def blocked_sectors(self) -> dict[str, float]:
        """Sector -> strongest zone evidence among blocked sensors (only blocked sectors)."""
        out: dict[str, float] = {}
        for name, b in self._blockers.items():
            d = self.latest.get(name)
            if not b.blocked or d is None:
                continue
            zp = np.asarray(d.zone_probability)
            for z in self._marked(zp):
                sec = str(self._sector[name][z])
                out[sec] = max(out.get(sec, 0.0), float(zp[z]))
        return out

    def _marked(self, zp: np.ndarray) -> np.ndarray:
        marks = np.flatnonzero(zp >= self.cfg.zone_threshold)
        if marks.size == 0 and zp.size and np.isfinite(zp).any():
            marks = np.array([int(np.nanargmax(zp))])
        return marks

    def points_of(self, det: Detection) -> list[MapPoint]:
        """The robot-frame points of one (blocked) sensor's detection."""
        m = self.mounts[det.sensor]
        loc = {g.zone: g for g in det.located}
        zones = sorted(loc)
        kinds = [loc[z].kind for z in zones]
        ranges = [min(loc[z].range_m, m.range_m) for z in zones]
        sig = [loc[z].sigma_m for z in zones]
        guess = det.is_deviation and not loc  # nothing located: a deviation is not ignored
        for z in self._marked(np.asarray(det.zone_probability)) if guess else ():
            if int(z) not in loc:
                zones.append(int(z))
                kinds.append(UNKNOWN)
                ranges.append(float(self._floor_r[det.sensor][z]))
                sig.append(float("nan"))
        if not zones:
            return []
        xyz = m.zone_points(np.array(ranges), np.array(zones))
        return [
            MapPoint(
                float(p[0]), float(p[1]), k, float(s_), det.sensor, int(z), det.t_s,
                max(float(p[2]), 0.0),
            )
            for p, k, s_, z in zip(xyz, kinds, sig, zones, strict=True)
        ]

    def _advance(self, t_s: float, pose: Pose | None) -> None:
        if pose is not None:
            self.pose = (float(pose[0]), float(pose[1]), float(pose[2]))
        elif self._last_t is not None:
            dt = max(0.0, t_s - self._last_t)
            x, y, th = self.pose
            v, w = self._last_cmd.v_mps, self._last_cmd.omega_radps
            mid = th + 0.5 * w * dt
            self.pose = (x + v * dt * math.cos(mid), y + v * dt * math.sin(mid), th + w * dt)
        self._last_t = t_s

    def _seen_from(self) -> Pose:
        """The robot's pose for placing the latest frame's points: its heading at the
        middle of the frame's integration (``frame_middle_s`` before its stamp, back along
        the held turn rate): a frame's returns were gathered over its whole period (0.8
        rad/s turns the views 11 deg in a 230 ms frame), not at its end. The position is
        the stamp's: going back along the speed too (2.3 cm at 0.2 m/s) put false
        deviations on wood into the stop lane (turn floors, wood seed 0: 1 -> 6 false
        avoidances in 5.5 min)."""
        dt = self.cfg.frame_middle_s
        x, y, th = self.pose
        w = self._last_cmd.omega_radps
        if dt <= 0.0 or w == 0.0:
            return self.pose
        return (x, y, th - w * dt)

    def step(self, det: Detection, pose: Pose | None = None, *, locates: bool = False) -> Command:
        """One sensor's detection (``pose``: the true pose, in simulation; ``locates``:
        the sensor's deviations are located, its detector has a floor template)."""
        if det.sensor not in self._blockers:
            raise KeyError(f"policy has no sensor {det.sensor!r}")
        if locates:
            self._locates.add(det.sensor)
        else:
            self._locates.discard(det.sensor)
        self._advance(det.t_s, pose)
        seen_from = self._seen_from()
        self._seen_floor.add(det.t_s, seen_from, self._views[det.sensor])
        self.latest[det.sensor] = det
        blocker = self._blockers[det.sensor]
        was_blocked = blocker.blocked
        blocker.update(det)
        if was_blocked and not blocker.blocked:
            self.map.drop_guesses(det.sensor)
        lead = self._lead[det.sensor]
        if blocker.blocked and (det.is_deviation or det.located):
            if not was_blocked:
                # the frames that built the evidence saw it too, from farther (a 1.2 cm cap
                # read 4 cm too far in the blocking frame, 1.6 cm in the one before)
                for t_s, pose, pts in lead:
                    self.map.observe(t_s, pose, pts, self._view_of(det.sensor))
            self.map.observe(det.t_s, seen_from, self.points_of(det), self._view_of(det.sensor))
        else:
            self.map.forget(det.t_s, self.pose)
        if blocker.blocked or not det.is_deviation:
            lead.clear()
        elif det.located:  # located points only (guesses come with none located)
            lead.append((det.t_s, seen_from, self.points_of(det)))
        # the map and the pose stay as they are while one decision is made: the points
        # that stop the robot are gathered once for it (``_stopping``)
        self._decision = {}
        try:
            cmd = self._decide(det.t_s)
        finally:
            self._decision = None
        self._last_cmd = cmd
        return cmd

    # -- the path check ------------------------------------------------------------------
    def _lane_gaps(self, x: np.ndarray, y: np.ndarray, kinds: list[str]):
        """Gaps ahead in the stop lane and the count in the slow lane of robot-frame points."""
        cfg = self.cfg
        r = cfg.robot_radius_m
        if x.size == 0:
            return np.zeros(0), 0
        # a located point's lateral place is uncertain (a zone is several cm wide at its
        # range): beside the centre line the footprint's edge is taken where the point may
        # be, up to LATERAL_M nearer it (a 1.2 cm cap mapped 4 cm wide of where it was read
        # a 0.07 m gap at ~0.01 m: touched twice in 49 shipped-world runs, none with this)
        side = np.maximum(np.abs(y) - LATERAL_M, 0.0)
        edge = np.sqrt(np.maximum(r * r - side * side, 0.0))
        gap = x - edge - np.where(np.array(kinds) == MISSING, cfg.missing_margin_m, 0.0)
        ahead = x > -r
        stop_lane = ahead & (np.abs(y) <= r + cfg.stop_margin_m)
        slow_lane = (
            ahead
            & ~stop_lane
            & (np.abs(y) <= r + cfg.slow_margin_m)
            & (x <= r + cfg.approach_s * self.cruise_mps + cfg.stop_gap_m)
        )
        return gap[stop_lane], int(slow_lane.sum())

    def kept_in_path(
        self, now: float, *, located: bool = False, unseen: bool = False, confirmed: bool = True
    ) -> bool:
        """Whether the map holds, in the stop lane ahead, a spot reported by
        ``local_map.CONFIRMED`` frames (one it keeps near the robot; not a glimpse; any
        spot without ``confirmed``), with ``located`` one read from a histogram (an
        earlier return, ``object``; a missing one, ``missing``), not only a zone marked by
        its deviation (``unknown``); with ``unseen`` one that no sensor's view contains
        now (under the near edges, where no frame can show that it is still there)."""
        need = CONFIRMED if confirmed else 1
        pts = [
            p
            for p in self.map.live(now)
            if p.seen >= need and not (located and p.kind == UNKNOWN)
        ]
        if not pts:
            return False
        x, y = to_robot(self.pose, np.array([p.x_m for p in pts]), np.array([p.y_m for p in pts]))
        if unseen:
            z = np.array([p.z_m for p in pts])
            seen = np.zeros(x.shape, bool)
            for v in self._views.values():
                seen |= v.contains(x, y, z)
            x, y, pts = x[~seen], y[~seen], [p for p, s in zip(pts, seen, strict=True) if not s]
        gaps, _ = self._lane_gaps(x, y, [p.kind for p in pts])
        return bool(gaps.size)

    def lanes(self, now: float):
        """The map's points in the robot frame by lane: ``(gaps, beside)``: the gaps (m)
        from the footprint's front edge to each point ahead in the stop lane (missing
        returns ``missing_margin_m`` nearer), and how many are in the slow lane beside.

        With ``unlocated_stops`` off (the default), a point of unknown range from a
        sensor that locates (a zone marked by a deviation whose histogram departs nowhere
        from the floor's: the floor looks otherwise, nothing stands out of it) slows the
        robot as one beside the path does; it does not stop or turn it, nor bend an arc
        (``_stopping``). On simulated wood after a turn every false block was of such
        frames: off, wood's false avoidances went from 22 to 0 in 53 min, and over 126
        shipped-world runs it had 1 touch (a 1.2 cm cap the detector never blocked for)
        against 2, the corridor passed in 18 seeds of 18 against 16
        (``README_false_stops.md``, twelfth session). Before arcs kept to floor the views
        held (``arc_seen_s``) it had more incidents, and was on (tenth, eleventh)."""
        x, y, kinds, soft = self._stopping(now)
        gaps, beside = self._lane_gaps(*_keep(x, y, kinds, ~soft))
        if soft.any():  # beside the path wherever they are
            sg, sb = self._lane_gaps(*_keep(x, y, kinds, soft))
            beside += sb + int(sg.size)
        return gaps, beside

    def _hard(self, now: float):
        """``(x, y, kinds)`` of the points that stop the robot (``_stopping``)."""
        x, y, kinds, soft = self._stopping(now)
        return _keep(x, y, kinds, ~soft)

    def _stopping(self, now: float):
        """The map's points in the robot frame, ``(x, y, kinds, soft)``: ``soft`` marks
        the ones that only slow the robot (``unlocated_stops`` off: a locating sensor's
        points of unknown range). The lanes, the in-place turn and the arcs all leave
        them out of what stops, turns or bends the path (a turn or an arc chosen round a
        point that does not stop the robot would turn it for nothing)."""
        memo = self._decision
        if memo is not None and memo.get("now") == now:
            return memo["stopping"]
        live = self.map.live(now)
        x, y, kinds, _ = self.map.in_robot_frame(self.pose, now, live)
        if self.cfg.unlocated_stops or not self._locates or not x.size:
            out = x, y, kinds, np.zeros(x.shape, bool)
        else:
            out = x, y, kinds, np.array(
                [p.kind == UNKNOWN and p.sensor in self._locates for p in live], bool
            )
        if memo is not None:
            memo.update(now=now, stopping=out)
        return out

    def _turn_needed_rad(self, now: float, sign: float) -> float:
        """The smallest in-place turn (rad, in steps of ``TURN_STEP_DEG``, up to half a
        turn) toward ``sign`` (+1 left) after which no remembered point is within the
        release gap in the stop lane; inf when none frees it."""
        x, y, kinds = self._hard(now)
        need = self.cfg.stop_gap_m + RELEASE_GAP_M
        for k in range(1, int(180 / TURN_STEP_DEG) + 1):
            a = -sign * math.radians(k * TURN_STEP_DEG)  # the points turn the other way
            c, s_ = math.cos(a), math.sin(a)
            gaps, _ = self._lane_gaps(c * x - s_ * y, s_ * x + c * y, kinds)
            if not gaps.size or float(gaps.min()) >= need:
                return math.radians(k * TURN_STEP_DEG)
        return math.inf

    def _off_heading(self, turn_rad: float = 0.0) -> float:
        """How far (rad, 0..pi) the heading after turning ``turn_rad`` is from the
        preferred one."""
        if self._heading is None:
            return 0.0
        d = self.pose[2] + turn_rad - self._heading
        return abs(wrap_rad(d))

    def _pick_turn(self, now: float) -> float:
        """+1 (left) or -1 (right): the side that frees the path with the smaller turn,
        counting also how far that leaves the robot from its preferred heading; if
        neither frees it, away from the side with more points ahead."""
        cost = {}
        for sign in (1.0, -1.0):
            need = self._turn_needed_rad(now, sign)
            off = self._off_heading(sign * need) if math.isfinite(need) else 0.0
            cost[sign] = need + self.cfg.heading_weight * off
        if cost[1.0] != cost[-1.0] and math.isfinite(min(cost.values())):
            return 1.0 if cost[1.0] < cost[-1.0] else -1.0
        return self._freer_turn(now)

    def _arc_clear(self, now: float):
        """A test of arcs forward against the map: ``clear(kk)`` is whether the footprint
        swept along the arc of curvature ``kk`` (1/m, + left; never 0) for
        ``STEER_HORIZON_M`` stays clear of every remembered point by ``stop_margin_m`` +
        ``STEER_MARGIN_M`` (a missing return ``missing_margin_m`` more; a point already
        nearer, beside the body, may stay there, not come nearer), and, with
        ``arc_seen_s``, sweeps beside the stop lane only floor that a view held in the
        last ``arc_seen_s`` (``robot_app.seen_floor``; elsewhere the map cannot know
        what is there). None: an empty map."""
        cfg = self.cfg
        x, y, kinds = self._hard(now)
        if not x.size:
            return None
        # a missing return: the edge lies up to missing_margin_m before it (as in the lanes)
        clear = cfg.robot_radius_m + cfg.stop_margin_m + STEER_MARGIN_M + np.where(
            np.array(kinds) == MISSING, cfg.missing_margin_m, 0.0
        )
        need = np.minimum(clear, np.hypot(x, y) - 1e-3)
        looked = self._seen_floor.at(now) if cfg.arc_seen_s > 0.0 else None
        return _ArcTest(x, y, need, looked, self._arc_seen)

    def _arc_seen(self, cx: np.ndarray, cy: np.ndarray, looked) -> bool:
        """Whether the footprint's edge at each centre ``(cx, cy)`` (robot frame), where
        it is neither in the footprint now nor in the stop lane ahead, lies on floor that
        ``looked`` (``SeenFloor.at``: a view held it in the last ``arc_seen_s``) passes."""
        cfg = self.cfg
        r = cfg.robot_radius_m
        ex = (cx[:, None] + r * _RIM[None, :, 0]).ravel()
        ey = (cy[:, None] + r * _RIM[None, :, 1]).ravel()
        lane = (np.abs(ey) <= r + cfg.stop_margin_m) & (ex >= -r)
        beside = ~lane & (np.hypot(ex, ey) > r + 1e-6)
        if not beside.any():
            return True
        return bool(looked(*to_odom(self.pose, ex[beside], ey[beside])).all())

    def _steer_around(self, now: float, v: float) -> tuple[float, str] | None:
        """The gentlest arc forward (a turn rate at speed ``v``) whose swept footprint
        stays clear of every remembered point (``_arc_clear``), counting how far it
        leaves the robot from its preferred heading; None when no arc is clear (the robot
        then slows and turns in place)."""
        if v <= 0:
            return None
        arc_test = self._arc_clear(now)
        if arc_test is None:
            return None
        # the point test of every arc at once; the seen-floor test (dearer) in the order
        # of cost, the first that passes wins (a stable sort: a tie goes to the arc tried
        # first, as the loop over the arcs did)
        cost = [
            k / _KMAX + self.cfg.heading_weight * self._off_heading(kk * STEER_HORIZON_M)
            for k, kk in zip(_STEER_K, _STEER_KK, strict=True)
        ]
        free = arc_test.points_clear_steering()
        for i in sorted(range(len(cost)), key=cost.__getitem__):
            if free[i] and arc_test.seen(_STEER_CX[i], _STEER_CY[i]):
                kk = float(_STEER_KK[i])
                return v * kk, "left" if kk > 0 else "right"
        return None

    def _steer_home(self, now: float, v: float, beside: int, gaps: np.ndarray) -> float:
        """The turn rate that brings the robot back to its preferred heading while the
        stop lane is clear (0 with anything in it). With something beside the path
        (a corridor's wall) only along an arc that ``_arc_clear`` keeps clear of it:
        else a robot that an avoidance left at an angle to a corridor drove on at that
        angle, beside the wall, into the next avoidance (``steer_home_beside``)."""
        if self._heading is None or gaps.size or v <= 0:
            return 0.0
        d = wrap_rad(self.pose[2] - self._heading)
        lim = self.cfg.heading_radps
        w = float(min(lim, max(-lim, -2.0 * d)))
        if not beside or w == 0.0:
            return w
        if not self.cfg.steer_home_beside:
            return 0.0
        arc_is_clear = self._arc_clear(now)
        return w if arc_is_clear is None or arc_is_clear(w / v) else 0.0

    def _freer_turn(self, now: float) -> float:
        """+1 (left) or -1 (right): away from the side with more remembered points ahead."""
        x, y, _, _ = self.map.in_robot_frame(self.pose, now)
        near = x > -self.cfg.robot_radius_m
        left, right = int(((y > 0) & near).sum()), int(((y < 0) & near).sum())
        if left == right:
            return self._turn
        return -1.0 if left > right else 1.0

    def _behind(self, now: float) -> bool:
        """A remembered point in the lane the robot would back into (the sensors look
        forward: only what they saw before it turned): then it turns on instead."""
        cfg = self.cfg
        x, y, _, _ = self.map.in_robot_frame(self.pose, now)
        r = cfg.robot_radius_m
        reach = r + cfg.backoff_mps * cfg.backoff_s + STOP_MARGIN_M
        return bool(np.any((x < 0) & (x > -reach) & (np.abs(y) <= r + STOP_MARGIN_M)))

    def _decide(self, now: float) -> Command:
        cfg = self.cfg
        if self._backoff_until is not None:
            if now < self._backoff_until and not self._behind(now):
                return Command(-cfg.backoff_mps, 0.0, "avoiding", "boxed in: backing off")
            self._backoff_until = None
            self._turn = self._freer_turn(now)
            self._turn_since = now

        gaps, beside = self.lanes(now)
        # once turning, the path must be clear by a little more than the stop gap before
        # the robot drives on (no dithering at the boundary)
        limit = cfg.stop_gap_m + (RELEASE_GAP_M if self._turn_since is not None else 0.0)
        steered, self._steered = self._steered, None
        if gaps.size and float(gaps.min()) < limit:
            if self._turn_since is None:
                self._turn_since = now
                # steering round it, the robot turns on the side it was steering to (the
                # side the map showed free) if that frees the path
                if steered is not None and math.isfinite(self._turn_needed_rad(now, steered)):
                    self._turn = steered
                else:
                    self._turn = self._pick_turn(now)
            elif (
                now - self._turn_since >= cfg.max_turn_s
                and cfg.backoff_s > 0
                and cfg.backoff_mps > 0
                and not self._behind(now)
            ):
                self._backoff_until = now + cfg.backoff_s
                self._turn_since = None
                return Command(-cfg.backoff_mps, 0.0, "avoiding", "boxed in: backing off")
            elif now - self._turn_since >= max(cfg.max_turn_s, 2 * math.pi / cfg.turn_radps):
                # a whole turn in place has not freed the path and the robot cannot back
                # off: it stops (spinning on would not free it) until the path clears
                return Command(
                    0.0,
                    0.0,
                    "avoiding",
                    f"boxed in: {in_path(float(gaps.min()))} after a whole turn, with no "
                    "way back: stopped",
                )
            side = "left" if self._turn > 0 else "right"
            return Command(
                0.0,
                self._turn * cfg.turn_radps,
                "avoiding",
                f"{in_path(float(gaps.min()))}: turning {side} in place",
            )
        if self._turn_since is not None and self._off_heading() > math.pi / 2:
            self._heading = self.pose[2]  # turned far from it: that way is blocked
        self._turn_since = None
        if self._heading is None:
            self._heading = self.pose[2] + self._heading_offset
        v, why = self.cruise_mps, "clear"
        if gaps.size:
            room = float(gaps.min()) - cfg.stop_gap_m
            v = min(v, max(min(cfg.slow_mps, v), room / cfg.approach_s))
            ahead = in_path(float(gaps.min()))
            why = f"approaching: {ahead}"
            if cfg.steer_around:
                if beside:  # something beside the path as well: slow, steering or not
                    v = min(v, cfg.beside_mps)
                arc = self._steer_around(now, v)
                if arc is not None:
                    self._steered = 1.0 if arc[0] > 0 else -1.0
                    return Command(
                        v, arc[0], "driving", f"steering {arc[1]} around: {ahead}"
                    )
        if beside:
            if min(v, cfg.beside_mps) < v:
                v = cfg.beside_mps
                why = "slow: a deviation beside the path" if not gaps.size else why
            elif not gaps.size:
                why = "beside the path"
        w = self._steer_home(now, v, beside, gaps)
        if w != 0.0:
            home = "back toward the heading"
            why = f"clear: {home}" if why == "clear" else f"{why}, {home}"
        return Command(v, w, "driving", why)
