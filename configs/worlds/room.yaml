# A 5 m x 4 m room with walls: solid carpet with a patterned rug, two chairs, a partition
# wall, and the paper's small objects scattered on the floor (seeded).
name: room
seed: 5
ambient: 1.0
surface:
  - {material: solid_carpet, rect: [-2.5, -2.0, 2.5, 2.0]}
  - {material: patterned_carpet, rect: [0.4, -1.2, 1.9, -0.1]}
obstacles:
  - {type: wall, name: north_wall, from: [-2.5, 2.0], to: [2.5, 2.0], height_m: 2.4}
  - {type: wall, name: south_wall, from: [-2.5, -2.0], to: [2.5, -2.0], height_m: 2.4}
  - {type: wall, name: east_wall, from: [2.5, -2.0], to: [2.5, 2.0], height_m: 2.4}
  - {type: wall, name: west_wall, from: [-2.5, -2.0], to: [-2.5, 2.0], height_m: 2.4}
  - {type: object, kind: wall, name: partition, at: [0.3, 1.25, 0]}
  - {type: object, kind: chair, at: [1.6, 1.2, 15]}
  - {type: object, kind: chair, at: [-1.7, -1.3, -20]}
  - {type: object, kind: tennis_ball, at: [0.9, 0.2, 0]}
  - {type: object, kind: glove, at: [-0.6, 1.1, 60]}
  - {type: object, kind: cable, at: [1.3, -1.5, 10]}
  - {type: box, name: bin, at: [2.2, -1.7, 0], size: [0.3, 0.3, 0.45], material: plastic}
scatter:
  - {kinds: [bottle_cap, fork, sd_card, tennis_ball, glove], count: 8,
     region: [-2.2, -1.8, 2.2, 1.8], seed: 11}
robot:
  start: [-1.8, 0.3, 0]
