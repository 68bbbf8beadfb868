"""The 2D world and what the sensors would see in it.

``world`` (the data model; ``world_loader`` reads YAML, ``objects`` the paper's objects,
``parts`` the solids, ``mesh`` STL/OBJ meshes, ``world_scene`` the ray caster's scene,
``space`` the pymunk footprints), ``materials``, ``geometry`` (numpy ray casting),
``zones`` (the TMF8820's zones as rays), ``optics`` (the emulator's fitted constants, a
frozen value read from ``optics_tmf8820.json``), ``emulator`` (rays -> histograms),
``robot`` (differential drive in pymunk), ``incidents`` (falls and collisions), ``env``
(Gymnasium-style reset/step for the runner), ``backends`` (the drivers' sensor and base
interfaces over one ``SimEnv``). May import ``drivers``; never ``robot_app``.
Importing the package loads nothing else: ``emulate_plane`` is imported on first use.
"""

__all__ = ["emulate_plane"]


def __getattr__(name: str):
    if name == "emulate_plane":
        from sim.emulator import emulate_plane

        return emulate_plane
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
