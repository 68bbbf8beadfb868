"""Solids: one ``Part`` is a box, cylinder, sphere, capsule or triangle mesh with a material.

Parts are what the world is made of; ``sim.world_scene`` turns them into the ray caster's
primitives and ``sim.space`` into pymunk footprints. Every number is in metres (angles in
radians) in world coordinates, z up from the floor the robot stands on (z = 0).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Part:
    """One solid. ``values`` by ``kind``:

    - ``box``: ``(cx, cy, yaw_rad, half_length, half_width, z0, z1)``
    - ``cylinder``: ``(cx, cy, radius, z0, z1)``
    - ``sphere``: ``(cx, cy, cz, radius)``
    - ``capsule``: ``((ax, ay, az), (bx, by, bz), radius)``
    - ``mesh``: ``(z0, z1)``, the triangles ``(m, 3, 3)`` float64 in ``triangles``
    """

    kind: str
    values: tuple
    material: str
    triangles: np.ndarray | None = field(default=None, compare=False, repr=False)

    def top_m(self) -> float:
        v = self.values
        if self.kind == "box":
            return v[6]
        if self.kind == "cylinder":
            return v[4]
        if self.kind == "sphere":
            return v[2] + v[3]
        if self.kind == "mesh":
            return v[1]
        return max(v[0][2], v[1][2]) + v[2]

    def bottom_m(self) -> float:
        v = self.values
        if self.kind == "box":
            return v[5]
        if self.kind == "cylinder":
            return v[3]
        if self.kind == "sphere":
            return v[2] - v[3]
        if self.kind == "mesh":
            return v[0]
        return min(v[0][2], v[1][2]) - v[2]


def box(x, y, yaw_deg, length, width, z0, z1, material) -> Part:
    """A box ``length`` along its yaw, ``width`` across, from ``z0`` up to ``z1``."""
    return Part("box", (x, y, math.radians(yaw_deg), length / 2, width / 2, z0, z1), material)


def cable(points, radius, material) -> list[Part]:
    """A cable lying on the floor along ``points`` ([x, y] each): one capsule per segment."""
    return [
        Part("capsule", ((a[0], a[1], radius), (b[0], b[1], radius), radius), material)
        for a, b in itertools.pairwise(points)
    ]


def mesh(triangles: np.ndarray, material: str) -> Part:
    """A triangle mesh ``(m, 3, 3)`` already in world coordinates."""
    z = triangles[:, :, 2]
    return Part("mesh", (float(z.min()), float(z.max())), material, triangles)
