# Benchmark world (tests/benchmarks/bench_false_stops.py --only turn): an open floor of
# white_paper that ends in a table edge 3 m ahead of the start (0.75 m drop), 100 m away in
# every other direction. The robot turns at the edge and drives on over the same floor,
# at places and headings its calibration drive did not see: every avoidance away from
# the edge is a false one.
name: turn_white_paper
seed: 0
surface:
  - {material: white_paper, rect: [-100.0, -100.0, 3.0, 100.0]}
below: {depth_m: 0.75, material: solid_carpet}
robot: {start: [0.0, 0.0, 0]}
