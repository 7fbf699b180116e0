"""What the loop talks about: obstacles, the environment, θ and its specs, intents and the
questions an extractor may ask back."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping


# --- the world ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Obstacle:
    """A disc in the plane. ``recognized``: whether the controller's sensors know about it."""

    name: str
    center: tuple[float, float]
    radius: float
    recognized: bool = True


@dataclass(frozen=True)
class Environment:
    """What the experiment takes place in: obstacles and the goal region (a disc)."""

    obstacles: tuple[Obstacle, ...] = ()
    goal: tuple[float, float] = (0.0, 0.0)
    goal_tolerance: float = 0.1

    @property
    def recognized(self) -> tuple[Obstacle, ...]:
        return tuple(o for o in self.obstacles if o.recognized)


# --- θ -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ParameterSpec:
    """One named controller parameter θ_i: its initial value θ0_i and the designer's bounds."""

    name: str
    initial: float
    lower: float = -math.inf
    upper: float = math.inf
    description: str = ""

    def __post_init__(self) -> None:
        if not self.lower <= self.initial <= self.upper:
            raise ValueError(
                f"parameter {self.name!r}: initial value {self.initial} is outside its bounds "
                f"[{self.lower}, {self.upper}]"
            )

    def clamp(self, value: float) -> float:
        return min(max(value, self.lower), self.upper)


Theta = Mapping[str, float]
Marker = Mapping[str, int]
"""An update marker s ∈ {-1, 0, +1}^q, addressed by parameter name; absent names mean 0."""


@dataclass(frozen=True)
class Option:
    """One answer to a clarifying question: what it is called, the marker it applies, and the
    words that choose it ("more", "further", "first", ...; compared in lower case)."""

    label: str
    marker: dict[str, int]
    answers: tuple[str, ...] = ()


@dataclass(frozen=True)
class Clarification:
    """A question the interpreter asks back instead of guessing (θ stays until it is answered)."""

    question: str
    options: tuple[Option, ...]


@dataclass(frozen=True)
class Intent:
    """What an extractor understood of a prompt.

    ``marker`` may set several components at once ({vase: -1, toy: +1}). With a
    ``clarification`` the extractor could not tell its options apart: the interpreter changes
    nothing and asks the question; the person's next words pick an option.
    """

    prompt: str
    name: str | None
    marker: dict[str, int]
    confidence: float
    understood: bool
    description: str = ""
    clarification: Clarification | None = None

    @classmethod
    def not_understood(cls, prompt: str, confidence: float = 0.0) -> "Intent":
        return cls(prompt=prompt, name=None, marker={}, confidence=confidence, understood=False)

    @classmethod
    def asking(cls, prompt: str, clarification: Clarification, confidence: float = 0.0) -> "Intent":
        """The answer of an extractor that cannot decide between ``clarification.options``."""
        return cls(
            prompt=prompt, name=None, marker={}, confidence=confidence, understood=False,
            clarification=clarification,
        )

__all__ = ['Obstacle', 'Environment', 'ParameterSpec', 'Option', 'Clarification', 'Intent', 'Theta', 'Marker']
