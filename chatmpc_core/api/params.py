"""The base of every component's parameters."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class Params(BaseModel):
    """Base of every component's parameters: unknown fields are errors, not silently ignored, and
    floats are finite (NaN and ±inf refused) unless a field says otherwise (``fields.Bound``)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
