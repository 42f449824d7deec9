name: thesis_slalom
description: >
  The thesis's 8-sector slalom ("Path Creation and Following"): accelerate along x for 300 m, brake
  to 25 m/s and hold it to 340 m; then steer 15 deg right/left alternately between y = +5 m and
  y = -5 m (turns hold a yaw limit of 30 deg / 15 deg), return to the x-axis, accelerate to
  x = 1500 m and brake until the speed is below 1 m/s.
vehicle: vehicles/thesis_car.yaml
dt: 0.003
road: {profile: flat}
manoeuvre:
  initial_speed: 5.0
  sectors:
    - {steer: line, throttle: 1.0, exit: {kind: x_above, value: 300.0}}
    - {steer: line, speed: 25.0, exit: {kind: x_above, value: 340.0}}
    - {steer: fixed, steer_deg: 15.0, yaw_limit_deg: 30.0, throttle: 1.0, exit: {kind: y_above, value: 5.0}}
    - {steer: fixed, steer_deg: -15.0, yaw_limit_deg: 15.0, throttle: 1.0, exit: {kind: y_below, value: -5.0}}
    - {steer: fixed, steer_deg: 15.0, yaw_limit_deg: 30.0, throttle: 1.0, exit: {kind: y_above, value: 5.0}}
    - {steer: fixed, steer_deg: -15.0, yaw_limit_deg: 15.0, throttle: 1.0, exit: {kind: y_below, value: -5.0}}
    - {steer: fixed, steer_deg: 15.0, yaw_limit_deg: 30.0, throttle: 1.0, exit: {kind: y_above, value: -4.0}}
    - {steer: line, throttle: 1.0, exit: {kind: x_above, value: 1500.0}}
    - {steer: line, brake: 1.0, exit: {kind: speed_below, value: 1.0}}
limits: {max_time: 120.0}
metrics: [event_time, top_speed, max_lateral_accel, min_wheel_load, max_wheel_load, max_roll, max_drift]
