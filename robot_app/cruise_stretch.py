"""The cruise stretch: frames of the calibrated floor driven at cruise speed, for a refit.

Calibration drives at ``calibration.speed_mps`` (0.05 m/s), but the robot drives at
``cruise_mps`` (0.2 m/s). A frame integrates the floor over the sensor's path during it
(230 ms: 1.2 cm at the calibration speed, 4.6 cm at cruise), so a textured floor looks
smoother at cruise, and a model of the slow frames can call the smoother ones unusual.
In the simulator, calibrated at 0.05 m/s, one sensor of three flagged 8-18 % of its
cruise frames at a target of 5 % on wood and patterned carpet (and 1-4 % when the robot
drove at 0.05 or 0.1 m/s): the false stops of the open-floor benchmark came from such a
sensor.

So after calibrating, the robot drives on at cruise speed (detecting, with the slow
models), keeps ``calibration.cruise_frames`` frames per sensor taken at cruise speed on
the same floor, stops, fits each sensor a model of these frames alone, checks it on the
last ``CRUISE_VALIDATION`` of them, and where it holds adds it to the sensor's models as
a floor of its own (``robot_app.floor_union``: a frame deviates when no model accepts
it; ``robot_app.core``). Where the check fails the stretch is driven once more. A frame
is kept only where nothing else can be in it:

- the robot was driving straight at (nearly) cruise speed;
- no sensor was blocked and the local map held nothing (nothing remembered nearby);
- the frame is a plane where the floor is (``robot_app.floor_change``: no earlier
  return, none missing, none nearer or farther) and no zone was located as an object
  or a missing return;
- and so were the ``NEIGHBOURS`` frames of that sensor before and after it (something
  that enters the view may look like the floor in its first frame).

A frame may deviate under the slow model and still be kept: that is what the new model
is for (the floor as cruise frames see it). A floor learned on the way
(``policy.learn_new_floors``) ends the stretch, and a learned floor gets no model at
cruise speed: frames collected across two floors the robot knows would pass these
checks, and a model fitted across a boundary is too wide (it hid a bottle cap). Pure
bookkeeping: the core decides and fits.
"""

from __future__ import annotations

from collections import deque

from drivers.tmf8820.frame import Frame

CRUISE_VALIDATION = 10  # the last of a sensor's cruise frames check its refitted model
NEIGHBOURS = 2  # frames of the same sensor either side of a kept one that must qualify
CRUISE_SHARE = 0.8  # of the cruise speed: slower frames do not count
RETRIES = 1  # a stretch whose refit fails its check is driven once more
STRAIGHT_RADPS = 0.05  # turning faster than this: not straight


class CruiseStretch:
    """Collects up to ``needed`` qualifying frames per sensor (see the module docstring).

    ``speed_mps``: the cruise speed (frames count when taken at ``CRUISE_SHARE`` of it).
    ``offer(frame, ok)`` takes every frame of a sensor in order with whether it qualifies
    on its own; a frame is kept once its ``NEIGHBOURS`` later frames are known and all of
    ``2 * NEIGHBOURS + 1`` qualify.
    """

    def __init__(
        self, sensors: list[str], needed: int, speed_mps: float, tries: int = 1
    ) -> None:
        if needed <= CRUISE_VALIDATION:
            raise ValueError(f"needed must exceed {CRUISE_VALIDATION}, got {needed}")
        self.needed = int(needed)
        self.speed_mps = float(speed_mps)
        self.tries = int(tries)  # which stretch this is for these sensors (1: the first)
        self.frames: dict[str, list[Frame]] = {s: [] for s in sensors}
        self._recent: dict[str, deque[tuple[Frame, bool]]] = {
            s: deque(maxlen=2 * NEIGHBOURS + 1) for s in sensors
        }

    def offer(self, frame: Frame, ok: bool) -> None:
        name = frame.sensor
        if name not in self.frames or len(self.frames[name]) >= self.needed:
            return
        recent = self._recent[name]
        recent.append((frame, bool(ok)))
        if len(recent) == recent.maxlen and all(q for _, q in recent):
            self.frames[name].append(recent[NEIGHBOURS][0])

    def ready(self) -> bool:
        return all(len(f) >= self.needed for f in self.frames.values())

    def fit_part(self, name: str) -> list[Frame]:
        return self.frames[name][:-CRUISE_VALIDATION]

    def held_part(self, name: str) -> list[Frame]:
        return self.frames[name][-CRUISE_VALIDATION:]
