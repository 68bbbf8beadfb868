"""Emulated frames of one sensor before known geometry, and the truth of each zone's range.

A sensor of the default mount (10 cm up, the top edge of the view level) at the origin
looking along +x, over a carpet floor; a scene adds a wall, a box, a table edge or a divot
at a known distance. The truth per zone is the zone's centre ray cast into the scene
(``sim.geometry.Scene.cast``): for an extra return, where that ray meets what is not the
floor, when it meets it before the clear floor; for a missing return, where the clear
floor would have been. Uses only the simulator's public API.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from drivers.tmf8820.zones import zone_centres_deg
from sim.emulator import Pose, TMF8820Emulator, rotation_ypr
from sim.optics import default_optics
from sim.world import load_world_dict

FLOOR = [{"material": "solid_carpet", "rect": [-2.0, -2.0, 6.0, 2.0]}]
HEIGHT_M, PITCH_DEG = 0.10, 17.1


def scene_dict(kind: str | None, at_m: float, x0: float = 0.0) -> dict:
    """A world ``kind`` (None: the clear floor) with its feature at x = ``x0 + at_m``."""
    at_m = x0 + at_m
    d: dict = {"seed": 3, "surface": FLOOR, "obstacles": [], "robot": {"start": [-1, 0, 0]}}
    if kind == "wall":
        d["obstacles"] = [
            {"type": "wall", "from": [at_m, -1.0], "to": [at_m, 1.0], "height_m": 1.0}
        ]
    elif kind == "box":
        d["obstacles"] = [
            {
                "type": "box",
                "at": [at_m + 0.05, 0.0, 0],
                "size": [0.1, 0.3, 0.12],
                "material": "plastic",
            }
        ]
    elif kind == "post":  # 5 x 5 cm, 30 cm tall, right of the centre line: one column sees it
        d["obstacles"] = [
            {"type": "box", "at": [at_m, -0.06, 0], "size": [0.05, 0.05, 0.3], "material": "plastic"}
        ]
    elif kind == "cliff":
        d["surface"] = [{"material": "solid_carpet", "rect": [-2.0, -2.0, at_m, 2.0]}]
        d["below"] = {"depth_m": 0.75, "material": "wood"}
    elif kind == "divot":
        d["surface"] = [
            *FLOOR,
            {"material": "solid_carpet", "rect": [at_m, -1.0, 3.0, 1.0], "z_m": -0.03},
        ]
    elif kind is not None:
        raise ValueError(kind)
    return d


def frames(
    kind: str | None, at_m: float, n: int, seed: int, rays: int = 36, halo: bool = True
) -> np.ndarray:
    """``(n, 9, 128)`` histograms, each at its own place on the floor (its own texture),
    with its own noise draw and a little vibration; the feature ``at_m`` ahead of each.
    ``halo=False``: optics without the halo (``Optics.spread`` = 0)."""
    optics = default_optics() if halo else dataclasses.replace(default_optics(), spread=0.0)
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        x0 = float(rng.uniform(-1.0, 1.0))
        scene = load_world_dict(scene_dict(kind, at_m, x0)).scene()
        emu = TMF8820Emulator(scene, rays_per_zone=rays, seed=seed * 100_003 + i, optics=optics)
        dy, dp, dr = rng.normal(0.0, math.radians(0.3), 3)
        p = Pose(np.array([x0, 0.0, HEIGHT_M]), rotation_ypr(dy, math.radians(PITCH_DEG) + dp, dr))
        out.append(emu.render([p], names=["s"])[0].histograms)
    return np.stack(out)


def centre_rays() -> np.ndarray:
    """``(9, 3)`` unit directions of the zones' centre rays in the world (no vibration)."""
    c = np.radians(zone_centres_deg(0.0))
    d = np.stack(
        [np.cos(c[:, 1]) * np.cos(c[:, 0]), np.cos(c[:, 1]) * np.sin(c[:, 0]), np.sin(c[:, 1])],
        axis=1,
    )
    return d @ rotation_ypr(0.0, math.radians(PITCH_DEG)).T


def truth(kind: str, at_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Per zone the true range (m, along the centre ray) of the deviation and whether the
    centre ray sees it (``(9,)`` each)."""
    d = centre_rays()
    o = np.tile([0.0, 0.0, HEIGHT_M], (9, 1))
    clear = load_world_dict(scene_dict(None, at_m)).scene().cast(o, d).t
    there = load_world_dict(scene_dict(kind, at_m)).scene().cast(o, d).t
    if kind in ("wall", "box"):
        return there, there < clear - 0.02
    return clear, there > clear + 0.02
