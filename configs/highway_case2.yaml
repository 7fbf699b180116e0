# Case 2 on highway-env: a four-lane highway, the missed car stands dead ahead of the ego car and the driver says "obstacle in front!" (the front disc goes 20 m ahead, so the report
# comes when the car is 22 m away, as in driving_case1.yaml). The recognised car stands half a
# lane to the right, earlier on. Everything else as in highway_case1.yaml.
extends: highway_case1.yaml
name: highway_case2
environment:
  goal: [130.0, 6.0]
  goal_tolerance: 2.0
  obstacles:
    - {name: recognized, center: [30.0, 8.5], radius: 2.5, recognized: true}
    - {name: unrecognized, center: [80.0, 6.0], radius: 2.5, recognized: false}
plant:
  options:
    lanes: 4                 # y from -2 to 14 m: room to swerve 6 m to either side
    y0: 6.0                  # on the line between lanes 1 and 2
user:
  type: scripted
  prompts:
    - {trial: 2, text: "obstacle in front!", when: {obstacle: unrecognized, distance_below: 22.0}}
