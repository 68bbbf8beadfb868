"""Ray casting in numpy: the first hit of many rays against the scene's solids.

The world is 2D in the plane (pymunk holds footprints and the robot) but the sensors see
in 3D: objects have heights and the floor has levels. The scene is a set of primitives:

- floor regions: horizontal polygons at a height ``z`` (a table top at 0, a divot below
  it); a later region covers an earlier one where they overlap. Where no region is, the
  ray falls to the ``below`` plane (the floor under a table, ``depth`` below) or to nothing.
  The vertical faces of drops are not modelled (seen from above they face away);
- infinite planes (``emulate_plane``);
- boxes (footprint rectangle with yaw, a z range), vertical cylinders, spheres, and
  capsules (a cable: segments with a radius).

All casts are vectorised over ``(rays, primitives)``. ``Hits`` has, per ray, the range
``t`` (inf if nothing), the unit normal facing the ray, the hit point and a material index.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

_EPS = 1e-9


@dataclass
class Hits:
    t: np.ndarray  # (n,)
    normal: np.ndarray  # (n, 3)
    material: np.ndarray  # (n,) int, -1 = no hit

    @classmethod
    def empty(cls, n: int) -> Hits:
        return cls(np.full(n, np.inf), np.zeros((n, 3)), np.full(n, -1, dtype=np.int64))

    def merge(self, t: np.ndarray, normal: np.ndarray, material: np.ndarray) -> None:
        closer = t < self.t
        self.t = np.where(closer, t, self.t)
        self.normal = np.where(closer[:, None], normal, self.normal)
        self.material = np.where(closer, material, self.material)


@dataclass
class Scene:
    """Primitives as arrays. Materials are indices into ``materials`` (names)."""

    materials: list[str] = field(default_factory=list)
    regions: list[tuple[float, np.ndarray, int]] = field(default_factory=list)  # z, poly, mat
    below: tuple[float, int] | None = None  # (z, material) of the floor under the drop
    planes: list[tuple[np.ndarray, np.ndarray, int]] = field(default_factory=list)
    boxes: list[tuple[float, float, float, float, float, float, float, int]] = field(
        default_factory=list
    )  # cx, cy, yaw, hx, hy, z0, z1, mat
    cylinders: list[tuple[float, float, float, float, float, int]] = field(
        default_factory=list
    )  # cx, cy, r, z0, z1, mat
    spheres: list[tuple[float, float, float, float, int]] = field(default_factory=list)
    capsules: list[tuple[np.ndarray, np.ndarray, float, int]] = field(default_factory=list)

    def material_index(self, name: str) -> int:
        if name not in self.materials:
            self.materials.append(name)
        return self.materials.index(name)

    # -- casting -----------------------------------------------------------------------
    def cast(self, o: np.ndarray, d: np.ndarray) -> Hits:
        """First hits of rays ``o + t d`` (``o``, ``d``: ``(n, 3)``, ``d`` unit), ``t > 0``."""
        hits = Hits.empty(o.shape[0])
        if self.regions or self.below is not None:
            hits.merge(*self._floor(o, d))
        for p, nrm, m in self.planes:
            hits.merge(*_plane(o, d, p, nrm, m))
        if self.boxes:
            hits.merge(*_boxes(o, d, np.array(self.boxes, dtype=np.float64)))
        if self.cylinders:
            hits.merge(*_cylinders(o, d, np.array(self.cylinders, dtype=np.float64)))
        if self.spheres:
            hits.merge(*_spheres(o, d, np.array(self.spheres, dtype=np.float64)))
        for a, b, r, m in self.capsules:
            hits.merge(*_capsule(o, d, a, b, r, m))
        return hits

    def top_region(self, xy: np.ndarray) -> np.ndarray:
        """Index of the topmost (last listed) region containing each point, -1 if none."""
        out = np.full(xy.shape[0], -1, dtype=np.int64)
        for i, (_, poly, _) in enumerate(self.regions):
            out = np.where(point_in_polygon(xy, poly), i, out)
        return out

    def surface_z(self, xy: np.ndarray) -> np.ndarray:
        """Height of the walkable surface under each point (nan where there is none)."""
        top = self.top_region(xy)
        zs = np.array([z for z, _, _ in self.regions] + [np.nan])
        return zs[top]

    def _floor(self, o, d):
        n = o.shape[0]
        best_t = np.full(n, np.inf)
        best_m = np.full(n, -1, dtype=np.int64)
        down = d[:, 2] < -_EPS
        levels = [(z, i, m) for i, (z, _, m) in enumerate(self.regions)]
        if self.below is not None:
            levels.append((self.below[0], -1, self.below[1]))
        with np.errstate(divide="ignore", invalid="ignore"):
            for z, idx, m in levels:
                t = np.where(down, (z - o[:, 2]) / d[:, 2], np.inf)
                t = np.where(t > _EPS, t, np.inf)
                p = o[:, :2] + t[:, None] * d[:, :2]
                finite = np.isfinite(t)
                valid = np.zeros(n, dtype=bool)
                if finite.any():
                    valid[finite] = self.top_region(p[finite]) == idx
                t = np.where(valid, t, np.inf)
                closer = t < best_t
                best_t = np.where(closer, t, best_t)
                best_m = np.where(closer, m, best_m)
        normal = np.zeros((n, 3))
        normal[:, 2] = 1.0
        return best_t, normal, best_m


def point_in_polygon(xy: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Crossing-number test of points ``(n, 2)`` against a polygon ``(k, 2)``."""
    x, y = xy[:, 0], xy[:, 1]
    inside = np.zeros(xy.shape[0], dtype=bool)
    px, py = poly[:, 0], poly[:, 1]
    qx, qy = np.roll(px, -1), np.roll(py, -1)
    for ax, ay, bx, by in zip(px, py, qx, qy, strict=True):
        crosses = (ay > y) != (by > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = ax + (y - ay) * (bx - ax) / (by - ay)
        inside ^= crosses & (x < xc)
    return inside


def _plane(o, d, p, nrm, m):
    n = o.shape[0]
    denom = d @ nrm
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((p - o) @ nrm) / denom
    t = np.where((np.abs(denom) > _EPS) & (t > _EPS), t, np.inf)
    normal = np.broadcast_to(nrm, (n, 3)) * -np.sign(denom)[:, None]
    return t, normal, np.full(n, m, dtype=np.int64)


def _first(t: np.ndarray, normals: np.ndarray, mats: np.ndarray):
    """Per ray, the nearest of ``t (n, p)`` with its normal ``(n, p, 3)``."""
    j = np.argmin(t, axis=1)
    r = np.arange(t.shape[0])
    return t[r, j], normals[r, j], np.where(np.isfinite(t[r, j]), mats[j], -1)


def _boxes(o, d, b):
    cx, cy, yaw, hx, hy, z0, z1, mat = (b[:, i] for i in range(8))
    c, s = np.cos(yaw), np.sin(yaw)
    # ray in each box's frame: (n, p)
    ox, oy = o[:, 0:1] - cx, o[:, 1:2] - cy
    lox, loy = c * ox + s * oy, -s * ox + c * oy
    ldx, ldy = c * d[:, 0:1] + s * d[:, 1:2], -s * d[:, 0:1] + c * d[:, 1:2]
    loz, ldz = o[:, 2:3] - 0.5 * (z0 + z1), np.broadcast_to(d[:, 2:3], lox.shape)
    hz = 0.5 * (z1 - z0)
    t_near = np.full(lox.shape, -np.inf)
    t_far = np.full(lox.shape, np.inf)
    axis = np.zeros(lox.shape, dtype=np.int64)
    sign = np.zeros(lox.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        for k, (lo, ld, h) in enumerate(((lox, ldx, hx), (loy, ldy, hy), (loz, ldz, hz))):
            inv = 1.0 / ld
            t1, t2 = (-h - lo) * inv, (h - lo) * inv
            ta, tb = np.minimum(t1, t2), np.maximum(t1, t2)
            parallel = np.abs(ld) < _EPS
            outside = parallel & (np.abs(lo) > h)
            ta = np.where(parallel, np.where(outside, np.inf, -np.inf), ta)
            tb = np.where(parallel, np.where(outside, -np.inf, np.inf), tb)
            nearer = ta > t_near
            axis = np.where(nearer, k, axis)
            sign = np.where(nearer, -np.sign(ld), sign)
            t_near = np.maximum(t_near, ta)
            t_far = np.minimum(t_far, tb)
    hit = (t_near <= t_far) & (t_near > _EPS)
    t = np.where(hit, t_near, np.inf)
    # normal in world: local axis x/y rotated by yaw, z unchanged
    nx_l = np.where(axis == 0, sign, 0.0)
    ny_l = np.where(axis == 1, sign, 0.0)
    nz = np.where(axis == 2, sign, 0.0)
    normals = np.stack([c * nx_l - s * ny_l, s * nx_l + c * ny_l, nz], axis=-1)
    return _first(t, normals, mat.astype(np.int64))


def _cylinders(o, d, cyl):
    cx, cy, r, z0, z1, mat = (cyl[:, i] for i in range(6))
    ox, oy = o[:, 0:1] - cx, o[:, 1:2] - cy
    dx, dy, dz = d[:, 0:1], d[:, 1:2], d[:, 2:3]
    a = dx * dx + dy * dy
    bq = 2 * (ox * dx + oy * dy)
    cq = ox * ox + oy * oy - r * r
    disc = bq * bq - 4 * a * cq
    with np.errstate(divide="ignore", invalid="ignore"):
        sq = np.sqrt(np.maximum(disc, 0))
        t_side = (-bq - sq) / (2 * a)
    z_side = o[:, 2:3] + t_side * dz
    ok = (disc >= 0) & (a > _EPS) & (t_side > _EPS) & (z_side >= z0) & (z_side <= z1)
    t_side = np.where(ok, t_side, np.inf)
    ts = [t_side]
    ns = [np.stack([ox + t_side * dx, oy + t_side * dy, np.zeros_like(t_side)], -1) / r[:, None]]
    with np.errstate(divide="ignore", invalid="ignore"):
        for zc, nz in ((z1, 1.0), (z0, -1.0)):
            t_cap = (zc - o[:, 2:3]) / dz
            px, py = ox + t_cap * dx, oy + t_cap * dy
            ok = (t_cap > _EPS) & (px * px + py * py <= r * r) & (np.sign(-dz) == nz)
            ts.append(np.where(ok, t_cap, np.inf))
            ns.append(np.broadcast_to(np.array([0.0, 0.0, nz]), (*t_cap.shape, 3)))
    t = np.stack(ts, -1)  # (n, p, 3)
    k = np.argmin(t, axis=-1)
    t_best = np.take_along_axis(t, k[..., None], -1)[..., 0]
    normals = np.stack(ns, -2)  # (n, p, 3 faces, 3)
    n_best = np.take_along_axis(normals, k[..., None, None], -2)[..., 0, :]
    n_best = np.nan_to_num(n_best)
    return _first(t_best, n_best, mat.astype(np.int64))


def _spheres(o, d, sph):
    c = sph[:, :3]
    r = sph[:, 3]
    oc = o[:, None, :] - c[None]  # (n, p, 3)
    b = np.einsum("nk,npk->np", d, oc)
    cq = np.einsum("npk,npk->np", oc, oc) - r * r
    disc = b * b - cq
    t = -b - np.sqrt(np.maximum(disc, 0))
    t = np.where((disc >= 0) & (t > _EPS), t, np.inf)
    with np.errstate(invalid="ignore"):
        normals = (oc + t[..., None] * d[:, None, :]) / r[:, None]
    return _first(t, np.nan_to_num(normals), sph[:, 4].astype(np.int64))


def _capsule(o, d, a, b, r, m):
    """Ray against a capsule of radius ``r`` around segment ``a``-``b`` (3D points)."""
    n = o.shape[0]
    ba = b - a
    L2 = float(ba @ ba)
    oa = o - a
    baba, bard = L2, d @ ba
    baoa = oa @ ba
    rdoa = np.einsum("nk,nk->n", d, oa)
    oaoa = np.einsum("nk,nk->n", oa, oa)
    qa = baba - bard * bard
    qb = baba * rdoa - baoa * bard
    qc = baba * oaoa - baoa * baoa - r * r * baba
    h = qb * qb - qa * qc
    t = np.full(n, np.inf)
    normal = np.zeros((n, 3))
    with np.errstate(divide="ignore", invalid="ignore"):
        tc = (-qb - np.sqrt(np.maximum(h, 0))) / qa
    y = baoa + tc * bard
    body = (h >= 0) & (qa > _EPS) & (y > 0) & (y < baba) & (tc > _EPS)
    t = np.where(body, tc, t)
    # end spheres
    for end in (a, b):
        oc = o - end
        bb = np.einsum("nk,nk->n", d, oc)
        cc = np.einsum("nk,nk->n", oc, oc) - r * r
        disc = bb * bb - cc
        ts = -bb - np.sqrt(np.maximum(disc, 0))
        ok = (disc >= 0) & (ts > _EPS) & (ts < t)
        t = np.where(ok, ts, t)
    p = o + np.where(np.isfinite(t), t, 0.0)[:, None] * d
    u = np.clip(((p - a) @ ba) / max(L2, _EPS), 0.0, 1.0)
    axis_pt = a + u[:, None] * ba
    normal = (p - axis_pt) / r
    return t, np.where(np.isfinite(t)[:, None], normal, 0.0), np.full(n, m, dtype=np.int64)
