"""``SimEnv``: the simulator behind Gymnasium's ``reset``/``step`` contract."""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from drivers.errors import SimError
from sim.emulator import Pose, TMF8820Emulator, rotation_ypr
from sim.incidents import Incident, footprint_incident, ground_incident
from sim.mount import BaseTilt, MountMotion
from sim.mount import offsets as mount_offsets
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

    A frame integrates the sensor's motion: it is rendered from the sensor's poses at
    ``instants`` instants of the last ``integration_s`` (``sensor_path``; default the
    world file's ``frame:``, 0.23 s, the paper's integration at 4 Hz, and 5), the rays
    shared among them; the mount rocks and tips with the base (``sim.mount``).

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
        integration_s: float | None = None,
        instants: int | None = None,
    ) -> None:
        # the world file's ``frame: {integration_s, instants}`` unless given here
        integration_s = world.frame_integration_s if integration_s is None else integration_s
        instants = world.frame_instants if instants is None else instants
        if not dt_s > 0 or not sensor_rate_hz > 0:
            raise SimError("dt_s and sensor_rate_hz must be > 0")
        if not integration_s >= 0 or instants < 1:
            raise SimError("integration_s must be >= 0 and instants >= 1")
        self.integration_s = integration_s
        self.instants = instants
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
        self.mount = MountMotion(spec, self.rng)
        self.tilt = BaseTilt()
        self._regions = [r.material for r in self.world.regions]
        # (t_s, x, y, yaw, pitch, roll, heave) of the recent steps: the frames' paths
        self._history: deque = deque(maxlen=max(4, math.ceil(self.integration_s / self.dt_s) + 3))
        self._remember()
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
        """The sensor's pose now; ``jitter``: with the mount's tilt (``sim.mount``)."""
        s = self.robot.state
        return self._pose(mount, s.x_m, s.y_m, s.yaw_rad, self.tilt if jitter else None)

    def sensor_path(self, mount: SensorMount) -> list[Pose]:
        """The sensor's poses at ``instants`` equally spaced instants of the frame that
        ends now (its ``integration_s``), from the robot's recent steps (linear between
        them); the frame integrates over them (``TMF8820Emulator.render``)."""
        if self.instants == 1 or self.integration_s == 0:
            return [self.sensor_pose(mount)]
        h = np.array(self._history)  # (k, 7)
        times = self.t_s - self.integration_s * (
            1.0 - (np.arange(self.instants) + 0.5) / self.instants
        )
        cols = [np.interp(times, h[:, 0], h[:, j]) for j in range(1, 7)]
        return [
            self._pose(mount, x, y, yaw, BaseTilt(p, r, z))
            for x, y, yaw, p, r, z in zip(*cols, strict=True)
        ]

    def _pose(
        self, mount: SensorMount, x: float, y: float, yaw_rad: float, tilt: BaseTilt | None
    ) -> Pose:
        c, sn = math.cos(yaw_rad), math.sin(yaw_rad)
        px, py, pz = mount.position
        dpitch, droll, dz = (0.0, 0.0, 0.0) if tilt is None else mount_offsets(tilt, mount)
        pos = np.array([x + c * px - sn * py, y + sn * px + c * py, pz + dz])
        yaw = yaw_rad + math.radians(mount.yaw_deg)
        pitch = math.radians(mount.pitch_deg) + dpitch
        roll = math.radians(mount.roll_deg) + droll
        return Pose(pos, rotation_ypr(yaw, pitch, roll))

    def _remember(self) -> None:
        s, t = self.robot.state, self.tilt
        self._history.append(
            (self.t_s, s.x_m, s.y_m, s.yaw_rad, t.pitch_rad, t.roll_rad, t.heave_m)
        )

    def step(self, command: tuple[float, float]) -> tuple[dict, float, bool, bool, dict]:
        if self._over is not None:
            raise SimError(f"episode is over ({self._over}); call reset()")
        v, omega = (float(c) for c in command)
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise SimError(f"command must be finite, got {command!r}")
        v_before = self.robot.state.v_mps
        self.robot.step(v, omega, self.dt_s)
        self.t_s += self.dt_s
        s = self.robot.state
        under = self.scene.top_region(np.array([[s.x_m, s.y_m]]))[0]
        material = self._regions[under] if 0 <= under < len(self._regions) else None
        accel = (s.v_mps - v_before) / self.dt_s
        self.tilt = self.mount.step(self.dt_s, s.v_mps, accel, s.omega_radps, material)
        self._remember()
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
            [self.sensor_path(m) for m in mounts], names=[m.name for m in mounts], t_s=self.t_s
        )
        self._next_frame[due] += self.period_s
        return {f.sensor: f for f in frames}

    def _incident(self) -> Incident | None:
        hit = footprint_incident(self.robot.hits(), self._owners, self._order)
        if hit is not None:
            return hit
        s = self.robot.state
        return ground_incident(self.world, self.scene, s.x_m, s.y_m, s.yaw_rad)
