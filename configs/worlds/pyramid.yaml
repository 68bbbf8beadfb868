# Triangle meshes as obstacles: the lab's pyramid (as in the posed captures) and a
# threshold ramp, on white paper. The meshes are written by meshes/make_meshes.py.
name: pyramid
seed: 3
ambient: 1.0
surface:
  - {material: white_paper, rect: [-1.5, -1.0, 2.5, 1.0]}
obstacles:
  - {type: mesh, name: pyramid, file: meshes/pyramid.stl, at: [0.9, 0.0, 20], material: plastic}
  - {type: mesh, name: ramp, file: meshes/ramp.obj, at: [1.6, -0.5, 0], scale: 1.0, material: wood}
  - {type: object, kind: tennis_ball, at: [1.5, 0.45, 0]}
robot:
  start: [-0.8, 0.0, 0]   # calibration (0.56 m ahead) clear of the pyramid
