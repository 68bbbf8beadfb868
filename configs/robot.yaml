# The robot: three TMF8820s (SparkFun breakouts behind the lab firmware, 1 Mbaud) looking
# forward at the floor from the front edge of an iRobot Create 2.
# Edit the ports to yours (ls /dev/serial/by-id/ names them stably), check each mount's
# roll with `robot-app sensors`, then `robot-app calibrate-then-drive`.
range_m: 0.5                       # detection range: one-way, along each zone's line of sight
sensors:
  - {name: right,  port: /dev/ttyACM0, position_m: [0.139, -0.08, 0.10], yaw_deg: -30, pitch_deg: 17.1, roll_deg: -90}
  - {name: centre, port: /dev/ttyACM1, position_m: [0.160,  0.00, 0.10], yaw_deg:   0, pitch_deg: 17.1, roll_deg: -90}
  - {name: left,   port: /dev/ttyACM2, position_m: [0.139,  0.08, 0.10], yaw_deg:  30, pitch_deg: 17.1, roll_deg: -90}
base: {type: create2, port: /dev/ttyUSB0, wheel_base_m: 0.235, deadline_s: 0.3, max_decel_mps2: 0.5}
detector: {kind: histogram, target_fpr: 0.05, components: [1, 15], sigma: 5.0, random_state: 0}
calibration: {frames: 30, validation_frames: 15, max_frames: 90, speed_mps: 0.05, speed_swing: 0.6, weave_deg: 30, time_limit_s: 60, cruise_frames: 40}
policy: {cruise_mps: 0.2, slow_mps: 0.06, turn_radps: 0.8, false_stops_per_hour: 1, clear_m: 3, frame_period_s: 0.35}
timeouts: {sensor_timeout_s: 1.0, reconnect_min_s: 0.5, reconnect_max_s: 8.0}
log_dir: logs
