# The theory check of docs/theory.md: the bounds of the paper's §III against simulated users.
#   chatmpc sweep configs/sweeps/theory.yaml --out runs/sweeps/theory
# Runs without a plant (updater_only). The perfect extractor hands the updater the marker the
# user means, so these runs use the vectorised engine; the `language` block instead sends every
# sentence through the regex extractor. θ0, θ*, η0, ε are drawn per parameter, γ once per user
# (Theorem 1 is stated for one γ).
name: theory
description: Theorems 1 and 2 of the paper and errata 1-3 and 6, on random simulated users.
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
  # Theorem 1: the gradient oracle says -sgn(θ - θ*) for both parameters every prompt;
  # epsilon here is only the precision at which a run counts as converged.
  - name: theorem1
    user: {type: gradient_oracle, choose: all}
    max_rounds: 300
    record_errors: 20
  # Theorem 2 with markers that move every parameter outside its tolerance at once (max bound),
  # and with one-hot markers (sum bound): the first parameter out, or a random one.
  - name: theorem2
    grid:
      user.choose: [all, first, random]
  # Erratum 6: one-hot prompts that interleave (cycle: always the next parameter out of its
  # tolerance; random), with the paper's literal flip test and with the last non-zero marker.
  - name: erratum6
    grid:
      user.choose: [cycle, random]
      updater.flip_rule: [previous, last_nonzero]
  # The language path: every sentence through the regex extractor (configs/intents/navigation.yaml).
  - name: language
    draws: 1000
    extractor: {type: regex, intents: ../intents/navigation.yaml}
  # Experiment A's updater: multiplicative, η0 = 2, γ = 0.5, θ in [0.01, 1] from θ0 = 0.4.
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
  # Noisy users: no bound is claimed; how often do they still converge?
  - name: noisy
    grid:
      user.p_missing: [0.0, 0.2]
      user.p_wrong: [0.0, 0.05]
