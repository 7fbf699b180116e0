"""Capabilities: what a component may require of another (``Component.requires``), and what a
sweep may ask of simulated users. Each is a runtime-checkable protocol, checked once at build
time."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from chatmpc_core.api.world import Theta

from chatmpc_core.api.params import Params

# --- capabilities: what a component may require of another (``Component.requires``) ----------------
#
# Each is a protocol: a component has the capability when it has these members; nothing needs to
# inherit from them. The first line of each docstring is how errors name the capability.


@runtime_checkable
class LinearModelPlant(Protocol):
    """a plant with a linear model (``linear_model() -> (A, B)``, the position in the first two states)

    x(k+1) = A x(k) + B u(k) exactly, with the same Δt as the plant's ``dt``."""

    def linear_model(self) -> tuple[np.ndarray, np.ndarray]: ...


@runtime_checkable
class KinematicModelPlant(Protocol):
    """a plant with a kinematic model (``kinematic_model()`` with ``dt``, ``wheelbase``, ``steer_bound``)

    A car-like plant: the state is [x, y, heading ψ, speed v], the input the steering angle δ."""

    def kinematic_model(self) -> Any: ...


@runtime_checkable
class ReplayingUser(Protocol):
    """a user that says a record's prompts again (``chatmpc replay``)

    The replay's record asks it which recorded prompt an event replays, and after each trial
    which recorded prompts it could not say (the trial ended before their moment)."""

    def claim(self, kind: str, text: str) -> dict | None: ...

    def missed(self, trial: int, last_trial: bool) -> list[dict]: ...


# --- capabilities of simulated users (what a sweep may ask of them) ----------------------------
#
# Protocols: a user has the capability when it has these members; nothing needs to inherit them.


@runtime_checkable
class ThetaUser(Protocol):
    """a user that knows the θ it wants (``set_theta(θ)``, ``satisfied()``)

    Such a user can be run without a plant: told θ, it says what it wants changed."""

    def set_theta(self, theta: Theta) -> None: ...

    def satisfied(self) -> bool: ...


@runtime_checkable
class ExplainingUser(Protocol):
    """a user that says which marker it means (``meant``, ``utterances``, ``log``, ``prompts``)

    ``meant``: the marker of its last round (None when silent); ``utterances``: that round's
    (sentence, one-hot marker) pairs; ``log``: every such pair so far; ``prompts``: the rounds
    it spoke in so far."""

    meant: dict[str, int] | None
    utterances: list[tuple[str, dict[str, int]]]
    log: list[tuple[str, dict[str, int]]]
    prompts: int


@dataclass(frozen=True)
class BatchRule:
    """What a θ user wants, said so that many of them can be simulated at once.

    ``assumption`` is the paper's: 1, it asks for -sgn(θ_i - θ*_i) on every parameter every
    round (the gradient oracle of Theorem 1); 2, it is silent about θ_i inside
    [θ*_i - ε_i, θ*_i + ε_i] (Theorem 2). It speaks as :func:`chatmpc_core.language.simulated.batch_marker`
    says, with ``choose``, ``p_missing`` and ``p_wrong``."""

    assumption: Literal[1, 2]
    choose: str
    p_missing: float
    p_wrong: float


@runtime_checkable
class VectorisableUser(ThetaUser, ExplainingUser, Protocol):
    """a simulated user that can be vectorised (``batch_rule(params)``: the rule it follows)

    It holds θ* (and ε) and decides from θ alone; the sweep's vectorised engine runs many such
    users at once by the rule. A subclass that changes what is said overrides ``batch_rule``
    (None: run it one by one)."""

    @classmethod
    def batch_rule(cls, params: Params) -> BatchRule | None: ...


def capability_text(protocol: type) -> str:
    """How errors name a capability: the first line of its docstring."""
    doc = (protocol.__doc__ or protocol.__name__).strip()
    return doc.splitlines()[0]

__all__ = ['LinearModelPlant', 'KinematicModelPlant', 'ReplayingUser', 'ThetaUser', 'ExplainingUser', 'BatchRule', 'VectorisableUser', 'capability_text']
