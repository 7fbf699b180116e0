# Environment A with the robust update law and standing numeric requests (docs/theory.md,
# "The robust law"; README, "Requests with numbers"): a prompt read with the wrong sign is taken
# back by the next ones, and "keep at least 1.5 m between you and the vase" is kept trial after
# trial: after each trial the updater reads the clearance to the vase (min_clearance) and moves
# θ_vase until it holds, without the person repeating it.
extends: navigation_env_a.yaml
name: navigation_env_a_robust
updater:
  type: multiplicative
  eta0: 2.0
  gamma: 0.5
  law: robust              # the paper's law with walls (law: paper is the default)
  double_flip_decay: 0.5
  standing_targets: true   # numbers in prompts become standing requests
  away: -1                 # cbf_mpc: a smaller θ keeps more distance (SPEC erratum 4)
  target_margin: 0.05      # aim 5 % inside a limit ("at least 1.5 m" → 1.575 m)
user:
  type: scripted
  prompts:
    - {trial: 2, text: "Keep at least 1.5 m between you and the vase."}
runtime:
  trials: 5
