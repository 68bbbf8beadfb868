# The paper's cliff experiment: the edge of a wooden table ahead of the robot.
name: cliff
seed: 1
surface:
  - {material: wood, rect: [-0.9, -0.6, 0.8, 0.6]}   # room behind the start to turn
below: {depth_m: 0.75, material: solid_carpet}
robot:
  start: [-0.45, 0.0, 0]   # calibration (0.56 m ahead) stays clear of the edge
