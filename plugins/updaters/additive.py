"""Additive updater: θ(τ+1) = θ(τ) + s(τ) ⊙ η(τ), η_i ← γ_i η_i on a flip (paper eqs. (3)-(4))."""

from pydantic import Field, field_validator

from chatmpc_core import hookimpl
from chatmpc_core.language.updating import PerParameter, SignStepParams, SignStepUpdater


class AdditiveParams(SignStepParams):
    eta0: PerParameter = Field(1.0, description="Initial step η0_i > 0; one value or per parameter.")

    @field_validator("eta0")
    @classmethod
    def _positive(cls, value: PerParameter) -> PerParameter:
        values = value.values() if isinstance(value, dict) else [value]
        if any(v <= 0 for v in values):
            raise ValueError("steps eta0 must be > 0")
        return value


class AdditiveUpdater(SignStepUpdater):
    Params = AdditiveParams


@hookimpl
def register_updaters(register):
    register("additive", AdditiveUpdater)
