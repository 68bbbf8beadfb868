"""``SimEnv``: the simulator behind Gymnasium's ``reset``/``step`` contract."""

from __future__ import annotations

import math

import numpy as np

from drivers.errors import SimError
from sim.emulator import Pose, TMF8820Emulator, rotation_ypr
from sim.incidents import Incident, footprint_incident, ground_incident
from sim.robot import Robot
from sim.space import build_space
from sim.world_model import SensorMount, World


class SimEnv:
    """A world, a differential-drive robot and its TMF8820s, stepped in fixed time steps.

    Follows Gymnasium's ``Env`` API (without depending on it):

    - ``reset(seed=None, options=None) -> (observation, info)`` puts the robot back at the
      world's start; a given ``seed`` reseeds the one ``numpy.random.Generator`` that
      drives sensor noise, timing jitter and vibration.
    - ``step((v_mps, omega_radps)) -> (observation, reward, terminated, truncated, info)``
      advances ``dt_s``. ``reward`` is always ``0.0``: this is a simulator for testing an
      avoidance policy, not a learning task. ``terminated`` is an incident (a fall or a
      collision, ``sim.incidents``), after which ``step`` raises ``SimError`` until
      ``reset``; ``truncated`` is ``t_s >= max_time_s`` (stepping on is allowed).

    How it differs from a Gymnasium ``Env``: there are no ``observation_space`` and
    ``action_space`` objects; the observation is a dict, sensor name -> the ``Frame`` each
    sensor completed during the step (sensors run at ``sensor_rate_hz``, phased evenly, so
    most steps deliver none or one); the action is a ``(v_mps, omega_radps)`` pair, limited
    by the robot's speed and acceleration.

    ``info``: ``t_s``, ``pose`` ``(x_m, y_m, yaw_rad)``, ``v_mps``, ``omega_radps``,
    ``incident`` (None, or on termination the dict of ``Incident.to_dict()``: ``kind``
    ``"collision"``/``"fall"``, ``type``, ``height_m``, ``position`` ``[x, y]``, ``name``,
    ``contact``) and ``reason`` (the incident in words, or None).

    Same seed and same commands give the same frames (tested).
    """

    def __init__(
        self,
        world: World,
        *,
        rays_per_zone: int = 256,
        sensor_rate_hz: float = 4.0,
        dt_s: float = 0.05,
        max_time_s: float = 120.0,
        seed: int = 0,
    ) -> None:
        if not dt_s > 0 or not sensor_rate_hz > 0:
            raise SimError("dt_s and sensor_rate_hz must be > 0")
        self.world = world
        self.rays_per_zone = rays_per_zone
        self.period_s = 1.0 / sensor_rate_hz
        self.dt_s = dt_s
        self.max_time_s = max_time_s
        self._seed = seed
        self.scene = world.scene()
        self._order = {id(ob): i for i, ob in enumerate(world.obstacles)}
        self.reset(seed=seed)

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._seed = seed
        self.rng = np.random.default_rng(self._seed)
        self.emulator = TMF8820Emulator(
            self.scene,
            rays_per_zone=self.rays_per_zone,
            ambient=self.world.ambient,
            seed=self.world.seed,
        )
        self.emulator.rng = self.rng  # one generator for noise, jitter and vibration
        spec = self.world.robot
        self.space, self._owners = build_space(
            self.world.obstacles, spec.clearance_m, spec.height_m
        )
        self.robot = Robot(spec, self.space)
        self.t_s = 0.0
        n = len(self.world.sensors)
        self._next_frame = np.array([self.period_s * (k + 1) / n for k in range(n)])
        self.incident: Incident | None = None
        self._over: str | None = None
        return {}, self.info()

    @property
    def done_reason(self) -> str | None:
        return None if self.incident is None else self.incident.describe()

    def info(self) -> dict:
        s = self.robot.state
        return {
            "t_s": self.t_s,
            "pose": (s.x_m, s.y_m, s.yaw_rad),
            "v_mps": s.v_mps,
            "omega_radps": s.omega_radps,
            "incident": None if self.incident is None else self.incident.to_dict(),
            "reason": self.done_reason,
        }

    def sensor_pose(self, mount: SensorMount, jitter: bool = True) -> Pose:
        s = self.robot.state
        c, sn = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
        px, py, pz = mount.position
        pos = np.array([s.x_m + c * px - sn * py, s.y_m + sn * px + c * py, pz])
        yaw = s.yaw_rad + math.radians(mount.yaw_deg)
        pitch, roll = math.radians(mount.pitch_deg), math.radians(mount.roll_deg)
        vib = math.radians(self.world.robot.vibration_deg)
        if jitter and vib > 0:
            dy, dp, dr = self.rng.normal(0.0, vib, 3)
            yaw, pitch, roll = yaw + dy, pitch + dp, roll + dr
        return Pose(pos, rotation_ypr(yaw, pitch, roll))

    def step(self, command: tuple[float, float]) -> tuple[dict, float, bool, bool, dict]:
        if self._over is not None:
            raise SimError(f"episode is over ({self._over}); call reset()")
        v, omega = (float(c) for c in command)
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise SimError(f"command must be finite, got {command!r}")
        self.robot.step(v, omega, self.dt_s)
        self.t_s += self.dt_s
        obs = self._frames()
        self.incident = self._incident()
        terminated = self.incident is not None
        truncated = not terminated and self.t_s >= self.max_time_s
        if terminated:
            self._over = self.incident.describe()
        return obs, 0.0, terminated, truncated, self.info()

    def _frames(self) -> dict:
        due = np.flatnonzero(self._next_frame <= self.t_s + 1e-9)
        if due.size == 0:
            return {}
        mounts = [self.world.sensors[i] for i in due]
        frames = self.emulator.render(
            [self.sensor_pose(m) for m in mounts], names=[m.name for m in mounts], t_s=self.t_s
        )
        self._next_frame[due] += self.period_s
        return {f.sensor: f for f in frames}

    def _incident(self) -> Incident | None:
        hit = footprint_incident(self.robot.hits(), self._owners, self._order)
        if hit is not None:
            return hit
        s = self.robot.state
        return ground_incident(self.world, self.scene, s.x_m, s.y_m, s.yaw_rad)
