# Users who are sometimes misunderstood: the paper's law against the robust law (docs/theory.md,
# "The robust law"), and standing numeric requests in the closed loop.
#   chatmpc sweep configs/sweeps/noisy_users.yaml --out runs/sweeps/noisy_users
# Updater-only blocks run tolerance users (Theorem 2's user) whose prompts are read with the wrong
# sign with probability p_wrong and missing with probability p_missing; the draws are those of
# theory.yaml. The paper's law runs through the vectorised engine, the robust law (walls per user)
# through the updater plugin one user at a time. Every row carries the corrected bound of its law
# (Theorem 2 for the paper's law, Theorem R1 for the robust one).
name: noisy_users
description: The paper's and the robust sign-step law with wrong and missing prompts; standing requests in env A.
seed: 2025
kind: updater_only
parameters: [vase, toy]
extractor: perfect
updater: {type: additive, flip_rule: last_nonzero}
user:
  type: tolerance
  choose: first                       # one-hot: the first parameter out of its tolerance
  templates: ../users/navigation_templates.yaml
theta0: {uniform: [-10, 10]}
theta_star: {uniform: [-10, 10]}
epsilon: {loguniform: [0.001, 1.0]}
eta0: {loguniform: [0.1, 10.0]}
gamma: {uniform: [0.1, 0.9], shared: true}
max_rounds: 3000
draws: 10000
blocks:
  # The noisy block of theory.yaml, unchanged: its rows are today's figures, bit for bit.
  - name: noisy
    grid:
      user.p_missing: [0.0, 0.2]
      user.p_wrong: [0.0, 0.05]
  # Both laws side by side: p_wrong 0, 1, 5, 10 %, with and without 20 % missing prompts.
  - name: laws
    grid:
      updater.law: [paper, robust]
      user.p_wrong: [0.0, 0.01, 0.05, 0.1]
      user.p_missing: [0.0, 0.2]
  # Experiment A's updater (multiplicative, η0 = 2, γ = 0.5, θ in [0.01, 1] from θ0 = 0.4).
  - name: navigation
    parameters:
      - {name: vase, initial: 0.4, lower: 0.01, upper: 1.0}
      - {name: toy, initial: 0.4, lower: 0.01, upper: 1.0}
    updater: {type: multiplicative}
    theta0: 0.4
    theta_star: {loguniform: [0.02, 1.0]}
    epsilon: {loguniform: [0.005, 0.05]}
    eta0: 2.0
    gamma: 0.5
    grid:
      updater.law: [paper, robust]
      user.p_wrong: [0.0, 0.05, 0.1]
  # The closed loop in environment A (navigation_env_a_robust.yaml: multiplicative, η0 = 2,
  # γ = 0.5): the coupled preference (vase ≥ 2.0 m and toy ≥ 1.0 m from their centres) said with
  # signs after every trial, or once as numbers kept as standing requests, under either law.
  - name: coupled
    kind: closed_loop
    experiment: ../navigation_env_a_robust.yaml
    updater: {type: multiplicative, standing_targets: true}
    extractor: {type: regex, intents: ../intents/navigation.yaml}
    max_trials: 10
    draws: 100
    theta0: {loguniform: [0.05, 1.0]}
    theta_star: null
    epsilon: null
    eta0: null
    gamma: null
    user:
      type: distance_preference
      choose: first
      templates: ../users/navigation_templates.yaml
      preferences: {vase: {at_least: 2.0}, toy: {at_least: 1.0}}
    grid:
      updater.law: [paper, robust]
      user.numeric: [false, true]
