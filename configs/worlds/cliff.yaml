# The paper's cliff experiment: the edge of a wooden table ahead of the robot.
name: cliff
seed: 1
surface:
  - {material: wood, rect: [-1.4, -0.6, 0.8, 0.6]}   # room behind the start to turn
below: {depth_m: 0.75, material: solid_carpet}
robot:
  # calibration (0.56 m, 0.75 m if it is extended once) stays clear of the edge: the
  # sensors see ~0.7 m ahead of the centre, and a deviation in view stops calibration
  start: [-0.95, 0.0, 0]
