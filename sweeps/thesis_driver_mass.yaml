# The thesis's first study (Erwood 2013): 100 m time of the thesis car against driver mass,
# 0 to 120 kg every 10 kg, everything else as in the thesis's script.
name: thesis_driver_mass
description: 100 m acceleration time vs driver mass (0-120 kg), thesis car
scenes: [../scenes/thesis_accel_100m.yaml]
factors:
  - {path: vehicle.mass.driver, range: [0, 120], step: 10}
design: {method: full_factorial}
metrics: [event_time, top_speed, max_longitudinal_accel, max_pitch, min_wheel_load, max_slip_ratio]
