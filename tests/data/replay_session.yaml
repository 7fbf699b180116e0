# A session for the replay tests: prompts before trials and during them, an undo, regex extractor.
extends: ../../configs/navigation_env_a_regex.yaml
name: replay_session
user:
  type: scripted
  prompts:
    - {trial: 1, step: 6, text: "Separate from the vase."}
    - {trial: 2, text: "You don't have to be so careful about the toy."}
    - {trial: 2, step: 4, text: "Keep away from the toy."}
    - {trial: 2, step: 9, text: "undo"}
    - {trial: 3, text: "is it going to rain?"}
runtime:
  trials: 3
  max_steps: 60
