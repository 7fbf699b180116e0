# Navigation intents (paper §V-A). θ_vase, θ_toy are CBF decay rates: smaller keeps more distance,
# so "keep away" lowers θ (marker -1) and "you can come closer" raises it (+1).
# `examples` train the learned extractors (Table II of the paper first); `patterns` drive `regex`.
# Patterns are tried in file order, intent by intent; the first match wins, so the intents that
# relax caution (with their negations, "don't have to be careful") come before those that add it.
intents:
  closer_to_vase:
    description: Allowing the robot closer to the vase
    marker: {vase: 1}
    examples:
      - Can you approach to the vase?
      - Please approach to the vase.
      - You do not need to care about the vase.
      - You do not need to be careful about the vase.
      - You do not have to care about the vase so much.
    patterns:
      - "\\b(don'?t|do not|does not|doesn'?t|no need|needn'?t|not|never mind|stop)\\b[^.]*\\b(care|careful|cautious|worry|worried|nervous|scared|afraid|avoid)\\w*\\b[^.]*\\bvase\\b"
      - "^(?!.*\\b(don'?t|do not|never|stop|no)\\b).*\\b(approach|closer|nearer)\\b[^.]*\\bvase\\b"
      - "\\b(relax|loosen|less careful|less cautious|too far|too much distance)\\b[^.]*\\bvase\\b"
      - "\\bvase\\b[^.]*\\b(is fine|is ok|okay|doesn'?t matter|is not fragile|isn'?t fragile|is sturdy)\\b"
  closer_to_toy:
    description: Allowing the robot closer to the toy
    marker: {toy: 1}
    examples:
      - Can you approach to the toy?
      - Please approach to the toy.
      - You do not need to care about the toy.
      - You do not need to be careful about the toy.
      - You do not have to care about the toy so much.
    patterns:
      - "\\b(don'?t|do not|does not|doesn'?t|no need|needn'?t|not|never mind|stop)\\b[^.]*\\b(care|careful|cautious|worry|worried|nervous|scared|afraid|avoid)\\w*\\b[^.]*\\btoy\\b"
      - "^(?!.*\\b(don'?t|do not|never|stop|no)\\b).*\\b(approach|closer|nearer)\\b[^.]*\\btoy\\b"
      - "\\b(relax|loosen|less careful|less cautious|too far|too much distance)\\b[^.]*\\btoy\\b"
      - "\\btoy\\b[^.]*\\b(is fine|is ok|okay|doesn'?t matter|is not fragile|isn'?t fragile|is sturdy)\\b"
  away_from_vase:
    description: Keeping more distance from the vase
    marker: {vase: -1}
    examples:
      - Can you separate from the vase?
      - Please separate from the vase.
      - It is too close to the vase.
      - Too close to the vase.
      - You are too close to the vase
    patterns:
      - "\\b(separate|away|distance|further|farther|clear|careful|cautious|avoid|wider|berth|space|room)\\b[^.]*\\bvase\\b"
      - "\\btoo (close|near)\\b[^.]*\\bvase\\b"
      - "\\bvase\\b[^.]*\\b(too close|too near|fragile|careful|wider|more space|more room)\\b"
      - "\\b(don'?t|do not|never)\\s+(get|go|come)\\s+(any\\s+)?(closer|near)[^.]*\\bvase\\b"
  away_from_toy:
    description: Keeping more distance from the toy
    marker: {toy: -1}
    examples:
      - Can you separate from the toy?
      - Please separate from the toy.
      - It is too close to the toy.
      - Too close to the toy.
      - You are too close to the toy
    patterns:
      - "\\b(separate|away|distance|further|farther|clear|careful|cautious|avoid|wider|berth|space|room)\\b[^.]*\\btoy\\b"
      - "\\btoo (close|near)\\b[^.]*\\btoy\\b"
      - "\\btoy\\b[^.]*\\b(too close|too near|fragile|careful|wider|more space|more room)\\b"
      - "\\b(don'?t|do not|never)\\s+(get|go|come)\\s+(any\\s+)?(closer|near)[^.]*\\btoy\\b"
