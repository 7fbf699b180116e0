"""A point mass with linear drag: v(k+1) = (1 - c Δt) v(k) + Δt u(k), p(k+1) = p(k) + Δt v(k).

It offers ``linear_model()``, so the bundled ``cbf_mpc`` controller can drive it unchanged."""

import numpy as np
from pydantic import Field

from chatmpc_core import Params, Plant, hookimpl


class DragIntegratorParams(Params):
    dt: float = Field(0.2, gt=0, description="Step interval Δt in seconds.")
    drag: float = Field(0.5, ge=0, description="Linear drag coefficient c in 1/s.")
    x0: tuple[float, float, float, float] = Field((-5.0, -5.0, 0.0, 0.0), description="[x1, x2, v1, v2].")


class DragIntegrator(Plant):
    Params = DragIntegratorParams

    def __init__(self, params, context):
        super().__init__(params, context)
        self.dt = params.dt
        self.A, self.B = self.linear_model()
        self.x = np.array(params.x0, dtype=float)

    def linear_model(self):
        dt, c = self.dt, self.params.drag
        A = np.eye(4)
        A[0, 2] = A[1, 3] = dt
        A[2, 2] = A[3, 3] = 1.0 - c * dt
        B = np.zeros((4, 2))
        B[2, 0] = B[3, 1] = dt
        return A, B

    def reset(self):
        self.x = np.array(self.params.x0, dtype=float)
        return self.x.copy()

    def step(self, u):
        self.x = self.A @ self.x + self.B @ np.asarray(u, dtype=float)
        return self.x.copy()

    def position(self, x):
        return np.asarray(x[:2], dtype=float)


@hookimpl
def register_plants(register):
    register("drag_integrator", DragIntegrator)
