# The session in tests/data/records/sbert_session, recorded with the SBERT extractor by
#   chatmpc run tests/data/sbert_session.yaml --out tests/data/records/sbert_session --set output.figures=false
# (then versions.json's config_files made relative to the repository).
extends: ../../configs/navigation_env_a.yaml
name: sbert_session
user:
  type: scripted
  prompts:
    - {trial: 2, text: "I'm worried you'll knock the vase over."}
    - {trial: 2, step: 8, text: "Don't be so timid around the toy."}
    - {trial: 3, text: "Separate from the vase."}
runtime:
  trials: 3
  max_steps: 60
