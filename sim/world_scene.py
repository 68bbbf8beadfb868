"""A world's solids as the ray caster's primitives (``sim.geometry.Scene``)."""

from __future__ import annotations

import numpy as np

from sim.geometry import Scene


def build_scene(world) -> Scene:
    """The ``Scene`` of ``world``: its floor regions, the plane below the edges, and every
    obstacle part (meshes go to ``Scene.meshes`` as world-coordinate triangles)."""
    s = Scene()
    for r in world.regions:
        s.regions.append((r.z_m, r.polygon, s.material_index(r.material)))
    if world.below is not None:
        s.below = (-world.below[0], s.material_index(world.below[1]))
    for ob in world.obstacles:
        for p in ob.parts:
            m = s.material_index(p.material)
            if p.kind == "box":
                s.boxes.append((*p.values, m))
            elif p.kind == "cylinder":
                s.cylinders.append((*p.values, m))
            elif p.kind == "sphere":
                s.spheres.append((*p.values, m))
            elif p.kind == "mesh":
                s.meshes.append((p.triangles, m))
            else:
                a, b, r = p.values
                s.capsules.append((np.array(a), np.array(b), r, m))
    return s
