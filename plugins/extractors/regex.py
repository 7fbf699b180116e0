"""Regex extractor: the first intent (in file order) with a pattern that matches wins.

Deterministic and dependency-free; a baseline and a fallback for the learned extractors."""

from __future__ import annotations

import re
from pathlib import Path

from pydantic import Field

from chatmpc_core.fields import ConfigPath
from chatmpc_core import Intent, IntentExtractor, Params, hookimpl
from chatmpc_core.config import RawConfig, read_yaml
from chatmpc_core.errors import ConfigError, ComponentError
from chatmpc_core.intents import load_intents, understood


class RegexParams(Params):
    intents: ConfigPath = Field(description="Intents YAML file (relative to the config file).")
    case_sensitive: bool = Field(False, description="Match letter case exactly.")


class RegexExtractor(IntentExtractor):
    Params = RegexParams

    def __init__(self, params: RegexParams, context) -> None:
        super().__init__(params, context)
        path = context.resolve(params.intents)
        if not path.exists():
            raise ComponentError(f"intents file not found: {path}", "intents")
        self.intents = load_intents(path, [p.name for p in context.parameters])
        flags = 0 if params.case_sensitive else re.IGNORECASE
        self.compiled = []
        for intent in self.intents:
            for i, pattern in enumerate(intent.patterns):
                try:
                    self.compiled.append((intent, re.compile(pattern, flags)))
                except re.error as exc:
                    raw = RawConfig(*read_yaml(path), files=[path])
                    where = ("intents", intent.name, "patterns", i)
                    raise ConfigError(raw.problem(where, f"bad regex: {exc}")) from None
        if not self.compiled:
            raise ComponentError(f"{path} has no patterns for the regex extractor", "intents")

    def extract(self, prompt: str) -> Intent:
        for intent, pattern in self.compiled:
            if pattern.search(prompt):
                return understood(intent, prompt, 1.0)
        return Intent.not_understood(prompt)


@hookimpl
def register_extractors(register):
    register("regex", RegexExtractor)
