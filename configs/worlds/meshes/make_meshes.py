"""Writes the small meshes the shipped worlds use (run from anywhere; deterministic).

- ``pyramid.stl``: a square pyramid like the lab's posed-capture target
  (``../shared/data/lcspc-pyramid``): base 0.16 m square centred on the origin, apex
  0.22 m up; closed (4 sides and a base of 2 triangles), binary STL, metres.
- ``ramp.obj``: a wedge 0.30 m long (x), 0.40 m wide (y), rising from 0 at x = -0.15 to
  0.04 m at x = +0.15 (a door threshold ramp); closed, OBJ text, metres.
"""

from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).parent


def pyramid() -> trimesh.Trimesh:
    h, a = 0.22, 0.08
    v = np.array([[-a, -a, 0], [a, -a, 0], [a, a, 0], [-a, a, 0], [0, 0, h]], dtype=float)
    f = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4], [0, 2, 1], [0, 3, 2]])
    return trimesh.Trimesh(v, f, process=False)


def ramp() -> trimesh.Trimesh:
    lx, wy, h = 0.15, 0.20, 0.04
    v = np.array(
        [
            [-lx, -wy, 0], [lx, -wy, 0], [lx, wy, 0], [-lx, wy, 0],  # bottom
            [lx, -wy, h], [lx, wy, h],  # the high edge
        ],
        dtype=float,
    )  # fmt: skip
    f = np.array(
        [
            [0, 2, 1], [0, 3, 2],  # bottom
            [0, 1, 4], [3, 5, 2],  # the two triangular sides
            [1, 2, 5], [1, 5, 4],  # the vertical back
            [0, 4, 5], [0, 5, 3],  # the slope
        ]
    )  # fmt: skip
    return trimesh.Trimesh(v, f, process=False)


if __name__ == "__main__":
    pyramid().export(HERE / "pyramid.stl", file_type="stl")
    ramp().export(HERE / "ramp.obj", file_type="obj", include_normals=False)
    for name in ("pyramid.stl", "ramp.obj"):
        print(name, (HERE / name).stat().st_size, "bytes")
