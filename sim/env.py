"""``SimEnv``: the simulator behind a small, stable, Gymnasium-style interface.

``reset(seed=...) -> (observations, info)``; ``step((v_mps, omega_radps)) ->
(observations, terminated, truncated, info)``. Observations map sensor names to the
``Frame`` each sensor completed during the step (sensors run at their own rate and
phase, so most steps deliver none or one). ``terminated`` is a collision (the footprint
touches an obstacle) or a fall (the centre leaves the surface, or drops into a divot
deeper than the clearance), with ``info["reason"]``; ``truncated`` is the time limit.
One seeded ``numpy.random.Generator`` drives everything: same seed and commands, same
frames.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.errors import SimError
from sim.emulator import Pose, TMF8820Emulator, rotation_ypr
from sim.robot import Robot
from sim.world import SensorMount, World


class SimEnv:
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
        self.reset(seed=seed)

    def reset(self, seed: int | None = None) -> tuple[dict, dict]:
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
        self.space, self._names = self.world.space()
        self.robot = Robot(self.world.robot, self.space)
        self.t_s = 0.0
        n = len(self.world.sensors)
        self._next_frame = np.array([self.period_s * (k + 1) / n for k in range(n)])
        self.done_reason: str | None = None
        return {}, self.info()

    def info(self) -> dict:
        s = self.robot.state
        return {
            "t_s": self.t_s,
            "pose": (s.x_m, s.y_m, s.yaw_rad),
            "v_mps": s.v_mps,
            "omega_radps": s.omega_radps,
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

    def step(self, command: tuple[float, float]) -> tuple[dict, bool, bool, dict]:
        if self.done_reason is not None:
            raise SimError(f"episode is over ({self.done_reason}); call reset()")
        v, omega = (float(c) for c in command)
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise SimError(f"command must be finite, got {command!r}")
        self.robot.step(v, omega, self.dt_s)
        self.t_s += self.dt_s
        obs = self._frames()
        terminated = self._check_end()
        truncated = not terminated and self.t_s >= self.max_time_s
        return obs, terminated, truncated, self.info()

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

    def _check_end(self) -> bool:
        hit = self.robot.contacts()
        if hit:
            self.done_reason = f"collision with {self._names.get(hit[0], 'an obstacle')}"
            return True
        s = self.robot.state
        z = self.scene.surface_z(np.array([[s.x_m, s.y_m]]))[0]
        if not np.isfinite(z):
            self.done_reason = "fall: off the edge of the surface"
            return True
        if z < -self.world.robot.clearance_m:
            self.done_reason = f"fall: into a drop {-z * 100:.1f} cm deep"
            return True
        return False
