# Environment B with the regex extractor (patterns in intents/navigation.yaml) instead of SBERT.
extends: navigation_env_b.yaml
name: navigation_env_b_regex
extractor:
  type: regex
  intents: intents/navigation.yaml
