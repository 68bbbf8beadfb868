# The paper's cliff experiment: the edge of a wooden table ahead of the robot.
name: cliff
seed: 1
surface:
  - {material: wood, rect: [-0.5, -0.6, 0.8, 0.6]}
below: {depth_m: 0.75, material: solid_carpet}
robot:
  start: [-0.45, 0.0, 0]   # calibration (0.56 m ahead) stays clear of the edge
