# Downforce x CG height x final drive of the FS car, a Latin hypercube scored on acceleration,
# skidpad, autocross and the steady-state circle together (one design point = the same car on
# every scene, so the report can trade the events off against each other).
name: fs_aero_cg_gearing_lhs
description: FS car, CL.A x CG height x final drive, Latin hypercube over acceleration, skidpad, autocross and a constant-radius circle
scenes:
  - ../scenes/fs_accel_75m.yaml
  - ../scenes/fs_skidpad.yaml
  - ../scenes/fs_autocross.yaml
  - ../scenes/fs_steady_circle.yaml
factors:
  - {path: vehicle.aero.cl_area, name: cla, range: [1.5, 4.5]}
  - {path: vehicle.cg.z, name: cg_height, range: [0.25, 0.34]}
  - {path: vehicle.powertrain.final_drive, name: final_drive, range: [2.8, 3.8]}
design: {method: lhs, n: 128, seed: 2024}
metrics: [event_time, skidpad_time, top_speed, max_longitudinal_accel, understeer_gradient_deg_per_g,
          max_lateral_accel, max_roll, min_wheel_load, min_speed, time_off_track]
