"""The sign-step update law shared by the bundled updaters (paper eqs. (3)-(4), Remark 1).

θ_i(τ+1) = clamp(θ_i(τ) + s_i(τ) η_i(τ)), with η_i multiplied by γ_i on a flip. The law runs
in a coordinate ``y = forward(θ)``: the identity for the additive updater, ``log`` for the
multiplicative one (so θ_i ← η_i^{s_i} θ_i and the convergence theory carries over).
"""

from __future__ import annotations

import math
from typing import Literal, Mapping, Sequence

from pydantic import Field

from chatmpc_core.errors import ComponentError
from chatmpc_core.interfaces import (
    Marker,
    ParameterSpec,
    ParameterUpdater,
    Params,
    UpdaterState,
)

PerParameter = float | dict[str, float]

FlipRule = Literal["last_nonzero", "previous"]


class SignStepParams(Params):
    gamma: PerParameter = Field(
        0.5, description="Decay γ_i ∈ (0, 1) of the step on a flip; one value or per parameter."
    )
    flip_rule: FlipRule = Field(
        "last_nonzero",
        description="What a flip compares with: the last non-zero marker of that parameter "
        "(default; converges when prompts about different parameters interleave) or the "
        "previous marker literally, as written in the paper (s_i(τ)·s_i(τ-1) = -1).",
    )


class SignStepUpdater(ParameterUpdater):
    """Base of updaters that follow the sign-step law in some coordinate."""

    def forward(self, theta: float) -> float:
        return theta

    def inverse(self, y: float) -> float:
        return y

    def step_size(self, eta: float) -> float:
        """The step in the law's coordinate for a step η given in the user's terms."""
        return eta

    def decayed(self, eta: float, gamma: float) -> float:
        return gamma * eta

    def check_spec(self, spec: ParameterSpec) -> None:
        """Raise ComponentError if this updater cannot move ``spec`` (e.g. log of a bound ≤ 0)."""

    def initial(self, specs: Sequence[ParameterSpec]) -> UpdaterState:
        self.specs = {s.name: s for s in specs}
        for spec in specs:
            self.check_spec(spec)
        self.eta0 = self._per_parameter("eta0", self.params.eta0)
        self.gamma = self._per_parameter("gamma", self.params.gamma)
        for name, g in self.gamma.items():
            if not 0.0 < g < 1.0:
                raise ComponentError(f"gamma for {name!r} must be in (0, 1), got {g}", "gamma")
        return UpdaterState(
            theta={s.name: s.initial for s in specs},
            eta=dict(self.eta0),
            last_sign={s.name: 0 for s in specs},
        )

    def _per_parameter(self, field: str, value: PerParameter) -> dict[str, float]:
        if not isinstance(value, Mapping):
            return {name: float(value) for name in self.specs}
        unknown = sorted(set(value) - set(self.specs))
        if unknown:
            raise ComponentError(
                f"unknown parameter(s) {', '.join(unknown)}; the controller has "
                f"{', '.join(self.specs)}",
                field,
            )
        missing = sorted(set(self.specs) - set(value))
        if missing:
            raise ComponentError(f"no value for parameter(s) {', '.join(missing)}", field)
        return {name: float(value[name]) for name in self.specs}

    def update(self, state: UpdaterState, marker: Marker) -> UpdaterState:
        unknown = sorted(set(marker) - set(self.specs))
        if unknown:
            raise ValueError(f"marker names unknown parameter(s): {', '.join(unknown)}")
        theta, eta, last = dict(state.theta), dict(state.eta), dict(state.last_sign)
        for name, spec in self.specs.items():
            s = int(marker.get(name, 0))
            if s not in (-1, 0, 1):
                raise ValueError(f"marker for {name!r} must be -1, 0 or +1, got {s}")
            if s * last[name] == -1:
                eta[name] = self.decayed(eta[name], self.gamma[name])
            if s != 0:
                y = self.forward(theta[name]) + s * self.step_size(eta[name])
                theta[name] = spec.clamp(self.inverse(y))
            if s != 0 or self.params.flip_rule == "previous":
                last[name] = s
        return UpdaterState(theta=theta, eta=eta, last_sign=last)


class LogStepMixin:
    """Run the law on log θ: θ stays positive and a step η is a factor."""

    def forward(self, theta: float) -> float:
        return math.log(theta)

    def inverse(self, y: float) -> float:
        return math.exp(y)

    def step_size(self, eta: float) -> float:
        return math.log(eta)

    def decayed(self, eta: float, gamma: float) -> float:
        return eta**gamma
