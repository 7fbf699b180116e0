"""MPPI steering control for the kinematic bicycle, with virtual obstacles from reports (§V-B).

Each step draws N steering sequences U_n = clip(Ū + σ ε_n, ±δ_max) around the warm start Ū (the
previous plan shifted by one step, its last input repeated), rolls them out on the plant's model
and averages them with importance weights w_n = exp(-(J_n - min J)/T).

Rollouts. The plant's PI loop makes the speed independent of the steering, so every sample
shares one speed profile; the rollout holds the measured speed v(k) over the horizon. At cruise
speed that is exact; while the car accelerates from rest it under-predicts how far the car gets,
which only delays the goal term (obstacles are then farther away than the rollout reaches).
The model is the paper's forward-Euler bicycle: φ_j = φ + (vΔt/L) Σ_{i<j} δ_i and
z_j = z + vΔt Σ_{i<j} [cos φ_i, sin φ_i] for j = 1..H. Both sums are cumulative sums over the
steps of every sample at once (no Python loop over samples or steps), done as block scans with
small triangular matrices; arrays are time-major (H, N) so that those products read memory in
order. With numpy, samples are costed ``chunk`` at a time so the buffers stay in cache (1.5x
faster at N = 50 000), and the weighted average is accumulated exactly across chunks.

Cost (paper §V-B): J = J_goal + w_obs J_obs with
  J_goal = Σ_{j=1..H} g(z_j), stopped at the first z_j inside the goal disc, and
  J_obs  = Σ_{j=1..H} ρ^j 1[z_j in a recognised or virtual disc].
``goal_cost="squared"`` is the paper's g = dist², dist the distance to the goal disc.
``goal_cost="distance"`` is g = goal_weight · dist: the squared term is locally 2·dist(z)
times this one, so its weight against w_obs grows with the distance to the goal (100 m away,
lagging one metre behind over the horizon costs 50·200 = 10⁴, ten steps inside a disc); the
plain distance keeps the trade-off the same all the way. ``obstacle_margin`` inflates every
disc in the cost, because the indicator has no gradient: the chosen plan grazes the edge of
whatever disc it avoids.

θ = [a_LF, a_F, a_RF] (names from ``offsets``): when a_i changes, its disc of radius
``virtual_radius``·a_i is (re)placed at z + d_i [cos(φ+α_i), sin(φ+α_i)] from the pose when the
update arrives; a_i = 0 removes it. The paper's α = -0.2 (left front), 0, +0.2 (right front)
are for CARLA's left-handed map frame, where a positive rotation turns right; drawn with the
y axis up, "right front" therefore appears on the car's left.
"""

from __future__ import annotations

import math
import time
from typing import Sequence

import numpy as np

from chatmpc_core import Action, Controller, KinematicModelPlant, Obstacle, ParameterSpec, hookimpl
from chatmpc_core.api.errors import ComponentError
from chatmpc_plugins.controllers.mppi_params import _PAPER_OFFSETS, MppiParams  # noqa: F401 - part of mppi's face
from chatmpc_plugins.controllers.mppi_kernels import _NumpyKernel, _Problem, _to_numpy, _TorchKernel, _WeightedMean



class Mppi(Controller):
    """MPPI over steering sequences; θ places virtual obstacles relative to the car."""

    Params = MppiParams
    requires = {"plant": KinematicModelPlant}

    def __init__(self, params: MppiParams, context) -> None:
        super().__init__(params, context)
        plant = context.plant
        if not isinstance(plant, KinematicModelPlant):  # built by hand, outside the builder
            raise ComponentError(
                "mppi needs a plant with kinematic_model() (dt, wheelbase, steer_bound), "
                "e.g. bicycle"
            )
        self.model = plant.kinematic_model()
        env = context.environment
        self.goal = tuple(float(g) for g in env.goal)
        self.goal_radius = env.goal_tolerance if params.goal_radius is None else params.goal_radius
        if params.backend == "torch":
            self.chunks = 1
            self.kernel = _TorchKernel(params, context.rng("mppi"))
        else:
            self.chunks = -(-params.samples // params.chunk)
            size = -(-params.samples // self.chunks)
            self.kernel = _NumpyKernel(params.model_copy(update={"samples": size}),
                                       context.rng("mppi"))
        # Samples past N in the last chunk (at most chunks - 1) get no weight.
        self.last_chunk = params.samples - (self.chunks - 1) * self.kernel.N
        self.virtual: dict[str, Obstacle] = {}
        self.applied: dict[str, float] = {}
        self.plan = np.zeros(params.horizon)
        self.last_x: np.ndarray | None = None

    # --- θ ---------------------------------------------------------------------------------

    def parameters(self) -> Sequence[ParameterSpec]:
        return [
            ParameterSpec(
                name,
                0.0,
                0.0,
                self.params.theta_upper,
                f"size of the virtual obstacle {d:g} m ahead at {a:+g} rad (0: none)",
            )
            for name, (d, a) in self.params.offsets.items()
        ]

    def virtual_disc(self, name: str, value: float, x: np.ndarray) -> Obstacle:
        """The disc θ_name = ``value`` places for the pose ``x`` (paper §V-B)."""
        distance, angle = self.params.offsets[name]
        px, py, phi = (float(c) for c in x[:3])
        center = (px + distance * math.cos(phi + angle), py + distance * math.sin(phi + angle))
        return Obstacle(f"virtual_{name}", center, self.params.virtual_radius * value, True)

    def set_theta(self, theta, x: np.ndarray) -> None:
        for name in self.params.offsets:
            value = float(theta.get(name, 0.0))
            if value == self.applied.get(name, 0.0):
                continue
            self.applied[name] = value
            if value > 0:
                self.virtual[name] = self.virtual_disc(name, value, x)
            else:
                self.virtual.pop(name, None)

    def obstacles(self) -> Sequence[Obstacle]:
        return (*self.context.environment.recognized, *self.virtual.values())

    def describe_change(self, name: str, before: float, after: float) -> str | None:
        """Where the virtual disc of θ_name stands, placed from the last pose the controller saw
        (the update applies from the next step, a step's travel further on)."""
        if name not in self.params.offsets or before == after:
            return None
        distance, angle = self.params.offsets[name]
        # Which side an angle is depends on the map's handedness, so say the angle, not a side.
        side = f"{distance:g} m ahead" + (f" at {angle:+g} rad from the heading" if angle else "")
        if after <= 0:
            return f"no virtual obstacle {side} any more"
        where = side
        if self.last_x is not None:
            disc = self.virtual_disc(name, after, self.last_x)
            where = f"centre ({disc.center[0]:.1f}, {disc.center[1]:.1f}), {side}"
        radius = self.params.virtual_radius * after
        return f"a virtual obstacle of radius {radius:.1f} m, {where}"

    # --- control ---------------------------------------------------------------------------

    def reset(self, x0: np.ndarray) -> None:
        """Forget the warm start and the virtual discs. θ set afterwards counts as changed from
        zero, so a θ carried into a new trial places its discs from that trial's start pose."""
        self.plan = np.zeros(self.params.horizon)
        self.virtual.clear()
        self.applied.clear()
        self.last_x = np.array(x0, dtype=float)

    def problem(self, x: np.ndarray) -> _Problem:
        discs = [(o.center[0], o.center[1], o.radius) for o in self.obstacles()]
        return _Problem(
            np.asarray(x, dtype=float), self.model, self.goal, discs, self.params.horizon,
            self.params.obstacle_margin,
        )

    def act(self, x: np.ndarray) -> Action:
        start = time.perf_counter()
        self.last_x = np.array(x, dtype=float)
        p, bound = self.params, self.model.steer_bound
        try:
            plan = self.optimise(self.problem(x))
            # float32 rounding of the average may step past the bound by one ulp.
            plan = np.clip(plan, -bound, bound)
            if not np.all(np.isfinite(plan)):
                raise FloatingPointError("non-finite plan")
        except (FloatingPointError, ValueError) as exc:
            # Keep steering along the last plan rather than stop the loop on a bad state.
            u = np.clip(self.plan[:1], -bound, bound)
            self.plan = np.append(self.plan[1:], self.plan[-1])
            return Action(u=u, solve_time_ms=(time.perf_counter() - start) * 1e3,
                          fallback="shifted_plan", status=f"error: {exc}")
        self.plan = np.append(plan[1:], plan[-1])
        solve_ms = (time.perf_counter() - start) * 1e3
        predicted = self.predict(x, plan) if p.predict_plan else None
        return Action(u=plan[:1], solve_time_ms=solve_ms, plan=predicted)

    def optimise(self, prob: _Problem) -> np.ndarray:
        """One MPPI iteration around the warm start: the weighted average of the samples."""
        p, k, bound = self.params, self.kernel, self.model.steer_bound
        if p.backend == "torch":
            deltas = k.sample(self.plan, p.sigma, bound)
            J, _ = k.costs(deltas, prob, p, self.goal_radius)
            return _to_numpy(k.average(deltas, J, p.temperature)).astype(float)
        mean = _WeightedMean(p.temperature)
        for i in range(self.chunks):
            deltas = k.sample(self.plan, p.sigma, bound)
            J, _ = k.costs(deltas, prob, p, self.goal_radius)
            if i == self.chunks - 1:
                J[self.last_chunk :] = np.inf
            mean.add(deltas, J)
        return mean.value()

    def predict(self, x: np.ndarray, plan: np.ndarray) -> np.ndarray:
        """Positions z_1..z_H of the model driven by ``plan`` from ``x``."""
        px, py, phi, v = (float(c) for c in x[:4])
        step = v * self.model.dt
        heading = phi + step / self.model.wheelbase * np.concatenate(([0.0], np.cumsum(plan[:-1])))
        return np.column_stack(
            (px + step * np.cumsum(np.cos(heading)), py + step * np.cumsum(np.sin(heading)))
        )


@hookimpl
def register_controllers(register):
    register("mppi", Mppi)
