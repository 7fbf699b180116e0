# A fast experiment with the fake proportional controller (tests only).
name: fake
environment:
  goal: [0.0, 0.0]
  goal_tolerance: 0.1
  obstacles:
    - {name: vase, center: [-1.0, -3.0], radius: 0.5}
plant: {type: double_integrator, dt: 0.2, x0: [-5.0, -5.0, 0.0, 0.0]}
controller: {type: proportional, gain0: 0.5}
extractor:
  type: regex
  intents: intents.yaml
updater: {type: additive, eta0: 0.2, gamma: 0.5}
user:
  type: scripted
  prompts:
    - {trial: 2, text: "faster please"}
runtime: {trials: 3, max_steps: 80}
output: {figures: false}
