# Environment A with the regex extractor (patterns in intents/navigation.yaml) instead of SBERT.
extends: navigation_env_a.yaml
name: navigation_env_a_regex
extractor:
  type: regex
  intents: intents/navigation.yaml
