"""Double integrator in the plane (paper §V-A, eq. (14)): state [x1, x2, v1, v2], input [a1, a2]."""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from chatmpc_core import Params, Plant, hookimpl


class DoubleIntegratorParams(Params):
    dt: float = Field(0.2, gt=0, description="Step interval Δt in seconds.")
    x0: tuple[float, float, float, float] = Field(
        (-5.0, -5.0, 0.0, 0.0), description="Initial state [x1, x2, v1, v2]."
    )


class DoubleIntegrator(Plant):
    """x(k+1) = A x(k) + B u(k) with the paper's (forward-Euler) A and B.

    Position advances with the velocity held over the step, so the path between two samples is
    the straight segment (the base class's ``path``)."""

    Params = DoubleIntegratorParams
    input_dim = 2

    def __init__(self, params: DoubleIntegratorParams, context) -> None:
        super().__init__(params, context)
        self.dt = params.dt
        self.A, self.B = self.linear_model()
        self.x = np.array(params.x0, dtype=float)

    def linear_model(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) of x(k+1) = A x + B u; position is x[:2]. Linear-MPC controllers use it."""
        dt = self.dt
        A = np.eye(4)
        A[0, 2] = A[1, 3] = dt
        B = np.zeros((4, 2))
        B[2, 0] = B[3, 1] = dt
        return A, B

    def reset(self) -> np.ndarray:
        self.x = np.array(self.params.x0, dtype=float)
        return self.x.copy()

    def step(self, u: np.ndarray) -> np.ndarray:
        self.x = self.A @ self.x + self.B @ np.asarray(u, dtype=float)
        return self.x.copy()

    def position(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x[:2], dtype=float)

    def heading(self, x: np.ndarray) -> float | None:
        """The direction of the velocity; None at rest."""
        v1, v2 = float(x[2]), float(x[3])
        return math.atan2(v2, v1) if math.hypot(v1, v2) > 1e-9 else None


@hookimpl
def register_plants(register):
    register("double_integrator", DoubleIntegrator)
