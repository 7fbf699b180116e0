# Case 2 of §V-B with the paper's controller: start (104, 85) heading -120°,
# "an obstacle is present in the right frontal area."
extends: driving_base.yaml
name: driving_case2_paper
plant: {x0: 104.0, y0: 85.0, heading_deg: -120.0}
user:
  type: scripted
  prompts:
    # The right-front disc goes 10 m ahead: the driver speaks when the obstacle is 13 m ahead
    # (1.6 s at 8 m/s), so the disc lands just short of it.
    - trial: 2
      text: "an obstacle is present in the right frontal area."
      when: {obstacle: unrecognized, distance_below: 13.0}
