# The session in tests/data/records/format1, recorded by chatmpc 0.1.0 before records had a
# format version (format 1):
#   chatmpc run tests/data/format1_session.yaml --out tests/data/records/format1 --set output.figures=false
extends: ../../configs/navigation_env_a_regex.yaml
name: format1_session
user:
  type: scripted
  prompts:
    - {trial: 1, step: 5, text: "Separate from the vase."}
    - {trial: 2, text: "You don't have to be so careful about the toy."}
runtime:
  trials: 2
  max_steps: 40
