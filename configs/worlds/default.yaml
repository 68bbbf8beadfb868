# The default world: a table top of solid carpet with the paper's objects on it.
name: default
seed: 0
ambient: 1.0
surface:
  - {material: solid_carpet, rect: [-0.5, -1.0, 3.0, 1.0]}
below: {depth_m: 0.75, material: wood}
obstacles:
  - {type: object, kind: tennis_ball, at: [1.2, 0.25, 0]}
  - {type: object, kind: glove, at: [1.6, -0.3, 40]}
  - {type: object, kind: bottle_cap, at: [2.1, 0.1, 0]}
  - {type: object, kind: chair, at: [0.9, -0.75, 10]}
  - {type: wall, from: [-0.5, 1.0], to: [3.0, 1.0], height_m: 0.8}
robot:
  start: [-0.3, 0.0, 0]   # 0.2 m from the edge behind: room to calibrate ahead
