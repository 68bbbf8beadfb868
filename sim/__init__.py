"""The 2D world and what the sensors would see in it.

``world`` (YAML -> scene + pymunk space), ``materials``, ``geometry`` (numpy ray casting),
``zones`` (the TMF8820's optics and calibration), ``emulator`` (rays -> histograms),
``robot`` (differential drive in pymunk), ``env`` (reset/step for the runner).
May import ``drivers`` (Frame, protocol); never ``robot_app``.
"""

from sim.emulator import emulate_plane

__all__ = ["emulate_plane"]
