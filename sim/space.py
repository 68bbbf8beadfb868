"""The pymunk side of a world: a static footprint for every part the robot can hit.

A part is hit when it reaches above the robot's clearance and starts below the robot's
top (the robot drives over lower parts and under higher ones). A mesh's footprint is the
2D convex hull of its slice between those two heights.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
import pymunk

from sim.parts import Part

OBSTACLE_CATEGORY = 0b10
ROBOT_CATEGORY = 0b01


def build_space(obstacles: Iterable, clearance_m: float, height_m: float):
    """``(space, owners)``: a pymunk space with the footprints of ``obstacles``' parts
    (objects with ``.parts``) and ``owners``, footprint shape -> ``(obstacle, part)``."""
    space = pymunk.Space()
    owners: dict = {}
    filt = pymunk.ShapeFilter(categories=OBSTACLE_CATEGORY)
    for ob in obstacles:
        for p in ob.parts:
            if p.top_m() <= clearance_m or p.bottom_m() >= height_m:
                continue  # the robot drives over it, or under it
            shape = footprint(space.static_body, p, clearance_m, height_m)
            if shape is None:
                continue
            shape.filter = filt
            space.add(shape)
            owners[shape] = (ob, p)
    return space, owners


def footprint(
    body: pymunk.Body, p: Part, z_lo: float = 0.0, z_hi: float = math.inf
) -> pymunk.Shape | None:
    """The part's outline on the floor as a pymunk shape (``z_lo``/``z_hi``: the slab
    of heights that matters, used for meshes); None if nothing of it is in the slab."""
    if p.kind == "box":
        x, y, yaw, hx, hy = p.values[:5]
        c, s = math.cos(yaw), math.sin(yaw)
        corners = [
            (x + c * u - s * v, y + s * u + c * v)
            for u, v in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))
        ]
        return pymunk.Poly(body, corners)
    if p.kind == "cylinder":
        return pymunk.Circle(body, p.values[2], (p.values[0], p.values[1]))
    if p.kind == "sphere":
        return pymunk.Circle(body, p.values[3], (p.values[0], p.values[1]))
    if p.kind == "mesh":
        hull = slab_hull(p.triangles, z_lo, z_hi)
        if hull is None:
            return None
        if len(hull) == 2:  # a vertical sheet seen from above
            return pymunk.Segment(body, tuple(hull[0]), tuple(hull[1]), 0.001)
        return pymunk.Poly(body, [tuple(q) for q in hull])
    a, b, r = p.values
    return pymunk.Segment(body, (a[0], a[1]), (b[0], b[1]), r)


def slab_hull(triangles: np.ndarray, z_lo: float, z_hi: float) -> np.ndarray | None:
    """2D convex hull ``(k, 2)`` (counter-clockwise) of the part of ``triangles``
    ``(m, 3, 3)`` between heights ``z_lo`` and ``z_hi``; two points if the slice is a
    segment, None if empty.

    A triangle cut by the slab is a convex polygon whose corners are the triangle's
    corners inside the slab and its edges' crossings of the two planes, so the hull of
    those points is the hull of the slice (no sampling).
    """
    v = triangles.reshape(-1, 3)
    pts = [v[(v[:, 2] >= z_lo) & (v[:, 2] <= z_hi), :2]]
    a = triangles
    b = np.roll(triangles, -1, axis=1)  # the three edges a -> b of every triangle
    a, b = a.reshape(-1, 3), b.reshape(-1, 3)
    dz = b[:, 2] - a[:, 2]
    for z in (z_lo, z_hi):
        if not math.isfinite(z):
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            u = (z - a[:, 2]) / dz
        cross = (dz != 0) & (u >= 0) & (u <= 1)
        pts.append(a[cross, :2] + u[cross, None] * (b[cross, :2] - a[cross, :2]))
    xy = np.unique(np.concatenate(pts), axis=0)
    if len(xy) == 0:
        return None
    return _convex_hull(xy)


def _convex_hull(xy: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain over unique points sorted by x then y; degenerate input
    gives one or two points."""
    order = np.lexsort((xy[:, 1], xy[:, 0]))
    pts = [tuple(p) for p in xy[order]]
    if len(pts) <= 2:
        return np.array(pts if len(pts) == 2 else [pts[0], pts[0]])

    def half(points):
        out: list = []
        for p in points:
            while len(out) >= 2 and _cross(out[-2], out[-1], p) <= 1e-15:
                out.pop()
            out.append(p)
        return out[:-1]

    hull = half(pts) + half(pts[::-1])
    if len(hull) < 3:
        ends = [pts[0], pts[-1]]
        return np.array(ends)
    return np.array(hull)


def _cross(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
