# Case 1 of §V-B with the calibrated controller (docs/driving.md): the paper's cost with
# three changes, without which the report does not divert the car with a margin.
extends: driving_case1_paper.yaml
name: driving_case1
controller:
  rho: 0.99               # discs near the end of the horizon still count (ρ^50 = 0.6)
  goal_cost: distance     # goal_weight·dist per step: same goal/obstacle trade-off at any range
  goal_weight: 100.0      # ≈ the paper's squared term 50 m from the goal
  obstacle_margin: 2.0    # every disc inflated by 2 m in the cost: the indicator grazes edges
