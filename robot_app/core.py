"""The loop's pure core: frames (and sensor up/down notices) in, decisions out.

No threads, no clock, no I/O: time is the frames' ``t_s``. The runner feeds it on the
robot, in simulation and in replay, so ``replay --check`` is a comparison of two lists.

States: ``calibrating`` -> ``fitting`` -> ``driving`` <-> ``avoiding``, ``stopped`` (a
sensor is stale or disconnected: the robot waits until every sensor is fresh again), and
``fault`` (final). Every change of state is an ``Event``. Fitting checks the models on a
validation stretch and may go back to ``calibrating`` for more frames (or refuse: fault).
``learning``: the policy would avoid a plane where the floor is (another material,
``robot_app.floor_change``) that a sensor still sees: the robot drives onto it slowly,
past the boundary (``Policy.crossing_m``), then collecting frames while the old floor's
models still call them deviations (else it was something small), then
``fitting`` fits a model of the new floor alone, checks it on the drive's last frames (more
frames while it does not hold), adds it to each sensor's floors (``robot_app.floor_union``)
and it drives on (``policy.learn_new_floors``).

Safety rules that live here (so they replay exactly): a sensor without a frame for
``sensor_timeout_s`` (judged at each frame, and at ``tick`` when no frame comes), or one
reported down, stops the robot until all sensors are fresh; during calibration the robot
drives straight at the calibration speed and stops to fit; every command's forward speed
is ramped at ``policy.accel_mps2`` except a stop, which is sent at once (``robot_app.ramp``).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable

import numpy as np

from drivers.errors import ModelError
from drivers.tmf8820.frame import Frame, stack_histograms
from robot_app.calibration import Calibrator, fit_detectors, validate_detector
from robot_app.calibration_speed import CalibrationSpeed
from robot_app.calibration_weave import BACK_RAD, GUARD_FRAMES, CalibrationWeave
from robot_app.config import AppConfig
from robot_app.cruise_stretch import CRUISE_SHARE, RETRIES, STRAIGHT_RADPS, CruiseStretch
from robot_app.detection.locate import OBJECT
from robot_app.floor_change import FARTHER, FloorGeometry
from robot_app.floor_union import MAX_FLOORS, FloorUnion
from robot_app.local_map import wrap_rad
from robot_app.policy import Policy
from robot_app.ramp import SpeedRamp
from robot_app.records import Command, Decision, Detection, Event
from robot_app.sensor_models import SensorDetector

log = logging.getLogger(__name__)

STOP = (0.0, 0.0)
LEARN_FRAMES = 30  # frames per sensor of a new floor driven onto before it is fitted
LEARN_VALIDATION = 10  # the last of them check the new floor's model
# while that check fails, the drive goes on by LEARN_VALIDATION frames and the model is
# refitted (the first frames straddle the boundary; the later ones are the floor itself),
# up to this many frames
LEARN_MAX_FRAMES = 60
LEARN_TIME_LIMIT_S = 30.0  # for the frames, after the crossing (its own time at slow_mps)
LEARN_DEVIATING = 2  # a blocked sensor's last frames that deviate before learning starts
LEARN_COOLDOWN_S = 10.0  # after a refusal, that long before trying to learn again
# before a fit the robot stands still: it slows (ramped) to this speed first, then stops; a
# stop at once from the slow speed pitches the mount forward (0.06 m/s to rest within
# 0.06 s at the base's 1 m/s^2), and the first frames after the fit saw the floor tilted
# (white paper: three false "new floors" in 8 runs, each 2.7 s after a fit); the
# calibration drive too (blind, as the rest of it, for the ~0.4 s it takes)
FIT_FROM_MPS = 0.01
COVER_FRAMES = 2  # at the end of the drive onto it, a new floor still deviates in this
# many of a sensor's last five frames


def _located_ahead(model: SensorDetector, fit: list[Frame], held: list[Frame]) -> str:
    """Why a new floor's validation frames ``held`` hold something ahead that its fit
    frames did not: at least half of them locate a deviation against the new floor's own
    template (``SensorDetector.located_in``: an earlier or a missing return), more than
    twice the share of the fit frames that do; '' when not (a model too tight for the
    floor's variety: more frames of it help). The last frames of the drive onto a floor
    are the ones that look farthest ahead: a 1.2 cm cap 0.45 m ahead, invisible to the
    floor's geometry, is located in every one of them (the shipped ``floors`` world,
    seed 2, 256 rays: the drive went on, the refit took it in, and the robot ran it over)."""
    hits = [(f, loc) for f in held if (loc := model.located_in(f))]
    if 2 * len(hits) < len(held):
        return ""
    share_fit = sum(bool(model.located_in(f)) for f in fit) / max(len(fit), 1)
    if len(hits) / len(held) <= 2 * share_fit:
        return ""
    frame, (first, *_) = hits[0]
    kind = "an earlier" if first.kind == OBJECT else "a missing"
    return (
        f"{len(hits)} of its last {len(held)} frames locate {kind} "
        f"return, first at {first.range_m:.2f} m (zone {first.zone}, {frame.t_s:.2f} s), "
        f"{share_fit:.0%} of the frames before"
    )


class _Learning:
    """The frames of a new floor, collected while driving onto it: only once the robot has
    driven ``cross_m`` from where it started (every sensor's view past the boundary that
    was in it, ``Policy.crossing_m``), so no frame the model is fitted on holds a part of
    the old floor (for a boundary square to the path; one at an angle ``a`` needs
    ``cross_m / cos a``, and the first frames may then still hold some). A model fitted
    on frames that straddle the boundary is wider than either floor: it accepted a third
    floor and missed a bottle cap on it (the shipped ``floors`` world, seeds 1-3)."""

    def __init__(
        self,
        t0_s: float,
        sensors: list[str],
        start_xy: tuple[float, float],
        cross_m: float,
        speed_mps: float,
    ) -> None:
        self.t0_s = t0_s
        self.start_xy = start_xy
        self.cross_m = cross_m
        # the time limit counts from the end of the crossing (driven at ``speed_mps``)
        self.deadline_s = t0_s + LEARN_TIME_LIMIT_S + cross_m / max(speed_mps, 1e-3)
        self.crossed_m = 0.0
        self.frames: dict[str, list[Frame]] = {s: [] for s in sensors}
        self.cover: dict[str, deque[bool]] = {s: deque(maxlen=5) for s in sensors}
        self.odd: dict[str, int] = dict.fromkeys(sensors, 0)
        self.needed = LEARN_FRAMES  # per sensor; extended while the check fails

    def moved(self, xy: tuple[float, float]) -> bool:
        """Update how far the robot has come; whether it has crossed (frames count)."""
        self.crossed_m = math.hypot(xy[0] - self.start_xy[0], xy[1] - self.start_xy[1])
        return self.crossed_m >= self.cross_m

    def seen(self, det: Detection) -> None:
        """Every frame of the drive, crossing or not: does the old floor still deviate?"""
        self.cover[det.sensor].append(bool(det.is_deviation))

    def add(self, frame: Frame) -> None:
        self.frames[frame.sensor].append(frame)

    def enough(self) -> bool:
        return all(len(f) >= self.needed for f in self.frames.values())

    def progress(self) -> str:
        if self.crossed_m < self.cross_m:
            return f"crossing: {self.crossed_m:.2f}/{self.cross_m:.2f} m"
        return f"{min(len(f) for f in self.frames.values())}/{self.needed} frames"

    def cover_text(self) -> str:
        return "; ".join(f"{s} {sum(c)} of {len(c)}" for s, c in self.cover.items())

    def covers_view(self) -> bool:
        """A new floor stays in view while the robot drives onto it; a small object the
        robot drives toward leaves the view below its near edge (~15 cm ahead): at
        least one sensor deviates in ``COVER_FRAMES`` of its last five frames (and, at
        the start of the drive, before every sensor has five)."""
        if any(len(c) < c.maxlen for c in self.cover.values()):
            return True
        return any(sum(c) >= COVER_FRAMES for c in self.cover.values())


class Core:
    """See the module docstring. ``detectors`` given: skip calibration and drive."""

    def __init__(
        self,
        cfg: AppConfig,
        policy: Policy,
        sensors: list[str],
        ranges_m: dict[str, float],
        *,
        detectors: dict[str, SensorDetector] | None = None,
        calibrate_only: bool = False,
        extra_calibration: dict[str, list[Frame]] | None = None,
    ) -> None:
        self.cfg = cfg
        self.policy = policy
        self.sensors = list(sensors)
        self.ranges_m = dict(ranges_m)
        self.calibrate_only = calibrate_only
        self.extra = extra_calibration or {}
        self.events: list[Event] = []
        self.seq = 0
        self.detectors: dict[str, SensorDetector] = {}
        self.latest: dict[str, Detection] = {}
        self.last_frame_t: dict[str, float] = {}
        self.down: set[str] = set()
        self.t0_s: float | None = None
        self.state = "calibrating"
        self.fit_n = cfg.calibration.frames  # frames per sensor the models are fitted on
        self.calibrator = Calibrator(
            self.sensors,
            cfg.calibration.frames + cfg.calibration.validation_frames,
            cfg.calibration.time_limit_s,
        )
        self.fault_reason: str | None = None
        self.ramp = SpeedRamp(cfg.policy.accel_mps2)
        self._cal_cycle = CalibrationSpeed(
            cfg.calibration.speed_mps, cfg.calibration.speed_swing
        )
        self._cal_weave = CalibrationWeave(cfg.calibration.weave_deg)
        self._cal_guard: dict[str, FloorGeometry] = {}  # the straight start's floors
        self._cal_odd: dict[str, bool] = {}  # each sensor's last weave frame failed it
        self._cal_pose0: float | None = None  # the heading (pose) calibration began with
        self.floors: dict[str, FloorGeometry] = {}  # each sensor's floor geometry (learning)
        self.learned: dict[str, list[Frame]] = {s: [] for s in self.sensors}
        # frames at cruise speed after calibration (``robot_app.cruise_stretch``): collected
        # by ``stretch``, then kept with the sensor's frames once a model of them is added
        self.cruise: dict[str, list[Frame]] = {s: [] for s in self.sensors}
        self.stretch: CruiseStretch | None = None
        self._cruise_outcome = ""  # why there is no cruise model, when none is collected
        self._sent = Command(0.0, 0.0, "stopped", "start")  # the last command sent
        # the latest frame's floor checks: strict, and the new floor's (``_floor_check``)
        self._checked: tuple[Frame, tuple[list[str], list[str]]] | None = None
        self.learning: _Learning | None = None
        self._learn_cooldown_until = -math.inf
        self._plane_like: dict[str, bool] = {}
        self._deviating: dict[str, int] = {}  # each sensor's deviating frames in a row
        self.floors_learned = 0
        # the robot's pose for the policy's local map, called at each frame: the true pose
        # in simulation (and in its replay, the recorded one); None: the policy integrates
        # its own commands
        self.pose_fn: Callable[[], tuple[float, float, float] | None] | None = None
        if detectors is not None:
            self.detectors = dict(detectors)
            self.state = "driving"
            # saved models: new floors can be learned only with the frames they were
            # fitted on (given as extra_calibration)
            if cfg.policy.learn_new_floors and all(self.extra.get(s) for s in self.sensors):
                self._fit_floors()

    # -- events ------------------------------------------------------------------------
    def _event(self, t_s: float, kind: str, message: str, **data) -> None:
        self.events.append(Event(t_s, kind, message, data))

    def drain_events(self) -> list[Event]:
        out, self.events = self.events, []
        return out

    def _set_state(self, t_s: float, state: str, why: str) -> None:
        if state != self.state:
            self._event(t_s, "state", f"{self.state} -> {state}: {why}", old=self.state, new=state)
            self.state = state

    def fault(self, t_s: float, reason: str) -> Command:
        self.fault_reason = reason
        self._set_state(t_s, "fault", reason)
        self._event(t_s, "fault", reason)
        return Command(0.0, 0.0, "fault", reason)

    # -- inputs ------------------------------------------------------------------------
    def sensor_down(self, name: str, t_s: float, why: str) -> None:
        self.down.add(name)
        # a driver's message names its sensor already ("left: /dev/ttyACM1 disconnected")
        msg = why if why.startswith(f"{name}: ") else f"{name}: {why}"
        self._event(t_s, "disconnect", msg, sensor=name)

    def sensor_up(self, name: str, t_s: float) -> None:
        self.down.discard(name)
        self._event(t_s, "reconnect", f"{name}: reconnected", sensor=name)

    def _stale(self, now_s: float) -> list[str]:
        limit = self.cfg.timeouts.sensor_timeout_s
        base = self.t0_s if self.t0_s is not None else now_s
        return [
            s
            for s in self.sensors
            if s in self.down or now_s - self.last_frame_t.get(s, base) > limit
        ]

    def tick(self, now_s: float) -> Command | None:
        """No frame arrived for a while: a stop command if a sensor went stale."""
        if self.state in ("fault", "fitting") or self.t0_s is None:
            return None
        stale = self._stale(now_s)
        if stale and self.state != "stopped":
            self._hold(now_s, stale)
            return self._send(Command(0.0, 0.0, "stopped", self._stale_reason(stale)), now_s)
        return None

    def next_tick_s(self) -> float | None:
        """The earliest time at which ``tick`` could stop the robot if no frame comes
        first (the first sensor to go stale; ``-inf`` when one is reported down and the
        robot is not stopped yet), or None when no tick can change anything: before the
        first frame, while fitting, in fault, or already stopped. The runner waits for a
        frame until then instead of polling. ``tick`` judges staleness strictly after the
        limit, so the waiter adds a little slack."""
        if self.state in ("fault", "fitting", "stopped") or self.t0_s is None or not self.sensors:
            return None
        if any(s in self.down for s in self.sensors):
            return -math.inf
        base = self.t0_s
        return min(self.last_frame_t.get(s, base) for s in self.sensors) + (
            self.cfg.timeouts.sensor_timeout_s
        )

    def _stale_reason(self, stale: list[str]) -> str:
        down = [s for s in stale if s in self.down]
        late = [s for s in stale if s not in self.down]
        parts = []
        if down:
            parts.append(f"disconnected: {', '.join(down)}")
        if late:
            parts.append(
                f"no frame for {self.cfg.timeouts.sensor_timeout_s:g} s: {', '.join(late)}"
            )
        return "; ".join(parts)

    def _hold(self, t_s: float, stale: list[str]) -> None:
        self._set_state(t_s, "stopped", self._stale_reason(stale))

    def on_frame(self, frame: Frame) -> tuple[int, Command]:
        """Process one frame; returns its sequence number and the command for now (its
        forward speed ramped: ``robot_app.ramp``)."""
        seq, cmd = self._on_frame(frame)
        cmd = self._send(cmd, float(frame.t_s))
        self._cal_weave.note(cmd.v_mps, cmd.omega_radps, float(frame.t_s))
        return seq, cmd

    def held(self, cmd: Command) -> None:
        """The runner sent ``cmd`` (a stop: the base's sensors are silent) instead of the
        command ``on_frame`` just returned: the calibration's weave counts that one."""
        self._cal_weave.replace_last(cmd.v_mps, cmd.omega_radps)

    def _send(self, cmd: Command, t_s: float) -> Command:
        """The command as sent: ramped, and told to the policy (its dead reckoning)."""
        cmd = self.ramp.apply(cmd, t_s)
        if self.policy is not None:
            self.policy.commanded(cmd)
        self._sent = cmd
        return cmd

    def _on_frame(self, frame: Frame) -> tuple[int, Command]:
        seq = self.seq
        self.seq += 1
        t = float(frame.t_s)
        if self.t0_s is None:
            self.t0_s = t
        if frame.sensor not in self.sensors:
            self._event(t, "info", f"ignoring a frame of unknown sensor {frame.sensor!r}")
            return seq, self._current_command(t)
        self.last_frame_t[frame.sensor] = t
        if self.state == "fault":
            return seq, Command(0.0, 0.0, "fault", self.fault_reason or "fault")

        if self.state == "calibrating" or (self.state == "stopped" and not self.detectors):
            # a stop during calibration (a stale or disconnected sensor) is still
            # calibration: it goes on once every sensor is fresh again
            return seq, self._calibrating(frame, t)
        if self.state == "fitting":
            return seq, Command(0.0, 0.0, "fitting", "fitting the surface models")

        det = self.detectors[frame.sensor].detect(frame, seq)
        self.latest[frame.sensor] = det
        cmd = self.policy.step(
            det,
            self.pose_fn() if self.pose_fn is not None else None,
            locates=self.detectors[frame.sensor].locates,
        )
        if self.cfg.policy.learn_new_floors and self.floors:
            cmd = self._floor_step(frame, det, cmd, t)
        if self.stretch is not None:
            cmd = self._stretch_step(frame, det, cmd, t)
        stale = self._stale(t)
        if stale:
            self._hold(t, stale)
            return seq, Command(0.0, 0.0, "stopped", self._stale_reason(stale))
        was_stopped = self.state == "stopped"
        self._set_state(t, cmd.state, "every sensor is fresh again" if was_stopped else cmd.reason)
        return seq, cmd

    def _current_command(self, t: float) -> Command:
        if self.state == "calibrating":
            return Command(self._cal_speed(t), self._cal_turn(), "calibrating", "collecting frames")
        return Command(0.0, 0.0, self.state, "no change")

    def _calibrating(self, frame: Frame, t: float) -> Command:
        cal = self.calibrator
        before = cal.counts()[frame.sensor]
        if self._weave_frame_ok(frame, t):
            cal.add(frame)
        n = cal.counts()[frame.sensor]
        if n != before and (n % 10 == 0 or n == cal.needed):
            self._event(
                t, "calibration", f"{frame.sensor}: {n}/{cal.needed} frames", counts=cal.counts()
            )
        if cal.done:
            slowing = self._slow_to_fit("calibrating", "slowing down to fit the surface models")
            if slowing is not None:
                return slowing
            self._set_state(t, "fitting", "every sensor has its calibration frames")
            return Command(0.0, 0.0, "fitting", "fitting the surface models")
        if cal.timed_out(t):
            return self.fault(
                t, f"calibration did not finish in {cal.time_limit_s:g} s: {cal.shortfall()}"
            )
        stale = self._stale(t)
        if stale:
            self._hold(t, stale)
            return Command(0.0, 0.0, "stopped", self._stale_reason(stale))
        if self.state == "stopped":
            self._set_state(t, "calibrating", "every sensor is fresh again")
        return Command(
            self._cal_speed(t),
            self._cal_turn(),
            "calibrating",
            f"collecting frames ({cal.shortfall()})",
        )

    def _weave_frame_ok(self, frame: Frame, t: float) -> bool:
        """The calibration weave's guard (``robot_app.calibration_weave``): begin weaving
        once every sensor has ``GUARD_FRAMES`` straight frames (each sensor's floor
        geometry from them); while weaving, a frame that is not a plane where that floor
        is stops the weave and is left out of the calibration."""
        w = self._cal_weave
        if not w.wanted:
            return True
        if w.stopped:  # on the way back to the start's heading: not yet the straight drive
            return abs(self._cal_heading()) <= BACK_RAD
        if not w.weaving:
            counts = self.calibrator.counts()
            if all(n >= GUARD_FRAMES for n in counts.values()):
                self._cal_guard = {
                    s: self._floor_geometry(s, fs) for s, fs in self.calibrator.frames.items()
                }
                w.begin()
                self._event(
                    t,
                    "calibration",
                    f"every sensor has {GUARD_FRAMES} straight frames: weaving "
                    f"{self.cfg.calibration.weave_deg:g} deg either side from here while "
                    "every frame stays a plane where that floor is",
                    weave=True,
                )
            return True
        why = self._cal_guard[frame.sensor].check(frame.histograms)
        odd, self._cal_odd[frame.sensor] = self._cal_odd.get(frame.sensor, False), bool(why)
        if not why:
            return True
        # a return that ends elsewhere (farther: a textured floor's bright patch, a wall's
        # foot; nearer: a plank's darker far part, an edge) stops the weave when the
        # sensor's next frame shows it again; one that starts nearer (an object, a wall)
        # or is missing (an edge) at once
        if FloorGeometry.ends_only(why) and not odd:
            return False  # once: left out
        w.stop()
        self._event(
            t,
            "calibration",
            f"{frame.sensor}: {why[0]} while weaving (not the floor of the straight start): "
            "the frame left out, the calibration drives on straight",
            weave=False,
        )
        return False

    def _slow_to_fit(self, state: str, why: str, asked_mps: float = math.inf) -> Command | None:
        """Before any fit: the command that slows the robot (ramped) to ``FIT_FROM_MPS`` (or
        to ``asked_mps`` if lower), or None once the speed sent is that low (then it may
        stop and fit)."""
        if self._sent.v_mps > FIT_FROM_MPS + 1e-9:
            return Command(min(asked_mps, FIT_FROM_MPS), 0.0, state, why)
        return None

    def _cal_speed(self, t: float) -> float:
        """The calibration drive's speed now (``robot_app.calibration_speed``)."""
        return self._cal_cycle.target(t, self._sent.v_mps)

    def _cal_turn(self) -> float:
        """The calibration drive's turn rate now (``robot_app.calibration_weave``)."""
        return self._cal_weave.turn(self._sent.v_mps, self._cal_heading())

    def _cal_heading(self) -> float:
        """The heading turned since calibration began: from the pose when the core has
        one (``pose_fn``: the simulator's, or the recorded one in replay; the first call,
        at the first calibration frame, takes the start's), else from the commands sent
        (the weave's own count)."""
        p = self.pose_fn() if self.pose_fn is not None else None
        if p is None:
            return self._cal_weave.heading
        if self._cal_pose0 is None:
            self._cal_pose0 = float(p[2])
        return wrap_rad(float(p[2]) - self._cal_pose0)

    def calibration_frames(self) -> dict[str, list[Frame]]:
        """This floor's frames (fitted and validation), plus any earlier floors'
        (``calibrate --append``) and the floors learned on the way."""
        return {
            s: list(self.extra.get(s, []))
            + self.calibrator.frames[s]
            + self.cruise[s]
            + self.learned[s]
            for s in self.sensors
        }

    def fit_frames(self) -> dict[str, list[Frame]]:
        """The frames the models are fitted on: earlier floors' and this floor's first
        ``fit_n`` (the rest is the validation stretch), and the floors learned since."""
        return {
            s: list(self.extra.get(s, []))
            + self.calibrator.frames[s][: self.fit_n]
            + self.cruise[s]
            + self.learned[s]
            for s in self.sensors
        }

    # -- new floors --------------------------------------------------------------------
    def _fit_floors(self) -> None:
        """Each sensor's floor geometry from the frames its model is fitted on."""
        for name, frames in self.fit_frames().items():
            self.floors[name] = self._floor_geometry(name, frames)

    def _floor_geometry(self, sensor: str, frames: list[Frame]) -> FloorGeometry:
        """The floor geometry of ``frames`` within the sensor's detection range."""
        from robot_app.detection import zone_trims_for_range

        stops = np.array([t[1] for t in zone_trims_for_range(self.ranges_m[sensor])])
        return FloorGeometry.fit(stack_histograms(frames), stops)

    def _floor_step(self, frame: Frame, det: Detection, cmd: Command, t: float) -> Command:
        """Learn a new floor: start when the policy avoids and every sensor's latest frame
        is a plane where the floor is; drive onto it slowly while every frame stays so;
        then fit (``fitting``) on it. Anything else is the policy's command. A return
        need only reach the end of the detection window (``FloorGeometry.check``'s
        ``within_window``): a glossy floor's far zones return less past it."""
        why = self._floor_check(frame, within_window=True)
        lr = self.learning
        if lr is not None:
            # two frames in a row of one sensor (1.5 cm apart at the slow speed): one noisy
            # frame does not end it, anything real does before the robot gets there; one
            # deviating frame with something near (not a return that only ends or starts
            # farther: on the new floor every frame deviates, and a bright patch of a
            # textured carpet lengthens a zone's far tail now and then) ends it at once
            lr.odd[frame.sensor] = lr.odd[frame.sensor] + 1 if why else 0
            near = [w for w in why if f" {FARTHER} " not in w]
            if lr.odd[frame.sensor] >= 2 or (near and det.is_deviation):
                return self._stop_learning(t, f"{frame.sensor}: {why[0]}", cmd)
            if why:
                return Command(0.0, 0.0, "learning", f"{frame.sensor}: checking ({why[0]})")
            lr.seen(det)
            if not lr.covers_view() and (
                self.policy.kept_in_path(t, located=True)
                or self.policy.kept_in_path(t, unseen=True, confirmed=False)
            ):
                # it left the view under the near edge before the robot got there, and
                # histograms of several frames showed where (an earlier or a missing
                # return, not only a deviating zone), or the map keeps a spot in the path
                # that no view contains now: a small thing, not a floor
                return self._stop_learning(
                    t,
                    "the deviation left the view: not a floor (deviating frames of the "
                    f"last five: {lr.cover_text()})",
                    cmd,
                )
            if lr.moved(self.policy.pose[:2]):
                lr.add(frame)
            if t > lr.deadline_s:
                return self._stop_learning(t, "the new floor did not fill the view in time", cmd)
            if lr.enough():
                if not lr.covers_view():
                    return self._stop_learning(
                        t,
                        "the deviation does not cover the view: not a floor (deviating "
                        f"frames of the last five: {lr.cover_text()})",
                        cmd,
                    )
                slowing = self._slow_to_fit("learning", "slowing down to fit")
                if slowing is not None:
                    return slowing
                self._set_state(t, "fitting", "fitting the models to the new floor")
                return Command(0.0, 0.0, "fitting", "learning the new floor")
            return Command(
                min(self.cfg.policy.slow_mps, self.policy.cruise_mps),
                0.0,
                "learning",
                f"a new floor ahead: driving onto it to learn it ({lr.progress()})",
            )
        self._plane_like[frame.sensor] = not why
        run = self._deviating.get(frame.sensor, 0)
        self._deviating[frame.sensor] = run + 1 if det.is_deviation else 0
        if why and (det.is_deviation or self.policy.is_blocked(frame.sensor)):
            # something that is not a floor was seen: the policy's map may remember it
            # after it left the view (under the near edge), so no learning until the map
            # has forgotten it
            pol = self.cfg.policy
            memory = max(pol.map_object_s, pol.map_missing_s, pol.map_unseen_s)
            self._learn_cooldown_until = max(self._learn_cooldown_until, t + memory)
        if cmd.state != "avoiding" or t < self._learn_cooldown_until:
            return cmd
        if any(len(FloorUnion.of(d).members) >= MAX_FLOORS for d in self.detectors.values()):
            return cmd  # a sensor has MAX_FLOORS models (floors, and the cruise one)
        if not all(self._plane_like.get(s, False) for s in self.sensors):
            return cmd
        blocked = [s for s in self.sensors if self.policy.is_blocked(s)]
        if not blocked or any(self._deviating.get(s, 0) < LEARN_DEVIATING for s in blocked):
            # what the robot avoids is not in a sensor's view now: only the map keeps it
            # (under the near edge, or beside the robot after a turn), or a blocked sensor's
            # latest frames do not all deviate (a block outlasts its deviating frames; a
            # small object at the near edge deviates now and then, under it not at all): a
            # new floor would still be in view, deviating in every frame
            return cmd
        slow = min(self.cfg.policy.slow_mps, self.policy.cruise_mps)
        self.learning = _Learning(
            t, self.sensors, self.policy.pose[:2], self.policy.crossing_m(), slow
        )
        self._event(
            t,
            "floor",
            f"a plane where the floor is, of another kind ({cmd.reason}): driving onto it "
            "slowly to learn it",
            sensors=list(self.sensors),
        )
        self._set_state(t, "learning", "a new floor ahead")
        return Command(
            slow,
            0.0,
            "learning",
            "a new floor ahead: driving onto it to learn it",
        )

    # -- the cruise stretch ----------------------------------------------------------
    def cruise_model(self) -> str:
        """What became of the model of the floor at cruise speed (the summary's
        ``cruise_model``): for which sensors it was fitted, how far the stretch that
        collects its frames has come, or why there is none."""
        said = []
        made = [s for s in self.sensors if self.cruise[s]]
        if made:
            said.append("fitted for " + ", ".join(made))
        st = self.stretch
        if st is not None:
            got = ", ".join(f"{s} {len(f)}/{st.needed}" for s, f in st.frames.items())
            said.append(f"collecting frames at {st.speed_mps:.2f} m/s ({got})")
        elif self._cruise_outcome:
            said.append(self._cruise_outcome)
        return "; ".join(said) or "none"

    def _stretch_step(self, frame: Frame, det: Detection, cmd: Command, t: float) -> Command:
        """Offer the frame to the cruise stretch (``robot_app.cruise_stretch``); once every
        sensor has its frames, stop to refit (``fitting``)."""
        st = self.stretch
        assert st is not None
        st.offer(frame, self._cruise_frame_ok(frame, det, cmd, t, st.speed_mps))
        if not st.ready() or cmd.state != "driving":
            return cmd
        slowing = self._slow_to_fit("driving", "slowing down to fit a model", cmd.v_mps)
        if slowing is not None:
            return slowing
        why = f"fitting a model of the floor at cruise speed ({st.speed_mps:.2f} m/s)"
        self._set_state(t, "fitting", why)
        return Command(0.0, 0.0, "fitting", why)

    def _start_stretch(self, t_s: float, sensors: list[str], tries: int = 1) -> None:
        """Collect frames of ``sensors`` at cruise speed (``robot_app.cruise_stretch``),
        unless the calibration drove at nearly that speed already."""
        cruise = self.policy.cruise_mps
        if self.cfg.calibration.speed_mps >= CRUISE_SHARE * cruise:
            self._cruise_outcome = (
                f"not needed: the calibration drove at {self.cfg.calibration.speed_mps:.2f} "
                f"m/s, cruise is {cruise:.2f}"
            )
            return
        self.stretch = CruiseStretch(
            sensors, self.cfg.calibration.cruise_frames, cruise, tries=tries
        )
        self._event(
            t_s,
            "calibration",
            f"collecting {self.stretch.needed} frames at cruise speed ({cruise:.2f} m/s) of "
            f"{', '.join(sensors)} for a model of the floor at that speed",
            speed_mps=cruise,
            sensors=list(sensors),
        )

    def _cruise_frame_ok(
        self, frame: Frame, det: Detection, cmd: Command, t: float, speed_mps: float
    ) -> bool:
        """Whether the frame qualifies on its own (``robot_app.cruise_stretch``): driven
        straight at the stretch's speed, nothing blocked or remembered, a plane where the
        floor is, nothing located."""
        sent = self._sent  # what the robot did while the frame was integrated
        if cmd.state != "driving" or self.learning is not None or det.located:
            return False
        if sent.v_mps < CRUISE_SHARE * speed_mps:
            return False
        if abs(sent.omega_radps) > STRAIGHT_RADPS or abs(cmd.omega_radps) > STRAIGHT_RADPS:
            return False
        if any(self.policy.is_blocked(s) for s in self.sensors) or self.policy.map.live(t):
            return False
        return not self._floor_check(frame)

    def _floor_check(self, frame: Frame, *, within_window: bool = False) -> list[str]:
        """``FloorGeometry.check`` of the frame, computed once per frame (the floor step
        asks ``within_window``, the test of a floor to learn; the cruise stretch the
        strict one)."""
        if self._checked is None or self._checked[0] is not frame:
            self._checked = (frame, self.floors[frame.sensor].checks(frame.histograms))
        return self._checked[1][1 if within_window else 0]

    def _fit_cruise(
        self, t_s: float, progress: Callable[[str], None] | None
    ) -> dict[str, SensorDetector]:
        """Fit each sensor a model of its cruise frames alone, check it on the last
        ``CRUISE_VALIDATION`` of them, and where it holds add it to the sensor's models as
        a floor of its own (``robot_app.floor_union``: a frame deviates when neither the
        slow frames' model nor the cruise frames' accepts it; each one's p-value is at
        least uniform on its own frames, so the largest of them is too). One model of both
        would not do: its reference mixes the two, and the slow frames, more varied, then
        rank low among the smoother cruise frames (wood: the slow drive onto a "new
        floor" flagged in most frames)."""
        st, self.stretch = self.stretch, None
        assert st is not None
        names = list(st.frames)
        try:
            new = fit_detectors(
                {s: st.fit_part(s) for s in names},
                kind=self.cfg.detector.kind,
                cfg=self.cfg.detector,
                ranges_m=self.ranges_m,
                progress=progress,
            )
        except ModelError as err:
            self._cruise_outcome = f"not made: {err}"
            self._event(t_s, "calibration", f"kept the models: refitting on cruise frames: {err}")
            self._set_state(t_s, "driving", "kept the models")
            return self.detectors
        speed = f"{st.speed_mps:.2f} m/s"
        refit, kept, why = [], [], []
        for s in names:
            res = validate_detector(
                new[s], st.held_part(s), alarm_frames=self.policy.alarm_frames,
                clear_m=self.cfg.policy.clear_m,
            )
            if res.ok:
                self.detectors[s] = FloorUnion.of(self.detectors[s]).add(new[s])
                self.cruise[s] = list(st.frames[s])
                refit.append(f"{s} {len(st.fit_part(s))}")
            else:
                kept.append(s)
                why.append(f"{s} ({res.why()})")
        msg = f"a model of the floor at {speed} for " + (", ".join(refit) or "none") + " frames"
        if why:
            msg += "; kept the earlier model for " + ", ".join(why)
        self._event(
            t_s, "calibration", msg, refit=len(refit), cruise_frames=st.needed,
            speed_mps=st.speed_mps,
        )
        if refit:
            self._fit_floors()
            self.policy.reset_evidence()
            self._emit_models(t_s)
        if kept and st.tries <= RETRIES:  # once more, on new frames
            self._start_stretch(t_s, kept, st.tries + 1)
        elif kept:
            self._cruise_outcome = (
                f"not made for {', '.join(kept)}: it did not hold on its own last frames "
                f"in {st.tries} stretches"
            )
            self._event(
                t_s, "calibration",
                f"keeping the models of {', '.join(kept)} as they are: they did not hold on "
                f"frames at {speed} in {st.tries} stretches",
            )
        self._set_state(t_s, "driving", "models refitted" if refit else "kept the models")
        return self.detectors

    def _stop_learning(self, t: float, why: str, cmd: Command) -> Command:
        self.learning = None
        self._learn_cooldown_until = t + LEARN_COOLDOWN_S
        self._event(t, "floor", f"not learning the floor: {why}", learned=False)
        return cmd

    def _fit_learned(self, t_s: float, progress) -> dict[str, SensorDetector] | None:
        """Fit a model of the new floor alone on its frames, check it on the last of
        them, and add it to each sensor's floors (``robot_app.floor_union``: the paper's
        "All" model as a union, so no floor's model is widened); if it does not hold,
        keep the old models."""
        lr = self.learning
        self.learning = None
        assert lr is not None
        fit_part = {s: fs[: -LEARN_VALIDATION] for s, fs in lr.frames.items()}
        held = {s: fs[-LEARN_VALIDATION:] for s, fs in lr.frames.items()}
        try:
            new = fit_detectors(
                {s: fit_part[s] for s in self.sensors},
                kind=self.cfg.detector.kind,
                cfg=self.cfg.detector,
                ranges_m=self.ranges_m,
                progress=progress,
            )
        except ModelError as err:
            return self._learn_failed(t_s, f"the new floor's models could not be fitted: {err}")
        bad, ahead = [], []
        for name, d in new.items():
            res = validate_detector(
                d, held[name], alarm_frames=self.policy.alarm_frames,
                clear_m=self.cfg.policy.clear_m,
            )
            if not res.ok:
                bad.append(f"{name}: {res.why()}")
                if why := _located_ahead(d, fit_part[name], held[name]):
                    ahead.append(f"{name}: {why}")
        if ahead:
            # the last frames hold a deviation the new floor's first frames did not:
            # something ahead on it (an object, an edge) that driving on would both
            # absorb into its model and drive into
            return self._learn_failed(
                t_s, "something ahead in the new floor's last frames (" + "; ".join(ahead) + ")"
            )
        if bad and lr.needed + LEARN_VALIDATION <= LEARN_MAX_FRAMES:
            lr.needed += LEARN_VALIDATION
            self.learning = lr
            self._event(
                t_s,
                "floor",
                "the new floor's models do not hold on its last frames ("
                + "; ".join(bad)
                + f"): driving on to refit on {lr.needed - LEARN_VALIDATION} frames",
                extending=True,
                frames=lr.needed,
            )
            self._set_state(t_s, "learning", "more frames of the new floor")
            return None
        if bad:
            return self._learn_failed(t_s, "the new floor's models do not hold: " + "; ".join(bad))
        for s in self.sensors:
            self.learned[s].extend(lr.frames[s])
            self.detectors[s] = FloorUnion.of(self.detectors[s]).add(new[s])
        if self.stretch is not None:  # its frames would straddle two floors
            self.stretch = None
            self._cruise_outcome = "not made: a new floor was learned first"
            self._event(
                t_s, "calibration",
                "no refit on frames at cruise speed: a new floor was learned first",
            )
        self._fit_floors()
        self.policy.reset_evidence()
        self.floors_learned += 1
        n = {s: len(f) for s, f in fit_part.items()}
        self._event(
            t_s,
            "floor",
            f"learned a new floor (number {self.floors_learned}); a model of it fitted on "
            + ", ".join(f"{s} {k}" for s, k in n.items())
            + f" frames, checked on {LEARN_VALIDATION} more",
            learned=True,
            frames=n,
            floors=self.floors_learned + 1,
        )
        self._emit_models(t_s)
        self._set_state(t_s, "driving", "new floor learned")
        return self.detectors

    def _learn_failed(self, t_s: float, why: str) -> None:
        self._learn_cooldown_until = t_s + LEARN_COOLDOWN_S
        self._event(t_s, "floor", f"not learning the floor: {why}", learned=False)
        self._set_state(t_s, "driving", "kept the models")
        return None

    def _ahead(self, sensor: str) -> str:
        """Why the sensor's validation frames are not the fit frames' floor geometry
        (``robot_app.floor_change``: an earlier return, one that ends nearer or is
        missing), '' when every one is: a model too tight for the floor's variety, or a
        floor that changes far ahead, not something the next frames drive into."""
        frames = self.calibrator.frames[sensor]
        floor = self._floor_geometry(sensor, frames[: self.fit_n])
        for f in frames[self.fit_n :]:
            why = floor.hazards(f.histograms)
            if why:
                return f"{sensor}: {why[0]} at {f.t_s:.2f} s"
        return ""

    def _validate(self, t_s: float, detectors: dict[str, SensorDetector]) -> bool:
        """Check each model on its validation stretch; extend the calibration (back to
        ``calibrating``) or refuse it (``fault``) when one fails. True: all passed."""
        v = self.cfg.calibration.validation_frames
        if v <= 0:
            return True
        failed = []
        for name, d in detectors.items():
            held = self.calibrator.frames[name][self.fit_n :]
            res = validate_detector(
                d, held, alarm_frames=self.policy.alarm_frames, clear_m=self.cfg.policy.clear_m
            )
            self._event(
                t_s,
                "validation",
                f"{name}: {'passed' if res.ok else 'failed'}: {res.why()}",
                sensor=name,
                ok=res.ok,
                frames=res.frames,
                flagged=res.flagged,
                allowed=res.allowed,
                log_evidence=res.log_evidence,
                fitted_frames=self.fit_n,
            )
            if not res.ok:
                failed.append(res)
        if not failed:
            return True
        names = ", ".join(r.sensor for r in failed)
        seen = [why for r in failed if r.alarm and (why := self._ahead(r.sensor))]
        if seen:
            # the robot's own test would have stopped it on these frames, and they are not
            # the floor's geometry: something is ahead (an edge, an object) that the next
            # calibration frames would drive toward, so the calibration ends here
            why = "; ".join(seen)
            self.fault(
                t_s,
                f"calibration stopped: a deviation ahead in the validation frames ({why}). "
                "The robot does not drive on toward it; start the calibration where the "
                "floor ahead is clear and of one kind for about a metre",
            )
            return False
        if self.fit_n + v > self.cfg.calibration.max_frames:
            why = "; ".join(f"{r.sensor}: {r.why()}" for r in failed)
            self.fault(
                t_s,
                f"calibration refused: the floor could not be learned with "
                f"{self.fit_n} frames (calibration.max_frames {self.cfg.calibration.max_frames}):"
                f" {why}. Calibrate on a clear, flat stretch of one floor, or raise "
                "calibration.max_frames",
            )
            return False
        self.fit_n += v
        self.calibrator.needed += v
        self._event(
            t_s,
            "calibration",
            f"{names}: the model does not hold on its validation frames; refitting on "
            f"{self.fit_n} frames and checking on {v} more",
            counts=self.calibrator.counts(),
        )
        self._set_state(t_s, "calibrating", f"extending the calibration ({names})")
        self.detectors = {}
        return False

    def fit(
        self, t_s: float, progress: Callable[[str], None] | None = None
    ) -> dict[str, SensorDetector] | None:
        """Fit every sensor's detector (state ``fitting``); a refused sensor is a fault."""
        if self.state != "fitting":
            raise ModelError(f"fit() in state {self.state!r}")
        if self.learning is not None:
            return self._fit_learned(t_s, progress)
        if self.stretch is not None:
            return self._fit_cruise(t_s, progress)
        try:
            detectors = fit_detectors(
                self.fit_frames(),
                kind=self.cfg.detector.kind,
                cfg=self.cfg.detector,
                ranges_m=self.ranges_m,
                progress=progress,
            )
        except ModelError as err:
            self.fault(t_s, f"calibration refused: {err}")
            return None
        if not self._validate(t_s, detectors):
            return None
        self.detectors = detectors
        if self.policy is not None:  # the weave left the robot off the start's heading
            self.policy.start_heading(-self._cal_heading())
        if self.cfg.calibration.cruise_frames and not self.calibrate_only:
            self._start_stretch(t_s, self.sensors)
        elif not self.calibrate_only:
            self._cruise_outcome = "not made: calibration.cruise_frames is 0"
        if self.cfg.policy.learn_new_floors or self.stretch is not None:
            self._fit_floors()
        self._emit_models(t_s)
        # staleness is judged afresh from the first frame after the fit: fitting takes
        # time on the robot, and the frames that piled up meanwhile are dropped
        self.t0_s = None
        self.last_frame_t.clear()
        if self.calibrate_only:
            self._set_state(t_s, "stopped", "calibration done")
        else:
            self._set_state(t_s, "driving", "models fitted")
        return self.detectors

    def _emit_models(self, t_s: float) -> None:
        for name, d in self.detectors.items():
            s = d.summary()
            summary = {k: v for k, v in s.items() if isinstance(v, int | float | str | bool)}
            self.events.append(
                Event(
                    t_s,
                    "model",
                    f"{name}: {s.get('n_components')} components, hash {d.hash}",
                    {"sensor": name, **summary},
                )
            )

    def decision(self, seq: int, frame: Frame, cmd: Command, **extra) -> Decision:
        return Decision(
            t_s=float(frame.t_s),
            seq=seq,
            sensor=frame.sensor,
            command=cmd,
            detections=dict(self.latest),
            **extra,
        )
