# Case 2 with the regex extractor (patterns in intents/driving.yaml) instead of SBERT.
extends: driving_case2.yaml
name: driving_case2_regex
extractor:
  type: regex
  intents: intents/driving.yaml
