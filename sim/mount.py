"""How the sensors' mount moves with the base: pitch, roll and height against the floor.

The base is a rigid body on a soft contact (tyres, a caster, the floor's pile). Three
effects, each an assumption stated here (no measurement of the paper's robot or of a
Create 2 mount was found; ``tests/benchmarks/bench_sim.py --mount`` prints how the
frames change against the amplitudes):

- **acceleration** pitches the base: nose up when speeding up, down when braking, by
  ``pitch_per_accel_deg`` per m/s^2 (default 0.5 deg per m/s^2: a 0.5 m/s^2 start tips a
  sensor 0.25 deg, a few mm of suspension travel over the wheel base). The suspension
  does not follow at once: the pitch (and the roll below) follows the acceleration
  through a first-order lag of ``SUSPENSION_S`` (a body of a few kg on soft tyres rocks at
  about 1 Hz), so a base that reaches each new speed command within a physics step or
  two (commands come at the frame rate) pitches by the mean of its bursts, not by each;
- **turning** rolls it outward by ``roll_per_accel_deg`` per m/s^2 of lateral
  acceleration ``v * omega`` (the same default);
- **floor roughness** rocks it while it drives: pitch, roll and heave are random
  processes (first-order, ``CORRELATION_S`` correlation time) whose standard deviation
  is ``vibration_deg`` (and ``heave_mm``) times the floor's ``ROUGHNESS`` factor times the
  speed over ``REFERENCE_SPEED_MPS`` (at most ``MAX_SPEED_FACTOR``): a robot standing
  still does not rock, so its frames of a static floor vary by shot noise alone.

``MountMotion.step`` advances the base's state by one time step; ``offsets`` turns it
into one sensor's pitch, roll and height changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# roughness of each floor relative to the carpets (hard, flat floors rock less); an
# assumption: the ratio of carpet pile height (~5-10 mm) to tile/wood joints (~1-2 mm)
# sets carpets as 1, hard floors as 0.4
ROUGHNESS = {
    "solid_carpet": 1.0,
    "patterned_carpet": 1.0,
    "tile": 0.4,
    "wood": 0.4,
    "white_paper": 0.4,
}
DEFAULT_ROUGHNESS = 0.4
REFERENCE_SPEED_MPS = 0.2
MAX_SPEED_FACTOR = 2.5
CORRELATION_S = 0.08
SUSPENSION_S = 0.15  # the lag of the pitch and roll behind the acceleration (an assumption)


@dataclass(frozen=True)
class BaseTilt:
    """The base's pitch (nose down +), roll (left side down +), both radians, and heave
    (up +, metres) at one instant."""

    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    heave_m: float = 0.0


class MountMotion:
    """The base's tilt over time. ``spec``: a ``RobotSpec`` (its ``vibration_deg``,
    ``heave_mm``, ``pitch_per_accel_deg``, ``roll_per_accel_deg``); ``rng``: the
    simulator's one generator."""

    def __init__(self, spec, rng: np.random.Generator) -> None:
        self.spec = spec
        self.rng = rng
        self._noise = np.zeros(3)  # pitch, roll (rad), heave (m), unit-free state
        self._accel = np.zeros(2)  # forward and lateral acceleration, lagged (m/s^2)

    def step(
        self, dt_s: float, v_mps: float, accel_mps2: float, omega_radps: float, material: str | None
    ) -> BaseTilt:
        s = self.spec
        rough = ROUGHNESS.get(material, DEFAULT_ROUGHNESS) if material is not None else 0.0
        speed = min(abs(v_mps) / REFERENCE_SPEED_MPS, MAX_SPEED_FACTOR)
        rho = math.exp(-dt_s / CORRELATION_S)
        self._noise = rho * self._noise + math.sqrt(1.0 - rho * rho) * self.rng.standard_normal(3)
        sd = (
            rough
            * speed
            * np.array(
                [math.radians(s.vibration_deg), math.radians(s.vibration_deg), s.heave_mm / 1000]
            )
        )
        rocking = sd * self._noise
        lag = 1.0 - math.exp(-dt_s / SUSPENSION_S)
        self._accel += lag * (np.array([accel_mps2, v_mps * omega_radps]) - self._accel)
        k_p, k_r = math.radians(s.pitch_per_accel_deg), math.radians(s.roll_per_accel_deg)
        return BaseTilt(
            pitch_rad=-k_p * float(self._accel[0]) + rocking[0],  # speeding up: nose up
            roll_rad=-k_r * float(self._accel[1]) + rocking[1],  # a left turn rolls it right
            heave_m=rocking[2],
        )


def offsets(tilt: BaseTilt, mount) -> tuple[float, float, float]:
    """A sensor's (pitch down, roll, height) changes, radians and metres, for the base's
    ``tilt``: its share of the base's pitch and roll by the direction it looks in, and
    the height its position on the base moves by."""
    psi = math.radians(mount.yaw_deg)
    c, s = math.cos(psi), math.sin(psi)
    px, py, _ = mount.position
    dpitch = tilt.pitch_rad * c + tilt.roll_rad * s
    droll = tilt.roll_rad * c - tilt.pitch_rad * s
    dz = tilt.heave_m - px * tilt.pitch_rad - py * tilt.roll_rad
    return dpitch, droll, dz
