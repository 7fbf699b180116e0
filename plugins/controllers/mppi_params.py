"""The parameters of ``mppi`` (paper §V-B: N samples, horizon H, σ, temperature λ, w_obs, ...)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from chatmpc_core import Params

_PAPER_OFFSETS = {"left_front": (10.0, -0.2), "front": (20.0, 0.0), "right_front": (10.0, 0.2)}


class MppiParams(Params):
    samples: int = Field(500, ge=1, le=1_000_000, description="Number of sampled steering sequences N.")
    horizon: int = Field(50, ge=2, le=10_000, description="Prediction horizon H in steps.")
    sigma: float = Field(0.5, gt=0, description="Standard deviation σ of the steering noise (rad).")
    temperature: float = Field(1.0, gt=0, description="Temperature T of the weights exp(-J/T).")
    w_obs: float = Field(1000.0, ge=0, description="Weight w_obs of the obstacle term.")
    rho: float = Field(
        0.95, gt=0, le=1, description="Discount ρ of the obstacle term (the paper leaves it open)."
    )
    goal_cost: Literal["squared", "distance"] = Field(
        "squared",
        description="'squared': dist² per step (paper); 'distance': goal_weight · dist per step.",
    )
    goal_weight: float = Field(1.0, gt=0, description="Weight of the 'distance' goal term.")
    goal_radius: float | None = Field(
        None, ge=0, description="Radius of the goal region (m); default: the goal tolerance."
    )
    obstacle_margin: float = Field(
        0.0, ge=0, description="Added to every disc's radius in the cost (m)."
    )
    virtual_radius: float = Field(4.0, gt=0, description="Baseline radius r of a virtual disc (m).")
    offsets: dict[str, tuple[float, float]] = Field(
        default_factory=lambda: dict(_PAPER_OFFSETS),
        description="θ name → (distance ahead in m, angle from the heading in rad) of its disc.",
    )
    theta_upper: float = Field(5.0, gt=0, description="Designer bound on every θ_i (0 ≤ θ_i).")
    dtype: Literal["float32", "float64"] = Field("float32", description="Floating-point type.")
    backend: Literal["numpy", "torch"] = Field("numpy", description="Array library.")
    device: str = Field(
        "cpu", description="Torch device ('cpu', 'cuda', 'cuda:1', or 'auto': a GPU if present)."
    )
    chunk: int = Field(
        2048, ge=1, le=1_000_000, description="numpy: samples costed at a time, so the buffers stay in cache."
    )
    predict_plan: bool = Field(
        False, description="Return the plan's predicted positions in Action.plan (costs ~5%)."
    )

    @field_validator("offsets")
    @classmethod
    def _some_offsets(cls, value: dict) -> dict:
        if not value:
            raise ValueError("give at least one virtual-obstacle offset")
        return value
