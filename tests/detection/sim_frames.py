"""Simulated TMF8820 frames of a floor, clear or with one of the paper's objects ahead.

Uses only the simulator's public API (``sim.world.load_world_dict``, ``World.scene()``,
``World.sensors``, ``sim.emulator.TMF8820Emulator(...).render`` and its ``Pose``); the
sensor's rotation is built here (x forward, y left, z up; yaw, then pitch down, then roll). Each frame is a new place on the floor, with its own emulator seed (so
its own texture draw and noise) and a small pitch jitter like the robot's vibration.
"""

from __future__ import annotations

import math

import numpy as np

from sim.emulator import Pose, TMF8820Emulator
from sim.world import load_world_dict

VIBRATION_RAD = math.radians(0.3)


def rotation_ypr(yaw: float, pitch_down: float, roll: float = 0.0) -> np.ndarray:
    """Columns: the sensor's forward, left and up axes in world coordinates."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch_down), math.sin(pitch_down)
    cr, sr = math.cos(roll), math.sin(roll)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])  # +pitch tips x down
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def floor_frames(
    n: int,
    seed: int,
    *,
    kind: str | None = None,
    material: str = "solid_carpet",
    sensor: str = "centre",
    rays_per_zone: int = 64,
    ahead_m: tuple[float, float] = (0.25, 0.6),
    distances: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Histograms ``(n, 9, 128)`` uint32 of the ``sensor`` on ``material``.

    With ``kind``, the object lies ``ahead_m`` (uniform) in front of the robot's edge,
    at a random small lateral offset and a random yaw. With ``distances``, also the
    frames' on-sensor distances ``(n, 9)`` in mm.
    """
    rng = np.random.default_rng(seed)
    out = np.empty((n, 9, 128), np.uint32)
    dist = np.empty((n, 9), np.float64)
    for i in range(n):
        x, y = rng.uniform(-1, 1), rng.uniform(-1, 1)
        obstacles = []
        if kind is not None:
            ahead = rng.uniform(*ahead_m)
            at = [x + 0.16 + ahead, y + rng.uniform(-0.05, 0.05), rng.uniform(0, 180)]
            obstacles = [{"type": "object", "kind": kind, "at": at}]
        w = load_world_dict(
            {
                "seed": 3,
                "surface": [{"material": material, "rect": [-2, -2, 6, 2]}],
                "obstacles": obstacles,
                "robot": {"start": [x, y, 0]},
            }
        )
        m = next(s for s in w.sensors if s.name == sensor)
        yaw = math.radians(m.yaw_deg)
        px, py, pz = m.position
        pos = np.array(
            [
                x + math.cos(yaw) * px - math.sin(yaw) * py,
                y + math.sin(yaw) * px + math.cos(yaw) * py,
                pz,
            ]
        )
        dy, dp, dr = rng.normal(0.0, VIBRATION_RAD, 3)
        rot = rotation_ypr(yaw + dy, math.radians(m.pitch_deg) + dp, math.radians(m.roll_deg) + dr)
        emu = TMF8820Emulator(w.scene(), rays_per_zone=rays_per_zone, seed=seed * 100_003 + i)
        frame = emu.render([Pose(pos, rot)], names=[sensor])[0]
        out[i], dist[i] = frame.histograms, frame.distances_mm
    return (out, dist) if distances else out
