"""What a TMF8820 would measure: rays -> transient histograms, noise, on-sensor distances.

Per zone, stratified rays over the zone's angular extent with soft edges (``sim.zones``)
are cast into the scene (``sim.geometry``). Each hit returns

    gain_z * omega_z(dir) * emitter(angle) * (albedo * diffuse(inc) + specular) / r^2 * near_z(r)

where ``omega_z`` is the ray's solid angle times the zone's sensitivity in its direction,
``near_z(r) = r^2 / (r^2 + near_m_z^2)`` is the emitter/receiver overlap fitted to
the real captures, ``diffuse`` is the material's backscatter against incidence
(``sim.materials.Material.diffuse``: Lambert's cosine, or Oren-Nayar roughness with
Wolff's Fresnel factor) and ``specular = ks * cos(incidence)^n`` (a Phong lobe; the
sensor is monostatic). Its time of flight puts it at bin ``zero_bin_z + bins_per_m_z * k_z * r``
(shared between the two nearest quarter-bin steps); the impulses become the zones' real
binned pulse; a share ``spread`` of each zone's light goes to the other zones (optical
halo). Then: cover-glass crosstalk, the ambient level (light x albedo in view, shaded
near the sensor), first-photon pile-up (which includes saturation; ``pile_up``),
Poisson noise, the reference channel, and the on-sensor distance and confidence per zone
from an emulated peak finder. The constants are one frozen ``sim.optics.Optics``.
Everything is numpy, deterministic for a seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drivers.tmf8820.frame import Frame
from sim import footprint, zones
from sim.geometry import Scene
from sim.materials import Texture, get_material
from sim.optics import Optics, default_optics

SAMPLINGS = ("footprint", "jitter", "shared")
MAX_CELL_STEPS = 128.0  # a cell's range extent at most (fine steps; 32 bins, ~44 cm)


@dataclass(frozen=True)
class Pose:
    """A sensor's pose in the world: ``position (3,)`` metres, ``rotation (3, 3)`` whose
    columns are the sensor's x (forward), y (left), z (up) axes in world coordinates."""

    position: np.ndarray
    rotation: np.ndarray


def rotation_ypr(yaw: float, pitch_down: float, roll: float = 0.0) -> np.ndarray:
    """Rotation of a sensor yawed (left +), pitched down (+) and rolled, in radians.

    ``roll`` is right-handed about the sensor's optical axis (x): +90 deg turns the
    package's left toward up, the ``roll_deg`` of ``drivers.tmf8820.zones`` (the lab's
    boards: -90 deg)."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch_down), np.sin(pitch_down)
    cr, sr = np.cos(roll), np.sin(roll)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
    ry = np.array([[cp, 0, sp], [0, 1.0, 0], [-sp, 0, cp]])  # +pitch tips x down
    rx = np.array([[1.0, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


class TMF8820Emulator:
    """Renders frames of one or more sensors in a scene.

    Parameters
    ----------
    scene : Scene
    rays_per_zone : int
        A square number; 256 by default.
    ambient : float
        Room light relative to the real captures' (1.0 ~ 183 counts/bin on white).
    seed : int
        Seeds textures and noise: the same seed gives the same frames.
    optics : Optics, optional
        The fitted constants (``sim.optics``); the shipped fit by default.
    pileup : bool
        First-photon pile-up on (the real sensor); off only to fit the optics.
    """

    def __init__(
        self,
        scene: Scene,
        *,
        rays_per_zone: int = 256,
        ambient: float = 1.0,
        seed: int = 0,
        optics: Optics | None = None,
        pileup: bool = True,
        sampling: str = "footprint",
    ) -> None:
        if sampling not in SAMPLINGS:
            raise ValueError(f"sampling must be one of {SAMPLINGS}, got {sampling!r}")
        self.sampling = sampling
        self.optics = optics if optics is not None else default_optics()
        self.pileup = pileup
        self.scene = scene
        self.rays_per_zone = rays_per_zone
        self.ambient = ambient
        self.rng = np.random.default_rng(seed)
        self._seed = seed
        self._textures: list[Texture] = []
        self.retexture()
        op = self.optics
        self._pulse = zones.pulse_matrix(op.pulse, op.pulse_peak, op.pulse_steps)
        centre, self._omega = zones.stratified_directions(rays_per_zone, edge_deg=op.edge_deg)
        # k_z: makes a plane square to the sensor land where the real zone put it (its
        # returns' weighted mean of 1 / cos)
        wsum = self._omega.sum(axis=1)
        self._k = 1.0 / ((self._omega / centre[:, :, 0]).sum(axis=1) / wsum)
        self._emitter = np.log(2) / np.radians(zones.EMITTER_FWHM_DEG / 2) ** 2
        self._mix = spread_matrix(op.spread)
        # cover-glass crosstalk: a return at bin 13 of every zone, the same every frame
        self._crosstalk = op.unit.crosstalk_counts * self._pulse[13 * op.pulse_steps][None, None, :]
        self._frames = 0
        self._constants: dict = {}  # per sensor count: per-ray constants, spread maps
        # the spread's range grid: one step for all zones (a fine bin of the zone with the
        # most bins per metre)
        self._r_step = 1.0 / (float(np.max(self.optics.bins_per_m * self._k)) * op.pulse_steps)

    def retexture(self) -> None:
        """Give every material of the scene its texture (new ones since the last call)."""
        for i in range(len(self._textures), len(self.scene.materials)):
            name = self.scene.materials[i]
            self._textures.append(Texture(get_material(name), seed=self._seed * 1000 + i))

    # -- expected counts ---------------------------------------------------------------
    def expected(self, poses: list[Pose]) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free histograms ``(s, 9, 128)`` and the ambient level ``(s, 9)``."""
        imp, amb = self.impulses(poses)
        op = self.optics
        # einsum, not matmul: a small product that BLAS threads make 10-50x slower on a
        # loaded machine (measured: 1 ms alone, 50-190 ms beside other work)
        hist = np.einsum("szf,fb->szb", imp, self._pulse)
        hist += amb[..., None]
        hist += self._crosstalk
        if self.pileup:
            hist = pile_up(hist, op.pileup_n)
        return hist, amb

    def impulses(self, poses: list[Pose]) -> tuple[np.ndarray, np.ndarray]:
        """The returns before the pulse: counts at ``1 / pulse_steps``-bin positions
        ``(s, 9, 128 * pulse_steps)``, and the ambient level ``(s, 9)``."""
        self.retexture()
        n_s, n_r = len(poses), self.rays_per_zone
        op = self.optics
        cells = self._directions(n_s)
        dirs_s, omega = cells.dirs, cells.weights  # (s, 9, r, 3), (s, 9, r)
        rot, o = self._ray_poses(poses, n_r)  # each ray's (3, 3) and origin
        d = _rotate(dirs_s.reshape(-1, 3), rot)
        hits = self._cast(o, d, n_s)
        t, mat = hits.t, hits.material
        hit = np.isfinite(t) & (mat >= 0)
        p = o + np.where(hit, t, 0.0)[:, None] * d
        tz = np.where(hit, t, 1.0)
        c = self._ray_constants(n_s)
        axis_cos = dirs_s[..., 0].ravel()  # the ray's angle to the sensor's axis
        if cells.across_u is not None:
            # the ray's surface over its cell: the geometry of its return from the cell's
            # centre (range, incidence, angle, solid angle); the texture where it hit
            t_c, widths, cos_i, axis_cos, ce, extent = self._cell_planes(
                cells, rot, d, hits.normal, tz, c, n_s
            )
            omega = omega.ravel() * ce / np.hypot(dirs_s[..., 0], dirs_s[..., 1]).ravel()
            tw = np.where(hit, t_c, 1.0)
            centre = _cell_directions(cells)[0]
            unit = centre[0] / centre[1][..., None]  # (9, r, 3)
            toward = _rotate(np.tile(unit.reshape(-1, 3), (n_s, 1)), rot)
            p_centre = o + tw[:, None] * toward
        else:
            p_centre = None
        if cells.across_u is None:
            cos_i = np.abs(np.einsum("nk,nk->n", hits.normal, d))
            tw = tz
        albedo = np.zeros(t.shape)
        shade = cos_i  # Lambert's cosine unless a material says otherwise (copied then)
        spec = np.zeros(t.shape)
        # rays grouped by material (one sort instead of a mask per material); material m's
        # rays are by_mat[edges[m]:edges[m + 1]] (edges[m]: the rays of lower keys)
        key = np.where(hit, mat, -1)
        by_mat = np.argsort(key, kind="stable")
        edges = np.cumsum(np.bincount(key + 1, minlength=len(self._textures) + 1))
        for m, tex in enumerate(self._textures):
            sel = by_mat[edges[m] : edges[m + 1]]
            if sel.size:
                if p_centre is None:
                    albedo[sel] = tex.albedo(p[sel, :2])
                else:  # planks and grout averaged over the cell's patch of the surface
                    albedo[sel] = tex.albedo(p[sel, :2], p_centre[sel, :2], extent[sel])
                if not tex.m.lambertian:
                    if shade is cos_i:
                        shade = cos_i.copy()
                    shade[sel] = tex.m.diffuse(cos_i[sel])
                if tex.m.specular > 0:
                    spec[sel] = tex.m.specular * cos_i[sel] ** tex.m.specular_exp
        gain = c["gain"] * omega.ravel()
        tz2 = tz * tz
        alpha2 = np.arccos(np.minimum(np.maximum(axis_cos, -1.0), 1.0)) ** 2
        emit = np.exp(-self._emitter * alpha2)
        # gain * solid angle * emitter * (albedo cos + specular) / r^2 * near-field overlap
        w = gain * emit * (albedo * shade + spec) / (tw * tw + c["near2"])
        # each return's peak position, in 1/PULSE_STEPS bins, shared linearly between the
        # two nearest steps of the binned-pulse table
        steps = op.pulse_steps
        n_fine = zones.N_BINS * steps
        b = (c["zero_bin"] + c["bins_per_m"] * tz) * steps
        if cells.across_u is None:
            ok = hit & (b >= 0) & (b < n_fine - 1)
            boxes = None
            b = np.where(ok, b, 0.0)
            b0 = b.astype(np.int64)  # floor: b >= 0
            frac = b - b0
            w = np.where(ok, w, 0.0)
            idx = c["row_fine"] + b0
            size = n_s * 9 * n_fine
            imp = np.bincount(idx, w - w * frac, minlength=size)
            imp += np.bincount(idx + 1, w * frac, minlength=size)
        else:
            ok = hit
            w = np.where(ok, w, 0.0)
            b = (c["zero_bin"] + c["bins_per_m"] * tw) * steps
            imp = footprint.deposit_boxes(c["zone_index"], b, widths, w, n_s * 9, n_fine).ravel()
            boxes = (tw, widths / (c["bins_per_m"] * steps)[:, None])  # metres, for the spread
        if op.spread > 0:
            imp = (1.0 - op.spread) * imp + self._spread(w, tz, ok, c, n_s, boxes)
        # ambient: room light reflected by what the zone sees, shaded near the sensor
        s3 = op.ambient_shade_m**3
        tz3 = tz2 * tz
        lit = np.where(hit, albedo * tz3 / (tz3 + s3), 0.0)
        amb = np.bincount(c["zone_index"], lit * c["amb_w"], minlength=n_s * 9).reshape(n_s, 9)
        amb = amb * op.ambient * op.ambient_white_counts * self.ambient + 1.0
        return imp.reshape(n_s, 9, n_fine), amb

    def _ray_poses(self, poses: list, n_r: int) -> tuple[np.ndarray, np.ndarray]:
        """Each ray's rotation ``(n, 3, 3)`` and origin ``(n, 3)``. A sensor's entry in
        ``poses`` is a ``Pose``, or a list of them: its path during the frame (equally
        spaced instants), over which its rays are shared (the frame integrates the
        sensor's motion). Ray ``j`` of a zone takes instant ``(j + offset) % k``, a random
        offset per sensor and frame, so every instant sees cells spread over the zone."""
        rots, origins = [], []
        n_cells = 9 * n_r
        for entry in poses:
            if isinstance(entry, Pose):
                rots.append(np.broadcast_to(entry.rotation, (n_cells, 3, 3)))
                origins.append(np.broadcast_to(entry.position, (n_cells, 3)))
                continue
            k = len(entry)
            offset = int(self.rng.integers(k)) if k > 1 else 0
            instant = (np.tile(np.arange(n_r), 9) + offset) % k
            rots.append(np.stack([p.rotation for p in entry])[instant])
            origins.append(np.stack([p.position for p in entry])[instant])
        return np.concatenate(rots), np.concatenate(origins)

    def _cast(self, o: np.ndarray, d: np.ndarray, n_s: int):
        """``scene.cast``, one group per sensor (its origins: one pose, or its path)."""
        n = o.shape[0] // n_s
        return self.scene.cast(o, d, groups=[slice(k * n, (k + 1) * n) for k in range(n_s)])

    def _directions(self, n_s: int) -> zones.Cells:
        """Each sensor's rays, stacked ``(s, 9, r, ...)``: a fresh, independent draw per
        sensor and per call (``sampling``: ``"footprint"`` and ``"jitter"`` draw alike;
        ``"shared"``, one draw for all the sensors of a call, is the emulator before issue
        20, kept to measure against). The cells' extents only for ``"footprint"``."""
        n_r, edge = self.rays_per_zone, self.optics.edge_deg
        if self.sampling == "shared":
            d, w = zones.stratified_directions(n_r, self.rng, edge)
            d, w = np.broadcast_to(d, (n_s, *d.shape)), np.broadcast_to(w, (n_s, *w.shape))
            return zones.Cells(d, w, None, None, None)
        if self.sampling == "jitter":
            draws = [zones.stratified_directions(n_r, self.rng, edge) for _ in range(n_s)]
            d = np.stack([x for x, _ in draws])
            return zones.Cells(d, np.stack([x for _, x in draws]), None, None, None)
        cells = [zones.stratified_cells(n_r, self.rng, edge) for _ in range(n_s)]
        d = np.stack([x.dirs for x in cells])
        w = np.stack([x.weights for x in cells])
        # the cells themselves are the same for every sensor
        return zones.Cells(d, w, cells[0].centre, cells[0].across_u, cells[0].across_v)

    def _cell_planes(self, cells, rot, d, normal, tz, c, n_s: int):
        """Each ray's surface over its cell: the plane the ray hits, met along the cell's
        centre direction (the range ``t_c (n,)`` of the return's centre) and along the
        directions half a cell to either side on each axis (``widths (n, 2)``, fine
        steps: the two boxes ``sim.footprint`` spreads the return over); the incidence
        cosine, the cosine to the sensor's axis and the cosine of the elevation of the
        cell's centre direction ``(n,)`` each; the x and y extent of the cell's patch of
        the surface ``(n, 2)`` (box widths, metres; for planks and grout)."""
        steps = self.optics.pulse_steps
        per_m = c["bins_per_m"] * steps  # fine steps per metre of range
        n_hit = np.einsum("nk,nk->n", normal, d) * tz  # n . (hit - origin)
        # the normal in each sensor's frame: n . (R x) = (R^T n) . x for the cells' x
        n_local = _unrotate(normal, rot).reshape(n_s, *cells.centre.shape)
        frame = _cell_directions(cells)
        along_c = None

        def plane_range(k: int) -> np.ndarray:
            nonlocal along_c
            x, norm = frame[k]
            along = np.einsum("szrk,zrk->szr", n_local, x).ravel()
            if k == 0:
                along_c = along
            # the hit's plane along x: n . (t x) = n . (hit - origin); a direction that
            # meets it behind, or hardly at all, gets the cap
            with np.errstate(divide="ignore", invalid="ignore"):
                r = n_hit / along * np.tile(norm.ravel(), n_s)
            return np.where(r > 0, r, np.inf)

        t_c = np.minimum(plane_range(0), tz + MAX_CELL_STEPS / per_m)
        t_c = np.maximum(t_c, tz - MAX_CELL_STEPS / per_m)
        widths = np.empty((tz.size, 2))
        span = np.zeros((tz.size, 2))  # the cell's patch on the surface: its x, y extent
        for axis in (0, 1):
            r_hi, r_lo = plane_range(1 + 2 * axis), plane_range(2 + 2 * axis)
            with np.errstate(invalid="ignore"):
                width = np.abs(r_hi - r_lo) * per_m
            widths[:, axis] = np.where(width < MAX_CELL_STEPS, width, MAX_CELL_STEPS)
            ends = []
            for k, r in ((1 + 2 * axis, r_hi), (2 + 2 * axis, r_lo)):
                x, norm = frame[k]
                unit = np.tile((x / norm[..., None]).reshape(-1, 3), (n_s, 1))
                toward = _rotate(unit, rot)[:, :2]  # the origin cancels
                ends.append(toward * np.minimum(r, 1e3)[:, None])
            step = ends[0] - ends[1]
            span += np.where(np.isfinite(step), step * step, 0.0)
        extent = np.sqrt(span)
        x, norm = frame[0]
        unit = x / norm[..., None]
        cos_i = np.minimum(np.abs(along_c) / np.tile(norm.ravel(), n_s), 1.0)
        axis_cos = np.tile(unit[..., 0].ravel(), n_s)
        ce = np.tile(np.hypot(unit[..., 0], unit[..., 1]).ravel(), n_s)
        return t_c, widths, cos_i, axis_cos, ce, extent

    def _spread(self, w, tz, ok, c, n_s: int, boxes=None) -> np.ndarray:
        """The light the optics spread from each zone to the others, on the fine bins of
        the zone that records it (its own time zero and scale): ranges are binned on one
        grid for all zones, mixed by ``spread_matrix`` (without the diagonal), then placed
        on each receiving zone's fine bins."""
        op = self.optics
        steps = op.pulse_steps
        n_fine = zones.N_BINS * steps
        n_r = n_fine
        r_step = self._r_step
        if boxes is not None:  # the rays' footprints (``_footprints``) on the range grid
            centre_m, widths_m = boxes
            by_range = footprint.deposit_boxes(
                c["zone_index"], centre_m / r_step, widths_m / r_step, w, n_s * 9, n_r
            ).ravel()
        else:
            rr = np.where(ok, tz / r_step, 0.0)
            r0 = np.minimum(rr.astype(np.int64), n_r - 2)
            fr = rr - r0
            ridx = c["row_fine"] + r0  # the range grid has as many steps as the fine bins
            size = n_s * 9 * n_r
            by_range = np.bincount(ridx, w - w * fr, minlength=size)
            by_range += np.bincount(ridx + 1, w * fr, minlength=size)
        # spread_matrix without its diagonal: each zone gets spread / 8 of every other's
        by_range = by_range.reshape(n_s, 9, n_r)
        received = (op.spread / 8.0) * (by_range.sum(axis=1, keepdims=True) - by_range)
        idx, frac = self._spread_map(n_s, r_step)
        val = received.ravel()
        out = np.bincount(idx, val - val * frac, minlength=n_s * 9 * n_fine)
        out += np.bincount(idx + 1, val * frac, minlength=n_s * 9 * n_fine)
        return out

    def _spread_map(self, n_s: int, r_step: float) -> tuple[np.ndarray, np.ndarray]:
        """Range grid point ``j`` of zone ``y`` -> its fine bin (index into the flat
        ``(n_s, 9, fine)`` array, and the share of the next bin), cached per ``n_s``."""
        key = ("spread", n_s)
        cached = self._constants.get(key)
        if cached is None:
            op = self.optics
            steps = op.pulse_steps
            n_fine = zones.N_BINS * steps
            j = np.arange(n_fine) * r_step
            pos = (op.unit.zero_bin[:, None] + (op.bins_per_m * self._k)[:, None] * j) * steps
            pos = np.clip(pos, 0.0, n_fine - 1.000001)
            p0 = pos.astype(np.int64)
            base = (np.arange(n_s)[:, None, None] * 9 + np.arange(9)[None, :, None]) * n_fine
            idx = (base + p0[None]).ravel()
            frac = np.broadcast_to((pos - p0)[None], (n_s, 9, n_fine)).ravel()
            cached = (idx, frac)
            self._constants[key] = cached
        return cached

    def _ray_constants(self, n_s: int) -> dict[str, np.ndarray]:
        """Per-ray constants for ``n_s`` sensors (ordered sensor, zone, ray), cached."""
        cached = self._constants.get(n_s)
        if cached is None:
            n_r = self.rays_per_zone
            zone = np.tile(np.repeat(np.arange(9), n_r), n_s)
            sensor = np.repeat(np.arange(n_s), 9 * n_r)
            op = self.optics
            # ambient: each ray's share of its zone's view (sensitivity-weighted mean)
            amb_w = self._omega / self._omega.sum(axis=1, keepdims=True)
            cached = {
                # gain / (r^2) * r^2 / (r^2 + near^2) = gain / (r^2 + near^2)
                "gain": op.unit.gain[zone],
                "near2": op.near_m[zone] ** 2,
                "zero_bin": op.unit.zero_bin[zone],
                "bins_per_m": op.bins_per_m[zone] * self._k[zone],
                "zone_index": sensor * 9 + zone,
                "row": (sensor * 9 + zone) * zones.N_BINS,
                # each ray's zone's first fine bin (and range step of the spread's grid)
                "row_fine": (sensor * 9 + zone) * zones.N_BINS * op.pulse_steps,
                "amb_w": np.tile(amb_w.ravel(), n_s),
            }
            self._constants[n_s] = cached
        return cached

    # -- frames ------------------------------------------------------------------------
    def render(self, poses: list[Pose], *, names: list[str], t_s: float = 0.0) -> list[Frame]:
        """One noisy ``Frame`` per pose."""
        lam, _ = self.expected(poses)
        counts = self.rng.poisson(lam).astype(np.uint32)
        # the on-sensor peak finder for all sensors' zones at once
        found = onsensor_distances(counts, self.optics)
        frames = []
        for i, name in enumerate(names):
            ref = self.rng.poisson(self.optics.reference).astype(np.uint32)
            d1, c1, d2, c2 = (a[i] for a in found)
            frames.append(
                Frame(
                    sensor=name,
                    t_s=t_s,
                    histograms=counts[i],
                    reference=ref,
                    distances_mm=d1,
                    confidences=c1,
                    distances2_mm=d2,
                    confidences2=c2,
                    measurement_num=self._frames % 256,
                    temperature_c=24,
                    systick=int(t_s * 1e6) % 2**32,
                    n_valid=int((c1 > 0).sum() + (c2 > 0).sum()),
                )
            )
            self._frames += 1
        return frames


def _rotate(v: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """``rot[i] @ v[i]`` for ``v (n, 3)``, ``rot (n, 3, 3)`` (columns: a few times faster
    than einsum's generic loop)."""
    return v[:, 0:1] * rot[:, :, 0] + v[:, 1:2] * rot[:, :, 1] + v[:, 2:3] * rot[:, :, 2]


def _unrotate(v: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """``rot[i].T @ v[i]``: world vectors into each ray's sensor frame."""
    return v[:, 0:1] * rot[:, 0, :] + v[:, 1:2] * rot[:, 1, :] + v[:, 2:3] * rot[:, 2, :]


def _cell_directions(cells: zones.Cells) -> list[tuple[np.ndarray, np.ndarray]]:
    """The cells' centre directions, then half a cell to either side in azimuth, then in
    elevation ``(9, r, 3)``, each with its length ``(9, r)`` (cached per cell grid)."""
    key = id(cells.centre)
    cached = _CELL_DIRECTIONS.get(key)
    if cached is None or cached[0] is not cells.centre:
        out = []
        for x in (
            cells.centre,
            cells.centre + 0.5 * cells.across_u,
            cells.centre - 0.5 * cells.across_u,
            cells.centre + 0.5 * cells.across_v,
            cells.centre - 0.5 * cells.across_v,
        ):
            out.append((x, np.sqrt(np.einsum("zrk,zrk->zr", x, x))))
        cached = (cells.centre, out)
        _CELL_DIRECTIONS[key] = cached
    return cached[1]


_CELL_DIRECTIONS: dict = {}


def spread_matrix(spread: float) -> np.ndarray:
    """``(9, 9)``: zone ``y`` receives ``M[y, z]`` of zone ``z``'s light (a share
    ``spread`` of each zone's light spread evenly over the other eight)."""
    return (1.0 - spread) * np.eye(9) + spread * (np.ones((9, 9)) - np.eye(9)) / 8.0


def pile_up(expected: np.ndarray, n: float) -> np.ndarray:
    """First-photon pile-up of expected counts ``(..., bins)`` (Coates' model).

    A SPAD's dead time (nanoseconds) outlasts the whole histogram (128 bins of ~92 ps), so
    each SPAD records at most the first photon of a laser cycle. With ``n`` detection
    chances per zone (SPADs x cycles), bin ``i`` records
    ``n * (1 - exp(-x_i / n)) * exp(-sum_{j<i} x_j / n)``: strong near returns lose
    counts and their trailing bins (they sharpen and move earlier), and ambient light
    after a strong return is suppressed. The first factor is the bin's saturation.
    """
    before = np.cumsum(expected, axis=-1) - expected
    return -n * np.expm1(-expected / n) * np.exp(-before / n)


def unpile(measured: np.ndarray, n: float) -> np.ndarray:
    """Undo ``pile_up``: the expected counts ``(..., bins)`` that pile up to
    ``measured`` (bin by bin, since each bin's loss depends on the bins before it)."""
    out = np.empty_like(measured, dtype=np.float64)
    before = np.zeros(measured.shape[:-1])
    for i in range(measured.shape[-1]):
        share = measured[..., i] / (n * np.exp(-before / n))  # of the chances left
        if not (share < 1).all():
            raise ValueError(f"counts in bin {i} exceed what pile-up with n = {n:.3g} allows")
        out[..., i] = -n * np.log1p(-share)
        before += out[..., i]
    return out


def finder_signal(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What the emulated on-sensor finder sees of histograms ``h (n, bins)``: the counts
    above the ambient (the median of bins 100 on) and one Poisson sigma of that ambient
    ``(n, 1)``; a return's SNR is its peak over that sigma."""
    tail = np.sort(h[:, 100:], axis=1)
    base = tail[:, tail.shape[1] // 2 : tail.shape[1] // 2 + 1]  # median (cheaper than np's)
    return h - base, np.sqrt(np.maximum(base, 1.0))


def onsensor_distances(counts: np.ndarray, optics: Optics | None = None):
    """An emulated on-sensor peak finder: the two strongest returns per zone.

    ``counts (..., zones, bins)`` -> ``(distances_mm, confidences, distances2_mm,
    confidences2)``, each ``(..., zones)``.

    Ambient is taken from the tail of the histogram; a peak must rise
    ``optics.onsensor_min_snr`` Poisson sigmas above it beyond the crosstalk bins; its
    position is refined by a parabola; the distance carries the real sensor's bias; the
    confidence is ``optics.onsensor_conf_per_snr`` times the peak's SNR, at most 255 (both
    fitted to the real sensor's reports, ``robot_app.emulator_fit.onsensor``). The
    other object is the strongest other peak at least 6 bins away and at least
    ``optics.onsensor_second_share`` of the strongest; of the two, the nearer is reported
    first (the real sensor does so in every zone of the lab's posed captures where it
    reports two). ``optics``: the time-to-bin map and bias (the shipped fit by default).
    """
    op = optics if optics is not None else default_optics()
    lead = counts.shape[:-1]  # (..., zones)
    h = counts.astype(np.float64).reshape(-1, counts.shape[-1])
    n_zones = lead[-1] if lead else 1
    sig, noise = finder_signal(h)
    lo = int(np.floor(op.unit.zero_bin.min())) + 1  # the real sensor reports from ~2 cm
    inner = sig[:, lo:-1]
    peak = (inner > sig[:, lo - 1 : -2]) & (inner >= sig[:, lo + 1 :])
    peak &= inner > op.onsensor_min_snr * noise
    score = np.where(peak, inner, -np.inf)
    rows = np.arange(score.shape[0])
    first = np.argmax(score, axis=1)
    away = np.abs(np.arange(score.shape[1]) - first[:, None]) >= 6
    strongest = score[rows, first]
    away &= score >= op.onsensor_second_share * strongest[:, None]
    masked = np.where(away, score, -np.inf)
    second = np.argmax(masked, axis=1)
    found1 = np.isfinite(strongest)
    found2 = np.isfinite(masked[rows, second])
    near, far = np.minimum(first, second), np.maximum(first, second)
    first, second = np.where(found2, near, first), np.where(found2, far, second)
    # both returns at once: (2, rows), the first then the second
    k = np.stack([first, second])
    found = np.stack([found1, found2])
    i = np.minimum(np.maximum(k + lo, 1), h.shape[1] - 2)
    y0, y1, y2 = sig[rows, i - 1], sig[rows, i], sig[rows, i + 1]
    den = y0 - 2 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(den < 0, 0.5 * (y0 - y2) / den, 0.0)
    # the per-zone constants broadcast over (..., zones): the rows reshaped to (-1, zones)
    n = i.shape[1]
    r_m = ((i + off).reshape(2, -1, n_zones) - op.unit.zero_bin) / op.bins_per_m
    mm = np.round(r_m * 1000 + op.unit.onsensor_bias_mm).reshape(2, n)
    mm = np.where(found, np.minimum(np.maximum(mm, 1), 65535), 0).astype(np.uint16)
    conf = np.round(op.onsensor_conf_per_snr * y1 / noise[:, 0])
    conf = np.where(found, np.minimum(np.maximum(conf, 1), 255), 0).astype(np.uint8)
    return tuple(a.reshape(lead) for a in (mm[0], conf[0], mm[1], conf[1]))


def plane_scene(distance_m: float, incidence_deg: float, material: str) -> Scene:
    """An infinite plane ``distance_m`` ahead of a sensor at the origin looking along +x,
    tilted by ``incidence_deg`` about the sensor's horizontal (y) axis."""
    scene = Scene()
    a = np.radians(incidence_deg)
    normal = np.array([-np.cos(a), 0.0, np.sin(a)])
    scene.planes.append((np.array([distance_m, 0.0, 0.0]), normal, scene.material_index(material)))
    return scene


def emulate_plane(
    distance_m: float,
    *,
    incidence_deg: float = 0.0,
    material: str = "white",
    n: int = 1,
    seed: int = 0,
    ambient: float = 1.0,
    rays_per_zone: int = 256,
    optics: Optics | None = None,
) -> np.ndarray:
    """Histograms ``(n, 9, 128)`` uint32 of a sensor square to (or tilted against) a plane.

    The plane is infinite and ``distance_m`` away along the sensor's axis. The texture is
    anchored to the plane, so ``n`` frames differ by noise and ray jitter only.
    """
    get_material(material)
    emu = TMF8820Emulator(
        plane_scene(distance_m, incidence_deg, material),
        rays_per_zone=rays_per_zone,
        ambient=ambient,
        seed=seed,
        optics=optics,
    )
    pose = Pose(np.zeros(3), np.eye(3))
    out = np.empty((n, 9, zones.N_BINS), np.uint32)
    for i in range(n):
        out[i] = emu.render([pose], names=["plane"])[0].histograms
    return out
