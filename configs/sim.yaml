# The simulated robot: three TMF8820s on the front edge (the world file gives their
# mounts), a differential-drive base. `robot-app sim` reads this file by default.
range_m: 0.5                 # detection range, one-way along each zone's line of sight
detector: {kind: histogram, target_fpr: 0.05, components: [1, 15], sigma: 5.0, random_state: 0}
calibration: {frames: 30, validation_frames: 15, max_frames: 90, speed_mps: 0.05, speed_swing: 0.6, weave_deg: 30, time_limit_s: 60, cruise_frames: 40}
policy:
  cruise_mps: 0.2
  slow_mps: 0.06
  turn_radps: 0.8
  false_stops_per_hour: 1    # the budget: false stops an hour on clear floor (README)
  clear_m: 3
timeouts: {sensor_timeout_s: 1.0}
log_dir: logs
sim: {world: configs/worlds/default.yaml, seed: 0, duration_s: 60, rays_per_zone: 256, sensor_rate_hz: 4.0}
