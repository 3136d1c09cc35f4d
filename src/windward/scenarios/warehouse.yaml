# generated warehouse: 20 vehicles, 200 targets (>= 1.78 m apart), 80 x 40 m, 29 racks, 8 HVAC outlets.
# Made by (deterministic: the same command writes the same file):
#   windward generate --vehicles 20 --targets 200 --size 80,40 --seed 0 --name warehouse --out src/windward/scenarios/warehouse.yaml
name: warehouse
description: 'generated warehouse: 20 vehicles, 200 targets (>= 1.78 m apart), 80 x 40 m, 29 racks, 8 HVAC outlets'
world:
  bounds: {y_min: 0.0, y_max: 80.0, z_min: 0.0, z_max: 40.0}
  cell_size_m: 0.5
  obstacles:
  - {y_min: 4.0, y_max: 14.0, z_min: 4.5, z_max: 5.5, name: rack-0-0}
  - {y_min: 16.5, y_max: 30.0, z_min: 4.5, z_max: 5.5, name: rack-0-1}
  - {y_min: 34.0, y_max: 43.5, z_min: 4.5, z_max: 5.5, name: rack-0-2}
  - {y_min: 46.0, y_max: 59.0, z_min: 4.5, z_max: 5.5, name: rack-0-3}
  - {y_min: 62.0, y_max: 76.0, z_min: 4.5, z_max: 5.5, name: rack-0-4}
  - {y_min: 4.0, y_max: 13.5, z_min: 10.5, z_max: 11.5, name: rack-1-0}
  - {y_min: 17.0, y_max: 31.5, z_min: 10.5, z_max: 11.5, name: rack-1-1}
  - {y_min: 47.0, y_max: 62.0, z_min: 10.5, z_max: 11.5, name: rack-1-2}
  - {y_min: 65.5, y_max: 78.0, z_min: 10.5, z_max: 11.5, name: rack-1-3}
  - {y_min: 3.5, y_max: 17.0, z_min: 16.5, z_max: 17.5, name: rack-2-0}
  - {y_min: 20.5, y_max: 30.5, z_min: 16.5, z_max: 17.5, name: rack-2-1}
  - {y_min: 33.5, y_max: 42.0, z_min: 16.5, z_max: 17.5, name: rack-2-2}
  - {y_min: 45.0, y_max: 58.5, z_min: 16.5, z_max: 17.5, name: rack-2-3}
  - {y_min: 62.5, y_max: 74.5, z_min: 16.5, z_max: 17.5, name: rack-2-4}
  - {y_min: 4.0, y_max: 13.5, z_min: 22.5, z_max: 23.5, name: rack-3-0}
  - {y_min: 17.5, y_max: 32.0, z_min: 22.5, z_max: 23.5, name: rack-3-1}
  - {y_min: 35.5, y_max: 50.5, z_min: 22.5, z_max: 23.5, name: rack-3-2}
  - {y_min: 53.0, y_max: 65.5, z_min: 22.5, z_max: 23.5, name: rack-3-3}
  - {y_min: 68.5, y_max: 78.0, z_min: 22.5, z_max: 23.5, name: rack-3-4}
  - {y_min: 3.5, y_max: 12.5, z_min: 28.5, z_max: 29.5, name: rack-4-0}
  - {y_min: 16.5, y_max: 32.5, z_min: 28.5, z_max: 29.5, name: rack-4-1}
  - {y_min: 36.0, y_max: 47.0, z_min: 28.5, z_max: 29.5, name: rack-4-2}
  - {y_min: 50.0, y_max: 64.0, z_min: 28.5, z_max: 29.5, name: rack-4-3}
  - {y_min: 67.0, y_max: 78.0, z_min: 28.5, z_max: 29.5, name: rack-4-4}
  - {y_min: 3.5, y_max: 15.0, z_min: 34.5, z_max: 35.5, name: rack-5-0}
  - {y_min: 17.5, y_max: 27.0, z_min: 34.5, z_max: 35.5, name: rack-5-1}
  - {y_min: 30.5, y_max: 40.5, z_min: 34.5, z_max: 35.5, name: rack-5-2}
  - {y_min: 44.0, y_max: 55.5, z_min: 34.5, z_max: 35.5, name: rack-5-3}
  - {y_min: 59.0, y_max: 70.0, z_min: 34.5, z_max: 35.5, name: rack-5-4}
field:
  components:
  - gust_std_N: 0.05
    type: uniform
    force_N: [0.22, -0.05]
  - gust_std_N: 0.28
    type: jet
    center: [31.78, 19.24]
    direction: [-0.958, -0.286]
    strength_N: 2.78
    width_m: 1.04
    length_m: 3.6
  - gust_std_N: 0.19
    type: jet
    center: [18.31, 37.87]
    direction: [-0.709, -0.705]
    strength_N: 1.95
    width_m: 1.85
    length_m: 3.83
  - gust_std_N: 0.25
    type: jet
    center: [58.91, 13.94]
    direction: [-0.845, -0.535]
    strength_N: 2.53
    width_m: 1.13
    length_m: 3.79
  - gust_std_N: 0.22
    type: jet
    center: [54.62, 24.81]
    direction: [-0.527, 0.85]
    strength_N: 2.2
    width_m: 1.12
    length_m: 3.44
  - gust_std_N: 0.21
    type: jet
    center: [40.1, 9.96]
    direction: [-0.975, 0.223]
    strength_N: 2.11
    width_m: 1.33
    length_m: 2.39
  - gust_std_N: 0.27
    type: jet
    center: [21.37, 26.5]
    direction: [1.0, 0.023]
    strength_N: 2.69
    width_m: 1.47
    length_m: 3.07
  - gust_std_N: 0.26
    type: jet
    center: [76.14, 32.02]
    direction: [0.989, 0.147]
    strength_N: 2.55
    width_m: 1.68
    length_m: 3.14
  - gust_std_N: 0.29
    type: jet
    center: [66.66, 26.15]
    direction: [0.992, -0.129]
    strength_N: 2.92
    width_m: 1.78
    length_m: 3.63
  - gust_std_N: 0.1
    type: vortex
    center: [9.6, 4.48]
    strength_N: -0.43
    core_radius_m: 2.9
belief:
  prior:
    components:
    - gust_std_N: 0.0
      type: uniform
      force_N: [0.22, -0.05]
    - gust_std_N: 0.0
      type: jet
      center: [31.06, 19.47]
      direction: [-0.899, -0.437]
      strength_N: 1.98
      width_m: 0.84
      length_m: 3.49
    - gust_std_N: 0.0
      type: jet
      center: [17.44, 40.0]
      direction: [-0.876, -0.483]
      strength_N: 1.36
      width_m: 1.96
      length_m: 3.73
    - gust_std_N: 0.0
      type: jet
      center: [51.85, 24.8]
      direction: [-0.69, 0.724]
      strength_N: 0.95
      width_m: 0.93
      length_m: 3.18
    - gust_std_N: 0.0
      type: jet
      center: [38.68, 9.88]
      direction: [-0.978, -0.209]
      strength_N: 1.55
      width_m: 1.53
      length_m: 2.2
    - gust_std_N: 0.0
      type: jet
      center: [21.92, 25.78]
      direction: [0.998, -0.067]
      strength_N: 1.95
      width_m: 1.24
      length_m: 3.41
    - gust_std_N: 0.0
      type: jet
      center: [75.78, 30.85]
      direction: [0.995, 0.102]
      strength_N: 1.17
      width_m: 1.9
      length_m: 2.99
  prior_std_N: 1.0
  process_noise_N2_per_s: 0.01
  process_noise_regions: []
  measurement_noise_std_N: 0.3
  measurement_rate_hz: 10.0
vehicle: {mass_kg: 0.5, inertia_kgm2: 0.0025, kp: 4.0, kv: 3.0, kR: 0.5, kOmega: 0.06, max_thrust_N: 9.0, max_moment_Nm: 0.5,
  max_pitch_rad: 0.6, radius_m: 0.2, sensor_noise_std_N: 0.1}
team:
  starts:
  - [75.75, 36.75]
  - [39.75, 2.75]
  - [37.75, 7.75]
  - [7.25, 19.25]
  - [34.75, 28.75]
  - [22.75, 14.25]
  - [50.75, 37.75]
  - [66.75, 6.75]
  - [17.25, 21.25]
  - [49.75, 13.75]
  - [14.75, 1.25]
  - [24.25, 20.75]
  - [42.75, 35.25]
  - [55.25, 1.25]
  - [38.25, 18.75]
  - [38.75, 24.75]
  - [75.75, 3.25]
  - [69.25, 20.25]
  - [18.75, 7.25]
  - [44.75, 7.25]
targets:
- position: [50.75, 14.75]
- position: [77.25, 17.25]
- position: [36.75, 37.25]
- position: [62.75, 31.25]
- position: [25.25, 31.25]
- position: [20.75, 8.75]
- position: [55.75, 9.25]
- position: [27.25, 13.75]
- position: [6.25, 32.25]
- position: [73.75, 21.25]
- position: [39.25, 14.75]
- position: [8.75, 24.75]
- position: [70.75, 37.25]
- position: [78.25, 2.25]
- position: [59.25, 1.25]
- position: [12.75, 19.75]
- position: [15.75, 27.25]
- position: [32.25, 13.25]
- position: [48.75, 7.25]
- position: [3.25, 12.75]
- position: [32.25, 26.25]
- position: [76.75, 32.25]
- position: [47.75, 13.75]
- position: [11.75, 12.75]
- position: [28.25, 37.75]
- position: [2.25, 22.75]
- position: [35.25, 1.25]
- position: [1.25, 1.75]
- position: [65.75, 2.25]
- position: [15.25, 38.75]
- position: [2.25, 14.75]
- position: [78.25, 15.75]
- position: [7.25, 15.25]
- position: [43.75, 20.75]
- position: [24.25, 7.25]
- position: [29.25, 1.75]
- position: [57.75, 13.75]
- position: [57.25, 26.25]
- position: [43.75, 15.75]
- position: [52.75, 3.25]
- position: [58.75, 32.25]
- position: [20.75, 1.25]
- position: [5.75, 20.25]
- position: [44.75, 32.75]
- position: [63.25, 6.75]
- position: [37.75, 10.25]
- position: [61.25, 15.75]
- position: [75.75, 1.25]
- position: [74.75, 35.75]
- position: [69.25, 33.25]
- position: [74.25, 14.75]
- position: [41.75, 30.75]
- position: [27.25, 32.75]
- position: [74.25, 32.25]
- position: [26.25, 18.75]
- position: [5.25, 13.75]
- position: [48.25, 27.25]
- position: [30.75, 27.25]
- position: [33.75, 37.75]
- position: [67.75, 14.75]
- position: [14.75, 32.75]
- position: [16.75, 37.75]
- position: [35.25, 33.25]
- position: [76.25, 20.75]
- position: [72.75, 26.75]
- position: [69.25, 7.25]
- position: [56.75, 1.25]
- position: [65.75, 14.25]
- position: [52.25, 32.25]
- position: [35.25, 20.25]
- position: [68.75, 1.75]
- position: [30.75, 37.25]
- position: [46.25, 1.25]
- position: [71.25, 31.25]
- position: [2.25, 24.75]
- position: [42.25, 8.75]
- position: [3.25, 7.75]
- position: [67.25, 7.75]
- position: [63.75, 1.25]
- position: [25.25, 38.75]
- position: [76.25, 13.25]
- position: [1.75, 31.25]
- position: [4.75, 2.75]
- position: [6.75, 2.25]
- position: [34.75, 29.75]
- position: [46.25, 25.75]
- position: [52.75, 19.25]
- position: [65.25, 24.75]
- position: [6.75, 26.75]
- position: [15.25, 14.25]
- position: [20.25, 6.75]
- position: [38.25, 21.25]
- position: [43.75, 25.25]
- position: [29.25, 20.75]
- position: [78.75, 27.25]
- position: [65.75, 36.75]
- position: [60.25, 5.75]
- position: [71.75, 2.75]
- position: [78.75, 9.25]
- position: [28.25, 15.25]
- position: [45.75, 37.75]
- position: [30.25, 7.25]
- position: [55.75, 36.75]
- position: [24.25, 26.75]
- position: [31.25, 18.75]
- position: [74.25, 8.75]
- position: [1.75, 29.25]
- position: [28.75, 8.75]
- position: [33.25, 20.75]
- position: [73.75, 38.25]
- position: [60.75, 17.75]
- position: [2.25, 19.25]
- position: [22.25, 38.25]
- position: [78.25, 19.75]
- position: [68.75, 12.75]
- position: [18.75, 13.25]
- position: [32.75, 32.25]
- position: [8.75, 18.75]
- position: [70.75, 20.25]
- position: [18.25, 26.25]
- position: [61.75, 8.25]
- position: [32.25, 17.25]
- position: [21.25, 32.75]
- position: [48.75, 30.75]
- position: [68.75, 24.75]
- position: [54.25, 38.25]
- position: [13.75, 15.25]
- position: [13.75, 25.25]
- position: [41.75, 6.75]
- position: [76.75, 38.75]
- position: [18.75, 31.25]
- position: [65.75, 29.25]
- position: [42.25, 33.25]
- position: [69.75, 9.25]
- position: [2.25, 38.75]
- position: [35.75, 6.75]
- position: [19.75, 20.75]
- position: [77.25, 34.25]
- position: [51.75, 26.75]
- position: [18.25, 17.75]
- position: [75.25, 30.75]
- position: [2.75, 3.75]
- position: [68.75, 19.25]
- position: [59.25, 36.75]
- position: [25.25, 2.25]
- position: [8.25, 37.25]
- position: [13.75, 28.75]
- position: [28.75, 25.75]
- position: [5.25, 25.25]
- position: [60.75, 13.25]
- position: [63.75, 32.75]
- position: [61.75, 38.25]
- position: [75.75, 16.25]
- position: [4.25, 33.25]
- position: [49.25, 37.25]
- position: [43.75, 11.25]
- position: [63.25, 20.25]
- position: [58.75, 7.25]
- position: [26.25, 25.75]
- position: [42.25, 36.25]
- position: [1.25, 9.25]
- position: [40.75, 37.25]
- position: [36.75, 19.25]
- position: [41.25, 1.75]
- position: [54.25, 32.75]
- position: [52.25, 1.25]
- position: [50.25, 8.75]
- position: [47.75, 2.25]
- position: [55.75, 24.75]
- position: [14.75, 12.25]
- position: [23.75, 14.75]
- position: [71.75, 14.25]
- position: [15.25, 3.25]
- position: [60.25, 20.25]
- position: [31.25, 5.75]
- position: [64.25, 38.75]
- position: [66.75, 22.25]
- position: [39.75, 10.25]
- position: [22.75, 19.75]
- position: [52.75, 12.75]
- position: [37.75, 31.75]
- position: [9.75, 6.75]
- position: [71.25, 34.75]
- position: [38.75, 8.25]
- position: [9.25, 38.75]
- position: [17.25, 24.75]
- position: [68.75, 37.75]
- position: [68.25, 21.25]
- position: [54.75, 7.75]
- position: [41.25, 12.75]
- position: [66.75, 19.25]
- position: [74.75, 3.25]
- position: [7.75, 31.25]
- position: [75.75, 25.25]
- position: [33.25, 9.75]
- position: [20.75, 26.75]
- position: [36.25, 3.25]
- position: [59.75, 38.75]
- position: [42.75, 18.75]
- position: [43.25, 31.75]
routing: {k_nearest: 4, beta: 1.0, delta: 20.0, backend: assignment, fallback: unserved, ortools_time_limit_s: 1.0, visit_radius_m: 0.25}
planning:
  disturbance_aware: true
  nominal_speed_mps: 1.0
  max_accel_mps2: 1.0
  clrrt: {expansions: 200, batch_size: 50, horizon_s: 3.0, sample_std_m: 1.0, rollout_dt_s: 0.05, max_saturation_s: 0.5, segment_s: 1.0,
    clearance_m: 0.25, separation_m: 0.7}
mission: {duration_s: 600.0, dt_s: 0.01, replan_period_s: 0.5, record_period_s: 0.5, seed: 0}
metrics: {warmup_s: 60.0}
