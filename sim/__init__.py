"""The 2D world and what the sensors would see in it.

``world`` (YAML -> scene + pymunk space), ``materials``, ``geometry`` (numpy ray casting),
``zones`` (the TMF8820's zones as rays), ``optics`` (the emulator's fitted constants, a
frozen value read from ``optics_tmf8820.json``), ``emulator`` (rays -> histograms),
``robot`` (differential drive in pymunk), ``env`` (reset/step for the runner).
May import ``drivers`` (Frame, protocol); never ``robot_app``.
"""

from sim.emulator import emulate_plane

__all__ = ["emulate_plane"]
