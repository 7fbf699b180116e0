"""The fields of the CBF-MPC controller (:mod:`chatmpc_plugins.controllers.cbf_mpc`)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from chatmpc_core import Params

_PAPER_THETA0 = 0.4


class CbfMpcParams(Params):
    horizon: int = Field(20, ge=1, le=1000, description="Prediction horizon H in steps.")
    stage_state_weight: float = Field(
        1.0, ge=0, description="Weight of |x - x_goal|² on every predicted state x(k+1..k+H)."
    )
    stage_input_weight: float = Field(
        1.0, ge=0, description="Weight of |u|² on every predicted input u(k..k+H-1)."
    )
    terminal_weight: float = Field(
        1000.0, ge=0, description="Extra weight of |x - x_goal|² on the last state x(k+H)."
    )
    input_bound: float = Field(
        1.0, gt=0, description="Bound on every input component, |u_i| ≤ bound."
    )
    margin: float = Field(
        0.05,
        ge=0,
        description=(
            "Clearance (m) added to every obstacle radius in the barrier. The CBF holds at the "
            "samples only; a straight step of length s between two points outside a disc of "
            "radius sqrt(R² + s²/4) stays outside the disc of radius R, so 0.05 keeps the "
            "continuous path out for steps up to 0.46 m (2.3 m/s at Δt = 0.2) when R = 0.5. "
            "0 is the paper's barrier exactly."
        ),
    )
    theta0: float | dict[str, float] = Field(
        _PAPER_THETA0,
        description=(
            "Initial CBF decay rate θ for every obstacle, or a mapping obstacle name → θ "
            f"(obstacles it does not name start at {_PAPER_THETA0}, clamped to the bounds)."
        ),
    )
    theta_bounds: tuple[float, float] = Field(
        (0.01, 1.0),
        description="Designer bounds (lower, upper) on every θ; 0 < lower ≤ upper ≤ 1.",
    )
    solver: Literal["daqp", "osqp", "clarabel"] = Field(
        "daqp",
        description=(
            "QP solver. 'daqp' (default: the fastest that gives the same closed loop, about "
            "10x faster than 'clarabel' at horizon 20): dual active set on the QP condensed onto "
            "the inputs, solved afresh each step (solver_options {warm_start: true} keeps a "
            "workspace); dense, its cost grows as horizon³, so prefer 'clarabel' beyond a "
            "horizon of about 100. 'osqp': ADMM on the condensed QP, warm-started. 'clarabel': "
            "interior point on cvxpy's compiled sparse problem."
        ),
    )
    solver_options: dict[str, Any] = Field(
        default_factory=dict,
        description=(
            "Settings of the chosen solver, passed as is (DAQP: e.g. primal_tol, iter_limit, "
            "and warm_start; OSQP: e.g. eps_abs, max_iter; Clarabel: e.g. max_iter, tol_gap_abs, "
            "then also for the slack QP)."
        ),
    )
    rescue: bool = Field(
        True,
        description=(
            "Check every plan for a way out after it and solve the slack QP when the barrier QP "
            "is infeasible (see the module's 'Fallback'); false: the bare controller."
        ),
    )
    rescue_horizon: int = Field(
        20,
        ge=1,
        le=200,
        description=(
            "Horizon (steps) of the braking-room check and of the slack QP (see the module's "
            "'Fallback'); longer than the controller's own so that it sees far enough to brake "
            "or swerve."
        ),
    )
    kernels: Literal["auto", "numba", "numpy"] = Field(
        "auto",
        description=(
            "How the per-step numeric work of solver daqp or osqp (the condensed QP's data, the "
            "plan's states, the braking-room check) runs: 'numba' compiled kernels (about 2x "
            "faster steps; compiled once and cached in the user's cache folder), 'numpy', or "
            "'auto' (default): numba when it is installed. Same plans either way."
        ),
    )
    backend: Literal["direct", "cvxpy"] = Field(
        "direct",
        description=(
            "'direct': hand the solver its data from a problem built once, without cvxpy in the "
            "step (fast); 'cvxpy': call problem.solve with the solver every step (reference)."
        ),
    )

    @field_validator("theta_bounds")
    @classmethod
    def _bounds_in_unit_interval(cls, value: tuple[float, float]) -> tuple[float, float]:
        lower, upper = value
        if not 0 < lower <= upper <= 1:
            raise ValueError(
                f"theta_bounds must satisfy 0 < lower ≤ upper ≤ 1 (θ = 0 forbids any approach "
                f"and θ > 1 lets h change sign in one step); got ({lower}, {upper})"
            )
        return value

    @model_validator(mode="after")
    def _theta0_within_bounds(self) -> "CbfMpcParams":
        lower, upper = self.theta_bounds
        values = self.theta0.items() if isinstance(self.theta0, dict) else [("theta0", self.theta0)]
        for name, value in values:
            if not lower <= value <= upper:
                raise ValueError(
                    f"theta0 for {name!r} is {value}, outside theta_bounds [{lower}, {upper}]"
                )
        return self
