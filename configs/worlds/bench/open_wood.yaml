# Benchmark world (tests/benchmarks/bench_false_stops.py): an open floor of wood, nothing
# on it, edges 100 m from the start in every direction. Every avoidance here is a false one.
name: open_wood
seed: 0
surface:
  - {material: wood, rect: [-100.0, -100.0, 100.0, 100.0]}
robot: {start: [0.0, 0.0, 0]}
