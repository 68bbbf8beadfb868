"""A differential-drive robot in the pymunk space.

The body is kinematic: it moves by the velocity it is given and passes through static
shapes, so contact is found with a shape query after every step (library-notes.md).
Commands are limited to the robot's speed, turn rate and acceleration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pymunk

from sim.space import OBSTACLE_CATEGORY, ROBOT_CATEGORY
from sim.world_model import RobotSpec


@dataclass(frozen=True)
class RobotState:
    x_m: float
    y_m: float
    yaw_rad: float
    v_mps: float
    omega_radps: float


class Robot:
    """The robot's body in a pymunk ``space``: ``place``, ``step(v, omega, dt)``, and what
    its footprint touches (``hits``, ``contacts``)."""

    def __init__(self, spec: RobotSpec, space: pymunk.Space) -> None:
        self.spec = spec
        self.space = space
        self.body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.shape = pymunk.Circle(self.body, spec.radius_m)
        self.shape.filter = pymunk.ShapeFilter(categories=ROBOT_CATEGORY, mask=OBSTACLE_CATEGORY)
        space.add(self.body, self.shape)
        self.v = 0.0
        self.omega = 0.0
        self.place(*spec.start)

    def place(self, x: float, y: float, yaw_deg: float) -> None:
        self.body.position = (x, y)
        self.body.angle = math.radians(yaw_deg)
        self.body.velocity = (0.0, 0.0)
        self.body.angular_velocity = 0.0
        self.v = self.omega = 0.0
        self.space.reindex_shapes_for_body(self.body)

    def step(self, v_cmd: float, omega_cmd: float, dt: float) -> None:
        s = self.spec
        v_cmd = max(-s.max_speed_mps, min(s.max_speed_mps, v_cmd))
        omega_cmd = max(-s.max_omega_radps, min(s.max_omega_radps, omega_cmd))
        dv = s.max_accel_mps2 * dt
        self.v += max(-dv, min(dv, v_cmd - self.v))
        # angular acceleration: the wheels' limit, a = accel / (wheel_base / 2)
        dw = dv / (0.5 * s.wheel_base_m)
        self.omega += max(-dw, min(dw, omega_cmd - self.omega))
        yaw = self.body.angle + 0.5 * self.omega * dt  # midpoint heading
        self.body.velocity = (self.v * math.cos(yaw), self.v * math.sin(yaw))
        self.body.angular_velocity = self.omega
        self.space.step(dt)

    def hits(self) -> list[pymunk.ShapeQueryInfo]:
        """Every static shape the footprint overlaps, with the contact points."""
        return [q for q in self.space.shape_query(self.shape) if q.shape is not None]

    def contacts(self) -> list[pymunk.Shape]:
        return [q.shape for q in self.hits()]

    @property
    def state(self) -> RobotState:
        x, y = self.body.position
        return RobotState(float(x), float(y), float(self.body.angle), self.v, self.omega)
