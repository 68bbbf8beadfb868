"""The loop's pure core: frames (and sensor up/down notices) in, decisions out.

No threads, no clock, no I/O: time is the frames' ``t_s``. The runner feeds it on the
robot, in simulation and in replay, so ``replay --check`` is a comparison of two lists.

States: ``calibrating`` -> ``fitting`` -> ``driving`` <-> ``avoiding``, ``stopped`` (a
sensor is stale or disconnected: the robot waits until every sensor is fresh again), and
``fault`` (final). Every change of state is an ``Event``.

Safety rules that live here (so they replay exactly): a sensor without a frame for
``sensor_timeout_s`` (judged at each frame, and at ``tick`` when no frame comes), or one
reported down, stops the robot until all sensors are fresh; during calibration the robot
drives straight at the calibration speed and stops to fit.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

from drivers.errors import ModelError
from drivers.tmf8820.frame import Frame
from robot_app.calibration import Calibrator, fit_detectors
from robot_app.config import AppConfig
from robot_app.policy import Policy
from robot_app.records import Command, Decision, Detection, Event
from robot_app.sensor_models import SensorDetector

log = logging.getLogger(__name__)

STOP = (0.0, 0.0)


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
        self.calibrator = Calibrator(
            self.sensors, cfg.calibration.frames, cfg.calibration.time_limit_s
        )
        self.fault_reason: str | None = None
        # the robot's pose for the policy's local map, called at each frame: the true pose
        # in simulation (and in its replay, the recorded one); None: the policy integrates
        # its own commands
        self.pose_fn: Callable[[], tuple[float, float, float] | None] | None = None
        if detectors is not None:
            self.detectors = dict(detectors)
            self.state = "driving"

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
            return Command(0.0, 0.0, "stopped", self._stale_reason(stale))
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
        """Process one frame; returns its sequence number and the command for now."""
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
        cmd = self.policy.step(det, self.pose_fn() if self.pose_fn is not None else None)
        stale = self._stale(t)
        if stale:
            self._hold(t, stale)
            return seq, Command(0.0, 0.0, "stopped", self._stale_reason(stale))
        was_stopped = self.state == "stopped"
        self._set_state(t, cmd.state, "every sensor is fresh again" if was_stopped else cmd.reason)
        return seq, cmd

    def _current_command(self, t: float) -> Command:
        if self.state == "calibrating":
            return Command(self.cfg.calibration.speed_mps, 0.0, "calibrating", "collecting frames")
        return Command(0.0, 0.0, self.state, "no change")

    def _calibrating(self, frame: Frame, t: float) -> Command:
        cal = self.calibrator
        before = cal.counts()[frame.sensor]
        cal.add(frame)
        n = cal.counts()[frame.sensor]
        if n != before and (n % 10 == 0 or n == cal.needed):
            self._event(
                t, "calibration", f"{frame.sensor}: {n}/{cal.needed} frames", counts=cal.counts()
            )
        if cal.done:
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
            self.cfg.calibration.speed_mps,
            0.0,
            "calibrating",
            f"collecting frames ({cal.shortfall()})",
        )

    def calibration_frames(self) -> dict[str, list[Frame]]:
        """This floor's frames, plus any earlier floors' (``calibrate --append``)."""
        return {s: list(self.extra.get(s, [])) + self.calibrator.frames[s] for s in self.sensors}

    def fit(
        self, t_s: float, progress: Callable[[str], None] | None = None
    ) -> dict[str, SensorDetector] | None:
        """Fit every sensor's detector (state ``fitting``); a refused sensor is a fault."""
        if self.state != "fitting":
            raise ModelError(f"fit() in state {self.state!r}")
        try:
            self.detectors = fit_detectors(
                self.calibration_frames(),
                kind=self.cfg.detector.kind,
                cfg=self.cfg.detector,
                ranges_m=self.ranges_m,
                progress=progress,
            )
        except ModelError as err:
            self.fault(t_s, f"calibration refused: {err}")
            return None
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
        # staleness is judged afresh from the first frame after the fit: fitting takes
        # time on the robot, and the frames that piled up meanwhile are dropped
        self.t0_s = None
        self.last_frame_t.clear()
        if self.calibrate_only:
            self._set_state(t_s, "stopped", "calibration done")
        else:
            self._set_state(t_s, "driving", "models fitted")
        return self.detectors

    def decision(self, seq: int, frame: Frame, cmd: Command, **extra) -> Decision:
        return Decision(
            t_s=float(frame.t_s),
            seq=seq,
            sensor=frame.sensor,
            command=cmd,
            detections=dict(self.latest),
            **extra,
        )
