"""Reactive avoidance: detections in, ``Command`` out. Pure: no I/O, no clock, no threads.

Time comes only from the detections' ``t_s``, so the same detections always give the same
commands (``replay --check`` relies on it).

How it decides:

- **When a sensor is blocked** (``decision``). ``"budget"`` (default): evidence
  accumulated over the sensor's frames reaches the level that the false-stop budget
  ``false_stops_per_hour`` and the frame rate allow (``robot_app.evidence``: a
  Shiryaev-Roberts test over e-values of the frames' p-values); ``"k_of_n"`` (expert):
  ``enter_k`` of its last ``enter_n`` frames deviate at the detector's per-frame level.
  Either way it is released after ``clear_m`` clear frames in a row.
- **Where.** Each zone of a blocked sensor has a direction in the robot's frame (the
  mount's yaw, pitch and roll through the one zone table, ``drivers.tmf8820.zones``).
  Zones whose deviation probability reaches ``zone_threshold`` mark their sector: *left*
  (azimuth above ``side_deg``), *centre*, or *right*. A blocked sensor with no zone over
  the threshold marks the sector of its most deviating zone, so a frame-level deviation is
  never ignored.
- **What.** Nothing blocked: cruise straight. Only one side blocked: creep forward
  (``slow_mps``) turning away from it. Centre blocked, or both sides: stop and turn in
  place, away from the side with more evidence (the direction is kept until the way is
  clear, so it does not dither). Boxed in (all three sectors, or the centre blocked for
  ``boxed_s``): back off straight for ``backoff_s``, then keep turning. It never drives
  forward while the centre sector deviates.
- **Memory of the turn.** Within ``turn_memory_s`` (1.5 s) of an avoidance, a block on
  the other side does not swing the robot back toward what it just avoided (which has
  left the field of view, not the room): it keeps turning the same way, in place. Once
  clear it may turn ``clear_turn_s`` further (off by default: on the tuning seeds it
  halved the distance covered for one incident fewer in eight runs).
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
from robot_app.records import Command, Detection

LEFT, CENTRE, RIGHT = "left", "centre", "right"
STOP_MARGIN_M = 0.05


@dataclass(frozen=True)
class Mount:
    """Where a sensor sits and looks (robot frame: x forward, y left, z up)."""

    name: str
    position_m: tuple[float, float, float]
    yaw_deg: float
    pitch_deg: float
    roll_deg: float
    range_m: float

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
    frames the decision waits (``frames_to_decide``), must stay
    below the forward reach of the most forward-looking sensor minus ``STOP_MARGIN_M``.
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


class _Hysteresis:
    def __init__(self, k: int, n: int, m: int) -> None:
        self.k, self.m = k, m
        self.recent: deque[bool] = deque(maxlen=n)
        self.clear_run = 0
        self.blocked = False

    def update(self, deviating: bool) -> None:
        self.recent.append(deviating)
        self.clear_run = 0 if deviating else self.clear_run + 1
        if not self.blocked and sum(self.recent) >= self.k:
            self.blocked = True
        elif self.blocked and self.clear_run >= self.m:
            self.blocked = False
            self.recent.clear()


class _KOfN:
    """``enter_k`` of the last ``enter_n`` frames deviate (``decision: k_of_n``)."""

    def __init__(self, cfg: PolicyConfig) -> None:
        self._h = _Hysteresis(cfg.enter_k, cfg.enter_n, cfg.clear_m)

    @property
    def blocked(self) -> bool:
        return self._h.blocked

    def update(self, det: Detection) -> None:
        self._h.update(det.is_deviation)


class _Budget:
    """The sequential test at the false-stop budget (``decision: budget``)."""

    def __init__(self, cfg: PolicyConfig, threshold: float, release_p: float) -> None:
        self._s = SequentialBlocker(threshold, clear_m=cfg.clear_m, release_p=release_p)

    @property
    def blocked(self) -> bool:
        return self._s.blocked

    @property
    def evidence(self) -> float:
        return self._s.evidence

    def update(self, det: Detection) -> None:
        log_p = det.log_p_value
        if not math.isfinite(log_p) or log_p > 0:  # a record without one (older logs)
            log_p = math.log(max(1.0 - det.probability, 1e-300))
        self._s.update_log_p(log_p)


class Policy:
    """Reactive avoidance over named sensors; see the module docstring.

    ``step(detection)`` takes the newest detection of one sensor and returns the command
    for now. ``cruise_mps`` is the (already bounded) cruise speed.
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
        self._az = {m.name: m.zone_azimuths_deg() for m in mounts}
        self._hyst = {m.name: self._make_blocker(m.name) for m in mounts}
        self.latest: dict[str, Detection] = {}
        self._turn = 1.0  # +1 left, -1 right: kept while avoiding
        self._centre_since: float | None = None
        self._backoff_until: float | None = None
        self._backed_off = False
        self._last_avoid_t: float | None = None
        self._clear_until: float | None = None

    def reset_evidence(self) -> None:
        """Start every sensor's evidence afresh (new models: their p-values are new)."""
        self._hyst = {name: self._make_blocker(name) for name in self.mounts}

    def _make_blocker(self, name: str) -> _KOfN | _Budget:
        """The per-sensor rule that says when ``name`` is blocked (``cfg.decision``)."""
        del name  # every sensor gets the same rule
        if self.cfg.decision == "k_of_n":
            return _KOfN(self.cfg)
        return _Budget(self.cfg, self.alarm_frames, self.release_p)

    def blocked_sectors(self) -> dict[str, float]:
        """Sector -> strongest zone evidence among blocked sensors (only blocked sectors)."""
        out: dict[str, float] = {}
        thr = self.cfg.zone_threshold
        for name, h in self._hyst.items():
            d = self.latest.get(name)
            if not h.blocked or d is None:
                continue
            zp = np.asarray(d.zone_probability)
            marks = np.flatnonzero(zp >= thr)
            if marks.size == 0:
                marks = np.array([int(np.argmax(zp))])
            for z in marks:
                s = str(self._sector[name][z])
                out[s] = max(out.get(s, 0.0), float(zp[z]))
        return out

    def _side_evidence(self) -> tuple[float, float]:
        """Mean deviation probability of the zones left and right of straight ahead."""
        left, right = [], []
        for name, d in self.latest.items():
            az, zp = self._az[name], np.asarray(d.zone_probability)
            left.extend(zp[az > 1.0])
            right.extend(zp[az < -1.0])
        return (float(np.mean(left)) if left else 0.0, float(np.mean(right)) if right else 0.0)

    def step(self, det: Detection) -> Command:
        if det.sensor not in self._hyst:
            raise KeyError(f"policy has no sensor {det.sensor!r}")
        self.latest[det.sensor] = det
        self._hyst[det.sensor].update(det)
        cmd = self._decide(det.t_s)
        if cmd.state == "avoiding":
            self._last_avoid_t = det.t_s
        return cmd

    def _recent(self, now: float) -> bool:
        """Whether the last avoidance ended less than ``turn_memory_s`` ago."""
        return self._last_avoid_t is not None and now - self._last_avoid_t < self.cfg.turn_memory_s

    def _decide(self, now: float) -> Command:
        cfg = self.cfg
        blocked = self.blocked_sectors()
        turn = cfg.turn_radps

        if self._backoff_until is not None:
            if now < self._backoff_until:
                return Command(-cfg.backoff_mps, 0.0, "avoiding", "boxed in: backing off")
            self._backoff_until = None

        if not blocked:
            self._centre_since = None
            self._backed_off = False
            if self._clear_until is None and self._last_avoid_t is not None:
                if now - self._last_avoid_t < cfg.clear_turn_s:
                    self._clear_until = self._last_avoid_t + cfg.clear_turn_s
            if self._clear_until is not None and now < self._clear_until:
                # turn a little further, so the obstacle is not left at the edge of the view
                return Command(
                    0.0, self._turn * turn, "avoiding", "clear: turning a little further"
                )
            self._clear_until = None
            return Command(self.cruise_mps, 0.0, "driving", "clear")
        self._clear_until = None

        names = "+".join(sorted(blocked))
        if CENTRE in blocked or (LEFT in blocked and RIGHT in blocked):
            if self._centre_since is None:
                self._centre_since = now
                if not self._recent(now):
                    ev_left, ev_right = self._side_evidence()
                    if LEFT in blocked and RIGHT not in blocked:
                        self._turn = -1.0
                    elif RIGHT in blocked and LEFT not in blocked:
                        self._turn = 1.0
                    elif ev_left != ev_right:
                        self._turn = -1.0 if ev_left > ev_right else 1.0
            boxed = len(blocked) == 3 or now - self._centre_since >= cfg.boxed_s
            if boxed and not self._backed_off and cfg.backoff_s > 0 and cfg.backoff_mps > 0:
                self._backed_off = True
                self._backoff_until = now + cfg.backoff_s
                return Command(-cfg.backoff_mps, 0.0, "avoiding", "boxed in: backing off")
            side = "left" if self._turn > 0 else "right"
            return Command(
                0.0, self._turn * turn, "avoiding", f"{names} blocked: turning {side} in place"
            )

        self._centre_since = None
        away = -1.0 if LEFT in blocked else 1.0
        if self._recent(now) and away != self._turn:
            # an obstacle was just avoided the other way: keep turning that way, in place,
            # rather than swing back toward what was just left behind
            side = "left" if self._turn > 0 else "right"
            return Command(
                0.0,
                self._turn * turn,
                "avoiding",
                f"{names} blocked: still turning {side} in place",
            )
        self._turn = away
        side = "left" if away > 0 else "right"
        return Command(
            min(cfg.slow_mps, self.cruise_mps),
            away * turn,
            "avoiding",
            f"{names} blocked: turning {side}",
        )
