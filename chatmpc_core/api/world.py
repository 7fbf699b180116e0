"""What the loop talks about: obstacles, the environment, θ and its specs, intents and the
questions an extractor may ask back."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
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
class Target:
    """A request with a number: the trial's evaluation output ``quantity`` for ``object`` (the
    closest clearance to its edge, metres, by default) should be at least ``lower`` and at most
    ``upper`` (None: no limit on that side). ``text``: the words it was read from."""

    lower: float | None = None
    upper: float | None = None
    object: str | None = None
    """The object the number is about; None: the one named like the parameter."""
    quantity: str = "min_clearance"
    text: str = ""

    def __post_init__(self) -> None:
        for side in (self.lower, self.upper):
            if side is not None and not math.isfinite(side):
                raise ValueError(f"a target's limits must be finite numbers, got {side}")
        if self.lower is None and self.upper is None:
            raise ValueError("a target needs a lower limit, an upper limit or both")
        if self.lower is not None and self.upper is not None and self.lower > self.upper:
            raise ValueError(f"a target's lower limit {self.lower} is above its upper limit {self.upper}")

    def holds(self, value: float) -> bool:
        return (self.lower is None or value >= self.lower) and (self.upper is None or value <= self.upper)

    def describe(self) -> str:
        """'≥ 1.50 m', '≤ 0.30 m' or '1.00–2.00 m'."""
        if self.upper is None:
            return f"≥ {self.lower:.2f} m"
        if self.lower is None:
            return f"≤ {self.upper:.2f} m"
        return f"{self.lower:.2f}–{self.upper:.2f} m"

    def as_dict(self) -> dict:
        return {"lower": self.lower, "upper": self.upper, "object": self.object,
                "quantity": self.quantity, "text": self.text}


@dataclass(frozen=True)
class Intent:
    """What an extractor understood of a prompt.

    ``marker`` may set several components at once ({vase: -1, toy: +1}). With a
    ``clarification`` the extractor could not tell its options apart: the interpreter changes
    nothing and asks the question; the person's next words pick an option. ``targets``
    (plugin API 1.2, optional): numbers the prompt gave, by parameter ("at least 1.5 m from the
    vase" → {vase: Target(lower=1.5)}); updaters that keep standing requests use them, others
    ignore them.
    """

    prompt: str
    name: str | None
    marker: dict[str, int]
    confidence: float
    understood: bool
    description: str = ""
    clarification: Clarification | None = None
    targets: dict[str, Target] = field(default_factory=dict)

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

__all__ = ['Obstacle', 'Environment', 'ParameterSpec', 'Option', 'Clarification', 'Target', 'Intent', 'Theta', 'Marker']
