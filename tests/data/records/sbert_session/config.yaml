name: sbert_session
seed: 0
environment:
  goal:
  - 0.0
  - 0.0
  goal_tolerance: 0.1
  obstacles:
  - name: vase
    center:
    - -1.0
    - -3.0
    radius: 0.5
  - name: toy
    center:
    - -3.0
    - -1.0
    radius: 0.5
plant:
  type: double_integrator
  dt: 0.2
  x0:
  - -5.0
  - -5.0
  - 0.0
  - 0.0
controller:
  type: cbf_mpc
  horizon: 8
  stage_state_weight: 1.0
  stage_input_weight: 1.0
  terminal_weight: 1000.0
  input_bound: 1.0
  theta0: 0.4
  theta_bounds:
  - 0.01
  - 1.0
extractor:
  type: sbert_knn
  intents: intents/navigation.yaml
updater:
  type: multiplicative
  eta0: 2.0
  gamma: 0.5
user:
  type: scripted
  prompts:
  - trial: 2
    text: I'm worried you'll knock the vase over.
  - trial: 2
    step: 8
    text: Don't be so timid around the toy.
  - trial: 3
    text: Separate from the vase.
runtime:
  trials: 3
  max_steps: 60
output:
  figures: false
