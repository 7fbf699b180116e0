# Environment B: vase (-1, -4), toy (1.5, -3), start [0, -10, 0, 0].
extends: navigation_base.yaml
name: navigation_env_b
environment:
  obstacles:
    - {name: vase, center: [-1.0, -4.0], radius: 0.5}
    - {name: toy, center: [1.5, -3.0], radius: 0.5}
plant:
  x0: [0.0, -10.0, 0.0, 0.0]
