# Monte-Carlo of manufacturing tolerances and driver variation on the FS car over the endurance
# event (22 laps, about 20 km, ~1300 s simulated per car): masses, CG position and spring rates
# scattered about their nominal values. 128 cars take about 10 minutes on 2 cores (a car needs
# ~9 core-seconds); raise design.n on a bigger machine or a Dask cluster (--scheduler).
name: fs_tolerances_endurance_mc
description: FS car manufacturing tolerances (mass, CG, spring rates) and driver mass, Monte-Carlo, 22-lap endurance
scenes: [../scenes/fs_endurance.yaml]
factors:
  - {path: vehicle.mass.sprung, distribution: {normal: {sd: 2.0}}}
  - {path: vehicle.mass.driver, distribution: {truncnorm: {mean: 75.0, sd: 8.0, lo: 55.0, hi: 100.0}}}
  - {path: vehicle.cg.x, distribution: {normal: {sd: 0.01}}}
  - {path: vehicle.cg.z, distribution: {truncnorm: {sd: 0.005, lo: 0.275, hi: 0.305}}}
  - {path: vehicle.suspension.front.spring_rate, distribution: {uniform: {lo: 24700.0, hi: 27300.0}}}
  - {path: vehicle.suspension.rear.spring_rate, distribution: {uniform: {lo: 28500.0, hi: 31500.0}}}
  - {path: vehicle.tyre.tcc, distribution: {triangular: {lo: 0.97, hi: 1.02}}}
design: {method: monte_carlo, n: 128, seed: 7}
metrics: [event_time, best_lap_time, mean_lap_time, plan_lap_time, fuel_used, min_speed, time_off_track, max_lateral_accel]
