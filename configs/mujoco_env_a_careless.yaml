# Environment A in MuJoCo with a deliberately careless θ: the controller may close in on the vase
# as fast as it likes (θ_vase = 1, the barrier's upper bound; no extra margin) while it stays very
# careful about the toy (θ_toy = 0.05), so its path cuts past the vase. The controller treats the
# robot as a point; the simulated robot is a puck of radius 0.35 m, so it strikes the vase's belly
# and knocks it over. The trial's outcome reports the contact, the vase's displacement and that it
# toppled. One trial, no prompts.
extends: mujoco_env_a.yaml
name: mujoco_env_a_careless
controller:
  theta0: {vase: 1.0, toy: 0.05}
  margin: 0.0
user:
  type: scripted
  prompts: []
runtime:
  trials: 1
