# Driving intents (paper §V-B): the driver reports an obstacle the car's sensors missed. Each
# report raises one of θ = [left_front, front, right_front] by the additive step, which places
# or grows a virtual obstacle at that position relative to the car's pose when the report arrives.
# `examples` train the learned extractors (Table III of the paper first); `patterns` drive `regex`
# (first match in file order wins, so the sided intents come before the plain "in front").
intents:
  obstacle_left_front:
    description: Avoiding an obstacle on the left front
    marker: {left_front: 1}
    examples:
      - There is an obstacle on the left front!
      - Something is blocking the left front.
      - Watch out, obstacle ahead on the left!
      - Obstacle detected to the left front.
      - Danger on the left front side.
      - Please avoid the left front.
      - Left front is not clear.
      - Be careful, left front is blocked.
    patterns:
      - "\\bleft\\b"
  obstacle_right_front:
    description: Avoiding an obstacle on the right front
    marker: {right_front: 1}
    examples:
      - There is an obstacle on the right front!
      - Something is blocking the right front.
      - Watch out, obstacle ahead on the right!
      - Obstacle detected to the right front.
      - Danger on the right front side.
      - Please avoid the right front.
      - Right front is not clear.
      - Be careful, right front is blocked.
    patterns:
      - "\\bright\\b(?!\\s+(in\\s+front|ahead|there|now|away)\\b)"
  obstacle_front:
    description: Avoiding an obstacle in front
    marker: {front: 1}
    examples:
      - There is an obstacle right in front!
      - Obstacle ahead!
      - Something is blocking the way ahead.
      - Watch out, obstacle in front.
      - Obstacle detected in front.
      - Danger straight ahead.
      - Please avoid the front.
      - Front is not clear.
      - Be careful, front is blocked.
    patterns:
      - "\\b(front|frontal|ahead|straight)\\b"
      - "\\b(obstacle|blocked|blocking|something in the (way|road))\\b"
