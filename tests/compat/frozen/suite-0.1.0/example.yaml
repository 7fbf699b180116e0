# Environment A of the navigation experiment (installed with chatmpc), every component from
# this distribution. Runs from any folder once the distribution is installed.
extends: chatmpc:navigation_base.yaml
name: example_suite_env_a
plant: {type: single_integrator, dt: 0.2, x0: [-5.0, -5.0], speed_bound: 1.0}
controller: {type: potential_field, theta0: 0.4, theta_bounds: [0.05, 1.0]}
extractor: {type: keywords, intents: chatmpc:intents/navigation.yaml}
updater: {type: floored_factor, eta0: 2.0, gamma: 0.5, min_factor: 1.2}
user:
  type: checklist
  prompts: ["Separate from the vase.", "You don't have to be so careful about the toy."]
  warn_distance: 0.3
runtime: {trials: 3, max_steps: 120}
output: {figures: false}
