name: format1_session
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
  type: regex
  intents: intents/navigation.yaml
updater:
  type: multiplicative
  eta0: 2.0
  gamma: 0.5
user:
  type: scripted
  prompts:
  - trial: 1
    step: 5
    text: Separate from the vase.
  - trial: 2
    text: You don't have to be so careful about the toy.
runtime:
  trials: 2
  max_steps: 40
output:
  figures: false
