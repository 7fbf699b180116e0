# Experiment B of the paper (§V-B) on highway-env instead of CARLA: the car drives along a
# three-lane highway past a stopped car its sensors recognise and one they miss; highway-env
# integrates the car and says when it crashes. Trial 1 runs without a report and crashes into the
# missed car; in trial 2 the driver says "there is an obstacle on the right front!" during the
# drive and the car passes it. Coordinates are highway-env's: x along the road, y to the right
# (lane i's centre line at y = 4 i), drawn with y down (docs/simulators.md).
name: highway_case1
seed: 0
environment:
  goal: [130.0, 4.0]
  goal_tolerance: 2.0
  obstacles:
    # Stopped cars (5 m × 2 m in highway-env). The discs are the controller's and the core's view:
    # 2.5 m, half a car's length, with the ego car tracked as a point.
    - {name: recognized, center: [30.0, 2.5], radius: 2.5, recognized: true}
    - {name: unrecognized, center: [80.0, 5.5], radius: 2.5, recognized: false}
plant:
  type: gymnasium
  env_id: highway-v0
  modules: [highway_env]
  adapter: chatmpc_plugins.plants.highway:HighwayAdapter
  options:
    lanes: 3
    x0: 0.0
    y0: 4.0                  # the middle lane
    heading_deg: 0.0
    initial_speed: 0.0
    target_speed: 8.0        # m/s, as the built-in driving plant
    policy_frequency: 20     # Δt = 0.05 s
    simulation_frequency: 20
    obstacles_as: vehicle
controller:
  type: mppi
  samples: 500
  horizon: 50                # 2.5 s, 20 m at 8 m/s
  sigma: 0.25
  temperature: 100.0
  w_obs: 1000.0
  rho: 0.99
  goal_cost: distance
  goal_weight: 100.0
  obstacle_margin: 2.0
  virtual_radius: 4.0
  offsets:
    left_front: [10.0, -0.2]
    front: [20.0, 0.0]
    right_front: [10.0, 0.2]
extractor:
  type: sbert_knn
  intents: intents/driving.yaml
  classifier: aspect       # trained on the corpus's train and dev writers, shipped (docs/intents.md)
  training_data: [corpus/driving.tsv]
  training_splits: [train, dev]
updater:
  type: additive
  eta0: 1.0
  gamma: 0.5
user:
  type: scripted
  prompts:
    - {trial: 2, text: "there is an obstacle on the right front!", when: {obstacle: unrecognized, distance_below: 14.0}}
runtime:
  trials: 2
  reset_theta_each_trial: true
  max_steps: 500             # 25 s; the drive takes about 17 s
output:
  invert_y: true             # highway-env's y points right: draw it down, as its frames do
