# Experiment B of the paper (§V-B): a car drives from a start pose to the goal past an obstacle
# its sensors recognise and one they miss; the driver reports the missed one. Trial 1 runs
# without a report, trial 2 with it during the drive; both start from θ0 = 0 (no virtual disc).
# Coordinates are CARLA map coordinates in metres, headings in degrees, as in the paper.
# The controller block holds the paper's numbers; docs/driving.md says what they do.
name: driving
seed: 0
environment:
  goal: [106.0, -25.0]
  goal_tolerance: 2.0        # the goal region S_goal, a 2 m disc (the paper gives no size)
  obstacles:
    # Radii are not in the paper. 2.5 m: half a parked car's length plus half the ego car's
    # width, since the car itself is tracked as a point.
    - {name: recognized, center: [107.0, 65.0], radius: 2.5, recognized: true}
    - {name: unrecognized, center: [105.0, 22.0], radius: 2.5, recognized: false}
plant:
  type: bicycle
  dt: 0.04
  wheelbase: 13.90
  steer_bound: 1.0
  initial_speed: 0.0
  target_speed: 8.0          # m/s (29 km/h); the paper does not give the PI set point
  kp: 2.0
  ki: 0.5
  max_accel: 3.0
controller:
  type: mppi
  samples: 500
  horizon: 50
  sigma: 0.5
  temperature: 1.0
  w_obs: 1000.0
  rho: 0.95                  # the paper leaves ρ ∈ (0, 1] open
  goal_cost: squared
  obstacle_margin: 0.0
  virtual_radius: 4.0
  offsets:
    left_front: [10.0, -0.2]
    front: [20.0, 0.0]
    right_front: [10.0, 0.2]
extractor:
  type: sbert_knn          # driving_case*_regex.yaml use the patterns instead
  intents: intents/driving.yaml
  classifier: aspect       # trained on the corpus's train and dev writers, shipped (docs/intents.md)
  training_data: [corpus/driving.tsv]
  training_splits: [train, dev]
updater:
  type: additive             # θ(τ+1) = θ(τ) + s(τ): a report adds 1 to one a_i
  eta0: 1.0
  gamma: 0.5
runtime:
  trials: 2
  reset_theta_each_trial: true
  max_steps: 700             # 28 s; the drive takes about 15 s
output:
  invert_y: true             # CARLA's map is left-handed: draw it so "right front" is on the right
