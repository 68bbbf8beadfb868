"""The world's data model: floor regions, drops, obstacles, light, the robot and its sensors.

Format of a world file (every length in metres, angles in degrees; see ``configs/worlds/``;
read by ``sim.world_loader``)::

    name: kitchen
    seed: 0                      # textures and scattering
    ambient: 1.0                 # room light; 1.0 ~ the real captures' (~183 counts/bin on white)
    surface:                     # walkable regions, later ones on top of earlier ones
      - {material: solid_carpet, rect: [x0, y0, x1, y1]}
      - {material: tile, polygon: [[x, y], ...], z_m: -0.02}   # a divot 2 cm deep
    below: {depth_m: 0.75, material: wood}   # under the edges (a table top); omit: nothing
    obstacles:
      - {type: box, at: [x, y, yaw], size: [length, width, height], material: plastic}
      - {type: cylinder, at: [x, y], radius_m: 0.05, height_m: 0.3, material: metal}
      - {type: sphere, at: [x, y], radius_m: 0.03, material: felt}
      - {type: cable, points: [[x, y], ...], radius_m: 0.003, material: rubber}
      - {type: wall, from: [x, y], to: [x, y], height_m: 1.0, thickness_m: 0.05}
      - {type: object, kind: tennis_ball, at: [x, y, yaw]}   # the paper's objects
      - {type: mesh, file: meshes/pyramid.stl, at: [x, y, yaw], scale: 1.0,
         material: plastic, z_m: 0.0}     # STL or OBJ, file relative to the world file
    scatter:                     # seeded random placement of the paper's objects
      - {kinds: [bottle_cap, fork], count: 5, region: [x0, y0, x1, y1], seed: 1}
    robot: {start: [x, y, yaw], radius_m: 0.17, wheel_base_m: 0.235, wheel_x_m: 0.0,
            caster_x_m: 0.13, max_speed_mps: 0.5, max_accel_mps2: 1.0,
            max_omega_radps: 2.0, clearance_m: 0.01, height_m: 0.09, vibration_deg: 0.3,
            heave_mm: 0.5, pitch_per_accel_deg: 0.5, roll_per_accel_deg: 0.5}   # sim.mount
    frame: {integration_s: 0.23, instants: 5}   # a frame integrates the sensor's path
    sensors:                     # optional; default: three looking forward at -30, 0, +30
      - {name: centre, at: [x, y, z], yaw_deg: 0, pitch_deg: 17.1, roll_deg: 0}

Every obstacle may have a ``name`` (default: its kind and index). A mesh's own
coordinates are metres after ``scale`` (``scale: 0.001`` for a file in millimetres),
z up from the floor, turned by ``yaw`` about its z axis and moved to ``(x, y)`` and
``z_m`` up; at most ``sim.mesh.MAX_TRIANGLES`` triangles.

Sensors: ``at`` is in the robot frame (x forward, y left, z up from the floor; z must be
above the floor). ``pitch_deg`` is how far the sensor's axis points below the horizon;
the default puts the top edge of the field of view parallel to the floor (sensor-facts.md:
the paper's "60 deg incidence" and "top edge parallel" disagree; the top-edge reading is
used). ``roll_deg`` is the package's roll about its optical axis as defined in
``drivers/tmf8820/zones.py`` (the one zone table): roll 0 is the datasheet layout, and
the lab's boards are mounted at ``roll_deg: -90``; it must be within [-360, 360].

The robot: its footprint is a circle of ``radius_m``; it stands on its two drive wheels
(contact points ``wheel_x_m`` ahead of the centre, ``wheel_base_m / 2`` to each side) and
a caster ``caster_x_m`` ahead. It falls when one of those three points is over no
surface or over a drop deeper than ``clearance_m``; it collides when its footprint
touches a part reaching above ``clearance_m`` (and starting below ``height_m``), or when
a point of its outline is over a floor raised more than ``clearance_m``.

Refused with ``ConfigError`` naming the file and the key: unknown keys, bad types and
ranges, zero or negative sizes, non-finite numbers, inverted rectangles, more than
``MAX_SCATTER`` scattered objects, coordinates beyond ``BOUND_M``; and by ``load_world``
(files), a robot that starts with a contact point off the surface or over a drop, or
inside an obstacle. ``World.to_dict()`` round-trips exactly through ``load_world_dict``.

This module is the world's public face: the data model (``sim.world_model``), the loader
(``sim.world_loader``: ``load_world``, ``load_world_dict``), the object catalogue
(``paper_object``, ``OBJECT_KINDS``) and the footprints (``sim.space``), re-exported for
the modules that import them from here. Dependencies point one way: the loader imports
the model, and only this module imports both.
"""

from sim.objects import OBJECT_KINDS, paper_object
from sim.space import OBSTACLE_CATEGORY, ROBOT_CATEGORY
from sim.space import footprint as _footprint
from sim.world_loader import load_world, load_world_dict
from sim.world_model import (
    Obstacle,
    Region,
    RobotSpec,
    SensorMount,
    World,
    default_mounts,
)

__all__ = [
    "OBJECT_KINDS",
    "OBSTACLE_CATEGORY",
    "ROBOT_CATEGORY",
    "Obstacle",
    "Region",
    "RobotSpec",
    "SensorMount",
    "World",
    "_footprint",
    "default_mounts",
    "load_world",
    "load_world_dict",
    "paper_object",
]
