"""Multiplicative updater (paper Remark 1): θ_i ← η_i^{s_i} θ_i, run as the additive law on log θ.

A step η_i > 1 is a factor (η = 2: 0.4 → 0.2 or 0.8); on a flip log η_i ← γ_i log η_i."""

from pydantic import Field, field_validator

from chatmpc_core import hookimpl
from chatmpc_core.api.errors import ComponentError
from chatmpc_core.language.updating import LOG_LAW, PerParameter, SignStepParams, SignStepUpdater


class MultiplicativeParams(SignStepParams):
    eta0: PerParameter = Field(2.0, description="Initial factor η0_i > 1; one value or per parameter.")

    @field_validator("eta0")
    @classmethod
    def _above_one(cls, value: PerParameter) -> PerParameter:
        values = value.values() if isinstance(value, dict) else [value]
        if any(v <= 1 for v in values):
            raise ValueError("factors eta0 must be > 1")
        return value


class MultiplicativeUpdater(SignStepUpdater):
    Params = MultiplicativeParams
    law = LOG_LAW  # θ_i ← η_i^{s_i} θ_i: the additive law on log θ

    def check_spec(self, spec) -> None:
        if spec.lower <= 0:
            raise ComponentError(
                f"parameter {spec.name!r} has lower bound {spec.lower}; the multiplicative "
                "updater needs positive bounds (use 'additive' for parameters that can be ≤ 0)"
            )


@hookimpl
def register_updaters(register):
    register("multiplicative", MultiplicativeUpdater)
