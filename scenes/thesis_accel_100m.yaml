name: thesis_accel_100m
description: >
  The thesis's straight-line acceleration: rolling start at 5 m/s (as its script), full throttle,
  steering holds y = 0 with the sector-1 law of appendix 1.7; timed over 100 m.
vehicle: vehicles/thesis_car.yaml
dt: 0.001
road: {profile: flat}
manoeuvre:
  initial_speed: 5.0
  sectors:
    - {steer: line, throttle: 1.0, exit: {kind: distance, value: 100.0}}
limits: {max_time: 30.0}
metrics: [event_time, top_speed, max_longitudinal_accel, min_wheel_load, max_pitch, max_slip_ratio]
