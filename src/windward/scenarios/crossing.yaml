# One vehicle crosses the domain through (or around) the central draught of
# `paper`: the planner test bed. A plan that ignores the disturbance is pushed
# off its reference; a disturbance-aware plan predicts the push or avoids it.
name: crossing
description: 1 vehicle, start and goal on opposite sides of the disturbance region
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
      - {type: jet, center: [10.0, 5.0], direction: [1.0, -0.5], strength_N: 2.0,
         width_m: 1.5, length_m: 2.5}
  prior_std_N: 0.5
  process_noise_N2_per_s: 0.01
  measurement_noise_std_N: 0.3
  measurement_rate_hz: 10.0
team:
  starts: [[2.0, 5.0]]
targets:
  - {name: goal, position: [18.25, 5.25]}
  - {name: home, position: [2.25, 5.75]}
routing:
  k_nearest: 1
mission:
  duration_s: 40.0
  dt_s: 0.01
  replan_period_s: 0.5
  seed: 0
