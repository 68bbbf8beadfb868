# The paper's five floor surfaces side by side, with a divot and scattered objects.
name: floors
seed: 2
ambient: 1.0
surface:
  - {material: white_paper, rect: [-1.0, -1.0, 1.0, 1.0]}
  - {material: patterned_carpet, rect: [1.0, -1.0, 2.5, 1.0]}
  - {material: solid_carpet, rect: [2.5, -1.0, 4.0, 1.0]}
  - {material: tile, rect: [4.0, -1.0, 5.5, 1.0]}
  - {material: wood, rect: [5.5, -1.0, 7.0, 1.0]}
  - {material: tile, rect: [4.6, 0.3, 4.9, 0.6], z_m: -0.03}
scatter:
  - {kinds: [bottle_cap, cable, fork, glove, sd_card, tennis_ball], count: 12, region: [0.5, -0.9, 6.5, 0.9], seed: 7}
robot:
  start: [-0.4, 0.0, 0]   # calibration (0.56 m ahead) stays on the paper
