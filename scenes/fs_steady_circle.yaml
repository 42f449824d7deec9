name: fs_steady_circle
description: >
  ISO 4138 steady-state circular test, constant radius: the FS car follows a 30 m radius circle
  while its speed rises slowly (0.25 m/s per second) from 5 m/s; the understeer gradient is the
  slope of (road-wheel angle - L r / v) against lateral acceleration between 0.1 and 0.5 g.
vehicle: vehicles/fs_car.yaml
dt: 0.001
road: {profile: flat}
manoeuvre:
  initial_speed: 5.0
  circle: {radius: 30.0, direction: left}
  sectors:
    - {steer: path, speed: 5.0, speed_ramp: 0.25, exit: {kind: time, value: 40.0}}
limits: {max_time: 45.0}
metrics: [understeer_gradient_deg_per_g, max_lateral_accel, max_roll, max_slip_angle, min_wheel_load]
