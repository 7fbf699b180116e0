"""Intent sets: intent name → marker by parameter name, a reply, example prompts, patterns.

One YAML file serves every extractor: learned ones read ``examples``, the regex one ``patterns``.

    intents:
      away_from_vase:
        description: Keeping more distance from the vase
        marker: {vase: -1}
        examples: ["Please separate from the vase."]
        patterns: ['\\b(separate|away)\\b.*\\bvase\\b']
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from chatmpc_core.config import RawConfig, problems_from, read_yaml
from chatmpc_core.errors import ConfigError, Problem
from chatmpc_core.interfaces import Intent


class IntentSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = ""
    description: str = Field("", description="What the controller will do, said to the user.")
    marker: dict[str, int] = Field(description="Parameter name → -1, 0 or +1.")
    examples: list[str] = Field(default_factory=list)
    patterns: list[str] = Field(default_factory=list)

    @field_validator("marker")
    @classmethod
    def _signs(cls, marker: dict[str, int]) -> dict[str, int]:
        bad = {k: v for k, v in marker.items() if v not in (-1, 0, 1)}
        if bad:
            raise ValueError(f"marker values must be -1, 0 or +1, got {bad}")
        if not any(marker.values()):
            raise ValueError("a marker must move at least one parameter")
        return marker


class IntentFile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    intents: dict[str, IntentSpec]


def load_intents(path: Path, parameters: Sequence[str] = ()) -> list[IntentSpec]:
    """Read and check an intents file; with ``parameters``, every marker must name only those."""
    data, locations = read_yaml(path)
    raw = RawConfig(data if isinstance(data, dict) else {}, locations, [path])
    if not isinstance(data, dict) or "intents" not in data:
        # Its keys are not listed: the file may be anything (a secret, another program's file).
        raise ConfigError(Problem("not an intents file (expected a mapping with 'intents')", str(path), 1))
    try:
        parsed = IntentFile.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(problems_from(exc, raw)) from None
    out = []
    problems = []
    for name, spec in parsed.intents.items():
        unknown = sorted(set(spec.marker) - set(parameters)) if parameters else []
        if unknown:
            problems.append(
                raw.problem(
                    ("intents", name, "marker"),
                    f"unknown parameter(s) {', '.join(unknown)}; the controller has "
                    f"{', '.join(parameters)}",
                )
            )
        out.append(spec.model_copy(update={"name": name}))
    if problems:
        raise ConfigError(problems)
    if not out:
        raise ConfigError(Problem("no intents defined", str(path), 1, "intents"))
    return out


def describe(intent: IntentSpec) -> str:
    """The reply's first words for an intent without a description."""
    if intent.description:
        return intent.description
    moves = [f"{'raising' if s > 0 else 'lowering'} {k}" for k, s in intent.marker.items() if s]
    return ", ".join(moves).capitalize()


def understood(intent: IntentSpec, prompt: str, confidence: float) -> Intent:
    """The extractor's answer when ``prompt`` means ``intent``."""
    return Intent(
        prompt=prompt,
        name=intent.name,
        marker=dict(intent.marker),
        confidence=float(confidence),
        understood=True,
        description=describe(intent),
    )
