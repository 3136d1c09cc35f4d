# Does adaptive routing's advantage at the centre grow with how fast the centre's
# uncertainty grows? The paper (Sect. 4) reports one point of this curve: with
# Sigma_w three times larger in the centre region, the centre vertex's mean
# uncertainty is 2.367 under the tour and 1.635 under adaptive routing (-31 %).
# Here the centre's process-noise multiplier takes 1, 2, 3 and 5.
#
#   windward sweep center-noise                       # 80 full missions
#   windward sweep center-noise --seeds 0-1 --set mission.duration_s=60   # a quick look
name: center-noise
description: >-
  paper-center3x with the centre region's process-noise multiplier at 1, 2, 3 and 5;
  tour vs adaptive routing, 10 seeds each. Target 3 is the centre vertex.
base: paper-center3x
grid:
  belief.process_noise_regions.0.multiplier: [1, 2, 3, 5]
strategies: [tour, adaptive]
seeds: 0-9
metrics:
  - per_target_mean_uncertainty.3
  - mean_target_uncertainty
  - edge_cost_error_first
  - edge_cost_error_last
  - min_vehicle_separation
  - mean_tracking_error
  - collisions
  - fallbacks
  - routing_iterations
  - visits
