"""Materials: albedo near the sensor's 940 nm, a seeded spatial texture, how the diffuse
return falls with incidence, a specular lobe.

Albedos are relative to the white calibration plane of the real captures (``white`` = 1).
The floor materials mirror the paper's five surfaces; the object materials its objects'.
Textures are smooth random fields (a sum of seeded plane waves) with their own length
scale, plus the structure a surface has: tile grout lines, wood planks. Vectorised:
``albedo(material, xy)`` for any number of points.

Diffuse return against incidence (``Material.diffuse(cos_i)``, replacing Lambert's
``cos_i``). The sensor is monostatic (emitter and receiver ~2 mm apart), so light leaves
and returns along one direction at incidence ``t`` to the surface normal. Two physical
terms, each 1 at normal incidence (so the albedo keeps its meaning):

- rough diffuse (Oren & Nayar, "Generalization of the Lambertian model and implications
  for machine vision", IJCV 14, 1995; their qualitative model): facet-slope standard
  deviation ``roughness_rad`` = sigma; in backscatter (``phi_r = phi_i``, ``alpha = beta
  = t``) the radiance is ``rho/pi E cos t (A + B sin t tan t)`` with ``A = 1 - 0.5
  s^2/(s^2 + 0.33)``, ``B = 0.45 s^2/(s^2 + 0.09)``: rough surfaces send MORE back at
  grazing incidence than Lambert (the opposition effect); relative to the normal
  return, ``cos t + (B / A) sin^2 t``;
- Fresnel transmission of the light that enters the surface, scatters below it and
  leaves (Wolff, "Diffuse-reflectance model for smooth dielectric surfaces", JOSA A 11,
  1994; combined with roughness in Wolff, Nayar & Oren, "Improved diffuse reflection
  models for computer vision", IJCV 30, 1998): ``(1 - F(t, n)) (1 - F(t', 1/n))`` with
  ``sin t' = sin t / n``, relative to its value at normal incidence. It goes to 0 at
  grazing incidence (for ``n = 1.5``: 0.98 at 45 deg, 0.90 at 60, 0.75 at 70, 0.41 at
  80, 0.16 at 85, 0 at 90 deg). ``refractive_index = 0`` leaves it out (pure Lambert / Oren-Nayar).

The product of the two at the macroscopic angles is an approximation of Wolff, Nayar &
Oren (who apply the Fresnel factors per facet). The parameters of each material below
are typical literature values for the material class, not measurements of the paper's
surfaces (they are noted beside each); none is fitted to the paper's results.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from drivers.errors import SimError


@dataclass(frozen=True)
class Material:
    name: str
    albedo: float  # mean diffuse albedo relative to the white calibration plane
    texture_sd: float = 0.0  # log-albedo standard deviation of the texture
    texture_scale_m: float = 0.05  # length scale of the texture
    specular: float = 0.0  # peak specular return relative to diffuse at normal incidence
    specular_exp: float = 40.0  # Phong exponent of the lobe (narrow = shiny)
    grout_pitch_m: float = 0.0  # tile: grout line spacing (0 = none)
    grout_width_m: float = 0.004
    grout_albedo: float = 0.0
    plank_width_m: float = 0.0  # wood: plank width (0 = none)
    plank_sd: float = 0.0  # log-albedo spread between planks
    roughness_rad: float = 0.0  # Oren-Nayar facet-slope sd (0 = Lambert's cosine)
    refractive_index: float = 0.0  # Wolff's Fresnel factor of the diffuse term (0 = none)

    def __post_init__(self) -> None:
        if self.roughness_rad < 0 or not (self.refractive_index == 0 or self.refractive_index > 1):
            raise SimError(
                f"material {self.name!r}: roughness_rad >= 0 and refractive_index 0 or > 1 needed"
            )

    @property
    def lambertian(self) -> bool:
        return self.roughness_rad == 0 and self.refractive_index == 0

    def diffuse(self, cos_i: np.ndarray) -> np.ndarray:
        """The diffuse backscatter at incidence ``arccos(cos_i)`` relative to the albedo
        (Lambert: ``cos_i``); see the module docstring. Read from a table of
        ``DIFFUSE_TABLE`` steps in ``cos_i`` (linear between them: within 1e-6 of
        ``diffuse_backscatter``), a tenth of the cost per ray."""
        c = np.clip(cos_i, 0.0, 1.0)
        if self.lambertian:
            return c
        fp, slope = _diffuse_interp(self.roughness_rad, self.refractive_index)
        # np.interp(c, _DIFFUSE_GRID, table) without its search: the grid is j / 2048
        # exactly, so c's interval is floor(c * 2048) (exact: a power of two); then
        # np.interp's arithmetic, slope * (c - x_j) + fp_j, or fp_j where c == x_j
        with np.errstate(invalid="ignore"):
            j = (c * DIFFUSE_TABLE).astype(np.int64)
        if j.size and j.min() < 0:  # nan: as np.interp has it
            return np.interp(c, _DIFFUSE_GRID, fp[:-1])
        x0 = _DIFFUSE_GRID[j]
        return np.where(c == x0, fp[j], slope[j] * (c - x0) + fp[j])


# Reflectance against incidence (roughness_rad = Oren-Nayar sigma, refractive_index =
# Wolff's interface). Tested in the geometry of this sensor (light and view along one
# direction) by Ragheb, Robles-Kelly & Hancock ("Testing reflectance models against
# radiance data", 3DPVT 2004): Wolff's model fits smooth dielectric objects best; Oren-
# Nayar fails to fit most measured rough samples (Ragheb & Hancock on the CUReT BRDFs,
# Dana et al., ACM TOG 1999). So: smooth finished surfaces (paper, glaze, varnish,
# paint, plastic, rubber) get Wolff's factor with their binder's refractive index near
# 940 nm (handbook values: cellulose 1.53, silicate glaze 1.52, polyurethane varnish
# 1.50, acrylic paint binder 1.49, plastics 1.50, natural rubber 1.52) and a small Oren-
# Nayar roughness at the low end of the 0.17-0.7 rad Oren & Nayar (1995) fitted to
# matte samples (a matte paint higher); carpets, felt and fabric are volumes of loose
# fibres with no one interface at the macroscopic angle, and no measured backscatter law
# we could cite: Lambert. These are class-typical literature values, not measurements of
# the paper's surfaces; none is fitted to the paper's results. "white", the calibration
# plane, is Lambertian by definition (the plane sweep sees it within 22 deg of normal,
# where the models differ by < 3%). The posed pyramid captures check them up to ~75 deg
# incidence (``robot_app.emulator_fit.incidence``).
MATERIALS: dict[str, Material] = {
    m.name: m
    for m in [
        Material("white", 1.0),
        # the paper's five floor surfaces
        Material(
            "white_paper",
            0.9,
            texture_sd=0.03,
            texture_scale_m=0.02,
            roughness_rad=0.2,  # matte paper: fibres, fine
            refractive_index=1.53,  # cellulose
        ),
        Material(
            "patterned_carpet",
            0.45,
            texture_sd=0.45,
            texture_scale_m=0.03,
        ),
        Material(
            "solid_carpet",
            0.35,
            texture_sd=0.08,
            texture_scale_m=0.01,
        ),
        Material(
            "tile",
            0.6,
            texture_sd=0.05,
            texture_scale_m=0.1,
            specular=0.6,
            specular_exp=60.0,
            grout_pitch_m=0.30,
            grout_width_m=0.006,
            grout_albedo=0.25,
            roughness_rad=0.1,  # glazed: smooth
            refractive_index=1.52,  # silicate glaze
        ),
        Material(
            "wood",
            0.45,
            texture_sd=0.12,
            texture_scale_m=0.04,
            specular=0.1,
            specular_exp=20.0,
            plank_width_m=0.12,
            plank_sd=0.15,
            roughness_rad=0.15,  # varnished or oiled: fairly smooth
            refractive_index=1.50,  # polyurethane varnish
        ),
        # object materials
        Material(
            "plastic", 0.7, specular=0.2, specular_exp=30.0, roughness_rad=0.2, refractive_index=1.5
        ),
        Material("rubber", 0.08, roughness_rad=0.3, refractive_index=1.52),
        Material("metal", 0.5, specular=1.5, specular_exp=80.0),
        Material("fabric", 0.5, texture_sd=0.1, texture_scale_m=0.01),
        Material("felt", 0.6, texture_sd=0.05, texture_scale_m=0.005),
        Material(
            "painted_wall",
            0.8,
            texture_sd=0.02,
            texture_scale_m=0.2,
            roughness_rad=0.3,  # matte emulsion
            refractive_index=1.49,  # acrylic binder
        ),
        Material(
            "dark_floor",
            0.1,
            texture_sd=0.05,
            texture_scale_m=0.05,
            roughness_rad=0.3,
            refractive_index=1.5,
        ),
    ]
}


def get_material(name: str) -> Material:
    try:
        return MATERIALS[name]
    except KeyError:
        raise SimError(f"unknown material {name!r}; known: {sorted(MATERIALS)}") from None


class Texture:
    """A seeded texture field for one material in one world."""

    N_WAVES = 12

    def __init__(self, material: Material, seed: int) -> None:
        self.m = material
        rng = np.random.default_rng(seed)
        angles = rng.uniform(0, np.pi, self.N_WAVES)
        freqs = rng.uniform(0.5, 1.5, self.N_WAVES) / max(material.texture_scale_m, 1e-6)
        k = np.stack([np.cos(angles), np.sin(angles)], 1) * freqs[:, None] * 2 * np.pi
        # float32: a texture needs no more, and sin is twice as fast
        self._kx, self._ky = k.T.astype(np.float32)  # (waves,) each
        self._phase = rng.uniform(0, 2 * np.pi, self.N_WAVES).astype(np.float32)[:, None]
        self._plank_seed = int(rng.integers(0, 2**31))

    def albedo(
        self,
        xy: np.ndarray,
        smooth_xy: np.ndarray | None = None,
        extent: np.ndarray | None = None,
    ) -> np.ndarray:
        """Albedo at points ``xy (n, 2)`` in world metres, ``(n,)``.

        ``smooth_xy``: where to evaluate the smooth part of the texture instead (the
        centre of the patch a ray stands for). ``extent (n, 2)``: that patch's size in x
        and y (the widths of uniform boxes with its spread): planks and grout are then
        averaged over the patch around ``smooth_xy`` (the share of each plank, the share
        of grout; grout in x and in y taken as independent), not read at ``xy``."""
        m = self.m
        if extent is not None and smooth_xy is not None:
            return self._area_albedo(smooth_xy, extent)
        out = self._smooth(xy if smooth_xy is None else smooth_xy)
        if m.plank_width_m > 0:
            out *= self._plank_factor(np.floor(xy[:, 1] / m.plank_width_m).astype(np.int64))
        if m.grout_pitch_m > 0:
            u = np.mod(xy, m.grout_pitch_m)
            near = np.minimum(u, m.grout_pitch_m - u).min(axis=1) < 0.5 * m.grout_width_m
            out = np.where(near, m.grout_albedo, out)
        return out

    def _plank_factor(self, plank: np.ndarray) -> np.ndarray:
        """A reproducible factor per plank index without a table: a hash of the index."""
        h = (plank * 2654435761 + self._plank_seed) % 2**32 / 2**32
        return np.exp(self.m.plank_sd * np.sqrt(2) * _erfinv_approx(2 * h - 1))

    def _smooth(self, xy: np.ndarray) -> np.ndarray:
        """The albedo with the smooth texture at ``xy (n, 2)``, no planks or grout."""
        m = self.m
        out = np.full(xy.shape[0], m.albedo)
        if m.texture_sd > 0:
            # waves along the first axis: a (n, 2) @ (2, waves) product and a sum along
            # the short axis are both slow in numpy; outer products are ~3x faster
            x, y = xy.T.astype(np.float32, order="C")
            waves = np.multiply.outer(self._kx, x)
            waves += np.multiply.outer(self._ky, y)
            waves += self._phase
            field = np.sin(waves, out=waves).sum(axis=0) * np.float32(np.sqrt(2.0 / self.N_WAVES))
            out *= np.exp(m.texture_sd * field - 0.5 * m.texture_sd**2)
        return out

    def _area_albedo(self, centre: np.ndarray, extent: np.ndarray) -> np.ndarray:
        m = self.m
        out = self._smooth(centre)
        if m.plank_width_m > 0:
            w = m.plank_width_m
            half = 0.5 * np.maximum(extent[:, 1], 1e-12)
            y0, y1 = centre[:, 1] - half, centre[:, 1] + half
            k0 = np.floor(y0 / w).astype(np.int64)
            # the patch's share in its first plank (patches are narrower than a plank)
            share = np.clip(((k0 + 1) * w - y0) / (y1 - y0), 0.0, 1.0)
            out *= share * self._plank_factor(k0) + (1 - share) * self._plank_factor(k0 + 1)
        if m.grout_pitch_m > 0:
            free = np.ones(centre.shape[0])
            for axis in (0, 1):
                free *= 1.0 - _band_share(
                    centre[:, axis], extent[:, axis], m.grout_pitch_m, m.grout_width_m
                )
            out = m.grout_albedo * (1.0 - free) + out * free
        return out


def _band_share(x: np.ndarray, width: np.ndarray, pitch: float, band: float) -> np.ndarray:
    """The share of ``[x - width / 2, x + width / 2]`` inside bands of width ``band``
    centred on the multiples of ``pitch`` (a point's own value when the width is 0)."""

    def covered(s):  # band length in [-band / 2, s] (up to a constant)
        t = s + 0.5 * band
        n = np.floor(t / pitch)
        return n * band + np.minimum(t - n * pitch, band)

    wide = width > 1e-9
    w = np.where(wide, width, 1.0)
    share = (covered(x + 0.5 * w) - covered(x - 0.5 * w)) / w
    u = np.mod(x, pitch)
    point = (np.minimum(u, pitch - u) < 0.5 * band).astype(np.float64)
    return np.where(wide, share, point)


def diffuse_backscatter(cos_i: np.ndarray, roughness_rad: float, refractive_index: float):
    """Oren-Nayar's backscatter relative to the normal return, times Wolff's Fresnel
    factor when ``refractive_index > 0`` (the module docstring), evaluated exactly."""
    c = np.clip(cos_i, 0.0, 1.0)
    s = roughness_rad**2
    a, b = 1.0 - 0.5 * s / (s + 0.33), 0.45 * s / (s + 0.09)
    out = c + (b / a) * (1.0 - c * c)  # (A cos + B sin^2) / A: the albedo is the normal return
    if refractive_index > 0:
        out = out * fresnel_diffuse(c, refractive_index)
    return out


DIFFUSE_TABLE = 2048
_DIFFUSE_GRID = np.linspace(0.0, 1.0, DIFFUSE_TABLE + 1)


@lru_cache(maxsize=64)
def _diffuse_table(roughness_rad: float, refractive_index: float) -> np.ndarray:
    t = diffuse_backscatter(_DIFFUSE_GRID, roughness_rad, refractive_index)
    t.setflags(write=False)
    return t


@lru_cache(maxsize=64)
def _diffuse_interp(roughness_rad: float, refractive_index: float) -> tuple[np.ndarray, np.ndarray]:
    """The diffuse table with its last value repeated (index ``DIFFUSE_TABLE + 1``, never
    read) and np.interp's slopes between its points (0 after the last)."""
    t = _diffuse_table(roughness_rad, refractive_index)
    fp = np.r_[t, t[-1]]
    slope = np.zeros(DIFFUSE_TABLE + 2)
    slope[:DIFFUSE_TABLE] = (t[1:] - t[:-1]) / (_DIFFUSE_GRID[1:] - _DIFFUSE_GRID[:-1])
    fp.setflags(write=False)
    slope.setflags(write=False)
    return fp, slope


def fresnel_reflectance(cos_t: np.ndarray, n: float) -> np.ndarray:
    """Unpolarised Fresnel reflectance of light arriving at ``arccos(cos_t)`` on an
    interface into relative index ``n`` (total reflection gives 1)."""
    c = np.clip(cos_t, 0.0, 1.0)
    s_t2 = (1.0 - c * c) / (n * n)  # sin^2 of the refracted angle
    ct = np.sqrt(np.clip(1.0 - s_t2, 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        rs = (c - n * ct) / (c + n * ct)
        rp = (ct - n * c) / (ct + n * c)
    out = 0.5 * (rs * rs + rp * rp)
    return np.where(s_t2 >= 1.0, 1.0, np.nan_to_num(out, nan=1.0))


def fresnel_diffuse(cos_i: np.ndarray, n: float) -> np.ndarray:
    """Wolff's factor ``(1 - F(t, n)) (1 - F(t', 1/n))``, ``sin t' = sin t / n``, for
    light entering and leaving at incidence ``t`` (monostatic), relative to ``t = 0``."""
    c = np.clip(cos_i, 0.0, 1.0)
    cos_inside = np.sqrt(1.0 - (1.0 - c * c) / (n * n))
    f0 = ((n - 1.0) / (n + 1.0)) ** 2
    return (
        (1.0 - fresnel_reflectance(c, n))
        * (1.0 - fresnel_reflectance(cos_inside, 1.0 / n))
        / ((1.0 - f0) ** 2)
    )


def _erfinv_approx(x: np.ndarray) -> np.ndarray:
    """Inverse error function (Winitzki's approximation; plenty for a texture)."""
    a = 0.147
    ln = np.log(np.maximum(1.0 - x * x, 1e-12))
    t = 2.0 / (np.pi * a) + 0.5 * ln
    return np.sign(x) * np.sqrt(np.sqrt(t * t - ln / a) - t)
