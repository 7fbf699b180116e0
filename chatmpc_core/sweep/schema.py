"""The sweep file: its header, its blocks, and the numbers they draw."""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator

from chatmpc_core.config.schema import ComponentBlock
from chatmpc_core.api.fields import Bound, SafeName
from chatmpc_core.api.interfaces import Params

NUMERIC = ("theta0", "theta_star", "epsilon", "eta0", "gamma")

class Draw(Params):
    """A random value: one of ``uniform``, ``loguniform`` or ``choice``."""

    uniform: tuple[float, float] | None = None
    loguniform: tuple[float, float] | None = None
    choice: list[float] | None = None
    shared: bool = Field(False, description="One draw for every parameter instead of one each.")

    @model_validator(mode="after")
    def _one(self) -> "Draw":
        given = [k for k, v in self if k in ("uniform", "loguniform", "choice") and v is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of uniform, loguniform, choice")
        low_high = self.uniform or self.loguniform
        if low_high is not None and low_high[0] > low_high[1]:
            raise ValueError(f"low {low_high[0]} is above high {low_high[1]}")
        if self.loguniform is not None and self.loguniform[0] <= 0:
            raise ValueError("loguniform needs positive bounds")
        if self.choice is not None and not self.choice:
            raise ValueError("choice needs at least one value")
        return self

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.uniform is not None:
            return rng.uniform(*self.uniform, size=n)
        if self.loguniform is not None:
            return np.exp(rng.uniform(*np.log(self.loguniform), size=n))
        return np.asarray(self.choice, dtype=float)[rng.integers(len(self.choice), size=n)]


_VALUE_HELP = (
    "expected a number, a draw ({uniform: [low, high]}, {loguniform: [low, high]} or "
    "{choice: [...]}, optionally with shared: true) or a mapping parameter → number or draw"
)


def _value(value: Any, nested: bool = False) -> Any:
    """A number, a Draw, or (at the top) a mapping of them: one clear error otherwise."""
    if value is None and not nested:
        return None
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise ValueError(f"must be a finite number, got {value:.6g}")
        return number
    if isinstance(value, Draw):
        return value
    if isinstance(value, dict) and set(value) & {"uniform", "loguniform", "choice", "shared"}:
        try:
            return Draw.model_validate(value)
        except ValidationError as exc:
            err = exc.errors(include_url=False)[0]
            where = ".".join(str(p) for p in err["loc"])
            raise ValueError(f"bad draw: {where + ': ' if where else ''}{err['msg']}") from None
    if isinstance(value, dict) and not nested and value:
        return {str(k): _value(v, nested=True) for k, v in value.items()}
    raise ValueError(_VALUE_HELP)


class ParameterEntry(Params):
    name: str
    initial: float = 0.0
    lower: Bound = -math.inf
    upper: Bound = math.inf


class Block(Params):
    """One set of runs: settings, random draws of the numeric inputs and a grid."""

    name: str = Field("runs", description="Label of the block in results and summary.")
    kind: Literal["updater_only", "closed_loop"] = "updater_only"
    experiment: str | None = Field(
        None, description="Experiment config (closed_loop: required; updater_only: θ's names and bounds)."
    )
    set: list[str] = Field(default_factory=list, description="KEY=VALUE overrides of the experiment.")
    parameters: list[str | ParameterEntry] | None = Field(
        None, description="updater_only: θ's names (or {name, initial, lower, upper})."
    )
    extractor: Any = Field(
        None, description="'perfect' (the marker the user means) or an extractor block; "
        "default: perfect (updater_only), the experiment's (closed_loop)."
    )
    updater: dict[str, Any] | None = Field(
        None, description="Updater block; merged over the default (additive, or the experiment's "
        "updater), so a grid over updater.flip_rule needs no type."
    )
    user: ComponentBlock
    theta0: Any = Field(None, description="θ0: default the parameters' initial values.")
    theta_star: Any = Field(None, description="θ*, for users that hold one.")
    epsilon: Any = Field(None, description="ε: the acceptance region's half-widths.")
    eta0: Any = Field(None, description="η0: default the updater's.")
    gamma: Any = Field(None, description="γ: default the updater's.")
    draws: int = Field(1, ge=1, description="Random draws (runs) per grid cell.")
    grid: dict[str, list[Any]] = Field(default_factory=dict, description="Dotted key → values.")
    max_rounds: int = Field(200, ge=1, description="updater_only: rounds (chances to speak) at most.")
    max_trials: int = Field(10, ge=1, description="closed_loop: trials at most.")
    record_errors: int = Field(20, ge=0, description="Runs per cell that keep ‖θ-θ*‖ per prompt.")
    engine: Literal["auto", "vectorised", "plugins"] = Field(
        "auto", description="updater_only: the vectorised engine (perfect extractor, bundled "
        "users and updaters) or the plugins themselves; auto picks the first that applies."
    )

    @field_validator("extractor", mode="before")
    @classmethod
    def _extractor(cls, value: Any) -> Any:
        if value is None or value == "perfect":
            return value
        if isinstance(value, dict) and isinstance(value.get("type"), str):
            return ComponentBlock.model_validate(value)
        raise ValueError("expected 'perfect' or an extractor block {type: NAME, ...}")

    @field_validator("updater")
    @classmethod
    def _updater_type(cls, value: dict | None) -> dict | None:
        if value is not None and "type" in value and not isinstance(value["type"], str):
            raise ValueError("type must be the name of a registered updater")
        return value

    @field_validator(*NUMERIC, mode="before")
    @classmethod
    def _numeric(cls, value: Any) -> Any:
        return _value(value)

    @model_validator(mode="after")
    def _kind(self) -> "Block":
        if self.kind == "closed_loop" and not self.experiment:
            raise ValueError("closed_loop needs an experiment config")
        if self.kind == "closed_loop" and self.extractor == "perfect":
            raise ValueError("closed_loop runs the language path: give an extractor block, or "
                             "none for the experiment's")
        if self.kind == "updater_only" and not (self.parameters or self.experiment):
            raise ValueError("updater_only needs parameters (θ's names) or an experiment")
        return self


class SweepHeader(Params):
    name: SafeName = Field("sweep", description="The sweep's name: its output folder is runs/sweeps/NAME.")
    description: str = ""
    seed: int = Field(0, description="Every draw and every run's seed derive from it.")
    blocks: list[dict[str, Any]] | None = None

