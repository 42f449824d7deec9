# Throughput benchmark (python -m ti_vehsim.sweep.bench): the FS acceleration event for up to
# 10 000 cars that differ a little (driver mass, CG height), run with --limit N.
name: bench_accel
description: sweep throughput benchmark, FS acceleration event
scenes: [../scenes/fs_accel_75m.yaml]
factors:
  - {path: vehicle.mass.driver, distribution: {uniform: {lo: 65.0, hi: 85.0}}}
  - {path: vehicle.cg.z, distribution: {uniform: {lo: 0.28, hi: 0.30}}}
design: {method: monte_carlo, n: 10000, seed: 1}
metrics: [event_time, top_speed, sim_time]
