"""The paper's eight obstacles (Fig. 5) as solids at their real sizes."""

from __future__ import annotations

import math

import numpy as np

from drivers.errors import ConfigError
from sim.parts import Part, box, cable

OBJECT_KINDS = ("bottle_cap", "cable", "chair", "fork", "glove", "sd_card", "tennis_ball", "wall")


def paper_object(kind: str, x: float, y: float, yaw_deg: float = 0.0) -> list[Part]:
    """The parts of object ``kind`` (one of ``OBJECT_KINDS``) standing at ``(x, y)``."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))

    def at(u, v):
        return x + c * u - s * v, y + s * u + c * v

    if kind == "bottle_cap":
        return [Part("cylinder", (x, y, 0.015, 0.0, 0.012), "plastic")]
    if kind == "sd_card":
        return [box(x, y, yaw_deg, 0.032, 0.024, 0.0, 0.0021, "plastic")]
    if kind == "fork":
        return [box(x, y, yaw_deg, 0.19, 0.025, 0.0, 0.012, "metal")]
    if kind == "glove":
        return [box(x, y, yaw_deg, 0.24, 0.11, 0.0, 0.03, "fabric")]
    if kind == "tennis_ball":
        return [Part("sphere", (x, y, 0.0335, 0.0335), "felt")]
    if kind == "cable":
        u = np.linspace(-0.25, 0.25, 9)
        pts = [at(a, 0.04 * math.sin(12 * a)) for a in u]
        return cable(pts, 0.0035, "rubber")
    if kind == "chair":
        legs = [
            Part("cylinder", (*at(du, dv), 0.012, 0.0, 0.45), "metal")
            for du in (-0.2, 0.2)
            for dv in (-0.2, 0.2)
        ]
        return [*legs, box(x, y, yaw_deg, 0.44, 0.44, 0.43, 0.47, "plastic")]
    if kind == "wall":
        return [box(x, y, yaw_deg + 90.0, 1.5, 0.05, 0.0, 1.0, "painted_wall")]
    raise ConfigError(f"unknown object kind {kind!r}; known: {list(OBJECT_KINDS)}")
