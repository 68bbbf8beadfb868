"""Ray casting in numpy: the first hit of many rays against the scene's solids.

The world is 2D in the plane (pymunk holds footprints and the robot) but the sensors see
in 3D: objects have heights and the floor has levels. The scene is a set of primitives:

- floor regions: horizontal polygons at a height ``z`` (a table top at 0, a divot below
  it); a later region covers an earlier one where they overlap. Where no region is, the
  ray falls to the ``below`` plane (the floor under a table, ``depth`` below) or to nothing.
  Where the surface height changes across a region's edge, the edge is a vertical face
  between the two heights (a divot's far wall, a raised region's near face; down to
  the ``below`` plane, or without end where there is none), in the higher side's material;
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
    # triangle meshes in world coordinates: (triangles (m, 3, 3) float64, material)
    meshes: list[tuple[np.ndarray, int]] = field(default_factory=list)
    use_embree: bool = True  # for meshes, when embreex and trimesh are installed

    def material_index(self, name: str) -> int:
        if name not in self.materials:
            self.materials.append(name)
        return self.materials.index(name)

    # -- casting -----------------------------------------------------------------------
    def cast(self, o: np.ndarray, d: np.ndarray, groups: list[slice] | None = None) -> Hits:
        """First hits of rays ``o + t d`` (``o``, ``d``: ``(n, 3)``, ``d`` unit), ``t > 0``.

        ``groups``: slices of rays from one sensor each: one origin, or origins close
        together (a sensor's path during a frame; the culling then widens by how far
        they spread). Within a group, only rays that meet a solid's bounding sphere
        before the floor (or a plane) are tested against it, and solids no ray meets are
        skipped; the result is the same (a test checks), only faster. (Far solids are
        kept: beyond the last bin they add no counts, but they still reflect ambient
        light into the zone.)
        """
        if self.regions or self.below is not None:
            # the floor's hits as they are (what merging them into no hits would give)
            hits = Hits(*self._floor(o, d))
            if self.regions:
                if groups is None:  # one slice of rays from anywhere
                    self._cast_walls(o, d, hits, slice(0, o.shape[0]))
                for g in groups or []:  # one origin each, or checked (no culling if not)
                    self._cast_walls(o[g], d[g], hits, g)
        else:
            hits = Hits.empty(o.shape[0])
        for p, nrm, m in self.planes:
            hits.merge(*_plane(o, d, p, nrm, m))
        if self.meshes:
            self._cast_meshes(o, d, groups, hits)
        kinds, centres, radii, box_lo, box_hi, edges = self._arrays()["solids"]
        if not kinds:
            return hits
        if groups is None:
            for fn, prims, *_ in kinds:
                hits.merge(*fn(o, d, prims))
            return hits
        # one bounding-volume test per sensor for all solids, then each kind on its rays
        index = np.arange(o.shape[0])
        for g in groups:
            og = o[g]
            if og.shape[0] == 0:
                continue
            origin = og[0]
            off = og - origin
            spread = float(np.sqrt((off * off).sum(axis=1).max()))  # 0: one origin
            # no part of a solid is nearer than its bounding box: a ray whose best hit so
            # far is nearer than every solid's box is done
            gap = np.maximum(np.maximum(box_lo - origin, origin - box_hi), 0.0)
            nearest = np.sqrt((gap * gap).sum(axis=1))
            if spread > 0:  # a ray from within ``spread`` of origin: every bound widens
                nearest = np.maximum(nearest - spread, 0.0)
            cand = index[g][hits.t[g] > nearest.min()]
            if cand.size == 0:
                continue
            best = hits.t[cand] + 2.0 * spread if spread > 0 else hits.t[cand]
            near = _near(d[cand], centres - origin, radii + spread, nearest, best)  # (n, solids)
            for (fn, prims, *_), lo, hi in zip(kinds, edges[:-1], edges[1:], strict=True):
                part = near[:, lo:hi]
                keep = part.any(axis=0)
                if not keep.any():
                    continue
                rows = cand[part[:, keep].any(axis=1)]
                t, normal, mat = fn(o[rows], d[rows], prims[keep])
                closer = t < hits.t[rows]
                sel = rows[closer]
                hits.t[sel], hits.normal[sel], hits.material[sel] = (
                    t[closer],
                    normal[closer],
                    mat[closer],
                )
        return hits

    def _heights(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Surface height under each point (the ``below`` plane outside every region, -inf
        where there is nothing) and the material there (-1 for nothing)."""
        top = self.top_region(xy)
        zs = np.array([z for z, _, _ in self.regions] + [-np.inf])
        ms = np.array([m for _, _, m in self.regions] + [-1], dtype=np.int64)
        z, m = zs[top], ms[top]
        if self.below is not None:
            z = np.where(top < 0, self.below[0], z)
            m = np.where(top < 0, self.below[1], m)
        return z, m

    def _wall_edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Region edges ``(a (e, 2), b (e, 2))`` across which the surface height changes
        somewhere (sampled along each edge), each edge's unit normal toward its higher
        side ``(e, 2)`` and whether that side is the same all along it ``(e,)`` (cached
        until the regions change)."""
        key = (len(self.regions), self.below)
        if getattr(self, "_wall_key", None) != key:
            a_list, b_list = [], []
            for _, poly, _ in self.regions:
                a_list.append(poly)
                b_list.append(np.roll(poly, -1, axis=0))
            a, b = (
                np.concatenate(a_list).astype(np.float64),
                np.concatenate(b_list).astype(np.float64),
            )
            u = np.linspace(0.02, 0.98, 25)
            along = b - a
            length = np.maximum(np.linalg.norm(along, axis=1, keepdims=True), 1e-12)
            nrm = np.stack([-along[:, 1], along[:, 0]], 1) / length
            pts = a[:, None] + u[None, :, None] * along[:, None]  # (e, k, 2)
            h1, _ = self._heights((pts + _WALL_EPS * nrm[:, None]).reshape(-1, 2))
            h2, _ = self._heights((pts - _WALL_EPS * nrm[:, None]).reshape(-1, 2))
            with np.errstate(invalid="ignore"):  # -inf - -inf: no face there
                up = np.nan_to_num(np.sign(h1 - h2)).reshape(len(a), -1)
            keep = (up != 0).any(axis=1) & (length[:, 0] > 1e-9)
            side = np.where((up >= 0).all(axis=1), 1.0, -1.0)
            one_side = (up >= 0).all(axis=1) | (up <= 0).all(axis=1)
            self._walls = (a[keep], b[keep], (nrm * side[:, None])[keep], one_side[keep])
            self._wall_key = key
        return self._walls

    def _cast_walls(self, o, d, hits: Hits, g: slice, one_origin: bool = False) -> None:
        """Rays ``g`` against the floor's vertical faces, before each ray's hit so far.

        A face is met only from its lower side: a group of rays from one origin skips
        every face whose line has that origin on its higher side (the far side of a
        divot's near wall, the inside of the floor's outer edge). ``one_origin``: the
        caller knows that the rays share one origin (else it is checked)."""
        a, b, up, one_side = self._wall_edges()
        if a.shape[0] == 0:
            return
        if o.shape[0] == 0:
            return
        keep = ~one_side
        if one_origin or (o[:, :2] == o[0, :2]).all():  # one origin (else: no culling)
            keep |= ((o[0, :2] - a) * up).sum(axis=1) < 0
        else:
            keep[:] = True
        if not keep.any():
            return
        a, b = a[keep], b[keep]
        base = np.arange(hits.t.size)[g]
        # the ray's xy path against each edge: o + t d = a + s (b - a)
        e = b - a  # (w, 2)
        den = d[:, 0:1] * e[:, 1] - d[:, 1:2] * e[:, 0]  # (n, w)
        ax, ay = a[:, 0] - o[:, 0:1], a[:, 1] - o[:, 1:2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (ax * e[:, 1] - ay * e[:, 0]) / den
            sp = (ax * d[:, 1:2] - ay * d[:, 0:1]) / den
        best = hits.t[g]
        ok = (np.abs(den) > 1e-12) & (sp >= 0) & (sp <= 1) & (t > _EPS) & (t < best[:, None])
        rows, cols = np.nonzero(ok)
        if rows.size == 0:
            return
        tt = t[rows, cols]
        p = o[rows] + tt[:, None] * d[rows]
        dxy = d[rows, :2] / np.maximum(np.linalg.norm(d[rows, :2], axis=1, keepdims=True), 1e-12)
        z_near, _ = self._heights(p[:, :2] - _WALL_EPS * dxy)  # the side the ray comes from
        z_far, m_far = self._heights(p[:, :2] + _WALL_EPS * dxy)
        # a face the ray meets: the surface ahead is higher than the ray there
        hit = (p[:, 2] < z_far) & (p[:, 2] > z_near)
        rows, cols, tt, m_far = rows[hit], cols[hit], tt[hit], m_far[hit]
        if rows.size == 0:
            return
        order = np.lexsort((tt, rows))  # nearest face per ray first
        rows, cols, tt, m_far = rows[order], cols[order], tt[order], m_far[order]
        first = np.r_[True, rows[1:] != rows[:-1]]
        rows, cols, tt, m_far = rows[first], cols[first], tt[first], m_far[first]
        en = np.stack([-e[cols, 1], e[cols, 0]], 1)
        en /= np.linalg.norm(en, axis=1, keepdims=True)
        flip = -np.sign((en * d[rows, :2]).sum(axis=1))
        rows = base[rows]
        hits.t[rows] = tt
        hits.normal[rows] = np.c_[en * flip[:, None], np.zeros(rows.size)]
        hits.material[rows] = m_far

    def _cast_meshes(self, o, d, groups, hits: Hits) -> None:
        """Rays against the triangle meshes: Embree (``embreex`` through ``trimesh``) when
        installed, ~15-400x faster here (``tests/benchmarks/bench_sim.py``); else numpy
        Moller-Trumbore, vectorised over rays x triangles in chunks. Either way, per
        sensor group, a ray that misses a mesh's bounding sphere (or meets it only beyond
        its hit so far) is not cast against it."""
        groups = groups if groups is not None else [slice(0, o.shape[0])]
        index = np.arange(o.shape[0])
        for tri, m, centre, radius, embree in self._mesh_arrays():
            if embree is not None:
                oc = centre - o
                along = (oc * d).sum(axis=1)
                miss2 = (oc * oc).sum(axis=1) - along * along
                near = (miss2 <= radius * radius) & (along >= -radius) & (along - radius < hits.t)
                rows = index[near]
                if rows.size == 0:
                    continue
                first = embree.intersects_first(o[rows], d[rows])
                found = first >= 0
                r, i_tri = rows[found], first[found]
                # the range from the triangle's plane, in float64 (Embree works in float32)
                n = _unit_normals(tri[i_tri])
                with np.errstate(divide="ignore", invalid="ignore"):
                    t = ((tri[i_tri, 0] - o[r]) * n).sum(axis=1) / (d[r] * n).sum(axis=1)
                closer = (t > _EPS) & (t < hits.t[r])
                r, t, n = r[closer], t[closer], n[closer]
                hits.t[r] = t
                hits.normal[r] = n * -np.sign((n * d[r]).sum(axis=1))[:, None]
                hits.material[r] = m
                continue
            for g in groups:
                rows = index[g]
                oc = centre - o[rows]  # (n, 3)
                along = (oc * d[rows]).sum(axis=1)
                miss2 = (oc * oc).sum(axis=1) - along * along
                near = (miss2 <= radius * radius) & (along >= -radius)
                near &= along - radius < hits.t[rows]
                rows = rows[near]
                for lo in range(0, rows.size, _MESH_CHUNK):
                    r = rows[lo : lo + _MESH_CHUNK]
                    t, normal = _triangles(o[r], d[r], tri)
                    closer = t < hits.t[r]
                    sel = r[closer]
                    hits.t[sel], hits.normal[sel] = t[closer], normal[closer]
                    hits.material[sel] = m

    def _mesh_arrays(self) -> list:
        """Per mesh: ``(triangles (m, 3, 3), material, centre (3,), radius, Embree
        intersector or None)``, cached."""
        key = (tuple(id(t) for t, _ in self.meshes), self.use_embree)
        if getattr(self, "_mesh_key", None) != key:
            out = []
            for tri, m in self.meshes:
                tri = np.asarray(tri, dtype=np.float64)
                if tri.ndim != 3 or tri.shape[1:] != (3, 3) or not np.isfinite(tri).all():
                    raise ValueError(f"a mesh must be finite triangles (m, 3, 3), got {tri.shape}")
                pts = tri.reshape(-1, 3)
                centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
                radius = float(np.sqrt(((pts - centre) ** 2).sum(axis=1).max()))
                out.append((tri, int(m), centre, radius, _embree(tri) if self.use_embree else None))
            self._meshes_cache, self._mesh_key = out, key
        return self._meshes_cache

    def _arrays(self) -> dict:
        """Primitive arrays with bounding spheres and boxes, cached until the scene changes."""
        key = (len(self.boxes), len(self.cylinders), len(self.spheres), len(self.capsules))
        if getattr(self, "_cache_key", None) != key:
            boxes = np.array(self.boxes, dtype=np.float64).reshape(-1, 8)
            cyl = np.array(self.cylinders, dtype=np.float64).reshape(-1, 6)
            sph = np.array(self.spheres, dtype=np.float64).reshape(-1, 5)
            caps = np.array(
                [[*a, *b, r, m] for a, b, r, m in self.capsules], dtype=np.float64
            ).reshape(-1, 8)
            cb, sb = np.abs(np.cos(boxes[:, 2])), np.abs(np.sin(boxes[:, 2]))
            box_half = np.stack(
                [cb * boxes[:, 3] + sb * boxes[:, 4], sb * boxes[:, 3] + cb * boxes[:, 4]], 1
            )
            cyl_half = np.stack([cyl[:, 2], cyl[:, 2]], 1)
            self._cache = {
                "boxes": (
                    _box_table(boxes),
                    np.stack([boxes[:, 0], boxes[:, 1], 0.5 * (boxes[:, 5] + boxes[:, 6])], 1),
                    np.sqrt(
                        boxes[:, 3] ** 2
                        + boxes[:, 4] ** 2
                        + (0.5 * (boxes[:, 6] - boxes[:, 5])) ** 2
                    ),
                    np.c_[boxes[:, :2] - box_half, boxes[:, 5]],
                    np.c_[boxes[:, :2] + box_half, boxes[:, 6]],
                ),
                "cylinders": (
                    cyl,
                    np.stack([cyl[:, 0], cyl[:, 1], 0.5 * (cyl[:, 3] + cyl[:, 4])], 1),
                    np.sqrt(cyl[:, 2] ** 2 + (0.5 * (cyl[:, 4] - cyl[:, 3])) ** 2),
                    np.c_[cyl[:, :2] - cyl_half, cyl[:, 3]],
                    np.c_[cyl[:, :2] + cyl_half, cyl[:, 4]],
                ),
                "spheres": (
                    sph,
                    sph[:, :3],
                    sph[:, 3],
                    sph[:, :3] - sph[:, 3:4],
                    sph[:, :3] + sph[:, 3:4],
                ),
                "capsules": (
                    caps,
                    0.5 * (caps[:, 0:3] + caps[:, 3:6]),
                    0.5 * np.linalg.norm(caps[:, 3:6] - caps[:, 0:3], axis=1) + caps[:, 6],
                    np.minimum(caps[:, 0:3], caps[:, 3:6]) - caps[:, 6:7],
                    np.maximum(caps[:, 0:3], caps[:, 3:6]) + caps[:, 6:7],
                ),
            }
            # the kinds present, and all their solids' bounding volumes in one array each
            kinds = [(fn, *self._cache[name]) for name, fn in _SOLIDS if len(self._cache[name][0])]
            self._cache["solids"] = (
                kinds,
                *(np.concatenate([k[i] for k in kinds]) if kinds else None for i in (2, 3, 4, 5)),
                np.cumsum([0] + [len(k[1]) for k in kinds]),
            )
            self._cache_key = key
        return self._cache

    def top_region(self, xy: np.ndarray) -> np.ndarray:
        """Index of the topmost (last listed) region containing each point, -1 if none."""
        return self._top_region(xy[:, 0], xy[:, 1])

    def _top_region(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """``top_region`` of the points ``(x, y)``, given as two arrays."""
        if getattr(self, "_rect_key", None) != len(self.regions):
            self._rects = [
                (poly.min(axis=0), poly.max(axis=0)) if _is_rect(poly) else None
                for _, poly, _ in self.regions
            ]
            self._rect_key = len(self.regions)
        out = np.full(x.shape[0], -1, dtype=np.int64)
        for i, ((_, poly, _), rect) in enumerate(zip(self.regions, self._rects, strict=True)):
            if rect is None:
                inside = _inside_polygon(x, y, poly)
            else:  # most regions: four comparisons instead of the general test
                lo, hi = rect
                inside = (x >= lo[0]) & (x < hi[0]) & (y >= lo[1]) & (y < hi[1])
            out[inside] = i
        return out

    def surface_z(self, xy: np.ndarray) -> np.ndarray:
        """Height of the walkable surface under each point (nan where there is none)."""
        top = self.top_region(xy)
        zs = np.array([z for z, _, _ in self.regions] + [np.nan])
        return zs[top]

    def _floor(self, o, d):
        """Floor hits: one plane per distinct height; a hit counts where the topmost region
        under it (or no region, for the ``below`` plane) is at that height. The normal is
        up where a ray hits and zero where none does, the material -1 there."""
        n = o.shape[0]
        best_t = np.full(n, np.inf)
        best_m = np.full(n, -1, dtype=np.int64)
        down = d[:, 2] < -_EPS
        ox, oy, oz, dx, dy, dz = o[:, 0], o[:, 1], o[:, 2], d[:, 0], d[:, 1], d[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            for z, lands, mats in self._landings():
                t = np.where(down, (z - oz) / dz, np.inf)
                valid = (t > _EPS) & (t < best_t)
                if np.count_nonzero(valid) > n // 2:  # most rays: masks over all, no gathers
                    tv = np.where(valid, t, 0.0)
                    top = self._top_region(ox + tv * dx, oy + tv * dy)
                    ok = lands[top] & valid
                    best_t = np.where(ok, t, best_t)
                    best_m = np.where(ok, mats[top], best_m)
                    continue
                rows = np.flatnonzero(valid)
                if rows.size == 0:
                    continue
                tr = t[rows]
                top = self._top_region(ox[rows] + tr * dx[rows], oy[rows] + tr * dy[rows])
                ok = lands[top]
                rows = rows[ok]
                best_t[rows] = tr[ok]
                best_m[rows] = mats[top[ok]]
        normal = np.zeros((n, 3))
        normal[:, 2] = best_t < np.inf
        return best_t, normal, best_m

    def region_heights(self) -> np.ndarray:
        """Each region's height, and nan after the last (indexed by ``top_region``'s -1
        for no region); cached, do not modify."""
        return self._levels()[0]

    def _levels(self) -> tuple[np.ndarray, np.ndarray, list[float]]:
        """The regions' heights and materials (one more entry for no region: nan, -1) and
        the floor's distinct heights, lowest first, then the ``below`` plane's (cached
        until the regions or the ``below`` plane change)."""
        key = (len(self.regions), self.below)
        if getattr(self, "_levels_key", None) != key:
            region_z = np.array([z for z, _, _ in self.regions] + [np.nan])
            region_m = np.array([m for _, _, m in self.regions] + [-1], dtype=np.int64)
            region_z.setflags(write=False)
            region_m.setflags(write=False)
            levels = sorted({z for z, _, _ in self.regions})
            if self.below is not None:
                levels.append(self.below[0])
            self._levels_cache = (region_z, region_m, levels)
            self._levels_key = key
        return self._levels_cache

    def _landings(self) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """Per floor height ``z`` (``_levels``): whether a hit on that plane counts, and
        its material, indexed by the topmost region under the hit (``top_region``; the
        last entry, -1, for no region: that counts on the ``below`` plane only); cached
        with ``_levels``."""
        region_z, region_m, levels = self._levels()
        if getattr(self, "_landings_key", None) != self._levels_key:
            below = self.below
            mats = region_m.copy()
            mats[-1] = below[1] if below is not None else -1
            out = []
            for z in levels:
                lands = region_z == z
                lands[-1] = below is not None and z == below[0]
                out.append((z, lands, mats))
            self._landings_cache = out
            self._landings_key = self._levels_key
        return self._landings_cache


def _near(
    d: np.ndarray, oc: np.ndarray, radii: np.ndarray, nearest: np.ndarray, best: np.ndarray
) -> np.ndarray:
    """``(n, p)``: whether each ray (from the common origin) can hit each solid before its
    best hit so far, ``best (n,)``.

    The solid lies inside its bounding sphere (centres ``oc`` relative to the origin) and
    no nearer than ``nearest (p,)`` (its bounding box): a ray that misses the sphere, or
    enters it or reaches that distance only beyond a hit it already has (usually the
    floor), cannot hit the solid first.
    """
    along = np.einsum("nk,pk->np", d, oc)  # not BLAS (threads: slow under load)
    inside2 = radii**2 - ((oc * oc).sum(axis=1) - along * along)  # >= 0: the line meets it
    enter = np.maximum(along - np.sqrt(np.maximum(inside2, 0.0)), nearest)
    return (inside2 >= 0) & (along >= -radii) & (enter < best[:, None])


def point_in_polygon(xy: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Crossing-number test of points ``(n, 2)`` against a polygon ``(k, 2)``."""
    return _inside_polygon(xy[:, 0], xy[:, 1], poly)


def _inside_polygon(x: np.ndarray, y: np.ndarray, poly: np.ndarray) -> np.ndarray:
    inside = np.zeros(x.shape[0], dtype=bool)
    px, py = poly[:, 0], poly[:, 1]
    qx, qy = np.roll(px, -1), np.roll(py, -1)
    for ax, ay, bx, by in zip(px, py, qx, qy, strict=True):
        crosses = (ay > y) != (by > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = ax + (y - ay) * (bx - ax) / (by - ay)
        inside ^= crosses & (x < xc)
    return inside


def _is_rect(poly: np.ndarray) -> bool:
    if poly.shape[0] != 4:
        return False
    xs, ys = np.unique(poly[:, 0]), np.unique(poly[:, 1])
    return xs.size == 2 and ys.size == 2 and len({(x, y) for x, y in poly.tolist()}) == 4


def _plane(o, d, p, nrm, m):
    n = o.shape[0]
    denom = np.einsum("nk,k->n", d, nrm)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.einsum("nk,k->n", p - o, nrm) / denom
    t = np.where((np.abs(denom) > _EPS) & (t > _EPS), t, np.inf)
    normal = np.broadcast_to(nrm, (n, 3)) * -np.sign(denom)[:, None]
    return t, normal, np.full(n, m, dtype=np.int64)


_WALL_EPS = 1e-6  # metres: the two sides of a region edge
_MESH_CHUNK = 4096  # rays per Moller-Trumbore block (bounds the (rays, triangles) arrays)


def _embree(tri: np.ndarray):
    """An Embree intersector of triangles ``(m, 3, 3)``, or None if not installed."""
    try:
        import trimesh
        from trimesh.ray.ray_pyembree import RayMeshIntersector
    except ImportError:
        return None
    mesh = trimesh.Trimesh(
        vertices=tri.reshape(-1, 3), faces=np.arange(3 * len(tri)).reshape(-1, 3), process=False
    )
    return RayMeshIntersector(mesh)


def _unit_normals(tri: np.ndarray) -> np.ndarray:
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def _triangles(o: np.ndarray, d: np.ndarray, tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Moller-Trumbore: per ray, the range ``t`` to the nearest of triangles ``(m, 3, 3)``
    (inf if none) and that triangle's unit normal facing the ray. Two-sided."""
    v0 = tri[:, 0]
    e1, e2 = tri[:, 1] - v0, tri[:, 2] - v0  # (m, 3)
    pv = np.cross(d[:, None, :], e2[None])  # (n, m, 3)
    det = np.einsum("nmk,mk->nm", pv, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        tv = o[:, None, :] - v0[None]
        u = np.einsum("nmk,nmk->nm", tv, pv) * inv
        qv = np.cross(tv, e1[None])
        v = np.einsum("nk,nmk->nm", d, qv) * inv
        t = np.einsum("nmk,mk->nm", qv, e2) * inv
    ok = (np.abs(det) > 1e-15) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > _EPS)
    t = np.where(ok, t, np.inf)
    _, j, tb = _nearest(t)
    n = np.cross(e1, e2)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    normal = n[j] * -np.sign((n[j] * d).sum(axis=1))[:, None]
    return tb, normal


def _nearest(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per ray, the nearest of ``t (n, p)``: ``(rows, j, t_min)``."""
    j = np.argmin(t, axis=1)
    r = np.arange(t.shape[0])
    return r, j, t[r, j]


def _box_table(b: np.ndarray) -> np.ndarray:
    """Boxes ``(p, 8)`` (cx, cy, yaw, hx, hy, z0, z1, material) with the per-box numbers
    ``_boxes`` uses appended: cos, sin and -sin of the yaw, the z centre, and the half
    sizes negated (``(p, 16)``, cached with the scene's arrays)."""
    if b.shape[1] == 16:
        return b
    c, s = np.cos(b[:, 2]), np.sin(b[:, 2])
    hz = 0.5 * (b[:, 6] - b[:, 5])
    extra = [c, s, -s, 0.5 * (b[:, 5] + b[:, 6]), hz, -b[:, 3], -b[:, 4], -hz]
    return np.concatenate([b, np.stack(extra, 1)], axis=1)


def _boxes(o, d, b):
    b = _box_table(b)
    hx, hy, mat, c, s, ms, zc, hz, mhx, mhy, mhz = (b[:, i] for i in (3, 4, 7, *range(8, 16)))
    # the ray in each box's frame, (n, p); normals are built for the nearest hit only
    ox, oy = o[:, 0:1] - b[:, 0], o[:, 1:2] - b[:, 1]
    dx, dy, dz = d[:, 0:1], d[:, 1:2], d[:, 2:3]
    ld0, ld1 = c * dx + s * dy, ms * dx + c * dy
    with np.errstate(divide="ignore", invalid="ignore"):
        # A ray parallel to a slab gets t = -inf/+inf (inside it) or +-inf of one sign
        # (outside: no overlap), from IEEE arithmetic; only a ray exactly on a face
        # plane gives nan, which counts as a miss.
        slabs = (
            (c * ox + s * oy, ld0, hx, mhx),
            (ms * ox + c * oy, ld1, hy, mhy),
            (o[:, 2:3] - zc, dz, hz, mhz),  # the z slab: one inverse per ray
        )
        for k, (lo, ld, half, minus_half) in enumerate(slabs):
            inv = 1.0 / ld
            t1, t2 = (minus_half - lo) * inv, (half - lo) * inv
            ta, tb = np.minimum(t1, t2), np.maximum(t1, t2)
            if k == 0:  # the first slab's entry is the entry so far (from -inf)
                axis = np.zeros(ta.shape, dtype=np.int8)
                t_near, t_far = ta, tb
                continue
            axis[ta > t_near] = k
            t_near = np.maximum(t_near, ta)
            t_far = np.minimum(t_far, tb)
    t = np.where((t_near <= t_far) & (t_near > _EPS), t_near, np.inf)
    r, j, tb = _nearest(t)
    ax = axis[r, j]
    # the entry face's normal in the box frame: -sign of the ray along that axis
    along = np.where(ax == 0, ld0[r, j], np.where(ax == 1, ld1[r, j], dz[:, 0]))
    nl = np.zeros((r.size, 3))
    nl[r, ax] = -np.sign(along)
    cj, sj = c[j], s[j]
    normal = np.stack([cj * nl[:, 0] - sj * nl[:, 1], sj * nl[:, 0] + cj * nl[:, 1], nl[:, 2]], 1)
    return tb, normal, np.where(tb < np.inf, mat[j].astype(np.int64), -1)


def _cylinders(o, d, cyl):
    cx, cy, rad, z0, z1, mat = (cyl[:, i] for i in range(6))
    ox, oy = o[:, 0:1] - cx, o[:, 1:2] - cy
    dx, dy, dz = d[:, 0:1], d[:, 1:2], d[:, 2:3]
    a = dx * dx + dy * dy
    bq = ox * dx + oy * dy
    cq = ox * ox + oy * oy - rad * rad
    disc = bq * bq - a * cq
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = (-bq - np.sqrt(np.maximum(disc, 0))) / a
        z_side = o[:, 2:3] + t_side * dz
        t_side = np.where(
            (disc >= 0) & (a > _EPS) & (t_side > _EPS) & (z_side >= z0) & (z_side <= z1),
            t_side,
            np.inf,
        )
        # the cap a ray can enter: the top going down, the bottom going up
        zc = np.where(dz < 0, z1, z0)
        t_cap = (zc - o[:, 2:3]) / dz
        px, py = ox + t_cap * dx, oy + t_cap * dy
        t_cap = np.where((t_cap > _EPS) & (px * px + py * py <= rad * rad), t_cap, np.inf)
    cap = t_cap < t_side
    t = np.where(cap, t_cap, t_side)
    r, j, tb = _nearest(t)
    on_cap = cap[r, j]
    with np.errstate(invalid="ignore"):
        hx = ox[r, j] + tb * dx[:, 0]
        hy = oy[r, j] + tb * dy[:, 0]
        rj = rad[j]
        nx, ny = _nan_to_num(hx / rj), _nan_to_num(hy / rj)
    # the cap's normal (0, 0, -sign dz) or the side's (x, y, 0) from the axis
    normal = np.empty((r.size, 3))
    normal[:, 0] = np.where(on_cap, 0.0, nx)
    normal[:, 1] = np.where(on_cap, 0.0, ny)
    normal[:, 2] = np.where(on_cap, -np.sign(dz[:, 0]), 0.0)
    return tb, normal, np.where(tb < np.inf, mat[j].astype(np.int64), -1)


_FMAX = np.finfo(np.float64).max


def _nan_to_num(x: np.ndarray) -> np.ndarray:
    """``np.nan_to_num(x)`` of a float64 array (nan -> 0, +-inf -> +-the largest
    float), with less overhead."""
    return np.where(np.isnan(x), 0.0, np.minimum(np.maximum(x, -_FMAX), _FMAX))


def _spheres(o, d, sph):
    c = sph[:, :3]
    rad = sph[:, 3]
    oc = o[:, None, :] - c[None]  # (n, p, 3)
    b = np.einsum("nk,npk->np", d, oc)
    cq = np.einsum("npk,npk->np", oc, oc) - rad * rad
    disc = b * b - cq
    t = -b - np.sqrt(np.maximum(disc, 0))
    t = np.where((disc >= 0) & (t > _EPS), t, np.inf)
    r, j, tb = _nearest(t)
    with np.errstate(invalid="ignore"):
        normal = (oc[r, j] + tb[:, None] * d) / rad[j, None]
    mat = sph[:, 4].astype(np.int64)
    return tb, np.nan_to_num(normal), np.where(np.isfinite(tb), mat[j], -1)


def _capsules(o, d, caps):
    """Rays against capsules ``(p, 8)``: segment ends a, b (3D), radius, material."""
    a, b, rad, mat = caps[:, 0:3], caps[:, 3:6], caps[:, 6], caps[:, 7].astype(np.int64)
    ba = b - a  # (p, 3)
    baba = (ba * ba).sum(1)  # (p,)
    oa = o[:, None, :] - a[None]  # (n, p, 3)
    bard = np.einsum("nk,pk->np", d, ba)  # (n, p)
    baoa = np.einsum("npk,pk->np", oa, ba)
    rdoa = np.einsum("nk,npk->np", d, oa)
    oaoa = np.einsum("npk,npk->np", oa, oa)
    qa = baba - bard * bard
    qb = baba * rdoa - baoa * bard
    qc = baba * oaoa - baoa * baoa - rad * rad * baba
    h = qb * qb - qa * qc
    with np.errstate(divide="ignore", invalid="ignore"):
        tc = (-qb - np.sqrt(np.maximum(h, 0))) / qa
    y = baoa + tc * bard
    t = np.where((h >= 0) & (qa > _EPS) & (y > 0) & (y < baba) & (tc > _EPS), tc, np.inf)
    for end in (a, b):  # the end caps are spheres
        oc = o[:, None, :] - end[None]
        bb = np.einsum("nk,npk->np", d, oc)
        cc = np.einsum("npk,npk->np", oc, oc) - rad * rad
        disc = bb * bb - cc
        ts = -bb - np.sqrt(np.maximum(disc, 0))
        t = np.where((disc >= 0) & (ts > _EPS) & (ts < t), ts, t)
    _, j, tb = _nearest(t)
    p = o + np.where(np.isfinite(tb), tb, 0.0)[:, None] * d
    u = np.clip(((p - a[j]) * ba[j]).sum(1) / np.maximum(baba[j], _EPS), 0.0, 1.0)
    normal = (p - (a[j] + u[:, None] * ba[j])) / rad[j, None]
    hit = np.isfinite(tb)
    return tb, np.where(hit[:, None], normal, 0.0), np.where(hit, mat[j], -1)


_SOLIDS = (
    ("boxes", _boxes),
    ("cylinders", _cylinders),
    ("spheres", _spheres),
    ("capsules", _capsules),
)
