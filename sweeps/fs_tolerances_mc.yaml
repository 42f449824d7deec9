# Monte-Carlo of manufacturing tolerances and driver variation on the FS car, acceleration event:
# masses, CG position and spring rates scattered about their nominal values (means default to the
# vehicle file's). 20 000 cars (about a minute on 2 cores); the same tolerances over the 22-lap
# endurance are in fs_tolerances_endurance_mc.yaml. tests/test_sweep_soak.py runs this one.
name: fs_tolerances_mc
description: FS car manufacturing tolerances (mass, CG, spring rates) and driver mass, Monte-Carlo, acceleration event
scenes: [../scenes/fs_accel_75m.yaml]
factors:
  - {path: vehicle.mass.sprung, distribution: {normal: {sd: 2.0}}}
  - {path: vehicle.mass.driver, distribution: {truncnorm: {mean: 75.0, sd: 8.0, lo: 55.0, hi: 100.0}}}
  - {path: vehicle.cg.x, distribution: {normal: {sd: 0.01}}}
  - {path: vehicle.cg.z, distribution: {truncnorm: {sd: 0.005, lo: 0.275, hi: 0.305}}}
  - {path: vehicle.suspension.front.spring_rate, distribution: {uniform: {lo: 24700.0, hi: 27300.0}}}
  - {path: vehicle.suspension.rear.spring_rate, distribution: {uniform: {lo: 28500.0, hi: 31500.0}}}
  - {path: vehicle.tyre.tcc, distribution: {triangular: {lo: 0.97, hi: 1.02}}}
design: {method: monte_carlo, n: 20000, seed: 7}
metrics: [event_time, top_speed, max_longitudinal_accel, max_pitch, min_wheel_load, max_slip_ratio]
