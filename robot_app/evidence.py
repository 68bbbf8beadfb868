"""When a sensor is blocked: evidence accumulated over frames, at a false-stop budget.

Pure: p-values in, ``blocked`` out; no clock, no I/O.

The user states a budget, ``policy.false_stops_per_hour`` (default 1) for the whole
robot. With ``S`` sensors at ``f`` frames a second, each sensor may raise a false alarm
once in ``A = S * f * 3600 / budget`` frames on a clear floor (43,200 at 1 an hour, three
sensors, 4 Hz). The rule that meets it:

1. Each frame's planar p-value ``p`` (the detector's conformal p-value, with its lower
   tail modelled below ``1/(n+1)``: ``robot_app.detection.tail``) becomes an e-value by
   the mixture of power calibrators, ``e(p) = (1 - p + p ln p) / (p ln^2 p)`` (Vovk &
   Wang 2021): ``E[e(p)] <= 1`` whenever ``p`` is at least uniform. ``e`` is 0.64 at
   ``p = 0.5``, 4.5 at 0.01, 5,200 at 1e-6: a clear frame lowers the evidence, a
   deviating one raises it by as much as its p-value says.
2. The evidence is the Shiryaev-Roberts statistic ``R_t = (1 + R_{t-1}) e_t``; the
   sensor is blocked when ``R_t >= A``. ``R_t - t`` is a supermartingale under the
   assumption below, so the mean number of frames to a false alarm is at least ``A``
   (optional stopping; the statistic of conformal change detection, Vovk et al. 2021,
   "Retrain or not retrain: conformal test martingales for change-point detection").
   One frame far beyond the floor (an object in view: ``p`` of 1e-8 and less) blocks at
   once; a faint one blocks after a few frames in a row; a single odd frame never does.
3. A blocked sensor is released after ``clear_m`` frames in a row whose p-value is above
   ``release_p`` (not deviating at the detector's per-frame level), and its evidence
   starts again from zero.

Assumption under which the budget holds: on a clear floor of the calibrated kind, the
p-values of successive frames are independent of the past and at least uniform given
the fitted model. Exchangeable frames make conformal p-values uniform marginally; the
frames of one drive are correlated (neighbouring patches of floor), which this ignores:
the calibration's validation stretch (``robot_app.calibration``) checks the flag rate on
frames the model never saw, and the benchmark measures the achieved rate on drives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SECONDS_PER_HOUR = 3600.0
DESIGN_P = 1e-6  # the p-value of a frame with an object in range, for the stopping distance


def log_e_value(log_p: float) -> float:
    """``log e(p)`` of the mixture power calibrator, from ``log p`` (stable for tiny p)."""
    lp = min(float(log_p), 0.0)
    if not math.isfinite(lp):
        return math.inf if lp < 0 else -math.log(2.0)
    if lp > -1e-6:  # p -> 1: e -> 1/2
        return -math.log(2.0)
    p = math.exp(lp)
    num = 1.0 - p + p * lp
    return math.log(num) - lp - 2.0 * math.log(-lp)


def alarm_frames(budget_per_hour: float, n_sensors: int, frame_period_s: float) -> float:
    """``A``: the mean number of a sensor's frames between false alarms the budget allows."""
    if not (budget_per_hour > 0 and n_sensors > 0 and frame_period_s > 0):
        raise ValueError("the budget, the sensor count and the frame period must be positive")
    return n_sensors * SECONDS_PER_HOUR / (frame_period_s * budget_per_hour)


def frames_to_block(threshold: float, log_p: float = math.log(DESIGN_P)) -> int:
    """Frames in a row at p-value ``exp(log_p)`` that block a sensor from no evidence."""
    le = log_e_value(log_p)
    if le <= 0:
        raise ValueError("frames at that p-value never block")
    log_r, k = -math.inf, 0
    while log_r < math.log(threshold):
        log_r = float(np.logaddexp(0.0, log_r)) + le
        k += 1
    return k


@dataclass
class SequentialBlocker:
    """One sensor's evidence; ``update`` takes each frame's log p-value."""

    threshold: float  # A
    clear_m: int = 3
    release_p: float = 0.05
    log_r: float = -math.inf  # log R_t
    blocked: bool = False
    clear_run: int = 0

    def update_log_p(self, log_p: float) -> bool:
        """Add one frame; returns whether the sensor is blocked after it."""
        if not math.isfinite(log_p) and log_p > 0:
            raise ValueError(f"log p-value must be <= 0, got {log_p}")
        if self.blocked:
            self.clear_run = self.clear_run + 1 if log_p > math.log(self.release_p) else 0
            if self.clear_run >= self.clear_m:
                self.blocked, self.clear_run, self.log_r = False, 0, -math.inf
            return self.blocked
        self.log_r = float(np.logaddexp(0.0, self.log_r)) + log_e_value(log_p)
        if self.log_r >= math.log(self.threshold):
            self.blocked, self.clear_run = True, 0
        return self.blocked

    @property
    def evidence(self) -> float:
        """``log R_t / log A``: 0 with no evidence, 1 at the threshold (for views and logs)."""
        if not math.isfinite(self.log_r):
            return 0.0
        return max(self.log_r, 0.0) / math.log(self.threshold)
