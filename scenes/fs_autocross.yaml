name: fs_autocross
description: >
  Formula Student autocross: open sprint (about 0.86 km): slaloms, hairpins, chicanes and sweepers; standing start, one run. The driver follows the centreline by pure pursuit, at the speed
  of its own quasi-steady speed plan for this car, with traction control and anti-lock.
vehicle: vehicles/fs_car.yaml
dt: 0.005
track: tracks/autocross.yaml
manoeuvre:
  initial_speed: 0.0
  sectors:
    - {steer: path, follow_speed_plan: true, exit: {kind: laps, value: 1}}
limits: {max_time: 150}
trace_hz: 50.0
metrics: [event_time, plan_lap_time, sector_1_time, sector_2_time, sector_3_time, min_speed, max_lateral_accel, time_off_track]
