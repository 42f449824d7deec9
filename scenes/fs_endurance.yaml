name: fs_endurance
description: >
  Formula Student endurance: 22 laps of a 0.93 km closed circuit (about 20.4 km, the FS endurance distance) from a standing start, fuel burning off as it goes. The driver follows the centreline by pure pursuit, at the speed
  of its own quasi-steady speed plan for this car, with traction control and anti-lock.
vehicle: vehicles/fs_car.yaml
dt: 0.004
track: tracks/endurance.yaml
manoeuvre:
  initial_speed: 0.0
  # an electric car's endurance power map: at full attack FS electric cars run their 6-7 kWh packs dry
  # before 22 laps (the shipped fs_ev.yaml at its 80 kW cap: after 17); at 45 kW it finishes with ~3 % left
  electric_power_limit: 45000.0
  sectors:
    - {steer: path, follow_speed_plan: true, exit: {kind: laps, value: 22}}
limits: {max_time: 1800}
trace_hz: 50.0
metrics: [event_time, best_lap_time, mean_lap_time, plan_lap_time, fuel_used, min_speed, time_off_track]
