# Case 1 of §V-B with the paper's controller: start (106, 85) heading -90°, "obstacle in front!".
extends: driving_base.yaml
name: driving_case1_paper
plant: {x0: 106.0, y0: 85.0, heading_deg: -90.0}
user:
  type: scripted
  prompts:
    # The front disc goes 20 m ahead: the driver speaks when the obstacle is 22 m ahead
    # (2.75 s at 8 m/s), so the disc lands just short of it.
    - {trial: 2, text: "obstacle in front!", when: {obstacle: unrecognized, distance_below: 22.0}}
