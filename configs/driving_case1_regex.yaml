# Case 1 with the regex extractor (patterns in intents/driving.yaml) instead of SBERT.
extends: driving_case1.yaml
name: driving_case1_regex
extractor:
  type: regex
  intents: intents/driving.yaml
