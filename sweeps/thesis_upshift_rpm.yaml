# The thesis's second study (Erwood 2013): 100 m time against the upshift engine speed,
# 7500 to 9500 rpm every 250 rpm, with a 70 kg driver.
name: thesis_upshift_rpm
description: 100 m acceleration time vs upshift rpm (7500-9500), thesis car, 70 kg driver
scenes: [../scenes/thesis_accel_100m.yaml]
factors:
  - {path: vehicle.powertrain.upshift_rpm, range: [7500, 9500], step: 250}
derived:
  - {path: vehicle.mass.driver, expr: "70"}
  # the schema needs the downshift target below the upshift point; it does not matter on a straight
  - {path: vehicle.powertrain.downshift_target_rpm, expr: "min(8500, upshift_rpm - 500)"}
design: {method: full_factorial}
metrics: [event_time, top_speed, max_longitudinal_accel, max_pitch, min_wheel_load, max_slip_ratio]
