# Environment A of the navigation experiment, on the third-party plant.
extends: ../../configs/navigation_env_a.yaml
name: drag_integrator_env_a
plant:
  type: drag_integrator
  drag: 0.3
  x0: [-5.0, -5.0, 0.0, 0.0]
