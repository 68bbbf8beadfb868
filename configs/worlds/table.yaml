# A wooden table top 3 m x 2 m with an edge on every side (the paper's cliff, all round),
# 0.75 m above a carpet, with the paper's small objects on it.
name: table
seed: 4
ambient: 1.0
surface:
  - {material: wood, rect: [-1.5, -1.0, 1.5, 1.0]}
below: {depth_m: 0.75, material: solid_carpet}
obstacles:
  - {type: object, kind: tennis_ball, at: [0.1, 0.15, 0]}
  - {type: object, kind: glove, at: [0.8, -0.55, 35]}
  - {type: object, kind: bottle_cap, at: [-0.2, -0.6, 0]}
  - {type: object, kind: fork, at: [0.9, 0.5, 70]}
  - {type: object, kind: sd_card, at: [-0.6, 0.55, 20]}
  - {type: object, kind: cable, at: [0.3, -0.1, 100]}
  - {type: box, name: book, at: [-1.05, -0.6, 10], size: [0.24, 0.17, 0.04], material: fabric}
robot:
  start: [-1.25, 0.0, 0]   # calibration (0.56 m ahead) stays clear of the ball
