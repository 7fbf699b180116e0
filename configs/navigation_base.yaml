# Experiment A of the paper (§V-A): a double integrator reaches the origin past a vase and a toy,
# and a user personalises its caution between trials. Environments extend this file.
name: navigation
seed: 0
environment:
  goal: [0.0, 0.0]
  goal_tolerance: 0.1
  obstacles:
    - {name: vase, center: [-1.0, -3.0], radius: 0.5}
    - {name: toy, center: [-3.0, -1.0], radius: 0.5}
plant:
  type: double_integrator
  dt: 0.2
  x0: [-5.0, -5.0, 0.0, 0.0]
controller:
  type: cbf_mpc
  horizon: 8             # 1.6 s ahead, as in the authors' earlier code; at 15-20 the robot is
                         # slow enough near the toy that θ_toy = 0.4 never binds (trial 3 = trial 2)
  stage_state_weight: 1.0
  stage_input_weight: 1.0
  terminal_weight: 1000.0
  input_bound: 1.0
  theta0: 0.4
  theta_bounds: [0.01, 1.0]
extractor:
  type: sbert_knn          # all-MiniLM-L6-v2 embeddings, offline; *_regex.yaml use patterns instead
  intents: intents/navigation.yaml
  classifier: aspect       # trained on the corpus's train and dev writers, shipped (docs/intents.md)
  training_data: [corpus/navigation.tsv]
  training_splits: [train, dev]
updater:
  type: multiplicative   # θ ← η^s θ with η = 2: "separate from the vase" takes θ_vase 0.4 → 0.2
  eta0: 2.0
  gamma: 0.5
user:
  type: scripted
  prompts:
    - {trial: 2, text: "Separate from the vase."}
    - {trial: 3, text: "You don't have to be so careful about the toy."}
runtime:
  trials: 3
  max_steps: 150
