"""Kinematic bicycle with a PI speed loop (paper §V-B): state [x, y, φ, v], input [δ].

    z(k+1) = z(k) + v(k) Δt [cos φ(k), sin φ(k)]
    φ(k+1) = φ(k) + v(k)/L Δt δ(k),        |δ| ≤ steer_bound
    v(k+1) = max(v(k) + Δt a(k), 0),   a(k) = clip(kp e(k) + ki I(k), ±max_accel),
    e(k) = v_target - v(k)

The PI integrator I is internal to the plant (the controller only steers); it is cleared by
``reset``. Angles are in radians except ``heading_deg``, given in degrees as in the paper.
Frame: the paper's formulas are written in CARLA's map frame, which is left-handed (seen from
above, a positive rotation turns the car to the right); the equations are the same numbers in any
frame, only a drawing with the y axis up shows them mirrored.

The model moves the car along the straight segment of heading φ(k) during a step (forward
Euler), so the base class's segment ``path`` is exact for it, not an approximation of an arc.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import Field

from chatmpc_core import Params, Plant, hookimpl


class BicycleParams(Params):
    dt: float = Field(0.04, gt=0, description="Step interval Δt in seconds.")
    wheelbase: float = Field(13.90, gt=0, description="L in metres (the paper's identified value).")
    steer_bound: float = Field(1.0, gt=0, description="Steering bound |δ| ≤ this, in radians.")
    x0: float = Field(0.0, description="Initial x position (m).")
    y0: float = Field(0.0, description="Initial y position (m).")
    heading_deg: float = Field(0.0, description="Initial heading φ(0) in degrees.")
    initial_speed: float = Field(0.0, ge=0, description="Initial speed v(0) in m/s.")
    target_speed: float = Field(
        8.0, ge=0, description="Speed the PI loop holds (m/s); the paper does not give one."
    )
    kp: float = Field(2.0, ge=0, description="Proportional gain of the speed loop (1/s).")
    ki: float = Field(0.5, ge=0, description="Integral gain of the speed loop (1/s²).")
    max_accel: float = Field(3.0, gt=0, description="Bound on the PI loop's acceleration (m/s²).")


@dataclass(frozen=True)
class BicycleModel:
    """What a model-based controller needs to predict the car: Δt, L and the steering bound."""

    dt: float
    wheelbase: float
    steer_bound: float


class Bicycle(Plant):
    """The car: the controller commands δ, the PI loop inside holds the speed."""

    Params = BicycleParams
    input_dim = 1

    def __init__(self, params: BicycleParams, context) -> None:
        super().__init__(params, context)
        self.dt = params.dt
        self.reset()

    def kinematic_model(self) -> BicycleModel:
        p = self.params
        return BicycleModel(p.dt, p.wheelbase, p.steer_bound)

    def initial_state(self) -> np.ndarray:
        p = self.params
        return np.array([p.x0, p.y0, math.radians(p.heading_deg), p.initial_speed], dtype=float)

    def reset(self) -> np.ndarray:
        self.x = self.initial_state()
        self.integral = 0.0
        return self.x.copy()

    def step(self, u: np.ndarray) -> np.ndarray:
        p = self.params
        px, py, phi, v = self.x
        delta = float(np.clip(np.ravel(u)[0], -p.steer_bound, p.steer_bound))
        error = p.target_speed - v
        raw = p.kp * error + p.ki * self.integral
        accel = min(max(raw, -p.max_accel), p.max_accel)
        # Anti-windup: integrate only while the loop is not saturated against the error's sign,
        # or a long acceleration from rest overshoots the target speed afterwards.
        if accel == raw or error * raw < 0:
            self.integral += error * p.dt
        self.x = np.array(
            [
                px + v * p.dt * math.cos(phi),
                py + v * p.dt * math.sin(phi),
                phi + v / p.wheelbase * p.dt * delta,
                max(v + p.dt * accel, 0.0),
            ]
        )
        return self.x.copy()

    def position(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x[:2], dtype=float)

    def heading(self, x: np.ndarray) -> float | None:
        return float(x[2])


@hookimpl
def register_plants(register):
    register("bicycle", Bicycle)
