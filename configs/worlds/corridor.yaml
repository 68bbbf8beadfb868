# A corridor 8 m long and 1.2 m wide, closed at both ends: tile floor with a 3 cm drain
# divot, a chair against one wall, and the paper's objects along the way.
name: corridor
seed: 6
ambient: 1.0
surface:
  - {material: tile, rect: [-0.6, -0.6, 7.6, 0.6]}
  - {material: tile, rect: [5.0, 0.2, 5.3, 0.55], z_m: -0.03}
obstacles:
  - {type: wall, name: left_wall, from: [-0.6, 0.6], to: [7.6, 0.6], height_m: 2.4}
  - {type: wall, name: right_wall, from: [-0.6, -0.6], to: [7.6, -0.6], height_m: 2.4}
  - {type: wall, name: near_end, from: [-0.6, -0.6], to: [-0.6, 0.6], height_m: 2.4}
  - {type: wall, name: far_end, from: [7.6, -0.6], to: [7.6, 0.6], height_m: 2.4}
  - {type: object, kind: bottle_cap, at: [1.2, -0.15, 0]}
  - {type: object, kind: fork, at: [1.9, 0.25, 80]}
  - {type: object, kind: tennis_ball, at: [2.7, -0.3, 0]}
  - {type: object, kind: sd_card, at: [3.3, 0.1, 30]}
  - {type: object, kind: chair, at: [4.2, 0.3, 0]}
  - {type: object, kind: glove, at: [6.1, -0.25, 120]}
  - {type: cable, name: extension_cord, points: [[6.8, -0.55], [6.9, -0.1], [6.75, 0.3], [6.9, 0.55]]}
robot:
  start: [-0.35, 0.0, 0]   # calibration (0.56 m ahead) clear of the bottle cap
