name: fs_skidpad
description: >
  Formula Student skidpad: the rules' figure of eight: entry, two right laps, two left laps, exit; the score is the mean of the second right and second left lap. The driver follows the centreline by pure pursuit, at the speed
  of its own quasi-steady speed plan for this car, with traction control and anti-lock.
vehicle: vehicles/fs_car.yaml
dt: 0.01
track: tracks/skidpad.yaml
manoeuvre:
  initial_speed: 0.0
  sectors:
    - {steer: path, follow_speed_plan: true, exit: {kind: laps, value: 1}}
limits: {max_time: 60}
trace_hz: 50.0
metrics: [skidpad_time, event_time, plan_lap_time, max_lateral_accel, max_slip_angle, time_off_track]
