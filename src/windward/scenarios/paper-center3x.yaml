# `paper` with the centre region's process noise Sigma_w three times larger, as in
# the last experiment of the paper's Sect. 4.
#
# The paper's Sect. 4 setting in our units: three 2-D quadrotors keep watch over
# ten targets in a 20 m x 10 m vertical plane. A strong diagonal draught (an
# HVAC outlet) blows through the middle of the domain, a weak drift and a slow
# vortex act elsewhere, and two obstacles block parts of the plane. The team
# starts from a prior that knows the drift but misplaces and underestimates the
# draught.
name: paper-center3x
description: paper, with Sigma_w three times larger in the centre region (Sect. 4)
world:
  bounds: {y_min: 0.0, y_max: 20.0, z_min: 0.0, z_max: 10.0}
  cell_size_m: 0.5
  obstacles:
    - {name: pillar, y_min: 5.0, y_max: 6.0, z_min: 0.0, z_max: 3.5}
    - {name: duct, y_min: 14.0, y_max: 15.0, z_min: 6.5, z_max: 10.0}
field:
  components:
    - {type: uniform, force_N: [0.3, 0.0], gust_std_N: 0.05}
    - {type: jet, center: [10.0, 5.0], direction: [1.0, -0.5], strength_N: 2.5,
       width_m: 1.5, length_m: 2.5, gust_std_N: 0.3}
    - {type: vortex, center: [16.5, 6.0], strength_N: 0.6, core_radius_m: 1.5, gust_std_N: 0.1}
belief:
  prior:
    components:
      - {type: uniform, force_N: [0.3, 0.0]}
      - {type: jet, center: [8.5, 6.0], direction: [1.0, 0.0], strength_N: 1.0,
         width_m: 1.5, length_m: 2.0}
  prior_std_N: 1.0
  process_noise_N2_per_s: 0.01
  process_noise_regions:
    - {rect: {name: centre, y_min: 8.0, y_max: 12.0, z_min: 3.0, z_max: 7.0}, multiplier: 3.0}
  measurement_noise_std_N: 0.3
  measurement_rate_hz: 10.0
vehicle:
  mass_kg: 0.5
  inertia_kgm2: 0.0025
  kp: 4.0
  kv: 3.0
  kR: 0.5
  kOmega: 0.06
  max_thrust_N: 9.0
  max_moment_Nm: 0.5
  max_pitch_rad: 0.6
  radius_m: 0.2
  sensor_noise_std_N: 0.1
team:
  starts: [[1.0, 5.0], [19.0, 4.5], [10.0, 1.0]]
targets:
  - {name: west-low, position: [2.25, 2.25]}
  - {name: west-high, position: [3.25, 8.25]}
  - {name: inner-west, position: [7.75, 5.75]}
  - {name: centre, position: [10.25, 5.25]}
  - {name: south, position: [12.25, 2.25]}
  - {name: north, position: [10.25, 8.75]}
  - {name: east-low, position: [16.75, 2.75]}
  - {name: east-high, position: [18.25, 8.25]}
  - {name: south-west, position: [8.25, 1.75]}
  - {name: inner-east, position: [13.75, 5.25]}
tour: [0, 1, 2, 5, 7, 9, 6, 4, 3, 8]
routing:
  k_nearest: 4
  beta: 1.0
  delta: 20.0
  visit_radius_m: 0.25
planning:
  disturbance_aware: true
  nominal_speed_mps: 1.0
  max_accel_mps2: 1.0
mission:
  duration_s: 600.0
  dt_s: 0.01
  replan_period_s: 0.5
  record_period_s: 0.5
  seed: 0
