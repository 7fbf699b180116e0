intents:
  faster:
    description: Pushing harder towards the goal
    marker: {gain: 1}
    examples: [faster please, hurry up]
    patterns: ["\\b(faster|hurry|quicker)\\b"]
  slower:
    description: Taking it easier
    marker: {gain: -1}
    examples: [slower please, calm down]
    patterns: ["\\b(slower|calm|gentler)\\b"]
