"""Materials: albedo near the sensor's 940 nm, a seeded spatial texture, a specular lobe.

Albedos are relative to the white calibration plane of the real captures (``white`` = 1).
The floor materials mirror the paper's five surfaces; the object materials its objects'.
Textures are smooth random fields (a sum of seeded plane waves) with their own length
scale, plus the structure a surface has: tile grout lines, wood planks. Vectorised:
``albedo(material, xy)`` for any number of points.
"""

from __future__ import annotations

from dataclasses import dataclass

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


MATERIALS: dict[str, Material] = {
    m.name: m
    for m in [
        Material("white", 1.0),
        # the paper's five floor surfaces
        Material("white_paper", 0.9, texture_sd=0.03, texture_scale_m=0.02),
        Material("patterned_carpet", 0.45, texture_sd=0.45, texture_scale_m=0.03),
        Material("solid_carpet", 0.35, texture_sd=0.08, texture_scale_m=0.01),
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
        ),
        # object materials
        Material("plastic", 0.7, specular=0.2, specular_exp=30.0),
        Material("rubber", 0.08),
        Material("metal", 0.5, specular=1.5, specular_exp=80.0),
        Material("fabric", 0.5, texture_sd=0.1, texture_scale_m=0.01),
        Material("felt", 0.6, texture_sd=0.05, texture_scale_m=0.005),
        Material("painted_wall", 0.8, texture_sd=0.02, texture_scale_m=0.2),
        Material("dark_floor", 0.1, texture_sd=0.05, texture_scale_m=0.05),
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

    def albedo(self, xy: np.ndarray) -> np.ndarray:
        """Albedo at points ``xy (n, 2)`` in world metres, ``(n,)``."""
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
        if m.plank_width_m > 0:
            plank = np.floor(xy[:, 1] / m.plank_width_m).astype(np.int64)
            # a reproducible per-plank factor without a table: hash the plank index
            h = (plank * 2654435761 + self._plank_seed) % 2**32 / 2**32
            out *= np.exp(m.plank_sd * np.sqrt(2) * _erfinv_approx(2 * h - 1))
        if m.grout_pitch_m > 0:
            u = np.mod(xy, m.grout_pitch_m)
            near = np.minimum(u, m.grout_pitch_m - u).min(axis=1) < 0.5 * m.grout_width_m
            out = np.where(near, m.grout_albedo, out)
        return out


def _erfinv_approx(x: np.ndarray) -> np.ndarray:
    """Inverse error function (Winitzki's approximation; plenty for a texture)."""
    a = 0.147
    ln = np.log(np.maximum(1.0 - x * x, 1e-12))
    t = 2.0 / (np.pi * a) + 0.5 * ln
    return np.sign(x) * np.sqrt(np.sqrt(t * t - ln / a) - t)
