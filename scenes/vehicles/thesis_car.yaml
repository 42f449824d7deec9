# The thesis car exactly as Erwood's appendix 1.2 sets it up (University of Glasgow FS 2013 targets).
# Numbers from the thesis's main script (appendix 1.2), torque curve (1.4), gearbox (1.5),
# traction control / ABS (1.6) and steering (1.7). SI units throughout.
name: thesis car (Erwood 2013, appendix 1.2)
source: >
  Erwood, "Simulation of a Wheeled Vehicle", appendices 1.2-1.7. Wheelbase 3.2 m and track 1.5 m are
  the script's "for demo" values. CG 1.7 m ahead of the rear axle (the value the script uses after its
  first step; see MODEL.md), CG height hsusp - 0.40 = 0.20 m. Driver 70 kg as in the thesis's results
  (the script's default is 50 kg).
mass:
  sprung: 165.0
  driver: 70.0
  unsprung_front: 8.0
  unsprung_rear: 8.0
cg:
  x: 1.5          # behind the front axle = 3.2 - 1.7
  y: 0.0
  z: 0.20
geometry:
  wheelbase: 3.2
  track_front: 1.5
  track_rear: 1.5
inertia:
  roll: 54.18
  pitch: 119.4
  yaw: 204.8
suspension:
  front: {spring_rate: 62000.0, damping: 20600.0}
  rear: {spring_rate: 71000.0, damping: 28000.0}
tyre:
  model: thesis_hoosier
  vertical_stiffness: 168306.0
  vertical_damping: 2000.0
  loaded_radius: 0.296      # 0.30 m unloaded wheel-centre height less the static deflection
  wheel_inertia: 1.0
  bearing_friction: 0.4
  tcc: 0.7
powertrain:
  torque_curve:   # KTM 525 EXC, appendix 1.4, lb ft x 1.35581795
    rpm: [0, 3800, 4000, 4200, 4400, 4600, 4800, 5000, 5200, 5400, 5600, 5800, 6000, 6200, 6600, 6800,
          7000, 7200, 7400, 7600, 7800, 8000, 8200, 8400, 8600, 8800, 9000, 9200, 9400, 9600, 9800, 10000]
    torque: [0.0, 37.285, 37.963, 36.607, 37.285, 39.997, 41.352, 42.369, 43.386, 44.403, 45.081, 46.098,
             46.437, 46.776, 46.776, 46.098, 45.759, 45.42, 44.742, 44.064, 42.708, 41.352, 39.997, 37.963,
             35.929, 33.895, 32.54, 30.506, 29.828, 27.116, 18.981, 0.0]
  rev_limit_rpm: 10000.0
  clutch_rpm: 1200.0
  engine_inertia: 0.0
  gear_ratios: [4.5, 3.3, 2.5, 2.0, 1.6]
  final_drive: 3.0
  upshift_rpm: 9200.0
  downshift_target_rpm: 8500.0
  shift_time: 0.0
  efficiency: 0.85
  driven_axle: rear
brakes:
  max_torque: 2400.0     # 600 N m at each wheel
  bias_front: 0.5
aero:
  drag_coefficient: 0.46
  frontal_area: 0.75
  air_density: 1.225
  downforce_front: 0.2
  downforce_rear: 0.4
driver:
  traction_control: {model: exponential, max_slip_deg: 8.0, aggression: 120.0}
  anti_lock: {model: exponential, max_slip_deg: 8.0, aggression: 100.0}
  counter_steer_gain: 0.7
  max_steer_deg: 40.0
  max_steer_rate_deg_s: 360.0
