# Experiment A of the paper (§V-A) with MuJoCo as the world: the robot is a puck that slides in a
# MuJoCo scene, the vase and the toy are free bodies that can be pushed (the vase topples, the toy
# slides). The CBF-MPC keeps the paper's double-integrator model; the simulator's continuous
# integration, the robot's viscous friction and any contact are a model mismatch it does not know.
# Obstacles, start, goal, θ and prompts are those of environment A (navigation_base.yaml).
extends: navigation_base.yaml
name: mujoco_env_a
plant:
  type: mujoco_navigation
  dt: 0.2
  x0: [-5.0, -5.0, 0.0, 0.0]
  timestep: 0.005        # 40 MuJoCo steps per control step
  damping: 0.1           # viscous friction of the robot's slide joints (1/s)
  topple_angle_deg: 45
