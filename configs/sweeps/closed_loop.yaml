# How many prompts until a user who watches the robot is satisfied? (paper Fig. 1, experiment A)
# The user judges each trial by its closest approach to the vase and the toy (to their centres)
# and, between trials, says "keep away from ..." or "you can come closer to ..." through the
# regex extractor and the multiplicative updater into the CBF-MPC, until a trial is acceptable.
#   chatmpc sweep configs/sweeps/closed_loop.yaml --out runs/sweeps/closed_loop
name: closed_loop
description: Prompts until a distance-preference user is satisfied, experiments A and B.
seed: 7
kind: closed_loop
experiment: ../navigation_env_a.yaml       # plant, controller, extractor (regex) and updater
max_trials: 10
user:
  type: distance_preference
  templates: ../users/navigation_templates.yaml
  choose: first
  preferences:
    vase: {at_least: 1.5}
    toy: {at_most: 1.2}
theta0: {loguniform: [0.05, 1.0]}          # where the designer's θ0 might have been
blocks:
  - name: env_a
    draws: 4
    grid:
      user.preferences:
        - {vase: {at_least: 1.5}}
        - {vase: {at_least: 1.5}, toy: {at_most: 1.2}}
        - {vase: {at_least: 2.0}, toy: {at_least: 1.0}}
        - {toy: {at_least: 1.8}}
  - name: env_b
    experiment: ../navigation_env_b.yaml
    draws: 4
    grid:
      user.preferences:
        - {vase: {at_least: 1.5}}
        - {toy: {at_least: 1.5}}
  - name: noisy_user
    draws: 4
    user: {p_missing: 0.2, p_wrong: 0.1}
    grid:
      user.preferences:
        - {vase: {at_least: 1.5}, toy: {at_most: 1.2}}
